"""The ``fjr-mj`` command line: run scenarios, list what is built in, benchmark.

Commands: ``run SCENARIO --out DIR`` (``--workers N | --executor WHERE``, ``--resume |
--overwrite``, ``--batch-size N``, ``--duration S``, ``--no-recording``, ``--table
auto|full|aggregate``, ``--json``), ``check``, ``list``,
``view``, ``bench [hji|sweep]``, ``report DIR`` and ``reproduce``; ``fjr-mj COMMAND --help``
and the README say more. Exit status: 0 when every run completed or diverged (a diverged run
is a result), 1 when a run crashed with an internal error, writing the outputs failed part
way, or runs were left unrun, 2 for bad input or an unusable --out (the message on stderr, no
traceback, nothing run), 130 or 143 when SIGINT or SIGTERM stopped a sweep (finished runs
kept; --resume continues).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import importlib.resources
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fjr_mj.errors import FjrError

__all__ = ["main", "build_parser"]

EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of exiting, so main() returns 2 in-process."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise _UsageError(f"{self.prog}: error: {message}\n{self.format_usage().rstrip()}")


class _UsageError(Exception):
    pass


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="fjr-mj",
        description="MuJoCo testbed for flexible-joint robots: run scenario files headless, "
        "read the metrics table, view the time series in rerun (rerun DIR/recording.rrd).",
    )
    from fjr_mj import __version__

    p.add_argument("--version", action="version", version=f"fjr-mj {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    r = sub.add_parser("run", help="run a scenario: summary.json, <id>.npz, recording.rrd")
    r.add_argument("scenario", help="a YAML file, or a built-in name such as examples/step_pd")
    r.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    r.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="processes for the batches (default on Linux: one per CPU, each stepping on one "
        "thread, for a sweep of 2^19 physics steps or more; else 1: this process, one thread "
        "per CPU)",
    )
    r.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="override duration_s (quick looks; later impacts are dropped)",
    )
    r.add_argument(
        "--executor",
        default=None,
        metavar="WHERE",
        help="run the batches on Dask: dask-local[:N] (a LocalCluster of N processes on "
        "127.0.0.1 over TLS; N at most 4 per CPU, or 8), tls://HOST:PORT (a running "
        "scheduler, over TLS) or tcp://HOST:PORT (plain TCP: whoever reaches the scheduler can "
        "run code on its workers); needs fjr-mj[dask]",
    )
    for flag, what in (
        ("--tls-ca-file", "the CA certificate that signed the cluster's certificates"),
        ("--tls-cert", "this client's certificate"),
        ("--tls-key", "this client's private key (if not in the --tls-cert file)"),
    ):
        r.add_argument(
            flag,
            default=None,
            metavar="PEM",
            help=f"for --executor tls://: {what} (default: Dask's distributed.comm.tls config)",
        )
    r.add_argument(
        "--batch-size",
        type=int,
        default=None,
        metavar="N",
        help="runs stepped together per batch (default: up to 256, about 2 million physics "
        "steps in all); a batch in progress when the sweep is interrupted is lost",
    )
    r.add_argument(
        "--resume",
        action="store_true",
        help="continue the scenario in DIR: simulate only runs missing, failed, not run, "
        "changed since (by content hash), or whose npz does not verify (a notice each)",
    )
    r.add_argument(
        "--overwrite",
        action="store_true",
        help="replace another scenario's outputs in DIR (removes only the files its manifest "
        "lists)",
    )
    r.add_argument("--no-recording", action="store_true", help="skip recording.rrd")
    r.add_argument(
        "--max-series-runs",
        type=int,
        default=None,
        metavar="N",
        help="runs whose full time series recording.rrd keeps (default 30; every run's metrics "
        "are kept)",
    )
    _add_output_arguments(r)

    from fjr_mj.front_run import add_arguments as _front_arguments

    _front_arguments(
        sub.add_parser(
            "front",
            help="effort-performance fronts of a scenario's front: key (one sweep): front.json, "
            "front.csv, front.png",
        )
    )

    c = sub.add_parser("check", help="validate a scenario and list its runs without running")
    c.add_argument("scenario")

    sub.add_parser("list", help="built-in models, presets, controllers and scenarios")

    v = sub.add_parser(
        "view",
        help="open MuJoCo's interactive viewer on a model file or a scenario's plant (friction "
        "on; needs a display)",
    )
    v.add_argument(
        "target",
        metavar="MODEL_OR_SCENARIO",
        help="an MJCF file (e.g. models/single_link.xml), or a scenario YAML / built-in name",
    )
    v.add_argument(
        "--run",
        default=None,
        metavar="ID",
        help="for a scenario: the run whose plant and initial state to show (default: the first)",
    )

    b = sub.add_parser("bench", help="timing figures (see fjr_mj.bench)")
    b.add_argument(
        "which",
        nargs="?",
        default=None,
        choices=["hji", "sweep", "nlink"],
        help="'hji': the Taylor-series HJI solver benchmark (fjr_mj.bench_hji); 'sweep': "
        "batched Monte Carlo sweeps against bare MuJoCo stepping (fjr_mj.bench); 'nlink': "
        "the n-link fl and fl_hinf laws, single runs and Monte Carlos (fjr_mj.bench)",
    )
    b.add_argument("--quick", action="store_true", help="shorter runs (rough figures)")

    rp = sub.add_parser(
        "report", help="PNG figures (paper layout) from the --out folder of 'fjr-mj run'"
    )
    rp.add_argument("dir", metavar="DIR", help="a folder written by fjr-mj run (summary.json)")
    rp.add_argument(
        "--out",
        default=None,
        metavar="FIGDIR",
        help="where to write the PNGs (default DIR/figures)",
    )

    rr = sub.add_parser(
        "reproduce",
        help="run scenarios/paper/*, write OUT/REPRODUCTION.md, OUT/figures/, OUT/runs/",
    )
    rr.add_argument(
        "--out", default="reproduction", metavar="DIR", help="output folder (default: reproduction)"
    )
    rr.add_argument(
        "--quick",
        action="store_true",
        help="short horizons (CI): checks the pipeline, not the paper",
    )
    rr.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="processes for all runs together (default: CPU count; 1 = serial)",
    )
    rr.add_argument(
        "--only",
        action="append",
        default=None,
        metavar="SCENARIO",
        help="run only this scenario (repeatable; e.g. paper/fig05_07_steps); others' claims "
        "are NOT MEASURED",
    )
    rr.add_argument(
        "--recording", action="store_true", help="also write recording.rrd per scenario"
    )
    rr.add_argument("--quiet", action="store_true", help="no progress, no claim summary")
    return p


def _add_output_arguments(p: argparse.ArgumentParser) -> None:
    """``fjr-mj run``'s options for what it prints: --quiet, --table, --json."""
    p.add_argument("--quiet", action="store_true", help="no table, no progress bar")
    p.add_argument(
        "--table",
        default="auto",
        choices=("auto", "full", "rows", "aggregate"),
        help="the table printed: one row per run ('full' or 'rows'), or the status counts and "
        "each metric's median / 5 %% / 95 %% / worst ('aggregate'); default 'auto': rows up to "
        "20 runs, the aggregate above",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print summary.json's content on stdout and nothing else there (the table and "
        "messages go to stderr), for scripts",
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fjr-mj``; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(list(argv) if argv is not None else None)
    except _UsageError as e:
        print(str(e), file=sys.stderr)
        return EXIT_BAD_INPUT
    except SystemExit as e:  # --help
        return int(e.code or 0)
    try:
        if args.command == "run":
            return _cmd_run(args)
        if args.command == "front":
            from fjr_mj.front_run import main_cli as _front

            return _front(args)
        if args.command == "check":
            return _cmd_check(args)
        if args.command == "list":
            return _cmd_list()
        if args.command == "view":
            return _cmd_view(args)
        if args.command == "bench":
            return _cmd_bench(args)
        if args.command == "report":
            return _cmd_report(args)
        if args.command == "reproduce":
            return _cmd_reproduce(args)
    except FjrError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as e:
        print("interrupted", file=sys.stderr)
        return int(getattr(e, "exit_status", 130))
    return EXIT_BAD_INPUT  # pragma: no cover


def view_model(target: str, run_id: str | None = None) -> tuple[Any, Any, str]:
    """The (MjModel, MjData, description) ``fjr-mj view`` shows.

    An ``.xml``/``.mjcf`` path is loaded as it is (``mujoco.MjModel.from_xml_path``: its
    ``fjr.feeny_moon`` instances are live, the plugin being registered by ``import fjr_mj``).
    Anything else is a scenario: the plant of run ``run_id`` (default the first) at its
    initial state, motors at their static equilibrium.

    Raises:
        ScenarioError: a bad scenario, or no run with that id.
    """
    import mujoco

    from fjr_mj.errors import ScenarioError

    path = Path(target)
    if path.suffix.lower() in (".xml", ".mjcf"):
        if not path.is_file():
            packaged = importlib.resources.files("fjr_mj.models").joinpath(path.name)
            if not packaged.is_file():
                raise ScenarioError(f"{target}: no such model file")
            path = Path(str(packaged))
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        except ValueError as e:
            raise ScenarioError(f"{path}: MuJoCo cannot load it: {e}") from None
        return model, mujoco.MjData(model), f"{path} ({model.nplugin} friction instance(s))"
    from fjr_mj import workflow
    from fjr_mj.model import ModelIndex, build_model
    from fjr_mj.simulator import static_equilibrium

    scn = workflow.load(target)
    specs = workflow.plan(scn)  # the plants and starts; nothing simulated, nothing calibrated
    if run_id is None:
        spec = specs[0]
    else:
        found = [s for s in specs if s.id == run_id]
        if not found:
            ids = ", ".join(s.id for s in specs[:10]) + (" ..." if len(specs) > 10 else "")
            raise ScenarioError(f"{target}: --run {run_id!r}: no such run; runs: {ids}")
        spec = found[0]
    plant = spec.plant_params()
    model = build_model(plant, timestep_s=spec.timestep_s, integrator=spec.integrator)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    q0 = np.asarray(spec.initial_q_rad, dtype=float)
    data.qpos[idx.link_qpos] = q0
    data.qpos[idx.motor_qpos] = static_equilibrium(plant, q0)
    mujoco.mj_forward(model, data)
    return model, data, f"scenario {scn.name!r}, run {spec.id}"


#: What to do without a display (``fjr-mj view``).
VIEW_HINT = (
    "run it on a desktop, under a virtual display (xvfb-run -a fjr-mj view ...), or look "
    "without a window: fjr-mj report DIR (PNG figures) or rerun --bind 127.0.0.1 "
    "DIR/recording.rrd (time series, 3-D arm)"
)


def display_problem() -> str | None:
    """Why ``fjr-mj view`` cannot open a window here (None: it can try). On Linux and other
    X11/Wayland systems: no ``DISPLAY``/``WAYLAND_DISPLAY``, or GLFW cannot initialize on it
    (checked through the ``glfw`` package first, because MuJoCo's viewer exits the process
    on that error and writes ``MUJOCO_LOG.TXT`` into the working directory)."""
    import os

    if sys.platform in ("darwin", "win32"):
        return None
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display: neither DISPLAY nor WAYLAND_DISPLAY is set"
    try:
        import warnings

        import glfw

        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            ok = glfw.init()
            if ok:
                glfw.terminate()
    except Exception as e:  # no glfw library at all: the viewer cannot start either
        return f"GLFW is not usable ({type(e).__name__}: {e})"
    if not ok:
        why = "; ".join(str(w.message) for w in seen) or "glfw.init() failed"
        return f"GLFW cannot open the display ({why})"
    return None


def _cmd_view(args: argparse.Namespace) -> int:
    model, data, what = view_model(args.target, args.run)
    problem = display_problem()
    if problem is not None:
        print(f"error: fjr-mj view needs a window: {problem}; {VIEW_HINT}", file=sys.stderr)
        return EXIT_BAD_INPUT
    import mujoco.viewer

    print(f"fjr-mj view: {what}", file=sys.stderr)
    try:
        mujoco.viewer.launch(model, data)
    except Exception as e:  # no display, no GL: say so instead of a traceback
        print(
            f"error: the MuJoCo viewer could not start ({type(e).__name__}: {e}); it needs a "
            f"display (DISPLAY or WAYLAND_DISPLAY) and OpenGL; {VIEW_HINT}",
            file=sys.stderr,
        )
        return EXIT_RUN_FAILED
    return EXIT_OK


def _cmd_check(args: argparse.Namespace) -> int:
    from fjr_mj import workflow
    from fjr_mj.calibration import describe

    scn = workflow.load(args.scenario)
    specs = workflow.plan(scn)  # calibration simulates: check only says what it would do
    print(f"{scn.source}: scenario {scn.name!r} is valid: {len(specs)} run(s)")
    for line in describe(scn):
        print(line)
    if scn.front is not None:
        from fjr_mj.front import describe as describe_front
        from fjr_mj.front import front_settings, plan_front

        print("\n".join(describe_front(plan_front(front_settings(scn, specs), specs))))
    for s in specs:
        print(f"  {s.id}")
    return EXIT_OK


#: Runs listed one by one on stderr per status (diverged, failed); the rest are counted.
STDERR_RUNS = 10


def _run_args_problem(args: argparse.Namespace) -> str | None:
    """What is wrong with ``fjr-mj run``'s options (None: nothing)."""
    if args.workers is not None and args.workers < 1:
        return f"--workers: expected a positive number, got {args.workers}"
    if args.batch_size is not None and args.batch_size < 1:
        return f"--batch-size: expected a positive number of runs, got {args.batch_size}"
    if args.max_series_runs is not None and args.max_series_runs < 0:
        return f"--max-series-runs: expected a number >= 0, got {args.max_series_runs}"
    if args.duration is not None and not args.duration > 0:
        return f"--duration: expected a positive number of seconds, got {args.duration}"
    if args.resume and args.overwrite:
        return "--resume and --overwrite exclude each other"
    if args.executor is not None and args.workers is not None:
        return "--workers is for local processes; with --executor use dask-local:N"
    tls = (args.tls_ca_file, args.tls_cert, args.tls_key)
    if args.executor is None and any(v is not None for v in tls):
        return "--tls-ca-file, --tls-cert, --tls-key: only with --executor tls://HOST:PORT"
    return None


def _cmd_run(args: argparse.Namespace) -> int:
    from fjr_mj import workflow
    from fjr_mj.executors import open_executor, parse_executor
    from fjr_mj.scenario import validate_out_path
    from fjr_mj.sweep import default_workers
    from fjr_mj.table import format_runs

    problem = _run_args_problem(args)
    if problem is not None:
        print(f"error: {problem}", file=sys.stderr)
        return EXIT_BAD_INPUT
    tls = dict(tls_ca_file=args.tls_ca_file, tls_cert=args.tls_cert, tls_key=args.tls_key)
    dask = parse_executor(args.executor, **tls) if args.executor is not None else None
    if dask is not None and dask.warning:
        print(dask.warning, file=sys.stderr)
    out = validate_out_path(args.out)  # ScenarioError (exit 2) before anything is written
    scn = workflow.load(args.scenario, duration_s=args.duration)
    context = workflow.Context(workflow.calibration_store(args.out if args.resume else None))
    specs = workflow.prepare(scn, context)
    workers = args.workers if args.workers is not None else default_workers(specs)
    if not args.quiet:
        _say_where(scn, specs, dask, workers)
    common = dict(
        resume=args.resume,
        overwrite=args.overwrite,
        batch_size=args.batch_size,
        recording=not args.no_recording,
        max_series_runs=args.max_series_runs,
        progress=not args.quiet,
    )
    if dask is None:
        res = workflow.run(scn, specs, out, context, workers=workers, **common)
    else:
        with open_executor(dask) as (executor, n, threads):
            res = workflow.run(
                scn, specs, out, context, executor=executor, workers=n, nthread=threads, **common
            )
    if not args.quiet:  # with --json, stdout holds the summary only
        print(format_runs(res.records, args.table), file=sys.stderr if args.json else sys.stdout)
    _say_outcome(args, res, out, len(specs))
    if args.json:
        _print_summary(out)
    return res.exit_status


def _print_summary(out: Path) -> None:
    """``--json``: summary.json's text on stdout, as written (nothing when the sweep stopped
    before writing one)."""
    try:
        text = (out / "summary.json").read_text(encoding="utf-8")
    except OSError as e:
        print(f"--json: no summary to print ({e.strerror or e})", file=sys.stderr)
        return
    sys.stdout.write(text)
    sys.stdout.flush()


def _say_where(scn: Any, specs: Sequence[Any], dask: Any, workers: int) -> None:
    """The line ``fjr-mj run`` starts with: how many runs, on what."""
    from fjr_mj.pool import usable_cpus

    if dask is not None:
        where = dask.label
    elif workers > 1:
        where = f"{workers} processes"
    else:
        where = f"{usable_cpus()} thread(s)"
    print(
        f"scenario {scn.name!r}: {len(specs)} run(s), {scn.duration_s:g} s each, "
        f"stepped as batches on {where}",
        file=sys.stderr,
    )


def _say_outcome(args: argparse.Namespace, res: Any, out: Path, n_specs: int) -> None:
    """What ``fjr-mj run`` reports on stderr at the end: failures, diverged runs, and what is
    left to do."""
    from fjr_mj.sweep import FAILED, NOT_RUN

    _report_runs(res.records, FAILED, "FAILED (internal error)")
    _report_runs(res.records, "diverged", "diverged")
    if res.failures:
        print(
            f"{sum(len(v) for v in res.failures.values())} run(s) failed "
            f"({len(res.failures)} distinct failure(s)); tracebacks: {out / 'errors.log'}",
            file=sys.stderr,
        )
    not_run = [r for r in res.records if r.status == NOT_RUN]
    again = f"fjr-mj run {args.scenario} --out {out} --resume"
    if res.state == "interrupted":
        print(
            f"interrupted: {n_specs - len(not_run)} of {n_specs} run(s) in {out}, "
            f"{len(not_run)} not run{_recording_note(res, out, args)}; continue with: {again}",
            file=sys.stderr,
        )
    elif res.state == "write_failed":
        print(
            f"error: --out {out}: {res.error}; kept the {n_specs - len(not_run)} run(s) "
            f"written; free some room, then: {again}",
            file=sys.stderr,
        )
    elif not_run:
        print(
            f"error: {len(not_run)} run(s) not run ({not_run[0].reason}); continue with: {again}",
            file=sys.stderr,
        )
    elif not args.quiet:
        kept = f" ({res.kept} kept from before, {res.simulated} simulated)" if res.kept else ""
        extra = _recording_note(res, out, args)
        print(f"wrote {out} in {res.wall_s:.1f} s{kept}{extra}", file=sys.stderr)


def _recording_note(res: Any, out: Path, args: argparse.Namespace) -> str:
    """``; recording.rrd: series of ...; view: rerun ...`` (empty without a recording)."""
    rrd = out / "recording.rrd"
    if args.no_recording or not rrd.is_file():
        return ""
    from fjr_mj.recording import MAX_SERIES_RUNS, planned_series, series_note
    from fjr_mj.sweep import NOT_RUN

    ran = {r.id: r.metrics for r in res.records if r.status != NOT_RUN}
    limit = MAX_SERIES_RUNS if args.max_series_runs is None else args.max_series_runs
    note = series_note(planned_series(ran, limit), len(ran))
    return f"; {rrd.name}: {note} (all runs' metrics); view: rerun --bind 127.0.0.1 {rrd}"


def _report_runs(records: Sequence[Any], status: str, label: str) -> None:
    hit = [r for r in records if r.status == status]
    for r in hit[:STDERR_RUNS]:
        print(f"{r.id}: {label}: {r.reason}", file=sys.stderr)
    if len(hit) > STDERR_RUNS:
        print(f"... and {len(hit) - STDERR_RUNS} more {status} run(s)", file=sys.stderr)


def _settings_text(cls: type) -> str:
    """``kp=20.0, kd=5.0, ...``: the defaults as they would be written in YAML (JSON flow)."""

    parts = []
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            value: Any = f.default
        elif f.default_factory is not dataclasses.MISSING:
            value = f.default_factory()
        else:
            parts.append(f"{f.name} (required)")
            continue
        parts.append(f"{f.name}={_default_text(value)}")
    return ", ".join(parts) or "(none)"


def _default_text(value: Any) -> str:
    """A default as YAML would hold it; the outer loop's unset poles as what they mean."""
    from fjr_mj.controllers.outer import DEFAULT_POLE, OuterLoopSettings
    from fjr_mj.scenario import jsonable as _jsonable

    data = _jsonable(value)
    if isinstance(value, OuterLoopSettings) and isinstance(data, dict):
        # what the loop does with poles unset, instead of a bare null
        shown = {k: v for k, v in data.items() if v is not None or k == "poles"}
        if shown.get("poles") is None:
            shown["poles"] = f"<relative degree> x {DEFAULT_POLE:g} rad/s"
        return json.dumps(shown)
    return json.dumps(data)


def _scenario_description(name: str) -> str:
    import yaml

    from fjr_mj.scenario import locate_scenario as _locate

    try:
        data = yaml.safe_load(_locate(name)[0].read_text(encoding="utf-8"))
    except Exception:
        return "(unreadable)"
    if isinstance(data, dict):
        text = str(data.get("description") or "").strip().splitlines()
        return text[0] if text else ""
    return ""


def _cmd_list() -> int:
    from fjr_mj.controllers.registry import CONTROLLERS
    from fjr_mj.params import PRESETS
    from fjr_mj.scenario import builtin_scenarios

    lines: list[str] = ["models:"]
    try:
        xmls = sorted(
            p.name
            for p in importlib.resources.files("fjr_mj.models").iterdir()
            if p.name.endswith(".xml")
        )
    except (ModuleNotFoundError, FileNotFoundError):
        xmls = []
    for x in xmls:
        lines.append(f"  {x}")
    lines.append(
        "  n-link chain 1..7 (model.links; built from single_link.xml by fjr_mj.model.build_spec)"
    )
    lines.append("presets:")
    for name, p in PRESETS.items():
        lines.append(f"  {name}: {p.get('doc', '')}")
    lines.append("controllers:")
    for name, ct in CONTROLLERS.items():
        lines.append(f"  {name}: {ct.doc}")
        lines.append(f"      settings: {_settings_text(ct.settings)}")
    lines.append("scenarios:")
    for s in builtin_scenarios():
        desc = _scenario_description(s)
        lines.append(f"  {s}" + (f": {desc}" if desc else ""))
    print("\n".join(lines))
    return EXIT_OK


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.which == "hji":
        try:
            mod: Any = importlib.import_module("fjr_mj.bench_hji")
        except ModuleNotFoundError as e:
            if e.name in ("fjr_mj.bench_hji",):
                print(
                    "error: fjr_mj.bench_hji is not available in this installation", file=sys.stderr
                )
                return EXIT_RUN_FAILED
            raise
        rc = mod.main()
        return int(rc or 0)
    from fjr_mj import bench

    if args.which == "sweep":
        return bench.main_sweep(quick=args.quick)
    if args.which == "nlink":
        return bench.main_nlink(quick=args.quick)
    return bench.main(quick=args.quick)


def _cmd_report(args: argparse.Namespace) -> int:
    from fjr_mj.outdir import check_path_limits
    from fjr_mj.report import load_runs, write_report

    if args.out is not None:
        check_path_limits(args.out)  # OutputError (exit 2): too long for the file system
    rs = load_runs(args.dir)  # ReportError (an FjrError) -> exit 2
    paths = write_report(rs, args.out)
    for r in rs.runs:
        if r.arrays is None:
            print(f"{r.id}: no npz ({r.status}: {r.reason}); not drawn", file=sys.stderr)
        elif r.status != "completed":
            print(f"{r.id}: {r.status} ({r.reason}); drawn up to where it stopped", file=sys.stderr)
    for p in paths:
        print(p)
    return EXIT_OK


def _cmd_reproduce(args: argparse.Namespace) -> int:
    if args.workers is not None and args.workers < 1:
        print(f"error: --workers: expected a positive number, got {args.workers}", file=sys.stderr)
        return EXIT_BAD_INPUT
    from fjr_mj.outdir import check_path_limits
    from fjr_mj.reproduce import main_cli

    check_path_limits(args.out)  # OutputError (exit 2): too long for the file system
    return main_cli(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

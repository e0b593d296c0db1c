"""``fjr-mj front SCENARIO --out DIR``: a scenario's effort-performance fronts as one sweep.

:func:`run_front` loads and expands the scenario (calibrating it first if it says so), makes
the front's specs (:func:`fjr_mj.front.front_specs`), runs them all with
:func:`fjr_mj.sweep.run_sweep` (so resume, interrupts, workers and Dask behave as for any
sweep) and writes, next to summary.json and the npz files: ``front.json`` (the
:class:`~fjr_mj.front.Front` and its comparison at equal effort), ``front.csv`` and
``front.png`` (the figure on the chosen axes).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fjr_mj.front import (
    EFFORT_AXES,
    PERFORMANCE_AXES,
    Front,
    analyse_front,
    front_csv,
    front_settings,
    plan_front,
)
from fjr_mj.front_compare import Comparison, compare_at_equal_effort

__all__ = ["FrontResult", "run_front", "add_arguments", "main_cli", "FRONT_FILES"]

#: What a front writes into DIR besides the sweep's own outputs.
FRONT_FILES = ("front.json", "front.csv", "front.png")


@dataclass
class FrontResult:
    """What :func:`run_front` did: the sweep, and the front when every run was reached."""

    sweep: Any  # fjr_mj.sweep.SweepResult
    front: Front | None
    comparison: Comparison | None
    files: tuple[Path, ...] = ()


def write_front(
    front: Front,
    comparison: Comparison,
    out_dir: str | Path,
    *,
    x: str | None = None,
    y: str | None = None,
) -> tuple[Path, ...]:
    """Write front.json (``comparison`` beside the front), front.csv and front.png."""
    from fjr_mj.front_figure import write_front_figure
    from fjr_mj.outdir import atomic_write_text

    out = Path(out_dir)
    data = front.to_json()
    data["comparison"] = comparison.to_json()
    paths = (
        atomic_write_text(out / "front.json", json.dumps(data, indent=1, allow_nan=False) + "\n"),
        atomic_write_text(out / "front.csv", front_csv(front)),
        write_front_figure(front, out / "front.png", x, y),
    )
    from fjr_mj.outdir import record_outputs

    record_outputs(out, paths)  # in the folder's manifest: --overwrite removes them too
    return paths


def run_front(
    scenario: Any,
    out_dir: str | Path,
    *,
    x: str | None = None,
    y: str | None = None,
    duration_s: float | None = None,
    **sweep: Any,
) -> FrontResult:
    """Run a scenario's fronts into ``out_dir``.

    Args:
        scenario: a path, a built-in name, or a :class:`~fjr_mj.scenario.Scenario` with a
            ``front`` key.
        out_dir: the folder (as :func:`fjr_mj.sweep.run_sweep`).
        x, y: the figure's and the comparison's axes (default: the scenario's ``front.x``,
            ``front.y``).
        duration_s: override the scenario's duration.
        sweep: passed to :func:`fjr_mj.sweep.run_sweep` (resume, overwrite, executor,
            workers, batch_size, recording, progress, signals...).

    Raises:
        ScenarioError: bad input (before anything runs).
        OutputError: the folder cannot be used (before anything runs).
    """
    from fjr_mj import workflow
    from fjr_mj.sweep import NOT_RUN

    scn = workflow.load(scenario, duration_s=duration_s)
    context = workflow.Context(workflow.calibration_store(out_dir if sweep.get("resume") else None))
    specs = workflow.prepare(scn, context)  # expanded, then calibrated if it says so
    plan = plan_front(front_settings(scn, specs), specs)  # the front: a specs -> specs stage
    res = workflow.run(scn, plan.specs, out_dir, context, **sweep)
    if res.state != "done" or any(r.status == NOT_RUN for r in res.records):
        for name in FRONT_FILES:  # a front of earlier runs would pass for this one's
            (Path(res.out_dir) / name).unlink(missing_ok=True)
        return FrontResult(res, None, None)
    front = analyse_front(plan, res.records)
    comparison = compare_at_equal_effort(front, x, y)
    files = write_front(front, comparison, res.out_dir, x=x, y=y)
    return FrontResult(res, front, comparison, files)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments of ``fjr-mj front``."""
    p.add_argument("scenario", help="a YAML file with a front: key, or a built-in name")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument(
        "--x",
        default=None,
        choices=EFFORT_AXES,
        metavar="AXIS",
        help=f"effort axis (default the scenario's front.x): {', '.join(EFFORT_AXES)}",
    )
    p.add_argument(
        "--y",
        default=None,
        choices=PERFORMANCE_AXES,
        metavar="AXIS",
        help=f"performance axis (default the scenario's front.y): {', '.join(PERFORMANCE_AXES)}",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="processes for the batches (as fjr-mj run)",
    )
    p.add_argument(
        "--executor",
        default=None,
        metavar="WHERE",
        help="dask-local[:N] or tcp://HOST:PORT (as fjr-mj run)",
    )
    p.add_argument(
        "--batch-size",
        type=int,
        default=None,
        metavar="N",
        help="runs stepped together per batch (as fjr-mj run)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="override duration_s (quick looks)",
    )
    p.add_argument("--resume", action="store_true", help="continue the front in DIR")
    p.add_argument(
        "--overwrite", action="store_true", help="replace another scenario's outputs in DIR"
    )
    p.add_argument("--recording", action="store_true", help="also write recording.rrd")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no comparison")
    p.add_argument(
        "--json",
        action="store_true",
        help="print front.json's content on stdout and nothing else there (the comparison "
        "goes to stderr), for scripts",
    )


def main_cli(args: argparse.Namespace) -> int:
    """``fjr-mj front``: exit status as ``fjr-mj run`` (0 done, 1 a run failed or was not run,
    2 bad input, 128 + signal when interrupted)."""
    from fjr_mj.executors import open_executor, parse_executor

    for name in ("workers", "batch_size"):
        v = getattr(args, name)
        if v is not None and v < 1:
            print(
                f"error: --{name.replace('_', '-')}: expected a positive number, got {v}",
                file=sys.stderr,
            )
            return 2
    if args.resume and args.overwrite:
        print("error: --resume and --overwrite exclude each other", file=sys.stderr)
        return 2
    if args.executor is not None and args.workers is not None:
        print(
            "error: --workers is for local processes; with --executor use dask-local:N",
            file=sys.stderr,
        )
        return 2
    common = dict(
        x=args.x,
        y=args.y,
        duration_s=args.duration,
        resume=args.resume,
        overwrite=args.overwrite,
        batch_size=args.batch_size,
        recording=args.recording,
        progress=not args.quiet,
    )
    if args.executor is None:
        out = run_front(args.scenario, args.out, workers=args.workers, **common)
    else:
        with open_executor(parse_executor(args.executor)) as (executor, n, threads):
            out = run_front(
                args.scenario, args.out, executor=executor, workers=n, nthread=threads, **common
            )
    return _report(args, out)


def _report(args: argparse.Namespace, out: FrontResult) -> int:
    res = out.sweep
    as_json = getattr(args, "json", False)  # a Namespace built by hand may lack it
    again = f"fjr-mj front {args.scenario} --out {args.out} --resume"
    if res.state == "interrupted":
        print(f"interrupted; continue with: {again}", file=sys.stderr)
        return 128 + (res.signum or signal.SIGINT)
    if out.front is None:
        why = res.error or "runs were left unrun"
        print(f"error: --out {args.out}: {why}; no front written; then: {again}", file=sys.stderr)
        return 1
    if not args.quiet and out.comparison is not None:
        for c in out.front.curves:
            bad = [f"×{p.factor:.3g}: {', '.join(p.marks)}" for p in c.points if p.marks]
            if bad:
                print(f"{c.label}: marked knob values: {'; '.join(bad)}", file=sys.stderr)
        print("\n".join(out.comparison.text()), file=sys.stderr if as_json else sys.stdout)
        print(
            f"wrote {', '.join(str(p) for p in out.files)} in {res.wall_s:.1f} s", file=sys.stderr
        )
    if as_json:  # the front as written, whatever --quiet says
        sys.stdout.write((Path(res.out_dir) / "front.json").read_text(encoding="utf-8"))
    return res.exit_status

"""Running the runs of a scenario as batches, and the files they produce (``summary.json``,
``<id>.npz``, the metrics table).

The runs that share one model structure (link count, timestep, control period, integrator,
duration) step together in a :class:`~fjr_mj.simulator.BatchSimulator`: each with its own plant
parameters, initial state, reference and impacts, every distinct controller (type and settings;
always designed on the nominal model) evaluated once per control step for all of its runs.
:func:`run_batch` is a pure function of its :class:`~fjr_mj.scenario.RunSpec` list, so results
do not depend on how runs are grouped or where a batch runs: :func:`run_all` in a
ProcessPoolExecutor, or on any Executor, returns exactly what one process does. An exception
inside a run becomes a ``failed`` outcome with its reason; the other runs go on (a batch whose
controller raises is rerun one run at a time, so that only the run that raised fails).
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import sys
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fjr_mj.metrics import compute_metrics
from fjr_mj.scenario import RunSpec
from fjr_mj.scenario import jsonable as _jsonable

__all__ = [
    "RunOutcome",
    "ARRAY_NAMES",
    "run_one",
    "run_batch",
    "batch_key",
    "run_all",
    "run_meta",
    "save_npz",
    "summary",
    "write_summary",
    "format_table",
    "write_outputs",
    "run_scenario",
]

#: Arrays of ``<id>.npz`` besides ``meta`` (``t`` is (N,), the others (N, n_links)).
ARRAY_NAMES = (
    "t",
    "q_link",
    "dq_link",
    "q_motor",
    "dq_motor",
    "voltage",
    "voltage_command",
    "q_ref",
)

COMPLETED, DIVERGED, FAILED = "completed", "diverged", "failed"


@dataclass(frozen=True)
class RunOutcome:
    """What one run gave.

    Attributes:
        spec: the run.
        status: ``completed``, ``diverged`` (a result: the loop blew up) or ``failed`` (an
            exception inside the run: a bug or an unforeseen input).
        reason: why it diverged or failed (None when completed).
        metrics: :func:`fjr_mj.metrics.compute_metrics` (None when failed).
        result: the :class:`~fjr_mj.simulator.SimResult` (None when failed).
        controller_info: the controller's ``info()`` (None when it could not be built).
        traceback: the formatted traceback of a failed run.
        wall_s: wall-clock time of the run, s.
    """

    spec: RunSpec
    status: str
    reason: str | None
    metrics: dict[str, Any] | None
    result: Any
    controller_info: dict[str, Any] | None
    traceback: str | None = None
    wall_s: float = 0.0

    @property
    def id(self) -> str:
        return self.spec.id

    @property
    def failed(self) -> bool:
        return self.status == FAILED


def run_one(spec: RunSpec) -> RunOutcome:
    """Simulate one run and compute its metrics (the batch of one); never raises for a problem
    inside the run.

    Returns:
        A RunOutcome; ``failed`` with the exception's type and message as reason when building
        or running raised.
    """
    return run_batch([spec], nthread=1)[0]


def batch_key(spec: RunSpec) -> tuple[Any, ...]:
    """What runs must share to step in one batch: the model structure and the time grid."""
    return (spec.n_links, spec.timestep_s, spec.control_dt_s, spec.integrator, spec.duration_s)


def _controller_key(spec: RunSpec) -> Any:
    key = (spec.controller_type, spec.controller_settings, spec.control_dt_s, spec.nominal_params())
    try:
        hash(key)
    except TypeError:  # unhashable settings: one controller per run
        return ("run", spec.index)
    return key


def _failed(spec: RunSpec, e: BaseException, info: Any = None, wall: float = 0.0) -> RunOutcome:
    return RunOutcome(
        spec=spec,
        status=FAILED,
        reason=f"{type(e).__name__}: {e}",
        metrics=None,
        result=None,
        controller_info=info,
        traceback="".join(traceback.format_exception(type(e), e, e.__traceback__)),
        wall_s=wall,
    )


def run_batch(specs: Sequence[RunSpec], *, nthread: int | None = None) -> list[RunOutcome]:
    """Simulate runs that share :func:`batch_key` as one batch, and compute their metrics.

    Never raises for a problem inside a run: a plant or controller that cannot be built fails
    the runs that need it, and a batch whose stepping raises (a controller's exception) is run
    again one run at a time, so that only the run that raised is ``failed``.

    Args:
        specs: runs with one :func:`batch_key`.
        nthread: the batch's threads (default: one per CPU, at most one per run).

    Returns:
        One RunOutcome per spec, in order.
    """
    from fjr_mj.controllers.registry import CONTROLLERS
    from fjr_mj.simulator import BatchSimulator

    specs = list(specs)
    if not specs:
        return []
    keys = {batch_key(s) for s in specs}
    if len(keys) != 1:
        raise ValueError(f"run_batch: runs of different structures {sorted(map(str, keys))}")
    t0 = time.perf_counter()
    out: list[RunOutcome | None] = [None] * len(specs)
    ctrls: dict[Any, Any] = {}
    build_errors: dict[Any, BaseException] = {}
    plants: list[Any] = []
    live: list[int] = []
    for i, spec in enumerate(specs):
        try:
            plant = spec.plant_params()
            key = _controller_key(spec)
            if key in build_errors:
                raise build_errors[key]
            if key not in ctrls:
                if spec.controller_type not in CONTROLLERS:
                    raise KeyError(f"controller type {spec.controller_type!r} is not registered")
                try:
                    ctrls[key] = CONTROLLERS[spec.controller_type].build(
                        spec.nominal_params(), spec.controller_settings, spec.control_dt_s
                    )
                except Exception as e:
                    build_errors[key] = e
                    raise
        except Exception as e:  # this run cannot start; the others go on
            out[i] = _failed(spec, e)
            continue
        plants.append(plant)
        live.append(i)
    if live:
        run_specs = [specs[i] for i in live]
        controllers = [ctrls[_controller_key(s)] for s in run_specs]
        try:
            sim = BatchSimulator(
                plants,
                timestep_s=run_specs[0].timestep_s,
                control_dt_s=run_specs[0].control_dt_s,
                integrator=run_specs[0].integrator,
                nthread=nthread,
            )
            results = sim.run(
                controllers,
                [s.reference for s in run_specs],
                duration_s=run_specs[0].duration_s,
                initial_q=[np.array(s.initial_q_rad) for s in run_specs],
                disturbances=[_impacts(s) for s in run_specs],
            )
        except Exception:
            if len(live) == 1:
                e = sys.exc_info()[1]
                out[live[0]] = _failed(specs[live[0]], e, _safe_info(controllers[0]))  # type: ignore[arg-type]
                results = None
            else:  # find the run that raised: the others must not be lost
                for i in live:
                    out[i] = run_batch([specs[i]], nthread=1)[0]
                results = None
        if results is not None:
            wall = (time.perf_counter() - t0) / len(live)
            infos = {id(c): _jsonable(c.info()) for c in controllers}
            for i, spec, ctrl, res in zip(live, run_specs, controllers, results, strict=True):
                out[i] = _outcome(spec, res, infos[id(ctrl)], wall)
    return out  # type: ignore[return-value]


def _safe_info(ctrl: Any) -> dict[str, Any] | None:
    try:
        return _jsonable(ctrl.info())
    except Exception:  # the run's own failure is what gets reported
        return None


def _outcome(spec: RunSpec, res: Any, info: Any, wall: float) -> RunOutcome:
    from fjr_mj.simulator import RunStatus

    try:
        completed = res.status == RunStatus.COMPLETED
        metrics = compute_metrics(
            res.t,
            res.q_link,
            res.q_motor,
            res.voltage,
            res.q_ref,
            step_target=spec.step_target_rad,
            bounded=completed,
        )
    except Exception as e:
        return _failed(spec, e, info, wall)
    return RunOutcome(
        spec=spec,
        status=COMPLETED if completed else DIVERGED,
        reason=res.reason,
        metrics=metrics,
        result=res,
        controller_info=info,
        wall_s=wall,
    )


def _impacts(spec: RunSpec) -> tuple[Any, ...]:
    from fjr_mj.simulator import Impact

    return tuple(
        Impact(link=d.link, at_s=d.at_s, torque_Nm=d.torque_Nm, duration_s=d.duration_s)
        for d in spec.disturbances
    )


def _chunks(specs: Sequence[RunSpec], size: int) -> list[list[RunSpec]]:
    """Runs grouped by :func:`batch_key` (first-seen order), each group cut into chunks."""
    groups: dict[Any, list[RunSpec]] = {}
    for s in specs:
        groups.setdefault(batch_key(s), []).append(s)
    out = []
    for g in groups.values():
        out.extend(g[i : i + size] for i in range(0, len(g), size))
    return out


def _auto_batch_size(specs: Sequence[RunSpec]) -> int:
    """Runs per batch such that one batch's logs stay near :data:`BATCH_LOG_BYTES`."""
    if not specs:
        return 1
    s = specs[0]
    samples = max(1, round(s.duration_s / s.control_dt_s))
    per_run = samples * 5 * s.n_links * 8  # positions, speeds (2n each) and commands (n)
    return int(max(1, min(len(specs), BATCH_LOG_BYTES // per_run)))


#: Bytes of logged arrays one batch may hold while it runs (bounds a chunk's size).
BATCH_LOG_BYTES = 64 * 2**20


def _progress(total: int, enabled: bool):
    show = enabled and total >= 4 and sys.stderr.isatty()
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(total=total, file=sys.stderr, unit="run", dynamic_ncols=True, leave=False)


def run_all(
    specs: Sequence[RunSpec],
    *,
    executor: cf.Executor | None = None,
    workers: int | None = None,
    progress: bool = True,
    batch_size: int | None = None,
) -> list[RunOutcome]:
    """Run every spec as batches; outcomes in spec order, identical whichever way they ran.

    Args:
        specs: the runs (from :func:`fjr_mj.scenario.expand`).
        executor: any ``concurrent.futures.Executor`` (processes, threads, a cluster's); each
            task is one batch (:func:`run_batch`). Used as is and not shut down.
        workers: processes when no executor is given. None or 1: every batch in this process,
            stepped on one thread per CPU; N > 1: a ProcessPoolExecutor of N processes, each
            batch on CPUs / N threads.
        progress: a tqdm bar on stderr (only on a TTY and for 4 or more runs).
        batch_size: runs per batch (default: as many as keep a batch's logs near
            :data:`BATCH_LOG_BYTES`).

    Returns:
        One RunOutcome per spec, in the order of ``specs``.
    """
    specs = list(specs)
    size = batch_size if batch_size is not None else _auto_batch_size(specs)
    if size < 1:
        raise ValueError(f"batch_size: expected a positive number of runs, got {size}")
    n = workers if workers is not None else 1
    if n < 1:
        raise ValueError(f"workers: expected a positive number of processes, got {n}")
    if executor is None and n > 1:
        # enough batches to keep every process busy
        size = max(1, min(size, -(-len(specs) // n)))
    chunks = _chunks(specs, size)
    position = {id(s): i for i, s in enumerate(specs)}
    out: list[RunOutcome | None] = [None] * len(specs)
    bar = _progress(len(specs), progress)

    def done(chunk: list[RunSpec], outcomes: list[RunOutcome]) -> None:
        for s, o in zip(chunk, outcomes, strict=True):
            out[position[id(s)]] = o
        if bar is not None:
            bar.update(len(chunk))

    try:
        if executor is None and n == 1:
            for chunk in chunks:
                done(chunk, run_batch(chunk))
        elif executor is None:
            threads = max(1, (os.cpu_count() or 1) // n)
            with cf.ProcessPoolExecutor(max_workers=min(n, len(chunks) or 1)) as pool:
                _collect(pool, chunks, done, threads)
        else:
            _collect(executor, chunks, done, None)
    finally:
        if bar is not None:
            bar.close()
    return out  # type: ignore[return-value]


def _collect(executor: cf.Executor, chunks: list[list[RunSpec]], done: Any, threads: Any) -> None:
    futures = {executor.submit(run_batch, c, nthread=threads): c for c in chunks}
    for fut in cf.as_completed(futures):
        chunk = futures[fut]
        try:
            outcomes = fut.result()
        except Exception as e:  # the executor itself failed (e.g. a worker process died)
            outcomes = [_failed(s, e) for s in chunk]
        done(chunk, outcomes)


# --------------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------------


def run_meta(outcome: RunOutcome) -> dict[str, Any]:
    """The ``meta`` of a run's npz: resolved plant params, timing, controller, reference, seed."""
    spec = outcome.spec
    res = outcome.result
    sim_meta = dict(res.meta) if res is not None else {}
    meta: dict[str, Any] = {
        "id": spec.id,
        "scenario": spec.scenario,
        "params": sim_meta.get("params", spec.plant_params().to_meta()),
        "nominal_params": spec.nominal_params().to_meta(),
        "applied": spec.applied(),
        "timestep": sim_meta.get("timestep", spec.timestep_s),
        "control_dt": sim_meta.get("control_dt", spec.control_dt_s),
        "integrator": sim_meta.get("integrator", spec.integrator),
        "disturbances": sim_meta.get("disturbances", [d.to_meta() for d in spec.disturbances]),
        "controller": outcome.controller_info or spec.controller_meta(),
        "calibration": spec.calibration,
        "reference": spec.reference.to_meta(),
        "initial_q_rad": list(spec.initial_q_rad),
        "seed": spec.seed,
        "mc_sample": spec.mc_sample,
        "status": outcome.status,
        "reason": outcome.reason,
    }
    return _jsonable(meta)


def save_npz(outcome: RunOutcome, out_dir: str | Path) -> Path | None:
    """Write ``<id>.npz`` (arrays of :data:`ARRAY_NAMES` plus ``meta``, a JSON string).

    Returns:
        The path, or None for a failed run (it has no arrays).
    """
    res = outcome.result
    if res is None:
        return None
    path = Path(out_dir) / f"{outcome.id}.npz"
    arrays = {name: np.asarray(getattr(res, name), dtype=float) for name in ARRAY_NAMES}
    np.savez(path, **arrays, meta=np.array(json.dumps(run_meta(outcome))))
    return path


def summary(name: str, outcomes: Sequence[RunOutcome]) -> dict[str, Any]:
    """``{"scenario": name, "runs": [{"id", "controller", "reference", "overrides", "status",
    "reason", "metrics"}]}``."""
    runs = []
    for o in outcomes:
        s = o.spec
        entry: dict[str, Any] = {
            "id": s.id,
            "controller": s.controller_meta(),
            "reference": s.reference.to_meta(),
            "overrides": s.applied(),
            "status": o.status,
            "reason": o.reason,
            "metrics": o.metrics,
        }
        if s.mc_sample is not None:
            entry["mc_sample"] = s.mc_sample
        runs.append(entry)
    return _jsonable({"scenario": name, "runs": runs})


def write_summary(name: str, outcomes: Sequence[RunOutcome], out_dir: str | Path) -> Path:
    """Write ``summary.json`` into out_dir."""
    path = Path(out_dir) / "summary.json"
    path.write_text(json.dumps(summary(name, outcomes), indent=2) + "\n", encoding="utf-8")
    return path


# Columns of the terminal table: (header, metric key, format).
TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("rise_s", "rise_time_s", "{:.3f}"),
    ("settle_s", "settling_time_s", "{:.3f}"),
    ("overshoot_%", "overshoot_pct", "{:.1f}"),
    ("sse_deg", "steady_state_error_deg", "{:.3f}"),
    ("iae", "iae_rad_s", "{:.3f}"),
    ("peak_V", "peak_voltage_V", "{:.2f}"),
    ("tv_V", "voltage_tv_V", "{:.1f}"),
    ("defl_rad", "peak_deflection_rad", "{:.3f}"),
)


def format_table(outcomes: Sequence[RunOutcome]) -> str:
    """Plain aligned text: one row per run with id, status and the key metrics ('-' = None)."""
    header = ["id", "status"] + [h for h, _, _ in TABLE_COLUMNS]
    rows = [header]
    for o in outcomes:
        m = o.metrics or {}
        row = [o.id, o.status]
        for _, key, fmt in TABLE_COLUMNS:
            v = m.get(key)
            row.append("-" if v is None else fmt.format(v))
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = []
    for r in rows:
        cells = [r[0].ljust(widths[0]), r[1].ljust(widths[1])]
        cells += [c.rjust(w) for c, w in zip(r[2:], widths[2:], strict=True)]
        lines.append("  ".join(cells).rstrip())
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def write_outputs(
    name: str,
    outcomes: Sequence[RunOutcome],
    out_dir: str | Path,
    *,
    recording: bool = True,
    max_series_runs: int | None = None,
) -> Path:
    """Write ``<id>.npz`` per run, ``summary.json`` and (unless disabled) ``recording.rrd``.

    Args:
        max_series_runs: runs whose full time series the recording keeps (every run's metrics
            are kept); None: :data:`fjr_mj.recording.MAX_SERIES_RUNS`.

    Returns:
        The output folder (created when missing).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for o in outcomes:
        save_npz(o, out)
    write_summary(name, outcomes, out)
    if recording:
        from fjr_mj.recording import MAX_SERIES_RUNS, write_recording

        write_recording(
            out / "recording.rrd",
            [(o.id, o.result) for o in outcomes],
            scenario=name,
            metrics={o.id: o.metrics for o in outcomes},
            max_series_runs=MAX_SERIES_RUNS if max_series_runs is None else max_series_runs,
        )
    return out


def run_scenario(
    scenario: Any,
    *,
    out_dir: str | Path | None = None,
    workers: int | None = None,
    executor: cf.Executor | None = None,
    duration_s: float | None = None,
    recording: bool = True,
    progress: bool = True,
) -> list[RunOutcome]:
    """Load (a path or built-in name, or a parsed Scenario), expand, run, and optionally write.

    The Python face of ``fjr-mj run``: ``run_scenario("examples/step_pd", out_dir="out")``.

    Args:
        scenario: a file path, a built-in name, or a :class:`~fjr_mj.scenario.Scenario`.
        out_dir: where to write the outputs (None: write nothing).
        workers, executor, progress: as :func:`run_all`.
        duration_s: override the scenario's duration (later impacts are dropped).
        recording: write ``recording.rrd`` with the other outputs.

    Raises:
        ScenarioError: bad input (before anything runs).
    """
    from fjr_mj.scenario import Scenario, expand, load_scenario, with_duration

    scn = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if duration_s is not None:
        scn = with_duration(scn, duration_s)
    specs = expand(scn)
    outcomes = run_all(specs, executor=executor, workers=workers, progress=progress)
    if out_dir is not None:
        write_outputs(scn.resolved().name, outcomes, out_dir, recording=recording)
    return outcomes

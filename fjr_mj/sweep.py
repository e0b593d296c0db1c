"""Running the runs of a scenario: one at a time, in processes, or on any Executor; and the
files they produce (``summary.json``, ``<id>.npz``, the metrics table).

:func:`run_one` is a pure function of its :class:`~fjr_mj.scenario.RunSpec` (the plant, the
controller and the reference are built inside, the controller always with the nominal
parameters), so results do not depend on where it runs: :func:`run_all` in a
ProcessPoolExecutor returns exactly what a serial loop does. An exception inside a run becomes
a ``failed`` outcome with its reason; the other runs go on.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import sys
import threading
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fjr_mj.metrics import compute_metrics
from fjr_mj.scenario import RunSpec, _jsonable

__all__ = [
    "RunOutcome",
    "ARRAY_NAMES",
    "run_one",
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

# MuJoCo's mjcb_passive (the friction hook) is one global per process: while one thread's run
# has it installed, compiling a model in another thread fails ("engine error: Python exception
# raised"). Runs in threads of one process therefore take turns (they would serialise on the
# GIL anyway, DESIGN §7); processes are what parallelises.
_PROCESS_LOCK = threading.Lock()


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
    """Simulate one run and compute its metrics; never raises for a problem inside the run.

    Returns:
        A RunOutcome; ``failed`` with the exception's type and message as reason when building
        or running raised.
    """
    from fjr_mj.controllers.registry import CONTROLLERS
    from fjr_mj.simulator import Impact, RunStatus, simulate

    t0 = time.perf_counter()
    info: dict[str, Any] | None = None
    try:
        plant = spec.plant_params()
        nominal = spec.nominal_params()
        if spec.controller_type not in CONTROLLERS:
            raise KeyError(f"controller type {spec.controller_type!r} is not registered")
        with _PROCESS_LOCK:
            ctrl = CONTROLLERS[spec.controller_type].build(
                nominal, spec.controller_settings, spec.control_dt_s
            )
            info = _jsonable(ctrl.info())
            res = _simulate(simulate, Impact, spec, plant, ctrl)
            # again after the run: controllers that design lazily (one H-inf design per
            # set-point) only know their designs once they have been called
            info = _jsonable(ctrl.info())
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
        return RunOutcome(
            spec=spec,
            status=COMPLETED if completed else DIVERGED,
            reason=res.reason,
            metrics=metrics,
            result=res,
            controller_info=info,
            wall_s=time.perf_counter() - t0,
        )
    except Exception as e:  # one failing run must not lose the others
        return RunOutcome(
            spec=spec,
            status=FAILED,
            reason=f"{type(e).__name__}: {e}",
            metrics=None,
            result=None,
            controller_info=info,
            traceback=traceback.format_exc(),
            wall_s=time.perf_counter() - t0,
        )


def _simulate(simulate: Any, impact: type, spec: RunSpec, plant: Any, ctrl: Any) -> Any:
    return simulate(
        plant,
        ctrl,
        spec.reference,
        duration_s=spec.duration_s,
        timestep_s=spec.timestep_s,
        control_dt_s=spec.control_dt_s,
        integrator=spec.integrator,
        initial_q=np.array(spec.initial_q_rad),
        disturbances=tuple(
            impact(link=d.link, at_s=d.at_s, torque_Nm=d.torque_Nm, duration_s=d.duration_s)
            for d in spec.disturbances
        ),
    )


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
) -> list[RunOutcome]:
    """Run every spec; outcomes in spec order, identical whichever way they ran.

    Args:
        specs: the runs (from :func:`fjr_mj.scenario.expand`).
        executor: any ``concurrent.futures.Executor`` (processes, threads, a cluster's); used
            as is and not shut down. None: a ProcessPoolExecutor with ``workers`` processes.
        workers: processes when no executor is given (default ``os.cpu_count()``, capped at the
            number of runs); 1 runs serially in this process.
        progress: a tqdm bar on stderr (only on a TTY and for 4 or more runs).

    Returns:
        One RunOutcome per spec, in the order of ``specs``.
    """
    specs = list(specs)
    bar = _progress(len(specs), progress)
    try:
        if executor is None:
            n = workers if workers is not None else (os.cpu_count() or 1)
            if n < 1:
                raise ValueError(f"workers: expected a positive number of processes, got {n}")
            n = min(n, max(1, len(specs)))
            if n == 1:
                out = []
                for s in specs:
                    out.append(run_one(s))
                    if bar is not None:
                        bar.update()
                return out
            with cf.ProcessPoolExecutor(max_workers=n) as pool:
                return _collect(pool, specs, bar)
        return _collect(executor, specs, bar)
    finally:
        if bar is not None:
            bar.close()


def _collect(executor: cf.Executor, specs: list[RunSpec], bar: Any) -> list[RunOutcome]:
    futures = {executor.submit(run_one, s): i for i, s in enumerate(specs)}
    out: list[RunOutcome | None] = [None] * len(specs)
    for fut in cf.as_completed(futures):
        i = futures[fut]
        try:
            out[i] = fut.result()
        except Exception as e:  # the executor itself failed (e.g. a worker process died)
            out[i] = RunOutcome(
                spec=specs[i],
                status=FAILED,
                reason=f"{type(e).__name__}: {e}",
                metrics=None,
                result=None,
                controller_info=None,
                traceback=traceback.format_exc(),
            )
        if bar is not None:
            bar.update()
    return out  # type: ignore[return-value]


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
    name: str, outcomes: Sequence[RunOutcome], out_dir: str | Path, *, recording: bool = True
) -> Path:
    """Write ``<id>.npz`` per run, ``summary.json`` and (unless disabled) ``recording.rrd``.

    Returns:
        The output folder (created when missing).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for o in outcomes:
        save_npz(o, out)
    write_summary(name, outcomes, out)
    if recording:
        from fjr_mj.recording import write_recording

        write_recording(out / "recording.rrd", [(o.id, o.result) for o in outcomes], scenario=name)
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

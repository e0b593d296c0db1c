"""Running the runs of a scenario as batches, and the files they produce (``summary.json``,
``<id>.npz``, ``errors.log``, the metrics table).

The runs that share one model structure (link count, timestep, control period, integrator,
duration) step together in a :class:`~fjr_mj.simulator.BatchSimulator`: each with its own plant
parameters, initial state, reference and impacts, every distinct controller (type and settings;
always designed on the nominal model) evaluated once per control step for all of its runs.
:func:`run_batch` is a pure function of its :class:`~fjr_mj.scenario.RunSpec` list, so results
do not depend on how runs are grouped or where a batch runs: in this process, in a
:class:`~fjr_mj.pool.WorkerPool` of processes, or on any Executor (a Dask cluster's included).
An exception inside a run becomes a ``failed`` outcome with its reason; the other runs go on (a
batch whose controller raises is rerun one run at a time, so that only the run that raised
fails). A batch whose worker dies, or whose task raises, is retried once run by run.

:func:`run_sweep` (``fjr-mj run``) writes each batch's runs as soon as the batch finishes and
keeps only their summary entries, so memory is bounded by one batch per worker whatever the
sweep's size; it stops cleanly on SIGINT or SIGTERM and resumes by run hash
(:mod:`fjr_mj.runhash`, :mod:`fjr_mj.outdir`).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import io
import itertools
import json
import multiprocessing
import signal
import sys
import threading
import time
import traceback
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fjr_mj.calibration import CALIBRATION_FILE
from fjr_mj.metrics import compute_metrics
from fjr_mj.outdir import (
    OutputFolder,
    OutputWriteError,
    atomic_path,
    atomic_write,
    atomic_write_text,
    commit_staged,
    stage_write,
)
from fjr_mj.pool import release_memory, usable_cpus
from fjr_mj.recording import NpzRun
from fjr_mj.resume import rebuilder
from fjr_mj.runhash import run_hash, scenario_hash
from fjr_mj.scenario import RunSpec
from fjr_mj.scenario import jsonable as _jsonable
from fjr_mj.simulator import steps_per_control

__all__ = [
    "RunOutcome",
    "RunRecord",
    "SweepResult",
    "Interrupted",
    "ARRAY_NAMES",
    "COMPLETED",
    "DIVERGED",
    "FAILED",
    "NOT_RUN",
    "run_one",
    "outcome_of",
    "run_batch",
    "run_batch_staged",
    "StagedNpz",
    "batch_key",
    "default_workers",
    "iter_chunks",
    "run_all",
    "run_meta",
    "save_npz",
    "npz_path",
    "load_npz_result",
    "summary",
    "write_summary",
    "format_table",
    "write_outputs",
    "estimate_bytes",
    "run_sweep",
    "CALIBRATION_FILE",
]

#: Arrays of ``<id>.npz`` besides ``meta`` (``t`` is (N,), the others (N, n_links)): those
#: its reader, :class:`fjr_mj.recording.NpzRun`, reads.
ARRAY_NAMES = NpzRun.ARRAYS

COMPLETED, DIVERGED, FAILED, NOT_RUN = "completed", "diverged", "failed", "not run"


@dataclass(frozen=True)
class RunOutcome:
    """What one run gave.

    Attributes:
        spec: the run.
        status: ``completed``, ``diverged`` (a result: the loop blew up), ``failed`` (an
            exception inside the run: a bug or an unforeseen input) or ``not run`` (it never
            ran: the sweep stopped, or the executor broke before it).
        reason: why it diverged, failed or did not run (None when completed).
        metrics: :func:`fjr_mj.metrics.compute_metrics` (None when failed or not run).
        result: the :class:`~fjr_mj.simulator.SimResult` (None when failed or not run).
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


def _build_batch(
    specs: list[RunSpec], out: list[RunOutcome | None], designs: Any
) -> tuple[dict[Any, Any], list[Any], list[int]]:
    """The controllers (one per :func:`_controller_key`), the plants and the indices of the
    runs that can start; a run that cannot gets its ``failed`` outcome in ``out``."""
    from fjr_mj.controllers.registry import CONTROLLERS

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
                    ctrls[key] = CONTROLLERS[spec.controller_type].build_shared(
                        spec.nominal_params(), spec.controller_settings, spec.control_dt_s,
                        designs,
                    )
                except Exception as e:
                    build_errors[key] = e
                    raise
        except Exception as e:  # this run cannot start; the others go on
            out[i] = _failed(spec, e)
            continue
        plants.append(plant)
        live.append(i)
    return ctrls, plants, live


def run_batch(
    specs: Sequence[RunSpec], *, nthread: int | None = None, designs: Any = None
) -> list[RunOutcome]:
    """Simulate runs that share :func:`batch_key` as one batch, and compute their metrics.

    Never raises for a problem inside a run: a plant or controller that cannot be built fails
    the runs that need it, and a batch whose stepping raises (a controller's exception) is run
    again one run at a time, so that only the run that raised is ``failed``.

    Args:
        specs: runs with one :func:`batch_key`.
        nthread: the batch's threads (default: one per CPU, at most one per run).
        designs: solved set-point designs to use and extend
            (:class:`~fjr_mj.controllers.designs.DesignCache`; None: the batch's own).

    Returns:
        One RunOutcome per spec, in order.
    """
    from fjr_mj.simulator import BatchSimulator

    specs = list(specs)
    if not specs:
        return []
    keys = {batch_key(s) for s in specs}
    if len(keys) != 1:
        raise ValueError(f"run_batch: runs of different structures {sorted(map(str, keys))}")
    t0 = time.perf_counter()
    out: list[RunOutcome | None] = [None] * len(specs)
    ctrls, plants, live = _build_batch(specs, out, designs)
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
            # once per distinct controller, not per run (an fl_hinf info bisects Riccati
            # solves: ~0.1 s, more than a short run's stepping)
            infos = {id(c): _jsonable(c.info()) for c in {id(c): c for c in controllers}.values()}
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
            settings=spec.metric_settings,
            impacts=spec.disturbances,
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


def outcome_of(spec: RunSpec, result: Any) -> RunOutcome:
    """What a sweep records of a finished simulation's ``result`` (status, reason, metrics):
    :func:`run_batch`'s own step, also how ``--resume`` rebuilds a lost journal entry from a
    verified npz (:mod:`fjr_mj.resume`)."""
    return _outcome(spec, result, None, 0.0)


def _impacts(spec: RunSpec) -> tuple[Any, ...]:
    from fjr_mj.simulator import Impact, Load

    return tuple(
        d
        if isinstance(d, Load)
        else Impact(link=d.link, at_s=d.at_s, torque_Nm=d.torque_Nm, duration_s=d.duration_s)
        for d in spec.disturbances
    )


def _not_run(spec: RunSpec, reason: str) -> RunOutcome:
    return RunOutcome(spec, NOT_RUN, reason, None, None, None)


def _chunks(specs: Sequence[RunSpec], size: int) -> list[list[RunSpec]]:
    """Runs grouped by :func:`batch_key` (first-seen order), each group cut into chunks."""
    groups: dict[Any, list[RunSpec]] = {}
    for s in specs:
        groups.setdefault(batch_key(s), []).append(s)
    out = []
    for g in groups.values():
        out.extend(g[i : i + size] for i in range(0, len(g), size))
    return out


#: Bytes of logged arrays one batch may hold while it runs (bounds a chunk's size).
BATCH_LOG_BYTES = 64 * 2**20
#: Physics steps (runs x steps per run x links) of one batch at most by default: a batch in
#: progress when a sweep is interrupted is lost, so this bounds the work lost (2^21 steps:
#: about 11 s of the single link on one core, 256 runs of 4 s at 0.5 ms).
BATCH_STEPS = 2**21
#: Runs per batch at most by default. Larger batches share each control step's Python (a
#: fixed cost per call, ~0.3 ms for fl_hinf whether it serves 64 rows or 256) and the thread
#: pool's wake-up among more runs. Measured on 2 cores: fl_hinf costs 5.0, 2.7, 1.4 and 1.2 µs
#: per run and control step in batches of 64, 128, 256 and 512; a pd Monte Carlo's time per run
#: is ~9 % lower at 128 than at 64 and ~2 % lower again at 256. A batch holds its runs' arrays
#: until it is written (~0.4 MB per 4 s run of one link), hence no more than 256.
MAX_BATCH_RUNS = 256


def _auto_batch_size(specs: Sequence[RunSpec]) -> int:
    """Runs per batch: at most :data:`MAX_BATCH_RUNS`, few enough that one batch's physics
    steps stay within :data:`BATCH_STEPS` and its logs near :data:`BATCH_LOG_BYTES`."""
    if not specs:
        return 1
    s = specs[0]
    samples = max(1, round(s.duration_s / s.control_dt_s))
    per_run = samples * 5 * s.n_links * 8  # positions, speeds (2n each) and commands (n)
    steps = samples * steps_per_control(s.timestep_s, s.control_dt_s)
    by_steps = max(1, BATCH_STEPS // (steps * s.n_links))
    return int(max(1, min(len(specs), MAX_BATCH_RUNS, by_steps, BATCH_LOG_BYTES // per_run)))


#: Physics steps (runs x steps per run x links) from which a sweep runs in a pool of worker
#: processes by default (:func:`default_workers`): 2^19 steps, about 2.6 s of the single link
#: on one core. Below it the pool's start (~20-30 ms) and a batch's pickling back cost about
#: what they save; measured on 2 cores for pd runs of 4 s: 32 runs 1.25 s in one process vs
#: 1.27 s in two, 64 runs 2.19 s vs 1.98 s.
POOL_MIN_STEPS = 2**19


def default_workers(specs: Sequence[RunSpec], cpus: int | None = None) -> int:
    """Worker processes for a sweep when none are asked for: one per CPU (each stepping its
    batches on one thread) for a sweep of at least :data:`POOL_MIN_STEPS` physics steps and
    two runs, else 1 (every batch in this process, on one thread per CPU).

    Processes beat threads here because a batch's Python (the controller, the bookkeeping of
    each control step, and each run's model, metrics and files) runs on one core at a time in
    one process, while the physics waits: in a pool, one worker's Python overlaps the other's
    physics. docs/design.md, section 'Worker processes', has the measurements.

    Only where workers are forked (Linux up to Python 3.13): a worker started by ``spawn`` or
    ``forkserver`` (macOS, Windows, Linux from 3.14) costs a fresh interpreter and imports the
    caller's ``__main__`` again, so a script that starts a sweep without an ``if __name__ ==
    "__main__":`` guard would start it again in every worker. There the default is 1; ask for
    ``workers`` (``--workers N``) explicitly.
    """
    cpus = usable_cpus() if cpus is None else int(cpus)
    if cpus < 2 or len(specs) < 2 or multiprocessing.get_start_method() != "fork":
        return 1
    steps = sum(
        round(s.duration_s / s.control_dt_s)
        * steps_per_control(s.timestep_s, s.control_dt_s)
        * s.n_links
        for s in specs
    )
    return min(cpus, len(specs)) if steps >= POOL_MIN_STEPS else 1


def _plan(specs: Sequence[RunSpec], batch_size: int | None, parallel: int) -> list[list[RunSpec]]:
    size = batch_size if batch_size is not None else _auto_batch_size(specs)
    if size < 1:
        raise ValueError(f"batch_size: expected a positive number of runs, got {size}")
    if batch_size is None and parallel > 1 and specs:
        # whole rounds of equal batches: every worker busy, and none left with a longer
        # last batch while the others wait (1000 runs on 2 workers: 4 x 250, not
        # 3 x 256 + 232)
        rounds = -(-len(specs) // (size * parallel))
        size = max(1, -(-len(specs) // (rounds * parallel)))
    return _chunks(specs, size)


def _own(chunk: list[RunSpec], outcomes: list[RunOutcome]) -> list[RunOutcome]:
    """Outcomes that came back from another process, pointed at this process's specs."""
    if len(outcomes) != len(chunk):
        raise RuntimeError(f"a batch of {len(chunk)} runs gave {len(outcomes)} outcomes")
    return [
        o if o.spec is s else dataclasses.replace(o, spec=s)
        for s, o in zip(chunk, outcomes, strict=True)
    ]


def _retry(
    chunk: list[RunSpec], attempt: int, reason: str, tb: str | None
) -> tuple[list[list[RunSpec]], list[RunOutcome]]:
    """A task that died or raised: its runs again one by one (first time), else failed."""
    if attempt == 1:
        return [[s] for s in chunk], []
    why = f"{reason} (also when retried alone)"
    return [], [
        RunOutcome(s, FAILED, why, None, None, None, traceback=tb or f"{why}\n") for s in chunk
    ]


def iter_chunks(
    specs: Sequence[RunSpec],
    *,
    executor: cf.Executor | None = None,
    workers: int | None = None,
    batch_size: int | None = None,
    nthread: int | None = None,
    stage: tuple[str | Path, Mapping[str, str]] | None = None,
    designs: Any = None,
) -> Iterator[list[RunOutcome]]:
    """Run every spec as batches; yield each batch's outcomes as it finishes (any order).

    Close the generator (``contextlib.closing``) to stop early: the local worker processes
    are killed and an executor's pending tasks cancelled.

    Args:
        specs: the runs (from :func:`fjr_mj.scenario.expand`).
        executor: any ``concurrent.futures.Executor`` (threads, processes, a Dask client's
            ``get_executor()``); each task is one batch (:func:`run_batch`). Used as is and not
            shut down. A task that raises is retried once run by run; a broken executor's
            runs are ``not run``.
        workers: without an executor: 1: every batch in this process; N > 1: a
            :class:`~fjr_mj.pool.WorkerPool` of N processes (a dead worker costs the batch it
            held, retried once run by run); None: :func:`default_workers` (1 when ``nthread``
            is given). With an executor: how many tasks it runs at once (sizes the batches;
            None: 1).
        batch_size: runs per batch (default: see :func:`_auto_batch_size`, and at most an
            equal share per worker).
        nthread: threads per batch (default: one per CPU in this process, CPUs / N in a pool
            of N, the worker's choice on an executor).
        stage: ``(out_dir, {run id: hash})``: in a local pool, the workers write
            their runs' npz files into ``out_dir`` under temporary names
            (:func:`run_batch_staged`); elsewhere ignored.
        designs: for the batches run in this process, as :func:`run_batch` (other processes
            solve their own).
    """
    specs = list(specs)
    if workers is not None:
        n = workers
    elif executor is None and nthread is None:
        n = default_workers(specs)
    else:
        n = 1
    if n < 1:
        raise ValueError(f"workers: expected a positive number of processes, got {n}")
    chunks = _plan(specs, batch_size, n)
    if not chunks:
        return
    if executor is not None:
        yield from _on_executor(executor, chunks, nthread)
    elif n == 1:
        for chunk in chunks:
            yield run_batch(chunk, nthread=nthread, designs=designs)
    else:
        threads = nthread if nthread is not None else max(1, usable_cpus() // n)
        yield from _on_pool(min(n, len(chunks)), chunks, threads, stage)


def _on_pool(
    n: int,
    chunks: list[list[RunSpec]],
    threads: int,
    stage: tuple[str | Path, Mapping[str, str]] | None = None,
) -> Iterator[list[RunOutcome]]:
    from fjr_mj.pool import WorkerDied, WorkerPool

    tasks: dict[int, tuple[list[RunSpec], int]] = {}
    keys = itertools.count()
    with WorkerPool(n) as pool:

        def submit(chunk: list[RunSpec], attempt: int) -> None:
            key = next(keys)
            tasks[key] = (chunk, attempt)
            if stage is None:
                pool.submit(key, run_batch, chunk, nthread=threads)
            else:
                out_dir, hashes = stage
                own = [hashes[s.id] for s in chunk]
                pool.submit(key, run_batch_staged, chunk, str(out_dir), own, nthread=threads)

        for c in chunks:
            submit(c, 1)
        for key, ok, value in pool.results():
            chunk, attempt = tasks.pop(key)  # type: ignore[arg-type]
            if ok:
                outcomes = _own(chunk, value)
                del value  # hold no batch while the next one runs
                yield outcomes
                del outcomes
                continue
            tb = None if isinstance(value, WorkerDied) else getattr(value, "traceback", None)
            again, failed = _retry(chunk, attempt, str(value), tb)
            for c in again:
                submit(c, attempt + 1)
            if failed:
                yield failed


def _on_executor(
    executor: cf.Executor, chunks: list[list[RunSpec]], nthread: int | None
) -> Iterator[list[RunOutcome]]:
    futures: dict[cf.Future, tuple[list[RunSpec], int]] = {}

    def submit(chunk: list[RunSpec], attempt: int) -> None:
        futures[executor.submit(run_batch, chunk, nthread=nthread)] = (chunk, attempt)

    try:
        for c in chunks:
            submit(c, 1)
        while futures:
            done, _ = cf.wait(list(futures), return_when=cf.FIRST_COMPLETED)
            for fut in done:
                chunk, attempt = futures.pop(fut)
                try:
                    outcomes = _own(chunk, fut.result())
                except (cf.CancelledError, cf.BrokenExecutor) as e:
                    why = f"not run: the executor stopped ({type(e).__name__}: {e})"
                    outcomes = [_not_run(s, why) for s in chunk]
                except Exception as e:  # the task itself failed (e.g. Dask's KilledWorker)
                    tb = "".join(traceback.format_exception(type(e), e, e.__traceback__))
                    again, outcomes = _retry(chunk, attempt, f"{type(e).__name__}: {e}", tb)
                    for c in again:
                        submit(c, attempt + 1)
                del fut
                if outcomes:
                    yield outcomes
                del outcomes  # hold no batch while the next one runs
            del done
    finally:
        for fut in futures:
            fut.cancel()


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
    nthread: int | None = None,
    designs: Any = None,
) -> list[RunOutcome]:
    """Run every spec as batches and keep every outcome (arrays included) in memory.

    For a sweep of any size written to a folder, use :func:`run_sweep`, which writes each
    batch as it finishes and keeps only the summary.

    Args:
        specs, executor, workers, batch_size, nthread, designs: as :func:`iter_chunks`.
        progress: a tqdm bar on stderr (only on a TTY and for 4 or more runs).

    Returns:
        One RunOutcome per spec, in the order of ``specs``, identical whichever way they ran.
    """
    specs = list(specs)
    position = {id(s): i for i, s in enumerate(specs)}
    out: list[RunOutcome | None] = [None] * len(specs)
    bar = _progress(len(specs), progress)
    try:
        gen = iter_chunks(
            specs, executor=executor, workers=workers, batch_size=batch_size, nthread=nthread,
            designs=designs,
        )  # fmt: skip
        with contextlib.closing(gen):
            for outcomes in gen:
                for o in outcomes:
                    out[position[id(o.spec)]] = o
                if bar is not None:
                    bar.update(len(outcomes))
    finally:
        if bar is not None:
            bar.close()
    return out  # type: ignore[return-value]


# --------------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------------


def run_meta(outcome: Any, hash_: str | None = None) -> dict[str, Any]:
    """The ``meta`` of a run's npz: resolved plant params, timing, controller, reference, seed,
    and the run's content hash (:func:`fjr_mj.runhash.run_hash`; ``hash_`` when the caller
    already computed it)."""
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
        "metrics": spec.metric_settings.to_meta(),
        "reference": spec.reference.to_meta(),
        "initial_q_rad": list(spec.initial_q_rad),
        "seed": spec.seed,
        "mc_sample": spec.mc_sample,
        "status": outcome.status,
        "reason": outcome.reason,
        "run_hash": run_hash(spec) if hash_ is None else hash_,
    }
    return _jsonable(meta)


def save_npz(outcome: RunOutcome, out_dir: str | Path, hash_: str | None = None) -> Path | None:
    """Write ``<id>.npz`` atomically (arrays of :data:`ARRAY_NAMES` plus ``meta``, a JSON
    string): a temporary file in ``out_dir``, renamed when complete. ``hash_``: the run's
    hash, when the caller already has it.

    Returns:
        The path, or None for a run without arrays (failed or not run).

    Raises:
        OutputWriteError: the write failed (nothing is left under the final name).
    """
    res = outcome.result
    if res is None:
        return None
    buf = _npz_buffer(outcome, hash_)
    return atomic_write(npz_path(out_dir, outcome.id), lambda f: f.write(buf.getbuffer()))


def npz_path(out_dir: str | Path, run_id: str) -> Path:
    """Where run ``run_id``'s npz goes in ``out_dir``."""
    return Path(out_dir) / f"{run_id}.npz"


def _npz_buffer(outcome: RunOutcome, hash_: str | None) -> io.BytesIO:
    res = outcome.result
    arrays = {name: np.asarray(getattr(res, name), dtype=float) for name in ARRAY_NAMES}
    meta = np.array(json.dumps(run_meta(outcome, hash_)))
    # zipfile seeks back over every member's header: in memory, then one write (~4x cheaper
    # than np.savez into the file itself; an npz is a few hundred kB)
    buf = io.BytesIO()
    np.savez(buf, **arrays, meta=meta)
    return buf


@dataclass(frozen=True)
class StagedNpz:
    """The ``result`` of an outcome whose npz a worker process already wrote, under a
    temporary name (``path``) in the output folder: the sweep renames it into place when it
    records the run, so that a run's npz appears together with its journal line."""

    path: str


def run_batch_staged(
    specs: Sequence[RunSpec], out_dir: str, hashes: Sequence[str], *, nthread: int | None = None
) -> list[RunOutcome]:
    """:func:`run_batch`, then each run's npz written here, in the worker, under a temporary
    name in ``out_dir`` (its outcome's ``result`` becomes a :class:`StagedNpz`): the arrays
    never travel back to the parent, and the writing of a worker's batch overlaps the others'
    stepping. ``hashes``: the runs' hashes, in order.

    A write that fails (a full disk) stops the staging: that run and the ones after it come
    back with their arrays, for the parent to write and to report the failure as its own.
    """
    outcomes = run_batch(specs, nthread=nthread)
    staged: list[RunOutcome] = []
    for i, (o, h) in enumerate(zip(outcomes, hashes, strict=True)):
        if o.result is None:
            staged.append(o)
            continue
        buf = _npz_buffer(o, h)
        try:
            tmp = stage_write(npz_path(out_dir, o.id), lambda f, b=buf: f.write(b.getbuffer()))
        except OutputWriteError:
            return staged + outcomes[i:]
        staged.append(dataclasses.replace(o, result=StagedNpz(str(tmp))))
    return staged


def load_npz_result(path: str | Path) -> Any:
    """A result-like view of ``<id>.npz`` (``t``, ``q_link``, ..., ``meta``), read lazily:
    :class:`fjr_mj.recording.NpzRun`."""
    from fjr_mj.recording import load_run

    return load_run(path)


def _entry(item: Any) -> dict[str, Any]:
    s = item.spec
    entry: dict[str, Any] = {
        "id": s.id,
        "controller": s.controller_meta(),
        "reference": s.reference.to_meta(),
        "overrides": s.applied(),
        "status": item.status,
        "reason": item.reason,
        "metrics": item.metrics,
    }
    if s.mc_sample is not None:
        entry["mc_sample"] = s.mc_sample
    return entry


def summary(name: str, outcomes: Sequence[Any]) -> dict[str, Any]:
    """``{"scenario": name, "runs": [{"id", "controller", "reference", "overrides", "status",
    "reason", "metrics"}]}`` of RunOutcomes or RunRecords."""
    return _jsonable({"scenario": name, "runs": [_entry(o) for o in outcomes]})


def _entry_text(item: Any) -> str:
    """One run's entry of :func:`summary` as JSON text, indented to its depth in the file."""
    text = json.dumps(_jsonable(_entry(item)), indent=2)
    return "    " + text.replace("\n", "\n    ")


def _summary_from_entries(name: str, entries: Sequence[str]) -> str:
    """The text of ``summary.json`` (``json.dumps(summary(...), indent=2)``) from the runs'
    :func:`_entry_text`, so that a sweep rewriting it formats each run once."""
    head = '{\n  "scenario": ' + json.dumps(_jsonable(name)) + ',\n  "runs": '
    if not entries:
        return head + "[]\n}\n"
    return head + "[\n" + ",\n".join(entries) + "\n  ]\n}\n"


def write_summary(name: str, outcomes: Sequence[Any], out_dir: str | Path) -> Path:
    """Write ``summary.json`` into out_dir (atomically)."""
    text = _summary_from_entries(name, [_entry_text(o) for o in outcomes])
    return atomic_write_text(Path(out_dir) / "summary.json", text)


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
    ("resid_deg", "residual_max_deg", "{:.3f}"),
    ("settled", "settled", "{}"),
)
#: Characters of a reason shown in the table (the summary keeps it whole).
REASON_WIDTH = 72


def _one_line(text: str, width: int = REASON_WIDTH) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= width else text[: width - 3] + "..."


def format_table(outcomes: Sequence[Any]) -> str:
    """Plain aligned text: one row per run with id, status, the key metrics ('-' = None) and,
    where any run has one, a one-line reason."""
    header = ["id", "status"] + [h for h, _, _ in TABLE_COLUMNS]
    with_reason = any(o.reason for o in outcomes)
    if with_reason:
        header.append("reason")
    rows = [header]
    for o in outcomes:
        m = o.metrics or {}
        row = [o.id, o.status]
        for _, key, fmt in TABLE_COLUMNS:
            v = m.get(key)
            if isinstance(v, bool):
                v = "yes" if v else "no"
            row.append("-" if v is None else fmt.format(v))
        if with_reason:
            row.append(_one_line(o.reason) if o.reason else "")
        rows.append(row)
    n_num = len(TABLE_COLUMNS)
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = []
    for r in rows:
        cells = [r[0].ljust(widths[0]), r[1].ljust(widths[1])]
        cells += [c.rjust(w) for c, w in zip(r[2 : 2 + n_num], widths[2 : 2 + n_num], strict=True)]
        cells += r[2 + n_num :]
        lines.append("  ".join(cells).rstrip())
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _write_recording(
    path: Path,
    name: str,
    runs: Sequence[tuple[str, Any]],
    *,
    metrics: dict[str, Any] | None = None,
    max_series_runs: int | None = None,
) -> Path:
    """recording.rrd, atomically: every run's metrics, the series of at most
    ``max_series_runs`` runs (None: :data:`fjr_mj.recording.MAX_SERIES_RUNS`)."""
    from fjr_mj.recording import MAX_SERIES_RUNS, write_recording

    limit = MAX_SERIES_RUNS if max_series_runs is None else max_series_runs
    with atomic_path(path) as tmp:
        write_recording(tmp, runs, scenario=name, metrics=metrics, max_series_runs=limit)
    return path


def write_outputs(
    name: str,
    outcomes: Sequence[RunOutcome],
    out_dir: str | Path,
    *,
    recording: bool = True,
    max_series_runs: int | None = None,
) -> Path:
    """Write ``<id>.npz`` per run, ``summary.json`` and (unless disabled) ``recording.rrd``,
    each atomically, from outcomes held in memory (:func:`run_sweep` streams instead).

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
        _write_recording(
            out / "recording.rrd",
            name,
            [(o.id, o.result) for o in outcomes],
            metrics={o.id: o.metrics for o in outcomes},
            max_series_runs=max_series_runs,
        )
    return out


def errors_log(failures: dict[str, list[str]]) -> str:
    """``errors.log``: each distinct failure once (its traceback), with the runs it hit."""
    parts = []
    for tb, ids in failures.items():
        head = tb.strip().splitlines()[-1] if tb.strip() else "?"
        shown = ", ".join(ids[:20]) + (f", ... ({len(ids) - 20} more)" if len(ids) > 20 else "")
        parts.append(f"=== {head}\nruns ({len(ids)}): {shown}\n\n{tb.rstrip()}\n")
    return "\n".join(parts)


#: Bytes of recording.rrd per byte of a run's npz arrays (measured: about 4.8 with every run's
#: series and its 3-D drawing at 50 Hz).
RECORDING_FACTOR = 5


def estimate_bytes(specs: Sequence[RunSpec], *, recording: bool = True) -> int:
    """A generous estimate of what the outputs of ``specs`` take on disk: per run, its
    samples × arrays of float64 plus meta (the npz), a summary entry, and
    :data:`RECORDING_FACTOR` times its arrays for the recording."""
    total = 0
    for s in specs:
        samples = round(s.duration_s / s.control_dt_s) + 1
        arrays = 8 * samples * (1 + (len(ARRAY_NAMES) - 1) * s.n_links)
        npz = arrays + 16_384  # meta JSON, zip headers
        total += npz + 4_096 + (RECORDING_FACTOR * arrays if recording else 0)
    return total + 1_000_000


# --------------------------------------------------------------------------------------------
# Streaming sweeps: written as they finish, interruptible, resumable
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunRecord:
    """What the summary keeps of a run once its arrays are on disk."""

    spec: RunSpec
    status: str
    reason: str | None
    metrics: dict[str, Any] | None
    hash: str

    @property
    def id(self) -> str:
        return self.spec.id

    @property
    def failed(self) -> bool:
        return self.status == FAILED

    def journal_entry(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "hash": self.hash,
            "status": self.status,
            "reason": self.reason,
            "metrics": self.metrics,
        }


class Interrupted(KeyboardInterrupt):
    """A sweep stopped by SIGINT or SIGTERM; ``exit_status`` is 128 + the signal number."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(signal.Signals(signum).name)

    @property
    def exit_status(self) -> int:
        return 128 + self.signum


class _StopSignals:
    """SIGINT and SIGTERM raise :class:`Interrupted` in the main thread, once; inside
    :meth:`deferred` (while a finished batch is written) the raise waits for the block's end."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.signum: int | None = None
        self._raised = False
        self._depth = 0
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _StopSignals:
        if self.enabled:
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            return  # one stop is enough; the cleanup is short
        self.signum = signum
        if self._depth == 0:
            self._raised = True
            raise Interrupted(signum)

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
        if self._depth == 0 and self.signum is not None and not self._raised:
            self._raised = True
            raise Interrupted(self.signum)


@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        records: one RunRecord per spec, in order (``not run`` for those it did not reach).
        state: ``done``; ``interrupted`` (``signum`` says by what); ``write_failed`` (writing
            into the folder failed, ``error`` says how); ``executor_failed`` (the executor
            broke: some runs are ``not run``).
        kept: runs kept from the folder (``resume``) rather than simulated.
        simulated: runs simulated this time (finished ones).
        out_dir: the folder.
        wall_s: seconds.
    """

    records: list[RunRecord]
    state: str
    out_dir: Path
    kept: int = 0
    simulated: int = 0
    signum: int | None = None
    error: str | None = None
    wall_s: float = 0.0
    failures: dict[str, list[str]] = field(default_factory=dict)

    @property
    def exit_status(self) -> int:
        """0 when every run completed or diverged, 128 + signal when interrupted, 1 when a run
        failed, a write failed or runs were left unrun."""
        if self.state == "interrupted" and self.signum is not None:
            return 128 + self.signum
        if self.state != "done" or any(r.status in (FAILED, NOT_RUN) for r in self.records):
            return 1
        return 0


#: Seconds between rewrites of summary.json while a sweep runs (at least; longer when one
#: rewrite takes more than SUMMARY_SHARE of that), and once at its end.
SUMMARY_INTERVAL_S = 1.0
SUMMARY_SHARE = 0.05


class _Writer:
    """Writes each finished batch into the folder, keeps the summary entries."""

    def __init__(
        self, folder: OutputFolder, name: str, specs: list[RunSpec], hashes: list[str],
        kept: dict[str, dict[str, Any]],
    ) -> None:  # fmt: skip
        self.folder, self.name = folder, name
        self.position = {id(s): i for i, s in enumerate(specs)}
        self.records: list[RunRecord] = []
        for s, h in zip(specs, hashes, strict=True):
            e = kept.get(s.id)
            if e is not None:
                self.records.append(RunRecord(s, e["status"], e.get("reason"), e.get("metrics"), h))
            else:
                self.records.append(RunRecord(s, NOT_RUN, "not run yet", None, h))
        self.failures: dict[str, list[str]] = {}
        self.simulated = 0
        self._last_flush = 0.0
        self._interval = SUMMARY_INTERVAL_S
        # each run's summary entry, as text: a rewrite of summary.json joins them
        self._texts: list[str | None] = [None] * len(self.records)

    def _set(self, i: int, rec: RunRecord) -> None:
        self.records[i] = rec
        self._texts[i] = None

    def add(self, outcomes: Sequence[RunOutcome]) -> None:
        for o in outcomes:
            i = self.position[id(o.spec)]
            if isinstance(o.result, StagedNpz):
                commit_staged(o.result.path, npz_path(self.folder.path, o.id))
            elif o.result is not None:
                save_npz(o, self.folder.path, self.records[i].hash)
            rec = RunRecord(o.spec, o.status, o.reason, _jsonable(o.metrics), self.records[i].hash)
            if o.status != NOT_RUN:
                self.folder.append_journal(rec.journal_entry())
                self.simulated += 1
            if o.failed:
                self.failures.setdefault(o.traceback or f"{o.reason}\n", []).append(o.id)
            self._set(i, rec)
        if time.monotonic() - self._last_flush >= self._interval:
            self.flush()

    def stop(self, reason: str) -> None:
        """Every run not reached: ``not run`` with this reason."""
        for i, r in enumerate(self.records):
            if r.status == NOT_RUN and r.reason == "not run yet":
                self._set(i, RunRecord(r.spec, NOT_RUN, reason, None, r.hash))

    def flush(self) -> None:
        t0 = time.monotonic()
        path = self.folder.path
        if self.failures:
            atomic_write_text(path / "errors.log", errors_log(self.failures))
        texts = self._texts
        for i, t in enumerate(texts):
            if t is None:
                texts[i] = _entry_text(self.records[i])
        atomic_write_text(path / "summary.json", _summary_from_entries(self.name, texts))  # type: ignore[arg-type]
        self._last_flush = time.monotonic()
        # a huge sweep's summary takes a while to write: bound the share of time spent on it
        self._interval = max(SUMMARY_INTERVAL_S, (self._last_flush - t0) / SUMMARY_SHARE)


def _npz_runs(records: Sequence[RunRecord], out: Path) -> list[tuple[str, Any]]:
    """(id, lazily read npz result, or None without arrays) per run, for the recording."""
    from fjr_mj.recording import load_run

    done = (COMPLETED, DIVERGED)
    return [
        (r.id, load_run(out / f"{r.id}.npz", r.status) if r.status in done else None)
        for r in records
    ]


def run_sweep(
    name: str,
    specs: Sequence[RunSpec],
    out_dir: str | Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    executor: cf.Executor | None = None,
    workers: int | None = None,
    batch_size: int | None = None,
    nthread: int | None = None,
    recording: bool = True,
    max_series_runs: int | None = None,
    progress: bool = True,
    signals: bool = True,
    calibrations: dict[str, Any] | None = None,
    designs: Any = None,
) -> SweepResult:
    """Run a scenario's specs into ``out_dir``, writing every batch as it finishes.

    Before anything runs, the folder is locked, its owner checked (:mod:`fjr_mj.outdir`), and
    its room checked against :func:`estimate_bytes`. Then each finished batch's runs are
    written (npz atomically, a journal line each) and dropped from memory; ``summary.json``
    is rewritten atomically every :data:`SUMMARY_INTERVAL_S` and at the end, marking runs not
    reached ``not run``; ``errors.log`` holds one traceback per distinct failure; the
    recording is written at the end from the npz files.

    Args:
        name: the scenario's name.
        specs: its runs.
        out_dir: the folder (created).
        resume: simulate only the runs missing, failed or not run, whose hash changed, or
            whose npz does not verify (:mod:`fjr_mj.resume`; a notice on stderr each).
        overwrite: replace another scenario's outputs there.
        executor, workers, batch_size, nthread, designs: as :func:`iter_chunks`.
        recording: write ``recording.rrd`` (only when every run was reached).
        max_series_runs: runs whose full time series the recording keeps (None: 30).
        progress: a tqdm bar on a TTY.
        signals: in the main thread, turn SIGINT and SIGTERM into a clean stop (finished
            runs kept, the summary written) followed by ``state == "interrupted"``.
        calibrations: the scenario's calibrations (``CalibrationStore.used()``), kept in the
            folder (:data:`CALIBRATION_FILE`) for a later ``resume`` to reuse.

    Returns:
        A :class:`SweepResult` (interrupts and write failures are reported there, not raised).

    Raises:
        OutputError: the folder cannot be used (before anything ran).
    """
    t0 = time.perf_counter()
    specs = list(specs)
    hashes = [run_hash(s) for s in specs]
    runs = [(s.id, h) for s, h in zip(specs, hashes, strict=True)]
    outputs = {f"{s.id}.npz" for s in specs} | {"summary.json", "errors.log"}
    if recording:
        outputs.add("recording.rrd")
    with OutputFolder(out_dir) as folder, _StopSignals(signals) as stop:
        plan = folder.plan(name, runs, resume=resume, overwrite=overwrite, rebuild=rebuilder(specs))
        for line in plan.notices:  # runs --resume does not keep, though files claim them
            print(line, file=sys.stderr)
        todo = [s for s in specs if s.id not in plan.kept]
        folder.check_writable(estimate_bytes(todo, recording=recording), plan.freed_bytes)
        result = SweepResult([], "done", folder.path, kept=len(specs) - len(todo))
        writer: _Writer | None = None
        try:
            with stop.deferred():
                folder.apply(
                    plan, name, runs, scenario_hash(name, runs), outputs | set(plan.remove)
                )
                if calibrations:
                    text = json.dumps(calibrations, indent=1, allow_nan=False) + "\n"
                    atomic_write_text(folder.state / CALIBRATION_FILE, text)
                writer = _Writer(folder, name, specs, hashes, plan.kept)
                writer.flush()
            bar = _progress(len(todo), progress)
            try:
                gen = iter_chunks(
                    todo, executor=executor, workers=workers, batch_size=batch_size,
                    nthread=nthread, stage=(folder.path, dict(runs)), designs=designs,
                )  # fmt: skip
                with contextlib.closing(gen):
                    for outcomes in gen:
                        with stop.deferred():
                            writer.add(outcomes)
                        if bar is not None:
                            bar.update(len(outcomes))
                        del outcomes  # written: the parent keeps no arrays
                        release_memory()
            finally:
                if bar is not None:
                    bar.close()
        except Interrupted as e:
            result.state, result.signum = "interrupted", e.signum
        except KeyboardInterrupt:
            result.state, result.signum = "interrupted", signal.SIGINT
        except OutputWriteError as e:
            result.state, result.error = "write_failed", str(e)
        if writer is None:  # stopped before the folder was set up
            result.records = [
                RunRecord(s, NOT_RUN, "not run", None, h)
                for s, h in zip(specs, hashes, strict=True)
            ]
            return result
        if result.state == "interrupted":
            writer.stop(f"not run: interrupted by {signal.Signals(result.signum).name}")
        elif result.state == "write_failed":
            writer.stop(f"not run: the sweep stopped ({result.error})")
        elif any(r.status == NOT_RUN for r in writer.records):
            result.state = "executor_failed"
        try:
            with stop.deferred():
                writer.flush()
            if recording and result.state != "write_failed":  # interrupted: what finished
                ran = [r for r in writer.records if r.status != NOT_RUN]
                _write_recording(
                    folder.path / "recording.rrd",
                    name,
                    _npz_runs(ran, folder.path),
                    metrics={r.id: r.metrics for r in ran},
                    max_series_runs=max_series_runs,
                )
        except OutputWriteError as e:
            if result.state in ("done", "executor_failed"):
                result.state, result.error = "write_failed", str(e)
        except Interrupted as e:  # while the recording was written: the runs are all kept
            result.state, result.signum = "interrupted", e.signum
        result.records = writer.records
        result.simulated = writer.simulated
        result.failures = writer.failures
    result.wall_s = time.perf_counter() - t0
    return result

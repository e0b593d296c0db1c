"""The workflow: from a scenario file to results, as named stages (docs/design.md, section
'The workflow').

    load -> expand -> spec stages (calibrate, ...) -> run -> report

- :func:`load`: read, validate and resolve (a :class:`~fjr_mj.scenario.Loaded`: the schema
  object, its resolution, the file's positions); simulates nothing.
- :func:`expand`: one :class:`~fjr_mj.scenario.RunSpec` per run, settings as written;
  simulates nothing.
- the spec stages, :data:`SPEC_STAGES`: each takes the specs and returns new ones.
  :func:`calibrate` (the scenario's ``calibrate``: batched searches, remembered in the
  :class:`~fjr_mj.calibration.CalibrationStore` of the :class:`Context`) is the first; a
  stage of the same shape (``stage(loaded, specs, context) -> specs``) plugs in there.
- :func:`run`: the batches, into an output folder (:func:`fjr_mj.sweep.run_sweep`, the
  calibrations kept with the runs) or in memory (:func:`fjr_mj.sweep.run_all`).
- report: ``fjr-mj report`` and ``fjr-mj reproduce`` read the folder.

``fjr-mj check`` and ``fjr-mj view`` stop after :func:`expand` (:func:`plan`), so they never
simulate. The CLI, ``bench``, ``reproduce`` and :func:`run_scenario` (the Python API) all go
through these functions.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import signal
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fjr_mj import sweep
from fjr_mj.calibration import CALIBRATION_FILE, CalibrationStore
from fjr_mj.calibration import calibrate as _calibrate
from fjr_mj.outdir import STATE_DIR, OutputWriteError
from fjr_mj.scenario import Loaded, RunSpec, Scenario, load_scenario, with_duration
from fjr_mj.scenario import expand as _expand
from fjr_mj.scenario.loaded import resolved

__all__ = [
    "Context",
    "SpecStage",
    "calibration_store",
    "SPEC_STAGES",
    "load",
    "expand",
    "calibrate",
    "plan",
    "prepare",
    "run",
    "run_scenario",
]


@dataclass
class Context:
    """What the spec stages share for one scenario.

    Attributes:
        store: calibrations known and found (:class:`~fjr_mj.calibration.CalibrationStore`);
            pass one store to several calls to search each calibration once, or one loaded
            from an output folder (:func:`calibration_store`) to reuse its calibrations.
        log: where a stage says what it is doing (None: nowhere).
    """

    store: CalibrationStore = field(default_factory=CalibrationStore)
    log: Callable[[str], None] | None = None

    def say(self, text: str) -> None:
        """Tell :attr:`log` (if any) what a stage is doing."""
        if self.log is not None:
            self.log(text)


def calibration_store(out_dir: str | os.PathLike[str] | None = None) -> CalibrationStore:
    """The calibrations an output folder keeps (``DIR/.fjr_mj/calibration.json``, written by
    :func:`run`), for ``--resume``; an empty store for None or a folder without them."""
    if out_dir is None:
        return CalibrationStore()
    return CalibrationStore.read(Path(out_dir) / STATE_DIR / CALIBRATION_FILE)


#: A spec stage: ``stage(loaded, specs, context) -> specs``.
SpecStage = Callable[[Loaded, list[RunSpec], Context], list[RunSpec]]


def load(scenario: str | os.PathLike[str] | Loaded | Scenario, *,
         duration_s: float | None = None) -> Loaded:  # fmt: skip
    """Stage 1: a path or built-in name read, validated and resolved (a Loaded is taken as it
    is, a bare Scenario resolved); ``duration_s`` overrides the duration (later impacts are
    dropped).

    Raises:
        ScenarioError: bad input, every problem with its file, line and key.
    """
    if isinstance(scenario, (Loaded, Scenario)):
        loaded = resolved(scenario)
    else:
        loaded = load_scenario(scenario)
    return with_duration(loaded, duration_s) if duration_s is not None else loaded


def expand(loaded: Loaded) -> list[RunSpec]:
    """Stage 2: the runs, settings as written (:func:`fjr_mj.scenario.expand`); no simulation."""
    return _expand(loaded)


def calibrate(loaded: Loaded, specs: list[RunSpec], context: Context) -> list[RunSpec]:
    """Stage 3: the specs with calibrated settings (:func:`fjr_mj.calibration.calibrate`, its
    batches on :func:`fjr_mj.sweep.run_batch`); unchanged without ``calibrate``.

    Raises:
        ScenarioError: at ``calibrate.target``: a target out of reach.
    """
    if loaded.resolution.calibration is None:
        return specs
    context.say(f"calibrating {loaded.name}")
    designs = loaded.resolution.designs  # the designs the check solved, and the searches'

    def run(batch: Sequence[RunSpec]) -> list[Any]:
        return sweep.run_batch(batch, designs=designs)

    return _calibrate(loaded, specs, context.store, run=run)


#: The spec stages, in order, between :func:`expand` and :func:`run`.
SPEC_STAGES: tuple[tuple[str, SpecStage], ...] = (("calibrate", calibrate),)


def plan(loaded: Loaded) -> list[RunSpec]:
    """What ``fjr-mj check`` and ``fjr-mj view`` need: the runs as expanded, no spec stage
    (nothing simulated; a calibrated controller has its settings as written)."""
    return expand(loaded)


def prepare(
    loaded: Loaded,
    context: Context | None = None,
    *,
    stages: Sequence[tuple[str, SpecStage]] | None = None,
) -> list[RunSpec]:
    """The runs ready to simulate: :func:`expand`, then every spec stage in turn
    (``stages``; None: :data:`SPEC_STAGES`).

    Raises:
        ScenarioError: as the stages.
    """
    ctx = context if context is not None else Context()
    specs = expand(loaded)
    for _, stage in SPEC_STAGES if stages is None else stages:
        specs = stage(loaded, specs, ctx)
    return specs


def run(
    loaded: Loaded,
    specs: Sequence[RunSpec],
    out_dir: str | os.PathLike[str],
    context: Context | None = None,
    **sweep_options: Any,
) -> sweep.SweepResult:
    """Stage 4: the runs into ``out_dir`` (:func:`fjr_mj.sweep.run_sweep`, its options passed
    through), the calibrations used kept there for ``--resume``; the batches run in this
    process reuse the set-point designs solved since loading (``loaded.resolution.designs``)."""
    store = context.store if context is not None else CalibrationStore()
    sweep_options.setdefault("designs", loaded.resolution.designs)
    return sweep.run_sweep(loaded.name, specs, out_dir, calibrations=store.used(), **sweep_options)


def run_scenario(
    scenario: Any,
    *,
    out_dir: str | Path | None = None,
    workers: int | None = None,
    executor: cf.Executor | None = None,
    duration_s: float | None = None,
    recording: bool = True,
    progress: bool = True,
    resume: bool = False,
    overwrite: bool = False,
    context: Context | None = None,
) -> list[Any]:
    """Load (a path or built-in name, or a loaded scenario), prepare, run, and optionally write.

    The Python face of ``fjr-mj run``: ``run_scenario("examples/step_pd", out_dir="out")``.

    Args:
        scenario: a file path, a built-in name, a :class:`~fjr_mj.scenario.Loaded` or a
            :class:`~fjr_mj.scenario.Scenario`.
        out_dir: where to write the outputs, as :func:`fjr_mj.sweep.run_sweep` does (None:
            write nothing, return every outcome with its arrays).
        workers, executor, progress: as :func:`fjr_mj.sweep.run_all`.
        duration_s: override the scenario's duration (later impacts are dropped).
        recording: write ``recording.rrd`` with the other outputs.
        resume, overwrite: as :func:`fjr_mj.sweep.run_sweep`; ``resume`` also reuses the
            calibrations the folder keeps.
        context: the spec stages' :class:`Context` (None: a fresh one; with ``resume``, its
            store loaded from ``out_dir``).

    Returns:
        Without ``out_dir``: one RunOutcome per run. With it: one RunRecord per run (status,
        reason, metrics; the arrays are in the npz files).

    Raises:
        ScenarioError: bad input (before anything runs).
        OutputError: the folder cannot be used (before anything runs).
        Interrupted: SIGINT or SIGTERM stopped it (the finished runs are written).
        OutputWriteError: writing failed part way (what was written is kept).
    """
    loaded = load(scenario, duration_s=duration_s)
    if context is None:
        resumed = resume and out_dir is not None
        context = Context(calibration_store(out_dir if resumed else None))
    specs = prepare(loaded, context)
    if out_dir is None:
        return sweep.run_all(specs, executor=executor, workers=workers, progress=progress,
                             designs=loaded.resolution.designs)  # fmt: skip
    res = run(
        loaded, specs, out_dir, context, resume=resume, overwrite=overwrite,
        executor=executor, workers=workers, recording=recording, progress=progress,
    )  # fmt: skip
    if res.state == "interrupted":
        raise sweep.Interrupted(res.signum or signal.SIGINT)
    if res.state == "write_failed":
        raise OutputWriteError(Path(out_dir), OSError(res.error))
    return res.records

"""Expansion: one :class:`RunSpec` per controller × target × sweep point × Monte Carlo sample."""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fjr_mj.errors import ParameterError
from fjr_mj.metrics import MetricSettings
from fjr_mj.params import RobotParams
from fjr_mj.scenario.loaded import Loaded, resolved
from fjr_mj.scenario.schema import Scenario
from fjr_mj.simulator import Impact, Load

__all__ = ["RunSpec", "expand", "jsonable"]

Pairs = tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class RunSpec:
    """One run of a scenario: everything needed to simulate it, resolved and picklable.

    Attributes:
        id: filename-safe, unique within the scenario, stable (e.g. ``000-pd-90deg``).
        index: position in the expansion.
        scenario: scenario name.
        n_links, preset: the model.
        nominal: the controller's parameters: the preset with ``overrides``.
        plant: the simulated parameters: nominal, then the sweep point's ``set`` assigned, then
            its ``scale`` and the Monte Carlo factors multiplied.
        applied_set, applied_scale: what was assigned (overrides and sweep ``set``) and the
            combined scale factors, by parameter name (for the run's metadata).
        mc_sample: Monte Carlo sample number (None without Monte Carlo).
        mc_scale: the sample's per-joint scale factors (indexed names).
        controller_type, controller_label: the law and its display name.
        controller_settings: the law's settings dataclass.
        reference: the reference (a frozen dataclass of :mod:`fjr_mj.reference`).
        initial_q_rad: link angles at t = 0, rad.
        disturbances: :class:`~fjr_mj.simulator.Impact` torque pulses and
            :class:`~fjr_mj.simulator.Load` constant torques.
        duration_s, timestep_s, control_dt_s, integrator: timing.
        seed: the seed that drew the Monte Carlo samples (``monte_carlo.seed``, else the
            scenario's ``seed``).
        calibration: the record of how ``controller_settings`` were calibrated
            (:mod:`fjr_mj.calibration`; None: as the scenario set them).
        metric_settings: how the run's windowed metrics are measured (the scenario's
            ``metrics``); part of the run hash, so a resumed run's metrics match them.
    """

    id: str
    index: int
    scenario: str
    n_links: int
    preset: str
    nominal: RobotParams
    plant: RobotParams
    applied_set: Pairs
    applied_scale: Pairs
    mc_sample: int | None
    mc_scale: Pairs
    controller_type: str
    controller_label: str
    controller_settings: Any
    reference: Any
    initial_q_rad: tuple[float, ...]
    disturbances: tuple[Impact | Load, ...]
    duration_s: float
    timestep_s: float
    control_dt_s: float
    integrator: str
    seed: int
    calibration: dict[str, Any] | None = None
    metric_settings: MetricSettings = MetricSettings()

    def nominal_params(self) -> RobotParams:
        """What the controller is designed with (:attr:`nominal`)."""
        return self.nominal

    def plant_params(self) -> RobotParams:
        """The simulated plant (:attr:`plant`)."""
        return self.plant

    def controller_meta(self) -> dict[str, Any]:
        """``{"type": ..., **settings}`` (JSON-ready), plus ``label`` where it differs and the
        ``calibration`` record of calibrated settings."""
        out: dict[str, Any] = {"type": self.controller_type}
        out.update(jsonable(_fields(self.controller_settings)))
        if self.controller_label != self.controller_type:
            out["label"] = self.controller_label
        if self.calibration is not None:
            out["calibration"] = jsonable(self.calibration)
        return out

    def applied(self) -> dict[str, Any]:
        """What was done to the preset for this run's plant: ``{"set": {...}, "scale": {...}}``."""
        return {"set": dict(self.applied_set), "scale": dict(self.applied_scale)}

    @property
    def step_target_rad(self) -> tuple[float, ...] | None:
        """Final angle of a step-like reference (for rise/settling/overshoot), else None."""
        return getattr(self.reference, "final_rad", None)


def _fields(settings: Any) -> dict[str, Any]:
    if dataclasses.is_dataclass(settings) and not isinstance(settings, type):
        return {f.name: getattr(settings, f.name) for f in dataclasses.fields(settings)}
    return dict(settings)


def jsonable(x: Any) -> Any:
    """A JSON-ready copy: tuples and arrays to lists, numpy scalars to Python, dataclasses and
    enums to their fields and values, non-finite floats to None, complex to real (or
    ``{"re", "im"}``), anything else to its string."""
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        return jsonable(x.item())
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return jsonable(_fields(x))
    if hasattr(x, "value") and hasattr(type(x), "__members__"):  # enums
        return jsonable(x.value)
    if isinstance(x, complex):
        return jsonable(x.real) if x.imag == 0 else {"re": x.real, "im": x.imag}
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return str(x)


def _fmt(x: Any) -> str:
    return "none" if x is None else f"{x:.6g}"


def _safe(s: str) -> str:
    s = re.sub(r"\[(\d+)\]", r"\1", s)  # link[2].mass -> link2.mass
    return re.sub(r"[^A-Za-z0-9._=+-]", "_", s)


def _point_text(point: tuple[tuple[str, str, Any], ...]) -> list[str]:
    return [f"{nm}={'x' if kind == 'scale' else ''}{_fmt(v)}" for kind, nm, v in point]


Plants = dict[tuple[int, int], tuple[RobotParams, Pairs, Pairs]]
Point = tuple[tuple[str, str, Any], ...]
Sample = tuple[int | None, Pairs]


#: A run id's characters at most: ``<id>.npz`` must fit a file name (255 bytes on common file
#: systems); ids are ASCII (:func:`_safe`).
MAX_ID_CHARS = 255 - len(".npz")


def _check_id_length(loaded: Loaded, specs: list[RunSpec], grid: list[Point]) -> None:
    """Refuse ids too long for a file name, at the key whose text is the longest part of the
    longest id (a controller's label, the reference's targets, a sweep key and its values).

    Raises:
        ScenarioError: the longest id is over :data:`MAX_ID_CHARS`.
    """
    if not specs:
        return
    long = max(specs, key=lambda r: len(r.id))
    if len(long.id) <= MAX_ID_CHARS:
        return
    scn = loaded.scenario
    ctrl = next(c for c in loaded.resolution.controllers if c.label == long.controller_label)
    label_key = "label" if "label" in scn.controllers[ctrl.index] else "type"
    parts: list[tuple[int, tuple[Any, ...]]] = [
        (len(long.controller_label), ("controllers", ctrl.index, label_key)),
        (len(long.reference.label), ("reference",)),
    ]
    for kind, nm, _ in grid[0] if grid else ():
        width = max(len(t) for pt in grid for t in _point_text(pt) if t.startswith(f"{nm}="))
        parts.append((width, ("sweep", kind, nm)))
    where = max(parts, key=lambda p: p[0])[1]
    problems = loaded.problems()
    problems.add(
        where,
        f"makes a run id of {len(long.id)} characters ({long.id[:40]}...); '<id>.npz' must fit "
        f"a file name of 255 bytes (ids of at most {MAX_ID_CHARS} characters): shorten it",
    )
    problems.raise_if_any()


def _grid(res: Any) -> list[Point]:
    """The sweep points: every combination of the axes' values, ``(kind, name, value)`` each."""
    return [
        tuple((kind, name, v) for (kind, name, _), v in zip(res.sweep_axes, combo, strict=True))
        for combo in itertools.product(*(vals for _, _, vals in res.sweep_axes))
    ]


def _samples(loaded: Loaded) -> list[Sample]:
    """The Monte Carlo samples ``(k, per-joint factors)``; one ``(None, ())`` without."""
    mc, res = loaded.scenario.monte_carlo, loaded.resolution
    if mc is None:
        return [(None, ())]
    out: list[Sample] = []
    for k in range(mc.samples):
        rng = np.random.default_rng(np.random.SeedSequence(res.mc_seed, spawn_key=(k,)))
        factors = res.nominal.sample_tolerances(rng, res.mc_tolerances)
        out.append((k, tuple(factors.items())))
    return out


def _plants(loaded: Loaded, grid: list[Point], samples: list[Sample]) -> Plants:
    """Every distinct plant, by (sweep point, sample): its parameters, what was assigned and
    the combined scale factors.

    Raises:
        ScenarioError: a sweep point or sample gives invalid parameters (all of them).
    """
    problems = loaded.problems()
    nominal = loaded.resolution.nominal
    overrides = tuple(loaded.scenario.overrides.items())
    plants: Plants = {}
    for g, point in enumerate(grid):
        sweep_set = tuple((nm, v) for kind, nm, v in point if kind == "set")
        sweep_scale = tuple((nm, v) for kind, nm, v in point if kind == "scale")
        for s, (k, mc_scale) in enumerate(samples):
            try:
                p = nominal.with_values(dict(sweep_set)) if sweep_set else nominal
                p = p.scaled(dict(sweep_scale)) if sweep_scale else p
                p = p.scaled(dict(mc_scale)) if mc_scale else p
            except ParameterError as e:
                what = [f"point {{{', '.join(_point_text(point))}}}"] if point else []
                what += [f"Monte Carlo sample {k}"] if k is not None else []
                key = "sweep" if point else "monte_carlo"
                problems.add((key,), f"{', '.join(what)} gives invalid plant parameters: {e}")
                continue
            scale = dict(sweep_scale)
            for name, f in mc_scale:
                scale[name] = scale.get(name, 1.0) * f
            plants[g, s] = (p, overrides + sweep_set, tuple(scale.items()))
    problems.raise_if_any()
    return plants


def expand(scenario: Loaded | Scenario) -> list[RunSpec]:
    """All runs: controllers × references × sweep grid × Monte Carlo samples, in that order,
    each with its controller's settings as the scenario writes them.

    Expansion simulates nothing: a scenario's ``calibrate`` is a later stage
    (:func:`fjr_mj.calibration.calibrate`, run by :mod:`fjr_mj.workflow`), which returns
    these specs with calibrated settings. Every distinct plant is built here, once, so that an
    inconsistent sweep point or sample (e.g. I < m lc²) is reported before anything runs.

    Raises:
        ScenarioError: a sweep point or Monte Carlo sample gives invalid parameters.
    """
    loaded = resolved(scenario)
    scn, res = loaded.scenario, loaded.resolution
    grid, samples = _grid(res), _samples(loaded)
    plants = _plants(loaded, grid, samples)
    total = len(res.controllers) * len(res.references) * len(grid) * len(samples)
    width = max(3, len(str(total - 1)))
    mc_width = max(3, len(str(len(samples) - 1))) if scn.monte_carlo is not None else 0
    cells = itertools.product(res.controllers, res.references, enumerate(grid), enumerate(samples))
    specs: list[RunSpec] = []
    metric_settings = MetricSettings(**scn.metrics.model_dump())
    for ctrl, ref, (g, point), (s, (k, mc_scale)) in cells:
        q0 = res.initial_q_rad
        if scn.initial.at_reference:
            q0 = tuple(float(v) for v in ref.sample(0.0).q)
        idx = len(specs)
        parts = [f"{idx:0{width}d}", ctrl.label, ref.label, *_point_text(point)]
        if k is not None:
            parts.append(f"mc{k:0{mc_width}d}")
        plant, applied_set, applied_scale = plants[g, s]
        specs.append(
            RunSpec(
                id=_safe("-".join(parts)), index=idx, scenario=res.name, n_links=scn.n_links,
                preset=scn.model.preset, nominal=res.nominal, plant=plant,
                applied_set=applied_set, applied_scale=applied_scale, mc_sample=k,
                mc_scale=mc_scale, controller_type=ctrl.type, controller_label=ctrl.label,
                controller_settings=ctrl.settings, reference=ref, initial_q_rad=q0,
                disturbances=res.disturbances, duration_s=scn.duration_s,
                timestep_s=scn.timestep_s, control_dt_s=scn.control_dt_s,
                integrator=scn.integrator, seed=res.mc_seed, metric_settings=metric_settings,
            )
        )  # fmt: skip
    _check_id_length(loaded, specs, grid)
    return specs

"""Matched-effort calibration: tune every controller of a scenario to the same effort before
the scenario runs.

A scenario asks for it with ``calibrate: {metric, target, on: {target_deg}, tolerance,
controllers}``. :func:`calibrate`, a stage of :mod:`fjr_mj.workflow`, takes the expanded runs
and returns them with calibrated settings: it searches each calibrated controller's effort
knob (:data:`KNOBS`: ``r``, the outer poles, or a gain scale) until the metric of the
calibration run (the scenario's run at ``on.target_deg`` on the nominal plant) is within the
tolerance of the target, and raises a :class:`~fjr_mj.errors.ScenarioError` at
``calibrate.target`` when it cannot; :func:`describe` says what ``fjr-mj check`` would
calibrate. What was found is kept in a :class:`CalibrationStore` the caller passes in (and an
output folder keeps, ``DIR/.fjr_mj/calibration.json``). The knobs, the search and the record in
each run's meta: docs/design.md, section 'Matched-effort calibration'.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "KNOBS",
    "MAX_ROUNDS",
    "Knob",
    "CalibrationPlan",
    "Calibrated",
    "knob_for",
    "describe",
    "CALIBRATION_FILE",
    "CalibrationStore",
    "calibrate_controllers",
    "calibrate",
]

#: Search rounds at most (each one batch of at most two runs per controller).
MAX_ROUNDS = 12


# --------------------------------------------------------------------------------------------
# Knobs
# --------------------------------------------------------------------------------------------


def _scaled(v: Any, c: float) -> Any:
    if isinstance(v, tuple):
        return tuple(float(x) * c for x in v)
    return float(v) * c


def _jsonable_value(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_jsonable_value(x) for x in v]
    if isinstance(v, complex):
        return v.real if v.imag == 0 else str(v)
    return float(v) if isinstance(v, (int, float)) else v


@dataclass(frozen=True)
class Knob:
    """A controller type's effort knob: a positive factor applied to some of its settings.

    Attributes:
        name: what the factor acts on, as the record shows it (``r``, ``outer.poles``, ...).
        text: one line: what it is and how effort moves with it.
        effort_rises: whether the effort rises with the factor.
        factor_range: the factors searched, (low, high).
        exponent: a guess of d ln(effort) / d ln(factor), for the first step only.
        base: ``base(settings, nominal, control_dt) -> value`` the factor multiplies.
        apply: ``apply(settings, base, factor) -> settings``.
        value: ``value(settings) -> JSON`` the knob as run.
    """

    name: str
    text: str
    effort_rises: bool
    factor_range: tuple[float, float]
    exponent: float
    base: Callable[[Any, Any, float], Any]
    apply: Callable[[Any, Any, float], Any]
    value: Callable[[Any], Any]


def _r_knob(what: str) -> Knob:
    return Knob(
        name="r",
        text=f"r, the weight on {what}: effort falls as r rises",
        effort_rises=False,
        factor_range=(1e-6, 1e6),
        exponent=-0.5,
        base=lambda s, nominal, dt: s.r,
        apply=lambda s, base, c: dataclasses.replace(s, r=_scaled(base, c)),
        value=lambda s: _jsonable_value(s.r),
    )


def _fl_poles(s: Any, nominal: Any, dt: float) -> tuple[complex, ...]:
    """The outer poles as designed: the setting, or the default repeated pole of the built
    controller's chain (its gain row has one entry per pole)."""
    if s.outer.poles is not None:
        return tuple(complex(p) for p in s.outer.poles)
    from fjr_mj.controllers.outer import DEFAULT_POLE
    from fjr_mj.controllers.registry import CONTROLLERS

    ctrl = CONTROLLERS["fl"].build(nominal, s, dt)
    order = len(np.atleast_1d(ctrl.info()["gains"]))
    return (complex(DEFAULT_POLE),) * order


DEFAULT_POLE_TEXT = "repeated poles at -6 rad/s"


def _fl_knob(settings: Any) -> Knob:
    outer = settings.outer
    if outer.type == "poles":
        return Knob(
            name="outer.poles",
            text="outer-loop bandwidth ω: every outer pole p becomes ω p; effort rises with ω",
            effort_rises=True,
            factor_range=(1e-2, 1e2),
            exponent=4.0,
            base=_fl_poles,
            apply=lambda s, base, c: dataclasses.replace(
                s, outer=dataclasses.replace(s.outer, poles=tuple(c * p for p in base))
            ),
            value=lambda s: (
                f"default ({DEFAULT_POLE_TEXT})"
                if s.outer.poles is None
                else _jsonable_value(tuple(s.outer.poles))
            ),
        )
    return Knob(
        name="outer.r",
        text=f"outer.r, the {outer.type} outer loop's weight on v: effort falls as it rises",
        effort_rises=False,
        factor_range=(1e-6, 1e6),
        exponent=-0.5,
        base=lambda s, nominal, dt: s.outer.r,
        apply=lambda s, base, c: dataclasses.replace(
            s, outer=dataclasses.replace(s.outer, r=float(base) * c)
        ),
        value=lambda s: float(s.outer.r),
    )


_PD = Knob(
    name="kp, kd",
    text="gain scale s: kp becomes s kp and kd becomes s kd; effort rises with s",
    effort_rises=True,
    factor_range=(1e-3, 1e3),
    exponent=1.0,
    base=lambda s, nominal, dt: (float(s.kp), float(s.kd)),
    apply=lambda s, base, c: dataclasses.replace(s, kp=base[0] * c, kd=base[1] * c),
    value=lambda s: {"kp": float(s.kp), "kd": float(s.kd)},
)


def _pid_knob(settings: Any) -> Knob:
    """``pid``: the rule's bandwidth (ω ∝ bandwidth_fraction; kp ∝ ω², ki ∝ ω³), or a common
    scale of explicit gains."""
    if settings.kp is None:
        return Knob(
            name="bandwidth_fraction",
            text="the tuning rule's bandwidth ω (a fraction of the joint resonance): effort "
            "rises with it",
            effort_rises=True,
            factor_range=(1e-2, 1e2),
            exponent=2.0,
            base=lambda s, nominal, dt: float(s.bandwidth_fraction),
            apply=lambda s, base, c: dataclasses.replace(s, bandwidth_fraction=base * c),
            value=lambda s: float(s.bandwidth_fraction),
        )
    return Knob(
        name="kp, ki, kd",
        text="gain scale s: kp, ki, kd become s kp, s ki, s kd; effort rises with s",
        effort_rises=True,
        factor_range=(1e-3, 1e3),
        exponent=1.0,
        base=lambda s, nominal, dt: (float(s.kp), float(s.ki), float(s.kd)),
        apply=lambda s, base, c: dataclasses.replace(
            s, kp=base[0] * c, ki=base[1] * c, kd=base[2] * c
        ),
        value=lambda s: {"kp": float(s.kp), "ki": float(s.ki), "kd": float(s.kd)},
    )


#: The knob of each controller type: a Knob, or a function of the settings giving one.
KNOBS: dict[str, Knob | Callable[[Any], Knob]] = {
    "fl_hinf": _r_knob("the chain input u (rad/s⁴ for the 4-chain)"),
    "nl_hinf": _r_knob("the voltage, 1/V²"),
    "lqr": _r_knob("the voltage (every entry), 1/V²"),
    "fl": _fl_knob,
    "pd": _PD,
    "pid": _pid_knob,
}


def knob_for(controller_type: str, settings: Any) -> Knob | None:
    """The effort knob of a controller (None: its type has none)."""
    k = KNOBS.get(controller_type)
    if k is None or isinstance(k, Knob):
        return k
    return k(settings)


# --------------------------------------------------------------------------------------------
# Plan (resolved with the scenario) and result
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CalibrationPlan:
    """``calibrate`` resolved: what is matched, on which run, for which controllers.

    Attributes:
        metric, target, tolerance: the metric (a key of the run metrics), its target value
            and the relative tolerance.
        reference: the calibration run's reference (the scenario's type to ``on.target_deg``).
        initial_q_rad: its initial link angles.
        indices: ``controllers[i]`` indices to calibrate.
    """

    metric: str
    target: float
    tolerance: float
    reference: Any
    initial_q_rad: tuple[float, ...]
    indices: tuple[int, ...]

    @property
    def on_meta(self) -> dict[str, Any]:
        return {"reference": self.reference.to_meta(), "plant": "nominal"}


@dataclass(frozen=True)
class Calibrated:
    """One controller's calibrated settings and the record written into its runs' meta."""

    settings: Any
    record: dict[str, Any]


_UNITS = {"peak_voltage_V": "V", "voltage_tv_V": "V", "voltage_energy_V2s": "V² s"}


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, dict):
        return ", ".join(f"{k} = {_fmt(x)}" for k, x in v.items())
    return str(v)


def describe(scenario: Any) -> list[str]:
    """What ``calibrate`` will do, in lines of text, without running anything (empty when the
    scenario, a :class:`~fjr_mj.scenario.Loaded`, has no ``calibrate``)."""
    res = scenario.resolution
    plan = res.calibration
    if plan is None:
        return []
    unit = _UNITS.get(plan.metric, "")
    tgt = ", ".join(f"{math.degrees(v):g}" for v in plan.reference.final_rad)
    out = [
        f"calibrate: {plan.metric} = {plan.target:g} {unit} ± {100 * plan.tolerance:g} % on a "
        f"{plan.reference.to_meta()['type']} to {tgt}° (nominal plant, {scenario.duration_s:g} s); "
        "not run by check: each knob is searched with batched runs when the scenario runs",
    ]
    for ctrl in res.controllers:
        if ctrl.index not in plan.indices:
            out.append(f"  {ctrl.label}: not calibrated (as set)")
            continue
        knob = knob_for(ctrl.type, ctrl.settings)
        assert knob is not None  # resolve checked it
        lo, hi = knob.factor_range
        out.append(
            f"  {ctrl.label}: {knob.text}; now {knob.name} = {_fmt(knob.value(ctrl.settings))}"
            f", searched over × [{lo:g}, {hi:g}]"
        )
    return out


# --------------------------------------------------------------------------------------------
# Search
# --------------------------------------------------------------------------------------------


class _Unreachable(Exception):
    pass


@dataclass
class _Edge:
    """Where the branch of the knob that holds the scenario's own setting ends on one side."""

    x: float
    why: str  # "range" (the knob's range), "turns" (the metric turns back), "diverged"
    metric: float | None = None


@dataclass
class _Search:
    """One controller's search in x = ±ln(factor), oriented so that effort rises with x.

    Only the *branch* is searched: the points, from the scenario's own setting (x = 0)
    outwards, over which the metric rises with x. A point where it turns back, or whose run
    diverged or failed, ends the branch on its side.
    """

    label: str
    knob: Knob
    base: Any
    settings: Any
    target: float
    tol: float
    points: dict[float, float | None] = dataclasses.field(default_factory=dict)
    rounds: int = 0

    @property
    def range_x(self) -> tuple[float, float]:
        lo, hi = (math.log(v) for v in self.knob.factor_range)
        return (lo, hi) if self.knob.effort_rises else (-hi, -lo)

    def factor(self, x: float) -> float:
        return math.exp(x if self.knob.effort_rises else -x)

    def settings_at(self, x: float) -> Any:
        return self.knob.apply(self.settings, self.base, self.factor(x))

    def branch(self) -> tuple[list[tuple[float, float]], _Edge, _Edge]:
        """(points of the branch sorted by x, its low edge, its high edge)."""
        pts = sorted(self.points.items())
        i0 = next(i for i, (x, _) in enumerate(pts) if x == 0.0)
        m0 = pts[i0][1]
        if m0 is None:
            raise _Unreachable(
                f"controller {self.label!r}: the calibration run diverged or failed with its "
                f"own setting ({self.knob.name} = {_fmt(self.knob.value(self.settings))})"
            )
        lo_x, hi_x = self.range_x
        inside = [(0.0, m0)]
        hi, lo = _Edge(hi_x, "range"), _Edge(lo_x, "range")
        for x, m in pts[i0 + 1 :]:
            if m is None or m < inside[-1][1] * (1 - 1e-9) - 1e-12:
                hi = _Edge(x, "diverged" if m is None else "turns", m)
                break
            inside.append((x, m))
        left = [(0.0, m0)]
        for x, m in reversed(pts[:i0]):
            if m is None or m > left[-1][1] * (1 + 1e-9) + 1e-12:
                lo = _Edge(x, "diverged" if m is None else "turns", m)
                break
            left.append((x, m))
        return [*reversed(left[1:]), *inside], lo, hi

    def best(self) -> float | None:
        """x of the branch's point nearest the target, if within the tolerance."""
        pts, _, _ = self.branch()
        x, m = min(pts, key=lambda p: abs(p[1] - self.target))
        return x if abs(m - self.target) <= self.tol * self.target else None

    def next_candidates(self, metric: str) -> list[float]:
        """Inside a bracket: its log-log secant point and its midpoint (bisection). Else steps
        towards the side that reaches the target, extrapolated from the branch's end."""
        pts, lo, hi = self.branch()
        t = self.target
        below = [(x, m) for x, m in pts if m < t]
        above = [(x, m) for x, m in pts if m > t]
        if below and above:
            (xa, ma), (xb, mb) = below[-1], above[0]
            w = xb - xa
            mid = 0.5 * (xa + xb)
            out = [mid]
            if ma > 0 and mb > ma:
                xs = xa + (math.log(t) - math.log(ma)) * w / (math.log(mb) - math.log(ma))
                xs = min(max(xs, xa + 0.02 * w), xb - 0.02 * w)
                if abs(xs - mid) > 1e-3 * w:
                    out.insert(0, xs)
            return out
        up = not above  # more effort needed: towards the high edge
        x0, m0 = pts[-1] if up else pts[0]
        edge = hi if up else lo
        if abs(edge.x - x0) < (1e-3 if edge.why == "range" else 0.05):
            raise self._unreachable(metric, pts, edge, "more" if up else "less")
        near = pts[-2:] if up else pts[:2]
        step = (math.log(t) - math.log(max(m0, 1e-300))) / self._slope(near)
        out: list[float] = []
        for x in (x0 + 1.1 * step, x0 + 2.0 * step):
            if (x >= edge.x) if up else (x <= edge.x):
                x = edge.x if edge.why == "range" else x0 + (edge.x - x0) * (len(out) + 1) / 3
            if all(abs(x - y) > 1e-9 for y in [*self.points, *out]):
                out.append(x)
        if not out:
            raise self._unreachable(metric, pts, edge, "more" if up else "less")
        return out

    def _slope(self, pts: Sequence[tuple[float, float]]) -> float:
        guess = abs(self.knob.exponent)
        if len(pts) < 2:
            return guess
        (xa, ma), (xb, mb) = pts[0], pts[-1]
        if ma <= 0 or mb <= 0 or xb == xa:
            return guess
        s = (math.log(mb) - math.log(ma)) / (xb - xa)
        # flat (saturated) or noisy: never step less boldly than a tenth of the guess
        return max(s, 0.1 * guess)

    def _unreachable(
        self, metric: str, pts: list[tuple[float, float]], edge: _Edge, need: str
    ) -> _Unreachable:
        lo, hi = self.knob.factor_range
        seen = [m for _, m in pts]
        text = (
            f"controller {self.label!r} cannot reach {metric} = {self.target:g} with its knob "
            f"({self.knob.name} × [{lo:g}, {hi:g}] of {_fmt(self.knob.value(self.settings))}): "
            f"it gives {_fmt(min(seen))} to {_fmt(max(seen))} and would need {need} effort"
        )
        if edge.why == "turns":
            last = pts[-1][0] if need == "more" else pts[0][0]
            text += (
                f"; it is not monotone: it turns back between × {self.factor(last):.4g} and "
                f"× {self.factor(edge.x):.4g} ({_fmt(edge.metric)} there)"
            )
        elif edge.why == "diverged":
            text += f"; the run diverges at × {self.factor(edge.x):.4g}"
        return _Unreachable(text)


def _cache_key(spec: Any, metric: str, target: float, tol: float) -> Any:
    key = (spec.controller_type, spec.controller_settings, spec.nominal, spec.reference,
           spec.initial_q_rad, spec.disturbances, spec.duration_s, spec.timestep_s,
           spec.control_dt_s, spec.integrator, metric, target, tol)  # fmt: skip
    try:
        hash(key)
    except TypeError:
        return None
    return key


def _key_text(key: Any) -> str:
    """A calibration's inputs as a stable hash (16 hex digits), fjr_mj's version included."""
    from fjr_mj.runhash import content_hash

    return content_hash("calibration", key)


# --------------------------------------------------------------------------------------------
# The store
# --------------------------------------------------------------------------------------------

#: The store's file in an output folder's state folder: ``DIR/.fjr_mj/calibration.json``.
CALIBRATION_FILE = "calibration.json"


class CalibrationStore:
    """Calibrations, by the hash of their inputs: ``{key hash: record}``.

    :func:`calibrate` looks a controller's calibration up here before searching (a record is
    turned back into settings by its knob and scale, and used only when its knob gives back
    the recorded value), and puts what it finds here. One store shared by several calls in a
    process searches each calibration once; one read from an output folder
    (:func:`fjr_mj.workflow.calibration_store`) gives ``--resume`` the calibrations of the run
    before.
    """

    def __init__(self, entries: dict[str, dict[str, Any]] | None = None) -> None:
        self._entries: dict[str, dict[str, Any]] = {}
        for k, rec in (entries or {}).items():
            if isinstance(k, str) and isinstance(rec, dict):
                self._entries[k] = rec
        self._used: dict[str, None] = {}  # the keys asked for or found, in order

    @classmethod
    def read(cls, path: str | os.PathLike[str]) -> CalibrationStore:
        """The store kept in a file (an output folder's :data:`CALIBRATION_FILE`, see
        :func:`fjr_mj.workflow.calibration_store`); empty when there is none or it does not
        read (the controllers are then calibrated again)."""
        try:
            data = json.loads(Path(path).read_text("utf-8"))
        except (OSError, ValueError):
            return cls()
        return cls(data if isinstance(data, dict) else {})

    def get(self, key: str) -> dict[str, Any] | None:
        """The record kept under ``key`` (None: none); marks it as used."""
        self._used[key] = None
        return self._entries.get(key)

    def put(self, key: str, record: dict[str, Any]) -> None:
        """Keep a record (as JSON data) under ``key``."""
        self._entries[key] = json.loads(json.dumps(record, allow_nan=False))
        self._used[key] = None

    def used(self) -> dict[str, dict[str, Any]]:
        """The records asked for or found through this store, in that order: what an output
        folder keeps of its scenario (written by :func:`fjr_mj.sweep.run_sweep`)."""
        return {k: self._entries[k] for k in self._used if k in self._entries}


# --------------------------------------------------------------------------------------------
# The stage
# --------------------------------------------------------------------------------------------

#: Runs a batch of specs: ``run(specs) -> outcomes`` with ``status`` and ``metrics``
#: (:func:`fjr_mj.sweep.run_batch`).
BatchRunner = Callable[[Sequence[Any]], Sequence[Any]]


def _spec_for(loaded: Any, model: Any, plan: CalibrationPlan, ctrl: Any, settings: Any,
              k: int) -> Any:  # fmt: skip
    """The calibration run of one controller with ``settings`` (the k-th of its batch):
    ``model``, any expanded run of the scenario, at the plan's reference and start, on the
    nominal plant."""
    res = loaded.resolution
    return dataclasses.replace(
        model, id=f"calibrate-{ctrl.label}-{k:03d}", index=k, plant=res.nominal,
        applied_set=tuple(loaded.scenario.overrides.items()), applied_scale=(),
        mc_sample=None, mc_scale=(), controller_type=ctrl.type, controller_label=ctrl.label,
        controller_settings=settings, reference=plan.reference,
        initial_q_rad=plan.initial_q_rad, seed=loaded.scenario.seed, calibration=None,
    )  # fmt: skip


def _rebuilt(ctrl: Any, record: dict[str, Any], res: Any, control_dt: float) -> Any:
    """The :class:`Calibrated` a recorded search found, or None when the record does not fit
    the controller (another knob, a value the knob does not give back)."""
    try:
        knob = knob_for(ctrl.type, ctrl.settings)
        if knob is None or record.get("knob") != knob.name:
            return None
        base = knob.base(ctrl.settings, res.nominal, control_dt)
        settings = knob.apply(ctrl.settings, base, float(record["scale"]))
        if json.dumps(knob.value(settings)) != json.dumps(record.get("value")):
            return None
    except Exception:  # a damaged record: search again
        return None
    return Calibrated(settings=settings, record=dict(record))


@dataclass
class _Job:
    """The searches of one calibration: by ``controllers[i]`` index."""

    loaded: Any
    model: Any
    plan: CalibrationPlan
    searches: dict[int, _Search]
    keys: dict[int, str | None]
    evaluations: dict[int, int]

    def round(self, pending: dict[int, list[float]], run: BatchRunner) -> None:
        """Run the candidates ``pending`` as one batch; their metrics become search points."""
        by_index = {c.index: c for c in self.loaded.resolution.controllers}
        batch: list[tuple[int, float, Any]] = []
        for i, xs in pending.items():
            srch = self.searches[i]
            srch.rounds += 1
            for x in xs:
                try:
                    settings = srch.settings_at(x)
                except Exception:  # settings the knob cannot make: as a failed run
                    srch.points[x] = None
                    continue
                spec = _spec_for(self.loaded, self.model, self.plan, by_index[i], settings,
                                 len(batch))  # fmt: skip
                batch.append((i, x, spec))
        outcomes = run([b[2] for b in batch]) if batch else []
        for (i, x, _), o in zip(batch, outcomes, strict=True):
            m = None
            if o.status == "completed" and o.metrics is not None:
                v = o.metrics.get(self.plan.metric)
                m = float(v) if v is not None and math.isfinite(v) else None
            self.searches[i].points[x] = m
            self.evaluations[i] += 1

    def next(self, i: int) -> list[float] | None:
        """Search i's next candidates; None when it is on target.

        Raises:
            _Unreachable: it cannot get there.
        """
        srch, plan = self.searches[i], self.plan
        if srch.best() is not None:
            return None
        if srch.rounds < MAX_ROUNDS:
            return srch.next_candidates(plan.metric)
        pts, _, _ = srch.branch()
        near = min((m for _, m in pts), key=lambda m: abs(m - plan.target))
        below = [(x, m) for x, m in pts if m < plan.target]
        above = [(x, m) for x, m in pts if m > plan.target]
        jump = ""
        if below and above:
            (xa, ma), (xb, mb) = below[-1], above[0]
            jump = (
                f"; it jumps from {_fmt(ma)} to {_fmt(mb)} between "
                f"× {srch.factor(xa):.6g} and × {srch.factor(xb):.6g}"
            )
        raise _Unreachable(
            f"controller {srch.label!r}: no {plan.metric} within {100 * plan.tolerance:g} % of "
            f"{plan.target:g} after {MAX_ROUNDS} rounds (nearest {_fmt(near)}{jump})"
        )

    def found(self, i: int) -> Calibrated:
        """Search i's result (after it is on target) and its record."""
        srch, plan = self.searches[i], self.plan
        x = srch.best()
        assert x is not None
        settings = srch.settings_at(x)
        record = {
            "metric": plan.metric,
            "target": plan.target,
            "tolerance": plan.tolerance,
            "achieved": srch.points[x],
            "knob": srch.knob.name,
            "value": srch.knob.value(settings),
            "scale": srch.factor(x),
            "base": _jsonable_value(srch.base),
            "iterations": srch.rounds,
            "evaluations": self.evaluations[i],
            "on": plan.on_meta,
        }
        return Calibrated(settings=settings, record=record)


def _job(loaded: Any, model: Any, plan: CalibrationPlan, store: CalibrationStore,
         out: dict[int, Calibrated]) -> _Job:  # fmt: skip
    """The searches to make: the controllers whose calibration ``store`` does not hold (those
    it holds go into ``out``)."""
    res = loaded.resolution
    dt = loaded.scenario.control_dt_s
    job = _Job(loaded, model, plan, {}, {}, {})
    for ctrl in (c for c in res.controllers if c.index in plan.indices):
        key = _cache_key(_spec_for(loaded, model, plan, ctrl, ctrl.settings, 0),
                         plan.metric, plan.target, plan.tolerance)  # fmt: skip
        text = _key_text(key) if key is not None else None
        known = store.get(text) if text is not None else None
        cal = _rebuilt(ctrl, known, res, dt) if known is not None else None
        if cal is not None:
            out[ctrl.index] = cal
            continue
        knob = knob_for(ctrl.type, ctrl.settings)
        assert knob is not None  # resolve checked it
        base = knob.base(ctrl.settings, res.nominal, dt)
        job.searches[ctrl.index] = _Search(ctrl.label, knob, base, ctrl.settings, plan.target,
                                           plan.tolerance)  # fmt: skip
        job.keys[ctrl.index] = text
        job.evaluations[ctrl.index] = 0
    return job


def calibrate_controllers(
    loaded: Any, model: Any, store: CalibrationStore, *, run: BatchRunner
) -> dict[int, Calibrated]:
    """Calibrate the scenario's controllers (docs/design.md, 'Matched-effort calibration').

    Args:
        loaded: the :class:`~fjr_mj.scenario.Loaded` scenario.
        model: one of its expanded runs (the calibration runs are made from it).
        store: calibrations known (used instead of searching) and found (put there).
        run: runs a batch of specs (:func:`fjr_mj.sweep.run_batch`).

    Returns:
        ``controllers[i]`` index -> :class:`Calibrated`, for the controllers calibrated.

    Raises:
        ScenarioError: at ``calibrate.target``: the target is out of a knob's reach, the
            metric is not monotone, or the search did not converge.
    """
    plan: CalibrationPlan | None = loaded.resolution.calibration
    if plan is None:
        return {}
    out: dict[int, Calibrated] = {}
    job = _job(loaded, model, plan, store, out)
    pending = {i: [0.0] for i in job.searches}
    failed: list[str] = []
    while pending:
        job.round(pending, run)
        nxt: dict[int, list[float]] = {}
        for i in pending:
            try:
                xs = job.next(i)
            except _Unreachable as e:
                failed.append(str(e))
                continue
            if xs is not None:
                nxt[i] = xs
        pending = nxt
    if failed:
        problems = loaded.problems()
        for msg in failed:
            problems.add(("calibrate", "target"), msg)
        problems.raise_if_any()
    for i in job.searches:
        out[i] = job.found(i)
        if job.keys[i] is not None:
            store.put(job.keys[i], out[i].record)  # type: ignore[arg-type]
    return dict(sorted(out.items()))


def calibrate(
    loaded: Any, specs: Sequence[Any], store: CalibrationStore | None = None, *,
    run: BatchRunner,
) -> list[Any]:  # fmt: skip
    """The calibration stage: the expanded runs ``specs`` of ``loaded`` with each calibrated
    controller's settings replaced by the calibrated ones and its record attached
    (``RunSpec.calibration``); the others as they are. Without ``calibrate`` in the scenario:
    ``specs`` unchanged. Arguments and errors: :func:`calibrate_controllers`.
    """
    specs = list(specs)
    if loaded.resolution.calibration is None or not specs:
        return specs
    found = calibrate_controllers(loaded, specs[0], store or CalibrationStore(), run=run)
    index = {c.label: c.index for c in loaded.resolution.controllers}
    out = []
    for s in specs:
        cal = found.get(index[s.controller_label])
        if cal is not None:
            s = dataclasses.replace(s, controller_settings=cal.settings, calibration=cal.record)
        out.append(s)
    return out

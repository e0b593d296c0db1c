"""Resolution: the checks that need several keys at once, and the objects a run is made of.

The nominal parameters (preset + ``overrides``), the controllers' settings, the references,
impacts, sweep axes and Monte Carlo tolerances. Each distinct controller is built once with
the nominal parameters and evaluated at the set-points its references visit, so that a design
that cannot be made (an H-infinity γ that is infeasible) is found here, not during a run.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import TypeAdapter, ValidationError

from fjr_mj.controllers.designs import DesignCache
from fjr_mj.errors import FjrError, InfeasibleError, ParameterError
from fjr_mj.params import GROUPS, TOLERANCES, RobotParams, parse_name, preset
from fjr_mj.reference import (
    MultisineReference,
    Reference,
    SineReference,
    SmoothStepReference,
    StepReference,
)
from fjr_mj.scenario.problems import KeyPath, Problems, key_text, show
from fjr_mj.scenario.schema import (
    MAX_RUNS,
    Label,
    MultisineSpec,
    Scenario,
    SineSpec,
    SmoothStepSpec,
    StepSpec,
    add_validation_errors,
    did_you_mean,
    settings_model,
)
from fjr_mj.simulator import Impact, Load

__all__ = ["ControllerChoice", "Resolved", "resolve"]

#: Set-points a controller is evaluated at when checked: the references at this many evenly
#: spaced times over the run (a step has one).
CHECK_TIMES = 11

_LABEL = TypeAdapter(Label)


@dataclass(frozen=True)
class ControllerChoice:
    """``controllers[index]``: the law, its display name and its settings dataclass."""

    index: int
    type: str
    label: str
    settings: Any


@dataclass(frozen=True)
class Resolved:
    """Everything a scenario's runs are expanded from."""

    name: str
    nominal: RobotParams
    controllers: tuple[ControllerChoice, ...]
    references: tuple[Reference, ...]
    initial_q_rad: tuple[float, ...]
    disturbances: tuple[Impact | Load, ...]
    sweep_axes: tuple[tuple[str, str, tuple[Any, ...]], ...]  # (kind, name, values)
    mc_tolerances: dict[str, float] | None
    mc_seed: int
    n_runs: int
    calibration: Any = None  # fjr_mj.calibration.CalibrationPlan, or None
    #: the set-point designs solved while checking the controllers, for the runs to reuse
    designs: DesignCache = field(default_factory=DesignCache, compare=False, repr=False)


def resolve(
    scn: Scenario,
    source: str = "<scenario>",
    positions: Mapping[tuple[Any, ...], tuple[int, int]] | None = None,
) -> Resolved:
    """Resolve a validated scenario.

    Args:
        scn: the validated keys.
        source, positions: the file and its keys' (line, column), for messages.

    Raises:
        ScenarioError: every problem found, each at its key path.
    """
    problems = Problems(source, positions)
    n = scn.n_links
    nominal = _overrides(scn, preset(scn.model.preset, n), problems)

    labels: list[str] = []
    ctrls = [_controller(c, i, problems, labels) for i, c in enumerate(scn.controllers)]

    init = _per_link(scn.initial.q_link_deg, n, ("initial", "q_link_deg"), problems)
    q0 = init if init is not None else (0.0,) * n
    refs = _references(scn, q0, problems)
    dists = _disturbances(scn, problems)
    axes = _sweep_axes(scn, problems)
    mc_seed, tol = _monte_carlo(scn, problems)

    grid = math.prod(len(v) for _, _, v in axes)
    samples = scn.monte_carlo.samples if scn.monte_carlo is not None else 1
    n_targets = max(1, len(refs))
    total = len(scn.controllers) * n_targets * grid * samples
    if total > MAX_RUNS:
        where = ("monte_carlo", "samples") if samples > 1 else ("sweep",) if axes else ()
        problems.add(
            where,
            f"expected at most {MAX_RUNS} runs per scenario, got {len(scn.controllers)} "
            f"controller(s) x {n_targets} target(s) x {grid} sweep point(s) x {samples} "
            f"sample(s) = {total} runs",
        )

    good = [c for c in ctrls if c is not None]
    cal = _calibration(scn, good, q0, problems) if scn.calibrate is not None else None
    designs = DesignCache()
    if nominal is not None and not problems:
        _check_controllers(scn, good, nominal, refs, q0, problems, designs)
    problems.raise_if_any()
    assert nominal is not None
    return Resolved(
        name=scn.name or Path(source).stem,
        nominal=nominal,
        controllers=tuple(c for c in ctrls if c is not None),
        references=tuple(refs),
        initial_q_rad=q0,
        disturbances=tuple(dists),
        sweep_axes=tuple(axes),
        mc_tolerances=tol,
        mc_seed=mc_seed,
        n_runs=total,
        calibration=cal,
        designs=designs,
    )


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------


def _name_problem(name: str, n: int) -> str | None:
    """Why ``name`` is not a parameter name of an n-link model (None: it is one)."""
    try:
        parse_name(name, n)
    except ParameterError as e:
        return str(e).removeprefix(f"parameter name {name!r}: ")
    return None


def _nullable(name: str) -> bool:
    """Whether a parameter accepts null (None), e.g. motor.voltage_limit."""
    group, _, fld = parse_name(name)
    hint = typing.get_type_hints(GROUPS[group]).get(fld)
    return hint is not None and type(None) in typing.get_args(hint)


_NULLABLE_TEXT = "null only for optional parameters such as motor.voltage_limit"


def _conflicts(named: Sequence[tuple[KeyPath, str]], n: int, problems: Problems) -> bool:
    """Report each parameter given two ways (``link.mass`` and ``link[1].mass``, or
    ``link[1].mass`` and ``link[01].mass``) at its later spelling; whether any was.

    ``named``: (key path, parameter name) pairs; names that do not parse are skipped (they
    are reported on their own).
    """
    seen: list[tuple[KeyPath, str, int | None, str]] = []
    found = False
    for path, name in named:
        try:
            group, idx, fld = parse_name(name, n)
        except ParameterError:
            continue
        for p0, g0, i0, f0 in seen:
            if (g0, f0) == (group, fld) and (i0 is None or idx is None or i0 == idx):
                both = idx if idx is not None else i0
                joint = f"{group}.{fld}" if both is None else f"{group}[{both + 1}].{fld}"
                problems.add(
                    path,
                    f"conflicts with {key_text(p0)}: both give {joint}; give each parameter "
                    "one way only",
                )
                found = True
                break
        seen.append((path, group, idx, fld))
    return found


def _overrides(scn: Scenario, base: RobotParams, problems: Problems) -> RobotParams | None:
    good = True
    for k, v in scn.overrides.items():
        why = _name_problem(k, scn.n_links)
        if why is not None:
            problems.add(("overrides", k), why)
            good = False
        elif v is None and not _nullable(k):
            problems.add(("overrides", k), f"expected a number, got None ({_NULLABLE_TEXT})")
            good = False
    named = [(("overrides", k), k) for k in scn.overrides]
    if _conflicts(named, scn.n_links, problems) or not good:
        return None
    try:
        return base.with_values(scn.overrides)
    except ParameterError as e:
        culprit: tuple[str, ...] = ("overrides",)
        for k, v in scn.overrides.items():
            try:
                base.with_values({k: v})
            except ParameterError:
                culprit = ("overrides", k)
                break
        problems.add(culprit, str(e))
        return None


# --------------------------------------------------------------------------------------------
# Controllers
# --------------------------------------------------------------------------------------------


def _controller(
    entry: Mapping[str, Any], i: int, problems: Problems, used_labels: list[str]
) -> ControllerChoice | None:
    from fjr_mj.controllers.registry import CONTROLLERS

    path = ("controllers", i)
    valid_types = ", ".join(CONTROLLERS)
    if "type" not in entry:
        problems.add(path + ("type",), f"required key is missing; valid types: {valid_types}")
        return None
    tname = entry["type"]
    if not isinstance(tname, str) or tname not in CONTROLLERS:
        hint = did_you_mean(tname, list(CONTROLLERS)) if isinstance(tname, str) else ""
        problems.add(
            path + ("type",),
            f"unknown controller type {show(tname)}{hint}; valid types: {valid_types}",
        )
        return None
    ctype = CONTROLLERS[tname]
    names = [f.name for f in fields(ctype.settings)]
    given = {k: v for k, v in entry.items() if k != "type"}
    label = tname
    if "label" in given and "label" not in names:
        try:
            label = _LABEL.validate_python(given.pop("label"))
        except ValidationError as e:
            add_validation_errors(e, problems, prefix=path + ("label",))
            return None
    try:
        model = settings_model(ctype.settings).model_validate(given)
    except ValidationError as e:
        add_validation_errors(
            e,
            problems,
            prefix=path,
            valid_keys=names,
            unknown_key=f"unknown setting of controller {tname!r}",
            valid_label="valid settings",
        )
        return None
    values = {k: getattr(model, k) for k in given}
    settings = _settings(ctype.name, ctype.settings, values, path, problems)
    if settings is None:
        return None
    if label in used_labels:  # a repeated label gets a suffix no other controller has
        k = i + 1
        while f"{label}{k}" in used_labels:
            k += 1
        label = f"{label}{k}"
    used_labels.append(label)
    return ControllerChoice(index=i, type=tname, label=label, settings=settings)


_BUILD_ERRORS = (ParameterError, ValueError, TypeError)


def _settings(
    tname: str, cls: type, values: dict[str, Any], path: tuple[Any, ...], problems: Problems
) -> Any:
    """The settings dataclass; its own checks' errors go to the key that fails on its own."""
    try:
        return cls(**values)
    except _BUILD_ERRORS as e:
        whole = e
    culprits = []
    for k, v in values.items():
        try:
            cls(**{k: v})
        except _BUILD_ERRORS as e:
            culprits.append((k, e))
    for k, e in culprits:
        problems.add(path + (k,), str(e).removeprefix(f"{tname}.{k}: "))
    if not culprits:
        problems.add(path, str(whole))
    return None


def _design_path(entry: Mapping[str, Any], i: int) -> tuple[Any, ...]:
    for key in ("gamma", "outer"):
        if key in entry:
            return ("controllers", i, key)
    return ("controllers", i)


def _check_controllers(
    scn: Scenario,
    ctrls: Sequence[ControllerChoice],
    nominal: RobotParams,
    refs: Sequence[Reference],
    q0: tuple[float, ...],
    problems: Problems,
    designs: DesignCache,
) -> None:
    """Build each distinct controller once and evaluate it at its references' set-points (the
    designs solved go into ``designs``)."""
    from fjr_mj.controllers.registry import CONTROLLERS

    seen: set[Any] = set()
    for c in ctrls:
        key: Any = (c.type, c.settings)
        try:
            if key in seen:
                continue
            seen.add(key)
        except TypeError:  # unhashable settings: check each
            pass
        entry = scn.controllers[c.index]
        try:
            ctrl = CONTROLLERS[c.type].build_shared(nominal, c.settings, scn.control_dt_s, designs)
        except InfeasibleError as e:
            problems.add(_design_path(entry, c.index), f"no feasible design: {e}")
            continue
        except FjrError as e:
            problems.add(
                ("controllers", c.index),
                f"cannot build controller {c.label!r} with the nominal parameters: {e}",
            )
            continue
        where = _infeasible_set_point(ctrl, nominal, refs, scn.duration_s)
        if where is not None:
            q_deg, e = where
            problems.add(
                _design_path(entry, c.index),
                f"no feasible design at the set-point {q_deg} deg: {e}",
            )


def _infeasible_set_point(
    ctrl: Any, nominal: RobotParams, refs: Sequence[Reference], duration_s: float
) -> tuple[str, InfeasibleError] | None:
    """Call the controller at rest on each reference's set-points; the first infeasible one.

    Other errors are left to the run, which reports them.
    """
    from fjr_mj.controllers.base import Measurement
    from fjr_mj.simulator import static_equilibrium

    n = nominal.n_links
    visited: set[tuple[float, ...]] = set()
    try:
        for ref in refs:
            for t in np.linspace(0.0, duration_s, CHECK_TIMES):
                sample = ref.sample(float(t))
                q = np.asarray(sample.q, dtype=float)
                key = tuple(np.round(q, 9))
                if key in visited:
                    continue
                visited.add(key)
                meas = Measurement(
                    t=float(t),
                    q=q,
                    dq=np.zeros(n),
                    theta=static_equilibrium(nominal, q),
                    dtheta=np.zeros(n),
                )
                try:
                    ctrl(meas, sample)
                except InfeasibleError as e:
                    q_deg = ", ".join(f"{math.degrees(v):.6g}" for v in q)
                    return (f"[{q_deg}]" if n > 1 else q_deg), e
        ctrl.reset()
    except Exception:  # not a design problem: the run reports it, with its traceback
        pass
    return None


# --------------------------------------------------------------------------------------------
# Angles and references
# --------------------------------------------------------------------------------------------


def _count(n: int, one: str = "number", many: str = "numbers") -> str:
    return f"{n} {one if n == 1 else many}"


def _deg(v: float) -> str:
    return f"{v:g}"


def _per_link(
    x: float | list[float], n: int, path: tuple[Any, ...], problems: Problems
) -> tuple[float, ...] | None:
    """A number (every link) or a list of n numbers, degrees -> rad tuple."""
    vals = [x] if isinstance(x, float) else list(x)
    if len(vals) != n and not isinstance(x, float):
        problems.add(
            path, f"expected a number or a list of {_count(n)} (one per link), got {show(x)}"
        )
        return None
    if len(vals) == 1:
        vals = vals * n
    return tuple(math.radians(v) for v in vals)


def _targets(x: Any, n: int, path: tuple[Any, ...], problems: Problems) -> list[tuple[float, ...]]:
    """target_deg -> one rad tuple (length n) per run."""
    if isinstance(x, float):
        return [(math.radians(x),) * n]
    if not x:
        problems.add(path, "expected at least one target, got []")
        return []
    if n > 1 and len(x) > 1 and all(isinstance(v, float) for v in x):
        runs = ", ".join("[" + ", ".join([_deg(v)] * n) + "]" for v in x)
        if len(x) == n:
            one = "[[" + ", ".join(_deg(v) for v in x) + "]]"
            alt = f"{one} for one run with one angle per link, or "
        else:
            alt = f"one inner list of {n} angles per run (one angle per link), or "
        problems.add(
            path,
            f"a list of numbers is ambiguous on a {n}-link model; write {alt}[{runs}] for "
            f"{len(x)} runs with every link at the same angle",
        )
        return []
    out: list[tuple[float, ...]] = []
    for i, item in enumerate(x):
        if isinstance(item, float):
            out.append((math.radians(item),) * n)
        elif len(item) != n:
            problems.add(
                path + (i,),
                f"expected a list of {_count(n)} (one angle per link, model.links = {n}), "
                f"got {show(item)}",
            )
        else:
            out.append(tuple(math.radians(v) for v in item))
    return out


def _references(scn: Scenario, q0: tuple[float, ...], problems: Problems) -> list[Reference]:
    n = scn.n_links
    r = scn.reference
    path = ("reference", "target_deg")
    try:
        if isinstance(r, StepSpec):
            return [StepReference(t) for t in _targets(r.target_deg, n, path, problems)]
        if isinstance(r, SmoothStepSpec):
            return [
                SmoothStepReference(q0, t, r.ramp_s, r.start_s)
                for t in _targets(r.target_deg, n, path, problems)
            ]
        if isinstance(r, SineSpec):
            off = _per_link(r.offset_deg, n, ("reference", "offset_deg"), problems)
            amp = _per_link(r.amplitude_deg, n, ("reference", "amplitude_deg"), problems)
            if off is None or amp is None:
                return []
            return [SineReference(off, amp, r.frequency_hz, math.radians(r.phase_deg))]
        assert isinstance(r, MultisineSpec)
        return _multisine(r, n, problems)
    except ValueError as e:
        problems.add(("reference",), str(e))
        return []


def _multisine(r: MultisineSpec, n: int, problems: Problems) -> list[Reference]:
    off = _per_link(r.offset_deg, n, ("reference", "offset_deg"), problems)
    nf = len(r.frequencies_hz)
    amp = [r.amplitude_deg] if isinstance(r.amplitude_deg, float) else list(r.amplitude_deg)
    good = off is not None
    if len(amp) not in (1, nf):
        problems.add(
            ("reference", "amplitude_deg"),
            f"expected a number or a list of {nf} numbers (one per frequency), "
            f"got {show(r.amplitude_deg)}",
        )
        good = False
    phases = None
    if r.phases_deg is not None:
        if len(r.phases_deg) != nf:
            problems.add(
                ("reference", "phases_deg"),
                f"expected {nf} numbers (one per frequency), got {show(r.phases_deg)}",
            )
            good = False
        phases = tuple(math.radians(p) for p in r.phases_deg)
    if len(set(r.frequencies_hz)) != nf:
        problems.add(
            ("reference", "frequencies_hz"),
            f"expected distinct frequencies, got {show(r.frequencies_hz)}",
        )
        good = False
    if not good:
        return []
    assert off is not None
    amps = tuple(math.radians(a) for a in amp)
    return [MultisineReference(off, amps, tuple(r.frequencies_hz), phases)]


def _calibration(
    scn: Scenario, ctrls: Sequence[ControllerChoice], q0: tuple[float, ...], problems: Problems
) -> Any:
    """``calibrate`` -> a :class:`fjr_mj.calibration.CalibrationPlan` (None after problems)."""
    from fjr_mj.calibration import KNOBS, CalibrationPlan, knob_for

    cal = scn.calibrate
    assert cal is not None
    n = scn.n_links
    path = ("calibrate", "on", "target_deg")
    target = _per_link(cal.on.target_deg, n, path, problems)
    r = scn.reference
    ref: Reference | None = None
    if target is not None:
        if isinstance(r, StepSpec):
            ref = StepReference(target)
        elif isinstance(r, SmoothStepSpec):
            ref = SmoothStepReference(q0, target, r.ramp_s, r.start_s)
        else:
            problems.add(
                ("calibrate",),
                f"expected a step or smooth_step reference to calibrate on, got reference type "
                f"{r.type!r}",
            )
    if ref is not None and scn.initial.at_reference and isinstance(r, StepSpec):
        problems.add(
            ("initial", "at_reference"),
            "calibrate needs a run that moves: with a step and at_reference the calibration run "
            "would start at rest at its own target",
        )
    labels = {c.label: c for c in ctrls}
    chosen: list[ControllerChoice] = []
    if cal.controllers is None:
        chosen = list(ctrls)
    else:
        for j, lab in enumerate(cal.controllers):
            if lab not in labels:
                problems.add(
                    ("calibrate", "controllers", j),
                    f"no controller labelled {lab!r}; labels: {', '.join(labels)}",
                )
            elif labels[lab] not in chosen:
                chosen.append(labels[lab])
    for c in chosen:
        if knob_for(c.type, c.settings) is None:
            where: tuple[Any, ...] = ("calibrate",)
            if cal.controllers is not None:
                where = ("calibrate", "controllers", cal.controllers.index(c.label))
            problems.add(
                where,
                f"controller {c.label!r} (type {c.type!r}) has no effort knob to calibrate "
                f"(knobs: {', '.join(KNOBS)}); list the others under calibrate.controllers",
            )
    if problems.has(("calibrate",)) or ref is None:
        return None
    start = tuple(ref.sample(0.0).q) if scn.initial.at_reference else q0
    return CalibrationPlan(
        metric=cal.metric,
        target=cal.target,
        tolerance=cal.tolerance,
        reference=ref,
        initial_q_rad=tuple(float(v) for v in start),
        indices=tuple(c.index for c in chosen),
    )


# --------------------------------------------------------------------------------------------
# Impacts, sweeps, Monte Carlo
# --------------------------------------------------------------------------------------------


def _disturbances(scn: Scenario, problems: Problems) -> list[Impact | Load]:
    n = scn.n_links
    out: list[Impact | Load] = []
    for i, d in enumerate(scn.disturbances):
        path = ("disturbances", i)
        if d.link > n:
            problems.add(
                path + ("link",),
                f"expected a link number from 1 to {n} (model.links = {n}), got {d.link}",
            )
        start, key = (d.at_s, "at_s") if d.type == "impact" else (d.from_s, "from_s")
        if start >= scn.duration_s:
            problems.add(
                path + (key,),
                f"expected a time within the run, 0 <= {key} < duration_s = "
                f"{scn.duration_s:g} s, got {start:g}",
            )
        if d.type == "load":
            out.append(Load(link=d.link, torque_Nm=d.torque_Nm, from_s=d.from_s, until_s=d.until_s))
            continue
        out.append(Impact(link=d.link, at_s=d.at_s, torque_Nm=d.torque_Nm, duration_s=d.duration_s))
    return out


def _sweep_axes(scn: Scenario, problems: Problems) -> list[tuple[str, str, tuple[Any, ...]]]:
    axes: list[tuple[str, str, tuple[Any, ...]]] = []
    if scn.sweep is None:
        return axes
    for kind, table in (("scale", scn.sweep.scale), ("set", scn.sweep.set_)):
        for k, vals in table.items():
            path = ("sweep", kind, k)
            why = _name_problem(k, scn.n_links)
            if why is not None:
                problems.add(path, why)
            elif not vals:
                problems.add(path, "expected a non-empty list of values, got []")
            elif kind == "set" and None in vals and not _nullable(k):
                problems.add(path, f"expected numbers, got {show(vals)} ({_NULLABLE_TEXT})")
            else:
                axes.append((kind, k, tuple(vals)))
    _conflicts([(("sweep", kind, k), k) for kind, k, _ in axes], scn.n_links, problems)
    if not axes and not problems.has(("sweep",)):
        problems.add(("sweep",), "expected at least one key under sweep.scale or sweep.set")
    return axes


def _monte_carlo(scn: Scenario, problems: Problems) -> tuple[int, dict[str, float] | None]:
    mc = scn.monte_carlo
    if mc is None:
        return scn.seed, None
    seed = scn.seed if mc.seed is None else mc.seed
    if mc.tolerances is None:
        return seed, dict(TOLERANCES)
    tol: dict[str, float] = {}
    for k, v in mc.tolerances.items():
        path = ("monte_carlo", "tolerances", k)
        why = _name_problem(k, scn.n_links)
        if why is not None:
            problems.add(path, why)
        elif parse_name(k, scn.n_links)[1] is not None:
            problems.add(path, "expected an unindexed name (the tolerance applies to every joint)")
        else:
            tol[k] = v
    return seed, tol

"""Scenario files: the YAML schema (DESIGN §5), its validation, and the expansion into runs.

A scenario parses (``yaml.safe_load``) into the frozen, typed :class:`Scenario` (pydantic v2,
unknown keys rejected, defaults in the schema), is checked against the physics (parameter
names, RobotParams consistency, controller settings, list shapes, timing), and expands into
one :class:`RunSpec` per controller × reference target × sweep point × Monte Carlo sample::

    name: step_pd                       # optional, defaults to the file stem
    description: ...                    # optional, free text
    model: {links: 1, preset: paper_sec6}
    overrides: {friction.coulomb: 0.1, motor.voltage_limit: 24, link[2].mass: 0.5}
    controllers:
      - {type: pd, kp: 20, kd: 5}       # `type` picks the law, the rest are its settings
      - {type: pd, label: soft, kp: 5}  # optional `label` names it in run ids and tables
    reference: {type: step, target_deg: [90, 180]}
    initial: {q_link_deg: [0]}
    disturbances:
      - {type: impact, link: 1, at_s: 4.0, torque_Nm: 3.0, duration_s: 0.05}
    duration_s: 10
    timestep_s: 0.0005
    control_dt_s: 0.001
    integrator: RK4
    sweep: {scale: {link.mass: [0.5, 1.0, 1.5]}, set: {joint.stiffness: [3, 4]}}
    monte_carlo: {samples: 20, seed: 1, tolerances: {link.mass: 0.09}}
    seed: 0

Reference targets (``target_deg`` of ``step`` and ``smooth_step``):

- a number: one run, every link commanded to it;
- a list of numbers: one run per number, every link commanded to it;
- a list of lists: one run per inner list, which holds one angle per link (length n).

Errors are :class:`~fjr_mj.errors.ScenarioError` whose message names the file, the key path
(``controllers[0].kp``, ``overrides["link[3].mass"]``) and what was expected and what came;
all problems found are reported together.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import itertools
import json
import math
import re
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    TypeAdapter,
    ValidationError,
    field_validator,
)

from fjr_mj.errors import FjrError, ParameterError, ScenarioError
from fjr_mj.params import GROUPS, PRESETS, TOLERANCES, RobotParams, parse_name, preset
from fjr_mj.reference import (
    MultisineReference,
    Reference,
    SineReference,
    SmoothStepReference,
    StepReference,
)

__all__ = [
    "Scenario",
    "RunSpec",
    "Disturbance",
    "INTEGRATORS",
    "load_scenario",
    "parse_scenario",
    "expand",
    "with_duration",
    "builtin_scenarios",
    "resolve_scenario_path",
]

INTEGRATORS = ("Euler", "RK4", "implicit", "implicitfast")


# --------------------------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------------------------


class _Base(BaseModel):
    # strict: a string is never a number, a number never a bool.
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class ModelSpec(_Base):
    """``model``: the number of links and the parameter preset."""

    links: int = Field(1, ge=1, le=7)
    preset: str = "paper_sec6"

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, v: str) -> str:
        if v not in PRESETS:
            raise ValueError(f"expected one of {', '.join(PRESETS)}")
        return v


class StepSpec(_Base):
    """``reference: {type: step, target_deg}``: constant targets from t = 0."""

    type: Literal["step"]
    target_deg: Any


class SmoothStepSpec(_Base):
    """``reference: {type: smooth_step, target_deg, ramp_s, start_s}``: degree-9 ramps."""

    type: Literal["smooth_step"]
    target_deg: Any
    ramp_s: float = Field(2.0, gt=0)
    start_s: float = Field(0.0, ge=0)


class SineSpec(_Base):
    """``reference: {type: sine, offset_deg, amplitude_deg, frequency_hz, phase_deg}``."""

    type: Literal["sine"]
    offset_deg: Any = 0.0
    amplitude_deg: Any
    frequency_hz: float = Field(gt=0)
    phase_deg: float = 0.0


class MultisineSpec(_Base):
    """``reference: {type: multisine, offset_deg, amplitude_deg, frequencies_hz, phases_deg}``."""

    type: Literal["multisine"]
    offset_deg: Any = 0.0
    amplitude_deg: Any
    frequencies_hz: list[Annotated[float, Field(gt=0)]] = Field(min_length=1)
    phases_deg: list[float] | None = None


ReferenceSpec = Annotated[
    StepSpec | SmoothStepSpec | SineSpec | MultisineSpec, Field(discriminator="type")
]
_REFERENCE_MODELS = {
    "step": StepSpec,
    "smooth_step": SmoothStepSpec,
    "sine": SineSpec,
    "multisine": MultisineSpec,
}


class InitialSpec(_Base):
    """``initial``: link angles at t = 0 (a number for every link, or one per link)."""

    q_link_deg: Any = 0.0


class ImpactSpec(_Base):
    """``disturbances[i]``: a torque pulse on a link."""

    type: Literal["impact"] = "impact"
    link: int = Field(1, ge=1)
    at_s: float = Field(ge=0)
    torque_Nm: float
    duration_s: float = Field(0.05, gt=0)


class SweepSpec(_Base):
    """``sweep``: ``scale`` multiplies, ``set`` assigns; their keys span a grid."""

    scale: dict[str, list[float]] = Field(default_factory=dict)
    set_: dict[str, list[float | None]] = Field(default_factory=dict, alias="set")


class MonteCarloSpec(_Base):
    """``monte_carlo``: samples uniform within each parameter's relative tolerance."""

    samples: int = Field(ge=1)
    seed: int | None = Field(None, ge=0)
    tolerances: dict[str, float] | None = None


class Scenario(_Base):
    """A parsed scenario file (see the module docstring). Build with :func:`load_scenario`."""

    name: str | None = None
    description: str = ""
    model: ModelSpec = ModelSpec()
    overrides: dict[str, float | None] = Field(default_factory=dict)
    controllers: list[dict[str, Any]] = Field(min_length=1)
    reference: ReferenceSpec
    initial: InitialSpec = InitialSpec()
    disturbances: list[ImpactSpec] = Field(default_factory=list)
    duration_s: float = Field(10.0, gt=0)
    timestep_s: float = Field(0.0005, gt=0)
    control_dt_s: float = Field(0.001, gt=0)
    integrator: str = "RK4"
    sweep: SweepSpec | None = None
    monte_carlo: MonteCarloSpec | None = None
    seed: int = Field(0, ge=0)

    _source: str = PrivateAttr(default="<scenario>")
    _resolved: _Resolved | None = PrivateAttr(default=None)

    @field_validator("integrator")
    @classmethod
    def _known_integrator(cls, v: str) -> str:
        if v not in INTEGRATORS:
            raise ValueError(f"expected one of {', '.join(INTEGRATORS)}")
        return v

    @property
    def source(self) -> str:
        """The file this scenario came from (or ``<scenario>``)."""
        return self._source

    @property
    def n_links(self) -> int:
        return self.model.links

    def resolved(self) -> _Resolved:
        if self._resolved is None:
            self._resolved = _resolve(self, self._source)
        return self._resolved

    def nominal_params(self) -> RobotParams:
        """The controller's model: the preset with ``overrides`` (never sweep or Monte Carlo)."""
        return self.resolved().nominal

    def references(self) -> list[Reference]:
        """One reference per target of ``reference``."""
        return list(self.resolved().references)


_SECTION_MODELS: dict[str, type[BaseModel]] = {
    "": Scenario,
    "model": ModelSpec,
    "initial": InitialSpec,
    "disturbances": ImpactSpec,
    "sweep": SweepSpec,
    "monte_carlo": MonteCarloSpec,
}


# --------------------------------------------------------------------------------------------
# Run specs
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Disturbance:
    """A torque pulse ``torque_Nm`` on link ``link`` (1-based) over [at_s, at_s + duration_s)."""

    link: int
    at_s: float
    torque_Nm: float
    duration_s: float
    type: str = "impact"

    def to_meta(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


Pairs = tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class RunSpec:
    """One run of a scenario: everything needed to simulate it, picklable.

    The plant is the preset with ``overrides``, then ``sweep_set`` assigned, then
    ``sweep_scale`` and ``mc_scale`` multiplied; the controller is always built with the
    nominal parameters (preset + ``overrides``).

    Attributes:
        id: filename-safe, unique within the scenario, stable (e.g. ``000-pd-90deg``).
        index: position in the expansion.
        scenario: scenario name.
        n_links, preset: the model.
        overrides: absolute values shared by plant and controller.
        sweep_set, sweep_scale: this sweep point's assigned values and scale factors.
        mc_sample: Monte Carlo sample number (None without Monte Carlo).
        mc_scale: the sample's per-joint scale factors (indexed names).
        controller_type, controller_label: the law and its display name.
        controller_settings: the law's settings dataclass.
        reference: the reference (a frozen dataclass of :mod:`fjr_mj.reference`).
        initial_q_rad: link angles at t = 0, rad.
        disturbances: impacts.
        duration_s, timestep_s, control_dt_s, integrator: timing.
        seed: the scenario's seed.
    """

    id: str
    index: int
    scenario: str
    n_links: int
    preset: str
    overrides: Pairs
    sweep_set: Pairs
    sweep_scale: Pairs
    mc_sample: int | None
    mc_scale: Pairs
    controller_type: str
    controller_label: str
    controller_settings: Any
    reference: Any
    initial_q_rad: tuple[float, ...]
    disturbances: tuple[Disturbance, ...]
    duration_s: float
    timestep_s: float
    control_dt_s: float
    integrator: str
    seed: int

    def nominal_params(self) -> RobotParams:
        """Preset + overrides: what the controller is designed with."""
        return preset(self.preset, self.n_links).with_values(dict(self.overrides))

    def plant_params(self) -> RobotParams:
        """The simulated plant: nominal, then sweep ``set``, then sweep and Monte Carlo scales."""
        p = self.nominal_params()
        if self.sweep_set:
            p = p.with_values(dict(self.sweep_set))
        if self.sweep_scale:
            p = p.scaled(dict(self.sweep_scale))
        if self.mc_scale:
            p = p.scaled(dict(self.mc_scale))
        return p

    def controller_meta(self) -> dict[str, Any]:
        """``{"type": ..., **settings}`` (JSON-ready), plus ``label`` where it differs."""
        out: dict[str, Any] = {"type": self.controller_type}
        out.update(_jsonable(_settings_dict(self.controller_settings)))
        if self.controller_label != self.controller_type:
            out["label"] = self.controller_label
        return out

    def applied(self) -> dict[str, Any]:
        """What was done to the preset for this run's plant: ``{"set": {...}, "scale": {...}}``."""
        scale: dict[str, float] = dict(self.sweep_scale)
        for k, v in self.mc_scale:
            scale[k] = scale.get(k, 1.0) * v
        return {"set": {**dict(self.overrides), **dict(self.sweep_set)}, "scale": scale}

    @property
    def step_target_rad(self) -> tuple[float, ...] | None:
        """Final angle of a step-like reference (for rise/settling/overshoot), else None."""
        return getattr(self.reference, "final_rad", None)


def _settings_dict(settings: Any) -> dict[str, Any]:
    if dataclasses.is_dataclass(settings):
        return {f.name: getattr(settings, f.name) for f in fields(settings)}
    return dict(settings)


def _jsonable(x: Any) -> Any:
    """JSON-ready copy: tuples and arrays to lists, numpy scalars to Python, dataclasses and
    enums to their fields and values, non-finite floats to None, complex to real (or
    ``{"re", "im"}``), anything else to its string."""
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return _jsonable(x.item())
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return _jsonable(_settings_dict(x))
    if hasattr(x, "value") and hasattr(type(x), "__members__"):  # enums
        return _jsonable(x.value)
    if isinstance(x, complex):
        return _jsonable(x.real) if x.imag == 0 else {"re": x.real, "im": x.imag}
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return str(x)


# --------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------


_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def _path(loc: Iterable[Any]) -> str:
    """Key path text, e.g. controllers[0].kp or overrides["link.mass"] (from a pydantic loc)."""
    out = ""
    for p in loc:
        if isinstance(p, int):
            out += f"[{p}]"
        elif _IDENT.match(str(p)):
            out += ("." if out else "") + str(p)
        else:
            out += f'["{p}"]'
    return out or "(top level)"


def _show(x: Any) -> str:
    s = repr(x)
    return s if len(s) <= 80 else s[:77] + "..."


class _Errors:
    """Collects (key path, message) pairs and raises them as one ScenarioError."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.items: list[tuple[str, str]] = []

    def add(self, path: str, msg: str) -> None:
        self.items.append((path, msg))

    def raise_if_any(self) -> None:
        if not self.items:
            return
        if len(self.items) == 1:
            path, msg = self.items[0]
            raise ScenarioError(f"{self.source}: {path}: {msg}")
        lines = [f"{self.source}: {len(self.items)} problems:"]
        lines += [f"  {path}: {msg}" for path, msg in self.items]
        raise ScenarioError("\n".join(lines))


def _model_at(loc: tuple[Any, ...], data: Any) -> type[BaseModel] | None:
    keys = [p for p in loc if isinstance(p, str)]
    if keys and keys[0] == "reference":
        ref = data.get("reference") if isinstance(data, Mapping) else None
        tag = ref.get("type") if isinstance(ref, Mapping) else None
        return _REFERENCE_MODELS.get(tag) if isinstance(tag, str) else None
    return _SECTION_MODELS.get(".".join(keys))


def _pydantic_errors(e: ValidationError, data: Any, errors: _Errors) -> None:
    for err in e.errors():
        loc = tuple(err["loc"])
        # Drop the discriminator tag pydantic inserts: ('reference', 'step', 'target_deg').
        if len(loc) >= 2 and loc[0] == "reference" and loc[1] in _REFERENCE_MODELS:
            loc = (loc[0],) + loc[2:]
        kind = err["type"]
        msg = err["msg"]
        got = err.get("input")
        if kind == "extra_forbidden":
            model = _model_at(loc[:-1], data)
            valid = ""
            if model is not None:
                names = [f.alias or n for n, f in model.model_fields.items()]
                valid = f"; valid keys: {', '.join(names)}"
            errors.add(_path(loc), f"unknown key{valid}")
            continue
        if kind == "missing":
            errors.add(_path(loc), "required key is missing")
            continue
        if kind == "union_tag_invalid":
            ctx = err.get("ctx", {})
            errors.add(
                _path(loc) + ".type",
                f"unknown type {ctx.get('tag')!r}; expected one of {ctx.get('expected_tags')}",
            )
            continue
        if kind == "union_tag_not_found":
            errors.add(
                _path(loc) + ".type",
                f"required key is missing; expected one of "
                f"{', '.join(map(repr, _REFERENCE_MODELS))}",
            )
            continue
        if kind == "too_short":
            need = err.get("ctx", {}).get("min_length", 1)
            have = len(got) if hasattr(got, "__len__") else got
            errors.add(
                _path(loc), f"expected at least {_numbers(need, 'entry', 'entries')}, got {have}"
            )
            continue
        if kind == "value_error":
            msg = msg.removeprefix("Value error, ")
        msg = re.sub(r"^Input should be (greater|less)", r"expected a value \1", msg)
        msg = msg.replace("Input should be", "expected")
        if msg.startswith("expected ") or kind == "value_error":
            msg = f"{msg}, got {_show(got)}"
        errors.add(_path(loc), msg)


def _numbers(n: int, one: str = "number", many: str = "numbers") -> str:
    return f"{n} {one if n == 1 else many}"


def _strip_name_prefix(msg: str) -> str:
    """'parameter name 'x': index 3 out of range' -> 'index 3 out of range'."""
    return re.sub(r"^parameter name '[^']*': ", "", msg)


# --------------------------------------------------------------------------------------------
# Resolution: physics checks that need several keys at once
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Controller:
    type: str
    label: str
    settings: Any


@dataclass(frozen=True)
class _Resolved:
    name: str
    nominal: RobotParams
    controllers: tuple[_Controller, ...]
    references: tuple[Reference, ...]
    initial_q_rad: tuple[float, ...]
    disturbances: tuple[Disturbance, ...]
    sweep_axes: tuple[tuple[str, str, tuple[Any, ...]], ...]  # (kind, name, values)
    mc_tolerances: dict[str, float] | None
    mc_seed: int


def _number_list(x: Any) -> list[float] | None:
    """[floats] for a number or a flat list of numbers, else None."""
    if _is_number(x):
        return [float(x)]
    if isinstance(x, list) and x and all(_is_number(v) for v in x):
        return [float(v) for v in x]
    return None


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _per_link(x: Any, n: int, path: str, errors: _Errors) -> tuple[float, ...] | None:
    """A number (every link) or a list of n numbers, degrees -> rad tuple."""
    vals = _number_list(x)
    if (
        vals is None
        or (len(vals) != 1 and len(vals) != n)
        or (isinstance(x, list) and len(vals) == 1 and n != 1)
    ):
        errors.add(
            path, f"expected a number or a list of {_numbers(n)} (one per link), got {_show(x)}"
        )
        return None
    if len(vals) == 1:
        vals = vals * n
    return tuple(math.radians(v) for v in vals)


def _targets(x: Any, n: int, path: str, errors: _Errors) -> list[tuple[float, ...]]:
    """target_deg -> one rad tuple (length n) per run."""
    expected = (
        "expected a number, a list of numbers (one run each, applied to every link) or a list "
        f"of lists of {_numbers(n)} (one run each, one angle per link)"
    )
    if _is_number(x):
        return [(math.radians(float(x)),) * n]
    if not isinstance(x, list) or not x:
        errors.add(path, f"{expected}, got {_show(x)}")
        return []
    out: list[tuple[float, ...]] = []
    for i, item in enumerate(x):
        if _is_number(item):
            out.append((math.radians(float(item)),) * n)
        elif isinstance(item, list):
            vals = _number_list(item)
            if vals is None or len(vals) != n:
                errors.add(
                    f"{path}[{i}]",
                    f"expected a list of {_numbers(n)} (one angle per "
                    f"link, model.links = {n}), got {_show(item)}",
                )
                continue
            out.append(tuple(math.radians(v) for v in vals))
        else:
            errors.add(f"{path}[{i}]", f"{expected}, got {_show(item)}")
    return out


_TYPE_CACHE: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _TYPE_CACHE:
        try:
            _TYPE_CACHE[cls] = typing.get_type_hints(cls)
        except Exception:  # unresolvable annotations: fall back to construction checks only
            _TYPE_CACHE[cls] = {}
    return _TYPE_CACHE[cls]


def _check_setting(hint: Any, value: Any) -> tuple[Any, str | None]:
    """Validate one setting value against its annotation (strict; lists allowed for tuples)."""
    if hint is None or hint is Any:
        return value, None
    try:
        adapter = TypeAdapter(hint)
    except Exception:
        return value, None
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        return value, None
    try:
        return adapter.validate_json(text, strict=True), None
    except ValidationError as e:
        first = e.errors()[0]
        loc = "".join(f"[{p}]" if isinstance(p, int) else "" for p in first["loc"])
        msg = first["msg"].replace("Input should be", "expected")
        return value, (f"element {loc}: {msg}" if loc else msg)


def _controller(entry: Any, i: int, errors: _Errors, used_labels: list[str]) -> _Controller | None:
    from fjr_mj.controllers.registry import CONTROLLERS

    path = f"controllers[{i}]"
    if not isinstance(entry, Mapping):
        errors.add(path, f"expected a mapping {{type: ..., settings...}}, got {_show(entry)}")
        return None
    if "type" not in entry:
        errors.add(
            f"{path}.type", f"required key is missing; valid types: {', '.join(CONTROLLERS)}"
        )
        return None
    tname = entry["type"]
    if not isinstance(tname, str) or tname not in CONTROLLERS:
        errors.add(
            f"{path}.type",
            f"unknown controller type {_show(tname)}; valid types: {', '.join(CONTROLLERS)}",
        )
        return None
    ctype = CONTROLLERS[tname]
    field_names = [f.name for f in fields(ctype.settings)]
    settings = {k: v for k, v in entry.items() if k != "type"}
    label = tname
    if "label" in settings and "label" not in field_names:
        label = settings.pop("label")
        if not isinstance(label, str) or not re.fullmatch(r"[A-Za-z0-9_.+]+", label):
            errors.add(
                f"{path}.label",
                f"expected a name of letters, digits, '_', '.', '+', got {_show(label)}",
            )
            return None
    ok = True
    hints = _hints(ctype.settings)
    values: dict[str, Any] = {}
    for k, v in settings.items():
        if k not in field_names:
            errors.add(
                f"{path}.{k}",
                f"unknown setting of controller {tname!r}; valid "
                f"settings: {', '.join(field_names)}",
            )
            ok = False
            continue
        conv, problem = _check_setting(hints.get(k), v)
        if problem is not None:
            errors.add(f"{path}.{k}", f"{problem}, got {_show(v)}")
            ok = False
        values[k] = conv
    if not ok:
        return None
    try:
        obj = ctype.settings(**values)
    except (ParameterError, ValueError, TypeError) as e:
        msg = str(e)
        # 'pd.kp: expected ...' -> key path controllers[i].kp
        m = re.match(r"^[A-Za-z0-9_]+\.([A-Za-z0-9_]+): (.*)$", msg, re.S)
        if m and m[1] in field_names:
            errors.add(f"{path}.{m[1]}", m[2])
        else:
            errors.add(path, msg)
        return None
    if label in used_labels:
        label = f"{label}{i + 1}"
    used_labels.append(label)
    return _Controller(type=tname, label=label, settings=obj)


def _nullable(name: str) -> bool:
    """Whether a canonical parameter accepts null (None), e.g. motor.voltage_limit."""
    group, _, fld = parse_name(name)
    hint = _hints(GROUPS[group]).get(fld)
    return hint is not None and type(None) in typing.get_args(hint)


_NULLABLE_TEXT = "null only for optional parameters such as motor.voltage_limit"


def _overrides(scn: Scenario, base: RobotParams, errors: _Errors) -> RobotParams | None:
    n = scn.n_links
    good = True
    for k, v in scn.overrides.items():
        try:
            parse_name(k, n)
        except ParameterError as e:
            errors.add(_path(("overrides", k)), _strip_name_prefix(str(e)))
            good = False
            continue
        if v is None and not _nullable(k):
            errors.add(_path(("overrides", k)), f"expected a number, got None ({_NULLABLE_TEXT})")
            good = False
    if not good:
        return None
    try:
        return base.with_values(scn.overrides)
    except ParameterError as e:
        culprit = None
        for k, v in scn.overrides.items():
            try:
                base.with_values({k: v})
            except ParameterError:
                culprit = k
                break
        path = _path(("overrides", culprit)) if culprit else "overrides"
        errors.add(path, str(e))
        return None


def _resolve(scn: Scenario, source: str) -> _Resolved:
    errors = _Errors(source)
    n = scn.n_links
    base = preset(scn.model.preset, n)
    nominal = _overrides(scn, base, errors)

    # Timing.
    ratio = scn.control_dt_s / scn.timestep_s
    if (
        not math.isfinite(ratio)
        or abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio)
        or round(ratio) < 1
    ):
        errors.add(
            "control_dt_s",
            f"expected a whole multiple of timestep_s = "
            f"{scn.timestep_s:g} s, got {scn.control_dt_s:g} s (ratio {ratio:.6g})",
        )
    if scn.control_dt_s > scn.duration_s:
        errors.add(
            "control_dt_s",
            f"expected at most duration_s = {scn.duration_s:g} s, got {scn.control_dt_s:g}",
        )

    # Controllers.
    labels: list[str] = []
    ctrls = [_controller(c, i, errors, labels) for i, c in enumerate(scn.controllers)]

    # Initial angles and references.
    init = _per_link(scn.initial.q_link_deg, n, "initial.q_link_deg", errors)
    q0 = init if init is not None else (0.0,) * n
    refs: list[Reference] = []
    r = scn.reference
    try:
        if isinstance(r, StepSpec):
            refs = [
                StepReference(t) for t in _targets(r.target_deg, n, "reference.target_deg", errors)
            ]
        elif isinstance(r, SmoothStepSpec):
            refs = [
                SmoothStepReference(q0, t, r.ramp_s, r.start_s)
                for t in _targets(r.target_deg, n, "reference.target_deg", errors)
            ]
        elif isinstance(r, SineSpec):
            off = _per_link(r.offset_deg, n, "reference.offset_deg", errors)
            amp = _per_link(r.amplitude_deg, n, "reference.amplitude_deg", errors)
            if off is not None and amp is not None:
                refs = [SineReference(off, amp, r.frequency_hz, math.radians(r.phase_deg))]
        elif isinstance(r, MultisineSpec):
            off = _per_link(r.offset_deg, n, "reference.offset_deg", errors)
            nf = len(r.frequencies_hz)
            amp_deg = _number_list(r.amplitude_deg)
            if amp_deg is None or len(amp_deg) not in (1, nf):
                errors.add(
                    "reference.amplitude_deg",
                    f"expected a number or a list of {nf} "
                    f"numbers (one per frequency), got {_show(r.amplitude_deg)}",
                )
            phases = None
            if r.phases_deg is not None:
                if len(r.phases_deg) != nf:
                    errors.add(
                        "reference.phases_deg",
                        f"expected {nf} numbers (one per frequency), got {_show(r.phases_deg)}",
                    )
                phases = tuple(math.radians(p) for p in r.phases_deg)
            if len(set(r.frequencies_hz)) != nf:
                errors.add(
                    "reference.frequencies_hz",
                    f"expected distinct frequencies, got {_show(r.frequencies_hz)}",
                )
            if off is not None and amp_deg is not None and not errors.items:
                refs = [
                    MultisineReference(
                        off,
                        tuple(math.radians(a) for a in amp_deg),
                        tuple(r.frequencies_hz),
                        phases,
                    )
                ]
    except ValueError as e:
        errors.add("reference", str(e))

    # Disturbances.
    dists: list[Disturbance] = []
    for i, d in enumerate(scn.disturbances):
        if d.link > n:
            errors.add(
                f"disturbances[{i}].link",
                f"expected a link number from 1 to {n} (model.links = {n}), got {d.link}",
            )
        if d.at_s >= scn.duration_s:
            errors.add(
                f"disturbances[{i}].at_s",
                f"expected a time within the run, 0 <= at_s "
                f"< duration_s = {scn.duration_s:g} s, got {d.at_s:g}",
            )
        dists.append(
            Disturbance(link=d.link, at_s=d.at_s, torque_Nm=d.torque_Nm, duration_s=d.duration_s)
        )

    # Sweep axes.
    axes: list[tuple[str, str, tuple[Any, ...]]] = []
    if scn.sweep is not None:
        for kind, table in (("scale", scn.sweep.scale), ("set", scn.sweep.set_)):
            for k, vals in table.items():
                p = _path(("sweep", kind, k))
                try:
                    parse_name(k, n)
                except ParameterError as e:
                    errors.add(p, _strip_name_prefix(str(e)))
                    continue
                if not vals:
                    errors.add(p, "expected a non-empty list of values, got []")
                    continue
                if kind == "scale" and any(v is None or not math.isfinite(v) for v in vals):
                    errors.add(p, f"expected finite scale factors, got {_show(vals)}")
                    continue
                if kind == "set" and None in vals and not _nullable(k):
                    errors.add(p, f"expected numbers, got {_show(vals)} ({_NULLABLE_TEXT})")
                    continue
                axes.append((kind, k, tuple(vals)))
        if not axes and not errors.items:
            errors.add("sweep", "expected at least one key under sweep.scale or sweep.set")

    # Monte Carlo.
    tol: dict[str, float] | None = None
    mc_seed = scn.seed
    if scn.monte_carlo is not None:
        mc = scn.monte_carlo
        mc_seed = scn.seed if mc.seed is None else mc.seed
        if mc.tolerances is not None:
            tol = {}
            for k, v in mc.tolerances.items():
                p = _path(("monte_carlo", "tolerances", k))
                try:
                    _, idx, _ = parse_name(k, n)
                except ParameterError as e:
                    errors.add(p, _strip_name_prefix(str(e)))
                    continue
                if idx is not None:
                    errors.add(
                        p, "expected an unindexed name (the tolerance applies to every joint)"
                    )
                    continue
                if not 0 <= v < 1:
                    errors.add(p, f"expected a relative tolerance in [0, 1), got {v!r}")
                    continue
                tol[k] = v
        else:
            tol = dict(TOLERANCES)

    # The controllers are built once with the nominal parameters (design errors up front).
    if nominal is not None and not errors.items:
        from fjr_mj.controllers.registry import CONTROLLERS

        for i, c in enumerate(ctrls):
            if c is None:
                continue
            try:
                CONTROLLERS[c.type].build(nominal, c.settings, scn.control_dt_s)
            except FjrError as e:
                errors.add(
                    f"controllers[{i}]",
                    f"cannot build controller {c.label!r} with the nominal parameters: {e}",
                )

    errors.raise_if_any()
    assert nominal is not None
    return _Resolved(
        name=scn.name or Path(source).stem,
        nominal=nominal,
        controllers=tuple(c for c in ctrls if c is not None),
        references=tuple(refs),
        initial_q_rad=q0,
        disturbances=tuple(dists),
        sweep_axes=tuple(axes),
        mc_tolerances=tol,
        mc_seed=mc_seed,
    )


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys (safe_load silently keeps the last one)."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    seen: dict[Any, Any] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            mark = key_node.start_mark
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", mark)
        seen[key] = True
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def builtin_scenarios() -> list[str]:
    """Names of the packaged scenarios (``examples/step_pd``, ...), sorted."""
    root = importlib.resources.files("fjr_mj.scenarios")
    out: list[str] = []

    def walk(node: Any, prefix: str) -> None:
        for child in node.iterdir():
            if child.is_dir() and not child.name.startswith(("_", ".")):
                walk(child, f"{prefix}{child.name}/")
            elif child.name.endswith((".yaml", ".yml")):
                out.append(prefix + child.name.rsplit(".", 1)[0])

    walk(root, "")
    return sorted(out)


def _locate(name: str | Path) -> tuple[Any, str]:
    """(readable node, source text for messages): a file, else a packaged scenario."""
    p = Path(name)
    for cand in (p, p.with_name(p.name + ".yaml"), p.with_name(p.name + ".yml")):
        if cand.is_file():
            return cand, str(cand)
    root = importlib.resources.files("fjr_mj.scenarios")
    rel = str(name).replace("\\", "/").strip("/")
    for suffix in ("", ".yaml", ".yml"):
        node = root.joinpath(*(rel + suffix).split("/"))
        if node.is_file():
            # A Traversable (works from a zip too); `source` is the built-in name.
            return node, str(name)
    raise ScenarioError(
        f"{name}: no such scenario file, and not a built-in scenario; built-in scenarios: "
        f"{', '.join(builtin_scenarios()) or '(none)'}"
    )


def resolve_scenario_path(name: str | Path) -> Path:
    """A file path, or a built-in name (``examples/step_pd``, suffix optional) -> its path.

    Raises:
        ScenarioError: neither a file nor a built-in scenario.
    """
    node, _ = _locate(name)
    return Path(str(node))


def load_scenario(path: str | Path) -> Scenario:
    """Read, validate and resolve a scenario file or built-in name (``examples/step_pd``).

    Raises:
        ScenarioError: unreadable file, YAML syntax, schema or physics problems (all of them,
            each with the file, the key path and what was expected).
    """
    file, source = _locate(path)
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError(f"{source}: cannot read the file: {e.strerror}") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f":{mark.line + 1}:{mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e)
        context = getattr(e, "context", None)
        detail = f"{context}, {problem}" if context else problem
        raise ScenarioError(f"{source}{where}: invalid YAML: {detail}") from None
    return parse_scenario(data, source=source, default_name=Path(file.name).stem)


def parse_scenario(
    data: Any, *, source: str = "<scenario>", default_name: str | None = None
) -> Scenario:
    """Validate and resolve scenario data (the YAML's mapping).

    Raises:
        ScenarioError: as :func:`load_scenario`.
    """
    errors = _Errors(source)
    if not isinstance(data, Mapping):
        errors.add(
            "(top level)",
            f"expected a mapping of scenario keys (model, controllers, "
            f"reference, ...), got {_show(data)}",
        )
        errors.raise_if_any()
    try:
        scn = Scenario.model_validate(data)
    except ValidationError as e:
        _pydantic_errors(e, data, errors)
        errors.raise_if_any()
        raise  # pragma: no cover
    if scn.name is None and default_name is not None:
        scn = scn.model_copy(update={"name": default_name})
    scn._source = source
    scn._resolved = _resolve(scn, source)
    return scn


def with_duration(scenario: Scenario, duration_s: float) -> Scenario:
    """A copy with another duration (e.g. ``--duration`` for a quick look).

    Disturbances at or after the new end are dropped (they would never act).

    Raises:
        ScenarioError: a non-positive duration.
    """
    data = scenario.model_dump(by_alias=True, exclude_unset=True)
    data["duration_s"] = duration_s
    data["name"] = scenario.resolved().name
    if "disturbances" in data:
        data["disturbances"] = [d for d in data["disturbances"] if d["at_s"] < duration_s]
    return parse_scenario(data, source=scenario.source)


# --------------------------------------------------------------------------------------------
# Expansion
# --------------------------------------------------------------------------------------------


def _fmt(x: Any) -> str:
    if x is None:
        return "none"
    return f"{x:.6g}"


def _safe(s: str) -> str:
    s = re.sub(r"\[(\d+)\]", r"\1", s)  # link[2].mass -> link2.mass
    return re.sub(r"[^A-Za-z0-9._=+-]", "_", s)


def expand(scenario: Scenario) -> list[RunSpec]:
    """All runs: controllers × references × sweep grid × Monte Carlo samples, in that order.

    Every run's plant is constructed here, so an inconsistent sweep point (e.g. I < m lc²) is
    reported before anything runs.

    Raises:
        ScenarioError: a sweep point or Monte Carlo sample gives invalid parameters.
    """
    res = scenario.resolved()
    source = scenario.source
    n = scenario.n_links
    grid: list[tuple[tuple[str, str, Any], ...]] = [
        tuple((kind, name, v) for (kind, name, _), v in zip(res.sweep_axes, combo, strict=True))
        for combo in itertools.product(*(vals for _, _, vals in res.sweep_axes))
    ]
    mc = scenario.monte_carlo
    samples: list[tuple[int | None, Pairs]] = [(None, ())]
    if mc is not None:
        samples = []
        for k in range(mc.samples):
            rng = np.random.default_rng(np.random.SeedSequence(res.mc_seed, spawn_key=(k,)))
            factors = res.nominal.sample_tolerances(rng, res.mc_tolerances)
            samples.append((k, tuple(factors.items())))

    errors = _Errors(source)
    # Check each distinct plant once (controllers and references don't change it).
    for point in grid:
        sweep_set = tuple((nm, v) for kind, nm, v in point if kind == "set")
        sweep_scale = tuple((nm, v) for kind, nm, v in point if kind == "scale")
        for k, mc_scale in samples:
            p = res.nominal
            try:
                if sweep_set:
                    p = p.with_values(dict(sweep_set))
                if sweep_scale:
                    p = p.scaled(dict(sweep_scale))
                if mc_scale:
                    p = p.scaled(dict(mc_scale))
            except ParameterError as e:
                what = ", ".join(
                    f"{nm}={'x' if kind == 'scale' else ''}{_fmt(v)}" for kind, nm, v in point
                )
                where = "sweep" + (f" point {{{what}}}" if what else "")
                if k is not None:
                    where += f" Monte Carlo sample {k}"
                errors.add(where, f"gives invalid plant parameters: {e}")
    errors.raise_if_any()

    total = len(res.controllers) * len(res.references) * len(grid) * len(samples)
    width = max(3, len(str(total - 1)))
    specs: list[RunSpec] = []
    for ctrl in res.controllers:
        for ref in res.references:
            for point in grid:
                for k, mc_scale in samples:
                    idx = len(specs)
                    parts = [f"{idx:0{width}d}", ctrl.label, ref.label]
                    parts += [
                        f"{nm}={'x' if kind == 'scale' else ''}{_fmt(v)}" for kind, nm, v in point
                    ]
                    if k is not None:
                        parts.append(f"mc{k:0{max(3, len(str(mc.samples - 1)))}d}")  # type: ignore
                    specs.append(
                        RunSpec(
                            id=_safe("-".join(parts)),
                            index=idx,
                            scenario=res.name,
                            n_links=n,
                            preset=scenario.model.preset,
                            overrides=tuple(scenario.overrides.items()),
                            sweep_set=tuple((nm, v) for kind, nm, v in point if kind == "set"),
                            sweep_scale=tuple((nm, v) for kind, nm, v in point if kind == "scale"),
                            mc_sample=k,
                            mc_scale=mc_scale,
                            controller_type=ctrl.type,
                            controller_label=ctrl.label,
                            controller_settings=ctrl.settings,
                            reference=ref,
                            initial_q_rad=res.initial_q_rad,
                            disturbances=res.disturbances,
                            duration_s=scenario.duration_s,
                            timestep_s=scenario.timestep_s,
                            control_dt_s=scenario.control_dt_s,
                            integrator=scenario.integrator,
                            seed=scenario.seed,
                        )
                    )
    return specs


def scenario_name(scenario: Scenario) -> str:
    """The scenario's name (``name:`` or the file stem)."""
    return scenario.resolved().name

"""The scenario schema: pydantic models of the YAML keys, with their defaults and bounds.

Validation is pydantic's, strict (a string is never a number, a number never a bool) and
finite; its errors keep their key path as data (:func:`add_validation_errors`).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import typing
from collections.abc import Mapping, Sequence
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationError,
    ValidationInfo,
    WrapValidator,
    create_model,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from fjr_mj.errors import ParameterError
from fjr_mj.model import INTEGRATORS
from fjr_mj.params import PRESETS
from fjr_mj.scenario.problems import KeyPath, Problems, show
from fjr_mj.simulator import steps_per_control

__all__ = [
    "MAX_NAME_BYTES",
    "MAX_SEED",
    "MAX_DESCRIPTION_CHARS",
    "MAX_PHYSICS_STEPS",
    "MAX_CONTROL_SAMPLES",
    "MAX_RUNS",
    "Scenario",
    "ModelSpec",
    "StepSpec",
    "SmoothStepSpec",
    "SineSpec",
    "MultisineSpec",
    "InitialSpec",
    "ImpactSpec",
    "LoadSpec",
    "SweepSpec",
    "MonteCarloSpec",
    "CalibrateSpec",
    "CalibrateOnSpec",
    "FrontSpec",
    "MetricsSpec",
    "settings_model",
    "add_validation_errors",
    "did_you_mean",
]

#: Physics steps per run (duration_s / timestep_s) at most: 1e7 is 5000 s at 0.5 ms.
MAX_PHYSICS_STEPS = 10_000_000
#: Logged control samples per run (duration_s / control_dt_s) at most: 1e6 is 1000 s at 1 ms,
#: about 64 MB of arrays for one link.
MAX_CONTROL_SAMPLES = 1_000_000
#: Seeds at most (2**63 - 1: they are stored as JSON integers and fit a signed 64-bit one).
MAX_SEED = 2**63 - 1
#: A scenario name's UTF-8 bytes at most (a file name's limit on common file systems).
MAX_NAME_BYTES = 255
#: A description's characters at most.
MAX_DESCRIPTION_CHARS = 10_000
#: Runs per scenario (controllers × targets × sweep points × Monte Carlo samples) at most:
#: their specs are built before anything runs (about 3 KB and 0.3 ms each).
MAX_RUNS = 20_000


def _expect(expected: str) -> WrapValidator:
    """Replace whatever pydantic says about a value with ``expected`` (the key path stays)."""

    def wrap(value: Any, handler: Any) -> Any:
        try:
            return handler(value)
        except ValidationError:
            raise PydanticCustomError("expected", expected) from None

    return WrapValidator(wrap)


#: A number, or a list of numbers (one per link).
PerLink = Annotated[
    float | list[float], _expect("expected a number or a list of numbers (one per link)")
]
#: ``target_deg``: a number, a list of numbers, or a list mixing numbers and lists of numbers.
Targets = Annotated[
    float | list[float | list[float]],
    _expect("expected a number, or a list of numbers and lists of numbers (one angle per link)"),
]
Label = Annotated[
    str,
    Field(pattern=r"^[A-Za-z0-9_.+]+$"),
    _expect("expected a name of letters, digits, '_', '.', '+'"),
]
Tolerance = Annotated[float, Field(ge=0, lt=1), _expect("expected a relative tolerance in [0, 1)")]


class _Base(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


def _one_of(v: str, choices: Sequence[str]) -> str:
    """``v`` if it is one of ``choices`` (the error's position and value are added by the
    scenario's problem report)."""
    if v not in choices:
        raise ValueError(f"expected one of {', '.join(choices)}")
    return v


class ModelSpec(_Base):
    """``model``: the number of links and the parameter preset."""

    links: int = Field(1, ge=1, le=7)
    preset: str = "paper_sec6"

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, v: str) -> str:
        return _one_of(v, PRESETS)


class StepSpec(_Base):
    """``reference: {type: step, target_deg}``: constant targets from t = 0."""

    type: Literal["step"]
    target_deg: Targets


class SmoothStepSpec(_Base):
    """``reference: {type: smooth_step, target_deg, ramp_s, start_s}``: degree-9 ramps."""

    type: Literal["smooth_step"]
    target_deg: Targets
    ramp_s: float = Field(2.0, gt=0)
    start_s: float = Field(0.0, ge=0)


class SineSpec(_Base):
    """``reference: {type: sine, offset_deg, amplitude_deg, frequency_hz, phase_deg}``."""

    type: Literal["sine"]
    offset_deg: PerLink = 0.0
    amplitude_deg: PerLink
    frequency_hz: float = Field(gt=0)
    phase_deg: float = 0.0


class MultisineSpec(_Base):
    """``reference: {type: multisine, offset_deg, amplitude_deg, frequencies_hz, phases_deg}``."""

    type: Literal["multisine"]
    offset_deg: PerLink = 0.0
    amplitude_deg: Annotated[
        float | list[float],
        _expect("expected a number or a list of numbers (one per frequency)"),
    ]
    frequencies_hz: list[Annotated[float, Field(gt=0)]] = Field(min_length=1)
    phases_deg: list[float] | None = None


ReferenceSpec = Annotated[
    StepSpec | SmoothStepSpec | SineSpec | MultisineSpec, Field(discriminator="type")
]
REFERENCE_MODELS: dict[str, type[BaseModel]] = {
    "step": StepSpec,
    "smooth_step": SmoothStepSpec,
    "sine": SineSpec,
    "multisine": MultisineSpec,
}


class InitialSpec(_Base):
    """``initial``: link angles at t = 0 (a number for every link, or one per link), or
    ``at_reference: true``: each run starts at rest where its reference is at t = 0 (a step's
    target: the run starts settled at the set-point)."""

    q_link_deg: PerLink = 0.0
    at_reference: bool = False

    @model_validator(mode="after")
    def _one_start(self) -> InitialSpec:
        if self.at_reference and "q_link_deg" in self.model_fields_set:
            raise PydanticCustomError(
                "start",
                "start",
                {
                    "problems": [
                        ("q_link_deg", "expected either q_link_deg or at_reference: true, not both")
                    ]
                },
            )
        return self


class ImpactSpec(_Base):
    """``disturbances[i]``: a torque pulse on a link."""

    type: Literal["impact"] = "impact"
    link: int = Field(1, ge=1)
    at_s: float = Field(ge=0)
    torque_Nm: float
    duration_s: float = Field(0.05, gt=0)


class MetricsSpec(_Base):
    """``metrics``: how the windowed metrics are measured
    (:class:`fjr_mj.metrics.MetricSettings`)."""

    residual_window_s: float = Field(1.0, gt=0)
    impact_band_deg: float = Field(1.0, gt=0)


class LoadSpec(_Base):
    """``disturbances[i]: {type: load, ...}``: a constant link torque over [from_s, until_s)
    (``until_s`` null or left out: to the end of the run)."""

    type: Literal["load"]
    link: int = Field(1, ge=1)
    torque_Nm: float
    from_s: float = Field(0.0, ge=0)
    until_s: float | None = None

    @model_validator(mode="after")
    def _interval(self) -> LoadSpec:
        if self.until_s is not None and not self.until_s > self.from_s:
            raise PydanticCustomError(
                "start",
                "start",
                {
                    "problems": [
                        (
                            "until_s",
                            f"expected a time after from_s = {self.from_s:g} s (or null: to "
                            f"the end of the run), got {self.until_s:g}",
                        )
                    ]
                },
            )
        return self


def _disturbance_tag(value: Any) -> str:
    """The disturbance model of a ``disturbances`` item: its ``type`` (``impact`` when left
    out, as before loads existed)."""
    if isinstance(value, Mapping):
        return value.get("type", "impact")  # type: ignore[no-any-return]
    return getattr(value, "type", "impact")  # type: ignore[no-any-return]


DisturbanceSpec = Annotated[
    Annotated[ImpactSpec, Tag("impact")] | Annotated[LoadSpec, Tag("load")],
    Discriminator(_disturbance_tag),
]
DISTURBANCE_MODELS: dict[str, type[BaseModel]] = {"impact": ImpactSpec, "load": LoadSpec}


class SweepSpec(_Base):
    """``sweep``: ``scale`` multiplies, ``set`` assigns; their keys span a grid."""

    scale: dict[str, list[float]] = Field(default_factory=dict)
    set_: dict[str, list[float | None]] = Field(default_factory=dict, alias="set")


class MonteCarloSpec(_Base):
    """``monte_carlo``: samples uniform within each parameter's relative tolerance."""

    samples: int = Field(ge=1)
    seed: int | None = Field(None, ge=0, le=MAX_SEED)
    tolerances: dict[str, Tolerance] | None = None


#: Metrics a scenario can calibrate to (``calibrate.metric``): measures of effort, monotone in
#: each controller's effort knob (:mod:`fjr_mj.calibration`).
CALIBRATION_METRICS = ("peak_voltage_V", "voltage_tv_V", "voltage_energy_V2s")


class CalibrateOnSpec(_Base):
    """``calibrate.on``: the run the effort is measured on (the scenario's reference type to
    this target, on the nominal plant, with the scenario's initial state, impacts and timing)."""

    target_deg: PerLink


class CalibrateSpec(_Base):
    """``calibrate``: tune every controller's effort knob until ``metric`` equals ``target``
    (within ``tolerance``, relative) on the run ``on``, before the scenario runs."""

    metric: str
    target: float = Field(gt=0)
    on: CalibrateOnSpec
    tolerance: float = Field(0.01, gt=0, le=0.2)
    controllers: list[Label] | None = Field(None, min_length=1)

    @field_validator("metric")
    @classmethod
    def _known_metric(cls, v: str) -> str:
        return _one_of(v, CALIBRATION_METRICS)


#: Axes of an effort-performance front (``front.x``/``front.y``, as ``metric:worst`` or
#: ``metric:mean`` over the task set; :mod:`fjr_mj.front`).
FRONT_EFFORT_METRICS = CALIBRATION_METRICS
FRONT_PERFORMANCE_METRICS = (
    "iae_rad_s",
    "settling_time_s",
    "overshoot_pct",
    "residual_max_deg",
    "impact_recovery_s",
)
FRONT_AGGREGATES = ("worst", "mean")


def _front_axis(v: str, metrics: Sequence[str]) -> str:
    return _one_of(v, [f"{m}:{a}" for m in metrics for a in FRONT_AGGREGATES])


FactorRange = Annotated[
    list[Annotated[float, Field(gt=0)]],
    Field(min_length=2, max_length=2),
    _expect("expected [low, high]: two positive factors"),
]


class FrontSpec(_Base):
    """``front``: sweep each listed controller's effort knob (the knobs of ``calibrate``) over
    ``points`` log-spaced factors in ``factor`` (``factors``: a range per label), every factor
    on the whole task set; ``variants``: per label, settings to replace (γ, degree), one curve
    each; ``x``/``y``: the axes of the figure (:mod:`fjr_mj.front`)."""

    points: int = Field(5, ge=2, le=64)
    factor: FactorRange = Field(default_factory=lambda: [0.1, 10.0])
    factors: dict[Label, FactorRange] = Field(default_factory=dict)
    controllers: list[Label] | None = Field(None, min_length=1)
    variants: dict[Label, list[dict[str, Any]]] = Field(default_factory=dict)
    x: str = "peak_voltage_V:worst"
    y: str = "iae_rad_s:mean"

    @field_validator("x")
    @classmethod
    def _effort_axis(cls, v: str) -> str:
        return _front_axis(v, FRONT_EFFORT_METRICS)

    @field_validator("y")
    @classmethod
    def _performance_axis(cls, v: str) -> str:
        return _front_axis(v, FRONT_PERFORMANCE_METRICS)


class Scenario(_Base):
    """A validated scenario file (see :mod:`fjr_mj.scenario`). Build with ``load_scenario``."""

    name: str | None = None
    description: str = ""
    model: ModelSpec = ModelSpec()
    overrides: dict[str, float | None] = Field(default_factory=dict)
    controllers: list[dict[str, Any]] = Field(min_length=1)
    reference: ReferenceSpec
    initial: InitialSpec = InitialSpec()
    disturbances: list[DisturbanceSpec] = Field(default_factory=list)
    duration_s: float = Field(10.0, gt=0)
    timestep_s: float = Field(0.0005, gt=0)
    control_dt_s: float = Field(0.001, gt=0)
    integrator: str = "RK4"
    sweep: SweepSpec | None = None
    monte_carlo: MonteCarloSpec | None = None
    calibrate: CalibrateSpec | None = None
    front: FrontSpec | None = None
    metrics: MetricsSpec = MetricsSpec()
    seed: int = Field(0, ge=0, le=MAX_SEED)

    @model_validator(mode="after")
    def _timing(self) -> Scenario:
        # Each problem is put at the key the file gave (a default is not the culprit).
        given = self.model_fields_set
        d, ts, dt = self.duration_s, self.timestep_s, self.control_dt_s
        out: list[tuple[str, str]] = []
        try:
            steps_per_control(ts, dt)
        except (ParameterError, OverflowError):  # OverflowError: an infinite ratio
            if "control_dt_s" in given or "timestep_s" not in given:
                msg = f"expected a whole multiple of timestep_s = {ts:g} s, got {dt:g} s"
                out.append(("control_dt_s", f"{msg} (ratio {dt / ts:.12g})"))
            else:
                msg = f"expected a whole fraction of control_dt_s = {dt:g} s, got {ts:g} s"
                out.append(("timestep_s", f"{msg} (ratio {dt / ts:.12g})"))
        if dt > d:
            key = "control_dt_s" if "control_dt_s" in given else "duration_s"
            out.append((key, f"expected control_dt_s <= duration_s, got {dt:g} s > {d:g} s"))
        if d / ts > MAX_PHYSICS_STEPS:
            out.append(
                (
                    "timestep_s" if "timestep_s" in given else "duration_s",
                    f"expected at most {MAX_PHYSICS_STEPS} physics steps per run, got "
                    f"duration_s / timestep_s = {d:g} s / {ts:g} s = {d / ts:.3g} steps",
                )
            )
        if d / dt > MAX_CONTROL_SAMPLES:
            out.append(
                (
                    "control_dt_s" if "control_dt_s" in given else "duration_s",
                    f"expected at most {MAX_CONTROL_SAMPLES} control samples per run, got "
                    f"duration_s / control_dt_s = {d:g} s / {dt:g} s = {d / dt:.3g} samples",
                )
            )
        if out:
            raise PydanticCustomError("timing", "timing", {"problems": out})
        return self

    @field_validator("name", "description")
    @classmethod
    def _text(cls, v: str | None, info: ValidationInfo) -> str | None:
        if v is None:
            return v
        try:
            size = len(v.encode("utf-8"))
        except UnicodeEncodeError as e:
            raise ValueError(
                f"expected valid Unicode text, got a lone surrogate {v[e.start]!r} at character "
                f"{e.start + 1}"
            ) from None
        if info.field_name == "name" and size > MAX_NAME_BYTES:
            raise ValueError(f"expected at most {MAX_NAME_BYTES} bytes of UTF-8, got {size}")
        if len(v) > MAX_DESCRIPTION_CHARS:
            raise ValueError(f"expected at most {MAX_DESCRIPTION_CHARS} characters, got {len(v)}")
        return v

    @field_validator("integrator")
    @classmethod
    def _known_integrator(cls, v: str) -> str:
        if v not in INTEGRATORS:
            raise ValueError(f"expected one of {', '.join(INTEGRATORS)}")
        return v

    @property
    def n_links(self) -> int:
        return self.model.links


_SECTION_MODELS: dict[str, type[BaseModel]] = {
    "": Scenario,
    "model": ModelSpec,
    "initial": InitialSpec,
    "disturbances": ImpactSpec,
    "sweep": SweepSpec,
    "monte_carlo": MonteCarloSpec,
    "calibrate": CalibrateSpec,
    "calibrate.on": CalibrateOnSpec,
    "front": FrontSpec,
    "metrics": MetricsSpec,
}


# --------------------------------------------------------------------------------------------
# Controller settings: a pydantic model per settings dataclass
# --------------------------------------------------------------------------------------------


@functools.cache
def settings_model(settings_cls: type) -> type[BaseModel]:
    """A strict pydantic model of a controller's settings dataclass (its fields and types).

    Values are checked against the dataclass's annotations; its ``__post_init__`` checks run
    when the dataclass is built from the validated values.
    """
    try:
        hints = typing.get_type_hints(settings_cls)
    except Exception:  # unresolvable annotations: accept any value, the dataclass checks it
        hints = {}
    fields: dict[str, Any] = {
        f.name: (hints.get(f.name, Any), None) for f in dataclasses.fields(settings_cls)
    }
    return create_model(  # type: ignore[call-overload,no-any-return]
        f"{settings_cls.__name__}Schema",
        __config__=ConfigDict(extra="forbid", strict=True, allow_inf_nan=False),
        **fields,
    )


# --------------------------------------------------------------------------------------------
# pydantic errors -> problems
# --------------------------------------------------------------------------------------------


def _model_at(loc: KeyPath, data: Any) -> type[BaseModel] | None:
    keys = [p for p in loc if isinstance(p, str)]
    if keys and keys[0] == "reference":
        ref = data.get("reference") if isinstance(data, Mapping) else None
        tag = ref.get("type") if isinstance(ref, Mapping) else None
        return REFERENCE_MODELS.get(tag) if isinstance(tag, str) else None
    if keys == ["disturbances"] and len(loc) >= 2 and isinstance(loc[1], int):
        items = data.get("disturbances") if isinstance(data, Mapping) else None
        item = items[loc[1]] if isinstance(items, list) and loc[1] < len(items) else None
        tag = _disturbance_tag(item) if isinstance(item, Mapping) else "impact"
        return DISTURBANCE_MODELS.get(tag) if isinstance(tag, str) else None
    return _SECTION_MODELS.get(".".join(keys))


def did_you_mean(key: Any, names: Sequence[str]) -> str:
    """``"; did you mean target_deg"`` for the valid name closest to ``key`` (difflib's ratio
    at least 0.6), else ``""``."""
    close = difflib.get_close_matches(str(key), list(names), n=1) if names else []
    return f"; did you mean {close[0]}" if close else ""


def _count(n: int, one: str, many: str) -> str:
    return f"{n} {one if n == 1 else many}"


def add_validation_errors(
    e: ValidationError,
    problems: Problems,
    *,
    data: Any = None,
    prefix: KeyPath = (),
    valid_keys: list[str] | None = None,
    unknown_key: str = "unknown key",
    valid_label: str = "valid keys",
    skip: frozenset[KeyPath] = frozenset(),
) -> None:
    """Add pydantic's errors to ``problems``, at their key paths (``prefix`` + loc).

    An unknown key is told the valid ones: ``valid_keys``, else the schema model's keys at that
    path. ``skip`` holds paths already reported.
    """
    for err in e.errors():
        loc = tuple(err["loc"])
        # Drop the discriminator tag pydantic inserts: ('reference', 'step', 'target_deg').
        if len(loc) >= 2 and loc[0] == "reference" and loc[1] in REFERENCE_MODELS:
            loc = (loc[0],) + loc[2:]
        if len(loc) >= 3 and loc[0] == "disturbances" and loc[2] in DISTURBANCE_MODELS:
            loc = loc[:2] + loc[3:]
        path = prefix + loc
        kind, got, ctx = err["type"], err.get("input"), err.get("ctx") or {}
        if kind in ("finite_number", "expected") and any(s[: len(path)] == path for s in skip):
            continue  # the non-finite value inside was reported
        if kind in ("timing", "start"):
            for key, msg in ctx["problems"]:
                problems.add(path + (key,), msg)
            continue
        if kind == "invalid_key" or loc[-1:] == ("[key]",):
            parent = loc[:-2] if kind != "invalid_key" else loc[:-1]
            problems.add(prefix + parent + (str(got),), f"expected a name as key, got {show(got)}")
            continue
        if kind == "extra_forbidden":
            names = valid_keys
            if names is None:
                model = _model_at(loc[:-1], data)
                names = [f.alias or n for n, f in model.model_fields.items()] if model else []
            valid = f"; {valid_label}: {', '.join(names)}" if names else ""
            problems.add(path, f"{unknown_key}{did_you_mean(loc[-1], names)}{valid}")
            continue
        if kind == "missing":
            problems.add(path, "required key is missing")
            continue
        if kind == "union_tag_invalid":
            tag, tags = ctx.get("tag"), str(ctx.get("expected_tags", ""))
            hint = did_you_mean(tag, [t.strip(" '") for t in tags.split(",")])
            problems.add(path + ("type",), f"unknown type {tag!r}{hint}; expected one of {tags}")
            continue
        if kind == "union_tag_not_found":
            tags = ", ".join(map(repr, REFERENCE_MODELS))
            problems.add(path + ("type",), f"required key is missing; expected one of {tags}")
            continue
        if kind == "too_short":
            need = ctx.get("min_length", 1)
            have = len(got) if hasattr(got, "__len__") else got
            problems.add(path, f"expected at least {_count(need, 'entry', 'entries')}, got {have}")
            continue
        if kind == "value_error" and "error" in ctx:
            msg = str(ctx["error"])
        else:
            msg = err["msg"]
            if msg.startswith("Input should be greater") or msg.startswith("Input should be less"):
                msg = "expected a value " + msg.removeprefix("Input should be ")
            msg = msg.replace("Input should be", "expected")
        if msg.startswith("expected") and " got " not in msg:
            msg = f"{msg}, got {show(got)}"
        problems.add(path, msg)

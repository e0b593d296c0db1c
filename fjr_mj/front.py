"""Effort-performance fronts: each controller's effort knob swept over a log range, every knob
value run on the whole task set, and the controllers compared at equal effort.

A front is a pipeline stage like calibration: :func:`front_specs` (pure, no simulation) takes
a scenario's expanded specs and returns the front's specs, one per controller × knob value ×
task; they run as one sweep (:func:`fjr_mj.sweep.run_sweep`); :func:`analyse_front` turns
their summary rows into a :class:`Front`; :mod:`fjr_mj.front_compare` reads the fronts at
equal effort by interpolation. The knobs are those of
:mod:`fjr_mj.calibration`; the axes, the marks and the interpolation: docs/design.md, section
'Effort-performance fronts'.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from fjr_mj.calibration import knob_for
from fjr_mj.errors import FjrError
from fjr_mj.scenario.problems import Problems
from fjr_mj.scenario.schema import (
    FRONT_AGGREGATES,
    FRONT_EFFORT_METRICS,
    FRONT_PERFORMANCE_METRICS,
    MAX_RUNS,
)
from fjr_mj.simulator import Impact

__all__ = [
    "EFFORT_METRICS",
    "PERFORMANCE_METRICS",
    "EFFORT_AXES",
    "PERFORMANCE_AXES",
    "FORMAT",
    "FrontSettings",
    "FrontRun",
    "FrontPlan",
    "FrontPoint",
    "FrontCurve",
    "Front",
    "front_settings",
    "plan_front",
    "front_specs",
    "variant_label",
    "describe",
    "analyse_front",
    "front_csv",
]

#: Effort metrics (run metrics, worst link): V, V² s, V.
EFFORT_METRICS: tuple[str, ...] = tuple(FRONT_EFFORT_METRICS)
#: Performance metrics (lower is better): rad s, s, %, deg, s.
PERFORMANCE_METRICS: tuple[str, ...] = tuple(FRONT_PERFORMANCE_METRICS)
EFFORT_AXES = tuple(f"{m}:{a}" for m in EFFORT_METRICS for a in FRONT_AGGREGATES)
PERFORMANCE_AXES = tuple(f"{m}:{a}" for m in PERFORMANCE_METRICS for a in FRONT_AGGREGATES)
#: ``format`` of front.json.
FORMAT = "fjr_mj.front/1"

#: Metrics defined only for a task with a step-like target (rise, settling, overshoot).
_STEP_METRICS = frozenset({"settling_time_s", "overshoot_pct"})
#: Metrics defined only for a task with impacts.
_IMPACT_METRICS = frozenset({"impact_recovery_s"})
#: Marks of a point, most severe first; "diverged" and "failed" points are not interpolated.
MARKS = ("failed", "diverged", "unsettled")
_BROKEN = frozenset({"failed", "diverged"})


# --------------------------------------------------------------------------------------------
# Settings and plan (pure: no simulation)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FrontSettings:
    """``front`` resolved against a scenario's specs.

    Attributes:
        points: knob values per controller.
        ranges: ``(label, (low, high))`` per swept controller, in the scenario's order: the
            factors on the knob's base (the specs' settings), log-spaced from low to high.
        x, y: the figure's default axes (``metric:worst`` or ``metric:mean``).
        variants: ``(label, (variant, ...))``: a controller swept once per variant, each a
            tuple of (setting, value) pairs replacing its settings (γ, degree, ...); one
            curve each. A label not listed is swept as set.
    """

    points: int
    ranges: tuple[tuple[str, tuple[float, float]], ...]
    x: str = "peak_voltage_V:worst"
    y: str = "iae_rad_s:mean"
    variants: tuple[tuple[str, tuple[tuple[tuple[str, Any], ...], ...]], ...] = ()

    def factors(self, label: str) -> tuple[float, ...]:
        """The knob factors of one controller: ``points`` values, geometric from low to high
        (the ends exact)."""
        lo, hi = dict(self.ranges)[label]
        f = np.geomspace(lo, hi, self.points)
        return (float(lo), *(float(v) for v in f[1:-1]), float(hi))


def front_settings(scenario: Any, specs: Sequence[Any]) -> FrontSettings:
    """Resolve and check ``scenario.front`` against its expanded specs.

    Raises:
        ScenarioError: at ``front...``: no ``front`` key, an unknown label, a controller with
            no effort knob, a range with low >= high, or more than MAX_RUNS front runs.
    """
    problems = Problems(scenario.source, scenario.positions)
    spec = scenario.front
    if spec is None:
        problems.add((), "expected a 'front:' key (fjr-mj front sweeps its knobs)")
        problems.raise_if_any()
    labels: list[str] = []
    types: dict[str, str] = {}
    for s in specs:
        if s.controller_label not in types:
            labels.append(s.controller_label)
            types[s.controller_label] = s.controller_type
    chosen = list(labels) if spec.controllers is None else []
    for j, lab in enumerate(spec.controllers or []):
        if lab not in types:
            problems.add(
                ("front", "controllers", j),
                f"no controller labelled {lab!r}; labels: {', '.join(labels)}",
            )
        elif lab not in chosen:
            chosen.append(lab)
    for lab in chosen:
        first = next(s for s in specs if s.controller_label == lab)
        if knob_for(first.controller_type, first.controller_settings) is None:
            where: tuple[Any, ...] = ("front",)
            if spec.controllers is not None:
                where = ("front", "controllers", spec.controllers.index(lab))
            problems.add(
                where,
                f"controller {lab!r} (type {types[lab]!r}) has no effort knob; "
                "list the others under front.controllers",
            )
    for lab in spec.factors:
        if lab not in chosen:
            problems.add(
                ("front", "factors", lab),
                f"expected a swept controller's label, one of {', '.join(chosen)}",
            )
    ranges = []
    for lab in chosen:
        lo, hi = spec.factors.get(lab, spec.factor)
        where = ("front", "factors", lab) if lab in spec.factors else ("front", "factor")
        if not lo < hi:
            problems.add(where, f"expected [low, high] with low < high, got [{lo:g}, {hi:g}]")
        ranges.append((lab, (float(lo), float(hi))))
    variants = _variants(spec, specs, chosen, problems)
    per = dict(variants)
    tasks = {
        lab: len(per.get(lab, ((),))) * sum(1 for s in specs if s.controller_label == lab)
        for lab in chosen
    }
    total = spec.points * sum(tasks.values())
    if total > MAX_RUNS:
        problems.add(
            ("front", "points"),
            f"expected at most {MAX_RUNS} front runs, got "
            f"{spec.points} knob values x {sum(tasks.values())} runs = {total}",
        )
    problems.raise_if_any()
    return FrontSettings(spec.points, tuple(ranges), spec.x, spec.y, variants)


def _variants(spec: Any, specs: Sequence[Any], chosen: list[str], problems: Problems) -> Any:
    """``front.variants`` checked: each a swept label's settings with the values replaced
    (built here, so that a bad value is reported at its key)."""
    out = []
    for lab, items in spec.variants.items():
        path = ("front", "variants", lab)
        if lab not in chosen:
            problems.add(path, f"expected a swept controller's label, one of {', '.join(chosen)}")
            continue
        first = next(s for s in specs if s.controller_label == lab)
        good = []
        for j, item in enumerate(items):
            try:
                settings = replace(first.controller_settings, **item)
                if knob_for(first.controller_type, settings) is None:
                    raise ValueError("the variant has no effort knob")
            except (TypeError, ValueError, FjrError) as e:
                problems.add((*path, j), f"cannot make {lab!r} with {item}: {e}")
                continue
            good.append(tuple(sorted(item.items())))
        if len(set(good)) != len(good):
            problems.add(path, "expected distinct variants")
        out.append((lab, tuple(good)))
    return tuple(out)


@dataclass(frozen=True)
class FrontRun:
    """One front run: controller ``label`` at knob value ``k`` on task ``task``."""

    spec: Any
    label: str
    k: int
    task: int


@dataclass(frozen=True)
class FrontPlan:
    """What :func:`plan_front` made: the specs to run and where each sits on the front.

    Attributes:
        settings: the resolved ``front``.
        scenario: the scenario's name.
        tasks: per label, the task keys (the base run ids without index and label).
        curves: per label, ``(type, knob name, knob text, effort_rises, factors, knob values
            as JSON)``.
        runs: one :class:`FrontRun` per front spec, in the specs' order.
    """

    settings: FrontSettings
    scenario: str
    tasks: tuple[tuple[str, tuple[str, ...]], ...]
    curves: tuple[tuple[str, tuple[Any, ...]], ...]
    runs: tuple[FrontRun, ...]

    @property
    def specs(self) -> list[Any]:
        return [r.spec for r in self.runs]


def _task_key(spec: Any) -> str:
    """The base run's id without its index and label: its task (reference, plant, sample)."""
    parts = spec.id.split("-", 2)
    return parts[2] if len(parts) == 3 else spec.id


def variant_label(label: str, variant: Sequence[tuple[str, Any]]) -> str:
    """A variant's curve label: ``fl_hinf+gamma=10+degree=2`` (id-safe characters)."""
    if not variant:
        return label
    parts = [label]
    for k, v in variant:
        text = f"{v:g}" if isinstance(v, float) else json.dumps(v, separators=(",", ":"))
        parts.append(re.sub(r"[^A-Za-z0-9_.=]", "_", f"{k}={text}"))
    return "+".join(parts)


def plan_front(settings: FrontSettings, specs: Sequence[Any]) -> FrontPlan:
    """The front's runs: for each swept controller, each of its variants (``front.variants``:
    settings replaced, one curve each; by default the one as set), each knob factor, each of
    its specs (its tasks), the spec with the knob applied to its settings, renamed
    ``<index>-<curve label>-k<kk>-<task>`` and renumbered. Pure: nothing is simulated (the
    ``fl`` knob's base builds the controller once, to read its pole count).

    Raises:
        ValueError: a spec list whose label's runs do not share one setting.
    """
    variants = dict(settings.variants)
    n_runs = sum(
        settings.points * len(variants.get(s.controller_label, ((),)))
        for s in specs
        if s.controller_label in dict(settings.ranges)
    )
    widths = (max(3, len(str(max(n_runs - 1, 0)))), max(2, len(str(settings.points - 1))))
    runs: list[FrontRun] = []
    tasks, curves = [], []
    for label, _ in settings.ranges:
        own = [s for s in specs if s.controller_label == label]
        if any(s.controller_settings != own[0].controller_settings for s in own):
            raise ValueError(f"front: the runs of {label!r} do not share one setting")
        for variant in variants.get(label, ((),)):
            curve = variant_label(label, variant)
            info = _plan_curve(settings.factors(label), own, curve, variant, runs, widths)
            tasks.append((curve, tuple(_task_key(s) for s in own)))
            curves.append((curve, info))
    name = specs[0].scenario if specs else ""
    return FrontPlan(settings, name, tuple(tasks), tuple(curves), tuple(runs))


def _plan_curve(factors: tuple[float, ...], own: list[Any], curve: str,
                variant: Sequence[tuple[str, Any]], runs: list[FrontRun],
                widths: tuple[int, int]) -> tuple[Any, ...]:  # fmt: skip
    """Append one curve's runs to ``runs``; its ``FrontPlan.curves`` entry."""
    first = own[0]
    start = replace(first.controller_settings, **dict(variant))
    knob = knob_for(first.controller_type, start)
    assert knob is not None  # front_settings checked it
    base = knob.base(start, first.nominal, first.control_dt_s)
    values = []
    for k, c in enumerate(factors):
        swept = knob.apply(start, base, c)
        values.append(knob.value(swept))
        for t, s in enumerate(own):
            i = len(runs)
            rid = f"{i:0{widths[0]}d}-{curve}-k{k:0{widths[1]}d}-{_task_key(s)}"
            spec = replace(s, id=rid, index=i, controller_settings=swept, controller_label=curve)
            runs.append(FrontRun(spec, curve, k, t))
    return (
        first.controller_type,
        knob.name,
        knob.text,
        knob.effort_rises,
        factors,
        tuple(values),
        dict(variant),
    )


def describe(plan: FrontPlan) -> list[str]:
    """What ``fjr-mj front`` would run, in lines of text (``fjr-mj check``; nothing runs)."""
    s = plan.settings
    n_tasks = {label: len(keys) for label, keys in plan.tasks}
    out = [
        f"front: {s.points} knob values x {sum(n_tasks.values())} run(s) = {len(plan.runs)} "
        f"front run(s), one sweep (fjr-mj front); axes {s.x} against {s.y}"
    ]
    for label, info in plan.curves:
        factors = info[4]
        out.append(
            f"  {label}: {info[2]}; x [{factors[0]:.4g} ... {factors[-1]:.4g}] of the scenario's "
            f"setting, on {n_tasks[label]} task(s)"
        )
    return out


def front_specs(settings: FrontSettings, specs: Sequence[Any]) -> list[Any]:
    """The front's specs (:func:`plan_front`): pure, no simulation."""
    return plan_front(settings, specs).specs


# --------------------------------------------------------------------------------------------
# The front
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FrontPoint:
    """One knob value of one controller, over the task set.

    Attributes:
        k: its position on the knob (factors ascending).
        factor: the factor on the knob's base.
        knob_value: the knob as run (JSON).
        run_ids: its runs, one per task.
        statuses: each run's status.
        marks: of :data:`MARKS`: ``failed`` (a run failed or was not run), ``diverged`` (a
            run diverged), ``unsettled`` (a step task never entered and stayed in the 2 %
            band).
        values: axis (``metric:worst`` / ``metric:mean``) -> value, None where unavailable:
            a key the runs lack, or a task where it is undefined-but-needed (a step that
            did not settle has no settling time).
        tasks: per task, the run's value of each effort and performance metric.
    """

    k: int
    factor: float
    knob_value: Any
    run_ids: tuple[str, ...]
    statuses: tuple[str, ...]
    marks: tuple[str, ...]
    values: dict[str, float | None]
    tasks: tuple[dict[str, float | None], ...]

    @property
    def usable(self) -> bool:
        """Whether it is interpolated (not failed, not diverged)."""
        return not (set(self.marks) & _BROKEN)


@dataclass(frozen=True)
class FrontCurve:
    """One controller's front: its knob and one point per knob value (factors ascending)."""

    label: str
    controller_type: str
    knob: str
    knob_text: str
    effort_rises: bool
    points: tuple[FrontPoint, ...]
    variant: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Front:
    """Every swept controller's front on one task set (:func:`analyse_front`)."""

    scenario: str
    tasks: tuple[str, ...]
    x: str
    y: str
    curves: tuple[FrontCurve, ...]

    def curve(self, label: str) -> FrontCurve:
        for c in self.curves:
            if c.label == label:
                return c
        raise KeyError(
            f"no front for controller {label!r}; fronts: {', '.join(c.label for c in self.curves)}"
        )

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (:meth:`from_json` reads it back equal)."""
        return {
            "format": FORMAT,
            "scenario": self.scenario,
            "tasks": list(self.tasks),
            "axes": {"x": self.x, "y": self.y},
            "curves": [
                {
                    "label": c.label,
                    "controller_type": c.controller_type,
                    "knob": c.knob,
                    "knob_text": c.knob_text,
                    "effort_rises": c.effort_rises,
                    "variant": dict(c.variant),
                    "points": [
                        {
                            "k": p.k,
                            "factor": p.factor,
                            "knob_value": p.knob_value,
                            "run_ids": list(p.run_ids),
                            "statuses": list(p.statuses),
                            "marks": list(p.marks),
                            "values": dict(p.values),
                            "tasks": [dict(t) for t in p.tasks],
                        }
                        for p in c.points
                    ],
                }
                for c in self.curves
            ],
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Front:
        """The Front of :meth:`to_json` (a ``comparison`` key beside it is ignored).

        Raises:
            ValueError: not a front of this format.
        """
        if data.get("format") != FORMAT:
            raise ValueError(f"expected a front of format {FORMAT!r}, got {data.get('format')!r}")
        curves = tuple(
            FrontCurve(
                label=c["label"],
                controller_type=c["controller_type"],
                knob=c["knob"],
                knob_text=c["knob_text"],
                effort_rises=bool(c["effort_rises"]),
                variant=dict(c.get("variant", {})),
                points=tuple(
                    FrontPoint(
                        k=int(p["k"]),
                        factor=float(p["factor"]),
                        knob_value=p["knob_value"],
                        run_ids=tuple(p["run_ids"]),
                        statuses=tuple(p["statuses"]),
                        marks=tuple(p["marks"]),
                        values=dict(p["values"]),
                        tasks=tuple(dict(t) for t in p["tasks"]),
                    )
                    for p in c["points"]
                ),
            )
            for c in data["curves"]
        )
        axes = data["axes"]
        return cls(data["scenario"], tuple(data["tasks"]), axes["x"], axes["y"], curves)


def _row(row: Any) -> tuple[str, str, Mapping[str, Any] | None]:
    """(id, status, metrics) of a summary row: a summary.json entry or a RunRecord/Outcome."""
    if isinstance(row, Mapping):
        return str(row["id"]), str(row.get("status")), row.get("metrics")
    return str(row.id), str(row.status), row.metrics


def _applicable(metric: str, spec: Any) -> bool:
    """Whether ``metric`` is defined for this run's task (a None there is then a failure to
    achieve it: a step that never settles, an impact never recovered from)."""
    if metric in _STEP_METRICS:
        return spec.step_target_rad is not None
    if metric in _IMPACT_METRICS:  # impacts only: a constant load has no recovery
        return any(isinstance(d, Impact) for d in spec.disturbances)
    return True


def _value(metrics: Mapping[str, Any] | None, key: str) -> float | None:
    if metrics is None:
        return None
    v = metrics.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(v)


def _aggregate(values: list[float | None]) -> tuple[float | None, float | None]:
    """(worst = max, mean) over the tasks where the metric applies; None when it applies
    nowhere or a task lacks it."""
    if not values or any(v is None for v in values):
        return None, None
    vals = [float(v) for v in values if v is not None]
    return max(vals), math.fsum(vals) / len(vals)


def _unsettled(spec: Any, status: str, metrics: Mapping[str, Any] | None) -> bool:
    if spec.step_target_rad is None or status != "completed" or metrics is None:
        return False
    if "settled" in metrics:
        # None: no step to settle (a task that starts at its set-point, e.g. an impact on a
        # loop at rest); only a step that did not settle is marked
        return metrics["settled"] is False
    return metrics.get("settling_time_s") is None


def _point(
    plan: FrontPlan,
    label: str,
    k: int,
    runs: list[FrontRun],
    rows: Mapping[str, tuple[str, Mapping[str, Any] | None]],
) -> FrontPoint:
    info = dict(plan.curves)[label]
    statuses, per_task, marks = [], [], set()
    for r in runs:
        status, metrics = rows.get(r.spec.id, ("not run", None))
        statuses.append(status)
        if status == "diverged":
            marks.add("diverged")
        elif status != "completed":
            marks.add("failed")
        if _unsettled(r.spec, status, metrics):
            marks.add("unsettled")
        per_task.append({m: _value(metrics, m) for m in (*EFFORT_METRICS, *PERFORMANCE_METRICS)})
    values: dict[str, float | None] = {}
    for m in (*EFFORT_METRICS, *PERFORMANCE_METRICS):
        vals = [t[m] for r, t in zip(runs, per_task, strict=True) if _applicable(m, r.spec)]
        values[f"{m}:worst"], values[f"{m}:mean"] = _aggregate(vals)
    return FrontPoint(
        k=k,
        factor=info[4][k],
        knob_value=info[5][k],
        run_ids=tuple(r.spec.id for r in runs),
        statuses=tuple(statuses),
        marks=tuple(m for m in MARKS if m in marks),
        values=values,
        tasks=tuple(per_task),
    )


def analyse_front(plan: FrontPlan, rows: Sequence[Any]) -> Front:
    """The front of a plan from its runs' summary rows (summary.json entries, RunRecords or
    RunOutcomes): per controller and knob value, every effort and performance axis as the
    worst case (max) and the mean over the task set, and the point's marks. A run with no
    row counts as ``not run`` (the point is marked ``failed``)."""
    by_id = {}
    for row in rows:
        rid, status, metrics = _row(row)
        by_id[rid] = (status, metrics)
    curves = []
    for label, info in plan.curves:
        ctype, knob, text, rises, factors, _, variant = info
        own = [r for r in plan.runs if r.label == label]
        points = tuple(
            _point(plan, label, k, [r for r in own if r.k == k], by_id) for k in range(len(factors))
        )
        curves.append(FrontCurve(label, ctype, knob, text, rises, points, variant))
    tasks = plan.tasks[0][1] if plan.tasks else ()
    return Front(plan.scenario, tasks, plan.settings.x, plan.settings.y, tuple(curves))


def front_csv(front: Front) -> str:
    """front.csv: one row per controller and knob value; every axis a column."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    axes = [*EFFORT_AXES, *PERFORMANCE_AXES]
    w.writerow(["label", "type", "knob", "k", "factor", "knob_value", "marks", *axes])
    for c in front.curves:
        for p in c.points:
            w.writerow(
                [
                    c.label,
                    c.controller_type,
                    c.knob,
                    p.k,
                    repr(p.factor),
                    json.dumps(p.knob_value),
                    " ".join(p.marks),
                    *("" if p.values.get(a) is None else repr(p.values[a]) for a in axes),
                ]
            )
    return buf.getvalue()

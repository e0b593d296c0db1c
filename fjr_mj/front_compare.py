"""Controllers compared at equal effort, read off their fronts (:mod:`fjr_mj.front`) by
interpolation: :func:`curve_at`, :func:`at_equal_effort`, :func:`compare_at_equal_effort`.
The rules: docs/design.md, section 'Effort-performance fronts'."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fjr_mj.front import EFFORT_AXES, PERFORMANCE_AXES, Front, FrontCurve

__all__ = ["Flip", "Comparison", "curve_at", "at_equal_effort", "compare_at_equal_effort"]


def _check_axes(effort_axis: str, perf_axis: str) -> None:
    if effort_axis not in EFFORT_AXES:
        raise ValueError(
            f"effort axis: expected one of {', '.join(EFFORT_AXES)}, got {effort_axis!r}"
        )
    if perf_axis not in PERFORMANCE_AXES:
        raise ValueError(
            f"performance axis: expected one of {', '.join(PERFORMANCE_AXES)}, got {perf_axis!r}"
        )


def _segments(
    curve: FrontCurve, x_axis: str, y_axis: str
) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Adjacent pairs (in knob order) of usable points with both values: the curve's pieces,
    each monotone in effort (a straight piece). A failed or diverged point, or one lacking a
    value, breaks the curve there."""
    out = []
    prev: tuple[float, float] | None = None
    for p in curve.points:
        x, y = p.values.get(x_axis), p.values.get(y_axis)
        if not p.usable or x is None or y is None or not x > 0:
            prev = None
            continue
        if prev is not None:
            out.append((prev, (x, y)))
        prev = (x, y)
    return out


def _interp(a: tuple[float, float], b: tuple[float, float], x: float, scale: str) -> float:
    """y at effort x on the piece a-b: in log x, and log y where both ends are > 0
    (``loglog``); both linear (``linear``). The ends are returned exactly."""
    (xa, ya), (xb, yb) = a, b
    if x == xa:
        return ya
    if x == xb:
        return yb
    if scale == "linear":
        return ya + (yb - ya) * (x - xa) / (xb - xa)
    s = (math.log(x) - math.log(xa)) / (math.log(xb) - math.log(xa))
    if ya > 0 and yb > 0:
        return math.exp(math.log(ya) + s * (math.log(yb) - math.log(ya)))
    return ya + s * (yb - ya)


def curve_at(
    curve: FrontCurve, effort_axis: str, effort: float, perf_axis: str, scale: str = "loglog"
) -> float | None:
    """One controller's performance at one effort: interpolated on every piece of its curve
    whose ends bracket ``effort`` (a lone usable point counts where it equals it); the best
    (lowest) when the curve passes that effort more than once; None outside its pieces."""
    if scale not in ("loglog", "linear"):
        raise ValueError(f"scale: expected 'loglog' or 'linear', got {scale!r}")
    found = []
    for a, b in _segments(curve, effort_axis, perf_axis):
        lo, hi = min(a[0], b[0]), max(a[0], b[0])
        if lo <= effort <= hi and (a[0] != b[0] or effort == a[0]):
            found.append(a[1] if a[0] == b[0] else _interp(a, b, effort, scale))
    if not found:
        for p in curve.points:
            x, y = p.values.get(effort_axis), p.values.get(perf_axis)
            if p.usable and x == effort and y is not None:
                found.append(y)
    return min(found) if found else None


def at_equal_effort(
    front: Front, effort_axis: str, effort: float, perf_axis: str, *, scale: str = "loglog"
) -> dict[str, float | None]:
    """Every controller's performance at one effort (:func:`curve_at`), by label; None where
    its curve does not reach that effort.

    Args:
        effort_axis: e.g. ``peak_voltage_V:worst`` (matched over every task of the set).
        effort: in the axis's unit (V, V² s, V).
        perf_axis: e.g. ``iae_rad_s:mean``.
        scale: ``loglog`` (log effort; log performance where > 0) or ``linear``.
    """
    _check_axes(effort_axis, perf_axis)
    return {c.label: curve_at(c, effort_axis, effort, perf_axis, scale) for c in front.curves}


@dataclass(frozen=True)
class Flip:
    """Where the winner changes: at ``effort`` (in the effort axis's unit) from ``before``
    (the winner below) to ``after``."""

    effort: float
    before: str
    after: str


@dataclass(frozen=True)
class Comparison:
    """The controllers compared at equal effort over the overlap of their curves.

    Attributes:
        effort_axis, perf_axis, scale: as :func:`at_equal_effort`.
        labels: the controllers compared.
        overlap: (low, high) effort where every curve exists (its usable points' span), or
            None when they do not overlap.
        samples: ``(effort, {label: performance | None}, winner | None)`` on a geometric
            grid over the overlap; the winner is the lowest performance there.
        flips: where the winner changes, located by bisection between grid samples.
    """

    effort_axis: str
    perf_axis: str
    scale: str
    labels: tuple[str, ...]
    overlap: tuple[float, float] | None
    samples: tuple[tuple[float, dict[str, float | None], str | None], ...]
    flips: tuple[Flip, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "effort_axis": self.effort_axis,
            "perf_axis": self.perf_axis,
            "scale": self.scale,
            "labels": list(self.labels),
            "overlap": None if self.overlap is None else list(self.overlap),
            "samples": [
                {"effort": e, "performance": dict(v), "winner": w} for e, v, w in self.samples
            ],
            "flips": [
                {"effort": f.effort, "before": f.before, "after": f.after} for f in self.flips
            ],
        }

    def text(self) -> list[str]:
        """Plain sentences: the overlap, who wins where, where it flips."""
        head = f"{self.perf_axis} at equal {self.effort_axis} ({self.scale} interpolation)"
        if self.overlap is None:
            return [f"{head}: the fronts of {', '.join(self.labels)} do not overlap in effort"]
        lo, hi = self.overlap
        out = [f"{head}, overlap {lo:.4g} to {hi:.4g}:"]
        first = next((w for _, _, w in self.samples if w is not None), None)
        edges = [lo, *(f.effort for f in self.flips), hi]
        winners = [first, *(f.after for f in self.flips)]
        for a, b, w in zip(edges[:-1], edges[1:], winners, strict=True):
            out.append(f"  {a:.4g} to {b:.4g}: {w or 'no curve'} lowest")
        return out


def _span(curve: FrontCurve, x_axis: str, y_axis: str) -> tuple[float, float] | None:
    xs = [x for seg in _segments(curve, x_axis, y_axis) for x, _ in seg]
    if not xs:
        xs = [
            p.values[x_axis]
            for p in curve.points  # type: ignore[misc]
            if p.usable and p.values.get(x_axis) is not None and p.values.get(y_axis) is not None
        ]
    return (min(xs), max(xs)) if xs else None


def _winner(values: Mapping[str, float | None]) -> str | None:
    have = [(v, lab) for lab, v in values.items() if v is not None]
    return min(have)[1] if have else None


def _bisect_flip(
    curves: Mapping[str, FrontCurve],
    a: str,
    b: str,
    lo: float,
    hi: float,
    axes: tuple[str, str, str],
) -> float:
    """The effort in [lo, hi] where ``a`` and ``b`` cross (bisection in log effort to 1e-12
    relative; the interval's midpoint where either is undefined inside)."""
    x_axis, y_axis, scale = axes

    def d(x: float) -> float | None:
        ya = curve_at(curves[a], x_axis, x, y_axis, scale)
        yb = curve_at(curves[b], x_axis, x, y_axis, scale)
        return None if ya is None or yb is None else ya - yb

    dl, dh = d(lo), d(hi)
    if dl is None or dh is None or (dl > 0) == (dh > 0):
        return math.sqrt(lo * hi)
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        if hi - lo <= 1e-12 * hi:
            break
        dm = d(mid)
        if dm is None:
            return mid
        if (dm > 0) == (dh > 0):
            hi, dh = mid, dm
        else:
            lo, dl = mid, dm
    return math.sqrt(lo * hi)


def compare_at_equal_effort(
    front: Front,
    effort_axis: str | None = None,
    perf_axis: str | None = None,
    *,
    labels: Sequence[str] | None = None,
    samples: int = 65,
    scale: str = "loglog",
) -> Comparison:
    """Which controller wins (the lowest ``perf_axis``) at each effort over the overlap of
    the curves' effort spans, and where the winner flips.

    Args:
        effort_axis, perf_axis: default the front's ``x`` and ``y``.
        labels: the controllers compared (default: all).
        samples: grid points over the overlap (geometric).
        scale: as :func:`at_equal_effort`.
    """
    x_axis, y_axis = effort_axis or front.x, perf_axis or front.y
    _check_axes(x_axis, y_axis)
    names = tuple(labels) if labels is not None else tuple(c.label for c in front.curves)
    curves = {n: front.curve(n) for n in names}
    spans = [_span(c, x_axis, y_axis) for c in curves.values()]
    overlap = None
    if spans and all(s is not None for s in spans):
        lo = max(s[0] for s in spans if s is not None)
        hi = min(s[1] for s in spans if s is not None)
        overlap = (lo, hi) if lo <= hi else None
    if overlap is None:
        return Comparison(x_axis, y_axis, scale, names, None, (), ())
    lo, hi = overlap
    grid = [lo] if lo == hi else [float(v) for v in np.geomspace(lo, hi, max(samples, 2))]
    if len(grid) > 1:
        grid[0], grid[-1] = lo, hi
    rows = []
    for e in grid:
        vals = {n: curve_at(c, x_axis, e, y_axis, scale) for n, c in curves.items()}
        rows.append((e, vals, _winner(vals)))
    flips = []
    for (e0, _, w0), (e1, _, w1) in zip(rows, rows[1:], strict=False):
        if w0 is not None and w1 is not None and w0 != w1:
            at = _bisect_flip(curves, w0, w1, e0, e1, (x_axis, y_axis, scale))
            flips.append(Flip(at, w0, w1))
    return Comparison(x_axis, y_axis, scale, names, overlap, tuple(rows), tuple(flips))

"""The front figure: one curve per controller in the (effort, performance) plane, every knob
value marked, diverged, failed and unsettled knob values marked apart (:mod:`fjr_mj.front`)."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import Any

from fjr_mj.front import EFFORT_AXES, PERFORMANCE_AXES, Front

__all__ = ["front_figure", "write_front_figure", "axis_label"]

_UNITS = {
    "peak_voltage_V": "V",
    "voltage_energy_V2s": "V² s",
    "voltage_tv_V": "V",
    "iae_rad_s": "rad s",
    "settling_time_s": "s",
    "overshoot_pct": "%",
    "residual_max_deg": "deg",
    "impact_recovery_s": "s",
}
#: marker of a point by its most severe mark (none: a filled circle)
_MARKERS = {"failed": "X", "diverged": "x", "unsettled": "^", None: "o"}


def _pyplot() -> Any:
    """``matplotlib.pyplot`` on the non-interactive Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def axis_label(axis: str) -> str:
    """``iae_rad_s:mean`` -> ``iae_rad_s, mean over tasks [rad s]``."""
    metric, agg = axis.split(":")
    what = "worst case" if agg == "worst" else "mean"
    return f"{metric}, {what} over tasks [{_UNITS.get(metric, '')}]"


def _limits(values: list[float], log: bool) -> tuple[float, float] | None:
    """Axis limits around ``values`` with a 5 % margin (of the decades on a log axis)."""
    if not values:
        return None
    lo, hi = min(values), max(values)
    if log:
        span = max(math.log10(hi / lo), 0.1)
        return lo / 10 ** (0.05 * span), hi * 10 ** (0.05 * span)
    pad = 0.05 * (hi - lo) if hi > lo else 0.05 * abs(hi) or 1.0
    return lo - pad, hi + pad


def _mark_points(ax: Any, c: Any, color: str, x: str, y: str, box: Any) -> None:
    """Every knob value of curve ``c`` with its marker and factor; a point off the usable
    points' box (a diverged run's kilovolts) is drawn on the box's edge, said off scale."""
    for p in c.points:
        px, py = p.values.get(x), p.values.get(y)
        if px is None or py is None:
            continue
        mark = next(iter(p.marks), None)
        text = f"×{p.factor:.3g}"
        if box is not None:
            (x0, x1), (y0, y1) = box
            cx, cy = min(max(px, x0), x1), min(max(py, y0), y1)
            if (cx, cy) != (px, py):
                text += f" {mark or ''} off scale ({px:.3g}, {py:.3g})"
                px, py = cx, cy
        hollow = mark is not None and mark != "unsettled"
        ax.plot(
            [px],
            [py],
            _MARKERS[mark],
            color=color,
            ms=6,
            mfc="none" if hollow else color,
            clip_on=False,
        )
        ax.annotate(
            text, (px, py), textcoords="offset points", xytext=(4, 3), fontsize=6, color=color
        )


def front_figure(front: Front, x: str | None = None, y: str | None = None) -> Any:
    """The figure of ``front`` on axes ``x`` (effort) and ``y`` (performance), default the
    front's own. Lines join the usable knob values (not failed, not diverged) in knob order;
    every knob value is marked with its factor, failed, diverged and unsettled ones with their
    own markers. The axes fit the usable points (log where every value is > 0); a point
    outside them is drawn on the edge and labelled with its values.

    Raises:
        ValueError: an unknown axis.
    """
    x, y = x or front.x, y or front.y
    if x not in EFFORT_AXES or y not in PERFORMANCE_AXES:
        raise ValueError(
            f"front figure: expected an effort axis and a performance axis, got {x!r}, {y!r}"
        )
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8.0, 7.0), layout="constrained")
    lines = []
    for c in front.curves:
        pts = [(p.values.get(x), p.values.get(y)) for p in c.points if p.usable]
        lines.append([(px, py) for px, py in pts if px is not None and py is not None])
    xs = [px for line in lines for px, _ in line]
    ys = [py for line in lines for _, py in line]
    logx, logy = bool(xs) and min(xs) > 0, bool(ys) and min(ys) > 0
    xl, yl = _limits(xs, logx), _limits(ys, logy)
    box = (xl, yl) if xl is not None and yl is not None else None
    for i, (c, line) in enumerate(zip(front.curves, lines, strict=True)):
        color = f"C{i % 10}"
        lost = [
            f"×{p.factor:.3g} {' '.join(p.marks) or 'no value'}"
            for p in c.points
            if p.values.get(x) is None or p.values.get(y) is None
        ]
        label = f"{c.label} ({c.knob})" + (f"; not drawn: {', '.join(lost)}" if lost else "")
        label = "\n    ".join(textwrap.wrap(label, 60))
        if line:
            ax.plot(*zip(*line, strict=True), "-", color=color, lw=1.2, label=label)
        else:
            ax.plot([], [], "-", color=color, lw=1.2, label=label)
        _mark_points(ax, c, color, x, y, box)
    for mark, m in _MARKERS.items():
        if mark is not None:
            ax.plot(
                [], [], m, color="0.3", mfc="none" if mark != "unsettled" else "0.3", label=mark
            )
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    if box is not None:
        ax.set_xlim(*box[0])
        ax.set_ylim(*box[1])
    ax.set_xlabel(axis_label(x))
    ax.set_ylabel(axis_label(y))
    ax.set_title(f"{front.scenario}: effort-performance fronts over {len(front.tasks)} task(s)")
    ax.grid(True, which="both", alpha=0.3)
    # below the axes, where a long "not drawn" list cannot cover the curves or leave the page
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=2, fontsize=7)
    return fig


def write_front_figure(
    front: Front, path: str | Path, x: str | None = None, y: str | None = None
) -> Path:
    """Write :func:`front_figure` as a PNG (atomically) and return its path."""
    from fjr_mj.outdir import atomic_path

    path = Path(path)
    fig = front_figure(front, x, y)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=120)
    finally:
        _pyplot().close(fig)
    return path

"""The front figure: one curve per controller in the (effort, performance) plane, every knob
value marked, diverged, failed and unsettled knob values marked apart (:mod:`fjr_mj.front`)."""

from __future__ import annotations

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


def front_figure(front: Front, x: str | None = None, y: str | None = None) -> Any:
    """The figure of ``front`` on axes ``x`` (effort) and ``y`` (performance), default the
    front's own. Lines join the knob values in knob order; a failed or diverged point is drawn
    at its values when it has them, with its own marker, and breaks no line it is not on.
    Logarithmic axes where every drawn value is > 0.

    Raises:
        ValueError: an unknown axis.
    """
    x, y = x or front.x, y or front.y
    if x not in EFFORT_AXES or y not in PERFORMANCE_AXES:
        raise ValueError(
            f"front figure: expected an effort axis and a performance axis, got {x!r}, {y!r}"
        )
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 5.0), constrained_layout=True)
    xs_all: list[float] = []
    ys_all: list[float] = []
    for i, c in enumerate(front.curves):
        color = f"C{i % 10}"
        pts = [(p, p.values.get(x), p.values.get(y)) for p in c.points]
        line = [(px, py) for p, px, py in pts if p.usable and px is not None and py is not None]
        if line:
            ax.plot(
                *zip(*line, strict=True), "-", color=color, lw=1.2, label=f"{c.label} ({c.knob})"
            )
        for p, px, py in pts:
            if px is None or py is None:
                continue
            mark = next(iter(p.marks), None)
            hollow = mark is not None and mark != "unsettled"
            ax.plot([px], [py], _MARKERS[mark], color=color, ms=6, mfc="none" if hollow else color)
            ax.annotate(
                f"×{p.factor:.3g}",
                (px, py),
                textcoords="offset points",
                xytext=(4, 3),
                fontsize=6,
                color=color,
            )
            xs_all.append(px)
            ys_all.append(py)
    for mark, m in _MARKERS.items():
        if mark is not None:
            ax.plot(
                [], [], m, color="0.3", mfc="none" if mark != "unsettled" else "0.3", label=mark
            )
    if xs_all and min(xs_all) > 0:
        ax.set_xscale("log")
    if ys_all and min(ys_all) > 0:
        ax.set_yscale("log")
    ax.set_xlabel(axis_label(x))
    ax.set_ylabel(axis_label(y))
    ax.set_title(f"{front.scenario}: effort-performance fronts over {len(front.tasks)} task(s)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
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

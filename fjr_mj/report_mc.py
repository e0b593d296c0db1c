"""The Monte Carlo figure of ``fjr-mj report``: every sample at once, as bands.

:func:`monte_carlo_figure` draws, for each link, three rows (link angle, tracking error
q_ref − q, applied voltage) and one column per step target. In each panel every controller
gets, over its completed samples, the pointwise median (a line), the 5–95 % band and the
min–max band (:class:`fjr_mj.bands.BandBuilder`, on at most :data:`fjr_mj.bands.BAND_POINTS`
instants); up to :data:`MAX_TRACES` samples that stopped early are drawn as their own traces
(clipped to the completed range and marked where they stop, as in the other figures). One
legend names every band, the reference and the stopped samples.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from fjr_mj.bands import BandBuilder, Bands

__all__ = ["MAX_TRACES", "monte_carlo_figure"]

#: Samples that stopped early drawn as traces per panel; the legend counts the others.
MAX_TRACES = 50

#: (quantity of :data:`fjr_mj.bands.QUANTITIES`, array, y label) of each row, per link.
_ROWS = (
    ("angle_deg", "q_link", "angle (deg)"),
    ("error_deg", None, "tracking error (deg)"),
    ("voltage_V", "voltage", "voltage (V)"),
)


def _bands(runs: list[Any]) -> Bands | None:
    """The bands of ``runs`` (RunData of one controller and one target)."""
    b = BandBuilder()
    for r in runs:
        a = r.arrays
        view = SimpleNamespace(t=a["t"], q_link=a["q_link"], q_ref=a["q_ref"], voltage=a["voltage"])
        b.add(r.id, view, r.status == "completed")
    return b.bands()


def _stopped_y(run: Any, quantity: str, k: int) -> np.ndarray:
    q = np.degrees(run.series("q_link", k))
    if quantity == "angle_deg":
        return q
    if quantity == "error_deg":
        return np.degrees(run.series("q_ref", k)) - q
    return run.series("voltage", k)


def _draw_group(panels: dict[str, Any], runs: list[Any], k: int, color: Any, name: str) -> None:
    """One controller's samples of one target on the three panels of link ``k``."""
    bands = _bands([r for r in runs if r.status == "completed"])
    done = bands.completed if bands is not None else 0
    for quantity, panel in panels.items():
        ax = panel.ax
        if bands is not None and k < bands.reference_deg.shape[1]:
            st = {s: v[:, k] for s, v in bands.stats[quantity].items()}
            ax.fill_between(bands.t, st["min"], st["max"], color=color, alpha=0.13, lw=0,
                            label=f"{name}: min–max")  # fmt: skip
            ax.fill_between(bands.t, st["p5"], st["p95"], color=color, alpha=0.33, lw=0,
                            label=f"{name}: 5–95 %")  # fmt: skip
            ax.plot(bands.t, st["median"], color=color, lw=1.4,
                    label=f"{name}: median of {done} completed")  # fmt: skip
            panel.context += [st["min"], st["max"]]
            if quantity == "angle_deg":
                panel.reference(bands.t, bands.reference_deg[:, k], "0.3")
        stopped = [r for r in runs if r.status != "completed" and r.has_data and k < r.n_links]
        for r in stopped[:MAX_TRACES]:
            panel.plot(r, r.series("t", k), _stopped_y(r, quantity, k), color, lw=0.8,
                       alpha=0.8)  # fmt: skip
        if stopped:
            more = len(stopped) - MAX_TRACES
            extra = f"; {more} more not drawn" if more > 0 else ""
            ax.plot([], [], color=color, lw=0.8, marker="x",
                    label=f"{name}: {len(stopped)} stopped early{extra}")  # fmt: skip


def monte_carlo_figure(rs: Any, *, title: str | None = None) -> Any:
    """The Monte Carlo figure of a :class:`fjr_mj.report.RunSet` (see the module text)."""
    from fjr_mj.report import (
        Panel,
        agg_pyplot,
        key_label,
        line_colors,
        link_title,
        no_data,
        plotted,
    )

    plt = agg_pyplot()
    ctrls = rs.controllers()
    keys = rs.target_keys() or [None]
    n = rs.n_links()
    cols = line_colors(len(ctrls))
    rows = 3 * n
    fig, axes = plt.subplots(rows, len(keys), figsize=(6.0 * len(keys) + 3.5, 2.3 * rows + 1.2),
                             sharex=True, squeeze=False)  # fmt: skip
    drawn = plotted(rs.runs)
    for j, key in enumerate(keys):
        runs = [r for r in drawn if r.targets_deg == key]
        for k in range(n):
            panels = {q: Panel(axes[3 * k + i, j]) for i, (q, _, _) in enumerate(_ROWS)}
            for c, name in zip(cols, ctrls, strict=False):
                mine = [r for r in runs if r.controller == name and k < r.n_links]
                if mine:
                    _draw_group(panels, mine, k, c, name)
            for i, (quantity, _, label) in enumerate(_ROWS):
                p = panels[quantity]
                p.finish()
                p.ax.grid(True, alpha=0.3)
                if not runs:
                    no_data(p.ax)
                if quantity == "error_deg":
                    p.ax.axhline(0.0, color="0.6", lw=0.6)
                if j == 0:
                    which = f"link {k + 1} " if n > 1 else ""
                    p.ax.set_ylabel(f"{which}{label}", fontsize=8)
                if i == 0:
                    head = link_title(k, n, runs) if n > 1 else ""
                    head = head or (f"target {key_label(key)}" if key is not None else "")
                    p.ax.set_title(head, fontsize=9, loc="left")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    legend: dict[str, Any] = {}
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if not lab.startswith("_"):
                legend.setdefault(lab, h)
    ref = plt.Line2D([], [], color="0.3", lw=0.8, alpha=0.5, linestyle=(0, (1, 1)))
    handles, labels = [*legend.values(), ref], [*legend, "reference (first sample)"]
    fig.legend(handles, labels, fontsize=8, loc="center left", bbox_to_anchor=(1.0, 0.5))
    done = sum(r.status == "completed" for r in rs.runs)
    fig.suptitle(title or f"{rs.scenario}: {len(rs.runs)} Monte Carlo samples ({done} completed)"
                 ": median, 5–95 % and min–max")  # fmt: skip
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.98))  # room for the title
    return fig

"""How the Fig. 8 verdicts move with the impact's size: recovery time against pulse torque.

The paper does not size its impacts; the reproduction's scenario chose 3 N m for 50 ms. This
study runs the same case (preset ``paper_sec6``, one link, the loop at rest at its set-point,
a pulse at 1 s) for pulse torques over :data:`PULSES_NM` at 60°, 90° and 180°, for the
proposal, the comparator and the integral baselines, in one batch. Recovery is the time from
the pulse's start until |q − q_ref| stays below the band (1°) to the end of the run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fjr_mj.controllers.registry import build_controller
from fjr_mj.params import RobotParams, preset
from fjr_mj.reference import StepReference
from fjr_mj.simulator import BatchSimulator, Impact, RunStatus

__all__ = ["PULSES_NM", "CONTROLLERS", "impact_size_study", "plot_impact_size_study",
           "recovery_time", "crossing"]  # fmt: skip

#: Pulse torques, N m (the scenario's 3 N m among them), each for :data:`PULSE_S`.
PULSES_NM: tuple[float, ...] = (2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0)
PULSE_S, AT_S, BAND_DEG = 0.05, 1.0, 1.0
TARGETS_DEG: tuple[float, ...] = (60.0, 90.0, 180.0)
#: (label, type, settings): the laws compared, with the scenario's settings.
CONTROLLERS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("fl_hinf", "fl_hinf", {}),
    ("nl_hinf", "nl_hinf", {}),
    ("lqr", "lqr", {}),
)


def recovery_time(t: np.ndarray, e_deg: np.ndarray, at_s: float, band_deg: float) -> float | None:
    """Time from ``at_s`` until |e| stays within ``band_deg`` to the end (0 if it never left
    it); None when the run ends outside the band."""
    after = t >= at_s - 1e-12
    ta, ea = t[after], np.abs(e_deg[after])
    out = np.flatnonzero(ea > band_deg)
    if out.size == 0:
        return 0.0
    if out[-1] == ea.size - 1:
        return None
    return float(ta[out[-1] + 1] - at_s)


def crossing(xs: Sequence[float], ys: Sequence[float | None], level: float) -> float | None:
    """The first x where the piecewise-linear y(x) reaches ``level`` from below or above
    (None: it does not within the grid; a None y counts as above every level)."""
    ys_ = [math.inf if y is None else float(y) for y in ys]
    for i in range(len(xs) - 1):
        x0, x1, y0, y1 = float(xs[i]), float(xs[i + 1]), ys_[i], ys_[i + 1]
        if (y0 - level) * (y1 - level) <= 0 and y0 != y1:
            if math.isinf(y1):
                return float(x1)
            return float(x0 + (level - y0) * (x1 - x0) / (y1 - y0))
    return None


def impact_size_study(
    pulses_nm: Sequence[float] = PULSES_NM,
    *,
    targets_deg: Sequence[float] = TARGETS_DEG,
    controllers: Sequence[tuple[str, str, dict[str, Any]]] = CONTROLLERS,
    duration_s: float = 10.0,
    nominal: RobotParams | None = None,
) -> list[dict[str, Any]]:
    """Recovery time per (controller, target, pulse torque), one batch.

    Returns:
        Rows ``{"controller", "target_deg", "torque_Nm", "recovery_s" (None: not recovered
        within the run), "peak_deviation_deg", "status"}``.
    """
    nom = nominal or preset("paper_sec6", 1)
    cases = [(lab, typ, st, tg, tq) for lab, typ, st in controllers for tg in targets_deg
             for tq in pulses_nm]  # fmt: skip
    laws = {lab: build_controller(typ, nom, 1e-3, st)
            for lab, typ, st in controllers}  # fmt: skip
    ctrls = [laws[c[0]] for c in cases]
    refs = [StepReference((math.radians(c[3]),)) for c in cases]
    init = [(math.radians(c[3]),) for c in cases]
    dist = [(Impact(link=1, at_s=AT_S, torque_Nm=float(c[4]), duration_s=PULSE_S),)
            for c in cases]  # fmt: skip
    res = BatchSimulator([nom] * len(cases)).run(
        ctrls, refs, duration_s=duration_s, initial_q=init, disturbances=dist
    )
    rows = []
    for (lab, _typ, _st, tg, tq), r in zip(cases, res, strict=True):
        ok = r.status is RunStatus.COMPLETED
        e = np.degrees(r.q_link[:, 0] - math.radians(tg))
        after = r.t >= AT_S - 1e-12
        rows.append({
            "controller": lab, "target_deg": float(tg), "torque_Nm": float(tq),
            "recovery_s": recovery_time(r.t, e, AT_S, BAND_DEG) if ok else None,
            "peak_deviation_deg": float(np.abs(e[after]).max()) if after.any() else None,
            "status": r.status.value,
        })  # fmt: skip
    return rows


def plot_impact_size_study(rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Recovery time against pulse torque, one panel per target, one line per controller,
    the 5 s deadline dashed and the scenario's 3 N m dotted. Returns the path written."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    targets = sorted({r["target_deg"] for r in rows})
    fig, axes = plt.subplots(1, len(targets), figsize=(4.2 * len(targets), 3.8), sharey=True,
                             squeeze=False)  # fmt: skip
    for ax, tg in zip(axes[0], targets, strict=True):
        for lab in dict.fromkeys(r["controller"] for r in rows):
            sel = [r for r in rows if r["controller"] == lab and r["target_deg"] == tg]
            ys = [math.nan if r["recovery_s"] is None else r["recovery_s"] for r in sel]
            ax.plot([r["torque_Nm"] for r in sel], ys, "o-", label=lab)
        ax.axhline(5.0, color="k", ls="--", lw=0.8)
        ax.axvline(3.0, color="grey", ls=":", lw=0.8)
        ax.set_title(f"impact at {tg:g}° (50 ms pulse)")
        ax.set_xlabel("pulse torque, N m")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("recovery to 1°, s")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p

"""Which constant loads each law with an integral removes, on a drive that saturates.

Not in the paper. The loop holds its set-point at rest (preset ``paper_sec6``, one link, the
24 V drive of ``fig05_07_drive``); a constant link torque acts from :data:`FROM_S` to the end.
At rest the motor must then supply the load plus gravity, so the largest load the drive can
hold at q is (Km/R)·V_lim − m g lc |sin q| (back-EMF is zero at rest):
:func:`holding_capacity`. The loads tried are fractions of it (:data:`FRACTIONS`); a load is
*removed* when the error over the last :data:`WINDOW_S` of the run stays within
:data:`REMOVED_DEG` (a window, not one sample) and no longer moves faster than
:data:`MOVING_DEG_S`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fjr_mj.controllers.registry import build_controller
from fjr_mj.disturbances import Load
from fjr_mj.params import RobotParams, preset
from fjr_mj.reference import StepReference
from fjr_mj.simulator import BatchSimulator, RunStatus

__all__ = ["CONTROLLERS", "FRACTIONS", "TARGETS_DEG", "VOLTAGE_LIMIT_V", "holding_capacity",
           "load_study", "plot_load_study", "largest_removed"]  # fmt: skip

#: The laws with an integral state, with their settings (label, type, settings).
CONTROLLERS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("fl_hinf", "fl_hinf", {}),
    ("nl_hinf", "nl_hinf", {}),
    ("lqr_i", "lqr", {"integral": "model"}),
    ("pid", "pid", {}),
    ("fl_lqr_i", "fl", {"outer": {"type": "lqr"}, "integral": "model"}),
)
#: Loads tried, as fractions of the drive's holding capacity at the set-point.
FRACTIONS: tuple[float, ...] = (0.1, 0.25, 0.5, 0.75, 0.9)
TARGETS_DEG: tuple[float, ...] = (90.0, 180.0)
VOLTAGE_LIMIT_V = 24.0
FROM_S, DURATION_S, WINDOW_S = 1.0, 20.0, 2.0
REMOVED_DEG, MOVING_DEG_S = 0.1, 0.1


def holding_capacity(p: RobotParams, q_rad: float, v_lim: float) -> float:
    """The largest constant link torque, N m, the drive holds at rest at q (the motor torque
    at full voltage, (Km/R)·V_lim, less the gravity torque there; the spring passes the
    motor's torque to the link at rest)."""
    link, mot = p.links[0], p.motors[0]
    grav = link.mass * p.world.gravity * link.com * abs(math.sin(q_rad))
    return mot.torque_constant / mot.resistance * v_lim - grav


def load_study(
    fractions: Sequence[float] = FRACTIONS,
    *,
    targets_deg: Sequence[float] = TARGETS_DEG,
    controllers: Sequence[tuple[str, str, dict[str, Any]]] = CONTROLLERS,
    duration_s: float = DURATION_S,
    voltage_limit_V: float = VOLTAGE_LIMIT_V,
) -> list[dict[str, Any]]:
    """Rows ``{"controller", "target_deg", "fraction", "load_Nm", "residual_max_deg",
    "residual_rate_deg_s", "removed", "status"}``, one batch for all cases. Both signs of the
    load are not needed: at 90° and 180° the loop is symmetric enough that the push against
    gravity (positive) is the harder one, and that is the sign used."""
    nom = preset("paper_sec6", 1).with_values({"motor.voltage_limit": float(voltage_limit_V)})
    laws = {lab: build_controller(typ, nom, 1e-3, st) for lab, typ, st in controllers}
    cases = []
    for lab, _typ, _st in controllers:
        for tg in targets_deg:
            cap = holding_capacity(nom, math.radians(tg), voltage_limit_V)
            cases += [(lab, tg, f, f * cap) for f in fractions]
    res = BatchSimulator([nom] * len(cases)).run(
        [laws[c[0]] for c in cases],
        [StepReference((math.radians(c[1]),)) for c in cases],
        duration_s=duration_s,
        initial_q=[(math.radians(c[1]),) for c in cases],
        disturbances=[(Load(link=1, torque_Nm=float(c[3]), from_s=FROM_S),) for c in cases],
    )
    rows = []
    for (lab, tg, f, load), r in zip(cases, res, strict=True):
        ok = r.status is RunStatus.COMPLETED
        e = np.degrees(r.q_link[:, 0] - math.radians(tg))
        w = r.t > r.t[-1] - WINDOW_S
        res_max = float(np.abs(e[w]).max()) if ok else None
        rate = float(np.abs(np.diff(e[w]) / np.diff(r.t[w])).max()) if ok else None
        removed = bool(ok and res_max <= REMOVED_DEG and rate <= MOVING_DEG_S)
        rows.append({"controller": lab, "target_deg": float(tg), "fraction": float(f),
                     "load_Nm": float(load), "residual_max_deg": res_max,
                     "residual_rate_deg_s": rate, "removed": removed,
                     "status": r.status.value})  # fmt: skip
    return rows


def largest_removed(rows: Sequence[dict[str, Any]], controller: str) -> dict[float, float | None]:
    """Per target, the largest load fraction below which every tried load was removed (None:
    not even the smallest)."""
    out: dict[float, float | None] = {}
    for tg in sorted({r["target_deg"] for r in rows if r["controller"] == controller}):
        sel = sorted((r for r in rows if r["controller"] == controller and r["target_deg"] == tg),
                     key=lambda r: r["fraction"])  # fmt: skip
        best = None
        for r in sel:
            if not r["removed"]:
                break
            best = r["fraction"]
        out[tg] = best
    return out


def plot_load_study(rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """The windowed residual against the load (as a fraction of the holding capacity), one
    panel per set-point, one line per law; the 'removed' bound dashed."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    targets = sorted({r["target_deg"] for r in rows})
    fig, axes = plt.subplots(1, len(targets), figsize=(4.5 * len(targets), 3.8), sharey=True,
                             squeeze=False)  # fmt: skip
    for ax, tg in zip(axes[0], targets, strict=True):
        for lab in dict.fromkeys(r["controller"] for r in rows):
            sel = [r for r in rows if r["controller"] == lab and r["target_deg"] == tg]
            ys = [math.nan if r["residual_max_deg"] is None else max(r["residual_max_deg"], 1e-4)
                  for r in sel]  # fmt: skip
            ax.semilogy([r["fraction"] for r in sel], ys, "o-", label=lab)
        ax.axhline(REMOVED_DEG, color="k", ls="--", lw=0.8)
        cap = next((r["load_Nm"] / r["fraction"] for r in rows if r["target_deg"] == tg), 0.0)
        ax.set_title(f"hold {tg:g}°, {VOLTAGE_LIMIT_V:g} V drive (capacity {cap:.2f} N m)")
        ax.set_xlabel("constant load / holding capacity")
        ax.grid(alpha=0.3, which="both")
    axes[0][0].set_ylabel(f"max |error| over the last {WINDOW_S:g} s, deg")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p

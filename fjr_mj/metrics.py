"""Step-response and effort metrics of one run (pure numpy).

:func:`compute_metrics` gives, per link and as the worst link's value, the keys of
:data:`METRIC_KEYS`: ``rise_time_s``, ``settling_time_s``, ``overshoot_pct``,
``steady_state_error_deg``, ``iae_rad_s``, ``ise_rad2_s``, ``peak_voltage_V``,
``voltage_tv_V``, ``voltage_energy_V2s``, ``peak_deflection_rad`` and ``bounded`` (None where
undefined). Their definitions: docs/design.md, section 'Metrics'.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "METRIC_KEYS",
    "STEP_KEYS",
    "compute_metrics",
    "rise_time",
    "settling_time",
    "overshoot_pct",
]

STEP_KEYS = ("rise_time_s", "settling_time_s", "overshoot_pct")
METRIC_KEYS = (
    "rise_time_s",
    "settling_time_s",
    "overshoot_pct",
    "steady_state_error_deg",
    "iae_rad_s",
    "ise_rad2_s",
    "peak_voltage_V",
    "voltage_tv_V",
    "voltage_energy_V2s",
    "peak_deflection_rad",
)

# Steps smaller than this (rad) have no meaningful normalised response.
_ZERO_STEP_RAD = 1e-9


def _first_crossing(t: np.ndarray, s: np.ndarray, level: float) -> float | None:
    """First time s(t) reaches ``level`` (s rising), linear interpolation; None if never."""
    idx = np.flatnonzero(s >= level)
    if idx.size == 0:
        return None
    k = int(idx[0])
    if k == 0:
        return float(t[0])
    s0, s1 = s[k - 1], s[k]
    frac = (level - s0) / (s1 - s0) if s1 != s0 else 1.0
    return float(t[k - 1] + frac * (t[k] - t[k - 1]))


def rise_time(t: np.ndarray, y: np.ndarray, y0: float, target: float) -> float | None:
    """10-90 % rise time of y from y0 towards target, s; None for a zero step or never rising."""
    step = target - y0
    if abs(step) < _ZERO_STEP_RAD:
        return None
    s = (np.asarray(y, dtype=float) - y0) / step
    t10 = _first_crossing(t, s, 0.1)
    t90 = _first_crossing(t, s, 0.9)
    if t10 is None or t90 is None:
        return None
    return t90 - t10


def settling_time(
    t: np.ndarray, y: np.ndarray, y0: float, target: float, band: float = 0.02
) -> float | None:
    """Time (from t[0]) after which |y - target| ≤ band·|step| for good; None if never settled."""
    step = target - y0
    if abs(step) < _ZERO_STEP_RAD:
        return None
    tol = band * abs(step)
    err = np.abs(np.asarray(y, dtype=float) - target)
    outside = np.flatnonzero(err > tol)
    if outside.size == 0:
        return 0.0
    k = int(outside[-1])
    if k == err.size - 1:
        return None
    # Interpolate where |e| falls through the band between samples k and k+1.
    e0, e1 = err[k], err[k + 1]
    frac = (e0 - tol) / (e0 - e1) if e0 != e1 else 1.0
    return float(t[k] + frac * (t[k + 1] - t[k]) - t[0])


def overshoot_pct(y: np.ndarray, y0: float, target: float) -> float | None:
    """Overshoot past the target in % of the step (0 if none); None for a zero step."""
    step = target - y0
    if abs(step) < _ZERO_STEP_RAD:
        return None
    s = (np.asarray(y, dtype=float) - y0) / step
    return float(max(0.0, np.max(s) - 1.0) * 100.0)


def _col(a: np.ndarray, n: int, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[1] != n:
        raise ValueError(f"{name}: expected shape (N, {n}), got {a.shape}")
    return a


def _worst(values: Sequence[float | None], defined: Sequence[bool]) -> float | None:
    """Largest value over links whose metric is defined; None if a defined link has None."""
    vals = [v for v, d in zip(values, defined, strict=True) if d]
    if not vals or any(v is None for v in vals):
        return None
    return float(max(vals))  # type: ignore[type-var]


def compute_metrics(
    t: np.ndarray,
    q_link: np.ndarray,
    q_motor: np.ndarray,
    voltage: np.ndarray,
    q_ref: np.ndarray,
    *,
    step_target: Sequence[float] | np.ndarray | None = None,
    bounded: bool = True,
    ss_window_s: float = 0.5,
    settling_band: float = 0.02,
) -> dict[str, Any]:
    """Metrics of one run (definitions: docs/design.md, section 'Metrics').

    Args:
        t: sample times, s, shape (N,).
        q_link, q_motor: link angles q and motor angles θ, rad, shape (N, n).
        voltage: applied voltage, V, held on [t[k], t[k+1]), shape (N, n).
        q_ref: reference, rad, shape (N, n).
        step_target: final angle of a step-like reference, rad, shape (n,); None (sines,
            multisines): rise time, settling time and overshoot are None.
        bounded: whether the run completed without diverging. When False, samples from the
            first non-finite one on are dropped and settling time and steady-state error are
            None (the response did not come to rest).
        ss_window_s: window at the end for the steady-state error, s.
        settling_band: settling band as a fraction of the step.

    Returns:
        ``{key: float | None, ..., "bounded": bool}`` plus ``per_link`` for n > 1.
    """
    t = np.asarray(t, dtype=float)
    n = np.asarray(q_link).shape[1] if np.asarray(q_link).ndim == 2 else 1
    q = _col(q_link, n, "q_link")
    th = _col(q_motor, n, "q_motor")
    v = _col(voltage, n, "voltage")
    r = _col(q_ref, n, "q_ref")
    finite = np.all(np.isfinite(np.hstack([q, th, v, r])), axis=1)
    stop = int(np.argmin(finite)) if not finite.all() else t.size
    t, q, th, v, r = t[:stop], q[:stop], th[:stop], v[:stop], r[:stop]

    per: dict[str, list[float | None]] = {k: [] for k in METRIC_KEYS}
    step_defined: list[bool] = []
    if t.size == 0:
        out: dict[str, Any] = {k: None for k in METRIC_KEYS}
        out["bounded"] = False
        return out

    target = None if step_target is None else np.asarray(step_target, dtype=float).reshape(n)
    dt = np.diff(t)
    window = t >= t[-1] - ss_window_s
    for i in range(n):
        y = q[:, i]
        e = r[:, i] - y
        if target is not None:
            y0, yt = float(y[0]), float(target[i])
            step_defined.append(abs(yt - y0) >= _ZERO_STEP_RAD)
            per["rise_time_s"].append(rise_time(t, y, y0, yt))
            st = settling_time(t, y, y0, yt, settling_band) if bounded else None
            per["settling_time_s"].append(st)
            per["overshoot_pct"].append(overshoot_pct(y, y0, yt))
        else:
            step_defined.append(False)
            for k in STEP_KEYS:
                per[k].append(None)
        sse = float(np.degrees(np.mean(np.abs(e[window])))) if bounded else None
        per["steady_state_error_deg"].append(sse)
        per["iae_rad_s"].append(float(np.trapezoid(np.abs(e), t)))
        per["ise_rad2_s"].append(float(np.trapezoid(e**2, t)))
        per["peak_voltage_V"].append(float(np.max(np.abs(v[:, i]))))
        per["voltage_tv_V"].append(float(np.sum(np.abs(np.diff(v[:, i])))))
        per["voltage_energy_V2s"].append(float(np.sum(v[:-1, i] ** 2 * dt)))
        per["peak_deflection_rad"].append(float(np.max(np.abs(th[:, i] - y))))

    out = {}
    for k in METRIC_KEYS:
        if k in STEP_KEYS:
            out[k] = _worst(per[k], step_defined)
        else:
            vals = per[k]
            out[k] = None if any(x is None for x in vals) else float(max(vals))  # type: ignore
    out["bounded"] = bool(bounded)
    if n > 1:
        out["per_link"] = {k: per[k] for k in METRIC_KEYS}
    for k, val in out.items():
        if isinstance(val, float) and not math.isfinite(val):
            out[k] = None
    return out

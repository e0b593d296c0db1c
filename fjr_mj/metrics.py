"""Step-response, effort, residual and impact metrics of one run (pure numpy).

:func:`compute_metrics` gives, per link and as the worst link's value, the keys of
:data:`METRIC_KEYS`: ``rise_time_s``, ``settling_time_s``, ``overshoot_pct``,
``steady_state_error_deg``, ``iae_rad_s``, ``ise_rad2_s``, ``peak_voltage_V``,
``voltage_tv_V``, ``voltage_energy_V2s``, ``peak_deflection_rad``, ``residual_max_deg``,
``residual_rate_deg_s``, ``impact_recovery_s`` and ``impact_peak_deviation_deg`` (None where
undefined), and the flags ``bounded`` and ``settled``. Their definitions: docs/design.md,
section 'Metrics'. :func:`recovery` is the one definition of an impact's recovery, shared with
:func:`fjr_mj.report.impact_recovery`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fjr_mj.errors import ParameterError
from fjr_mj.numbers import finite

__all__ = [
    "METRIC_KEYS",
    "FLAG_KEYS",
    "STEP_KEYS",
    "MetricSettings",
    "compute_metrics",
    "recovery",
    "rise_time",
    "settling_time",
    "overshoot_pct",
]

STEP_KEYS = ("rise_time_s", "settling_time_s", "overshoot_pct")
#: Keys of the impact metrics (None for a run without impacts).
IMPACT_KEYS = ("impact_recovery_s", "impact_peak_deviation_deg")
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
    "residual_max_deg",
    "residual_rate_deg_s",
    *IMPACT_KEYS,
)
#: The boolean keys of every run's metrics (``settled`` None where undefined).
FLAG_KEYS = ("bounded", "settled")

# Steps smaller than this (rad) have no meaningful normalised response.
_ZERO_STEP_RAD = 1e-9


@dataclass(frozen=True)
class MetricSettings:
    """How a run's windowed metrics are measured (a scenario's ``metrics`` key).

    Attributes:
        residual_window_s: the window (T − W, T] at the end of the run over which
            ``residual_max_deg``, ``residual_rate_deg_s`` and ``settled`` are taken, s (> 0).
        impact_band_deg: |e| below which an impact counts as recovered, degrees (> 0).
    """

    residual_window_s: float = 1.0
    impact_band_deg: float = 1.0

    def __post_init__(self) -> None:
        finite("metrics.residual_window_s", self.residual_window_s, positive=True)
        finite("metrics.impact_band_deg", self.impact_band_deg, positive=True)

    def to_meta(self) -> dict[str, float]:
        """JSON-ready: ``{"residual_window_s", "impact_band_deg"}``."""
        return {
            "residual_window_s": self.residual_window_s,
            "impact_band_deg": self.impact_band_deg,
        }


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


def recovery(
    t: np.ndarray,
    error_rad: np.ndarray,
    at_s: float,
    *,
    band_deg: float = 1.0,
    until_s: float | None = None,
    complete: bool = True,
) -> dict[str, Any] | None:
    """How a disturbance starting at ``at_s`` was rejected: peak deviation and recovery time.

    Recovery time = time from ``at_s`` until |e| stays at or below ``band_deg`` up to the end
    of the window [at_s, until_s) (the end of the data when ``until_s`` is None); 0 if |e|
    never left the band. The window's samples are those with t ≥ at_s − 1e-12 s (and
    t < until_s).

    Args:
        t: sample times, s, shape (N,).
        error_rad: tracking error q_ref − q of the disturbed link, rad, shape (N,).
        at_s: start of the disturbance, s.
        band_deg: the band, degrees.
        until_s: end of the window, s (the next disturbance's start); None: the end of data.
        complete: False when the data stops early (a diverged run): never ``recovered``.

    Returns:
        ``{"at_s", "peak_deviation_deg", "recovery_s", "recovered"}``, or None when the window
        holds no sample. ``recovered`` is False when the window ends outside the band (or the
        data is not complete); ``recovery_s`` is then the time from ``at_s`` to the window's
        last sample (a lower bound).
    """
    t = np.asarray(t, dtype=float)
    e = np.degrees(np.abs(np.asarray(error_rad, dtype=float)))
    inside = t >= at_s - 1e-12
    if until_s is not None:
        inside &= t < until_s - 1e-12
    if not inside.any():
        return None
    ta, ea = t[inside], e[inside]
    outside = np.flatnonzero(ea > band_deg)
    if outside.size == 0:
        rec, ok = 0.0, True
    elif outside[-1] == ea.size - 1:
        rec, ok = float(ta[-1] - at_s), False
    else:
        rec, ok = float(ta[int(outside[-1]) + 1] - at_s), True
    return {
        "at_s": float(at_s),
        "peak_deviation_deg": float(ea.max()),
        "recovery_s": rec,
        "recovered": bool(ok and complete),
    }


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
    return float(max(vals))  # type: ignore[type-var,arg-type]


def _impact_list(impacts: Sequence[Any], n: int) -> list[tuple[int, float]]:
    """(0-based link, start s) of every impact: :class:`~fjr_mj.simulator.Impact` objects or
    their meta dicts (``type`` ``impact`` or none); other disturbances (loads) are skipped."""
    out: list[tuple[int, float]] = []
    for d in impacts:
        if isinstance(d, Mapping):
            if d.get("type", "impact") != "impact":
                continue
            link, at = d.get("link", 1), d.get("at_s")
        else:
            if getattr(d, "to_meta", None) is not None and d.to_meta().get("type") != "impact":
                continue
            link, at = getattr(d, "link", 1), getattr(d, "at_s", None)
        if at is None:
            continue
        if not isinstance(link, int) or not 1 <= link <= n:
            raise ParameterError(f"impacts: link {link!r} out of range; links are 1..{n}")
        out.append((link - 1, float(at)))
    return out


def _impact_metrics(
    t: np.ndarray, e: np.ndarray, impacts: list[tuple[int, float]], band_deg: float
) -> tuple[list[float | None], list[float | None], list[bool]]:
    """Per link: the worst recovery time (None if an impact on it never recovered before the
    next impact or the end), the largest peak deviation (deg), and whether it had impacts."""
    n = e.shape[1]
    rec: list[list[float | None]] = [[] for _ in range(n)]
    peak: list[list[float]] = [[] for _ in range(n)]
    starts = sorted({at for _, at in impacts})
    for link, at in impacts:
        later = [s for s in starts if s > at + 1e-12]
        r = recovery(t, e[:, link], at, band_deg=band_deg, until_s=later[0] if later else None)
        if r is None:
            continue  # no sample at or after it (cannot happen for a validated scenario)
        rec[link].append(r["recovery_s"] if r["recovered"] else None)
        peak[link].append(r["peak_deviation_deg"])
    has = [bool(p) for p in peak]
    worst_rec = [None if not r or None in r else max(r) for r in rec]  # type: ignore[type-var]
    worst_peak = [max(p) if p else None for p in peak]
    return worst_rec, worst_peak, has  # type: ignore[return-value]


def _undefined(n: int, step_target: Any) -> dict[str, Any]:
    """The metrics of a run that did not complete: every metric None (it has no final state,
    and integrals over a prefix that blew up measure nothing); ``settled`` False where the
    reference is a nonzero step (it certainly did not settle), None otherwise."""
    out: dict[str, Any] = {k: None for k in METRIC_KEYS}
    out["bounded"] = False
    out["settled"] = False if step_target is not None else None
    if n > 1:
        out["per_link"] = {k: [None] * n for k in METRIC_KEYS}
    return out


def _link_metrics(
    t: np.ndarray,
    y: np.ndarray,
    e: np.ndarray,
    th: np.ndarray,
    v: np.ndarray,
    target: float | None,
    ss: np.ndarray,
    window: np.ndarray,
    band: float,
) -> tuple[dict[str, float | None], bool, bool | None]:
    """One link's metrics (keys of METRIC_KEYS but the impact ones), whether its step is
    defined, and whether it settled (None without a step)."""
    m: dict[str, float | None] = {k: None for k in STEP_KEYS}
    defined, settled = False, None
    if target is not None:
        y0 = float(y[0])
        step = target - y0
        defined = abs(step) >= _ZERO_STEP_RAD
        m["rise_time_s"] = rise_time(t, y, y0, target)
        m["settling_time_s"] = settling_time(t, y, y0, target, band)
        m["overshoot_pct"] = overshoot_pct(y, y0, target)
        if defined:
            settled = bool(np.all(np.abs(y[window] - target) <= band * abs(step)))
    m["steady_state_error_deg"] = float(np.degrees(np.mean(np.abs(e[ss]))))
    m["iae_rad_s"] = float(np.trapezoid(np.abs(e), t))
    m["ise_rad2_s"] = float(np.trapezoid(e**2, t))
    m["peak_voltage_V"] = float(np.max(np.abs(v)))
    m["voltage_tv_V"] = float(np.sum(np.abs(np.diff(v))))
    m["voltage_energy_V2s"] = float(np.sum(v[:-1] ** 2 * np.diff(t)))
    m["peak_deflection_rad"] = float(np.max(np.abs(th - y)))
    tw, ew = t[window], np.degrees(e[window])
    m["residual_max_deg"] = float(np.max(np.abs(ew)))
    m["residual_rate_deg_s"] = (
        float(np.max(np.abs(np.diff(ew) / np.diff(tw)))) if tw.size >= 2 else None
    )
    return m, defined, settled if defined else None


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
    settings: MetricSettings | None = None,
    impacts: Sequence[Any] = (),
) -> dict[str, Any]:
    """Metrics of one run (definitions: docs/design.md, section 'Metrics').

    Args:
        t: sample times, s, shape (N,).
        q_link, q_motor: link angles q and motor angles θ, rad, shape (N, n).
        voltage: applied voltage, V, held on [t[k], t[k+1]), shape (N, n).
        q_ref: reference, rad, shape (N, n).
        step_target: final angle of a step-like reference, rad, shape (n,); None (sines,
            multisines): rise time, settling time, overshoot and ``settled`` are None.
        bounded: whether the run completed without diverging. When False every metric is None
            (``settled`` False for a step): the run has no final state, and what it did before
            blowing up is no performance or effort figure.
        ss_window_s: window at the end for the steady-state error, s.
        settling_band: settling band as a fraction of the step.
        settings: the residual window and the impact band (default :class:`MetricSettings`).
        impacts: the run's impacts (:class:`~fjr_mj.simulator.Impact` or their meta dicts;
            other disturbances are ignored), for ``impact_recovery_s`` and
            ``impact_peak_deviation_deg``.

    Returns:
        ``{key: float | None, ..., "bounded": bool, "settled": bool | None}`` plus ``per_link``
        for n > 1.
    """
    settings = MetricSettings() if settings is None else settings
    t = np.asarray(t, dtype=float)
    n = np.asarray(q_link).shape[1] if np.asarray(q_link).ndim == 2 else 1
    q = _col(q_link, n, "q_link")
    th = _col(q_motor, n, "q_motor")
    v = _col(voltage, n, "voltage")
    r = _col(q_ref, n, "q_ref")
    imps = _impact_list(impacts, n)
    finite_rows = np.all(np.isfinite(np.hstack([q, th, v, r])), axis=1)
    if not bounded or t.size == 0 or not finite_rows.all():
        return _undefined(n, step_target)

    target = None if step_target is None else np.asarray(step_target, dtype=float).reshape(n)
    ss = t >= t[-1] - ss_window_s
    # the last W s, (T − W, T]: W / h samples on a grid of step h (the 1e-12 s keeps the
    # sample at T − W out whatever the rounding of T − W)
    window = t >= t[-1] - settings.residual_window_s + 1e-12
    if not window.any():  # a window shorter than 1e-12 s: the last sample
        window[-1] = True
    per: dict[str, list[Any]] = {k: [] for k in METRIC_KEYS}
    step_defined: list[bool] = []
    settled: list[bool] = []
    e = r - q
    for i in range(n):
        tg = None if target is None else float(target[i])
        m, defined, ok = _link_metrics(t, q[:, i], e[:, i], th[:, i], v[:, i], tg, ss, window,
                                       settling_band)  # fmt: skip
        for k, val in m.items():
            per[k].append(val)
        step_defined.append(defined)
        if ok is not None:
            settled.append(ok)
    rec, peak, hit = _impact_metrics(t, e, imps, settings.impact_band_deg)
    per["impact_recovery_s"], per["impact_peak_deviation_deg"] = rec, peak

    return _aggregate(per, step_defined, hit, settled)


def _aggregate(
    per: dict[str, list[Any]], step_defined: list[bool], hit: list[bool], settled: list[bool]
) -> dict[str, Any]:
    """The run's metrics from the per-link ones: the worst link's (the largest) of each;
    step metrics over the links with a nonzero step, impact metrics over the links with
    impacts; settled when every link with a step settled; ``per_link`` for n > 1."""
    out: dict[str, Any] = {}
    for k in METRIC_KEYS:
        if k in STEP_KEYS:
            out[k] = _worst(per[k], step_defined)
        elif k in IMPACT_KEYS:
            out[k] = _worst(per[k], hit)
        else:
            vals = per[k]
            out[k] = None if any(x is None for x in vals) else float(max(vals))
    out["bounded"] = True
    out["settled"] = all(settled) if settled else None
    if len(step_defined) > 1:
        out["per_link"] = {k: per[k] for k in METRIC_KEYS}
    for k, val in out.items():
        if isinstance(val, float) and not math.isfinite(val):
            out[k] = None
    return out

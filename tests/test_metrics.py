"""Metrics against closed forms: first-order and second-order step responses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_mj.metrics import METRIC_KEYS, compute_metrics, overshoot_pct, rise_time, settling_time

DT = 1e-4


def _first_order(tau: float, step: float = 1.0, t_end: float = 5.0):
    t = np.arange(0.0, t_end, DT)
    return t, step * (1 - np.exp(-t / tau))


def test_first_order_rise_and_settling():
    tau = 0.3
    t, y = _first_order(tau)
    # 10-90 %: τ ln 9; 2 % band: τ ln 50. Linear interpolation between 1e-4 s samples errs by
    # O(DT²/τ) ≪ 1e-6 s.
    assert rise_time(t, y, 0.0, 1.0) == pytest.approx(tau * math.log(9), abs=1e-6)
    assert settling_time(t, y, 0.0, 1.0) == pytest.approx(tau * math.log(50), abs=1e-6)
    assert overshoot_pct(y, 0.0, 1.0) == 0.0


def test_negative_step_and_offset_start():
    tau = 0.2
    t, y = _first_order(tau, step=-2.0)
    y = 1.0 + y  # from 1 to -1
    assert rise_time(t, y, 1.0, -1.0) == pytest.approx(tau * math.log(9), abs=1e-6)
    assert settling_time(t, y, 1.0, -1.0) == pytest.approx(tau * math.log(50), abs=1e-6)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_second_order_overshoot(zeta):
    wn = 4.0
    t = np.arange(0.0, 10.0, DT)
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    y = 1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / math.sqrt(1 - zeta**2)
    want = 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    # The peak at t = π/ωd is sampled within DT: error O((ωn DT)²) ≈ 1e-7 of the step.
    assert overshoot_pct(y, 0.0, 1.0) == pytest.approx(want, abs=1e-4)


def test_undefined_metrics_are_none():
    t = np.arange(0.0, 2.0, 0.01)
    never = 0.5 * (1 - np.exp(-t))  # stops at half the step
    assert rise_time(t, never, 0.0, 1.0) is None
    assert settling_time(t, never, 0.0, 1.0) is None
    assert rise_time(t, never, 0.3, 0.3) is None  # zero step
    assert overshoot_pct(never, 0.3, 0.3) is None


def _arrays(t, q, theta=None, v=None, ref=None):
    q = np.asarray(q, dtype=float).reshape(t.size, -1)
    theta = q if theta is None else theta
    v = np.zeros_like(q) if v is None else v
    ref = np.ones_like(q) if ref is None else ref
    return t, q, theta, v, ref


def test_integrals_and_voltage_metrics():
    t = np.arange(0.0, 2.0 + 1e-12, 0.001)
    q = np.zeros((t.size, 1))
    ref = np.ones((t.size, 1))
    v = np.where(t < 1.0, 2.0, -1.0)[:, None]
    theta = q + 0.25 * np.sin(3 * t)[:, None]
    m = compute_metrics(t, q, theta, v, ref, step_target=[1.0])
    assert m["iae_rad_s"] == pytest.approx(2.0, rel=1e-12)  # |e| = 1 for 2 s
    assert m["ise_rad2_s"] == pytest.approx(2.0, rel=1e-12)
    assert m["peak_voltage_V"] == 2.0
    assert m["voltage_tv_V"] == pytest.approx(3.0)  # one jump of 3 V
    # Zero-order hold: 4 V² for 1 s + 1 V² for 1 s.
    assert m["voltage_energy_V2s"] == pytest.approx(5.0, abs=1e-9)
    assert m["peak_deflection_rad"] == pytest.approx(0.25, abs=1e-6)
    assert m["steady_state_error_deg"] == pytest.approx(math.degrees(1.0))
    assert m["rise_time_s"] is None and m["settling_time_s"] is None
    assert m["overshoot_pct"] == 0.0
    assert m["bounded"] is True
    assert set(METRIC_KEYS) | {"bounded"} == set(m)


def test_no_step_target_gives_none_step_metrics():
    t, y = _first_order(0.3)
    m = compute_metrics(*_arrays(t, y), step_target=None)
    assert m["rise_time_s"] is None and m["settling_time_s"] is None
    assert m["overshoot_pct"] is None
    assert m["iae_rad_s"] > 0


def test_two_links_worst_and_per_link():
    t = np.arange(0.0, 5.0, DT)
    y1 = 1 - np.exp(-t / 0.2)
    y2 = 2 * (1 - np.exp(-t / 0.4))
    q = np.stack([y1, y2], axis=1)
    ref = np.tile([1.0, 2.0], (t.size, 1))
    m = compute_metrics(t, q, q, np.zeros_like(q), ref, step_target=[1.0, 2.0])
    assert m["per_link"]["rise_time_s"] == pytest.approx(
        [0.2 * math.log(9), 0.4 * math.log(9)], abs=1e-6
    )
    assert m["rise_time_s"] == pytest.approx(0.4 * math.log(9), abs=1e-6)  # the worst link
    assert m["settling_time_s"] == pytest.approx(0.4 * math.log(50), abs=1e-6)
    # Non-step metrics are the worst link's too: IAE = Δ τ (1 - e^{-T/τ}) per link (trapezoid
    # error O(DT²/τ) ≈ 1e-8), 0.2 and 0.8 rad s here.
    iae = [0.2 * (1 - math.exp(-5.0 / 0.2)), 2 * 0.4 * (1 - math.exp(-5.0 / 0.4))]
    assert m["per_link"]["iae_rad_s"] == pytest.approx(iae, abs=1e-6)
    assert m["iae_rad_s"] == pytest.approx(max(iae), abs=1e-6)


def test_zero_step_link_is_ignored_for_step_metrics():
    t = np.arange(0.0, 5.0, DT)
    y1 = 1 - np.exp(-t / 0.2)
    q = np.stack([y1, np.zeros_like(t)], axis=1)
    ref = np.tile([1.0, 0.0], (t.size, 1))
    m = compute_metrics(t, q, q, np.zeros_like(q), ref, step_target=[1.0, 0.0])
    assert m["per_link"]["rise_time_s"][1] is None
    assert m["rise_time_s"] == pytest.approx(0.2 * math.log(9), abs=1e-6)


def test_diverged_run_truncates_at_nan():
    t = np.arange(0.0, 1.0, 0.01)
    q = np.linspace(0, 1, t.size)[:, None].copy()
    q[50:] = np.nan
    m = compute_metrics(
        t, q, q, np.zeros_like(q), np.ones_like(q), step_target=[1.0], bounded=False
    )
    assert m["bounded"] is False
    assert m["settling_time_s"] is None and m["steady_state_error_deg"] is None
    assert m["iae_rad_s"] is not None and math.isfinite(m["iae_rad_s"])


def test_steady_state_error_is_the_mean_over_the_last_half_second():
    # e = t (rad) on [0, 2] s: the mean of the samples in the last 0.5 s is the midpoint 1.75 rad
    # (uniform grid, symmetric about 1.75), not the window's max (2.0) or a 1 s window's (1.5).
    t = np.arange(0.0, 2.0 + 1e-12, 0.001)
    ref = t[:, None].copy()
    q = np.zeros_like(ref)
    m = compute_metrics(t, q, q, np.zeros_like(q), ref, step_target=None)
    # round-off of a 501-sample mean of O(1) numbers, in degrees
    assert m["steady_state_error_deg"] == pytest.approx(math.degrees(1.75), rel=1e-12)


def test_settling_time_is_measured_from_the_first_sample():
    # The same first-order response on a time axis starting at t0 = 3 s: the settling time is
    # still τ ln 50 after the start (metrics docstring: "from t[0]").
    tau, t0 = 0.3, 3.0
    t, y = _first_order(tau)
    assert settling_time(t + t0, y, 0.0, 1.0) == pytest.approx(tau * math.log(50), abs=1e-6)
    assert rise_time(t + t0, y, 0.0, 1.0) == pytest.approx(tau * math.log(9), abs=1e-6)


def test_voltage_total_variation_sums_every_change():
    # V = +1, -1, +1, ... (a chattering command): N-1 jumps of 2 V each, Σ|ΔV| = 2 (N - 1);
    # peak 1 V; ∫V² dt over N-1 held intervals of 0.01 s = 0.01 (N - 1).
    t = np.arange(0.0, 1.0, 0.01)
    v = np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)[:, None]
    q = np.zeros((t.size, 1))
    m = compute_metrics(t, q, q, v, q, step_target=None)
    assert m["voltage_tv_V"] == 2.0 * (t.size - 1)  # a sum of exact integers
    assert m["peak_voltage_V"] == 1.0
    assert m["voltage_energy_V2s"] == pytest.approx(0.01 * (t.size - 1), rel=1e-12)

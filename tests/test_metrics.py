"""Metrics against closed forms: first-order and second-order step responses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_mj.metrics import (
    FLAG_KEYS,
    METRIC_KEYS,
    MetricSettings,
    compute_metrics,
    overshoot_pct,
    recovery,
    rise_time,
    settling_time,
)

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
    assert set(METRIC_KEYS) | set(FLAG_KEYS) == set(m)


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


def test_diverged_run_has_no_metrics():
    # A run that blew up has no final state, and integrals and peaks over the prefix before it
    # blew up are no performance or effort figures: every metric None ('-', JSON null), and a
    # step that was never held is not settled.
    t = np.arange(0.0, 1.0, 0.01)
    q = np.linspace(0, 1, t.size)[:, None].copy()
    q[50:] = np.nan
    for bounded in (False, True):  # a NaN in the arrays is a divergence whatever the flag
        m = compute_metrics(
            t, q, q, np.zeros_like(q), np.ones_like(q), step_target=[1.0], bounded=bounded
        )
        assert m["bounded"] is False and m["settled"] is False
        assert all(m[k] is None for k in METRIC_KEYS)
    m = compute_metrics(t, q, q, 1e12 * np.ones_like(q), np.ones_like(q), bounded=False)
    assert m["peak_voltage_V"] is None and m["settled"] is None  # no step: settled undefined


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


# --------------------------------------------------------------------------------------------
# Windowed residuals, settled, impact recovery
# --------------------------------------------------------------------------------------------

T_END, W = 10.0, 1.0


def _error_run(e: np.ndarray, t: np.ndarray, **kw):
    """A one-link run whose tracking error is ``e`` (q_ref = 0, q = -e)."""
    q = -np.asarray(e, dtype=float)[:, None]
    return compute_metrics(t, q, q, np.zeros_like(q), np.zeros_like(q), **kw)


def test_residual_max_of_a_ringing_error_is_its_extremum_in_the_window():
    # e = A e^{-σt} sin(πt): zero at every whole second, so the last sample (t = 10 s) reads 0
    # and the window [9, 10] s holds exactly one extremum, where tan(πt) = π/σ:
    # t* = 9 + atan(π/σ)/π, |e(t*)| = A e^{-σt*} sin(π t*) (|sin|, sign alternates).
    A, sigma, dt = 0.2, 0.1, 1e-4
    t = np.arange(0.0, T_END + dt / 2, dt)
    e = A * np.exp(-sigma * t) * np.sin(math.pi * t)
    ts = 9.0 + math.atan(math.pi / sigma) / math.pi
    want = math.degrees(A * math.exp(-sigma * ts) * abs(math.sin(math.pi * ts)))
    m = _error_run(e, t, settings=MetricSettings(residual_window_s=W))
    # The sampled maximum misses the true one by at most |e''| dt²/8 ≈ A π² dt² / 8 ≈ 2.5e-9
    # rad (1.4e-7 deg); rtol 1e-6 is well above it.
    assert m["residual_max_deg"] == pytest.approx(want, rel=1e-6)
    assert abs(math.degrees(e[-1])) < 1e-12 * want + 1e-12  # one sample would say "0"
    # The whole run's max (first half period, e^{-0.05}/e^{-0.95} ≈ 2.5 times larger) is not it.
    assert math.degrees(np.max(np.abs(e))) > 2 * want


def test_residual_window_is_a_setting():
    # e = t on [0, 10]: the max over the last W s is T (the end), the mean-based steady-state
    # error differs; a window of 3 s and 0.5 s give the same max but a longer window sees
    # the ramp's slope the same: only the extent matters here for the rate test below.
    # Here: a step down of e at 8.5 s from 5 to 1 rad: a 1 s window sees only 1 rad, a 2 s one 5.
    t = np.arange(0.0, T_END + 5e-4, 1e-3)
    e = np.where(t < 8.5, 5.0, 1.0)
    m1 = _error_run(e, t, settings=MetricSettings(residual_window_s=1.0))
    m2 = _error_run(e, t, settings=MetricSettings(residual_window_s=2.0))
    assert m1["residual_max_deg"] == pytest.approx(math.degrees(1.0), rel=1e-15)
    assert m2["residual_max_deg"] == pytest.approx(math.degrees(5.0), rel=1e-15)


def test_residual_rate_of_a_ramp_is_its_slope():
    # e: a steep transient (slope 10 rad/s) until 2 s, 0 until 9.5 s, then a ramp of c rad/s.
    # The rate over the last 1 s is c (finite differences of a line are exact up to rounding:
    # ~1e-16 · 10 s / 1e-3 s = 1e-12 relative), never the transient's 10 rad/s.
    c, dt = 0.03, 1e-3
    t = np.arange(0.0, T_END + dt / 2, dt)
    e = np.where(t < 2.0, 10.0 * t, 0.0) + np.where(t >= 9.5, c * (t - 9.5), 0.0)
    m = _error_run(e, t)
    assert m["residual_rate_deg_s"] == pytest.approx(math.degrees(c), rel=1e-9)
    assert m["residual_max_deg"] == pytest.approx(math.degrees(c * 0.5), rel=1e-9)


def test_residual_rate_of_a_sine_is_its_peak_slope():
    # e = A sin(πt) over [9, 10] s crosses zero at 9 and 10 s, where |ė| = Aπ is largest. The
    # forward difference there is A sin(π dt)/dt = Aπ (1 - (π dt)²/6 + ...): relative error
    # 1.6e-6 at dt = 1 ms; rtol 1e-5.
    A, dt = 0.1, 1e-3
    t = np.arange(0.0, T_END + dt / 2, dt)
    m = _error_run(A * np.sin(math.pi * t), t)
    assert m["residual_rate_deg_s"] == pytest.approx(math.degrees(A * math.pi), rel=1e-5)


def _first_order_run(tau: float, step: float = 1.0):
    t = np.arange(0.0, T_END + 5e-4, 1e-3)
    y = step * (1 - np.exp(-t / tau))[:, None]
    return t, y


def test_settled_needs_the_band_held_over_the_whole_window():
    # First order: |y - target| = e^{-t/τ} enters the 2 % band at τ ln 50 and stays. With
    # τ ln 50 = 8.5 s it holds the band over the last 1 s: settled. With τ ln 50 = 9.5 s it has
    # a settling time (9.5 s) but held the band for only 0.5 s of the window: not settled.
    for t_in, want in ((8.5, True), (9.5, False)):
        tau = t_in / math.log(50)
        t, y = _first_order_run(tau)
        m = compute_metrics(t, y, y, np.zeros_like(y), np.ones_like(y), step_target=[1.0])
        assert m["settling_time_s"] == pytest.approx(t_in, abs=1e-6)
        assert m["settled"] is want, t_in


def test_settled_is_false_for_a_ringing_response_and_none_without_a_step():
    t = np.arange(0.0, T_END + 5e-4, 1e-3)
    # from 0 towards 1, ringing by ±5 % about the target to the end: never held in the 2 % band
    y = (1.0 - np.exp(-t / 0.3) + 0.05 * np.sin(2 * math.pi * t))[:, None]
    m = compute_metrics(t, y, y, np.zeros_like(y), np.ones_like(y), step_target=[1.0])
    # The ring crosses the target at t = 10 s, so the last samples are inside the band and a
    # "settling time" exists: the last exit of the band, where |0.05 sin(2πt)| = 0.02, is
    # asin(0.4)/(2π) = 0.066 s before the end (9.93 s; linear interpolation between 1 ms
    # samples, abs 2e-3 is loose); settled says what it is: not held over the window.
    assert m["settled"] is False
    assert m["settling_time_s"] == pytest.approx(10.0 - math.asin(0.4) / (2 * math.pi), abs=2e-3)
    m = compute_metrics(t, y, y, np.zeros_like(y), np.ones_like(y), step_target=None)
    assert m["settled"] is None


def test_two_links_settled_and_residuals_are_the_worst_links():
    t = np.arange(0.0, T_END + 5e-4, 1e-3)
    y1 = 1 - np.exp(-t / 0.3)
    # link 2: from 0 to 2 rad, ringing by 0.1 rad (5 % of its step) to the end
    y2 = 2.0 * (1 - np.exp(-t / 0.3)) + 0.1 * np.sin(math.pi * t)
    q = np.stack([y1, y2], axis=1)
    ref = np.tile([1.0, 2.0], (t.size, 1))
    m = compute_metrics(t, q, q, np.zeros_like(q), ref, step_target=[1.0, 2.0])
    assert m["settled"] is False
    assert m["per_link"]["residual_max_deg"][1] == pytest.approx(math.degrees(0.1), rel=1e-6)
    assert m["residual_max_deg"] == m["per_link"]["residual_max_deg"][1]
    # (link 2's 2 e^{-9/0.3} ≈ 2e-13 rad of exponential tail is far below the rtol.)
    # Link 1's residual: e^{-9/0.3} of the step, at the window's start.
    assert m["per_link"]["residual_max_deg"][0] == pytest.approx(
        math.degrees(math.exp(-9.0 / 0.3)), rel=1e-9
    )
    # A zero-step link 2 (target = start) is left out of settled, as of the step metrics.
    q[:, 1] = 0.0
    ref[:, 1] = 0.0
    m = compute_metrics(t, q, q, np.zeros_like(q), ref, step_target=[1.0, 0.0])
    assert m["settled"] is True


def test_impact_recovery_of_an_exponential_deviation():
    # e = 0 before the impact at 2 s, then D e^{-(t-2)/τ} (deg): peak D, recovery when it falls
    # through the 1° band, τ ln D; the metric reports the first sample inside the band, so it
    # is late by less than one sample (1 ms).
    D, tau, at, dt = 4.0, 0.5, 2.0, 1e-3
    t = np.arange(0.0, T_END + dt / 2, dt)
    e = np.where(t >= at, np.radians(D) * np.exp(-(t - at) / tau), 0.0)
    imp = [{"type": "impact", "link": 1, "at_s": at, "torque_Nm": 3.0, "duration_s": 0.05}]
    m = _error_run(e, t, impacts=imp)
    want = tau * math.log(D)
    assert 0.0 <= m["impact_recovery_s"] - want < dt + 1e-9
    assert m["impact_peak_deviation_deg"] == pytest.approx(D, rel=1e-12)
    assert _error_run(e, t)["impact_recovery_s"] is None  # no impact: undefined
    # Loads are no impacts: ignored here.
    load = [{"type": "load", "link": 1, "torque_Nm": 1.0, "from_s": 1.0, "until_s": None}]
    assert _error_run(e, t, impacts=load)["impact_recovery_s"] is None
    # The band is a setting: 2° is reached at τ ln(D/2).
    m2 = _error_run(e, t, impacts=imp, settings=MetricSettings(impact_band_deg=2.0))
    assert 0.0 <= m2["impact_recovery_s"] - tau * math.log(D / 2) < dt + 1e-9


def test_each_impact_must_recover_before_the_next():
    # Two impacts, at 2 s and 3 s. With τ = 0.5 s and D = 4°, the first needs τ ln 4 = 0.69 s:
    # recovered before the second; the worst is the second's (the same shape): τ ln 4 too.
    # With τ = 1 s the first needs 1.39 s > 1 s: not recovered before the next impact: None.
    dt = 1e-3
    t = np.arange(0.0, T_END + dt / 2, dt)
    imps = [
        {"type": "impact", "link": 1, "at_s": 2.0, "torque_Nm": 3.0, "duration_s": 0.05},
        {"type": "impact", "link": 1, "at_s": 3.0, "torque_Nm": 3.0, "duration_s": 0.05},
    ]
    for tau, want in ((0.5, 0.5 * math.log(4)), (1.0, None)):
        e = np.zeros_like(t)
        for at in (2.0, 3.0):
            e = np.where(t >= at, np.radians(4.0) * np.exp(-(t - at) / tau), e)
        m = _error_run(e, t, impacts=imps)
        if want is None:
            assert m["impact_recovery_s"] is None
        else:
            assert 0.0 <= m["impact_recovery_s"] - want < dt + 1e-9
        assert m["impact_peak_deviation_deg"] == pytest.approx(4.0, rel=1e-12)


def test_recovery_never_recovered_and_incomplete():
    t = np.arange(0.0, 5.0, 1e-3)
    e = np.radians(np.where(t >= 1.0, 3.0, 0.0))  # leaves the 1° band and never returns
    r = recovery(t, e, 1.0)
    assert r["recovered"] is False and r["recovery_s"] == pytest.approx(t[-1] - 1.0, abs=1e-12)
    r = recovery(t, np.zeros_like(t), 1.0, complete=False)  # in the band, but the data stops
    assert r["recovery_s"] == 0.0 and r["recovered"] is False
    assert recovery(t, e, 6.0) is None  # no sample after the impact


def test_metric_settings_reject_bad_values():
    from fjr_mj.errors import ParameterError

    with pytest.raises(ParameterError, match="residual_window_s"):
        MetricSettings(residual_window_s=0.0)
    with pytest.raises(ParameterError, match="impact_band_deg"):
        MetricSettings(impact_band_deg=float("nan"))


def test_windowed_metrics_equal_the_reports_reading_of_the_arrays():
    # fjr_mj.reproduce reads residuals from summary.json, or from the npz arrays for summaries
    # written before these metrics existed: both readings must be the same numbers, bit for bit.
    from fjr_mj.report import RunData
    from fjr_mj.reproduce import RESIDUAL_WINDOW_S, _residual

    dt = 1e-3
    t = np.arange(0.0, T_END + dt / 2, dt)
    e = 0.05 * np.exp(-0.2 * t) * np.sin(3.0 * t) + 0.01
    q, ref = -e[:, None], np.zeros((t.size, 1))
    m = compute_metrics(t, q, q, np.zeros_like(q), ref,
                        settings=MetricSettings(residual_window_s=RESIDUAL_WINDOW_S))  # fmt: skip
    run = RunData(
        id="r", controller="pd", controller_type="pd", settings={},
        reference={"type": "sine"}, overrides={}, status="completed", reason=None, metrics={},
        mc_sample=None, arrays={"t": t, "q_link": q, "q_ref": ref, "voltage": ref}, meta={},
    )  # fmt: skip
    assert _residual(run) == (m["residual_max_deg"], m["residual_rate_deg_s"])


def test_a_diverged_run_shows_dashes_and_stores_nulls():
    # A 50 ms control period with a huge gain: the sampled loop blows up within 0.4 s. Its
    # table row shows '-' for every metric and summary.json holds null, not the prefix's
    # numbers (which read as a perfect or an absurd result: IAE 0, a peak of 1e12 V).
    import json

    from fjr_mj.scenario import expand, parse_scenario
    from fjr_mj.sweep import TABLE_COLUMNS, format_table, run_one, summary

    scn = parse_scenario(
        {
            "model": {"links": 1, "preset": "paper_sec6"},
            "controllers": [{"type": "pd", "kp": 20000, "kd": 0}],
            "reference": {"type": "step", "target_deg": 90},
            "control_dt_s": 0.05,
            "duration_s": 2,
        },
        source="<test>",
    )
    out = run_one(expand(scn)[0])
    assert out.status == "diverged"
    row = format_table([out]).splitlines()[2].split()
    cells = row[2 : 2 + len(TABLE_COLUMNS)]
    assert cells == ["no" if key == "settled" else "-" for _, key, _ in TABLE_COLUMNS]
    stored = json.loads(json.dumps(summary("div", [out])))["runs"][0]["metrics"]
    assert all(stored[k] is None for k in METRIC_KEYS)
    assert stored["bounded"] is False and stored["settled"] is False

"""The linear view: closed-loop state space by finite differences, and its measurement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_mj.controllers.lqr import linearize_at_rest
from fjr_mj.controllers.registry import build_controller
from fjr_mj.errors import ParameterError
from fjr_mj.linear import closed_loop_statespace, measure_frequency_response
from fjr_mj.params import preset

FREQS = [0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0]  # Hz: the band of paper Fig. 9 and beyond
POLE = -6.0  # the default outer loop: 4 (or 3) repeated poles here


def _plant(damping: float):
    return preset("paper_sec6").with_values({"friction.coulomb": 0.0, "joint.damping": damping})


def _evaluate(sys, f_hz: float) -> complex:
    return complex(np.asarray(sys(2j * math.pi * f_hz)).reshape(-1)[0])


def _designed(f_hz: float, damping: float, stiffness: float = 3.33) -> complex:
    """Theory: 4 repeated poles on y; for D > 0, q/y_d adds the lead (1 + D s/K)."""
    s = 2j * math.pi * f_hz
    return (POLE**4 / (s - POLE) ** 4) * (1 + damping * s / stiffness)


@pytest.mark.parametrize("damping", [0.0, 1.2])
def test_exact_closed_loop_is_the_designed_chain(damping: float) -> None:
    p = _plant(damping)
    ctrl = build_controller("fl", p, 1e-3, {})
    sys = closed_loop_statespace(p, ctrl, [math.radians(45.0)])
    got = np.array([_evaluate(sys, f) for f in FREQS])
    want = np.array([_designed(f, damping) for f in FREQS])
    # Central differences (relative step 1e-6) of smooth maps: A to ~1e-8 relative.
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7)
    if damping > 0:
        # The zero at -K/D (0.44 Hz) that the paper's Fig. 9 shows near 0.45 Hz.
        np.testing.assert_allclose(sys.zeros(), [-3.33 / 1.2], rtol=1e-5)


def test_paper_mode_closed_loop_is_not_the_designed_chain() -> None:
    p = _plant(1.2)
    ctrl = build_controller("fl", p, 1e-3, {"linearization": "paper"})
    sys = closed_loop_statespace(p, ctrl, [math.radians(45.0)])
    poles = np.sort_complex(sys.poles())
    # Measured: -183, -1.98 and -0.92 ± 1.65j (0.30 Hz): far from 4 × -6.
    assert poles.real.min() < -100
    osc = poles[np.abs(poles.imag) > 0.1]
    np.testing.assert_allclose(np.abs(osc) / (2 * math.pi), 0.30, atol=0.02)
    err = abs(_evaluate(sys, 0.3) / _designed(0.3, 0.0) - 1)
    assert err > 0.5


def test_lqr_closed_loop_poles_match_analytic_design() -> None:
    p = _plant(1.2)
    ctrl = build_controller("lqr", p, 1e-3, {})
    q_d = np.array([math.radians(60.0)])
    sys = closed_loop_statespace(p, ctrl, q_d)
    a, b = linearize_at_rest(p, q_d)
    k, _, _ = ctrl.design(q_d)
    want = np.sort_complex(np.linalg.eigvals(a - b @ k))
    np.testing.assert_allclose(np.sort_complex(sys.poles()), want, rtol=1e-5)
    np.testing.assert_allclose(sys.dcgain(), 1.0, rtol=1e-6)


def test_pd_closed_loop_and_two_links() -> None:
    p = preset("paper_sec6", 2).with_values({"friction.coulomb": 0.0})
    ctrl = build_controller("pd", p, 1e-3, {})
    sys = closed_loop_statespace(p, ctrl, np.radians([30.0, 20.0]))
    assert sys.nstates == 8 and sys.ninputs == 2 and sys.noutputs == 2
    assert np.all(sys.poles().real < 0)
    # Gravity-compensated PD has no steady error: unit DC gain per joint, decoupled.
    np.testing.assert_allclose(sys.dcgain(), np.eye(2), atol=1e-6)


def test_integral_controller_is_rejected() -> None:
    p = _plant(1.2)
    ctrl = build_controller(
        "fl", p, 1e-3, {"outer": {"type": "poles", "poles": [-6] * 5, "integral": True}}
    )
    with pytest.raises(ParameterError, match="outer.integral"):
        closed_loop_statespace(p, ctrl, [0.5])


@pytest.mark.parametrize(
    ("damping", "settings", "rtol_model", "min_dev_theory"),
    [
        # D = 0: the loop is exactly linear; what is left is the hold inside the loop, first
        # order in ω·control_dt (measured 1e-5 at 0.1 Hz rising to 3.5e-3 at 2 Hz after the
        # T/2 delay is taken out), and the fit's 1e-7.
        (0.0, {}, 5e-3, None),
        # D > 0, flat output: exact too, but q -> y and q_d -> y_d are nonlinear (sin q):
        # 0.3° per component keeps the second-order terms ~0.5 %.
        (1.2, {}, 1e-2, None),
        # paper mode: matches ITS linearization, not the designed chain (≥ 50 % off).
        (1.2, {"linearization": "paper"}, 1e-2, 0.5),
    ],
)
def test_measured_frequency_response(damping, settings, rtol_model, min_dev_theory) -> None:
    p = _plant(damping)
    ctrl = build_controller("fl", p, 1e-3, settings)
    sp = [math.radians(45.0)]
    fr = measure_frequency_response(
        p, ctrl, setpoint=sp, frequencies_hz=FREQS, amplitude_deg=0.3, control_dt_s=1e-3
    )
    sys = closed_loop_statespace(p, ctrl, sp)
    delay = np.exp(-2j * np.pi * np.asarray(FREQS) * 0.5e-3)  # ZOH at 1 ms: T/2 delay
    model = np.array([_evaluate(sys, f) for f in FREQS]) * delay
    np.testing.assert_allclose(fr.response, model, rtol=rtol_model)
    theory = np.array([_designed(f, 0.0 if settings else damping) for f in FREQS]) * delay
    dev = np.abs(fr.response / theory - 1)
    if min_dev_theory is None:
        np.testing.assert_allclose(fr.response, theory, rtol=rtol_model)
    else:
        assert dev[FREQS.index(0.3)] > min_dev_theory


def test_frequency_grid_is_checked() -> None:
    p = _plant(0.0)
    ctrl = build_controller("fl", p, 1e-3, {})
    with pytest.raises(ParameterError, match="whole multiples of resolution_hz"):
        measure_frequency_response(
            p,
            ctrl,
            setpoint=[0.0],
            frequencies_hz=[0.1, 0.15],
            amplitude_deg=1.0,
            resolution_hz=0.1,
        )


@pytest.mark.parametrize("damping", [1.2, 0.0])
def test_two_link_jet_closed_loop_is_decoupled_chain(damping: float) -> None:
    p = preset("paper_sec6", 2).with_values({"friction.coulomb": 0.0, "joint.damping": damping})
    ctrl = build_controller("fl", p, 1e-3, {})
    sys = closed_loop_statespace(p, ctrl, np.radians([45.0, 30.0]), step=1e-5)
    r = ctrl.order  # 3 for D > 0 (output q), 4 for D = 0
    for f in (0.1, 0.5, 1.0, 2.0):
        s = 2j * math.pi * f
        # Differences of the jet method's own 5-point differences: ~1e-6 absolute
        # (measured 2e-7 at step 1e-5).
        np.testing.assert_allclose(
            np.asarray(sys(s)), np.eye(2) * (-POLE) ** r / (s - POLE) ** r, rtol=0, atol=2e-6
        )


def test_rest_point_under_model_mismatch_is_the_simulated_one() -> None:
    """The plant heavier than the controller's model: the loop rests off the set-point (the
    plain law has no integral action), and the linearisation is taken there. The rest point
    against an 8 s MuJoCo run from the set-point; the DC gain against the rest points of two
    nearby set-points."""
    from fjr_mj.reference import StepReference
    from fjr_mj.simulator import simulate

    nominal = _plant(1.2)
    plant = nominal.scaled({"link.mass": 1.2})
    q_d = math.radians(60.0)
    ctrl = build_controller("fl", nominal, 1e-3, {})
    sys = closed_loop_statespace(plant, ctrl, [q_d])
    x_rest = sys.equilibrium["x"]
    res = simulate(plant, ctrl, StepReference(target_rad=(q_d,)), duration_s=8.0, initial_q=[q_d])
    x_sim = np.array(
        [res.q_link[-1, 0], res.dq_link[-1, 0], res.q_motor[-1, 0], res.dq_motor[-1, 0]]
    )
    # Measured: rest at 66.8° (6.8° steady error); poles at -6 leave e^-48 of the transient
    # after 8 s: the two agree to 1e-11 (bound 1e-8 rad).
    assert abs(math.degrees(x_rest[0] - q_d)) > 3.0
    np.testing.assert_allclose(x_rest, x_sim, rtol=0, atol=1e-8)
    h = 1e-4
    lo, hi = (closed_loop_statespace(plant, ctrl, [q_d + s]).equilibrium["x"][0] for s in (-h, h))
    # Central difference of the rest angle, O(h²) ~ 1e-8, vs the linear model's DC gain.
    np.testing.assert_allclose(sys.dcgain(), (hi - lo) / (2 * h), rtol=1e-6)

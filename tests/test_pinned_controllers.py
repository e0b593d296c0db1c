"""Controller behaviours no other default test pinned (issue 20, item 6), each against a second
derivation: a hand-derived input gain, a Riccati equation solved by scipy on an independently
built linearization, a finite-difference Jacobian of a hand-written plant, the Feeny–Moon
formula, the free law's own increment as the direction of ∂V/∂e_I."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

from fjr_mj.calibration import knob_for
from fjr_mj.controllers.base import BatchMeasurement, BatchReference
from fjr_mj.controllers.integral import IntegralState
from fjr_mj.controllers.lqr import linearize_at_rest
from fjr_mj.controllers.pd import PDSettings
from fjr_mj.controllers.registry import build_controller
from fjr_mj.params import preset

Q_D = math.radians(90.0)


@pytest.fixture(scope="module")
def sec6():
    return preset("paper_sec6", 1)


def _meas(t, q, dq, th, dth):
    col = [np.asarray(x, dtype=float).reshape(-1, 1) for x in (q, dq, th, dth)]
    return BatchMeasurement(t, *col)


def _ref(m, q_d, derivs=None):
    d = np.zeros((m, 4, 1)) if derivs is None else derivs
    return BatchReference(np.full((m, 1), q_d), d)


# -- fl_hinf: the feed-forward is y_d^(4), at the chain input --------------------------------------


@pytest.mark.parametrize("lin, damping", [("paper", None), ("exact", 0.0)])
def test_fl_hinf_feeds_forward_the_fourth_derivative_through_one_over_g(sec6, lin, damping):
    """Paper chain x'''' = α + g V (eq. 42–45), g = K G / (J I) (G = Km/R). The error jet holds
    q_d .. q_d''' only, so a change Δ in q_d'''' alone moves V by exactly Δ / g (v = u + y_d^(4)
    + f_L(e)); a change in q_d''' moves it through the error instead (not by Δ / g). rtol 1e-9:
    V is O(1e2) V, formed by differences of terms of that size (round-off ~1e-13 relative).
    The exact linearization is checked at D = 0, where its flat output is q itself and the same
    g holds (with D > 0 the flat output mixes in q' and θ, and y_d^(4) is another sum)."""
    p = sec6 if damping is None else sec6.with_values({"joint.damping": damping})
    settings = {"q6": 0, "degree": 2, "design_targets_deg": [90], "linearization": lin}
    ctrl = build_controller("fl_hinf", p, 1e-3, settings)
    m = 4
    rng = np.random.default_rng(1)
    q = Q_D + rng.normal(0.0, 0.05, m)
    dq, dth = rng.normal(0.0, 0.3, m), rng.normal(0.0, 0.3, m)
    th = q + 0.2 + rng.normal(0.0, 0.02, m)
    meas = _meas(0.0, q, dq, th, dth)
    base = rng.normal(0.0, 0.5, (m, 4, 1))  # a non-step reference: q', q'', q''', q''''
    g = (
        p.joints[0].stiffness
        * p.motors[0].torque_constant
        / p.motors[0].resistance
        / (p.motors[0].inertia * p.links[0].inertia)
    )
    ctrl.reset_batch(m)
    v0 = ctrl.batch(meas, _ref(m, Q_D, base))[:, 0]
    delta = np.array([3.0, -1.0, 0.5, 10.0])
    d4 = base.copy()
    d4[:, 3, 0] += delta
    ctrl.reset_batch(m)
    v4 = ctrl.batch(meas, _ref(m, Q_D, d4))[:, 0]
    np.testing.assert_allclose(v4 - v0, delta / g, rtol=1e-9, atol=1e-9)
    d3 = base.copy()
    d3[:, 2, 0] += delta
    ctrl.reset_batch(m)
    v3 = ctrl.batch(meas, _ref(m, Q_D, d3))[:, 0]
    assert np.all(np.abs((v3 - v0) - delta / g) > 1e-3 * np.abs(delta / g))


# -- anti-windup: the direction of conditional integration -----------------------------------------


@pytest.mark.parametrize("mode", ["error", "model"])
@pytest.mark.parametrize("law", ["fl_hinf", "nl_hinf"])
def test_conditional_integration_holds_only_what_would_push_a_saturated_voltage_further(
    sec6, law, mode
):
    """Under a nominal voltage limit, e_I is held where the last command saturated and
    integrating would drive it further out, and integrates elsewhere. The direction of
    ∂V/∂e_I · integrand is not taken from the code: it is the sign of the increment the same law
    *without* a voltage limit makes when e_I integrates one step (V1 − V0 at the same state).
    Expected per row: held → V1 = V0 bit for bit; not held → V1 = the free law's V1 bit for bit
    (the limit enters nothing else of these laws in mode ``error``). In mode ``model`` (the
    default; fl_hinf then runs its nominal loop beside the rows) the integrand q − q̂ also sees
    the nominal loop's clipped voltage, but only at O(dt³) against the O(dt) of q' dt: the
    integrated rows match the free law to rtol 1e-6 (the integral's share of V is ~1e-3 of it)."""
    settings = {"integral": mode, "degree": 2, "design_targets_deg": [90]}
    limited_p = sec6.with_values({"motor.voltage_limit": 0.5})
    free = build_controller(law, sec6, 1e-3, settings)
    lim = build_controller(law, limited_p, 1e-3, settings)
    # Rows off the set-point either way, moving either way: the P and D terms set V0's sign,
    # the offset sets the integral's push.
    # (mode model: the integrand is about −q' dt, so the motor angle's offset sets V0's sign.)
    grid = np.array(np.meshgrid([2.0, -2.0, 0.0], [0.02, -0.05], [-0.3, 0.25, 0.8])).reshape(3, -1)
    dq, q, th = grid[0], Q_D + grid[1], Q_D + grid[1] + grid[2]
    m = len(q)
    out = {}
    for name, c in (("free", free), ("lim", lim)):
        c.reset_batch(m)
        v0 = c.batch(_meas(0.0, q, dq, th, dq), _ref(m, Q_D))[:, 0]
        v1 = c.batch(_meas(1e-3, q, dq, th, dq), _ref(m, Q_D))[:, 0]
        out[name] = (v0, v1)
    (f0, f1), (l0, l1) = out["free"], out["lim"]
    np.testing.assert_array_equal(l0, f0)
    assert np.all(np.abs(l0) >= 0.5)  # every row saturated at step 0
    push = np.sign(l0) * np.sign(f1 - f0) > 0
    assert push.any() and (~push).any(), (l0, f1 - f0)  # both cases exercised
    np.testing.assert_array_equal(l1[push], l0[push])
    if mode == "error":
        np.testing.assert_array_equal(l1[~push], f1[~push])
    else:
        np.testing.assert_allclose(l1[~push], f1[~push], rtol=1e-6)
    assert np.all(f1[~push] != l0[~push])


def test_integral_clamp_holds_both_bounds_and_leaves_them_at_once():
    """|e_I| ≤ limit on both sides: a rectangle rule e_I += dt x, clipped. Hand values: limit 0.5,
    dt 0.1, x = −10 → −0.5 after one step (not −1); then x = +2 → −0.3, −0.1 (no stored windup
    beyond the bound); x = +10 → +0.5."""
    st = IntegralState(1, 0.5, np.array([math.inf]))
    st.reset_batch(2)
    st.update(0.0, np.zeros((2, 1)))
    x = np.array([[-10.0], [10.0]])
    np.testing.assert_array_equal(st.update(0.1, x)[:, 0], [-0.5, 0.5])
    np.testing.assert_array_equal(st.update(0.2, x)[:, 0], [-0.5, 0.5])
    back = np.array([[2.0], [-2.0]])
    np.testing.assert_allclose(st.update(0.3, back)[:, 0], [-0.3, 0.3], rtol=0, atol=1e-15)
    np.testing.assert_allclose(st.update(0.4, back)[:, 0], [-0.1, 0.1], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(st.update(0.5, -x)[:, 0], [0.5, -0.5])


# -- lqr with a cubic spring -------------------------------------------------------------------


def _plant_rhs(p, x, v):
    """The single-link FJR with a cubic spring, written out (paper eq. 40 + K3 δ³), Coulomb
    friction left out (the LQR design's ``friction_slope: false``)."""
    q, dq, th, dth = x
    lk, jt, mo = p.links[0], p.joints[0], p.motors[0]
    d = th - q
    spring = jt.stiffness * d + jt.stiffness_cubic * d**3 + jt.damping * (dth - dq)
    mgl = lk.mass * p.world.gravity * lk.com
    bm = mo.viscous + mo.torque_constant * mo.backemf_constant / mo.resistance
    ddq = (spring - mgl * math.sin(q) - lk.viscous * dq) / lk.inertia
    ddth = (mo.torque_constant / mo.resistance * v - bm * dth - spring) / mo.inertia
    return np.array([dq, ddq, dth, ddth])


def test_lqr_with_a_cubic_spring_designs_on_the_true_equilibrium_and_its_jacobian(sec6):
    """K3 = 20 N m/rad³: the equilibrium at q_d has K δ + K3 δ³ = m g lc sin q_d (closed form),
    the holding voltage m g lc sin q_d / G, and the design's A, B are the Jacobian of the plant
    there, checked by central differences of the hand-written plant (h = 1e-6: truncation
    O(h²) ≈ 1e-12 times the third derivative, round-off ~1e-16/h ≈ 1e-10; atol 1e-7 on entries
    of size up to ~40)."""
    p = sec6.with_values({"joint.stiffness_cubic": 20.0})
    ctrl = build_controller("lqr", p, 1e-3, {})
    k_lqr, theta_d, v_hold = ctrl.design(np.array([Q_D]))
    lk, jt = p.links[0], p.joints[0]
    mgl = lk.mass * p.world.gravity * lk.com
    d = theta_d[0] - Q_D
    np.testing.assert_allclose(jt.stiffness * d + jt.stiffness_cubic * d**3, mgl, rtol=1e-12)
    assert d < mgl / jt.stiffness  # the cubic term carries part of the torque
    gain = p.motors[0].torque_constant / p.motors[0].resistance
    np.testing.assert_allclose(v_hold[0], mgl / gain, rtol=1e-12)
    x0 = np.array([Q_D, 0.0, theta_d[0], 0.0])
    np.testing.assert_allclose(_plant_rhs(p, x0, v_hold[0]), 0.0, atol=1e-12)
    a, b = linearize_at_rest(p, np.array([Q_D]))
    h = 1e-6
    jac = np.empty((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        jac[:, j] = (_plant_rhs(p, x0 + e, v_hold[0]) - _plant_rhs(p, x0 - e, v_hold[0])) / (2 * h)
    jb = (_plant_rhs(p, x0, v_hold[0] + h) - _plant_rhs(p, x0, v_hold[0] - h)) / (2 * h)
    np.testing.assert_allclose(a, jac, rtol=0, atol=1e-7)
    np.testing.assert_allclose(b[:, 0], jb, rtol=0, atol=1e-7)
    # and the law at the equilibrium is the holding voltage
    ctrl.reset_batch(1)
    v = ctrl.batch(_meas(0.0, [Q_D], [0.0], theta_d, [0.0]), _ref(1, Q_D))
    np.testing.assert_allclose(v[0, 0], v_hold[0], rtol=1e-12)
    # The gain is LQR's on that A, B (scipy's CARE on the finite-difference Jacobian: the
    # Jacobian's 1e-7 error moves the gain by about as much, relative).
    s = ctrl.settings
    qq, rr = np.diag(s.q), np.diag(s.r)
    pp = sla.solve_continuous_are(jac, jb[:, None], qq, rr)
    np.testing.assert_allclose(k_lqr, np.linalg.solve(rr, jb[None, :] @ pp), rtol=1e-5)


# -- nl_hinf: friction feed-forward and the input gain of its design -------------------------------


def test_nl_hinf_friction_feed_forward_is_feeny_moon_over_g(sec6):
    """With cancel_friction the law adds f2(θ')/G, f2 the Feeny–Moon friction (paper eq. 9)
    written out here: fc (μk + (1 − μk) sech(β θ')) tanh(α θ'), G = Km/R. rtol 1e-12 and atol
    1e-13 V: one sum of O(1) terms."""
    on = build_controller("nl_hinf", sec6, 1e-3, {"degree": 2, "design_targets_deg": [90]})
    off = build_controller(
        "nl_hinf", sec6, 1e-3, {"degree": 2, "design_targets_deg": [90], "cancel_friction": False}
    )
    dth = np.array([0.0, 0.003, -0.02, 0.1, -0.7, 3.0])
    m = len(dth)
    q = np.full(m, Q_D + 0.01)
    meas = _meas(0.0, q, np.zeros(m), q + 0.2, dth)
    on.reset_batch(m)
    off.reset_batch(m)
    diff = on.batch(meas, _ref(m, Q_D))[:, 0] - off.batch(meas, _ref(m, Q_D))[:, 0]
    f = sec6.frictions[0]
    mo = sec6.motors[0]
    f2 = f.coulomb * (f.mu_k + (1 - f.mu_k) / np.cosh(f.beta * dth)) * np.tanh(f.alpha * dth)
    gain = mo.torque_constant / mo.resistance
    np.testing.assert_allclose(diff, f2 / gain, rtol=1e-12, atol=1e-13)
    assert np.abs(diff[1:]).min() > 0


@pytest.mark.parametrize("q_d_deg", [30.0, 90.0, 160.0])
def test_nl_hinf_linear_gain_is_lqr_on_the_plant_linearization_without_disturbances(sec6, q_d_deg):
    """With no uncertain parameters the game has no disturbance: its quadratic value is the LQR
    Riccati solution, so the linear gain is −R⁻¹Bᵀ P with A the plant's linearization at rest
    at q_d (built by :func:`linearize_at_rest`, another code path than the Taylor series), e_I'
    = e1 appended, B = [0, 0, 0, G/Jm, 0]ᵀ by hand (Jm θ'' = G V − ...), Q = diag(q1², q2², 0,
    0, q6²), R = r (h = [q1 e1, q2 q', q6 e_I], the law's cost ∫ |h|² + r u²). rtol 1e-8: two
    Riccati solvers on a well-conditioned 5-state problem (measured agreement ~1e-12)."""
    c = build_controller("nl_hinf", sec6, 1e-3, {"uncertain": [], "degree": 2})
    q_d = math.radians(q_d_deg)
    k = c.design_for(q_d).gain
    a, _ = linearize_at_rest(sec6, np.array([q_d]))
    big_a = np.zeros((5, 5))
    big_a[:4, :4] = a
    big_a[4, 0] = 1.0
    mo = sec6.motors[0]
    big_b = np.zeros((5, 1))
    big_b[3, 0] = mo.torque_constant / mo.resistance / mo.inertia
    s = c.settings
    qq = np.diag([s.q1**2, s.q2**2, 0.0, 0.0, s.q6**2])
    pp = sla.solve_continuous_are(big_a, big_b, qq, np.array([[s.r]]))
    np.testing.assert_allclose(k, -(big_b.T @ pp) / s.r, rtol=1e-8)


# -- pd: the calibration knob scales both gains --------------------------------------------------


@pytest.mark.parametrize("factor", [0.25, 3.0])
def test_pd_calibration_knob_scales_kp_and_kd_together(sec6, factor):
    # "gain scale s: kp becomes s kp and kd becomes s kd": hand values from kp 20, kd 5.
    s = PDSettings(kp=20.0, kd=5.0)
    knob = knob_for("pd", s)
    assert knob is not None and knob.effort_rises
    base = knob.base(s, sec6, 1e-3)
    out = knob.apply(s, base, factor)
    assert (out.kp, out.kd) == (20.0 * factor, 5.0 * factor)
    assert out.gravity_compensation is s.gravity_compensation
    assert knob.value(out) == {"kp": 20.0 * factor, "kd": 5.0 * factor}
    # ...and the built law's voltage at a state off the set-point scales the same way about the
    # holding voltage (V = V_hold + kp (θ_d − θ) − kd θ'): (V_s − ff) = s (V_1 − ff).
    meas = _meas(0.0, [Q_D + 0.1], [0.3], [Q_D + 0.3], [0.3])
    ff = build_controller("pd", sec6, 1e-3, {"kp": 1e-12, "kd": 0.0})
    volts = []
    for st in (s, out):
        c = build_controller("pd", sec6, 1e-3, {"kp": st.kp, "kd": st.kd})
        c.reset_batch(1)
        volts.append(c.batch(meas, _ref(1, Q_D))[0, 0])
    ff.reset_batch(1)
    v_ff = ff.batch(meas, _ref(1, Q_D))[0, 0]
    np.testing.assert_allclose(volts[1] - v_ff, factor * (volts[0] - v_ff), rtol=1e-9)

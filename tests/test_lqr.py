"""The ``lqr`` baseline: its linearization, its gain and its closed loop."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from fjr_mj.controllers.lqr import LQRController, LQRSettings, linearize_at_rest
from fjr_mj.controllers.registry import build_controller
from fjr_mj.errors import ParameterError
from fjr_mj.params import preset
from fjr_mj.reference import StepReference
from fjr_mj.simulator import simulate


def _single_link_by_hand(p, q_d: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 40 linearised at rest at q_d, written out for one link (independent of the code)."""
    lk, jt, mo = p.links[0], p.joints[0], p.motors[0]
    i, mgl, fv = lk.inertia, lk.mass * p.world.gravity * lk.com, lk.viscous
    k, d, j = jt.stiffness, jt.damping, mo.inertia
    bm = mo.viscous + mo.torque_constant * mo.backemf_constant / mo.resistance
    a = np.array(
        [
            [0, 1, 0, 0],
            [-(mgl * math.cos(q_d) + k) / i, -(fv + d) / i, k / i, d / i],
            [0, 0, 0, 1],
            [k / j, d / j, -k / j, -(bm + d) / j],
        ]
    )
    b = np.array([[0], [0], [0], [mo.torque_constant / mo.resistance / j]])
    return a, b


@pytest.mark.parametrize("q_deg", [0.0, 90.0, 150.0, 180.0])
def test_linearization_and_gain_match_control_lqr(q_deg: float) -> None:
    p = preset("paper_sec6")
    q_d = math.radians(q_deg)
    a, b = linearize_at_rest(p, np.array([q_d]))
    a_ref, b_ref = _single_link_by_hand(p, q_d)
    np.testing.assert_allclose(a, a_ref, rtol=1e-13, atol=1e-13)  # same arithmetic, re-ordered
    np.testing.assert_allclose(b, b_ref, rtol=1e-14)
    s = LQRSettings(q=(100.0, 1.0, 1.0, 1.0), r=0.1)
    ctrl = LQRController(p, s, 1e-3)
    k, _, v_hold = ctrl.design(np.array([q_d]))
    k_ref, _, _ = control.lqr(a_ref, b_ref, np.diag([100.0, 1.0, 1.0, 1.0]), np.array([[0.1]]))
    # Two Riccati solvers (scipy's and python-control's/slycot's): agree to ~1e-9 relative.
    np.testing.assert_allclose(k, k_ref, rtol=1e-7, atol=1e-9)
    assert np.all(np.linalg.eigvals(a - b @ k).real < 0)
    np.testing.assert_allclose(
        v_hold, p.links[0].mass * 9.8 * 0.275 * math.sin(q_d) / (3.3 / 9), rtol=1e-12, atol=1e-12
    )


def test_multilink_linearization_matches_mujoco_finite_differences() -> None:
    """3 links at a bent rest point: analytic A, B vs central differences of mj_forward."""
    from fjr_mj.linear import PlantODE
    from fjr_mj.simulator import static_equilibrium

    p = preset("paper_sec6", 3).with_values({"friction.coulomb": 0.0})
    q_d = np.radians([60.0, -30.0, 45.0])
    a, b = linearize_at_rest(p, q_d)
    f = PlantODE(p)
    x0 = np.concatenate([q_d, np.zeros(3), static_equilibrium(p, q_d), np.zeros(3)])
    from fjr_mj.controllers.chain import gravity_torque

    v0 = gravity_torque(p, q_d) / (3.3 / 9.0)
    h = 1e-6
    a_fd = np.column_stack([(f(x0 + h * e, v0) - f(x0 - h * e, v0)) / (2 * h) for e in np.eye(12)])
    b_fd = np.column_stack([(f(x0, v0 + h * e) - f(x0, v0 - h * e)) / (2 * h) for e in np.eye(3)])
    # Central differences at h = 1e-6 of accelerations ~10²: round-off ~1e-8; the rotors'
    # 1e-9 kg (model.ROTOR_MASS) enter g(q) at ~1e-8 relative.
    np.testing.assert_allclose(a, a_fd, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(b, b_fd, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("n", [1, 2])
def test_closed_loop_settles_a_step(n: int) -> None:
    p = preset("paper_sec6", n)  # friction on: the plant is not the design model
    target = tuple(np.radians([90.0, -30.0][:n]))
    ctrl = build_controller("lqr", p, 1e-3, {})
    res = simulate(p, ctrl, StepReference(target_rad=target), duration_s=8.0)
    assert res.status.value == "completed"
    # Linear-design settling from poles ≥ 1.3 rad/s: within 0.1° after 8 s (measured 5e-4°).
    np.testing.assert_allclose(res.q_link[-1], target, atol=math.radians(0.1))


def test_redesigns_when_the_target_changes() -> None:
    p = preset("paper_sec6")
    ctrl = LQRController(p, LQRSettings(), 1e-3)
    k1 = ctrl.design(np.array([0.5]))[0]
    k2 = ctrl.design(np.array([2.5]))[0]
    assert not np.allclose(k1, k2)
    assert ctrl.design(np.array([0.5]))[0] is k1  # cached


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        ({"q": [1, 2, 3]}, "lqr.q: expected 1, 4 or 4 weights"),
        ({"r": 0}, "lqr.r: expected positive weights"),
        ({"q": [-1, 1, 1, 1]}, "lqr.q: expected weights >= 0"),
    ],
)
def test_settings_validation(settings, match) -> None:
    with pytest.raises(ParameterError, match=match):
        build_controller("lqr", preset("paper_sec6"), 1e-3, settings)


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        *[
            ({key: bad}, rf"lqr.{key}: expected a finite number or a non-empty list of them, got")
            for key in ("q", "r")
            for bad in (True, "1", math.nan, math.inf, [])
        ],
        ({"q": [1, 1, True, 1]}, r"lqr.q\[2\]: expected a finite number, got True"),
        ({"q": [1, 1, "1", 1]}, r"lqr.q\[2\]: expected a finite number, got '1'"),
        ({"q": [1, math.nan, 1, 1]}, r"lqr.q\[1\]: expected a finite number, got nan"),
        ({"r": [math.inf]}, r"lqr.r\[0\]: expected a finite number, got inf"),
        ({"r": -0.1}, r"lqr.r: expected positive weights, got \[-0.1\]"),
    ],
)
def test_bad_numbers_name_the_setting(settings, match) -> None:
    with pytest.raises(ParameterError, match=match):
        LQRSettings(**settings)


def test_friction_slope_matches_mujoco_finite_differences() -> None:
    """``friction_slope``: the θ' column of A against central differences of the MuJoCo plant
    with the Feeny–Moon friction on (its slope at rest is fc α for any μk, β)."""
    from fjr_mj.linear import PlantODE
    from fjr_mj.simulator import static_equilibrium

    p = preset("paper_sec6").with_values(
        {"friction.coulomb": 0.1, "friction.alpha": 50.0, "friction.mu_k": 0.6}
    )
    q_d = np.array([math.radians(70.0)])
    a_off, _ = linearize_at_rest(p, q_d)
    a_on, _ = linearize_at_rest(p, q_d, friction_slope=True)
    f = PlantODE(p)
    x0 = np.concatenate([q_d, [0.0], static_equilibrium(p, q_d), [0.0]])
    v0 = p.links[0].mass * 9.8 * p.links[0].com * math.sin(q_d[0]) / (3.3 / 9.0)
    # h = 1e-7 ≪ 1/α = 0.02 rad/s (the tanh's knee): truncation ~(α h)² ~ 1e-11 relative,
    # round-off ~1e-16 · 10 / h ~ 1e-8: bound 1e-6.
    h = 1e-7
    e = np.eye(4)[3]
    col = (f(x0 + h * e, v0) - f(x0 - h * e, v0)) / (2 * h)
    np.testing.assert_allclose(a_on[:, 3], col, rtol=1e-6, atol=1e-6)
    # Without the slope only the (θ', θ') entry changes, by fc α / J.
    diff = a_off - a_on
    np.testing.assert_allclose(diff[3, 3], 0.1 * 50.0 / p.motors[0].inertia, rtol=1e-12)
    diff[3, 3] = 0.0
    np.testing.assert_array_equal(diff, 0.0)

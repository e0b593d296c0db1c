"""The PD + gravity-compensation baseline in closed loop on the MuJoCo plant.

Analytic equilibrium (controllers/pd.py): at rest the link torque balance is K (θ - q) = g(q)
and the motor's is K (θ - q) = (Km/R) V with V = kp (θ_d - θ) + (R/Km) g(q_d). With
θ_d = q_d + g(q_d)/K this is solved by q = q_d, θ = θ_d, V = (R/Km) g(q_d).
"""

from __future__ import annotations

import math

import numpy as np
from conftest import StepReference

from fjr_mj.controllers.chain import gravity_torque, spring_deflection_for_torque
from fjr_mj.controllers.pd import PDController, PDSettings
from fjr_mj.params import RobotParams, preset
from fjr_mj.simulator import RunStatus, simulate


def _equilibrium(p: RobotParams, q_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    g = gravity_torque(p, q_d)
    theta = q_d + spring_deflection_for_torque(p, g)
    volts = g * np.array([m.resistance / m.torque_constant for m in p.motors])
    return theta, volts


def test_single_link_settles_on_a_90_degree_step(paper_table_frictionless: RobotParams) -> None:
    p = paper_table_frictionless
    q_d = np.array([math.pi / 2])
    res = simulate(p, PDController(p, PDSettings(), 0.001), StepReference(q_d), duration_s=20.0)
    assert res.status is RunStatus.COMPLETED
    theta_d, v_d = _equilibrium(p, q_d)
    # theta_d = π/2 + m g lc / K (sin 90° = 1).
    np.testing.assert_allclose(theta_d, math.pi / 2 + 0.12 * 9.8 * 0.53 / 3.33, rtol=1e-14)
    # The slowest closed-loop mode decays as ~e^{-1.0 t} (measured: 2e-5 rad left at 10 s,
    # 9e-10 rad at 20 s), so after 20 s 1e-7 rad / 1e-6 V bound the remaining transient.
    np.testing.assert_allclose(res.q_link[-1], q_d, rtol=0, atol=1e-7)
    np.testing.assert_allclose(res.q_motor[-1], theta_d, rtol=0, atol=1e-7)
    np.testing.assert_allclose(res.voltage[-1], v_d, rtol=0, atol=1e-6)
    np.testing.assert_allclose(res.dq_link[-1], 0.0, rtol=0, atol=1e-7)
    # It got there by t = 7 s (within 1e-3 rad ever after).
    late = res.t >= 7.0
    assert np.max(np.abs(res.q_link[late, 0] - q_d[0])) < 1e-3


def test_single_link_with_friction_stays_in_the_stiction_band(paper_table: RobotParams) -> None:
    p = paper_table
    q_d = np.array([math.pi / 2])
    res = simulate(p, PDController(p, PDSettings(), 0.001), StepReference(q_d), duration_s=10.0)
    assert res.status is RunStatus.COMPLETED
    # At rest the motor holds friction |f2| ≤ fc with its P term: |θ_d - θ| ≤ fc / (kp Km/R)
    # = 0.1 / (20 · 3.3/9) ≈ 0.0136 rad, and the link error is no larger (the spring carries
    # the same g(q) either way). A margin of 1.0: the bound is strict.
    bound = 0.1 / (20.0 * 3.3 / 9.0)
    assert abs(res.q_link[-1, 0] - q_d[0]) < bound
    theta_d, _ = _equilibrium(p, q_d)
    assert abs(res.q_motor[-1, 0] - theta_d[0]) < bound


def test_two_links_hold_an_equilibrium() -> None:
    p = preset("paper_sec6", 2).with_values({"friction.coulomb": 0.0})
    q_d = np.array([math.pi / 2, -math.pi / 4])
    ctl = PDController(p, PDSettings(), 0.001)
    # Started at rest on the equilibrium: nothing moves but round-off.
    res = simulate(p, ctl, StepReference(q_d), duration_s=2.0, initial_q=q_d)
    theta_d, v_d = _equilibrium(p, q_d)
    np.testing.assert_allclose(res.q_motor[0], theta_d, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(res.q_link, np.broadcast_to(q_d, res.q_link.shape), atol=1e-10)
    np.testing.assert_allclose(res.voltage, np.broadcast_to(v_d, res.voltage.shape), atol=1e-8)


def test_two_links_converge_to_the_analytic_equilibrium() -> None:
    p = preset("paper_sec6", 2).with_values({"friction.coulomb": 0.0})
    q_d = np.array([math.pi / 2, -math.pi / 4])
    res = simulate(p, PDController(p, PDSettings(), 0.001), StepReference(q_d), duration_s=20.0)
    assert res.status is RunStatus.COMPLETED
    theta_d, v_d = _equilibrium(p, q_d)
    # Measured: q within 3e-9 rad after 20 s; 1e-6 bounds the remaining exponential transient.
    np.testing.assert_allclose(res.q_link[-1], q_d, rtol=0, atol=1e-6)
    np.testing.assert_allclose(res.q_motor[-1], theta_d, rtol=0, atol=1e-6)
    np.testing.assert_allclose(res.voltage[-1], v_d, rtol=0, atol=1e-5)

"""The ``pid`` baseline (issue 17): its law against the closed-form loop poles of the
linearised single-link FJR, its tuning rule in the rigid limit, the integral bound sized by the
drive, and the offsets it removes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_mj.controllers.base import BatchMeasurement, BatchReference
from fjr_mj.controllers.integral import steady_integral
from fjr_mj.controllers.pid import PIDController
from fjr_mj.controllers.registry import CONTROLLERS, build_controller
from fjr_mj.errors import ParameterError
from fjr_mj.params import preset
from fjr_mj.reference import StepReference
from fjr_mj.simulator import BatchSimulator, Load, RunStatus


def _closed_form_poles(p, q_d: float, kp: float, ki: float, kd: float) -> np.ndarray:
    """Roots of s Δ(s) + G (D s + K)(kd s² + kp s + ki) = 0, written from the parameters:
    Δ = (I s² + (fv + D) s + K + mgl cos q_d)(J s² + (Bm + D) s + K) − (D s + K)², the open
    loop's denominator, and G (D s + K) / Δ the transfer function from V to q."""
    lk, jt, mo = p.links[0], p.joints[0], p.motors[0]
    i, j, k, d = lk.inertia, mo.inertia, jt.stiffness, jt.damping
    bm = mo.viscous + mo.torque_constant * mo.backemf_constant / mo.resistance
    g = mo.torque_constant / mo.resistance
    gq = lk.mass * p.world.gravity * lk.com * math.cos(q_d)
    delta = np.polysub(
        np.polymul([i, lk.viscous + d, k + gq], [j, bm + d, k]), np.polymul([d, k], [d, k])
    )
    char = np.polyadd(np.polymul(delta, [1.0, 0.0]), g * np.polymul([d, k], [kd, kp, ki]))
    return np.sort_complex(np.roots(char))


def _applied_gains(ctrl: PIDController, q_d: float) -> tuple[float, float, float, float]:
    """(kp, kd, k_θ, k_θ') differenced from the controller's voltage at rest (e_I = 0 at the
    first call; the law is affine, so differences are exact to round-off)."""
    th = float(ctrl.design(np.array([q_d])).v_hold[0])  # only to build x0 near the rest point
    x0 = np.array([q_d, 0.0, q_d + th * 0.0, 0.0])
    h = 1e-6
    pts = np.concatenate((x0[None], x0 + h * np.eye(4), x0 - h * np.eye(4)))
    ctrl.reset_batch(9)
    ref = BatchReference(np.full((9, 1), q_d), np.zeros((9, 0, 1)))
    v = ctrl.batch(BatchMeasurement(0.0, *(pts[:, i : i + 1] for i in range(4))), ref)[:, 0]
    g = (v[1:5] - v[5:9]) / (2 * h)
    return -g[0], -g[1], -g[2], -g[3]


@pytest.mark.parametrize("name", ["paper_sec6", "paper_table"])
@pytest.mark.parametrize("q_deg", [0.0, 90.0, 180.0])
def test_law_has_the_closed_form_poles(name: str, q_deg: float) -> None:
    """The law as applied (differenced) feeds back q and q' only, with the design's gains, and
    its loop linearised at rest (A, B of lqr.linearize_at_rest + the law) has the roots of
    the closed-form characteristic polynomial."""
    p = preset(name)
    q_d = math.radians(q_deg)
    ctrl = PIDController(p, {"reference_filter": False}, 1e-3)
    d = ctrl.design(np.array([q_d]))
    kp, kd, k_th, k_dth = _applied_gains(ctrl, q_d)
    # Differences of an affine law of gains ~30 at V ~ 1e1: round-off 1e-15 · 10 / 1e-6.
    np.testing.assert_allclose([kp, kd], [d.kp[0], d.kd[0]], rtol=1e-7)
    assert abs(k_th) < 1e-6 and abs(k_dth) < 1e-6
    want = _closed_form_poles(p, q_d, d.kp[0], d.ki[0], d.kd[0])
    got = np.sort_complex(np.linalg.eigvals(ctrl.closed_loop(np.array([q_d]))))
    # Polynomial roots vs eigenvalues of a 5 x 5 matrix: ~1e-12 relative for simple roots.
    np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-9)
    assert np.all(got.real < 0)


def test_rule_places_the_rigid_models_triple_pole() -> None:
    """The rule's design model is the rigid joint: with the spring 10⁴ stiffer (K → ∞, the
    link locked to the rotor) the loop's three slow poles tend to −ω. The flexible poles
    depart from it by O(ω²/ω_j²) (here ω_j grows 100×); a triple root splits as the cube
    root of the perturbation, so the tolerance is 5 %."""
    p = preset("paper_sec6").scaled({"joint.stiffness": 1e4})
    q_d = math.radians(60.0)
    ctrl = PIDController(p, {"reference_filter": False, "bandwidth_fraction": 0.002}, 1e-3)
    d = ctrl.design(np.array([q_d]))
    w = float(d.omega[0])
    ev = np.linalg.eigvals(ctrl.closed_loop(np.array([q_d])))
    slow = np.sort(ev[np.argsort(np.abs(ev))[:3]])
    np.testing.assert_allclose(slow, -w, rtol=0.05)
    # ... and ω is the stated fraction of the joint resonance sqrt(K (1/I + 1/J)).
    lk, jt, mo = p.links[0], p.joints[0], p.motors[0]
    np.testing.assert_allclose(
        w, 0.002 * math.sqrt(jt.stiffness * (1 / lk.inertia + 1 / mo.inertia)), rtol=1e-12
    )


def test_integral_bound_balances_the_largest_holdable_load() -> None:
    """At rest under a link torque τ, G V = g − τ and V = V_hold + ki e_I, so e_I* = −τ/(G ki):
    the same as the rest point of the linearised loop (steady_integral on closed_loop); the
    bound is e_I* at |τ| = G (V_cap + |V_hold|) with V_cap the 24 V limit."""
    p = preset("paper_sec6").with_values({"motor.voltage_limit": 24.0})
    ctrl = PIDController(p, {}, 1e-3)
    q_d = math.radians(120.0)
    d = ctrl.design(np.array([q_d]))
    a_z = ctrl.closed_loop(np.array([q_d]))
    e_load = np.zeros((5, 1))
    e_load[1, 0] = 1.0 / p.links[0].inertia
    s = steady_integral(a_z, e_load, slice(4, 5))
    g = p.motors[0].gain
    # e_I' = −(q − q_d) in closed_loop: the sign of e_I is the law's (e = q_d − q).
    np.testing.assert_allclose(s[0, 0], -1.0 / (g * d.ki[0]), rtol=1e-9)
    np.testing.assert_allclose(d.limit[0], (24.0 + abs(d.v_hold[0])) / d.ki[0], rtol=1e-12)


def test_removes_mismatch_and_load_without_overshoot_kick() -> None:
    """One batch of short runs: link.mass ×1.5 on a 90° step (no integral: the P law rests
    short), a 0.6 N m load at 180° on the 24 V drive from rest on target; and the
    two-degree-of-freedom form's step has no overshoot on the nominal plant (< 0.5°: the rigid
    model's (s + ω)³ has none) while the one-degree-of-freedom form, its PID zeros
    uncancelled, overshoots by more than 10°."""
    sec6 = preset("paper_sec6")
    drive = sec6.with_values({"motor.voltage_limit": 24.0})
    up = math.radians(180.0)
    heavy = sec6.scaled({"link.mass": 1.5})
    laws = [
        build_controller("pid", sec6, 1e-3, {}),
        build_controller("pid", drive, 1e-3, {}),
        build_controller("pid", sec6, 1e-3, {"reference_filter": False}),
    ]
    step, hold = StepReference((math.radians(90.0),)), StepReference((up,))
    load = (Load(link=1, torque_Nm=0.6),)
    res = BatchSimulator([heavy, sec6, drive, sec6]).run(
        [laws[0], laws[0], laws[1], laws[2]],
        [step, step, hold, step],
        duration_s=10.0,
        initial_q=[None, None, [up], None],
        disturbances=[(), (), load, ()],
    )
    assert all(r.status is RunStatus.COMPLETED for r in res)
    err = [np.degrees(np.abs(r.q_link[-1000:, 0] - r.q_ref[-1000:, 0])).max() for r in res]
    assert err[0] < 0.5, err
    assert err[2] < 0.5, err
    over = [np.degrees(r.q_link[:, 0].max() - math.radians(90.0)) for r in res]
    assert over[1] < 0.5 and over[3] > 10.0, over


def test_n_links_per_joint() -> None:
    """2 links: the rule per joint from M_ii(q_d) (a 2-link run stays stable and converges)."""
    p = preset("paper_sec6", 2)
    ref = StepReference((math.radians(60.0), math.radians(30.0)))
    ctrl = build_controller("pid", p, 1e-3, {})
    (r,) = BatchSimulator([p]).run([ctrl], [ref], duration_s=6.0)
    assert r.status is RunStatus.COMPLETED
    assert np.degrees(np.abs(r.q_link[-1] - r.q_ref[-1])).max() < 2.0
    info = ctrl.info()["at_last_target"]
    assert all(z[0] < 0 for z in info["closed_loop_poles"])


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        ({"kp": 10.0}, "pid: give all of kp, ki, kd or none"),
        ({"kp": 10.0, "ki": -1.0, "kd": 1.0}, "pid.ki"),
        ({"bandwidth_fraction": 0.0}, "pid.bandwidth_fraction"),
        ({"reference_filter": "yes"}, "pid.reference_filter: expected true or false"),
        ({"integral_limit": 0}, "pid.integral_limit: expected a positive number"),
    ],
)
def test_settings_validation(settings, match) -> None:
    with pytest.raises(ParameterError, match=match):
        build_controller("pid", preset("paper_sec6"), 1e-3, settings)


def test_listed() -> None:
    assert "pid" in CONTROLLERS and "rigid-joint triple pole" in CONTROLLERS["pid"].doc


def test_effort_knob_is_the_rule_bandwidth() -> None:
    """calibration's knob for ``pid``: the bandwidth fraction; doubling it doubles ω, so ki
    (∝ ω³) grows 8× exactly; explicit gains scale together."""
    import json

    from fjr_mj.calibration import knob_for
    from fjr_mj.controllers.pid import PIDSettings

    p = preset("paper_sec6")
    s = PIDSettings()
    knob = knob_for("pid", s)
    assert knob is not None and knob.effort_rises and knob.name == "bandwidth_fraction"
    s2 = knob.apply(s, knob.base(s, p, 1e-3), 2.0)
    q = np.array([1.0])
    d1, d2 = PIDController(p, s, 1e-3).design(q), PIDController(p, s2, 1e-3).design(q)
    np.testing.assert_allclose(d2.ki, 8.0 * d1.ki, rtol=1e-12)
    ex = PIDSettings(kp=10.0, ki=2.0, kd=3.0)
    k2 = knob_for("pid", ex)
    assert k2 is not None
    s3 = k2.apply(ex, k2.base(ex, p, 1e-3), 0.5)
    assert (s3.kp, s3.ki, s3.kd) == (5.0, 1.0, 1.5)
    ctrl = PIDController(p, s, 1e-3)
    ctrl.design(q)
    json.dumps(ctrl.info())

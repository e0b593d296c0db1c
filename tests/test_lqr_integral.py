"""``lqr`` with the integral (issue 17): its gains against the Riccati theory, the e_I that
balances a constant load, and the steady errors it removes in short simulations."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

from fjr_mj.controllers.base import BatchMeasurement, BatchReference
from fjr_mj.controllers.integral import LinearLoop, drive_integral_limit, steady_integral
from fjr_mj.controllers.lqr import LQRController, augmented_plant
from fjr_mj.controllers.registry import build_controller
from fjr_mj.errors import ParameterError
from fjr_mj.params import preset
from fjr_mj.reference import StepReference
from fjr_mj.simulator import BatchSimulator, Load, RunStatus, static_equilibrium


def _hamiltonian_stable_eigs(a, b, q, r) -> np.ndarray:
    """The closed-loop eigenvalues of the LQR (A, B, Q, R) from theory: the stable half of the
    Hamiltonian [[A, −B R⁻¹ Bᵀ], [−Q, −Aᵀ]] (no Riccati solver involved)."""
    h = np.block([[a, -b @ np.linalg.solve(r, b.T)], [-q, -a.T]])
    ev = np.linalg.eigvals(h)
    return np.sort_complex(ev[ev.real < 0])


@pytest.mark.parametrize(("n", "q_deg"), [(1, 0.0), (1, 180.0), (2, 60.0)])
def test_augmented_design_has_the_hamiltonians_poles(n: int, q_deg: float) -> None:
    """eig(A_a − B_a [K_x, K_I]) equals the stable eigenvalues of the augmented Hamiltonian,
    and the law the controller applies (its voltage, differenced in the state) is
    V_hold − K_x x − K_I e_I with those gains."""
    p = preset("paper_sec6", n)
    ctrl = LQRController(p, {"integral": "error", "q_integral": 50.0}, 1e-3)
    q_d = np.full(n, math.radians(q_deg))
    d = ctrl.full_design(q_d)
    a_a, b_a = augmented_plant(d.a, d.b)
    q_a = sla.block_diag(ctrl.Q, ctrl.Q_int)
    k_a = np.hstack((d.k_dev, d.k_int))
    got = np.sort_complex(np.linalg.eigvals(a_a - b_a @ k_a))
    want = _hamiltonian_stable_eigs(a_a, b_a, q_a, ctrl.R)
    # Two eigen-solvers on 5n-state matrices of norm ~1e2: agreement ~1e-10 relative.
    np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-8)
    # The applied law at the first call (e_I = 0) is affine in x: differences give K_x exactly
    # (to round-off of V ~ 1e2: 1e-13 / 1e-6 step).
    theta_d = d.theta_d
    x0 = np.concatenate((q_d, np.zeros(n), theta_d, np.zeros(n)))
    ref = BatchReference(np.tile(q_d, (8 * n + 1, 1)), np.zeros((8 * n + 1, 0, n)))
    h = 1e-6
    pts = np.concatenate((x0[None], x0 + h * np.eye(4 * n), x0 - h * np.eye(4 * n)))
    ctrl.reset_batch(pts.shape[0])
    v = ctrl.batch(BatchMeasurement(0.0, *(pts[:, i * n : (i + 1) * n] for i in range(4))), ref)
    np.testing.assert_allclose(v[0], d.v_hold, atol=1e-12)
    k_fd = -((v[1 : 1 + 4 * n] - v[1 + 4 * n :]) / (2 * h)).T
    np.testing.assert_allclose(k_fd, d.k_dev, rtol=1e-6, atol=1e-6)
    # One step later with q − q_d = 0.01 rad on every joint: e_I = dt 0.01 (rectangle rule).
    ctrl.reset_batch(1)
    m0 = BatchMeasurement(0.0, *(x0[None, i * n : (i + 1) * n] for i in range(4)))
    one = BatchReference(q_d[None], np.zeros((1, 0, n)))
    ctrl.batch(m0, one)
    x1 = x0.copy()
    x1[:n] += 0.01
    v1 = ctrl.batch(BatchMeasurement(0.1, *(x1[None, i * n : (i + 1) * n] for i in range(4))), one)
    e_i = np.full(n, 0.1 * 0.01)
    want_v = d.v_hold - d.k_dev @ (x1 - x0) - d.k_int @ e_i
    np.testing.assert_allclose(v1[0], want_v, rtol=1e-12, atol=1e-12)


def test_load_balancing_integral_by_hand() -> None:
    """One link: at rest on target under a link torque τ the spring carries g − τ, so
    θ − θ_d = −τ/K and G ΔV = −τ; the law's ΔV = −K_θ (θ − θ_d) − K_I e_I gives
    e_I* = τ (1/G + K_θ/K) / K_I, which :func:`steady_integral` must reproduce; the bound is
    that at the largest holdable τ = G (V_cap + |V_hold|)."""
    p = preset("paper_sec6").with_values({"motor.voltage_limit": 24.0})
    ctrl = LQRController(p, {"integral": "model"}, 1e-3)
    q_d = np.array([math.radians(150.0)])
    d = ctrl.full_design(q_d)
    g, k = p.motors[0].gain, p.joints[0].stiffness
    k_theta, k_i = d.k_dev[0, 2], d.k_int[0, 0]
    s_hand = (1.0 / g + k_theta / k) / k_i
    # A 5 x 5 solve against two divisions: ~1e-12 relative.
    np.testing.assert_allclose(d.load_integral[0, 0], s_hand, rtol=1e-9)
    tau_max = g * (24.0 + abs(d.v_hold[0]))
    np.testing.assert_allclose(d.limit, [abs(s_hand) * tau_max], rtol=1e-9)
    assert drive_integral_limit(d.load_integral, [g], [24.0], d.v_hold) == pytest.approx(d.limit)


def test_steady_integral_is_the_rest_point() -> None:
    """z* = −A⁻¹ B w is the rest point: A z* + B w = 0 (residual at round-off)."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(5, 5)) - 6.0 * np.eye(5)
    b = rng.normal(size=(5, 2))
    s = steady_integral(a, b, slice(3, 5))
    z = -np.linalg.solve(a, b @ np.array([1.0, -2.0]))
    np.testing.assert_allclose(s @ np.array([1.0, -2.0]), z[3:5], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a @ z + b @ np.array([1.0, -2.0]), 0.0, atol=1e-12)


def test_linear_loop_is_the_exact_zero_order_hold() -> None:
    """LinearLoop over 10 intervals with held inputs against a fine RK4 of x' = A(x − x_eq) + B u
    (RK4 at h/200 on a norm-10 system: error ~1e-12)."""
    rng = np.random.default_rng(0)
    a = rng.normal(size=(4, 4)) - 2 * np.eye(4)
    b = rng.normal(size=(4, 1))
    x_eq = rng.normal(size=4)
    loop = LinearLoop()
    loop.reset_batch(1)
    loop.set_model([(slice(None), "k", a, b, x_eq)])
    x = rng.normal(size=(1, 4))
    loop.advance(0.0, x)
    ref = x[0].copy()
    for k in range(1, 11):
        u = np.array([[math.sin(k)]])
        loop.hold(u)
        got = loop.advance(0.01 * k, x)[0]
        f = lambda y, u=u: a @ (y - x_eq) + b @ u[0]  # noqa: E731
        hh = 0.01 / 200
        for _ in range(200):
            k1 = f(ref)
            k2 = f(ref + hh / 2 * k1)
            k3 = f(ref + hh / 2 * k2)
            k4 = f(ref + hh * k3)
            ref = ref + hh / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-11)


def test_integral_removes_mismatch() -> None:
    """link.mass ×1.5 on a 90° step: the plain LQR rests > 5° short (issue 17: 13°), the
    model-referenced integral removes it (< 0.2° over the last second of 8 s; measured
    0.015°; at 5 s it is still 0.9°, the integral pole being slow at these weights)."""
    sec6 = preset("paper_sec6")
    heavy = sec6.scaled({"link.mass": 1.5})
    laws = [
        build_controller("lqr", sec6, 1e-3, {}),
        build_controller("lqr", sec6, 1e-3, {"integral": "model"}),
    ]
    step = StepReference((math.radians(90.0),))
    res = BatchSimulator([heavy, heavy]).run(laws, [step, step], duration_s=8.0)
    err = [np.degrees(np.abs(r.q_link[-1000:, 0] - r.q_ref[-1000:, 0])).max() for r in res]
    assert err[0] > 5.0 and err[1] < 0.2, err


@pytest.mark.slow
def test_integral_removes_mismatch_and_a_holdable_load() -> None:
    """Short runs, one batch: link.mass ×1.5 on a 90° step (the plain LQR rests 13° short,
    issue 17), and a constant 0.6 N m link torque at 180° on the 24 V drive, started at rest
    on the target. The model-referenced integral (default bound ``auto``) removes both; with
    the bound at half the balancing e_I* the load leaves the static offset of the law with
    e_I pinned: x* = −(A − B K_x)⁻¹ (E τ − B K_I e_lim) (to 5 %: the linearization's
    cos δ ≈ 1 − δ²/2 over a few degrees, ~0.3 %, and the sampled law)."""
    sec6 = preset("paper_sec6")
    drive = sec6.with_values({"motor.voltage_limit": 24.0})
    up = math.radians(180.0)
    tau = 0.6
    probe = LQRController(drive, {"integral": "model"}, 1e-3)
    d = probe.full_design(np.array([up]))
    e_star = float(d.load_integral[0, 0] * tau)
    assert abs(e_star) < d.limit[0]  # the drive holds it: the auto bound lets e_I get there
    half = abs(e_star) / 2
    plain = build_controller("lqr", sec6, 1e-3, {})
    integ = build_controller("lqr", sec6, 1e-3, {"integral": "model"})
    loaded = build_controller("lqr", drive, 1e-3, {"integral": "model"})
    pinned = build_controller("lqr", drive, 1e-3, {"integral": "model", "integral_limit": half})
    heavy = sec6.scaled({"link.mass": 1.5})
    step, hold = StepReference((math.radians(90.0),)), StepReference((up,))
    load = (Load(link=1, torque_Nm=tau),)
    res = BatchSimulator([heavy, heavy, drive, drive]).run(
        [plain, integ, loaded, pinned],
        [step, step, hold, hold],
        duration_s=8.0,
        initial_q=[None, None, [up], [up]],
        disturbances=[(), (), load, load],
    )
    assert all(r.status is RunStatus.COMPLETED for r in res)
    err = [np.degrees(np.abs(r.q_link[-1000:, 0] - r.q_ref[-1000:, 0])).max() for r in res]
    assert err[0] > 5.0, err  # the plain LQR's offset
    assert err[1] < 0.2, err  # removed (measured 0.004°)
    assert err[2] < 0.25, err  # the load removed (measured 0.11° over 7–8 s, still falling)
    a_cl = d.a - d.b @ d.k_dev
    e_load = np.array([0.0, tau / drive.links[0].inertia, 0.0, 0.0])
    x_star = -np.linalg.solve(
        a_cl, e_load - d.b[:, 0] * (d.k_int[0, 0] * math.copysign(half, e_star))
    )
    offset = res[3].q_link[-1, 0] - up
    np.testing.assert_allclose(offset, x_star[0], rtol=0.05)
    assert abs(math.degrees(offset)) > 0.5  # a real offset, not round-off
    assert np.isclose(static_equilibrium(drive, np.array([up]))[0], up)


def test_n_link_model_integral_removes_mismatch() -> None:
    """2 links, link.mass ×1.2, step to (60°, 30°): the linear design as nominal loop
    (LinearLoop) and the integral bring both joints within 1° at 8 s (measured 0.39°, still
    falling); the plain LQR rests > 5° off (measured 11°)."""
    p = preset("paper_sec6", 2)
    plant = p.scaled({"link.mass": 1.2})
    ref = StepReference((math.radians(60.0), math.radians(30.0)))
    laws = [
        build_controller("lqr", p, 1e-3, {}),
        build_controller("lqr", p, 1e-3, {"integral": "model"}),
    ]
    res = BatchSimulator([plant, plant]).run(laws, [ref, ref], duration_s=8.0)
    err = [np.degrees(np.abs(r.q_link[-1] - r.q_ref[-1])).max() for r in res]
    assert err[0] > 5.0 and err[1] < 1.0, err


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        ({"integral": "band"}, "lqr.integral: expected one of none, model, error"),
        ({"q_integral": 0.0}, "lqr.q_integral: expected positive"),
        ({"integral_limit": "big"}, "lqr.integral_limit: expected a positive number"),
        ({"integral_limit": -1.0}, "lqr.integral_limit: expected a positive number"),
    ],
)
def test_integral_settings_validation(settings, match) -> None:
    with pytest.raises(ParameterError, match=match):
        build_controller("lqr", preset("paper_sec6"), 1e-3, settings)


def test_info_and_knob() -> None:
    """info() is JSON-ready with the integral's gains and bound; the ``r`` knob still applies."""
    import json

    from fjr_mj.calibration import knob_for
    from fjr_mj.controllers.lqr import LQRSettings

    ctrl = LQRController(preset("paper_sec6"), {"integral": "model"}, 1e-3)
    ctrl.full_design(np.array([1.0]))
    info = json.loads(json.dumps(ctrl.info()))
    assert info["integral"] == "model" and len(info["integral_limit_at_last_target"]) == 1
    s = LQRSettings(integral="model")
    knob = knob_for("lqr", s)
    assert knob is not None
    assert knob.apply(s, knob.base(s, None, 1e-3), 10.0).r == (1.0,)


@pytest.mark.parametrize("n", [1, 2])
@pytest.mark.parametrize(
    ("kind", "settings"),
    [("lqr", {"integral": "model"}), ("pid", {}), ("fl", {"integral": "model"})],
)
def test_batch_rows_equal_single_runs_bit_for_bit(n: int, kind: str, settings) -> None:
    """Two rows with different set-points (two designs, two nominal loops, two bounds) in one
    batch give each row's single run exactly (0.5 s: the integral, the nominal loop and, for
    pid, the prefilter all act)."""
    p = preset("paper_sec6", n)
    refs = [StepReference((math.radians(40.0),) * n), StepReference((math.radians(80.0),) * n)]
    law = build_controller(kind, p, 1e-3, settings)
    both = BatchSimulator([p, p]).run([law, law], refs, duration_s=0.5)
    for row, ref in zip(both, refs, strict=True):
        (alone,) = BatchSimulator([p]).run(
            [build_controller(kind, p, 1e-3, settings)], [ref], duration_s=0.5
        )
        np.testing.assert_array_equal(row.voltage, alone.voltage)

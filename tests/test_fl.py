"""The ``fl`` controller in the MuJoCo simulator.

Reference for the nominal loop: with the exact linearization the output error obeys the chosen
linear chain e' = A_cl e, so the simulated error must equal expm(A_cl t) e(0) up to the
zero-order hold, whose effect is O(control_dt).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from fjr_mj.controllers.base import BatchMeasurement, BatchReference, Measurement
from fjr_mj.controllers.fl import FLController, FLSettings
from fjr_mj.controllers.outer import OuterLoopSettings, chain_gains, closed_chain
from fjr_mj.controllers.registry import build_controller
from fjr_mj.errors import ParameterError
from fjr_mj.params import preset
from fjr_mj.reference import SmoothStepReference, StepReference
from fjr_mj.simulator import simulate


def _nominal(name: str = "paper_sec6", n: int = 1, **values: float):
    # No friction, no saturation (presets have none), no impacts: the plant IS the model.
    return preset(name, n).with_values({"friction.coulomb": 0.0, **values})


def _jets(ctrl: FLController, res, ks: np.ndarray) -> np.ndarray:
    return np.array(
        [
            ctrl.output_jet(
                Measurement(
                    t=float(res.t[k]),
                    q=res.q_link[k],
                    dq=res.dq_link[k],
                    theta=res.q_motor[k],
                    dtheta=res.dq_motor[k],
                )
            )
            for k in ks
        ]
    )  # (len(ks), r, n)


def _zoh_deviation(params, target_rad, control_dt: float, duration: float, **settings) -> float:
    ctrl = FLController(params, FLSettings(**settings), control_dt)
    ref = StepReference(target_rad=tuple(target_rad))
    res = simulate(
        params, ctrl, ref, duration_s=duration, timestep_s=control_dt / 2, control_dt_s=control_dt
    )
    assert res.status.value == "completed", res.reason
    # Every 5 ms (the error is smooth; the hold's ripple is what we measure, not missed).
    ks = np.arange(0, res.t.size, max(1, round(5e-3 / control_dt)))
    jets = _jets(ctrl, res, ks)
    yd = ctrl.desired_jet(ref.sample(0.0), 0.0)[: ctrl.order]  # (r, n): set-point jet
    e = jets - yd[None]
    phi = expm(closed_chain(ctrl.gains) * (res.t[ks[1]] - res.t[ks[0]]))
    e_lin = np.empty_like(e)
    e_lin[0] = e[0]
    for i in range(1, ks.size):
        e_lin[i] = phi @ e_lin[i - 1]
    return float(np.max(np.abs(e[:, 0, :] - e_lin[:, 0, :])))


@pytest.mark.parametrize(
    ("n", "targets_deg", "damping"),
    [
        (1, [90.0], 1.2),
        (1, [180.0], 1.2),
        (1, [180.0], 0.0),
        (2, [90.0, -45.0], 1.2),
        pytest.param(2, [90.0, -45.0], 0.0, marks=pytest.mark.slow),
        (3, [90.0, -45.0, 30.0], 1.2),
        pytest.param(3, [90.0, -45.0, 30.0], 0.0, marks=pytest.mark.slow),
    ],
)
def test_exact_loop_follows_linear_chain_up_to_zero_order_hold(n, targets_deg, damping) -> None:
    params = _nominal("paper_sec6", n, **{"joint.damping": damping})
    target = np.radians(targets_deg)
    duration = 1.5 if n > 1 else 3.0
    outer = {"type": "poles", "poles": [-4.0] * (4 if (n == 1 or damping == 0) else 3)}
    dev_1ms = _zoh_deviation(params, target, 1e-3, duration, outer=outer)
    dev_05ms = _zoh_deviation(params, target, 5e-4, duration, outer=outer)
    # The hold's error is first order in control_dt: measured 3.5e-4 (90°) to 4.5e-3 (3 links,
    # relative degree 3, whose first sample jumps q''') at 1 ms; bound 5e-3 rad.
    assert dev_1ms < 5e-3
    assert 1.6 < dev_1ms / dev_05ms < 2.5


def test_paper_equals_exact_without_coupling_damping() -> None:
    params = preset("paper_sec6").with_values({"joint.damping": 0.0})  # friction kept: cancelled
    exact = build_controller("fl", params, 1e-3, {"linearization": "exact"})
    paper = build_controller("fl", params, 1e-3, {"linearization": "paper"})
    ref = StepReference(target_rad=(math.radians(120.0),))
    res = simulate(params, exact, ref, duration_s=2.0)
    for k in range(0, res.t.size, 97):
        meas = Measurement(
            t=float(res.t[k]),
            q=res.q_link[k],
            dq=res.dq_link[k],
            theta=res.q_motor[k],
            dtheta=res.dq_motor[k],
        )
        r = ref.sample(float(res.t[k]))
        ve, vp = exact(meas, r), paper(meas, r)
        # Same formula in two arrangements: round-off of terms ≲ 1e4 V.
        np.testing.assert_allclose(vp, ve, rtol=1e-11, atol=1e-9)


def test_smooth_trajectory_is_tracked_with_feedforward() -> None:
    params = _nominal()
    ref = SmoothStepReference(initial_rad=(0.0,), target_rad=(math.radians(150.0),), ramp_s=2.0)
    errs = {}
    for ff in (True, False):
        ctrl = build_controller("fl", params, 1e-3, {"feedforward": ff})
        res = simulate(params, ctrl, ref, duration_s=4.0)
        errs[ff] = np.max(np.abs(res.q_link[:, 0] - res.q_ref[:, 0]))
    # With the derivatives and the θ_d zero dynamics the error is the hold's O(dt) alone
    # (measured 2e-4 rad); without them the loop lags by degrees.
    assert errs[True] < 2e-3
    assert errs[False] > 10 * errs[True]


def test_flat_desired_jet_follows_the_zero_dynamics() -> None:
    """y_d = q_d + a q_d' + b θ_d with θ_d from D(θ_d' - q_d') + K(θ_d - q_d) = I q_d'' + mgl
    sin q_d + fv q_d' (fl.py docstring): θ_d against scipy's integration of that ODE, and each
    row of the desired jet against a finite difference of the row above."""
    from scipy.integrate import solve_ivp

    from fjr_mj.controllers.feedback_linearization import SingleLinkFJR
    from fjr_mj.reference import SineReference

    params = preset("paper_sec6")
    m = SingleLinkFJR.from_params(params)
    a, b = m.flat_coefficients()
    ref = SineReference(offset_rad=(1.0,), amplitude_rad=(0.5,), frequency_hz=0.5)
    i, k, d, fv, mgl = m.inertia, m.stiffness, m.damping, m.fv, m.mgl

    def zero_dynamics(t, th):
        s = ref.sample(t)
        q, q1, q2 = s.q[0], s.derivative(1)[0], s.derivative(2)[0]
        return [q1 + (i * q2 + mgl * math.sin(q) + fv * q1 - k * (th[0] - q)) / d]

    t_end = 3.0
    th0 = m.static_theta(float(ref.sample(0.0).q[0]))
    sol = solve_ivp(zero_dynamics, (0.0, t_end), [th0], method="DOP853", rtol=1e-12,
                    atol=1e-12, dense_output=True)  # fmt: skip
    assert sol.success
    rows: list[np.ndarray] = []
    for dt, bound in ((0.01, 3e-7), (1e-3, 1e-9)):
        ctrl = FLController(params, FLSettings(), dt)
        rows, err = [], 0.0
        for t in np.arange(0.0, t_end + 1e-9, dt):
            s = ref.sample(float(t))
            yd = ctrl.desired_jet(s, float(t))[:, 0]
            rows.append(yd)
            theta_d = (yd[0] - s.q[0] - a * s.derivative(1)[0]) / b
            err = max(err, abs(theta_d - float(sol.sol(t)[0])))
        # The θ_d step is a Taylor series whose 4th derivative omits I q_d^(5)/D (y_d^(4) does
        # not need it), so it is third order: measured 1.1e-7 rad at 10 ms (8.5x less per
        # halving), 1.3e-10 at 1 ms. Without the series' 4th term: 9.5e-7 at 10 ms.
        assert err < bound, (dt, err)
    jet = np.array(rows)  # (N, 5) at dt = 1 ms
    h = 1e-3
    w = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0
    n = jet.shape[0]
    fd = sum(wj * jet[2 + j : n - 2 + j] for wj, j in zip(w, (-2, -1, 0, 1, 2), strict=True)) / h
    # 5-point O(h⁴) differences at h = 1 ms of rows of size ≲ 30 (the 4th derivative is
    # ~ω⁴·0.5): ~1e-9, plus the θ_d step's 1e-10-level error amplified by 1/h: bound 1e-5
    # relative to the row's size.
    for r in range(4):
        scale = 1.0 + np.abs(jet[:, r + 1]).max()
        np.testing.assert_allclose(fd[:, r], jet[2:-2, r + 1], rtol=0, atol=1e-5 * scale)


@pytest.mark.parametrize("q0_deg", [30.0, 90.0])
def test_integral_loop_follows_the_augmented_chain(q0_deg: float) -> None:
    """Integral action (fl.py ``_integral_term``): for a small step the error obeys the designed
    5-chain z' = A_cl z, z = [∫e_y - (D/K) e_y(0), e_y, e_y', e_y'', e_y'''] (the law's
    k_I (c0/K) ∫(q - q_d) - k_I (D/K) e_y equals k_I ∫e_y up to that constant, since q - q_d =
    (K e_y + D e_y')/c0 on the linearized plant)."""
    params = _nominal()
    outer = {"type": "poles", "poles": [-6.0] * 5, "integral": True}
    ctrl = FLController(params, FLSettings(outer=outer), 1e-3)
    q0 = math.radians(q0_deg)
    ref = StepReference(target_rad=(q0 + math.radians(0.5),))
    res = simulate(params, ctrl, ref, duration_s=2.5, timestep_s=5e-4, control_dt_s=1e-3,
                   initial_q=[q0])  # fmt: skip
    assert res.status.value == "completed", res.reason
    ks = np.arange(0, res.t.size, 10)
    e = _jets(ctrl, res, ks)[:, :, 0] - ctrl.desired_jet(ref.sample(0.0), 0.0)[:4, 0]
    k_over_d = params.joints[0].stiffness / params.joints[0].damping
    z0 = np.concatenate([[-e[0, 0] / k_over_d], e[0]])
    a_cl = closed_chain(ctrl.gains)
    lin = np.array([expm(a_cl * res.t[k]) @ z0 for k in ks])
    rel = np.max(np.abs(e[:, 0] - lin[:, 1])) / np.max(np.abs(e[:, 0]))
    # Measured 0.12 % (the 1 ms hold, as in the chain test above, and the 0.5° step's
    # nonlinearity); without the law's c0/K scale or its -(D/K) k_I correction: 6-42 %.
    assert rel < 0.01, rel


def _final(params, nominal, target_deg: float, duration: float = 8.0, **settings):
    ctrl = build_controller("fl", nominal, 1e-3, settings)
    res = simulate(
        params, ctrl, StepReference(target_rad=(math.radians(target_deg),)), duration_s=duration
    )
    return res


_PERTURB = [
    ("link.mass", 1.2),
    ("joint.stiffness", 0.8),
    ("joint.damping", 0.8),
    ("link.viscous", 1.2),
]


@pytest.mark.parametrize(("key", "scale"), _PERTURB)
def test_exact_loop_stable_under_20_percent_errors_sec6(key: str, scale: float) -> None:
    nominal = preset("paper_sec6")
    res = _final(nominal.scaled({key: scale}), nominal, 90.0, duration=6.0)
    assert res.status.value == "completed", res.reason
    q = np.degrees(res.q_link[:, 0])
    # Bounded and settled (last second within 0.5°); the plain law has no integral action, so
    # the gravity mismatch leaves a steady error ~ (K/JI) Δ(mgl) / k0 (measured ≤ 9.4°).
    assert np.abs(q).max() < 200.0
    assert np.ptp(q[-1000:]) < 0.5
    assert abs(q[-1] - 90.0) < 12.0
    if key not in ("link.mass", "joint.stiffness"):
        return
    # With integral action on the link error the steady error vanishes.
    res_i = _final(
        nominal.scaled({key: scale}),
        nominal,
        90.0,
        duration=10.0,
        outer={"type": "poles", "poles": [-6.0] * 5, "integral": True},
    )
    assert res_i.status.value == "completed", res_i.reason
    # Integral poles at -6: the residual after 10 s is below the 0.05° the test allows.
    assert abs(math.degrees(res_i.q_link[-1, 0]) - 90.0) < 0.05


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper_sec6", "paper_table"])
@pytest.mark.parametrize(
    "key",
    [
        "link.mass",
        "link.inertia",
        "link.viscous",
        "joint.stiffness",
        "joint.damping",
        "motor.inertia",
        "motor.resistance",
        "motor.torque_constant",
    ],
)
@pytest.mark.parametrize("scale", [0.8, 1.2])
@pytest.mark.parametrize("target_deg", [90.0, 180.0])
def test_exact_loop_stable_under_20_percent_errors_all(name, key, scale, target_deg) -> None:
    nominal = preset(name)
    res = _final(nominal.scaled({key: scale}), nominal, target_deg)
    assert res.status.value == "completed", res.reason
    q = np.degrees(res.q_link[:, 0])
    assert np.ptp(q[-1000:]) < 0.5
    assert abs(q[-1] - target_deg) < 15.0


def test_paper_mode_with_coupling_damping_tracks_poorly() -> None:
    """The paper's 4-chain (D θ'' dropped), poles 4 × -4: measured with /tmp scripts like this.

    Measured over 10 s (paper_sec6, friction on): 90° ends +0.6° still ringing 8.5° p-p;
    180° ends +31° ringing 20° p-p; m × 0.5 spins away (errors of hundreds of degrees).
    """
    nominal = preset("paper_sec6")
    outer = {"type": "poles", "poles": [-4.0] * 4}
    res90 = _final(nominal, nominal, 90.0, duration=10.0, linearization="paper", outer=outer)
    res180 = _final(nominal, nominal, 180.0, duration=10.0, linearization="paper", outer=outer)
    light = _final(
        nominal.scaled({"link.mass": 0.5}),
        nominal,
        90.0,
        duration=10.0,
        linearization="paper",
        outer=outer,
    )
    q90, q180 = np.degrees(res90.q_link[:, 0]), np.degrees(res180.q_link[:, 0])
    assert np.ptp(q90[-1000:]) > 2.0  # still ringing after 9 s
    assert abs(q180[-1] - 180.0) > 10.0  # 180° missed
    assert abs(math.degrees(light.q_link[-1, 0]) - 90.0) > 90.0  # m × 0.5: lost
    # The exact law with the same poles settles the 180° step.
    ex = _final(nominal, nominal, 180.0, duration=10.0, outer=outer)
    assert abs(math.degrees(ex.q_link[-1, 0]) - 180.0) < 0.01


def test_paper_mode_with_held_voltage_jerk_diverges_at_the_predicted_rate() -> None:
    """x4 = q''' with θ'' of the held voltage: V_{k+1} ≈ (a1N - k3)(D/K) V_k (the trap)."""
    from fjr_mj.controllers.feedback_linearization import SingleLinkFJR

    nominal = preset("paper_sec6")
    outer = {"type": "poles", "poles": [-4.0] * 4}
    ctrl = build_controller(
        "fl", nominal, 1e-3, {"linearization": "paper", "paper_jerk": "held", "outer": outer}
    )
    ref = StepReference(target_rad=(math.radians(90.0),))
    # 10 samples: long enough to see the growth, short of MuJoCo's huge-control warning.
    res = simulate(nominal, ctrl, ref, duration_s=0.01)
    c = SingleLinkFJR.from_params(nominal).paper_coefficients()
    gain = (c.a1N - ctrl.gains[3]) * 1.2 / 3.33  # (33.85 - 16) · 1.2/3.33 = 6.4
    v = res.voltage_command[:, 0]
    # Geometric growth once the loop dominates: the ratio of successive voltages is the loop
    # gain; measured 6.195, the state's own response within each 1 ms sample (terms of order
    # dt·K·G/(J I)) lowers it by ~4 % from the dt -> 0 value.
    ratios = v[4:9] / v[3:8]
    np.testing.assert_allclose(ratios, gain, rtol=0.05)
    assert abs(v[-1]) > 1e6 * abs(v[0])


def test_held_jerk_loop_gain_of_the_default_gains() -> None:
    """The held-voltage trap's gain, ∂V_k/∂V_(k-1) at a fixed measurement, is exactly
    (a1N - k3)·D/K: ≈ 3.5 for the default gains (poles at -6, k3 = 24), the value the docs
    give. The law is affine in the held voltage, so a finite difference is exact up to
    rounding (relative 1e-8 for a 1e-3 V step on ~1e2 V terms)."""
    from fjr_mj.controllers.feedback_linearization import SingleLinkFJR

    nominal = preset("paper_sec6")
    ctrl = build_controller("fl", nominal, 1e-3, {"linearization": "paper", "paper_jerk": "held"})
    ctrl.reset_batch(1)
    meas = BatchMeasurement(0.0, *(np.array([[x]]) for x in (0.3, 0.1, 0.31, 0.12)))
    ref = BatchReference(np.array([[1.0]]), np.zeros((1, 0, 1)))
    volts = []
    for held in (0.0, 1e-3):
        ctrl._v_held = np.array([[held]])
        volts.append(ctrl.batch(meas, ref)[0, 0])
    c = SingleLinkFJR.from_params(nominal).paper_coefficients()
    assert ctrl.gains[3] == pytest.approx(24.0)
    expected = (c.a1N - ctrl.gains[3]) * 1.2 / 3.33
    assert (volts[1] - volts[0]) / 1e-3 == pytest.approx(expected, rel=1e-6)
    assert 3.4 < expected < 3.6


def test_hinf_and_lqr_outer_loops() -> None:
    params = _nominal()
    for outer in (
        {"type": "lqr", "q": [1e4, 1e2, 1.0, 1e-2], "r": 1.0},
        {"type": "hinf", "gamma": 5.0, "q": [1e4, 1e2, 1.0, 1e-2], "r": 1.0},
    ):
        ctrl = build_controller("fl", params, 1e-3, {"outer": outer})
        assert np.all(np.linalg.eigvals(closed_chain(ctrl.gains)).real < 0)
        res = simulate(
            params, ctrl, StepReference(target_rad=(math.radians(90.0),)), duration_s=8.0
        )
        assert abs(math.degrees(res.q_link[-1, 0]) - 90.0) < 0.05


def test_pole_placement_gains_give_the_poles() -> None:
    poles = [-2.0, -3.0, complex(-4.0, 1.0), complex(-4.0, -1.0)]
    k = chain_gains(OuterLoopSettings(type="poles", poles=tuple(poles)), 4)
    got = np.sort_complex(np.linalg.eigvals(closed_chain(k)))
    # Eigenvalues of a 4x4 companion matrix: round-off ~1e-13.
    np.testing.assert_allclose(got, np.sort_complex(np.array(poles)), rtol=0, atol=1e-10)


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        ({"linearization": "exactly"}, "fl.linearization: expected one of exact, paper"),
        ({"outer": {"type": "pole"}}, "fl.outer.type: unknown outer loop 'pole'"),
        ({"outer": {"type": "poles", "poles": [-1, 2, -3, -4]}}, "negative real part"),
        ({"outer": {"type": "poles", "poles": [-1, -2]}}, "expected 4 poles"),
        ({"outer": {"type": "lqr", "gamma": 1}}, "unknown key\\(s\\) 'gamma' for type 'lqr'"),
        ({"outer": {"type": "hinf"}}, "outer.gamma: expected a positive attenuation"),
        ({"outer": {"type": "lqr", "r": 0}}, "outer.r: expected a positive weight"),
        ({"exact_form": "closed"}, "fl.exact_form"),
    ],
)
def test_settings_validation(settings, match) -> None:
    with pytest.raises(ParameterError, match=match):
        build_controller("fl", preset("paper_sec6"), 1e-3, settings)


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        *[
            ({"singular_margin": bad}, r"fl.singular_margin: expected a finite number in \[0, 1\)")
            for bad in (True, "0.1", math.nan, math.inf)
        ],
        ({"singular_margin": 1}, r"fl.singular_margin: expected a number in \[0, 1\), got 1"),
        ({"singular_margin": -0.1}, r"fl.singular_margin: expected a number in \[0, 1\)"),
        *[
            ({"outer": {"type": "lqr", "r": bad}}, r"fl.outer.r: expected a finite weight > 0, got")
            for bad in (True, "1e-3", math.nan, math.inf)
        ],
        ({"outer": {"type": "lqr", "r": -1}}, r"fl.outer.r: expected a positive weight, got -1"),
        *[
            (
                {"outer": {"type": "hinf", "gamma": bad}},
                r"fl.outer.gamma: expected a finite attenuation level > 0, got",
            )
            for bad in (True, "2", math.nan, math.inf)
        ],
        (
            {"outer": {"type": "hinf", "gamma": 0}},
            r"fl.outer.gamma: expected a positive attenuation level, got 0",
        ),
        ({"outer": {"type": "lqr", "q": "1"}}, r"fl.outer.q: expected a finite number or a"),
        ({"outer": {"type": "lqr", "q": []}}, r"fl.outer.q: expected a finite number or a"),
        ({"outer": {"type": "lqr", "q": [1, True]}}, r"fl.outer.q\[1\]: expected a finite"),
        ({"outer": {"type": "lqr", "q": [1, math.nan]}}, r"fl.outer.q\[1\]: expected a finite"),
        ({"outer": {"type": "lqr", "q": [1, -1]}}, r"fl.outer.q: expected weights >= 0"),
        (
            {"outer": {"type": "hinf", "gamma": 1, "bw": [0, 0, 0, math.inf]}},
            r"fl.outer.bw\[3\]: expected a finite number, got inf",
        ),
        ({"outer": {"poles": [True] * 4}}, r"fl.outer.poles: expected poles with negative real"),
        ({"outer": {"poles": ["x"] * 4}}, r"fl.outer.poles: expected a list of numbers"),
        ({"outer": {"poles": [math.nan] * 4}}, r"fl.outer.poles: expected poles with negative"),
        ({"outer": {"poles": [-math.inf] * 4}}, r"fl.outer.poles: expected poles with negative"),
        ({"outer": {"poles": "-1"}}, r"outer.poles: expected 4 poles .*got 1: \[\(-1\+0j\)\]"),
    ],
)
def test_bad_numbers_name_the_setting(settings, match) -> None:
    with pytest.raises(ParameterError, match=match):
        build_controller("fl", preset("paper_sec6"), 1e-3, settings)


def test_one_pole_may_be_given_as_a_number_or_a_string() -> None:
    for pole in (-5, -5.0, "-5", [-5]):
        assert OuterLoopSettings.from_mapping({"poles": pole}).poles == (-5 + 0j,)


def test_paper_mode_is_single_link_only() -> None:
    with pytest.raises(ParameterError, match="derived for a single link, got 2 links"):
        build_controller("fl", preset("paper_sec6", 2), 1e-3, {"linearization": "paper"})


def test_info_is_json_ready() -> None:
    import json

    ctrl = build_controller("fl", preset("paper_sec6"), 1e-3, {})
    info = ctrl.info()
    json.dumps(info)
    assert info["relative_degree"] == 4 and info["form"] == "flat"


# -- the model-referenced integral (issue 17 item 2, issue 18 item 4) ----------------------------


@pytest.mark.parametrize("q_deg", [40.0, 170.0])
def test_model_integral_law_at_rest_has_the_designed_poles(q_deg: float) -> None:
    """The law linearised at rest (``rest_gains``: differences of the exact flat-output law)
    closes the plant's (A, B) with the designed poles: the plain law's four for the nominal
    loop, all five of the augmented chain for the deviation with e_I (the flat output has full
    relative degree 4, so no zero dynamics add poles)."""
    from fjr_mj.controllers.lqr import augmented_plant, linearize_at_rest

    p = preset("paper_sec6")
    poles = [-2.0, -3.0, -4.0, -5.0, -6.0]
    ctrl = FLController(p, {"outer": {"type": "poles", "poles": poles}, "integral": "model"}, 1e-3)
    q_d = np.array([math.radians(q_deg)])
    # the plant with its friction's slope at rest, fc α (the law cancels the model's friction)
    a, b = linearize_at_rest(p, q_d, friction_slope=True)
    k_eq, k_int, v_hold, _ = ctrl.rest_gains(q_d)
    a_a, b_a = augmented_plant(a, b)
    got = np.sort(np.linalg.eigvals(a_a - b_a @ np.hstack((k_eq, k_int))).real)
    # Central differences (step 1e-6) of a smooth law: ~1e-8 relative in K_eq; eigenvalues
    # of a 5 x 5 companion-like loop: ~1e-6.
    np.testing.assert_allclose(got, sorted(poles), rtol=1e-5)
    np.testing.assert_allclose(v_hold, p.links[0].mass * 9.8 * p.links[0].com
                               * np.sin(q_d) / p.motors[0].gain, rtol=1e-9)  # fmt: skip
    assert ctrl.gains_plain is not None
    plain = np.sort(np.roots(np.concatenate(([1.0], ctrl.gains_plain[::-1]))).real)
    np.testing.assert_allclose(plain, [-6.0, -5.0, -4.0, -3.0], rtol=1e-6)


def test_model_integral_leaves_the_nominal_response_and_removes_mismatch() -> None:
    """One batch: on the nominal plant the model-referenced integral changes nothing (q − q̂ is
    the nominal loop's round-off: 1e-6 rad against the plain law); link.mass ×1.5 on a 90°
    step, which the plain exact FL leaves off by degrees (test below: > 2°), is removed by 3 s
    (< 0.2° over the last second)."""
    from fjr_mj.simulator import BatchSimulator

    sec6 = preset("paper_sec6")
    heavy = sec6.scaled({"link.mass": 1.5})
    plain = build_controller("fl", sec6, 1e-3, {})
    integ = build_controller("fl", sec6, 1e-3, {"integral": "model"})
    step = StepReference((math.radians(90.0),))
    res = BatchSimulator([sec6, sec6, heavy]).run([plain, integ, integ], [step] * 3, duration_s=3.0)
    assert all(r.status.value == "completed" for r in res)
    assert np.max(np.abs(res[0].q_link - res[1].q_link)) < 1e-6
    err = np.degrees(np.abs(res[2].q_link[-1000:, 0] - res[2].q_ref[-1000:, 0])).max()
    assert err < 0.2, err


@pytest.mark.slow
def test_model_integral_removes_a_holdable_load() -> None:
    """The plain exact FL under link.mass ×1.5 stays degrees off; a constant 0.6 N m load at
    180° on the 24 V drive from rest on target is removed by the model integral within the
    drive-sized bound (< 0.2° over the last second of 6 s)."""
    from fjr_mj.simulator import BatchSimulator, Load

    sec6 = preset("paper_sec6")
    drive = sec6.with_values({"motor.voltage_limit": 24.0})
    heavy = sec6.scaled({"link.mass": 1.5})
    up = math.radians(180.0)
    plain = build_controller("fl", sec6, 1e-3, {})
    loaded = build_controller("fl", drive, 1e-3, {"integral": "model"})
    res = BatchSimulator([heavy, drive]).run(
        [plain, loaded],
        [StepReference((math.radians(90.0),)), StepReference((up,))],
        duration_s=6.0,
        initial_q=[None, [up]],
        disturbances=[(), (Load(link=1, torque_Nm=0.6),)],
    )
    assert all(r.status.value == "completed" for r in res)
    err = [np.degrees(np.abs(r.q_link[-1000:, 0] - r.q_ref[-1000:, 0])).max() for r in res]
    assert err[0] > 2.0 and err[1] < 0.2, err


@pytest.mark.slow
def test_n_link_model_integral_removes_mismatch() -> None:
    """2 links, link.mass ×1.1 (issue 18: exact fl leaves 11–17°): the model-referenced
    integral with the exact output chain as nominal loop removes the offset."""
    from fjr_mj.simulator import BatchSimulator

    p = preset("paper_sec6", 2)
    plant = p.scaled({"link.mass": 1.1})
    ref = StepReference((math.radians(60.0), math.radians(30.0)))
    laws = [
        build_controller("fl", p, 1e-3, {}),
        build_controller("fl", p, 1e-3, {"integral": "model"}),
    ]
    res = BatchSimulator([plant, plant]).run(laws, [ref, ref], duration_s=5.0)
    err = [np.degrees(np.abs(r.q_link[-1] - r.q_ref[-1])).max() for r in res]
    assert err[0] > 2.0 and err[1] < 0.2, err


def test_integral_settings() -> None:
    assert FLSettings(outer={"type": "poles", "integral": True}).integral == "error"
    with pytest.raises(ParameterError, match="fl.integral: expected one of none, error, model"):
        FLSettings(integral="band")
    with pytest.raises(ParameterError, match="fl.integral: 'model' needs paper_jerk"):
        FLSettings(linearization="paper", paper_jerk="held", integral="model")
    with pytest.raises(ParameterError, match="fl.integral_limit"):
        FLSettings(integral="model", integral_limit=-1)

"""The linearizations' maths: flat output, the paper's 4-chain, and the MjModel jet method.

Each expectation is derived independently: time derivatives come from finite differences of
trajectories integrated by scipy (DOP853, rtol 1e-13) or simulated by MuJoCo, never from the
formulas under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fjr_mj.controllers.feedback_linearization import (
    ChainJet,
    LinearizationSingularError,
    SingleLinkFJR,
    f2_friction,
    table_v_coefficients,
)
from fjr_mj.errors import ParameterError
from fjr_mj.params import preset

# 5-point central first derivative, error O(h⁴).
_W = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0


def _d5(f, t: float, h: float) -> np.ndarray:
    return sum(w * np.asarray(f(t + k * h)) for w, k in zip(_W, (-2, -1, 0, 1, 2), strict=True)) / h


def _voltage(t: float) -> float:
    return 3.0 * math.sin(2.0 * t) + 1.0


def _trajectory(model: SingleLinkFJR, s0, t_end: float = 2.5):
    def f(t, s):
        return [s[1], model.ddq(*s), s[3], model.ddtheta(*s, _voltage(t))]

    sol = solve_ivp(f, (0.0, t_end), s0, method="DOP853", rtol=1e-13, atol=1e-13, dense_output=True)
    assert sol.success
    return sol.sol


@pytest.mark.parametrize("name", ["paper_sec6", "paper_table"])
@pytest.mark.parametrize("damping", [1.2, 0.0])
def test_flat_output_derivatives_match_integrated_trajectory(name: str, damping: float) -> None:
    params = preset(name).with_values({"joint.damping": damping})
    model = SingleLinkFJR.from_params(params)
    a, b = model.flat_coefficients()
    if damping == 0.0:
        assert (a, b) == (0.0, 0.0)  # y = q (Spong)
    else:
        # b = -a D / I removes V from y'' (independent restatement of the design rule).
        np.testing.assert_allclose(b, -a * damping / model.inertia, rtol=1e-14)
    sol = _trajectory(model, [0.3, 0.5, 0.4, -0.2])
    h = 1e-3
    for t in (0.7, 1.9):
        jet = model.flat_jet(*sol(t))
        djet = _d5(lambda tt: model.flat_jet(*sol(tt)), t, h)
        alpha, beta = model.flat_alpha_beta(*sol(t))
        # O(h⁴) stencil, h = 1e-3, on derivatives of size ≲ 1e3: truncation ≲ 1e-9; the ODE's
        # own error is ~1e-12. y'''' is checked with the voltage actually applied at t.
        np.testing.assert_allclose(djet[:3], jet[1:], rtol=0, atol=1e-8 * (1 + np.abs(jet).max()))
        np.testing.assert_allclose(djet[3], alpha + beta * _voltage(t), rtol=1e-8, atol=1e-7)


def test_flat_jet_does_not_depend_on_voltage() -> None:
    """y, y', y'', y''' are state functions; d/dt of y''' differs by β ΔV only."""
    model = SingleLinkFJR.from_params(preset("paper_sec6"))
    s = np.array([0.4, -0.3, 0.9, 0.25])
    h = 1e-6

    def ddt(fun, v: float) -> np.ndarray:
        # Directional derivative along the vector field f(s, V), central differences.
        fs = np.array([s[1], model.ddq(*s), s[3], model.ddtheta(*s, v)])
        return (fun(*(s + h * fs)) - fun(*(s - h * fs))) / (2 * h)

    d_lo, d_hi = ddt(model.flat_jet, -50.0), ddt(model.flat_jet, 50.0)
    # y'' and y''' derivatives along different V agree except for the last (y'''' = α + βV):
    # central differences at h = 1e-6 on O(10) quantities: ~1e-9 round-off.
    np.testing.assert_allclose(d_lo[:3], d_hi[:3], rtol=0, atol=1e-7)
    _, beta = model.flat_alpha_beta(*s)
    np.testing.assert_allclose(d_hi[3] - d_lo[3], 100.0 * beta, rtol=1e-7)


def test_singular_set_of_the_flat_output() -> None:
    """β = 0 on D² mgl cos q = D K fv - I K²: unreachable for the presets, reachable when heavy."""
    for name in ("paper_sec6", "paper_table"):
        model = SingleLinkFJR.from_params(preset(name))
        assert model.flat_singular_angles() == ()
        model.check_flat_regular()
    heavy = SingleLinkFJR.from_params(
        preset("paper_sec6").with_values({"link.mass": 2.0, "link.inertia": 0.2})
    )
    (q_s,) = heavy.flat_singular_angles()
    # acos((D K fv - I K²)/(D² mgl)) with D = 1.2, K = 3.33, fv = 1.53, mgl = 2·9.8·0.275.
    np.testing.assert_allclose(math.degrees(q_s), 59.86, atol=0.01)
    # At the predicted angle κ (hence β) vanishes; κ is O(10) elsewhere.
    assert abs(heavy.flat_kappa(q_s)) < 1e-12 * abs(heavy.flat_kappa(0.0)) + 1e-12
    with pytest.raises(LinearizationSingularError, match="vanishes at link angle"):
        heavy.check_flat_regular()


def test_flat_output_needs_nonzero_denominator() -> None:
    p = preset("paper_sec6")
    link, joint = p.links[0], p.joints[0]
    # D² + D fv = I K at D = the positive root.
    d = (-link.viscous + math.sqrt(link.viscous**2 + 4 * link.inertia * joint.stiffness)) / 2
    model = SingleLinkFJR.from_params(p.with_values({"joint.damping": d}))
    with pytest.raises(ParameterError, match="D² \\+ D fv ≠ I K"):
        model.flat_coefficients()


@pytest.mark.parametrize("damping", [1.2, 0.0])
def test_paper_coefficients_match_integrated_fourth_derivative(damping: float) -> None:
    """q'''' = f_L + f_NL + gV + c2 θ'' + c1 θ''' (eq. 43 in its general fv ≠ 0 form)."""
    model = SingleLinkFJR.from_params(preset("paper_sec6").with_values({"joint.damping": damping}))
    c = model.paper_coefficients()
    sol = _trajectory(model, [0.3, 0.5, 0.4, -0.2])
    h = 1e-3
    for t in (0.7, 1.9):
        s = sol(t)
        v = _voltage(t)
        q4 = _d5(lambda tt: model.dddq(*sol(tt), _voltage(tt)), t, h)
        th2 = model.ddtheta(*s, v)
        th3 = _d5(lambda tt: model.ddtheta(*sol(tt), _voltage(tt)), t, h)
        x = np.array([s[0], s[1], model.ddq(*s), model.dddq(*s, v)])  # the TRUE q'''
        f, g = model.paper_alpha_beta(x, s[3])
        # Two O(h⁴) differences of quantities ≲ 1e3: ~1e-8 each, times c1 ≤ 15.
        np.testing.assert_allclose(q4, f + g * v + c.c2 * th2 + c.c1 * th3, rtol=1e-8, atol=1e-6)


def test_table_v_is_the_fv_zero_specialisation() -> None:
    p = preset("paper_table")
    table = table_v_coefficients(p)
    general_fv0 = SingleLinkFJR.from_params(p.with_values({"link.viscous": 0.0}))
    c0 = general_fv0.paper_coefficients()
    for key in ("a1N", "a2N", "a3N", "b2N", "c2"):
        np.testing.assert_allclose(getattr(c0, key), table[key], rtol=1e-14)
    # With Table II's fv = 1.53 the printed a1N..a3N are off (by fv/I, Bm fv/(JI), K fv/(JI)).
    c = SingleLinkFJR.from_params(p).paper_coefficients()
    fv, i, j = 1.53, 0.083, 2.15
    np.testing.assert_allclose(c.a1N - table["a1N"], fv / i, rtol=1e-12)
    np.testing.assert_allclose(c.a3N - table["a3N"], 3.33 * fv / (j * i), rtol=1e-12)
    np.testing.assert_allclose(c.b2N, table["b2N"], rtol=1e-14)
    np.testing.assert_allclose(c.c2, table["c2"], rtol=1e-14)


def test_friction_matches_testbed_formula() -> None:
    from fjr_mj.friction import feeny_moon

    v = np.linspace(-2, 2, 41)
    kw = {"coulomb": 0.1, "mu_k": 0.6, "alpha": 50.0, "beta": 10.0}
    np.testing.assert_allclose(
        f2_friction(v, 0.1, 0.6, 50.0, 10.0), feeny_moon(v, **kw), rtol=1e-15, atol=1e-17
    )


# --- the n-link jet method ----------------------------------------------------------------


@pytest.mark.parametrize("damping", [0.0, 1.2])
def test_chain_jet_at_one_link_matches_closed_form(damping: float) -> None:
    p = preset("paper_sec6").with_values({"joint.damping": damping})
    model = SingleLinkFJR.from_params(p)
    jet = ChainJet(p)
    rng = np.random.default_rng(3)
    for _ in range(4):
        s = rng.uniform([-2.5, -2, -2.5, -2], [2.5, 2, 2.5, 2])
        ev = jet.evaluate(*(s[k : k + 1] for k in range(4)))
        v = 7.0
        # The rotor's 1e-9 kg at the axis and 1e-12 kg m² (model.ROTOR_*) perturb M at ~1e-11;
        # the 5-point jets are accurate to ~1e-9 relative (see ChainJet).
        np.testing.assert_allclose(ev.jet[2, 0], model.ddq(*s), rtol=1e-9, atol=1e-9)
        if damping == 0.0:
            assert ev.order == 4
            np.testing.assert_allclose(ev.jet[:, 0], model.flat_jet(*s), rtol=1e-8, atol=1e-8)
            alpha, beta = model.flat_alpha_beta(*s)
            np.testing.assert_allclose(ev.alpha[0], alpha, rtol=1e-7, atol=1e-6)
            np.testing.assert_allclose(ev.beta[0, 0], beta, rtol=1e-10)
        else:
            assert ev.order == 3
            q3 = ev.alpha[0] + ev.beta[0, 0] * v
            np.testing.assert_allclose(q3, model.dddq(*s, v), rtol=1e-8, atol=1e-7)


class _ConstantVoltage:
    def __init__(self, v: np.ndarray) -> None:
        self.v = v

    def reset(self) -> None:
        pass

    def __call__(self, meas, ref) -> np.ndarray:
        return self.v

    def info(self) -> dict:
        return {}


@pytest.mark.parametrize("damping", [0.0, 1.2])
def test_chain_jet_matches_simulated_trajectory(damping: float) -> None:
    """3 links: q'' and q''' (and q'''' for D = 0) of MuJoCo's trajectory vs the jet method."""
    from fjr_mj.reference import StepReference
    from fjr_mj.simulator import simulate

    p = preset("paper_sec6", 3).with_values({"friction.coulomb": 0.0, "joint.damping": damping})
    jet = ChainJet(p)
    v = np.array([4.0, -2.0, 1.5])  # constant: the trajectory is smooth across samples
    dt = 1e-3
    res = simulate(
        p,
        _ConstantVoltage(v),
        StepReference(target_rad=(0.0, 0.0, 0.0)),
        duration_s=1.0,
        timestep_s=dt / 8,
        control_dt_s=dt,
        initial_q=[0.4, -0.6, 0.8],
    )
    ks = np.arange(100, 900, 97)
    evs = [
        jet.evaluate(res.q_link[k], res.dq_link[k], res.q_motor[k], res.dq_motor[k])
        for k in range(ks[0] - 3, ks[-1] + 4)
    ]
    off = ks[0] - 3

    def series(fn):
        return np.array([fn(e) for e in evs])

    q2 = series(lambda e: e.jet[2])
    hi = series(lambda e: e.alpha + e.beta @ v)  # q''' (D > 0) or q'''' (D = 0)
    for k in ks:
        i = k - off
        # 5-point O(dt⁴) difference of the simulated q' (RK4 at dt/8: error ~1e-10).
        dq_fd = sum(w * res.dq_link[k + j] for w, j in zip(_W, (-2, -1, 0, 1, 2), strict=True)) / dt
        np.testing.assert_allclose(q2[i], dq_fd, rtol=1e-6, atol=1e-6)
        # Differences of the jet's own q'' (q''') along the simulated trajectory.
        d_q2 = sum(w * q2[i + j] for w, j in zip(_W, (-2, -1, 0, 1, 2), strict=True)) / dt
        if damping > 0:
            np.testing.assert_allclose(hi[i], d_q2, rtol=1e-5, atol=1e-4)
        else:
            q3 = series(lambda e: e.jet[3])
            np.testing.assert_allclose(evs[i].jet[3], d_q2, rtol=1e-5, atol=1e-4)
            d_q3 = sum(w * q3[i + j] for w, j in zip(_W, (-2, -1, 0, 1, 2), strict=True)) / dt
            np.testing.assert_allclose(hi[i], d_q3, rtol=1e-4, atol=1e-3)


def test_chain_jet_rejects_mixed_damping() -> None:
    p = preset("paper_sec6", 2).with_values({"joint[2].damping": 0.0})
    with pytest.raises(ParameterError, match="every D = 0 or every D > 0"):
        ChainJet(p)


def test_control_maths_does_not_import_mujoco() -> None:
    import subprocess
    import sys

    code = (
        "import sys; import fjr_mj.controllers.feedback_linearization, "
        "fjr_mj.controllers.outer; print('mujoco' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("damping", [1.2, 0.0])
def test_closed_form_model_is_the_mujoco_plant(damping: float) -> None:
    """SingleLinkFJR.ddq / ddtheta (the controller's model, friction on) against the MuJoCo
    plant's forward dynamics at random states: the trajectory tests above integrate the model
    itself, so this pins the model (signs of fv, D, f2, the back-EMF) to the plant."""
    from fjr_mj.linear import PlantODE

    p = preset("paper_sec6").with_values({"joint.damping": damping})
    model = SingleLinkFJR.from_params(p)
    plant = PlantODE(p)
    rng = np.random.default_rng(5)
    for _ in range(6):
        s = rng.uniform([-2.5, -2, -2.5, -0.1], [2.5, 2, 2.5, 0.1])  # |θ'| ≲ 1/α: f2 steep
        v = float(rng.uniform(-20, 20))
        xdot = plant(s, np.array([v]))
        # The rotor's 1e-12 kg m² body inertia and 1e-9 kg (model.ROTOR_*) perturb MuJoCo's
        # accelerations at ~1e-11 relative.
        np.testing.assert_allclose(xdot[1], model.ddq(*s), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(xdot[3], model.ddtheta(*s, v), rtol=1e-9, atol=1e-9)

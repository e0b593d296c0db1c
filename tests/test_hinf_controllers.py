"""fl_hinf and nl_hinf: the games, the Taylor laws, and the paper's claims (§6.1, Fig. 5–7)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from _reference_fields import chain_field_values, chain_fields_fd

from fjr_mj.controllers.base import Measurement, ReferenceSample
from fjr_mj.controllers.feedback_linearization import SingleLinkFJR
from fjr_mj.controllers.hinf import (
    FLHinfController,
    FLHinfSettings,
    NLHinfController,
    NLHinfSettings,
    chain_drift,
    design_game,
)
from fjr_mj.controllers.polynomial import TaylorPoly, stack, variables
from fjr_mj.controllers.riccati import hinf_care
from fjr_mj.controllers.uncertainty import DisturbanceField, chain_fields, parse_uncertain
from fjr_mj.errors import InfeasibleError, ParameterError
from fjr_mj.metrics import overshoot_pct, settling_time
from fjr_mj.params import TOLERANCES, preset
from fjr_mj.reference import StepReference
from fjr_mj.simulator import BatchSimulator, RunStatus, simulate


@pytest.fixture(scope="module")
def sec6():
    return preset("paper_sec6")


def _step(plant, ctrl, deg, *, duration_s=6.0, initial_deg=None):
    init = None if initial_deg is None else [math.radians(initial_deg)]
    return simulate(
        plant, ctrl, StepReference((math.radians(deg),)), duration_s=duration_s, initial_q=init
    )


# ------------------------------------------------------------------------------------------
# The game


def test_degree2_is_the_linear_hinf_design(sec6):
    """Degree 2 = hinf_care with A, B, C and the fields' constant columns (same gain)."""
    ctrl = FLHinfController(sec6, {"degree": 2, "q6": 1.0}, 0.001)
    q_d = math.radians(120)
    (d,) = ctrl.design_for(np.array([q_d]))
    game = d.solution.game
    A, B, C = game.f[0], game.g[0], game.h[0]
    # Independent: A from the paper's f_L (eq. 46) + integrator, C = diag weights, Bw the
    # constant parts of Table IV at q_d (d4 = -b1N β1 sin q_d, d7 = c1 β4, d8 = c2 β5).
    c = SingleLinkFJR.from_params(sec6).paper_coefficients()
    s = ctrl.settings
    A_ref = np.zeros((5, 5))
    A_ref[0, 1] = A_ref[1, 2] = A_ref[2, 3] = 1.0
    A_ref[3, 1:4] = [-c.a3N, -c.a2N, -c.a1N]
    A_ref[4, 0] = 1.0
    np.testing.assert_allclose(A, A_ref, rtol=1e-14, atol=0)
    C_ref = np.zeros((3, 5))
    C_ref[0, 0], C_ref[1, 1], C_ref[2, 4] = s.q1, s.q2, s.q6
    np.testing.assert_allclose(C, C_ref, rtol=0, atol=0)
    bw = np.zeros((5, 8))
    bw[3, 3] = -c.b1N * 0.12 * math.sin(q_d)
    bw[3, 6] = c.c1 * 0.23
    bw[3, 7] = c.c2 * 0.43
    ref = hinf_care(A_ref, B, C_ref, gamma=s.gamma, r=np.array([[s.r]]), bw=bw)
    # Same Riccati problem: both solvers agree to round-off of a 5x5 Hamiltonian (1e-9 rel).
    np.testing.assert_allclose(d.gain, -ref.gain, rtol=1e-8, atol=1e-9 * np.abs(ref.gain).max())
    assert len(d.solution.control_coefs) == 1  # degree 2: a linear law only


@pytest.mark.parametrize("degree", [3, 4, 5])
def test_hji_residual_falls_at_order_degree_plus_one(sec6, degree):
    """Along rays x = s v, the HJI residual of the degree-d value is O(s^(d+1)) (eq. 35–37)."""
    model = SingleLinkFJR.from_params(sec6)
    q_d = math.radians(120)
    true_deg = degree + 3  # the game's own polynomials carry terms beyond the solved degree
    e = variables(4, true_deg)
    c = model.paper_coefficients()
    f = chain_drift(e, 4, -c.a1N * e[3] - c.a2N * e[2] - c.a3N * e[1])
    fields = chain_fields(model, parse_uncertain(None, allowed="chain"), q_d=q_d, degree=true_deg)
    g = TaylorPoly.constant(np.array([0, 0, 0, 1.0]), 4, true_deg)
    d = design_game(f, [g], fields, stack([5 * e[0], e[1]]), r=1e-3, gamma=2.0, degree=degree)
    rng = np.random.default_rng(7)
    # |e| in [0.006, 0.03]: above the round-off floor (~1e-17 absolute, reached near 0.003 for
    # d = 5) and small enough for the d+1 term to lead.
    scales = np.geomspace(0.006, 0.03, 5)
    slopes = []
    for _ in range(9):
        v = rng.normal(size=4)
        v /= np.linalg.norm(v)
        res = np.abs([d.solution.residual(s * v) for s in scales])
        slopes.append(np.polyfit(np.log(scales), np.log(res), 1)[0])
    # In a few directions the degree d+1 and d+2 terms of the residual nearly cancel (the
    # local slope wanders); the median over 9 rays is within 0.3 of d+1. A wrong coefficient
    # of degree <= d would give a slope <= d.
    assert abs(np.median(slopes) - (degree + 1)) < 0.3, slopes


def _table_iv_columns(c, x):
    """The paper's eight Table IV fields (last chain row) at chain states x (N, 4) -> (N, 8).

    Written out from the closed forms (eq. 43 coefficients, Table III α, β4 = 0.23,
    β5 = 0.43), independent of chain_fields; the same table as test_uncertainty's _table_iv.
    """
    x1, x2, x3, x4 = x.T
    return np.stack(
        [
            -c.a1N * 0.12 * x4,
            -c.a2N * 0.1 * x3,
            -c.a3N * 0.2 * x2,
            -c.b1N * 0.12 * np.sin(x1),
            -c.b2N * 0.1 * x2 * np.cos(x1),
            -c.b3N * 0.2 * (x3 * np.cos(x1) - x2**2 * np.sin(x1)),
            c.c1 * 0.23 + 0 * x1,
            c.c2 * 0.43 + 0 * x1,
        ],
        axis=1,
    )


@pytest.mark.parametrize("degree", [3, 4, 5])
def test_fl_hinf_hji_residual_written_out_falls_at_order_degree_plus_one(sec6, degree):
    """The HJI (eq. 35) evaluated here, not by the solver: only V_x comes from the design.

    V_x f + ½ hᵀh + ½ V_x (Σ_j g_j g_jᵀ/γ_j² − g R⁻¹ gᵀ) V_xᵀ with f = A e (the paper's f_L
    kept, eq. 46, and e_I' = e1), g = e4, g_j the Table IV fields (sin, cos exact) on the
    last chain row, h = [q1 e1, q2 e2, q6 e_I]; along rays e = s v it is O(s^(degree+1)).
    """
    ctrl = FLHinfController(sec6, {"degree": degree, "gamma": 2.0}, 0.001)
    s = ctrl.settings
    q_d = math.radians(120)  # on the design grid (design_grid_deg 0.5)
    (d,) = ctrl.design_for(np.array([q_d]))
    c = SingleLinkFJR.from_params(sec6).paper_coefficients()
    A = np.zeros((5, 5))
    A[0, 1] = A[1, 2] = A[2, 3] = 1.0
    A[3, 1:4] = [-c.a3N, -c.a2N, -c.a1N]
    A[4, 0] = 1.0

    def hji(e):
        vx = d.solution.gradient(e)  # (N, 5)
        gj = _table_iv_columns(c, e[:, :4] + [q_d, 0.0, 0.0, 0.0])  # (N, 8): row 4 of g_j
        hh = (s.q1 * e[:, 0]) ** 2 + (s.q2 * e[:, 1]) ** 2 + (s.q6 * e[:, 4]) ** 2
        v4 = vx[:, 3]  # g and every g_j act on the last chain row only
        return (
            np.einsum("ni,ni->n", vx, e @ A.T)
            + 0.5 * hh
            + 0.5 * v4**2 * (np.sum(gj**2, axis=1) / s.gamma**2 - 1.0 / s.r)
        )

    rng = np.random.default_rng(7)
    # |e| in [0.05, 0.25]: small enough for the degree+1 term to lead (measured medians
    # still within 0.1 of d+1 on [0.1, 0.4]), large enough that the residual (measured
    # >= 1e-13 at s = 0.05 for d = 5) is ~1e4 above the round-off of its terms (<= 0.1 at
    # s = 0.05: ~1e-17). Below s ~ 0.01 the d = 5 residual reaches that floor.
    scales = np.geomspace(0.05, 0.25, 5)
    slopes = []
    for _ in range(9):
        v = rng.normal(size=5)
        v /= np.linalg.norm(v)
        res = np.abs(hji(scales[:, None] * v))
        slopes.append(np.polyfit(np.log(scales), np.log(res), 1)[0])
    # Measured medians 4.00, 4.97, 6.02 (single rays wander where the d+1 and d+2 terms
    # nearly cancel); a wrong term of degree <= d (e.g. γ for γ² in the degree >= 3
    # right-hand side) leaves a residual of degree <= d: median slope <= d.
    assert abs(np.median(slopes) - (degree + 1)) < 0.3, slopes


def test_coupled_equals_stacked_decoupled(sec6):
    """Two dynamically independent single-link chains: the coupled HJI law is the stacked laws."""
    model = SingleLinkFJR.from_params(sec6)
    c = model.paper_coefficients()
    deg = 4
    q_ds = (math.radians(90), math.radians(150))
    us = parse_uncertain(None, allowed="chain")

    def single(q_d):
        e = variables(4, deg)
        f = chain_drift(e, 4, -c.a1N * e[3] - c.a2N * e[2] - c.a3N * e[1])
        flds = chain_fields(model, us, q_d=q_d, degree=deg)
        g = TaylorPoly.constant(np.array([0, 0, 0, 1.0]), 4, deg)
        return design_game(f, [g], flds, stack([5 * e[0], e[1]]), r=1e-3, gamma=3.0, degree=deg)

    dec = [single(q) for q in q_ds]
    # Coupled: 8 states, each link's fields re-expressed in its own block of variables.
    E = variables(8, deg)
    rows = []
    for o in (0, 4):
        rows += [
            E[o + 1],
            E[o + 2],
            E[o + 3],
            -c.a1N * E[o + 3] - c.a2N * E[o + 2] - c.a3N * E[o + 1],
        ]
    f = stack(rows)
    fields = []
    for o, q_d in zip((0, 4), q_ds, strict=True):
        x = [E[o] + q_d, E[o + 1], E[o + 2], E[o + 3]]
        for fl in chain_fields(model, us, q_d=q_d, degree=deg):
            # Rebuild the field on the stacked variables by composing the single-link
            # polynomial: evaluate its monomials with x -> block o (exact).
            d = _compose(fl.column[3], x, q_d)
            col = [0.0] * 8
            col[o + 3] = d
            fields.append(DisturbanceField(fl.param, stack(col), o + 3))
    g = [TaylorPoly.constant(np.eye(8)[3], 8, deg), TaylorPoly.constant(np.eye(8)[7], 8, deg)]
    h = stack([5 * E[0], E[1], 5 * E[4], E[5]])
    cpl = design_game(f, g, fields, h, r=1e-3, gamma=3.0, degree=deg)  # cost: bench hji
    pts = np.random.default_rng(1).uniform(-0.3, 0.3, (10, 8))
    for p in pts:
        want = [dec[0].law(p[:4])[0], dec[1].law(p[4:])[0]]
        # Same polynomial equations, solved on 4 vs 8 states: round-off of the Schur solves.
        np.testing.assert_allclose(cpl.law(p), want, rtol=1e-7, atol=1e-7)


def _compose(poly: TaylorPoly, x: list[TaylorPoly], q_d: float) -> TaylorPoly:
    """Substitute the 4 variables of a polynomial by the polynomials x (minus q_d on x1)."""
    out = 0.0 * x[1]
    args = [x[0] - q_d, x[1], x[2], x[3]]
    for alpha, coef in poly.to_monomials()[0].items():
        term = TaylorPoly.constant(coef, x[1].n_vars, x[1].degree)
        for var, a in enumerate(alpha):
            if a:
                term = term * args[var] ** a
        out = out + term
    return out


def test_polynomial_law_matches_solution(sec6):
    ctrl = FLHinfController(sec6, {}, 0.001)
    (d,) = ctrl.design_for(np.array([math.radians(150)]))
    pts = np.random.default_rng(2).uniform(-0.5, 0.5, (20, ctrl.n_state))
    # Same polynomial, monomial vs Kronecker evaluation: round-off only.
    np.testing.assert_allclose(
        [d.law(p)[0] for p in pts], d.solution.control(pts)[:, 0], rtol=1e-10, atol=1e-8
    )


def test_infeasible_gamma_is_reported(sec6):
    ctrl = FLHinfController(sec6, {"gamma": 0.01}, 0.001)
    with pytest.raises(InfeasibleError, match=r"gamma=0.01 .*raise gamma"):
        ctrl.design_for(np.array([1.0]))


def test_info_is_compact_json(sec6):
    ctrl = FLHinfController(sec6, {"design_targets_deg": [[90], [180]]}, 0.001)
    info = ctrl.info()
    text = json.dumps(info)
    assert len(text) < 20000
    d = info["designs"][0]
    assert {"P", "linear_gain", "closed_loop_poles", "fields", "gammas", "degree"} <= set(d)
    assert all(p[0] < 0 for p in d["closed_loop_poles"])
    assert [f["name"] for f in d["fields"]][:2] == ["a1N", "a2N"]


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (
            {"linearization": "flat"},
            r"fl_hinf.linearization: expected one of auto, exact, paper, got 'flat'",
        ),
        ({"degree": 1}, r"fl_hinf.degree: expected an integer from 2 to 8, got 1"),
        ({"gamma": [1, -1]}, r"fl_hinf.gamma\[1\]: expected a positive number, got -1"),
        ({"drift": "none"}, r"fl_hinf.drift: expected one of f_L, chain"),
        ({"uncertain": ["a1N", "zz"]}, r"uncertain\[1\]"),
    ],
)
def test_bad_settings(kw, match):
    with pytest.raises(ParameterError, match=match):
        FLHinfSettings(**kw)


_GAME_NUMBERS = ("r", "design_grid_deg", "integral_limit", "integral_band_deg")


@pytest.mark.parametrize("law", [FLHinfSettings, NLHinfSettings])
@pytest.mark.parametrize("bad", [True, "1", None, math.nan, math.inf])
def test_game_numbers_that_are_no_numbers_name_the_setting(law, bad):
    name = law.law
    for key in _GAME_NUMBERS + ("gamma",):
        with pytest.raises(ParameterError, match=rf"^{name}.{key}: expected a finite number > 0"):
            law(**{key: bad})
    for key in ("q1", "q2", "q6"):
        with pytest.raises(ParameterError, match=rf"^{name}.{key}: expected a finite number >= 0"):
            law(**{key: bad})
    with pytest.raises(ParameterError, match=rf"^{name}.gamma\[1\]: expected a finite number"):
        law(gamma=[1, bad])


@pytest.mark.parametrize("law", [FLHinfSettings, NLHinfSettings])
def test_game_numbers_out_of_range_name_the_setting(law):
    name = law.law
    for key in _GAME_NUMBERS + ("gamma",):
        with pytest.raises(ParameterError, match=rf"^{name}.{key}: expected a positive number"):
            law(**{key: 0})
    for key in ("q1", "q2", "q6"):
        with pytest.raises(ParameterError, match=rf"^{name}.{key}: expected a number >= 0, got -1"):
            law(**{key: -1})
    with pytest.raises(ParameterError, match=rf"^{name}.gamma: expected a finite number > 0 or"):
        law(gamma=[])


def test_nl_bad_settings():
    with pytest.raises(ParameterError, match="coefficient of the paper's linearized chain"):
        NLHinfSettings(uncertain=["a1N"])


# ------------------------------------------------------------------------------------------
# The paper's claims


def test_fl_hinf_settles_by_5s_without_overshoot(sec6):
    """Paper Fig. 5: the proposal settles by t = 5 s (2 % band) at 90°, 120° and 180°, nominal,
    no disturbance; and (issue 11) no step overshoots by more than 10 %."""
    targets = (90, 120, 180)
    ctrl = FLHinfController(sec6, {}, 0.001)
    sim = BatchSimulator([sec6] * len(targets))
    refs = [StepReference((math.radians(t),)) for t in targets]
    for t, res in zip(targets, sim.run([ctrl] * 3, refs, duration_s=7.0), strict=True):
        assert res.status is RunStatus.COMPLETED
        q = res.q_link[:, 0]
        ts = settling_time(res.t, q, q[0], math.radians(t))
        assert ts is not None and ts < 5.0, (t, ts)
        assert overshoot_pct(q, q[0], math.radians(t)) < 10.0, t


@pytest.mark.parametrize("w", [-1.0, 1.0])
def test_bounded_at_the_uncertainty_extremes(sec6, w):
    """Every toleranced physical parameter at P0(1 + α w) (eq. 28, Tables I–II), at once."""
    us = parse_uncertain(list(TOLERANCES), allowed="chain")
    factors = {
        u.name: (1 + u.alpha * w) if u.form == "multiply" else 1 / (1 + u.alpha * w) for u in us
    }
    plant = sec6.scaled(factors)
    ctrl = FLHinfController(sec6, {"uncertain": list(TOLERANCES)}, 0.001)
    res = _step(plant, ctrl, 150, duration_s=6.0)
    assert res.status is RunStatus.COMPLETED
    err = np.abs(res.q_link[-500:, 0] - math.radians(150))
    # Bounded and near the target: within 5 % of the step over the last 0.5 s.
    assert err.max() < 0.05 * math.radians(150), np.degrees(err.max())


@pytest.mark.parametrize("w", [-1.0, 1.0])
def test_bounded_with_table_iii_extremes_on_the_plant(sec6, w):
    """The paper's uncertain set (Table III) mapped onto the plant: m l (b-terms) and J at ±."""
    # b1N, b3N ∝ m g lc; a-terms ∝ 1/J (Bm/J) and 1/I: perturb m by β1 and J by α1 together.
    plant = sec6.scaled({"link.mass": 1 + 0.12 * w, "motor.inertia": 1 / (1 + 0.12 * w)})
    ctrl = FLHinfController(sec6, {}, 0.001)
    res = _step(plant, ctrl, 120, duration_s=6.0)
    assert res.status is RunStatus.COMPLETED
    assert np.all(np.isfinite(res.voltage))
    assert np.abs(res.q_link[-1, 0] - math.radians(120)) < 0.05 * math.radians(120)


def test_nl_hinf_near_expansion_point_is_its_linear_design(sec6):
    """Small step about the design point: degree 4 and degree 2 laws give nearly the same run."""
    out = []
    for deg in (2, 4):
        ctrl = NLHinfController(sec6, {"degree": deg}, 0.001)
        res = _step(sec6, ctrl, 90, duration_s=4.0, initial_deg=88)
        out.append(res.q_link[:, 0])
    # 2° step: the higher-order terms act at O(e²) ~ (0.035 rad)² relative: 2 % of the step.
    assert np.max(np.abs(out[0] - out[1])) < 0.02 * math.radians(2)


def test_nl_hinf_degree4_law_differs_from_degree2_at_second_order(sec6):
    """Companion of the test above: the degree-4 law's extra terms are really there.

    Both designs share the Riccati solution, so the laws agree at O(e); the degree-4 law adds
    its degree 2 and 3 terms (eq. 37–39), so along rays e = s v the difference of the two
    controllers' voltages is non-zero and falls like s² (slope 2). A degree-4 law whose
    higher terms were dropped would give a difference of 0 (round-off).
    """
    q_d = math.radians(90)  # on the design grid (design_grid_deg 0.5)
    ctrls = [NLHinfController(sec6, {"degree": deg}, 0.001) for deg in (2, 4)]
    d2, d4 = (c.design_for(q_d) for c in ctrls)
    # O(e): the same Riccati problem, solved by the same code (identical up to round-off).
    np.testing.assert_allclose(d4.gain, d2.gain, rtol=1e-12, atol=0)
    ref = ReferenceSample(np.array([q_d]), np.zeros((0, 1)))
    th_d = ctrls[0].model.static_theta(q_d)
    rng = np.random.default_rng(5)
    scales = np.geomspace(0.005, 0.04, 4)
    for _ in range(4):
        v = rng.normal(size=4)
        v /= np.linalg.norm(v)
        diff, lin = [], []
        for s in scales:
            e = s * v
            meas = Measurement(
                0.0, np.array([q_d + e[0]]), np.array([e[1]]), np.array([th_d + e[2]]),
                np.array([e[3]]),
            )  # fmt: skip
            u = []
            for c in ctrls:
                c.reset()  # integral state 0: the same e for both laws
                u.append(float(c(meas, ref)[0]))
            # Holding voltage and friction feed-forward are the same for both: they cancel.
            diff.append(abs(u[1] - u[0]))
            lin.append(abs(float(d2.law(np.append(e, 0.0))[0])))
        # Non-zero: measured 8e-6 .. 5e-5 V at s = 0.005, against round-off of voltages of
        # ~5 V (V_hold(90°) = 5.1 V: ~1e-15 V); 1e-9 V is far from both.
        assert min(diff) > 1e-9, diff
        # Second order: measured slopes 1.998-2.001 on these rays; ±0.2 separates it from 1
        # (a different linear gain) and from 3 (no quadratic term).
        slope = np.polyfit(np.log(scales), np.log(diff), 1)[0]
        assert slope == pytest.approx(2.0, abs=0.2), (slope, diff)
        # Agreeing at O(e): at s = 0.005 the difference is a small fraction of the linear
        # law (measured <= 5e-4 of it; 1e-2 leaves room).
        assert diff[0] < 0.01 * lin[0], (diff, lin)


def test_nl_hinf_degrades_far_from_expansion_point(sec6):
    """Paper Fig. 5–6: at 180° the comparator overshoots more than the proposal; at 90° it lags.

    Measured with the defaults (docs/design.md, section 'Integral action'): overshoot at 180°
    3.1 % (nl_hinf) vs 1.6 % (fl_hinf); settling at 90° 3.2 s vs 2.4 s. The comparator's peak
    voltage and voltage variation are *smaller* than the proposal's here (the paper claims
    larger): not asserted. Margins: the overshoots differ by ~1.4 points, the settling times by
    ~0.8 s; the simulation is deterministic.
    """
    out = {}
    for name, cls in (("fl", FLHinfController), ("nl", NLHinfController)):
        for deg in (90, 180):
            res = _step(sec6, cls(sec6, {}, 0.001), deg, duration_s=6.0)
            assert res.status is RunStatus.COMPLETED
            q = res.q_link[:, 0]
            tgt = math.radians(deg)
            out[name, deg] = (settling_time(res.t, q, q[0], tgt), overshoot_pct(q, q[0], tgt))
    assert out["nl", 180][1] > out["fl", 180][1] + 0.5
    assert out["nl", 90][0] > out["fl", 90][0] + 0.3


@pytest.mark.slow
def test_two_links_decoupled_and_coupled():
    p = preset("paper_sec6", n_links=2)
    for coupled in (False, True):
        ctrl = FLHinfController(p, {"linearization": "exact", "coupled": coupled}, 0.001)
        res = simulate(p, ctrl, StepReference((math.radians(60), math.radians(30))), duration_s=4.0)
        assert res.status is RunStatus.COMPLETED
        assert np.all(np.abs(res.q_link[-1] - np.radians([60, 30])) < math.radians(3))


def test_n_link_fields_match_the_exact_single_link_fields():
    """The n-link (finite-difference, affine) fields reduce to the exact chain fields for one link.

    D = 0 so that the paper's chain is the exact linearization and both describe the same
    last row (eq. 31); the jet method is forced on one link.
    """
    p = preset("paper_sec6").with_values({"joint.damping": 0.0, "friction.coulomb": 0.0})
    names = ["link.mass", "motor.inertia"]
    q_d = 1.0
    lin = chain_fields_fd(p, parse_uncertain(names, allowed="chain"), np.array([q_d]))[0]
    exact = chain_fields(
        SingleLinkFJR.from_params(p),
        parse_uncertain(names, allowed="chain"),
        q_d=q_d,
        degree=2,
        params=p,
    )
    for (_u, d0, dd), fld in zip(lin, exact, strict=True):
        mono = fld.column[3].to_monomials()[0]
        want0 = mono.get((0, 0, 0, 0), 0.0)
        want1 = [mono.get(tuple(int(i == k) for i in range(4)), 0.0) for k in range(4)]
        # ChainJet's jets are finite differences (~1e-9 relative) differentiated once more
        # here with a 1e-4 step: ~1e-5 absolute on coefficients of O(1).
        np.testing.assert_allclose(d0, want0, atol=1e-6)
        np.testing.assert_allclose(dd[:, 0], want1, atol=2e-5)


def test_three_link_coupled_degree4_design_is_a_stabilising_hji_solution():
    # (its cost, ~0.3 s on 2 shared cores, is the HJI benchmark's business, not a test's)
    p = preset("paper_sec6", n_links=3)
    ctrl = FLHinfController(p, {"coupled": True}, 0.001)
    (d,) = ctrl.design_for(np.radians([60, 30, 20]))
    assert d.solution.game.n == 12 and d.solution.degree == 4
    assert np.all(d.solution.closed_loop_eigenvalues.real < 0)
    # the degree-4 value function solves the HJI to its Taylor order: along a direction the
    # residual starts at degree 5, so doubling x multiplies it by ≈ 2⁵ = 32 (measured 31.6,
    # 30.6 from 1e-2 to 4e-2; a wrong degree-3 or -4 term would give 8 or 16)
    x = np.random.default_rng(3).uniform(-1e-2, 1e-2, 12)
    r1, r2 = (abs(float(np.atleast_1d(d.solution.residual(s * x))[0])) for s in (1.0, 2.0))
    assert 24.0 < r2 / r1 < 40.0


def test_per_channel_gamma(sec6):
    """Per-channel γ_j is the game with Bw_j / γ_j and γ = 1 (eq. 35: Σ_j Bw_j Bw_jᵀ / γ_j²)."""
    names = ["a1N", "b1N", "w7"]
    gammas = [10.0, 0.6, 3.0]
    ctrl = FLHinfController(sec6, {"uncertain": names, "gamma": gammas, "degree": 2}, 0.001)
    q_d = math.radians(60)  # on the design grid (design_grid_deg 0.5)
    (d,) = ctrl.design_for(np.array([q_d]))
    # Independent, as in test_degree2_is_the_linear_hinf_design: A with the paper's f_L
    # (eq. 46) + integrator, C = diag weights, B = e4, Bw the constant parts of the Table IV
    # fields at q_d (d1 = −a1N α1 x4 has none; d4 = −b1N β1 sin q_d; d7 = c1 β4).
    c = SingleLinkFJR.from_params(sec6).paper_coefficients()
    s = ctrl.settings
    A = np.zeros((5, 5))
    A[0, 1] = A[1, 2] = A[2, 3] = 1.0
    A[3, 1:4] = [-c.a3N, -c.a2N, -c.a1N]
    A[4, 0] = 1.0
    B = np.eye(5)[:, [3]]
    C = np.zeros((3, 5))
    C[0, 0], C[1, 1], C[2, 4] = s.q1, s.q2, s.q6
    bw = np.zeros((5, 3))
    bw[3, 1] = -c.b1N * 0.12 * math.sin(q_d)
    bw[3, 2] = c.c1 * 0.23
    r = np.array([[s.r]])
    ref = hinf_care(A, B, C, gamma=1.0, r=r, bw=bw / np.array(gammas))
    # Same Riccati problem, written two ways: round-off of a 5x5 Hamiltonian (1e-9 rel).
    tol = 1e-8 * np.abs(ref.gain).max()
    np.testing.assert_allclose(d.gain, -ref.gain, rtol=1e-8, atol=tol)
    # The check can fail: a design with γ[0] (or the largest γ) on every channel has a gain
    # that differs from the per-channel one by far more than the tolerance (measured 2 %).
    for common in (gammas[0], max(gammas)):
        other = hinf_care(A, B, C, gamma=common, r=r, bw=bw)
        assert np.abs(other.gain - ref.gain).max() > 1e4 * tol
    assert d.to_meta()["gammas"] == gammas
    with pytest.raises(ParameterError, match=r"fl_hinf.gamma: expected one number or one per"):
        FLHinfController(sec6, {"uncertain": names, "gamma": [10, 20]}, 0.001)


# ------------------------------------------------------------------------------------------
# Exact polynomial fields (n links: the chain's series; one link: the flat chain)


def _n_link_ctrl(damping):
    p = preset("paper_sec6", n_links=2).with_values({"friction.coulomb": 0.0})
    if damping is not None:
        p = p.with_values({"joint.damping": damping})
    return p, FLHinfController(p, {"linearization": "exact"}, 0.001)


@pytest.mark.parametrize("damping", [None, 0.0], ids=["D>0 (r=3)", "D=0 (r=4)"])
def test_n_link_exact_fields_extend_the_finite_difference_fields(damping):
    """The exact series' constant and linear terms are the affine finite-difference fields
    (ChainJets of perturbed models, Newton, central differences), and the whole series matches
    those numerics along a ray to O(|z|^(degree+1)).
    """
    from fjr_mj.controllers.uncertainty import chain_n_fields

    p, ctrl = _n_link_ctrl(damping)
    n, r = 2, ctrl.order
    q_d = np.radians([60.0, 30.0])
    index = [[l_ * r + k for l_ in range(n)] for k in range(r)]
    polys = chain_n_fields(p, ctrl.uncertain, q_d=q_d, order=r, index=index, n_vars=r * n, degree=3)
    lin = chain_fields_fd(p, ctrl.uncertain, q_d)
    for i in range(n):
        for j, (_u, d0, dd) in enumerate(lin[i]):
            mono = polys[j][i].to_monomials()[0]
            got0 = mono.get((0,) * (r * n), 0.0)
            unit = [[tuple(int(v == l_ * r + k) for v in range(r * n)) for l_ in range(n)]
                    for k in range(r)]  # fmt: skip
            got1 = np.array([[mono.get(t, 0.0) for t in row] for row in unit])
            # Finite differences of ChainJet (~1e-9) with a 1e-4 step: measured deviations
            # 2.4e-9 / 5e-9 (constant) and 9e-7 / 2.6e-6 relative (gradient).
            np.testing.assert_allclose(got0, d0, rtol=0, atol=1e-7)
            np.testing.assert_allclose(got1, dd, rtol=0, atol=2e-5 * max(1.0, np.abs(dd).max()))
    d_of = chain_field_values(p, ctrl.uncertain, q_d)
    ray = np.array([[1.0, -0.5], [2.0, 1.0], [-5.0, 3.0], [10.0, -8.0]])[:r]
    radii = 0.4 * 2.0 ** -np.arange(4)
    errs = []
    for rad in radii:
        y = rad * ray
        got = np.array([[pl[i](y.T.reshape(-1))[0] for i in range(n)] for pl in polys])
        y[0] += q_d
        errs.append(np.abs(got - d_of(y)).max())
    slope = np.polyfit(np.log(radii), np.log(errs), 1)[0]
    # Measured: 3.92 (D > 0), 4.01 (D = 0); errors 7e-2 / 2e-1 at r = 0.4 on fields of 6 / 4.
    assert slope == pytest.approx(4.0, abs=0.4), errs


def test_one_link_series_fields_are_the_paper_chain_fields_for_d0(sec6):
    """n-link machinery on one link with D = 0: the paper's eq. 43 fields, exactly."""
    from fjr_mj.controllers.uncertainty import chain_n_fields

    p = sec6.with_values({"joint.damping": 0.0, "friction.coulomb": 0.0})
    us = parse_uncertain(["link.mass", "motor.inertia", "link.inertia"], allowed="chain")
    q_d = 2.0
    index = [[k] for k in range(4)]
    got = chain_n_fields(p, us, q_d=np.array([q_d]), order=4, index=index, n_vars=4, degree=5)
    # Default voltage V0 = −(f_L + f_NL)/g: A a chain of integrators, as for n links.
    want = chain_fields(SingleLinkFJR.from_params(p), us, q_d=q_d, degree=5, params=p)
    for g, w in zip(got, want, strict=True):
        # Two derivations of one polynomial (coefficients up to ~1e3): round-off only.
        np.testing.assert_allclose(g[0].coef, w.column[3].coef, rtol=1e-10, atol=1e-9)


def test_exact_single_link_uses_the_flat_fields_for_physical_names(sec6):
    """fl_hinf exact (one link, D > 0): physical fields from the flat chain, others the paper's."""
    from fjr_mj.controllers.uncertainty import flat_chain_fields

    names = ["link.mass", "a1N"]
    ctrl = FLHinfController(sec6, {"linearization": "exact", "uncertain": names}, 0.001)
    q_d = 120 * math.radians(0.5)  # on the design grid (design_grid_deg 0.5)
    (d,) = ctrl.design_for(np.array([q_d]))
    assert "flat chain" in d.info["fields_model"]
    model = SingleLinkFJR.from_params(sec6)
    c = model.paper_coefficients()
    e = variables(5, 4)
    f_l = -c.a1N * e[3] - c.a2N * e[2] - c.a3N * e[1]
    want = flat_chain_fields(
        model, parse_uncertain(names, allowed="chain"), q_d=q_d, n_state=5, degree=4,
        kept_drift=f_l, params=sec6,
    )  # fmt: skip
    np.testing.assert_allclose(d.fields[0].column.coef, want[0].column.coef, atol=1e-10)
    paper = chain_fields(model, parse_uncertain(["link.mass"], allowed="chain"), q_d=q_d,
                         n_state=5, degree=4, params=sec6)  # fmt: skip
    # D = 1.2: the exact field differs from the paper chain's on the flat jet (the old model).
    assert np.abs(d.fields[0].column.coef - paper[0].column.coef).max() > 1e-3


def test_coupled_fields_above_degree_minus_two_do_not_change_the_law(monkeypatch):
    """The coupled design builds its fields to degree − 2: the HJI never sees higher terms."""
    import fjr_mj.controllers.fl_hinf as fl_hinf

    p = preset("paper_sec6", n_links=2)
    q_d = np.radians([60.0, 30.0])
    laws = []
    for drop in (2, 0):
        monkeypatch.setattr(fl_hinf, "_COUPLED_FIELD_DROP", drop)
        ctrl = FLHinfController(p, {"coupled": True}, 0.001)
        (d,) = ctrl.design_for(q_d)
        laws.append(d.law)
    assert laws[0].exps.tolist() == laws[1].exps.tolist()
    # Same equations, different round-off of the (unused) higher terms' bookkeeping.
    np.testing.assert_allclose(laws[0].coef, laws[1].coef, rtol=1e-9, atol=1e-9)

"""The analytic chain dynamics and the batched ChainJet, against MuJoCo and independent series.

References, each independent of :mod:`fjr_mj.controllers.chain_dynamics`:

- MuJoCo: ``mj_fullM`` and ``mj_inverse`` of the nominal MjModel (every body, rotors included),
  through the finite-difference ChainJet the controllers used before (tests/_chain_jet_fd.py).
- The polynomial chain of :mod:`fjr_mj.controllers.chain` (nested-list sums, TaylorPoly sin
  and cos), evaluated on a jet q(t) as a univariate truncated series: its coefficients are the
  exact derivatives of T along the jet (that module leaves the 1e-9 kg rotors out, so the
  comparison builds the chain without them).
- The old stencils' own convergence: their error against the exact derivatives falls as h⁴.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from _chain_jet_fd import FiniteDifferenceChainJet

from fjr_mj import model as mjcf
from fjr_mj.controllers import chain_dynamics as cd
from fjr_mj.controllers.chain import link_torque_poly
from fjr_mj.controllers.feedback_linearization import ChainJet
from fjr_mj.controllers.polynomial import variables
from fjr_mj.params import LinkParams, RobotParams, preset

LINKS = list(range(1, 8))


def _chain(n: int, damping: float | None = None, *, varied: bool = True) -> RobotParams:
    """paper_table on n links, each link different (mass, COM, length, inertia, fv) when
    ``varied``, so that no symmetry of equal links hides an index error."""
    p = preset("paper_table", n)
    if varied:
        links = tuple(
            LinkParams(
                mass=0.12 * (1 + 0.3 * i),
                com=0.3 + 0.05 * i,
                length=0.5 - 0.03 * i,
                inertia=0.12 * (1 + 0.3 * i) * (0.3 + 0.05 * i) ** 2 + 0.01 * (1 + i),
                viscous=1.53 - 0.1 * i,
            )
            for i in range(n)
        )
        p = replace(p, links=links)
    if damping is not None:
        p = replace(p, joints=tuple(replace(j, damping=damping) for j in p.joints))
    return p


def _states(n: int, m: int, seed: int) -> list[np.ndarray]:
    """m random states (q, q', θ, θ'), (m, n) each: angles over ±π, rates of a few rad/s."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-math.pi, math.pi, (m, n))
    return [q, rng.normal(0, 2.0, (m, n)), q + rng.normal(0, 0.3, (m, n)), rng.normal(0, 3, (m, n))]


def _rel(got: np.ndarray, want: np.ndarray) -> float:
    """Largest error per row relative to that row's largest |entry| (entries near 0, such as
    off-diagonal terms at right angles, have no meaningful relative error of their own)."""
    axes = tuple(range(1, want.ndim))
    scale = np.max(np.abs(want), axis=axes, keepdims=True)
    return float(np.max(np.abs(got - want) / scale))


def test_the_mjcf_constants_are_those_of_the_model_module() -> None:
    assert cd.ROTOR_MASS == mjcf.ROTOR_MASS
    assert cd.ROTOR_INERTIA == mjcf.ROTOR_INERTIA
    assert cd.LINK_INERTIA_MIN == mjcf.LINK_INERTIA_MIN


@pytest.mark.parametrize("n", LINKS)
def test_mass_matrix_and_torque_match_mujoco(n: int) -> None:
    """M(q) against mj_fullM and T(q, q', q'') against mj_inverse at random states: 1e-12 of
    the largest entry (both are double sums of a few dozen terms of size ≤ 1: round-off
    ~1e-15; a missing body, the 1e-9 kg rotors included, would show at ≥ 1e-9)."""
    p = _chain(n)
    ref = FiniteDifferenceChainJet(p)
    dyn = cd.ChainDynamics.from_params(p)
    q, dq, ddq, _ = _states(n, 6, seed=n)
    m_mj = np.array([ref.mass_matrix(q[i]) for i in range(6)])
    t_mj = np.array([ref.link_torque(q[i], dq[i], ddq[i]) for i in range(6)])
    assert _rel(dyn.mass_matrix(q), m_mj) < 1e-12
    assert _rel(dyn.torque(q, dq, ddq), t_mj) < 1e-12
    # and the bodies do matter at that level: without the rotors the error is ~1e-9 or more
    bare = cd.ChainDynamics.from_params(p, rotor_mass=0.0, rotor_inertia=0.0)
    if n > 1:
        assert _rel(bare.mass_matrix(q), m_mj) > 1e-10


def _poly_series(p: RobotParams, jet: list[np.ndarray], degree: int) -> np.ndarray:
    """Taylor coefficients 0..degree of T(t) from chain.link_torque_poly along the polynomial
    q(t) = Σ jet[k] t^k / k! (one state: jet entries (n,)), (degree + 1, n)."""
    n = p.n_links
    t = variables(1, degree + 2)[0]
    q = [sum(jet[k][i] * t**k / math.factorial(k) for k in range(1, len(jet))) + jet[0][i]
         for i in range(n)]  # fmt: skip
    dq = [qi.diff(0) for qi in q]
    ddq = [v.diff(0) for v in dq]
    out = np.zeros((degree + 1, n))
    for i, ti in enumerate(link_torque_poly(p, q, dq, ddq)):
        for exps, c in ti.to_monomials()[0].items():
            if exps[0] <= degree:
                out[exps[0], i] = c
    return out


@pytest.mark.parametrize("n", [1, 2, 3, 5, 7])
def test_jet_series_matches_the_polynomial_chain(n: int) -> None:
    """JetSeries' coefficients of T along a cubic jet against chain.link_torque_poly's exact
    series (rotors out on both sides): 1e-12 of the largest coefficient of each degree
    (sums of ~n² products, each coefficient built by a different route: round-off)."""
    p = _chain(n)
    dyn = cd.ChainDynamics.from_params(p, rotor_mass=0.0, rotor_inertia=0.0, inertia_floor=0.0)
    rng = np.random.default_rng(10 + n)
    jet = [rng.uniform(-3, 3, (2, n))] + [rng.normal(0, 2, (2, n)) for _ in range(3)]
    ser = dyn.series(jet)
    got = np.array([ser.torque(k) for k in range(3)])  # (3, 2, n)
    for row in range(2):
        want = _poly_series(p, [x[row] for x in jet], 2)
        for k in range(3):
            assert _rel(got[k, row][None], want[k][None]) < 1e-12, (row, k)


@pytest.mark.parametrize("n", LINKS)
def test_closed_forms_match_the_jet_series(n: int) -> None:
    """ChainPoint's hand-expanded degree 1 and 2 against JetSeries' recurrences (eq. C4) on
    the same jet: 1e-12 (round-off of two orders of the same sums)."""
    dyn = cd.ChainDynamics.from_params(_chain(n))
    q, dq, ddq, dddq = _states(n, 8, seed=20 + n)
    pt = dyn.at(q, dq)
    assert _rel(pt.mass_matrix, dyn.series([q, dq]).mass_matrix()) < 1e-14
    assert _rel(pt.bias, dyn.series([q, dq]).torque(0)) < 1e-14
    assert _rel(pt.torque_rate(ddq), dyn.series([q, dq, ddq]).torque(1)) < 1e-12
    want2 = 2.0 * dyn.series([q, dq, ddq, dddq]).torque(2)
    assert _rel(pt.torque_accel(ddq, dddq), want2) < 1e-12


@pytest.mark.parametrize("damping", [1.2, 0.0], ids=["D>0", "D=0"])
@pytest.mark.parametrize("n", LINKS)
def test_chain_jet_matches_todays_jets(n: int, damping: float) -> None:
    """The batched ChainJet against the MuJoCo/finite-difference ChainJet on random states.

    Fields without a stencil (M, β, q, q', q'') agree to 1e-12 relative (measured ≤ 2e-14:
    the old path solved with LAPACK per row, the new one multiplies by M⁻¹). The fields that
    came from stencils (α, and q''' for D = 0) carry the stencils' own error: measured
    1e-12 .. 4e-10 relative for n = 1..7 on these states, bound 2e-9.
    """
    p = _chain(n, damping)
    new, old = ChainJet(p), FiniteDifferenceChainJet(p)
    s = _states(n, 5, seed=30 + n)
    a, b = new.evaluate_batch(*s), old.evaluate_batch(*s)
    assert a.order == b.order == (3 if damping > 0 else 4)
    assert _rel(a.mass_matrix, b.mass_matrix) < 1e-12
    assert _rel(a.beta, b.beta) < 1e-12
    assert _rel(a.jet[:, :3], b.jet[:, :3]) < 1e-12
    assert _rel(a.alpha, b.alpha) < 2e-9
    if a.order == 4:
        assert _rel(a.jet[:, 3], b.jet[:, 3]) < 2e-9


@pytest.mark.parametrize("n", [2, 7])
def test_the_old_stencils_converge_to_the_exact_jets(n: int) -> None:
    """The exact α is the limit of the old stencils: their error falls by 2⁴ = 16 per halved
    step (5-point stencils, O(h⁴)); accepted 10..22 (the next term and round-off)."""
    p = _chain(n, 0.0)
    s = _states(n, 3, seed=40 + n)
    exact = ChainJet(p).evaluate_batch(*s).alpha
    errs = [
        _rel(FiniteDifferenceChainJet(p, step=h).evaluate_batch(*s).alpha, exact)
        for h in (0.08, 0.04)
    ]
    assert 10.0 < errs[0] / errs[1] < 22.0, errs


@pytest.mark.parametrize("damping", [1.2, 0.0], ids=["D>0", "D=0"])
def test_batch_rows_are_the_rows_alone_bit_for_bit(damping: float) -> None:
    """Every field of evaluate_batch on m rows equals evaluate on each row alone, exactly
    (elementwise arithmetic, sums along the last axis, one LAPACK inverse per row)."""
    for n in LINKS:
        cj = ChainJet(_chain(n, damping))
        s = _states(n, 9, seed=50 + n)
        ev = cj.evaluate_batch(*s)
        for i in range(9):
            one = cj.evaluate(*(x[i] for x in s))
            np.testing.assert_array_equal(ev.jet[i], one.jet)
            np.testing.assert_array_equal(ev.alpha[i], one.alpha)
            np.testing.assert_array_equal(ev.beta[i], one.beta)
            np.testing.assert_array_equal(ev.mass_matrix[i], one.mass_matrix)


def test_one_link_is_the_closed_form() -> None:
    """n = 1: M = I + 1e-12 floor effects only, bias = m g lc sin q + fv q' (paper eq. 40),
    dT/dt = m g lc cos q q' + fv q'' + I q''' (q''' = 0 here); 1e-13 relative."""
    p = preset("paper_table", 1)
    lk = p.links[0]
    mgl = lk.mass * p.world.gravity * lk.com
    dyn = cd.ChainDynamics.from_params(p)
    q, dq, ddq, _ = _states(1, 4, seed=60)
    pt = dyn.at(q, dq)
    np.testing.assert_allclose(pt.mass_matrix[:, 0, 0], lk.inertia, rtol=1e-13)
    np.testing.assert_allclose(pt.bias, mgl * np.sin(q) + lk.viscous * dq, rtol=1e-13)
    rate = mgl * np.cos(q) * dq + lk.viscous * ddq
    np.testing.assert_allclose(pt.torque_rate(ddq), rate, rtol=1e-13, atol=1e-13)


def _nlink_monte_carlo(controller: dict, links: int) -> list:
    from fjr_mj.scenario import expand, parse_scenario

    data = {
        "name": "nlink_mc_bits",
        "model": {"links": links, "preset": "paper_sec6"},
        "controllers": [controller],
        "reference": {"type": "step", "target_deg": [[40.0, 20.0, 10.0][:links]]},
        "duration_s": 0.15,
        "monte_carlo": {"samples": 3, "seed": 7},
    }
    return expand(parse_scenario(data, source="<test>"))


@pytest.mark.parametrize(
    ("controller", "links"),
    [({"type": "fl"}, 3), ({"type": "fl_hinf"}, 2)],
    ids=["fl_3_links", "fl_hinf_2_links"],
)
def test_nlink_monte_carlo_rows_are_the_runs_alone_bit_for_bit(controller: dict, links: int):
    """A batched n-link Monte Carlo (one controller over the 3 perturbed plants' rows) gives
    each run exactly what it gives alone (run_one, a batch of one)."""
    from fjr_mj.sweep import ARRAY_NAMES, run_batch, run_one

    specs = _nlink_monte_carlo(controller, links)
    batch = run_batch(specs, nthread=1)
    assert len({s.plant for s in specs}) == 3  # the samples are different plants
    for spec, got in zip(specs, batch, strict=True):
        alone = run_one(spec)
        assert got.status == alone.status == "completed"
        for name in ARRAY_NAMES:
            np.testing.assert_array_equal(getattr(got.result, name), getattr(alone.result, name))

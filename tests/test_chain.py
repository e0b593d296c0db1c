"""The planar chain's closed forms: statics and the exact polynomial link-side dynamics."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_mj.controllers.chain import (
    gravity_torque,
    inertia_constants,
    link_torque_poly,
    mass_matrix_poly,
    solve_series,
)
from fjr_mj.controllers.feedback_linearization import ChainJet
from fjr_mj.controllers.polynomial import variables
from fjr_mj.controllers.uncertainty import chain_polynomials
from fjr_mj.params import preset


@pytest.mark.parametrize("n", [1, 2, 3])
def test_polynomial_dynamics_equal_mujoco(n):
    """M(q) and T(q, q', q'') from the closed forms (floats in) equal mj_fullM / mj_inverse."""
    p = preset("paper_sec6", n_links=n)
    jet = ChainJet(p)
    rng = np.random.default_rng(n)
    for q, dq, ddq in rng.uniform(-2.0, 2.0, (3, 3, n)):
        m = np.array(mass_matrix_poly(p, list(q)), dtype=float)
        t = np.array(link_torque_poly(p, list(q), list(dq), list(ddq)), dtype=float)
        # The MJCF's rotor bodies carry 1e-9 kg (and 1e-12 kg m²) that the closed form leaves
        # out: measured deviations 3e-10..1.5e-9 (M) and 4e-9..1.2e-8 N m (T) for n = 2, 3.
        np.testing.assert_allclose(m, jet.mass_matrix(q), rtol=0, atol=1e-8)
        np.testing.assert_allclose(t, jet.link_torque(q, dq, ddq), rtol=0, atol=5e-8)
        np.testing.assert_allclose(
            np.array(link_torque_poly(p, list(q), [0.0] * n, [0.0] * n), dtype=float),
            gravity_torque(p, q),
            rtol=0,
            atol=1e-12,
        )


def test_inertia_constants_single_link():
    p = preset("paper_sec6")
    c, g = inertia_constants(p)
    lk = p.links[0]
    np.testing.assert_allclose(c, [[lk.inertia]], rtol=1e-15)
    np.testing.assert_allclose(g, [lk.mass * p.world.gravity * lk.com], rtol=1e-15)


def test_solve_series_is_the_inverse_to_the_truncation_degree():
    """x = M(σ)⁻¹ b with M = [[2 + cos σ0, σ1], [σ1, 3]]: M x − b vanishes to degree 6."""
    e = variables(2, 6)
    m = [[2.0 + e[0].cos(), e[1]], [e[1], 3.0 + 0.0 * e[0]]]
    b = [1.0 + e[0], 2.0 - e[1] * e[1]]
    x = solve_series(m, b)
    res = [m[i][0] * x[0] + m[i][1] * x[1] - b[i] for i in range(2)]
    for r_ in res:
        np.testing.assert_allclose(r_.coef, 0.0, atol=1e-14)


def _ray_errors(p, q_d, degree, radii):
    """Max |jet − z| and |α − α_ChainJet| at s(z) along a ray in the output jet z."""
    n = p.n_links
    cj = ChainJet(p)
    r = cj.order
    e = variables(r * n, degree)
    index = [[k * n + l_ for l_ in range(n)] for k in range(r)]
    z = [[e[v] for v in row] for row in index]
    cp = chain_polynomials(p, q_d, z, index)
    alpha = cp.alpha()
    ray = np.array([[1.0, -0.5], [2.0, 1.0], [-5.0, 3.0], [10.0, -8.0]])[:r, :n]
    ej, ea = [], []
    for rad in radii:
        zz = rad * ray
        x = zz.reshape(-1)
        th = np.array([t(x)[0] for t in cp.theta])
        dth = np.array([t(x)[0] for t in cp.dtheta])
        ev = cj.evaluate(q_d + zz[0], zz[1], th, dth)
        want = zz.copy()
        want[0] += q_d
        ej.append(np.abs(ev.jet - want).max())
        ea.append(np.abs(ev.alpha - np.array([a(x)[0] for a in alpha])).max())
    return np.array(ej), np.array(ea)


@pytest.mark.parametrize("damping", [None, 0.0], ids=["D>0 (r=3)", "D=0 (r=4)"])
def test_chain_polynomials_match_chain_jet_at_the_truncation_order(damping):
    """The exact series of the 2-link chain against ChainJet (mj_inverse, finite differences).

    s(z) from the series, then ChainJet's jet at s(z) must be z (the inverse is right) and its
    α the series' α, both to O(|z|^(degree+1)): fitted slope 4 for degree 3. Measured: D > 0
    slopes 3.89 (jet), 3.82 (α), D = 0 3.73, 3.60 (pre-asymptotic at r = 0.4); the ChainJet
    floor (1e-9 kg rotor bodies, finite differences) is ~5e-8 on the jet.
    """
    p = preset("paper_sec6", n_links=2).with_values({"friction.coulomb": 0.0})
    if damping is not None:
        p = p.with_values({"joint.damping": damping})
    radii = 0.4 * 2.0 ** -np.arange(4)
    ej, ea = _ray_errors(p, np.array([1.0, -0.5]), 3, radii)
    for err in (ej, ea):
        slope = np.polyfit(np.log(radii), np.log(err), 1)[0]
        assert slope == pytest.approx(4.0, abs=0.5), err

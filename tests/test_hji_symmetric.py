"""Symmetric (monomial) storage of the Taylor HJI solver against independent references.

References: itertools / exponent lookups for the index maps, dense Kronecker mode products for
the change of variables, the dense Kronecker-sum matrix for the Lie-derivative solve, and the
dense Kronecker-storage solver (tests/hji_dense_reference.py, the solver this one replaced) for
whole solves.
"""

from __future__ import annotations

import math
import sys
from itertools import combinations_with_replacement
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

from fjr_mj.controllers.hji import PolynomialGame, kron_sum_matrix, solve_hji
from fjr_mj.controllers.polynomial import (
    TaylorPoly,
    kron_eval,
    kron_to_monomials,
    monomial_exponents,
    monomials_to_kron,
    variables,
)
from fjr_mj.controllers.riccati import gamma_min
from fjr_mj.controllers.symmetric import (
    MonomialTables,
    PairMatrix,
    basis_values,
    gradient,
    lie_solve,
    mul_sum,
    schur_pairs,
    substitute,
)

sys.path.insert(0, str(Path(__file__).parent))
from hji_dense_reference import solve_hji_dense  # noqa: E402


@pytest.mark.parametrize(("n", "d"), [(1, 5), (2, 5), (3, 4), (5, 3), (4, 5)])
def test_tables_match_exponent_lookups(n: int, d: int) -> None:
    tab = MonomialTables.build(n, d)
    for k in range(d + 1):
        want = list(combinations_with_replacement(range(n), k))
        if tab.tup[k] is not None:  # kept for the degrees that products use (k <= d / 2)
            assert tab.tup[k].tolist() == [list(c) for c in want]
        exps = monomial_exponents(n, k)
        fact = np.array([[math.factorial(int(a)) for a in row] for row in exps]).prod(axis=1)
        np.testing.assert_array_equal(tab.mult[k], math.factorial(k) / fact)  # exact integers
    for m in range(d):
        lookup = {tuple(e): i for i, e in enumerate(monomial_exponents(n, m + 1).tolist())}
        exps = monomial_exponents(n, m)
        for j in range(n):
            up = [lookup[tuple(e + np.eye(n, dtype=int)[j])] for e in exps]
            assert tab.up[m][j].tolist() == up
            assert tab.count[m][j].tolist() == exps[:, j].tolist()


def test_products_gradient_and_basis_match_taylorpoly() -> None:
    n, d = 3, 5
    tab = MonomialTables.build(n, d)
    rng = np.random.default_rng(2)
    p, q = rng.standard_normal((2, tab.size(2))), rng.standard_normal((2, tab.size(3)))
    x = variables(n, d)
    poly = lambda c, k: TaylorPoly.from_kron({k: monomials_to_kron(c, n, k)}, n, d)  # noqa: E731
    want = sum(poly(p[r], 2) * poly(q[r], 3) for r in range(2)).homogeneous(5)[0]
    # sums of a few O(1) products: 1e-13
    np.testing.assert_allclose(mul_sum(tab, p, q, 2, 3), want, rtol=1e-13, atol=1e-13)
    c = rng.standard_normal(tab.size(4))
    g = gradient(tab, c, 4)
    for i in range(n):
        np.testing.assert_allclose(g[i], poly(c, 4).diff(i).homogeneous(3)[0], rtol=1e-14)
    pts = rng.uniform(-1, 1, (7, n))
    np.testing.assert_allclose(
        basis_values(pts, 4) @ c, poly(c, 4)(pts)[:, 0], rtol=1e-13, atol=1e-14
    )
    assert x.n_vars == n


def _mode_products(c: np.ndarray, mat: np.ndarray, n: int, k: int) -> np.ndarray:
    """Monomial coefficients of p(M y) by dense Kronecker mode products (the reference)."""
    t = monomials_to_kron(c, n, k).reshape((n,) * k).astype(complex)
    for _ in range(k):
        t = np.tensordot(t, mat, axes=([0], [0]))  # contracts the oldest mode, appends the new
    flat = t.reshape(-1)
    return kron_to_monomials(flat.real, n, k) + 1j * kron_to_monomials(flat.imag, n, k)


@pytest.mark.parametrize(("n", "k"), [(1, 3), (2, 5), (3, 4), (5, 3), (4, 6)])
def test_substitute_matches_dense_mode_products(n: int, k: int) -> None:
    tab = MonomialTables.build(n, k)
    rng = np.random.default_rng(n + 10 * k)
    c = rng.standard_normal(tab.size(k))
    mat = rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))
    # both are sums of n^k products of O(1) factors: 1e-12 relative to the largest coefficient
    ref = _mode_products(c, mat, n, k)
    np.testing.assert_allclose(substitute(tab, c, mat, k), ref, atol=1e-12 * abs(ref).max())
    # the pairwise (2x2-block) form gives the same as the dense one
    a = rng.standard_normal((n, n)) - 2.0 * np.eye(n)
    t, q, z, zh = schur_pairs(a)
    zd = z.dense()
    np.testing.assert_allclose(q @ zd @ t @ (q @ zd).conj().T, a, atol=1e-12)  # a = U T U^H
    ref = _mode_products(c, zd, n, k)
    np.testing.assert_allclose(substitute(tab, c, z, k), ref, atol=1e-12 * abs(ref).max())
    assert isinstance(zh, PairMatrix)


@pytest.mark.parametrize(("n", "k"), [(1, 4), (2, 4), (3, 3), (3, 5), (4, 4), (6, 3)])
def test_lie_solve_matches_dense_kronecker_sum(n: int, k: int) -> None:
    tab = MonomialTables.build(n, k)
    rng = np.random.default_rng(3 * n + k)
    a = rng.standard_normal((n, n)) - 1.5 * np.eye(n)
    t, _ = sla.schur(a.astype(complex), output="complex")
    r = rng.standard_normal(tab.size(k)) + 1j * rng.standard_normal(tab.size(k))
    w = lie_solve(tab, t, r, k)
    # L_T (v y^[k]) = (kron_sum(T^T) v) y^[k]: apply the dense operator to w's Kronecker form
    v = monomials_to_kron(w.real, n, k) + 1j * monomials_to_kron(w.imag, n, k)
    lw = kron_sum_matrix(t.T, k) @ v
    got = kron_to_monomials(lw.real, n, k) + 1j * kron_to_monomials(lw.imag, n, k)
    # backward-stable triangular solves, cond ~ 10: 1e-12 relative to |r|
    np.testing.assert_allclose(got, r, atol=1e-12 * abs(r).max())


def _stable_game(n: int, seed: int, *, gw: bool, state_dependent: bool) -> PolynomialGame:
    """Dense random game whose closed loop is well conditioned (A ~ -1.5 I + O(1) noise)."""
    rng = np.random.default_rng(seed)
    m = 1 if n < 3 else 2
    a = rng.standard_normal((n, n)) / np.sqrt(n) - 1.5 * np.eye(n)
    b = rng.standard_normal((n, m))
    f = [a, rng.standard_normal((n, n**2)) / n, rng.standard_normal((n, n**3)) / n**1.5]
    g = [b] + ([0.3 * rng.standard_normal((n, n * m))] if state_dependent else [])
    h = [np.eye(n)] + ([0.3 * rng.standard_normal((n, n**2)) / n] if state_dependent else [])
    if not gw:
        return PolynomialGame(f=f, g=g, h=h)
    bw = rng.standard_normal((n, 2))
    gws = [bw] + ([0.3 * rng.standard_normal((n, 2 * n))] if state_dependent else [])
    gstar = gamma_min(a, b, h[0], bw, tol=1e-3).gamma
    return PolynomialGame(f=f, g=g, h=h, gw=gws, gamma=2.0 * gstar)


def _compare_with_dense(game: PolynomialGame, d: int) -> None:
    n = game.n
    P, values, control, dist = solve_hji_dense(game, d)
    sol = solve_hji(game, degree=d)
    np.testing.assert_array_equal(sol.P, P)  # the same Riccati call
    # Both solve the same equations by backward-stable steps; the coefficients of degree k
    # carry ~k products of O(1) factors per step: 1e-10 relative to the largest of the degree.
    for k, (mono, kron) in enumerate(zip(sol.value_monomials, values, strict=True), start=2):
        ref = kron_to_monomials(kron, n, k)
        np.testing.assert_allclose(mono, ref, atol=1e-10 * abs(ref).max(), err_msg=f"V_{k}")
    for j, (mono, kron) in enumerate(zip(sol.control_monomials, control, strict=True), start=1):
        ref = kron_to_monomials(kron, n, j)
        np.testing.assert_allclose(mono, ref, atol=1e-10 * abs(ref).max() + 1e-14)
    for j, (mono, kron) in enumerate(zip(sol.disturbance_monomials, dist, strict=False), start=1):
        ref = kron_to_monomials(kron, n, j)
        np.testing.assert_allclose(mono, ref, atol=1e-10 * abs(ref).max() + 1e-14)


@pytest.mark.parametrize(("n", "d"), [(1, 8), (2, 7), (3, 6), (4, 5), (5, 4), (6, 3), (7, 3)])
def test_solve_matches_dense_solver(n: int, d: int) -> None:
    _compare_with_dense(_stable_game(n, 100 + n, gw=True, state_dependent=True), d)


@pytest.mark.slow
@pytest.mark.parametrize("n", range(1, 8))
def test_solve_matches_dense_solver_all_degrees(n: int) -> None:
    for d in range(2, 9):
        if n**d > 1_000_000:  # the dense reference holds n^d tensors: d <= 8 for n <= 5, 7 above
            break
        _compare_with_dense(_stable_game(n, 200 + n, gw=d % 2 == 0, state_dependent=True), d)


def test_from_taylor_game_equals_kronecker_game() -> None:
    # the same game entered as TaylorPoly (monomial blocks kept as is) and as Kronecker arrays
    n, deg = 4, 5
    kron_game = _stable_game(n, 7, gw=True, state_dependent=True)
    x = variables(n, deg)
    f = TaylorPoly.from_kron({k + 1: F for k, F in enumerate(kron_game.f)}, n, deg)
    h = TaylorPoly.from_kron({k + 1: H for k, H in enumerate(kron_game.h)}, n, deg)

    def cols(terms: list[np.ndarray], m: int) -> list[TaylorPoly]:
        return [
            TaylorPoly.from_kron(
                {a: G.reshape(n, n**a, m)[:, :, c] for a, G in enumerate(terms)}, n, deg
            )
            for c in range(m)
        ]

    game = PolynomialGame.from_taylor(
        f=f, g=cols(list(kron_game.g), kron_game.m), gw=cols(list(kron_game.gw), kron_game.q),
        h=h, gamma=kron_game.gammas,
    )  # fmt: skip
    assert x.n_vars == n and len(game.f) == 3 and len(game.g) == 2
    # the Kronecker views are built on request and equal the symmetrised inputs
    pt = np.full(n, 0.3)
    want = kron_eval(kron_game.f[2], pt, 3)
    np.testing.assert_allclose(kron_eval(game.f[2], pt, 3), want, rtol=1e-13)  # a few roundings
    a, b = solve_hji(game, degree=deg), solve_hji(kron_game, degree=deg)
    for ca, cb in zip(a.value_monomials, b.value_monomials, strict=True):
        # the Kronecker route symmetrises once more (a few roundings): 1e-12 relative
        np.testing.assert_allclose(ca, cb, atol=1e-12 * abs(cb).max())


def test_evaluation_matches_kronecker_and_monomials() -> None:
    game = _stable_game(5, 9, gw=True, state_dependent=True)
    sol = solve_hji(game, degree=5)
    pts = np.random.default_rng(4).uniform(-0.3, 0.3, (9, 5))
    v = sum(kron_eval(c[None, :], pts, k)[:, 0] for k, c in enumerate(sol.value_coefs, 2))
    u = sum(kron_eval(c, pts, j) for j, c in enumerate(sol.control_coefs, 1))
    # monomial sums vs Kronecker contractions of the same coefficients: 1e-12 relative
    np.testing.assert_allclose(sol.value(pts), v, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(sol.control(pts), u, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(sol.value(pts[3]), v[3], rtol=1e-12)
    # gradient = finite difference of value (central, h = 1e-6: O(h^2) ~ 1e-12 + rounding 1e-10)
    e = np.eye(5) * 1e-6
    fd = np.array([(sol.value(pts[0] + e[i]) - sol.value(pts[0] - e[i])) / 2e-6 for i in range(5)])
    np.testing.assert_allclose(sol.gradient(pts[0]), fd, rtol=1e-7, atol=1e-9)


def test_hji_residual_order_at_twelve_states() -> None:
    # a size where the dense reference is costly: the degree-4 solution leaves an O(s^5)
    # residual along a ray, so doubling s multiplies it by ~2^5 (next-order terms: +-20 %)
    game = _stable_game(12, 5, gw=True, state_dependent=False)
    sol = solve_hji(game, degree=4)
    e = np.random.default_rng(1).standard_normal(12)
    e /= np.linalg.norm(e)
    r1, r2 = (abs(sol.residual(s * e)) for s in (0.02, 0.04))
    assert 24.0 < r2 / r1 < 40.0
    # degree 2: the Riccati equation's residual (relative to |P|)
    a, b, c = game.f[0], game.g[0], game.h[0]
    P, bw = sol.P, game.gw[0]
    ric = a.T @ P + P @ a + c.T @ c - P @ (b @ b.T - bw @ bw.T / game.gammas[0] ** 2) @ P
    assert np.abs(ric).max() < 1e-10 * np.abs(P).max()

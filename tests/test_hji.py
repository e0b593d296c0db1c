"""Taylor-series HJI / HJB solver: closed forms, order of accuracy, structure and conventions."""

from __future__ import annotations

import subprocess
import sys
import tracemalloc

import control
import numpy as np
import pytest

from fjr_mj.controllers.hji import (
    PolynomialGame,
    kron_sum_matrix,
    kron_sum_solve,
    solve_hji,
)
from fjr_mj.controllers.polynomial import TaylorPoly, stack, symmetrize, variables
from fjr_mj.controllers.riccati import gamma_min, hinf_care
from fjr_mj.errors import FjrError, InfeasibleError


def _sqrt_series(q: list[float], order: int) -> np.ndarray:
    """Power series of sqrt(q(y)) (q polynomial, q(0) > 0) by matching coefficients of s^2 = q."""
    qq = np.zeros(order + 1)
    qq[: len(q)] = q
    s = np.zeros(order + 1)
    s[0] = np.sqrt(qq[0])
    for j in range(1, order + 1):
        s[j] = (qq[j] - np.dot(s[1:j], s[j - 1 : 0 : -1])) / (2 * s[0])
    return s


def _scalar_closed_form(c: float, order: int) -> np.ndarray:
    """a_j of V'(x)/x = sum_j a_j y^j (y = x^2) for V' = x((1-y) + sqrt((1-y)^2 + c))/c."""
    s = _sqrt_series([1.0 + c, -2.0, 1.0], order)
    lin = np.zeros(order + 1)
    lin[0], lin[1] = 1.0, -1.0
    return (lin + s) / c


def _mono_eval(terms: dict[tuple[int, ...], float], x: np.ndarray) -> float:
    return sum(c * np.prod(x ** np.array(a)) for a, c in terms.items())


def test_import_does_not_load_mujoco() -> None:
    code = (
        "import sys, fjr_mj.controllers.hji; assert 'mujoco' not in sys.modules, 'mujoco imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_sakamoto_van_der_schaft_closed_form_hjb() -> None:
    # x' = x - x^3 + u, h = x, R = 1: V'(x) = x((1-x^2) + sqrt((1-x^2)^2 + 1)).
    game = PolynomialGame(f=[[[1.0]], [[0.0]], [[-1.0]]], g=[[[1.0]]], h=[[[1.0]]])
    sol = solve_hji(game, degree=10)
    a = _scalar_closed_form(1.0, 5)
    mono = sol.monomials()
    for j in range(5):  # V = sum a_j x^(2j+2)/(2j+2); odd powers vanish
        # the coefficients are O(1) sums of a few roundings: 1e-12 relative, 1e-13 absolute
        np.testing.assert_allclose(
            mono["value"][(2 * j + 2,)], a[j] / (2 * j + 2), rtol=1e-12, atol=1e-13
        )
        np.testing.assert_allclose(mono["control"][0][(2 * j + 1,)], -a[j], rtol=1e-12, atol=1e-13)
    for j in range(3, 10, 2):
        np.testing.assert_allclose(mono["value"][(j,)], 0.0, atol=1e-13)
    np.testing.assert_allclose(sol.P, [[1.0 + np.sqrt(2.0)]], rtol=1e-14)


def test_scalar_hinf_closed_form_gamma_2() -> None:
    # x' = x - x^3 + u + w, h = x, R = 1, gamma = 2: V'^2 (1/g^2 - 1)/2 + V' f + x^2/2 = 0
    # -> V' = (f + sqrt(f^2 + c x^2))/c with c = 1 - 1/g^2 = 3/4, i.e. x((1-y)+sqrt((1-y)^2+c))/c.
    gam = 2.0
    c = 1.0 - 1.0 / gam**2
    game = PolynomialGame(
        f=[[[1.0]], [[0.0]], [[-1.0]]], g=[[[1.0]]], gw=[[[1.0]]], h=[[[1.0]]], gamma=gam
    )
    sol = solve_hji(game, degree=10)
    a = _scalar_closed_form(c, 5)
    mono = sol.monomials()
    for j in range(5):
        np.testing.assert_allclose(
            mono["value"][(2 * j + 2,)], a[j] / (2 * j + 2), rtol=1e-12, atol=1e-13
        )
        np.testing.assert_allclose(mono["control"][0][(2 * j + 1,)], -a[j], rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(
            mono["disturbance"][0][(2 * j + 1,)], a[j] / gam**2, rtol=1e-12, atol=1e-13
        )


def _random_game(
    n: int, seed: int, *, gw: bool = False, state_dependent: bool = False, m: int = 1
) -> PolynomialGame:
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((n, n))
    b = rng.standard_normal((n, m))
    r = np.array([[1.5]]) if m == 1 else np.array([[1.5, 0.3], [0.3, 1.0]])
    f = [a, 0.5 * rng.standard_normal((n, n**2)), 0.5 * rng.standard_normal((n, n**3))]
    g = [b] + ([0.3 * rng.standard_normal((n, n * m))] if state_dependent else [])
    h = [np.eye(n)] + ([0.3 * rng.standard_normal((n, n**2))] if state_dependent else [])
    if not gw:
        return PolynomialGame(f=f, g=g, h=h, r=r)
    bw = rng.standard_normal((n, 2))
    gws = [bw] + ([0.3 * rng.standard_normal((n, n * 2))] if state_dependent else [])
    gstar = gamma_min(a, b, h[0], bw, r=r, weights=[1.0, 2.0], tol=1e-3).gamma
    return PolynomialGame(f=f, g=g, h=h, gw=gws, r=r, gamma=2.0 * gstar * np.array([1.0, 2.0]))


def _residual_slope(sol, e: np.ndarray) -> float:
    """log-log slope of |HJI residual(s e)| over the smallest s where it is well above rounding."""
    s = np.geomspace(1e-3, 0.3, 40)
    r = np.abs(sol.residual(s[:, None] * e))
    scale = np.linalg.norm(sol.P) * (np.linalg.norm(sol.game.f[0]) + 1.0) + 1.0
    usable = np.nonzero(r > 1e6 * 1e-16 * s**2 * scale)[0][
        :6
    ]  # 1e6 x the O(eps s^2) rounding floor
    assert usable.size >= 4
    return float(np.polyfit(np.log(s[usable]), np.log(r[usable]), 1)[0])


@pytest.mark.parametrize("n", [2, 3, 4])
def test_residual_order_along_rays(n: int) -> None:
    game = _random_game(n, seed=100 + n, gw=(n == 3))
    dirs = np.random.default_rng(n + 1).standard_normal((5, n))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    for d in range(3, 9):
        sol = solve_hji(game, degree=d)
        # the degree-d solution leaves an O(s^(d+1)) residual.  Median over 5 rays (one ray can hit
        # an accidentally small leading coefficient); the next-order terms and the fit window bias
        # the slope by < 0.1 typically, < 0.3 allowed.
        slope = float(np.median([_residual_slope(sol, e) for e in dirs]))
        assert abs(slope - (d + 1)) < 0.3, (n, d, slope)


def _taylor_game(game: PolynomialGame, deg: int) -> tuple[TaylorPoly, list, list, TaylorPoly]:
    n = game.n
    f = TaylorPoly.from_kron({k + 1: F for k, F in enumerate(game.f)}, n, deg)
    h = TaylorPoly.from_kron({k + 1: H for k, H in enumerate(game.h)}, n, deg)

    def cols(terms, m):
        return [
            TaylorPoly.from_kron(
                {a: G.reshape(n, n**a, m)[:, :, c] for a, G in enumerate(terms)}, n, deg
            )
            for c in range(m)
        ]

    return f, cols(game.g, game.m), cols(game.gw or [], game.q), h


@pytest.mark.parametrize(("with_gw", "m"), [(False, 1), (True, 1), (True, 2)])
def test_symbolic_residual_vanishes_with_state_dependent_inputs(with_gw: bool, m: int) -> None:
    # Independent check in monomial arithmetic: build the HJI polynomial from the exported V with
    # TaylorPoly (V_x by exact differentiation) and check every coefficient of degree <= d is 0.
    d = 5
    game = _random_game(2, seed=7, gw=with_gw, state_dependent=True, m=m)
    sol = solve_hji(game, degree=d)
    n = game.n
    v = TaylorPoly.from_monomials(
        [sol.monomials()["value"]], n, d + 1
    )  # degree d+1: V_x exact to d
    vx = [v.diff(i) for i in range(n)]
    f, g, gw, h = _taylor_game(game, d)
    hji = sum(vx[i] * f[i] for i in range(n)) + 0.5 * sum(h[j] * h[j] for j in range(game.p))
    pu = [sum(vx[i] * g[c][i] for i in range(n)) for c in range(game.m)]
    rinv = np.linalg.inv(game.r)
    hji = hji - 0.5 * sum(rinv[a, b] * pu[a] * pu[b] for a in range(game.m) for b in range(game.m))
    pw = [sum(vx[i] * gw[c][i] for i in range(n)) for c in range(game.q)]
    for c in range(game.q):
        hji = hji + 0.5 / game.gammas[c] ** 2 * pw[c] * pw[c]
    scale = np.abs(v.coef).max()
    # coefficients are sums of O(10^2) products of O(scale) numbers: 1e-11 relative
    np.testing.assert_allclose(hji.coef, 0.0, atol=1e-11 * scale)
    # control / disturbance laws: degree d-1 part of -R^-1 g^T V_x^T and Gamma^-2 gw^T V_x^T
    mono = sol.monomials()
    pt = np.array([0.13, -0.21])
    for c in range(game.m):
        u_c = sum(-rinv[c, b] * pu[b] for b in range(game.m)).truncate(d - 1)
        np.testing.assert_allclose(
            _mono_eval(mono["control"][c], pt), u_c(pt)[0], rtol=1e-11, atol=1e-13
        )
        np.testing.assert_allclose(sol.control(pt)[c], u_c(pt)[0], rtol=1e-11, atol=1e-13)
    for c in range(game.q):
        w_c = (pw[c] / game.gammas[c] ** 2).truncate(d - 1)
        np.testing.assert_allclose(sol.disturbance(pt)[c], w_c(pt)[0], rtol=1e-11, atol=1e-13)
    # gradient agrees with the exact derivative of the exported value
    np.testing.assert_allclose(
        sol.gradient(pt), [vx[i](pt)[0] for i in range(n)], rtol=1e-12, atol=1e-14
    )


@pytest.mark.parametrize(("n", "k"), [(2, 3), (2, 4), (3, 3), (3, 4)])
def test_structured_kron_sum_solve_matches_dense(n: int, k: int) -> None:
    rng = np.random.default_rng(10 * n + k)
    a = rng.standard_normal((n, n)) - 1.5 * np.eye(n)
    dense = kron_sum_matrix(a, k)
    rhs = rng.standard_normal(n**k)
    # backward-stable on both sides, cond(dense) ~ 10: agreement to ~1e-13
    np.testing.assert_allclose(
        kron_sum_solve(a, rhs, k), np.linalg.solve(dense, rhs), rtol=1e-11, atol=1e-12
    )
    rs = symmetrize(rhs, n, k)
    np.testing.assert_allclose(
        kron_sum_solve(a, rs, k, symmetric=True), np.linalg.solve(dense, rs), rtol=1e-11, atol=1e-12
    )


def test_value_coefficients_match_dense_reference_solve() -> None:
    # the degree-3 coefficient from the structured solver equals the dense Kronecker-sum solve of
    # the same equation, with the right-hand side rebuilt independently in monomial arithmetic.
    game = _random_game(3, seed=11, gw=True)
    sol = solve_hji(game, degree=3)
    n = 3
    f, g, gw, h = _taylor_game(game, 3)
    v2 = TaylorPoly.from_kron({2: sol.value_coefs[0][None, :]}, n, 4)
    vx = [v2.diff(i) for i in range(n)]
    rhs = sum(vx[i] * f[i] for i in range(n)) + 0.5 * sum(h[j] * h[j] for j in range(game.p))
    pu = sum(vx[i] * g[0][i] for i in range(n))
    rhs = rhs - 0.5 / game.r[0, 0] * pu * pu
    for c in range(game.q):
        pw = sum(vx[i] * gw[c][i] for i in range(n))
        rhs = rhs + 0.5 / game.gammas[c] ** 2 * pw * pw
    r3 = rhs.to_kron(3)[0]  # degree-3 part without V_3 (its V_3 terms are the linear operator)
    ref = np.linalg.solve(kron_sum_matrix(sol.closed_loop.T, 3), -r3)
    np.testing.assert_allclose(sol.value_coefs[1], ref, rtol=1e-10, atol=1e-12)


def test_permuted_state_gives_permuted_solution() -> None:
    game = _random_game(3, seed=21, gw=True, state_dependent=True)
    n, m, q = game.n, game.m, game.q
    perm = np.eye(n)[[2, 0, 1]]
    pt = perm.T

    def kp(mat: np.ndarray, k: int) -> np.ndarray:
        out = np.eye(1)
        for _ in range(k):
            out = np.kron(out, mat)
        return out

    pgame = PolynomialGame(
        f=[perm @ F @ kp(pt, k + 1) for k, F in enumerate(game.f)],
        g=[perm @ G @ np.kron(kp(pt, k), np.eye(m)) for k, G in enumerate(game.g)],
        gw=[perm @ G @ np.kron(kp(pt, k), np.eye(q)) for k, G in enumerate(game.gw)],
        h=[H @ kp(pt, k + 1) for k, H in enumerate(game.h)],
        r=game.r,
        gamma=game.gammas,
    )
    sol = solve_hji(game, degree=5)
    psol = solve_hji(pgame, degree=5)
    xs = np.random.default_rng(0).uniform(-0.3, 0.3, (6, n))
    # same maths up to rounding of the permuted operations: 1e-11 relative
    np.testing.assert_allclose(psol.value(xs @ perm.T), sol.value(xs), rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(psol.control(xs @ perm.T), sol.control(xs), rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(psol.P, perm @ sol.P @ perm.T, rtol=1e-11, atol=1e-13)


def test_monomials_evaluate_like_value_and_control() -> None:
    game = _random_game(3, seed=31, gw=True, state_dependent=True)
    sol = solve_hji(game, degree=6)
    mono = sol.monomials()
    xs = np.random.default_rng(1).uniform(-0.4, 0.4, (4, 3))
    vals = sol.value(xs)
    ctrl = sol.control(xs)
    assert vals.shape == (4,) and ctrl.shape == (4, 1) and sol.gradient(xs).shape == (4, 3)
    for i, x in enumerate(xs):
        # monomial sums of ~80 terms vs Kronecker contraction: 1e-12 relative
        np.testing.assert_allclose(_mono_eval(mono["value"], x), vals[i], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(
            _mono_eval(mono["control"][0], x), ctrl[i, 0], rtol=1e-12, atol=1e-14
        )
        np.testing.assert_allclose(sol.value(x), vals[i], rtol=1e-14, atol=0)
    # V_2 = 1/2 x'Px
    np.testing.assert_allclose(
        sum(c for a, c in mono["value"].items() if a == (2, 0, 0)), 0.5 * sol.P[0, 0], rtol=1e-14
    )


def test_hjb_degree_two_is_lqr() -> None:
    game = _random_game(4, seed=41)
    sol = solve_hji(game, degree=2)
    a, b, c = game.f[0], game.g[0], game.h[0]
    k_lqr, p_lqr, _ = control.lqr(a, b, c.T @ c, game.r)
    # two backward-stable Riccati solvers on an O(1) problem: 1e-9
    np.testing.assert_allclose(sol.control_coefs[0], -k_lqr, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(sol.P, p_lqr, rtol=1e-9, atol=1e-9)
    x = np.array([0.1, -0.2, 0.3, 0.05])
    np.testing.assert_allclose(sol.control(x), -k_lqr @ x, rtol=1e-9, atol=1e-10)
    assert np.all(sol.closed_loop_eigenvalues.real < 0)


def test_linear_hinf_degree_two_matches_riccati() -> None:
    game = _random_game(3, seed=51, gw=True)
    sol = solve_hji(game, degree=2)
    ric = hinf_care(game.f[0], game.g[0], game.h[0], gamma=game.gammas, r=game.r, bw=game.gw[0])
    np.testing.assert_allclose(sol.P, ric.P, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(
        sol.disturbance_coefs[0], ric.disturbance_gain, rtol=1e-12, atol=1e-13
    )


def test_from_taylor_flexible_joint_link() -> None:
    # single-link flexible-joint robot, x = [q1, q1', q2, q2']:
    # I q1'' = -mgl sin(q1) - k (q1 - q2) + w,  J q2'' = k (q1 - q2) + u
    mgl, inertia, stiff, jm = 2.0, 1.0, 10.0, 0.5
    deg = 5
    x = variables(4, deg)
    f = np.array([[0.0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]]) @ x
    acc1 = (-mgl / inertia) * x[0].sin() - (stiff / inertia) * (x[0] - x[2])
    acc2 = (stiff / jm) * (x[0] - x[2])
    f = (
        f
        + np.array([0.0, 1, 0, 0]).reshape(4, 1) @ acc1
        + np.array([0.0, 0, 0, 1]).reshape(4, 1) @ acc2
    )
    const = lambda v: TaylorPoly.constant(np.array(v, dtype=float), 4, deg)  # noqa: E731
    game = PolynomialGame.from_taylor(
        f=f, g=[const([0, 0, 0, 1 / jm])], gw=[const([0, 1 / inertia, 0, 0])], h=x, gamma=5.0
    )
    # F3 carries the sin(q1) cubic term exactly: +mgl/I/6 x1^3 in row 1
    np.testing.assert_allclose(game.f[2][1, 0], mgl / inertia / 6, rtol=1e-14)
    sol = solve_hji(game, degree=deg)
    pt = np.array([0.02, -0.01, 0.015, 0.01])
    # the degree-5 residual at |x| ~ 3e-2 is O(|x|^6) ~ 1e-9 (times O(10^2) coefficients)
    assert abs(sol.residual(pt)) < 1e-7
    assert abs(sol.residual(pt)) < 1e-3 * abs(solve_hji(game, degree=2).residual(pt))


def test_errors() -> None:
    game = _random_game(2, seed=61)
    with pytest.raises(FjrError):
        solve_hji(game, degree=1)
    with pytest.raises(FjrError):
        PolynomialGame(f=[np.eye(2), np.zeros((2, 3))], g=[np.ones((2, 1))], h=[np.eye(2)])
    with pytest.raises(FjrError):
        PolynomialGame(f=[np.eye(2)], g=[np.ones((3, 1))], h=[np.eye(2)])
    bad = PolynomialGame(f=game.f, g=game.g, h=game.h, gw=[np.ones((2, 1))], gamma=1e-3)
    with pytest.raises(InfeasibleError, match="gamma"):
        solve_hji(bad, degree=3)


def test_benchmark_smoke() -> None:
    from fjr_mj.bench_hji import run_hji_benchmark

    rows = run_hji_benchmark(cases=((2, 3),), repeats=1)
    assert rows[0]["n"] == 2 and rows[0]["degree"] == 3
    assert rows[0]["time_s"] > 0 and rows[0]["peak_mib"] >= 0
    assert abs(rows[0]["residual"]) < 1e-6  # O(|x|^4) at |x| ~ 1.4e-2


def test_memory_stays_a_small_multiple_of_the_coefficients() -> None:
    # n = 12, d = 4: the coefficients have n^4 = 20736 entries (166 kB); a dense Kronecker-sum
    # matrix would need n^8 doubles (3.4 GB); the structured solver keeps a few complex n^4 tensors.
    n, d = 12, 4
    rng = np.random.default_rng(5)
    a = rng.standard_normal((n, n)) / np.sqrt(n) - 1.5 * np.eye(n)
    game = PolynomialGame(
        f=[a, rng.standard_normal((n, n**2)) / n, rng.standard_normal((n, n**3)) / n**1.5],
        g=[rng.standard_normal((n, 2))],
        h=[np.eye(n)],
    )
    solve_hji(game, degree=d)
    tracemalloc.start()
    solve_hji(game, degree=d)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 30 * 8 * n**d  # observed ~7-8x (bench table); 30x leaves room for allocator noise


def test_two_link_flexible_joint_robot_from_taylor() -> None:
    # 2-link FJR x = [q1, q2, dq1, dq2, th1, th2, dth1, dth2] about a gravity-loaded pose, with the
    # configuration-dependent inertia inverted as a power series (adjugate / determinant).
    deg = 6
    x = variables(8, deg)
    q1, q2, dq1, dq2, th1, th2 = (x[i] for i in range(6))
    a1, a2, a3, stiff, jm, off = 2.0, 0.5, 0.8, 10.0, 0.5, 0.3
    m11, m12, m22 = a1 + 2 * a3 * q2.cos(), a2 + a3 * q2.cos(), a2
    inv_det = (m11 * m22 - m12 * m12).reciprocal()
    g1 = 9.81 * (1.5 * (q1 + off).sin() + 0.5 * (q1 + q2 + off).sin()) - 9.81 * 2.0 * np.sin(off)
    g2 = 9.81 * 0.5 * (q1 + q2 + off).sin() - 9.81 * 0.5 * np.sin(off)
    h1 = -a3 * q2.sin() * (2 * dq1 * dq2 + dq2 * dq2)
    h2 = a3 * q2.sin() * dq1 * dq1
    tau1 = stiff * (th1 - q1) - g1 - h1
    tau2 = stiff * (th2 - q2) - g2 - h2
    acc1 = (m22 * tau1 - m12 * tau2) * inv_det
    acc2 = (m11 * tau2 - m12 * tau1) * inv_det
    f = stack(
        [dq1, dq2, acc1, acc2, x[6], x[7], (stiff / jm) * (q1 - th1), (stiff / jm) * (q2 - th2)]
    )
    col = lambda i, v: TaylorPoly.constant(np.eye(8)[i] * v, 8, deg)  # noqa: E731
    game = PolynomialGame.from_taylor(
        f=f, g=[col(6, 1 / jm), col(7, 1 / jm)], gw=[col(2, 1.0)], h=x, gamma=20.0
    )
    sol = solve_hji(game, degree=deg)
    r1, r2 = (abs(sol.residual(np.full(8, s))) for s in (0.01, 0.02))
    # O(s^7) residual: log2 of the ratio is 7 up to the next-order terms (< 0.3 at these radii)
    assert abs(np.log2(r2 / r1) - (deg + 1)) < 0.3

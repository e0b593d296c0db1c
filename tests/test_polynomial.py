"""Polynomial algebra: Kronecker form, monomial conversions and exact truncated Taylor series."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from fjr_mj.controllers.polynomial import (
    TaylorPoly,
    kron_eval,
    kron_jacobian,
    kron_power,
    kron_product,
    kron_to_monomials,
    monomial_exponents,
    monomials_to_kron,
    stack,
    symmetrize,
    variables,
)
from fjr_mj.errors import FjrError

# Tolerances: pure coefficient arithmetic (a few roundings of O(1) numbers) is
# compared at rtol/atol 1e-13..1e-12, i.e. ~100 ulp of the magnitudes involved.
EXACT = {"rtol": 1e-12, "atol": 1e-13}


def _brute_symmetrize(c: np.ndarray, n: int, k: int) -> np.ndarray:
    t = c.reshape((c.shape[0],) + (n,) * k)
    acc = np.zeros_like(t)
    for perm in itertools.permutations(range(k)):
        acc += np.transpose(t, (0,) + tuple(p + 1 for p in perm))
    return (acc / math.factorial(k)).reshape(c.shape)


def test_kron_power_matches_np_kron() -> None:
    rng = np.random.default_rng(0)
    x = rng.standard_normal(3)
    expected = np.kron(x, np.kron(x, x))
    np.testing.assert_allclose(kron_power(x, 3), expected, **EXACT)
    batch = rng.standard_normal((4, 3))
    np.testing.assert_allclose(kron_power(batch, 2)[2], np.kron(batch[2], batch[2]), **EXACT)
    np.testing.assert_allclose(kron_power(x, 0), [1.0], **EXACT)


@pytest.mark.parametrize(("n", "k"), [(1, 4), (2, 3), (3, 4), (4, 2)])
def test_kron_eval_single_and_batch(n: int, k: int) -> None:
    rng = np.random.default_rng(n + 10 * k)
    coef = rng.standard_normal((2, n**k))
    xs = rng.standard_normal((5, n))
    expected = np.stack([coef @ kron_power(x, k) for x in xs])
    np.testing.assert_allclose(kron_eval(coef, xs, k), expected, **EXACT)
    np.testing.assert_allclose(kron_eval(coef, xs[0], k), expected[0], **EXACT)


def test_symmetrize_matches_permutation_average() -> None:
    rng = np.random.default_rng(1)
    n, k = 3, 4
    c = rng.standard_normal((2, n**k))
    s = symmetrize(c, n, k)
    np.testing.assert_allclose(s, _brute_symmetrize(c, n, k), **EXACT)
    np.testing.assert_allclose(symmetrize(s, n, k), s, **EXACT)  # idempotent
    x = rng.standard_normal(n)
    np.testing.assert_allclose(kron_eval(s, x, k), kron_eval(c, x, k), **EXACT)  # same polynomial


def test_kron_monomial_round_trip() -> None:
    rng = np.random.default_rng(2)
    n, k = 3, 3
    c = rng.standard_normal((2, n**k))
    mono = kron_to_monomials(c, n, k)
    exps = monomial_exponents(n, k)
    assert mono.shape == (2, math.comb(n + k - 1, k))
    x = rng.standard_normal(n)
    mono_value = mono @ np.prod(x**exps, axis=1)
    np.testing.assert_allclose(mono_value, kron_eval(c, x, k), **EXACT)
    back = monomials_to_kron(mono, n, k)
    np.testing.assert_allclose(back, symmetrize(c, n, k), **EXACT)
    np.testing.assert_allclose(kron_to_monomials(back, n, k), mono, **EXACT)


def test_kron_jacobian_against_central_differences() -> None:
    rng = np.random.default_rng(3)
    n, k = 3, 4
    c = rng.standard_normal((2, n**k))
    x = rng.standard_normal(n)
    jac = kron_jacobian(c, x, k)
    h = 1e-5
    fd = np.stack(
        [(kron_eval(c, x + h * e, k) - kron_eval(c, x - h * e, k)) / (2 * h) for e in np.eye(n)],
        axis=1,
    )
    # central differences: truncation O(h^2 |p'''|) ~ 1e-9, rounding O(eps |p| / h) ~ 1e-10
    np.testing.assert_allclose(jac, fd, rtol=1e-7, atol=1e-7)
    assert kron_jacobian(c, np.stack([x, x]), k).shape == (2, 2, n)


def test_kron_product_values() -> None:
    rng = np.random.default_rng(4)
    n = 2
    a = rng.standard_normal((3, n**2))
    b = rng.standard_normal((3, n**3))
    x = rng.standard_normal(n)
    np.testing.assert_allclose(
        kron_eval(kron_product(a, b), x, 5), kron_eval(a, x, 2) * kron_eval(b, x, 3), **EXACT
    )


def test_sin_of_affine_form_is_exact() -> None:
    # sin(c^T x + x0) has degree-k part sin^(k)(x0)/k! (c^T x)^k, i.e. Kronecker coefficient c^[k].
    n, deg = 4, 8
    c = np.array([0.3, -0.7, 1.1, 0.4])
    x0 = 0.6
    p = (variables(n, deg).dot(c) + x0).sin()
    derivs = [np.sin(x0), np.cos(x0), -np.sin(x0), -np.cos(x0)]
    for k in range(deg + 1):
        expected = derivs[k % 4] / math.factorial(k) * kron_power(c, k)
        np.testing.assert_allclose(p.to_kron(k)[0], expected, rtol=1e-12, atol=1e-15)


def test_fjr_terms_monomials() -> None:
    # x2^2 sin(x1) = sum_j (-1)^j x1^(2j+1) x2^2 / (2j+1)!
    # x3 cos(x1) = sum_j (-1)^j x1^(2j) x3 / (2j)!
    n, deg = 3, 9
    x = variables(n, deg)
    p = stack([x[1] ** 2 * x[0].sin(), x[2] * x[0].cos()])
    got = p.to_monomials()
    exp0 = {
        (2 * j + 1, 2, 0): (-1) ** j / math.factorial(2 * j + 1)
        for j in range(4)
        if 2 * j + 3 <= deg
    }
    exp1 = {(2 * j, 0, 1): (-1) ** j / math.factorial(2 * j) for j in range(5) if 2 * j + 1 <= deg}
    for got_row, exp_row in ((got[0], exp0), (got[1], exp1)):
        assert set(got_row) == set(exp_row)
        for key, val in exp_row.items():
            np.testing.assert_allclose(got_row[key], val, rtol=1e-14, atol=0)


def test_series_identities_and_values() -> None:
    rng = np.random.default_rng(5)
    n, deg = 2, 10
    x = variables(n, deg)
    p = 0.4 + x[0] * 0.8 - x[1] * x[0] * 0.5 + x[1] ** 3
    one = p.sin() * p.sin() + p.cos() * p.cos()
    np.testing.assert_allclose(one.coef[0, 0], 1.0, rtol=1e-14)
    np.testing.assert_allclose(one.coef[0, 1:], 0.0, atol=1e-13)  # exact identity up to rounding
    e = (p.exp() * (-p).exp()).coef
    np.testing.assert_allclose(e[0, 1:], 0.0, atol=1e-12)
    # truncated series vs the function: the remainder is O(|x|^(deg+1)), 0.05^11 ≈ 5e-15 times
    # coefficients below (2.3^11/11!) ≈ 2e-3, so ~1e-17; what is left is the rounding of a sum
    # of ~66 terms of size ≤ 1: 1e-14.
    pt = rng.uniform(-0.05, 0.05, n)
    arg = 0.4 + 0.8 * pt[0] - 0.5 * pt[1] * pt[0] + pt[1] ** 3
    np.testing.assert_allclose(p.sin()(pt)[0], np.sin(arg), rtol=0, atol=1e-14)


def test_derivative_and_linear_maps() -> None:
    n, deg = 2, 7
    x = variables(n, deg)
    p = x[1] ** 2 * x[0].sin()
    dp = p.diff(0)
    expected = (x[1] ** 2 * x[0].cos()).truncate(deg - 1)
    np.testing.assert_allclose(dp.coef, expected.coef, **EXACT)
    assert dp.degree == deg - 1
    m = np.array([[1.0, 2.0], [0.0, -1.0], [3.0, 1.0]])
    y = m @ x
    assert y.n_out == 3
    pt = np.array([0.2, -0.3])
    np.testing.assert_allclose(y(pt), m @ pt, **EXACT)
    with pytest.raises(FjrError):
        p.diff(5)


def test_from_kron_and_from_monomials() -> None:
    rng = np.random.default_rng(6)
    n = 3
    c2 = rng.standard_normal((2, n**2))
    c3 = rng.standard_normal((2, n**3))
    p = TaylorPoly.from_kron({2: c2, 3: c3}, n, 4)
    pt = rng.standard_normal(n)
    np.testing.assert_allclose(p(pt), kron_eval(c2, pt, 2) + kron_eval(c3, pt, 3), **EXACT)
    q = TaylorPoly.from_monomials(p.to_monomials(), n, 4)
    np.testing.assert_allclose(q.coef, p.coef, **EXACT)


def test_fjr_style_expression_n4_degree8_is_its_taylor_series() -> None:
    # A single-link FJR-style expression in 4 states to degree 8 (its cost is the HJI
    # benchmark's business): at |x| ≤ 0.1 the truncated series matches the function to the
    # first omitted terms, O(|x|⁹) ≈ 1e-9 (coefficients of sin/cos ≤ 1), and the Kronecker
    # form evaluates to the same number.
    x = variables(4, 8)
    expr = (x.dot([1.0, 0.0, 0.5, 0.0]) + 0.2).sin() * x[1] ** 2 + x[3] * x[0].cos()
    kron = {k: expr.to_kron(k) for k in range(1, 9)}  # no constant term here
    rng = np.random.default_rng(8)
    for _ in range(5):
        pt = rng.uniform(-0.1, 0.1, 4)
        exact = math.sin(pt[0] + 0.5 * pt[2] + 0.2) * pt[1] ** 2 + pt[3] * math.cos(pt[0])
        np.testing.assert_allclose(expr(pt), exact, rtol=0, atol=1e-8)
        via_kron = sum(kron_eval(c, pt, k) for k, c in kron.items())
        np.testing.assert_allclose(via_kron, expr(pt), rtol=0, atol=1e-14)


def test_reciprocal_sqrt_and_division() -> None:
    # 1/(1 - x) = sum x^j exactly; p * (1/p) = 1 and sqrt(p)^2 = p to the truncation degree
    n, deg = 2, 8
    x = variables(n, deg)
    geo = (1.0 - x[0]).reciprocal().to_monomials()[0]
    assert set(geo) == {(j, 0) for j in range(deg + 1)}
    np.testing.assert_allclose([geo[(j, 0)] for j in range(deg + 1)], 1.0, rtol=1e-15)
    p = 2.0 + x[0] * 0.7 - x[1] ** 2 + x[0] * x[1] * 0.3
    one = p * p.reciprocal()
    np.testing.assert_allclose(one.coef[0, 0], 1.0, rtol=1e-15)
    np.testing.assert_allclose(one.coef[0, 1:], 0.0, atol=1e-14)
    np.testing.assert_allclose((p.sqrt() * p.sqrt()).coef, p.coef, atol=1e-14)
    np.testing.assert_allclose(((x[1] + 0.5) / p * p).coef, (x[1] + 0.5).coef, atol=1e-14)
    np.testing.assert_allclose((1.0 / p).coef, p.reciprocal().coef, rtol=1e-15)
    with pytest.raises(FjrError):
        x[0].reciprocal()

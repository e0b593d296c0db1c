"""H-infinity / LQR algebraic Riccati equation and the optimal attenuation level."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg as sla

from fjr_mj.controllers.riccati import gamma_min, hinf_care
from fjr_mj.errors import FjrError, InfeasibleError

# Riccati solutions of well-conditioned O(1) problems agree to ~1e-12 between
# backward-stable solvers (Schur vectors, eps * cond); we allow 1e-9.
RIC = {"rtol": 1e-9, "atol": 1e-9}


def _system(seed: int, n: int = 4, m: int = 2, q: int = 2) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    return (
        rng.standard_normal((n, n)),
        rng.standard_normal((n, m)),
        rng.standard_normal((2, n)),
        rng.standard_normal((n, q)),
        np.diag(rng.uniform(0.5, 2.0, m)),
    )


def test_lqr_matches_scipy_and_python_control() -> None:
    a, b, c, _, r = _system(0)
    res = hinf_care(a, b, c, r=r)
    p_scipy = sla.solve_continuous_are(a, b, c.T @ c, r)
    np.testing.assert_allclose(res.P, p_scipy, **RIC)
    p_ctrl, _, k_ctrl = control.care(a, b, c.T @ c, r)
    np.testing.assert_allclose(res.P, p_ctrl, **RIC)
    k_lqr, _, _ = control.lqr(a, b, c.T @ c, r)
    np.testing.assert_allclose(res.gain, k_lqr, **RIC)
    assert res.residual < 1e-9 * max(1.0, np.linalg.norm(res.P))
    assert np.all(res.closed_loop_eigenvalues.real < 0)


def test_hinf_residual_and_scipy_indefinite_care() -> None:
    a, b, c, bw, r = _system(1)
    gam = 3.0 * gamma_min(a, b, c, bw, r=r, tol=1e-4).gamma
    res = hinf_care(a, b, c, gamma=gam, r=r, bw=bw)
    m_mat = b @ np.linalg.solve(r, b.T) - bw @ bw.T / gam**2
    resid = a.T @ res.P + res.P @ a + c.T @ c - res.P @ m_mat @ res.P
    # residual relative to the size of the terms (~|A||P|), backward-stable solve
    np.testing.assert_allclose(resid, 0.0, atol=1e-9 * np.linalg.norm(res.P) * np.linalg.norm(a))
    # independent: scipy's extended-pencil CARE with the indefinite weight blkdiag(R, -gamma^2 I)
    b_all = np.hstack([b, bw])
    r_all = sla.block_diag(r, -(gam**2) * np.eye(bw.shape[1]))
    np.testing.assert_allclose(res.P, sla.solve_continuous_are(a, b_all, c.T @ c, r_all), **RIC)
    np.testing.assert_allclose(res.P, res.P.T, rtol=0, atol=1e-14 * np.linalg.norm(res.P))
    assert np.linalg.eigvalsh(res.P).min() >= -1e-10
    assert np.all(np.linalg.eigvals(a - m_mat @ res.P).real < 0)
    np.testing.assert_allclose(res.disturbance_gain, bw.T @ res.P / gam**2, **RIC)


def test_infeasible_gamma_raises_naming_gamma() -> None:
    a, b, c, bw, r = _system(2)
    gstar = gamma_min(a, b, c, bw, r=r, tol=1e-6).gamma
    with pytest.raises(InfeasibleError, match="gamma"):
        hinf_care(a, b, c, gamma=0.5 * gstar, r=r, bw=bw)
    with pytest.raises(FjrError):
        hinf_care(a, b, c, gamma=-1.0, bw=bw)
    with pytest.raises(FjrError):
        hinf_care(a, b, c, r=-np.eye(2))


@pytest.mark.parametrize("a", [-2.0, -0.5, 1.5])
def test_gamma_min_scalar_closed_form(a: float) -> None:
    # x' = a x + b u + w, z = [x; u]: 2aP + 1 - (b^2 - 1/g^2) P^2 = 0 has a stabilising P >= 0
    # iff a^2 + b^2 - 1/g^2 > 0 (a < 0) or b^2 - 1/g^2 > 0 (a > 0).
    b = 0.8
    exact = 1.0 / np.sqrt(a * a + b * b) if a < 0 else 1.0 / b
    res = gamma_min([[a]], [[b]], [[1.0]], [[1.0]], tol=1e-8)
    assert res.lower < exact <= res.gamma * (1 + 1e-12)
    # bracket width 1e-8 relative, so both ends within 2e-8 of the closed form
    np.testing.assert_allclose(res.gamma, exact, rtol=2e-8)


def test_gamma_min_per_channel_weights() -> None:
    # two disturbance channels, gamma_j = s w_j: the quadratic term is sum_j bw_j^2/(s w_j)^2, so
    # s* = sqrt(sum_j bw_j^2 / w_j^2) / sqrt(a^2 + b^2) for a < 0.
    a, b = -1.0, 0.5
    bw = np.array([[1.0, 2.0]])
    w = np.array([1.0, 4.0])
    exact = np.sqrt(np.sum(bw**2 / w**2)) / np.sqrt(a * a + b * b)
    res = gamma_min([[a]], [[b]], [[1.0]], bw, weights=w, tol=1e-8)
    np.testing.assert_allclose(res.gamma, exact, rtol=2e-8)
    np.testing.assert_allclose(res.gammas, res.gamma * w, rtol=1e-15)


def test_gamma_min_matches_hamiltonian_axis_crossing() -> None:
    # independent: gamma* is where the Hamiltonian first has imaginary-axis eigenvalues or the
    # stabilising solution stops being PSD; checked by feasibility just above / below.
    a, b, c, bw, r = _system(3)
    res = gamma_min(a, b, c, bw, r=r, tol=1e-7)
    hinf_care(a, b, c, gamma=res.gamma * (1 + 1e-5), r=r, bw=bw)  # feasible
    with pytest.raises(InfeasibleError):
        hinf_care(a, b, c, gamma=res.gamma * (1 - 1e-5), r=r, bw=bw)

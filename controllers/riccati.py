"""H-infinity (and LQR) algebraic Riccati equations via the Hamiltonian's stable subspace.

:func:`hinf_care` solves the game algebraic Riccati equation (the degree-2 part of the HJI,
per-channel attenuation levels ``gamma_j``; the LQR equation without ``bw``) from the stable
invariant subspace of the Hamiltonian matrix, by an ordered real Schur form, and raises
:class:`~fjr_mj.errors.InfeasibleError` when no stabilising solution exists;
:func:`gamma_min` finds the smallest feasible γ. The equations: docs/design.md, section 'The
Taylor-series solver'.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from fjr_mj.errors import FjrError, InfeasibleError

__all__ = ["HinfCareResult", "GammaMinResult", "hinf_care", "gamma_min", "gamma_vector"]


@dataclass(frozen=True)
class HinfCareResult:
    """Stabilising solution of the H-infinity (or LQR) algebraic Riccati equation.

    Attributes:
        P: ``(n, n)`` symmetric positive semidefinite solution.
        gain: ``(m, n)`` control gain ``K = R^-1 B^T P`` (``u = -K x``).
        disturbance_gain: ``(q, n)`` worst-disturbance gain ``L = diag(gamma^-2) Bw^T P``
            (``w = L x``); ``(0, n)`` without disturbance.
        closed_loop: ``A - M P`` (closed loop of the game, both players at their optimum).
        closed_loop_eigenvalues: eigenvalues of ``closed_loop`` (all with negative real part).
        gamma: the per-channel ``gamma_j`` (``(q,)``), or ``None`` for LQR.
        residual: Frobenius norm of the Riccati residual at ``P``.
    """

    P: np.ndarray
    gain: np.ndarray
    disturbance_gain: np.ndarray
    closed_loop: np.ndarray
    closed_loop_eigenvalues: np.ndarray
    gamma: np.ndarray | None
    residual: float


@dataclass(frozen=True)
class GammaMinResult:
    """Result of :func:`gamma_min`: the smallest feasible common scale of the attenuation levels.

    Attributes:
        gamma: the feasible upper end of the final bracket (the estimate of ``gamma*``).
        lower: the infeasible lower end of the bracket (``gamma* in (lower, gamma]``).
        gammas: ``gamma * weights``, the per-channel levels at the estimate.
        iterations: number of Riccati solves used.
    """

    gamma: float
    lower: float
    gammas: np.ndarray
    iterations: int


def _matrix(x: object, name: str, rows: int | None = None) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1 and rows is not None:
        a = a.reshape(rows, -1)
    if a.ndim != 2 or not np.all(np.isfinite(a)):
        raise FjrError(f"{name} must be a finite 2-D array, got shape {np.shape(x)}")
    if rows is not None and a.shape[0] != rows:
        raise FjrError(f"{name} must have {rows} rows, got shape {a.shape}")
    return a


def _weight(r: object, m: int) -> np.ndarray:
    if r is None:
        return np.eye(m)
    rr = np.atleast_2d(np.asarray(r, dtype=float))
    if rr.shape != (m, m):
        raise FjrError(f"r must have shape ({m}, {m}), got {rr.shape}")
    if not np.allclose(rr, rr.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(rr).max())):
        raise FjrError("r must be symmetric")
    try:
        np.linalg.cholesky(rr)
    except np.linalg.LinAlgError as exc:
        raise FjrError("r must be positive definite") from exc
    return (rr + rr.T) / 2


def gamma_vector(gamma: object, q: int) -> np.ndarray:
    """Per-channel attenuation levels ``(q,)`` from a float or a length-``q`` array.

    Raises:
        FjrError: if ``gamma`` is missing, not positive, or has the wrong length.
    """
    if gamma is None:
        raise FjrError("gamma is required when a disturbance input bw is given")
    g = np.asarray(gamma, dtype=float)
    if g.ndim == 0:
        g = np.full(q, float(g))
    if g.shape != (q,):
        raise FjrError(f"gamma must be a float or have length {q}, got shape {g.shape}")
    if np.any(~(g > 0)):
        raise FjrError(f"gamma must be positive, got {g}")
    return g


def hinf_care(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    *,
    gamma: float | np.ndarray | None = None,
    r: np.ndarray | None = None,
    bw: np.ndarray | None = None,
    tol: float = 1e-9,
) -> HinfCareResult:
    """Solve the H-infinity game Riccati equation (LQR when ``bw`` is ``None``).

    Solves ``A'P + PA + C'C - P (B R^-1 B' - sum_j B_j B_j'/gamma_j^2) P = 0`` for the
    stabilising ``P >= 0`` from the stable invariant subspace of the Hamiltonian
    matrix (ordered real Schur form, ``sort='lhp'``).

    Args:
        a: ``(n, n)`` state matrix.
        b: ``(n, m)`` control input matrix.
        c: ``(p, n)`` penalty output matrix (``z = [C x; l u]`` with ``l^T l = R``).
        gamma: attenuation level, a float or per-channel ``(q,)`` array (required with ``bw``).
        r: ``(m, m)`` symmetric positive definite control weight (default identity).
        bw: ``(n, q)`` disturbance input matrix, or ``None`` for LQR.
        tol: relative tolerance of the feasibility checks (imaginary-axis eigenvalues,
            asymmetry, semidefiniteness).

    Returns:
        :class:`HinfCareResult`.

    Raises:
        InfeasibleError: no stabilising positive semidefinite solution exists for this
            gamma (Hamiltonian eigenvalues on the imaginary axis, singular ``X1``,
            non-symmetric or indefinite ``P``, or a closed loop that is not Hurwitz).
        FjrError: malformed inputs.
    """
    A = _matrix(a, "a")
    n = A.shape[0]
    if A.shape != (n, n):
        raise FjrError(f"a must be square, got {A.shape}")
    B = _matrix(b, "b", n)
    C = np.atleast_2d(_matrix(c, "c"))
    if C.shape[1] != n:
        raise FjrError(f"c must have {n} columns, got shape {C.shape}")
    m = B.shape[1]
    R = _weight(r, m)
    Rinv_Bt = np.linalg.solve(R, B.T)
    M = B @ Rinv_Bt
    if bw is None:
        Bw = np.zeros((n, 0))
        gam = None
        what = "LQR"
    else:
        Bw = _matrix(bw, "bw", n)
        gam = gamma_vector(gamma, Bw.shape[1])
        M = M - (Bw / gam**2) @ Bw.T
        what = (
            f"gamma={gam[0]:.6g}"
            if np.all(gam == gam[0])
            else f"gamma={np.array2string(gam, precision=6)}"
        )
    M = (M + M.T) / 2
    Q = C.T @ C
    H = np.block([[A, -M], [-Q, -A.T]])
    scale = max(1.0, float(np.linalg.norm(H, 1)))
    eig_h = np.linalg.eigvals(H)
    if np.min(np.abs(eig_h.real)) <= tol * scale:
        raise InfeasibleError(
            f"no stabilising H-infinity Riccati solution for {what}: the Hamiltonian has "
            f"eigenvalues on the imaginary axis (min |Re| = {np.min(np.abs(eig_h.real)):.3g}); "
            "gamma is at or below the achievable level, or (A, B)/(C, A) has imaginary-axis modes"
        )
    T, Z, sdim = sla.schur(H, output="real", sort="lhp")
    if sdim != n:
        raise InfeasibleError(
            f"no stabilising Riccati solution for {what}: {sdim} stable eigenvalues, need {n}"
        )
    X1, X2 = Z[:n, :n], Z[n:, :n]
    cond = np.linalg.cond(X1)
    if not np.isfinite(cond) or cond > 1.0 / (np.finfo(float).eps * 1e3):
        raise InfeasibleError(
            f"no stabilising Riccati solution for {what}: X1 of the stable subspace is singular "
            f"(cond = {cond:.3g}); gamma is below the achievable level, or (A, B) is not "
            "stabilisable"
        )
    P = np.linalg.solve(X1.T, X2.T).T
    pn = max(1.0, float(np.linalg.norm(P)))
    if np.linalg.norm(P - P.T) > 1e3 * tol * pn:
        raise InfeasibleError(
            f"Riccati solution for {what} is not symmetric (numerically ill-posed)"
        )
    P = (P + P.T) / 2
    eig_p = np.linalg.eigvalsh(P)
    if eig_p[0] < -1e2 * tol * pn:
        raise InfeasibleError(
            f"no positive semidefinite Riccati solution for {what} (min eigenvalue of P = "
            f"{eig_p[0]:.3g}); gamma is below the achievable level"
        )
    Acl = A - M @ P
    eig_cl = np.linalg.eigvals(Acl)
    if np.max(eig_cl.real) >= 0:
        raise InfeasibleError(f"Riccati solution for {what} does not stabilise the closed loop")
    res = A.T @ P + P @ A + Q - P @ M @ P
    gain = Rinv_Bt @ P
    dgain = (Bw.T @ P) / (gam[:, None] ** 2) if gam is not None else np.zeros((0, n))
    return HinfCareResult(
        P=P,
        gain=gain,
        disturbance_gain=dgain,
        closed_loop=Acl,
        closed_loop_eigenvalues=eig_cl,
        gamma=gam,
        residual=float(np.linalg.norm(res)),
    )


def gamma_min(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    bw: np.ndarray,
    *,
    r: np.ndarray | None = None,
    weights: np.ndarray | None = None,
    tol: float = 1e-6,
    gamma_start: float = 1.0,
    max_iter: int = 200,
) -> GammaMinResult:
    """Smallest attenuation level with a stabilising Riccati solution, by bisection.

    Per-channel levels are handled by a common scale: ``gamma_j = s * weights_j`` and
    the search is over ``s``.  Feasibility (of :func:`hinf_care`) is monotone in ``s``.

    Args:
        a, b, c, bw: system matrices as in :func:`hinf_care`.
        r: control weight (default identity).
        weights: ``(q,)`` positive channel ratios (default all ones).
        tol: relative width of the final bracket, ``(hi - lo) <= tol * hi``.
        gamma_start: first trial scale.
        max_iter: bound on Riccati solves.

    Returns:
        :class:`GammaMinResult` with ``lower < gamma* <= gamma``.

    Raises:
        InfeasibleError: no finite gamma is feasible (e.g. ``(A, B)`` not stabilisable).
    """
    Bw = np.atleast_2d(np.asarray(bw, dtype=float))
    q = Bw.shape[1]
    w = np.ones(q) if weights is None else gamma_vector(weights, q)
    calls = 0

    def feasible(s: float) -> bool:
        nonlocal calls
        calls += 1
        try:
            hinf_care(a, b, c, gamma=s * w, r=r, bw=Bw)
        except InfeasibleError:
            return False
        return True

    hi = float(gamma_start)
    while not feasible(hi):
        hi *= 4.0
        if hi > 1e12 or calls > max_iter:
            raise InfeasibleError(
                "no finite gamma gives a stabilising Riccati solution (is (A, B) stabilisable?)"
            )
    lo = hi / 4.0
    while feasible(lo):
        hi = lo
        lo /= 4.0
        if lo < 1e-14:
            return GammaMinResult(gamma=hi, lower=0.0, gammas=hi * w, iterations=calls)
    while hi - lo > tol * hi and calls < max_iter:
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return GammaMinResult(gamma=hi, lower=lo, gammas=hi * w, iterations=calls)

"""Closed forms of the planar vertical chain (pure numpy, no MuJoCo): statics, and the link-side
dynamics as exact polynomials (M(q), c(q, q'), g(q) with :class:`TaylorPoly` arithmetic).

Angles are relative (joint i turns link i against link i-1), measured from hanging down, so the
absolute angle of link j is φ_j = q_1 + ... + q_j and its centre of mass sits at height
z_cj = -Σ_{k<j} l_k cos φ_k - lc_j cos φ_j.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from fjr_mj.controllers.polynomial import TaylorPoly
from fjr_mj.params import RobotParams

__all__ = [
    "gravity_torque",
    "gravity_jacobian",
    "spring_deflection_for_torque",
    "inertia_constants",
    "mass_matrix_poly",
    "bias_poly",
    "link_torque_poly",
    "solve_series",
]


def gravity_torque(params: RobotParams, q: np.ndarray) -> np.ndarray:
    """g(q) = ∂U/∂q of the chain, N m, shape (n,) (or (..., n) for q of shape (..., n)).

    g_i = Σ_{j≥i} m_j g (Σ_{i≤k<j} l_k sin φ_k + lc_j sin φ_j). For one link: m g lc sin q
    (paper eq. 40).
    """
    q = np.asarray(q, dtype=float)
    n = params.n_links
    sin_phi = np.sin(np.cumsum(q, axis=-1))
    g = params.world.gravity
    out = np.zeros(q.shape)
    for i in range(n):
        acc: Any = 0.0
        for j in range(i, n):
            lever = sum(params.links[k].length * sin_phi[..., k] for k in range(i, j))
            lever += params.links[j].com * sin_phi[..., j]
            acc += params.links[j].mass * g * lever
        out[..., i] = acc
    return out


def gravity_jacobian(params: RobotParams, q: np.ndarray) -> np.ndarray:
    """∂g/∂q, N m/rad, shape (n, n) (symmetric: the Hessian of the potential)."""
    q = np.asarray(q, dtype=float)
    n = params.n_links
    phi = np.cumsum(q)
    g = params.world.gravity
    # ∂φ_k/∂q_l = 1 for l ≤ k.
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(i, n):
            m = params.links[j].mass * g
            for k in range(i, j):
                out[i, : k + 1] += m * params.links[k].length * np.cos(phi[k])
            out[i, : j + 1] += m * params.links[j].com * np.cos(phi[j])
    return out


def spring_deflection_for_torque(params: RobotParams, torque: np.ndarray) -> np.ndarray:
    """δ with K δ + K3 δ³ = torque per joint (the spring deflection that carries it), rad.

    ``torque`` is (n,) or (..., n) (the Newton loop runs until every entry has converged).
    """
    torque = np.asarray(torque, dtype=float)
    k = np.array([j.stiffness for j in params.joints])
    k3 = np.array([j.stiffness_cubic for j in params.joints])
    d = torque / k
    # Newton on a monotone cubic from the linear guess: converges in a few steps.
    for _ in range(50):
        r = k * d + k3 * d**3 - torque
        step = r / (k + 3 * k3 * d**2)
        d = d - step
        if np.all(np.abs(step) <= 1e-15 * (1 + np.abs(d))):
            break
    return d


# ----------------------------------------------------------------------------------------------
# Polynomial (exact Taylor) model of the chain's link side


def _sin_cos(x: Any) -> tuple[Any, Any]:
    if isinstance(x, TaylorPoly):
        return x.sin(), x.cos()
    return math.sin(x), math.cos(x)


def inertia_constants(params: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """(C (n, n), G (n,)) of the planar chain in absolute angles φ_a = q_1 + ... + q_a.

    With r_ja = l_a (a < j), lc_j (a = j), 0 (a > j) the lever of link j's centre of mass on
    φ_a: kinetic energy ½ Σ_ab C_ab cos(φ_a − φ_b) φ_a' φ_b',
    C = Σ_j m_j r_j r_jᵀ + diag(I_j − m_j lc_j²) (I_j about the joint, as in the MJCF), and
    potential gradient ∂U/∂φ_a = G_a sin φ_a,
    G_a = g Σ_j m_j r_ja. One link: C = I, G = m g lc (paper eq. 40). The rotor bodies'
    1e-9 kg are left out (:mod:`~fjr_mj.controllers.chain_dynamics` keeps them).
    """
    n = params.n_links
    r = np.zeros((n, n))
    for j, lk in enumerate(params.links):
        r[j, :j] = [params.links[a].length for a in range(j)]
        r[j, j] = lk.com
    m = np.array([lk.mass for lk in params.links])
    i_com = np.array([lk.inertia - lk.mass * lk.com**2 for lk in params.links])
    c = (r.T * m) @ r + np.diag(i_com)
    return c, params.world.gravity * (m @ r)


def mass_matrix_poly(params: RobotParams, q: Sequence[Any]) -> list[list[Any]]:
    """M(q) of the link joints (relative angles) as nested lists of TaylorPolys (or floats).

    M = Sᵀ M_φ S with M_φ[a, b] = C_ab cos(φ_a − φ_b) and S the lower-triangular ones (φ = S q);
    cos of the relative-angle sums is taken exactly (:class:`TaylorPoly` arithmetic).
    """
    n = params.n_links
    c, _ = inertia_constants(params)
    m_phi: list[list[Any]] = [[0.0] * n for _ in range(n)]
    for a in range(n):
        m_phi[a][a] = c[a, a]
        for b in range(a):
            psi = sum(q[b + 1 : a + 1][1:], q[b + 1])  # φ_a − φ_b = q_{b+1} + ... + q_a
            m_phi[a][b] = m_phi[b][a] = c[a, b] * _sin_cos(psi)[1]
    out: list[list[Any]] = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for k in range(n):
            out[i][k] = sum((m_phi[a][b] for a in range(i, n) for b in range(k, n)), 0.0)
    return out


def bias_poly(params: RobotParams, q: Sequence[Any], dq: Sequence[Any]) -> list[Any]:
    """Coriolis/centrifugal plus gravity torque c(q, q') + g(q) on the link joints, (n,) list.

    In absolute angles h_a = Σ_b C_ab sin(φ_a − φ_b) φ_b'² + G_a sin φ_a (the Lagrange equations
    of the kinetic energy of :func:`inertia_constants`); on the joints Sᵀ h. Exact series.
    """
    n = params.n_links
    c, gcoef = inertia_constants(params)
    phi = [sum(q[1 : a + 1], q[0]) for a in range(n)]
    om = [sum(dq[1 : a + 1], dq[0]) for a in range(n)]
    h: list[Any] = []
    for a in range(n):
        acc = gcoef[a] * _sin_cos(phi[a])[0]
        for b in range(n):
            if b != a:
                acc = acc + c[a, b] * _sin_cos(phi[a] - phi[b])[0] * om[b] * om[b]
        h.append(acc)
    return [sum(h[i + 1 :], h[i]) for i in range(n)]


def link_torque_poly(
    params: RobotParams, q: Sequence[Any], dq: Sequence[Any], ddq: Sequence[Any]
) -> list[Any]:
    """T(q, q', q'') = M(q) q'' + c(q, q') + g(q) + fv q', N m, as an (n,) list (exact series).

    The polynomial twin of :meth:`ChainJet.link_torque` (numpy, rotors included).
    """
    n = params.n_links
    m = mass_matrix_poly(params, q)
    b = bias_poly(params, q, dq)
    return [
        sum((m[i][k] * ddq[k] for k in range(n)), b[i]) + params.links[i].viscous * dq[i]
        for i in range(n)
    ]


def solve_series(m: Sequence[Sequence[Any]], rhs: Sequence[TaylorPoly]) -> list[TaylorPoly]:
    """x = M⁻¹ rhs for a matrix of TaylorPolys M = M0 + ΔM(x) (ΔM(0) = 0): the power series.

    Neumann iteration x ← M0⁻¹ (rhs − ΔM x) from x = M0⁻¹ rhs; ΔM has no constant term, so each
    pass fixes one more degree and ``degree + 1`` passes are exact to the truncation degree.
    """
    n = len(rhs)
    degree = max(p.degree for p in rhs if isinstance(p, TaylorPoly))
    m0 = np.array(
        [[float(e.coef[0, 0]) if isinstance(e, TaylorPoly) else float(e) for e in row] for row in m]
    )
    dm = [
        [e - float(m0[i, k]) if isinstance(e, TaylorPoly) else None for k, e in enumerate(row)]
        for i, row in enumerate(m)
    ]
    inv = np.linalg.inv(m0)

    def apply_inv(v: Sequence[TaylorPoly]) -> list[TaylorPoly]:
        return [sum((inv[i, k] * v[k] for k in range(1, n)), inv[i, 0] * v[0]) for i in range(n)]

    x = apply_inv(rhs)
    for _ in range(degree + 1):
        r = [
            rhs[i] - sum((dm[i][k] * x[k] for k in range(n) if dm[i][k] is not None), 0.0 * x[i])
            for i in range(n)
        ]
        x = apply_inv(r)
    return x

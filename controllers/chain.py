"""Closed-form statics of the planar vertical chain (pure numpy, no MuJoCo).

Angles are relative (joint i turns link i against link i-1), measured from hanging down, so the
absolute angle of link j is φ_j = q_1 + ... + q_j and its centre of mass sits at height
z_cj = -Σ_{k<j} l_k cos φ_k - lc_j cos φ_j.
"""

from __future__ import annotations

import numpy as np

from fjr_mj.params import RobotParams

__all__ = ["gravity_torque", "gravity_jacobian", "spring_deflection_for_torque"]


def gravity_torque(params: RobotParams, q: np.ndarray) -> np.ndarray:
    """g(q) = ∂U/∂q of the chain, N m, shape (n,).

    g_i = Σ_{j≥i} m_j g (Σ_{i≤k<j} l_k sin φ_k + lc_j sin φ_j). For one link: m g lc sin q
    (paper eq. 40).
    """
    q = np.asarray(q, dtype=float)
    n = params.n_links
    phi = np.cumsum(q)
    g = params.world.gravity
    out = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for j in range(i, n):
            lever = sum(params.links[k].length * np.sin(phi[k]) for k in range(i, j))
            lever += params.links[j].com * np.sin(phi[j])
            acc += params.links[j].mass * g * lever
        out[i] = acc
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
    """δ with K δ + K3 δ³ = torque per joint (the spring deflection that carries it), rad."""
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

"""The dense Kronecker-storage Taylor HJI solver (the solver before symmetric storage).

Kept as an independent reference for tests: every degree's coefficients live in ``n**k``
Kronecker entries and each degree's equation ``(A_cl (+) ... (+) A_cl)^T v_k = -sym(r_k)`` is
solved by the N-way Bartels-Stewart :func:`~fjr_mj.controllers.hji.kron_sum_solve`.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from fjr_mj.controllers.hji import PolynomialGame, kron_sum_solve
from fjr_mj.controllers.polynomial import symmetrize
from fjr_mj.controllers.riccati import hinf_care


def _input_tensors(game: PolynomialGame, degree: int) -> list[np.ndarray | None]:
    """Combined input terms ``E_a`` (``(n, n**a, m+q)``, ``a = 0..degree``; ``None``: zero)."""
    n, m, q = game.n, game.m, game.q
    gw_terms = game.gw or ()
    out: list[np.ndarray | None] = []
    for a in range(degree + 1):
        has_g, has_w = a < len(game.g), a < len(gw_terms)
        if not (has_g or has_w):
            out.append(None)
            continue
        g = game.g[a].reshape(n, n**a, m) if has_g else np.zeros((n, n**a, m))
        w = gw_terms[a].reshape(n, n**a, q) if has_w else np.zeros((n, n**a, q))
        e = np.concatenate([g, w], axis=2)
        out.append(e if np.any(e) else None)
    return out


def solve_hji_dense(
    game: PolynomialGame, degree: int
) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Dense solve: ``(P, [v_2..v_d], [K_1..K_{d-1}], [W_1..W_{d-1}])``, Kronecker coefficients."""
    d = int(degree)
    n, m, q = game.n, game.m, game.q
    ric = hinf_care(
        game.f[0], game.g[0], game.h[0], gamma=game.gammas if q else None, r=game.r,
        bw=game.gw[0] if q else None,
    )  # fmt: skip
    P = ric.P
    r_inv = np.linalg.inv(game.r)
    S = sla.block_diag(-r_inv, np.diag(1.0 / game.gammas**2)) if q else -r_inv
    S = np.atleast_2d(S)
    E = _input_tensors(game, d - 2)
    A_cl = ric.closed_loop
    p: dict[int, np.ndarray] = {j: np.zeros((m + q, n**j)) for j in range(1, d)}

    def add_gradient_terms(v: np.ndarray, k: int) -> None:
        vmat = k * v.reshape(n, n ** (k - 1))
        for a in range(0, d - k + 1):
            ea = E[a]
            if ea is None:
                continue
            z = ea.reshape(n, -1).T @ vmat
            z = z.reshape(n**a, m + q, n ** (k - 1)).transpose(1, 0, 2).reshape(m + q, -1)
            p[a + k - 1] += z

    values = [0.5 * P.reshape(-1)]
    add_gradient_terms(values[0], 2)
    for k in range(3, d + 1):
        rhs = np.zeros(n**k)
        for i in range(2, k):
            deg_f = k - i + 1
            if deg_f - 1 < len(game.f):
                vmat = i * values[i - 2].reshape(n, n ** (i - 1))
                rhs += (vmat.T @ game.f[deg_f - 1]).reshape(-1)
        for a_ in range(1, k):
            b_ = k - a_
            if a_ > b_ or a_ > len(game.h) or b_ > len(game.h):
                continue
            fac = 0.5 if a_ == b_ else 1.0
            rhs += fac * (game.h[a_ - 1].T @ game.h[b_ - 1]).reshape(-1)
        for j in range(1, k):
            l_ = k - j
            if j > l_:
                continue
            fac = 0.5 if j == l_ else 1.0
            rhs += fac * ((S @ p[j]).T @ p[l_]).reshape(-1)
        rhs = -symmetrize(rhs, n, k)
        v = symmetrize(kron_sum_solve(A_cl.T, rhs, k, symmetric=True), n, k)
        values.append(v)
        add_gradient_terms(v, k)
    control = [-r_inv @ p[j][:m] for j in range(1, d)]
    dist = [p[j][m:] / (game.gammas[:, None] ** 2) for j in range(1, d)] if q else []
    return P, values, control, dist

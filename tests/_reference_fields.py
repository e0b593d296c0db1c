"""Test-only reference: the n-link disturbance fields (eq. 31) by finite differences on MuJoCo.

The designs take the exact series of :func:`fjr_mj.controllers.uncertainty.chain_n_fields`;
this independent model (ChainJets of the perturbed nominal models, Newton for the state with a
given jet, central differences) is what the tests check the series against. It was the
designs' affine model before the series replaced it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from fjr_mj.controllers.feedback_linearization import ChainJet
from fjr_mj.controllers.uncertainty import UncertainParameter, perturb_params
from fjr_mj.params import RobotParams


def chain_field_values(
    params: RobotParams,
    uncertain: Sequence[UncertainParameter],
    q_d: np.ndarray,
    jet: ChainJet | None = None,
) -> Any:
    """y ↦ d (p, n): eq. 31 on the chain evaluated numerically at the output jet y (r, n).

    d(y) = α_P(s_P(y)) + β_P(s_P(y)) V0(y) − α0(s0(y)) − β0(s0(y)) V0(y): the same true jet y,
    s_P(y) the state with that jet under the perturbed model, V0 = −β0⁻¹ α0 the nominal
    voltage at v = 0.
    """
    from fjr_mj.simulator import static_equilibrium

    jets = [jet or ChainJet(params)] + [ChainJet(perturb_params(params, u, 1.0)) for u in uncertain]
    r = jets[0].order
    n = params.n_links
    th_d = static_equilibrium(params, q_d)

    def state_of(y: np.ndarray, jt: ChainJet) -> tuple[np.ndarray, ...]:
        # The physical state whose jet under ``jt``'s model is y (rows q, q', q'', q'''):
        # Newton on (θ, θ') with q, q' given; for r = 3, θ' = 0 (the zero dynamics' state).
        q, dq = y[0], y[1]

        def resid(th: np.ndarray, dth: np.ndarray) -> np.ndarray:
            ev = jt.evaluate(q, dq, th, dth)
            second = ev.jet[3] - y[3] if r == 4 else dth
            return np.concatenate([ev.jet[2] - y[2], second])

        th, dth = th_d.copy(), np.zeros(n)
        for _ in range(30):
            res = resid(th, dth)
            if np.max(np.abs(res)) < 1e-11:
                break
            jac = np.zeros((2 * n, 2 * n))
            hstep = 1e-6
            for k in range(2 * n):
                th2, dth2 = th.copy(), dth.copy()
                (th2 if k < n else dth2)[k % n] += hstep
                jac[:, k] = (resid(th2, dth2) - res) / hstep
            step = np.linalg.solve(jac, res)
            th, dth = th - step[:n], dth - step[n:]
        return q, dq, th, dth

    def d_of(y: np.ndarray) -> np.ndarray:
        ev0 = jets[0].evaluate(*state_of(y, jets[0]))
        v0 = np.linalg.solve(ev0.beta, -ev0.alpha)
        out = []
        for jt in jets[1:]:
            ev = jt.evaluate(*state_of(y, jt))
            out.append(ev.alpha + ev.beta @ v0 - ev0.alpha - ev0.beta @ v0)
        return np.array(out)  # (p, n)

    return d_of


def chain_fields_fd(
    params: RobotParams,
    uncertain: Sequence[UncertainParameter],
    q_d: np.ndarray,
    jet: ChainJet | None = None,
) -> list[list[tuple[UncertainParameter, float, np.ndarray]]]:
    """Per link i and parameter (u, d0, dd): d_j(e) ≈ d0 + Σ_kl dd[k, l] e[k, link l], the
    constant and linear terms of :func:`chain_field_values` at the set-point (central
    differences with a 1e-4 step)."""
    jet = jet or ChainJet(params)
    d_of = chain_field_values(params, uncertain, q_d, jet)
    r, n = jet.order, params.n_links
    y0 = np.zeros((r, n))
    y0[0] = q_d
    d0 = d_of(y0)
    hstep = 1e-4
    # grads[j, i, k, l] = d d_{j, link i} / d y[k, link l] (central differences).
    grads = np.zeros((len(uncertain), n, r, n))
    for l_ in range(n):
        for k in range(r):
            yp, ym = y0.copy(), y0.copy()
            yp[k, l_] += hstep
            ym[k, l_] -= hstep
            grads[:, :, k, l_] = (d_of(yp) - d_of(ym)) / (2 * hstep)
    return [[(u, float(d0[j, i]), grads[j, i]) for j, u in enumerate(uncertain)] for i in range(n)]

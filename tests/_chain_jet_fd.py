"""Today's n-link jets before the analytic chain dynamics, kept as a test reference.

The ChainJet of fjr_mj up to 18623a7: T(q, q', q'') from ``mj_inverse`` of the nominal MjModel
(springs and dampers off, motor speeds 0), M(q) from ``mj_fullM``, one call per row, and the
time derivatives of T along the state's jet from 5-point central stencils (error O(h⁴), step
h = 5e-3 / (1 + max_k |q^(k)|^(1/k))). Verbatim apart from the names, so that the tests can
state how far the exact jets are from what the controllers used to compute.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from fjr_mj.controllers.feedback_linearization import (
    ChainJetEvaluation,
    _friction_arrays,
    _require_linear_springs,
    f2_friction,
    solve_stacked,
)
from fjr_mj.errors import ParameterError
from fjr_mj.model import ModelIndex, build_model
from fjr_mj.params import RobotParams

# 5-point central stencils (error O(h⁴)): f'(0) and f''(0) from f(-2h..2h).
_D1 = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0
_D2 = np.array([-1.0, 16.0, -30.0, 16.0, -1.0]) / 12.0
_NODES = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])


class FiniteDifferenceChainJet:
    """Jets of the link angles of an n-link FJR from its nominal MjModel.

    Args:
        nominal: the controller's nominal parameters (never the plant's).
        step: the jet's time step h = step / (1 + max_k |q^(k)|^(1/k)), s.

    Raises:
        ParameterError: mixed D = 0 and D > 0 joints, or a cubic spring.
    """

    def __init__(self, nominal: RobotParams, *, step: float = 5e-3) -> None:
        _require_linear_springs(nominal)
        d = np.array([j.damping for j in nominal.joints])
        if np.any(d > 0) and not np.all(d > 0):
            raise ParameterError(
                f"joint.damping: the n-link linearization needs every D = 0 or every D > 0, "
                f"got {d.tolist()}"
            )
        self._mj = mujoco
        self.params = nominal
        self.n = nominal.n_links
        self.order = 3 if np.all(d > 0) else 4
        self.step = float(step)
        model = build_model(nominal)
        # Springs and dampers are off, and the motor speeds are held at 0 (so the friction
        # plugin's f2(0) = 0): T is M q'' + bias only; fv, K, D and f2 are added here per joint.
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SPRING) | int(
            mujoco.mjtDisableBit.mjDSBL_DAMPER
        )
        self.model = model
        self.data = mujoco.MjData(model)
        idx = ModelIndex.from_model(model)
        self._lq, self._lv = np.asarray(idx.link_qpos), np.asarray(idx.link_dof)
        self._mq, self._mv = np.asarray(idx.motor_qpos), np.asarray(idx.motor_dof)
        self._full = np.zeros((model.nv, model.nv))
        self.k = np.array([j.stiffness for j in nominal.joints])
        self.d = d
        self.fv = np.array([lk.viscous for lk in nominal.links])
        self.j = np.array([m.inertia for m in nominal.motors])
        self.bm = np.array([m.damping_total for m in nominal.motors])
        self.g = np.array([m.gain for m in nominal.motors])
        self._fr = _friction_arrays(nominal)

    def link_torque(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """T(q, q', q'') = M(q) q'' + C + g(q) + fv q' on the link joints, N m, (n,)."""
        d = self.data
        d.qpos[:] = 0.0
        d.qvel[:] = 0.0
        d.qacc[:] = 0.0
        d.qpos[self._lq] = q
        d.qpos[self._mq] = q
        d.qvel[self._lv] = dq
        d.qacc[self._lv] = ddq
        self._mj.mj_inverse(self.model, d)
        return d.qfrc_inverse[self._lv] + self.fv * dq

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) of the link joints, (n, n)."""
        self.link_torque(q, np.zeros(self.n), np.zeros(self.n))
        self._mj.mj_fullM(self.model, self.data, self._full)
        return self._full[np.ix_(self._lv, self._lv)].copy()

    def _torques(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """:meth:`link_torque` of each row of (m, n) arrays, (m, n) (one mj_inverse per row)."""
        out = np.empty(q.shape)
        for i in range(q.shape[0]):
            out[i] = self.link_torque(q[i], dq[i], ddq[i])
        return out

    def _h(self, jet: list[np.ndarray]) -> np.ndarray:
        """Per row the jet's time step, (m,), from the row's largest derivatives."""
        w = np.zeros(jet[0].shape[0])
        for k, x in enumerate(jet[1:], start=1):
            w = np.maximum(w, np.max(np.abs(x), axis=1) ** (1.0 / k))
        return self.step / (1.0 + w)

    def _along(self, jet: list[np.ndarray], h: np.ndarray) -> np.ndarray:
        """T at the 5 nodes t = -2h..2h along q(t) = Σ q^(k) t^k / k!, shape (m, 5, n)."""
        rows = jet[0].shape[0]
        out = np.empty((rows, 5, self.n))
        m = len(jet)
        for r, node in enumerate(_NODES):
            t = (node * h)[:, None]
            # q^(i)(t) = Σ_{k≥i} q^(k) t^(k-i)/(k-i)!
            derivs = []
            for i in range(3):
                acc = np.zeros((rows, self.n))
                for k in range(i, m):
                    acc = acc + jet[k] * t ** (k - i) / math.factorial(k - i)
                derivs.append(acc)
            out[:, r] = self._torques(*derivs)
        return out

    def evaluate(
        self, q: np.ndarray, dq: np.ndarray, theta: np.ndarray, dtheta: np.ndarray
    ) -> ChainJetEvaluation:
        """Output jet and q^(r) = α + β V at the state (see :class:`ChainJetEvaluation`)."""
        ev = self.evaluate_batch(
            *(np.asarray(x, dtype=float).reshape(1, self.n) for x in (q, dq, theta, dtheta))
        )
        return ChainJetEvaluation(ev.order, ev.jet[0], ev.alpha[0], ev.beta[0], ev.mass_matrix[0])

    def evaluate_batch(
        self, q: np.ndarray, dq: np.ndarray, theta: np.ndarray, dtheta: np.ndarray
    ) -> ChainJetEvaluation:
        """:meth:`evaluate` at m states at once: (m, n) arrays in; every field of the result has
        a leading m (jet (m, r, n), alpha (m, n), beta and mass_matrix (m, n, n)).

        The MuJoCo calls (mj_inverse, mj_fullM) run row by row; the arithmetic is vectorised,
        and each row's numbers are those of :meth:`evaluate` on that row alone.
        """
        rows, n = q.shape
        mass = np.empty((rows, n, n))
        bias = np.empty((rows, n))
        zero = np.zeros(n)
        ix = np.ix_(self._lv, self._lv)
        for i in range(rows):
            # M(q) from the mj_inverse call of the bias torque (qM depends on q only).
            bias[i] = self.link_torque(q[i], dq[i], zero)
            self._mj.mj_fullM(self.model, self.data, self._full)
            mass[i] = self._full[ix]
        uc = self.k * (theta - q) + self.d * (dtheta - dq)
        q2 = solve_stacked(mass, uc - bias)
        f2 = f2_friction(dtheta, *self._fr)
        th2_0 = (-self.bm * dtheta - f2 - uc) / self.j  # θ'' at V = 0
        dth2_dv = self.g / self.j
        jet2 = [q, dq, q2]
        h = self._h(jet2)
        t1 = _D1 @ self._along(jet2, h) / h[:, None]  # dT/dt with q''' = 0
        if self.order == 3:
            alpha = solve_stacked(mass, self.k * (dtheta - dq) + self.d * (th2_0 - q2) - t1)
            beta = np.linalg.solve(mass, np.broadcast_to(np.diag(self.d * dth2_dv), mass.shape))
            return ChainJetEvaluation(3, np.stack(jet2, axis=1), alpha, beta, mass)
        q3 = solve_stacked(mass, self.k * (dtheta - dq) - t1)
        jet3 = [q, dq, q2, q3]
        h = self._h(jet3)
        t2 = _D2 @ self._along(jet3, h) / (h * h)[:, None]  # d²T/dt² with q'''' = 0
        alpha = solve_stacked(mass, self.k * (th2_0 - q2) - t2)
        beta = np.linalg.solve(mass, np.broadcast_to(np.diag(self.k * dth2_dv), mass.shape))
        return ChainJetEvaluation(4, np.stack(jet3, axis=1), alpha, beta, mass)

    def static_theta(self, q: np.ndarray) -> np.ndarray:
        """θ holding the chain at rest at q: q + K⁻¹ T(q, 0, 0)."""
        q = np.asarray(q, dtype=float)
        return q + self.link_torque(q, np.zeros(self.n), np.zeros(self.n)) / self.k

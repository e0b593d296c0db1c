"""LQR baseline ``lqr``: state feedback on the plant linearised at the target equilibrium, any n.

:func:`linearize_at_rest` gives (A, B) of the nominal plant at rest at q_d in
x = [q − q_d, q', θ − θ_d, θ'], u = V − V_hold (:func:`link_mass_matrix`: M(q_d) from the
nominal MjModel for n > 1); :class:`LQRController` applies V = V_hold − K_lqr x, K_lqr from the
continuous Riccati equation, re-designed (and cached) whenever the set-point changes;
:class:`LQRSettings` holds the weights and ``friction_slope``. The linearization:
docs/design.md, section 'The plant linearised at rest'.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla

from fjr_mj.controllers.base import (
    BatchControllerBase,
    BatchMeasurement,
    BatchReference,
    RowGroups,
)
from fjr_mj.controllers.chain import (
    gravity_jacobian,
    gravity_torque,
    spring_deflection_for_torque,
)
from fjr_mj.errors import ParameterError
from fjr_mj.numbers import finite_tuple
from fjr_mj.params import RobotParams

__all__ = ["LQRSettings", "LQRController", "linearize_at_rest", "link_mass_matrix"]


@dataclass(frozen=True)
class LQRSettings:
    """Settings of the ``lqr`` controller.

    Attributes:
        q: state weights on [q - q_d, q', θ - θ_d, θ'] (rad, rad/s): a scalar (all), 4 numbers
            (the same per joint) or 4 n numbers (the full diagonal, blocks of n).
        r: voltage weight, 1/V²: a scalar or n numbers.
        friction_slope: include f2'(0) = fc α in the linearization.
    """

    q: Any = (100.0, 1.0, 1.0, 1.0)
    r: Any = 0.1
    friction_slope: bool = False

    def __post_init__(self) -> None:
        q = finite_tuple("lqr.q", self.q)
        if any(not v >= 0 for v in q):
            raise ParameterError(f"lqr.q: expected weights >= 0, got {list(q)}")
        object.__setattr__(self, "q", q)
        r = finite_tuple("lqr.r", self.r)
        if any(not v > 0 for v in r):
            raise ParameterError(f"lqr.r: expected positive weights, got {list(r)}")
        object.__setattr__(self, "r", r)
        if not isinstance(self.friction_slope, bool):
            raise ParameterError(
                f"lqr.friction_slope: expected true or false, got {self.friction_slope!r}"
            )

    def weights(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(Q (4n, 4n), R (n, n)) for n joints. Raises ParameterError on a wrong length."""
        q = np.asarray(self.q)
        if q.size == 1:
            qd = np.full(4 * n, q[0])
        elif q.size == 4:
            qd = np.repeat(q, n)
        elif q.size == 4 * n:
            qd = q
        else:
            raise ParameterError(
                f"lqr.q: expected 1, 4 or {4 * n} weights for {n} links, got {q.size}"
            )
        r = np.asarray(self.r)
        if r.size == 1:
            rd = np.full(n, r[0])
        elif r.size == n:
            rd = r
        else:
            raise ParameterError(f"lqr.r: expected 1 or {n} weights for {n} links, got {r.size}")
        return np.diag(qd), np.diag(rd)


class _MassMatrix:
    """M(q) of the links from the nominal MjModel (built once: compiling a model while the
    simulator's friction hook is installed fails, so never build inside the control loop)."""

    def __init__(self, params: RobotParams) -> None:
        import mujoco

        from fjr_mj.model import ModelIndex, build_model

        self._mj = mujoco
        self.n = params.n_links
        self.single = params.links[0].inertia if self.n == 1 else None
        if self.n == 1:
            return
        self.model = build_model(params)
        self.data = mujoco.MjData(self.model)
        idx = ModelIndex.from_model(self.model)
        self._lq, self._mq = np.asarray(idx.link_qpos), np.asarray(idx.motor_qpos)
        self._lv = np.asarray(idx.link_dof)
        self._full = np.zeros((self.model.nv, self.model.nv))

    def __call__(self, q: np.ndarray) -> np.ndarray:
        if self.single is not None:
            return np.array([[self.single]])
        d = self.data
        d.qpos[self._lq] = q
        d.qpos[self._mq] = q
        self._mj.mj_fwdPosition(self.model, d)  # computes qM; no passive forces, no callback
        self._mj.mj_fullM(self.model, d, self._full)
        return self._full[np.ix_(self._lv, self._lv)].copy()


def link_mass_matrix(params: RobotParams, q: np.ndarray) -> np.ndarray:
    """M(q) of the links, (n, n): I for one link, the nominal MjModel's for n > 1."""
    if params.n_links == 1:
        return np.array([[params.links[0].inertia]])
    return _MassMatrix(params)(np.asarray(q, dtype=float))


def linearize_at_rest(
    params: RobotParams,
    q_d: np.ndarray,
    *,
    friction_slope: bool = False,
    mass_matrix: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(A (4n, 4n), B (4n, n)) of the nominal plant at rest at q_d."""
    q_d = np.asarray(q_d, dtype=float)
    n = params.n_links
    m = link_mass_matrix(params, q_d) if mass_matrix is None else mass_matrix
    minv = np.linalg.inv(m)
    gq = gravity_jacobian(params, q_d)
    k = np.diag([j.stiffness for j in params.joints])
    if any(j.stiffness_cubic != 0.0 for j in params.joints):
        tau = gravity_torque(params, q_d)
        dl = spring_deflection_for_torque(params, tau)
        k = np.diag(
            [
                j.stiffness + 3 * j.stiffness_cubic * x**2
                for j, x in zip(params.joints, dl, strict=True)
            ]
        )
    d = np.diag([j.damping for j in params.joints])
    fv = np.diag([lk.viscous for lk in params.links])
    jm = np.diag([mo.inertia for mo in params.motors])
    cf = np.diag([f.coulomb * f.alpha if friction_slope else 0.0 for f in params.frictions])
    bm = np.diag([mo.damping_total for mo in params.motors]) + cf
    g = np.diag([mo.gain for mo in params.motors])
    jinv = np.linalg.inv(jm)
    z, eye = np.zeros((n, n)), np.eye(n)
    a = np.block(
        [
            [z, eye, z, z],
            [-minv @ (gq + k), -minv @ (fv + d), minv @ k, minv @ d],
            [z, z, z, eye],
            [jinv @ k, jinv @ d, -jinv @ k, -jinv @ (bm + d)],
        ]
    )
    b = np.vstack([z, z, z, jinv @ g])
    return a, b


class LQRController(BatchControllerBase):
    """LQR about the target equilibrium + holding voltage.

    Batch evaluation: rows are grouped by their design (set-point), and the law is one stacked
    product on all rows (per-row gains when the set-points differ).
    """

    def __init__(
        self, nominal: RobotParams, settings: LQRSettings | Mapping[str, Any], control_dt: float
    ) -> None:
        if not isinstance(settings, LQRSettings):
            settings = LQRSettings(**dict(settings))
        self.params = nominal
        self.settings = settings
        self.control_dt = control_dt
        self.n = nominal.n_links
        self.Q, self.R = settings.weights(self.n)
        self._gain_v = np.array([mo.gain for mo in nominal.motors])
        self._mass = _MassMatrix(nominal) if self.n > 1 else None
        self._cache: dict[tuple[float, ...], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._last: tuple[float, ...] | None = None
        self.reset()

    @staticmethod
    def _key(q_d: np.ndarray) -> tuple[float, ...]:
        # Set-points equal to 1e-12 rad share a design (the first one seen).
        return tuple(np.round(q_d, 12).tolist())

    def design(self, q_d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K_lqr (n, 4n), θ_d (n,), V_hold (n,)) at the set-point q_d (cached)."""
        q_d = np.asarray(q_d, dtype=float).reshape(self.n)
        key = self._key(q_d)
        hit = self._cache.get(key)
        if hit is not None:
            self._last = key
            return hit
        mass = None if self._mass is None else self._mass(q_d)
        a, b = linearize_at_rest(
            self.params, q_d, friction_slope=self.settings.friction_slope, mass_matrix=mass
        )
        p = sla.solve_continuous_are(a, b, self.Q, self.R)
        k = np.linalg.solve(self.R, b.T @ p)
        tau = gravity_torque(self.params, q_d)
        theta_d = q_d + spring_deflection_for_torque(self.params, tau)
        out = (k, theta_d, tau / self._gain_v)
        if len(self._cache) > 256:
            self._cache.clear()
        self._cache[key] = out
        self._last = key
        return out

    def _reset_rows(self) -> None:
        self._groups = RowGroups(lambda q: np.round(q, 12))
        # The rows' law, refreshed when a set-point changes: K_lqr transposed (4n, n), θ_d and
        # V_hold (n,) of one design for all rows, or stacked per row (nsim, ...) for several.
        self._law: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def _batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        if self._groups.update(ref.q):
            designs = [(rows, self.design(ref.q[row])) for row, rows in self._groups.groups]
            if len(designs) == 1:
                k, theta_d, v_hold = designs[0][1]
                self._law = (k.T.copy(), theta_d, v_hold)
            else:
                n = self.n
                kt = np.empty((self.nsim, 4 * n, n))
                theta_d, v_hold = np.empty(self._shape), np.empty(self._shape)
                for rows, (k, th, vh) in designs:
                    kt[rows], theta_d[rows], v_hold[rows] = k.T, th, vh
                self._law = (kt, theta_d, v_hold)
        assert self._law is not None
        kt, theta_d, v_hold = self._law
        x = np.concatenate((meas.q - ref.q, meas.dq, meas.theta - theta_d, meas.dtheta), axis=1)
        # A stack of one-row products (per-row gains or one broadcast): each row's sums run in
        # the same order for any number of rows, unlike one (nsim, 4n) @ (4n, n) BLAS product.
        return v_hold - (x[:, None, :] @ kt)[:, 0]

    def info(self) -> dict[str, Any]:
        s = self.settings
        out: dict[str, Any] = {
            "type": "lqr",
            "q": list(s.q),
            "r": list(s.r),
            "friction_slope": s.friction_slope,
        }
        if self._last is not None:
            out["gain_at_last_target"] = self._cache[self._last][0].tolist()
        return out

"""LQR baseline ``lqr``: state feedback on the plant linearised at the target equilibrium, any n.

:func:`linearize_at_rest` gives (A, B) of the nominal plant at rest at q_d in
x = [q − q_d, q', θ − θ_d, θ'], u = V − V_hold (:func:`link_mass_matrix`: M(q_d) from the
nominal MjModel for n > 1); :class:`LQRController` applies V = V_hold − K_lqr x, K_lqr from the
continuous Riccati equation, re-designed (and cached) whenever the set-point changes;
:class:`LQRSettings` holds the weights and ``friction_slope``. With ``integral`` (``model`` or
``error``) V = V_hold − K x̂ − K_x (x − x̂) − K_I e_I: K the plain LQR, [K_x, K_I] the LQR of
the plant augmented with e_I' = q − q_d (weight ``q_integral``), x̂ the nominal closed loop
under the plain law (``model``, as for the H∞ laws; e_I' = q − q̂) or the rest point
(``error``: x̂ = 0, e_I' = q − q_d). The nominal response is the plain LQR's; the deviation
x − x̂ and e_I have the augmented design's closed-loop poles. The bound
``integral_limit: auto`` is sized by the largest load the drive can hold
(:func:`~fjr_mj.controllers.integral.drive_integral_limit`). The linearization and the
integral: docs/design.md, sections 'The plant linearised at rest' and 'Baselines'.
"""

from __future__ import annotations

import math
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
    cached_design,
)
from fjr_mj.controllers.chain import (
    gravity_jacobian,
    gravity_torque,
    spring_deflection_for_torque,
)
from fjr_mj.controllers.feedback_linearization import SingleLinkFJR
from fjr_mj.controllers.integral import (
    IntegralState,
    LinearLoop,
    NominalLoop,
    drive_integral_limit,
    parse_integral_limit,
    steady_integral,
    voltage_limits,
)
from fjr_mj.errors import ParameterError
from fjr_mj.numbers import finite_tuple
from fjr_mj.params import RobotParams

__all__ = [
    "LQRSettings",
    "LQRController",
    "LQRDesign",
    "LQR_INTEGRAL_MODES",
    "linearize_at_rest",
    "link_mass_matrix",
    "augmented_plant",
    "MassMatrix",
]

#: What the integral state of ``lqr`` integrates (``none``: no integral state).
LQR_INTEGRAL_MODES = ("none", "model", "error")


@dataclass(frozen=True)
class LQRSettings:
    """Settings of the ``lqr`` controller.

    Attributes:
        q: state weights on [q - q_d, q', θ - θ_d, θ'] (rad, rad/s): a scalar (all), 4 numbers
            (the same per joint) or 4 n numbers (the full diagonal, blocks of n).
        r: voltage weight, 1/V²: a scalar or n numbers.
        friction_slope: include f2'(0) = fc α in the linearization.
        integral: ``none`` (no integral state), ``model`` (e_I' = q − q̂, q̂ the link angle of
            the nominal closed loop without integral: eq. 40 with friction for one link, the
            linear design for n links or cubic springs) or ``error`` (e_I' = q − q_d).
        q_integral: weight on e_I, 1/(rad s)²: a scalar or n numbers.
        integral_limit: |e_I| bound, rad s, or ``auto``: per joint the e_I that balances the
            largest load the drive can hold (docs/design.md, 'The integral sized by the drive').
    """

    q: Any = (100.0, 1.0, 1.0, 1.0)
    r: Any = 0.1
    friction_slope: bool = False
    integral: str = "none"
    q_integral: Any = 100.0
    integral_limit: Any = "auto"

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
        if self.integral not in LQR_INTEGRAL_MODES:
            raise ParameterError(
                f"lqr.integral: expected one of {', '.join(LQR_INTEGRAL_MODES)}, got "
                f"{self.integral!r}"
            )
        qi = finite_tuple("lqr.q_integral", self.q_integral)
        if any(not v > 0 for v in qi):
            raise ParameterError(f"lqr.q_integral: expected positive weights, got {list(qi)}")
        object.__setattr__(self, "q_integral", qi)
        parse_integral_limit("lqr.integral_limit", self.integral_limit)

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

    def integral_weight(self, n: int) -> np.ndarray:
        """The weight on e_I (n, n). Raises ParameterError on a wrong length."""
        qi = np.asarray(self.q_integral)
        if qi.size not in (1, n):
            raise ParameterError(
                f"lqr.q_integral: expected 1 or {n} weights for {n} links, got {qi.size}"
            )
        return np.diag(np.broadcast_to(qi, (n,)).astype(float))


class MassMatrix:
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
    return MassMatrix(params)(np.asarray(q, dtype=float))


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


def augmented_plant(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A_a (5n, 5n), B_a (5n, n)): the plant (A, B) in x = [q − q_d, q', θ − θ_d, θ'] with
    the integral states e_I' = q − q_d appended."""
    n = b.shape[1]
    a_a = np.zeros((5 * n, 5 * n))
    a_a[: 4 * n, : 4 * n] = a
    a_a[4 * n :, :n] = np.eye(n)
    return a_a, np.vstack([b, np.zeros((n, n))])


@dataclass(frozen=True)
class LQRDesign:
    """One set-point's design.

    Attributes:
        k: K (n, 4n) of the plain LQR (no integral), V/rad and V s/rad. theta_d, v_hold: the
        rest point's motor angles (rad) and voltages (V), (n,). a, b: the linearised plant.
        k_dev, k_int: [K_x, K_I] (n, 5n) of the LQR of the plant augmented with e_I (None
        without integral). limit: the |e_I| bound per joint, rad s (None: none).
        load_integral: S (n, n), the e_I that balances a constant link torque τ at rest:
        e_I* = S τ (None without integral).
    """

    k: np.ndarray
    theta_d: np.ndarray
    v_hold: np.ndarray
    a: np.ndarray
    b: np.ndarray
    k_dev: np.ndarray | None = None
    k_int: np.ndarray | None = None
    limit: np.ndarray | None = None
    load_integral: np.ndarray | None = None


class LQRController(BatchControllerBase):
    """LQR about the target equilibrium + holding voltage (+ the integral: module docstring).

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
        self.n = n = nominal.n_links
        self.Q, self.R = settings.weights(n)
        self.integral = settings.integral != "none"
        if self.integral:
            self.Q_int = settings.integral_weight(n)
        self._gain_v = np.array([mo.gain for mo in nominal.motors])
        self._vlim = voltage_limits(nominal)
        self._mass = MassMatrix(nominal) if n > 1 else None
        self._cache: dict[tuple[float, ...], LQRDesign] = {}
        self._last: tuple[float, ...] | None = None
        self._limit = parse_integral_limit("lqr.integral_limit", settings.integral_limit)
        self._integ = IntegralState(n, math.inf, self._vlim)
        self._loop: NominalLoop | LinearLoop | None = None
        if settings.integral == "model":
            single = n == 1 and nominal.joints[0].stiffness_cubic == 0.0
            if single:
                self._loop = NominalLoop(SingleLinkFJR.from_params(nominal), float(self._vlim[0]))
            else:
                self._loop = LinearLoop()
        self.reset()

    @staticmethod
    def _key(q_d: np.ndarray) -> tuple[float, ...]:
        # Set-points equal to 1e-12 rad share a design (the first one seen).
        return tuple(np.round(q_d, 12).tolist())

    def design(self, q_d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K (n, 4n), θ_d (n,), V_hold (n,)) at the set-point q_d (cached; K of the plain LQR)."""
        d = self.full_design(q_d)
        return d.k, d.theta_d, d.v_hold

    def full_design(self, q_d: np.ndarray) -> LQRDesign:
        """The :class:`LQRDesign` at the set-point q_d (cached)."""
        q_d = np.asarray(q_d, dtype=float).reshape(self.n)
        key = self._key(q_d)
        hit = cached_design(self._cache, key, lambda: self._design(q_d))
        self._last = key
        return hit

    def _design(self, q_d: np.ndarray) -> LQRDesign:
        n = self.n
        mass = link_mass_matrix(self.params, q_d) if self._mass is None else self._mass(q_d)
        a, b = linearize_at_rest(
            self.params, q_d, friction_slope=self.settings.friction_slope, mass_matrix=mass
        )
        tau = gravity_torque(self.params, q_d)
        theta_d = q_d + spring_deflection_for_torque(self.params, tau)
        v_hold = tau / self._gain_v
        p = sla.solve_continuous_are(a, b, self.Q, self.R)
        k = np.linalg.solve(self.R, b.T @ p)
        if not self.integral:
            return LQRDesign(k, theta_d, v_hold, a, b)
        a_a, b_a = augmented_plant(a, b)
        q_a = np.zeros((5 * n, 5 * n))
        q_a[: 4 * n, : 4 * n], q_a[4 * n :, 4 * n :] = self.Q, self.Q_int
        p = sla.solve_continuous_are(a_a, b_a, q_a, self.R)
        k_a = np.linalg.solve(self.R, b_a.T @ p)
        k_x, k_i = k_a[:, : 4 * n], k_a[:, 4 * n :]
        # A constant link torque τ enters the q'' rows as M⁻¹ τ.
        e_load = np.zeros((5 * n, n))
        e_load[n : 2 * n] = np.linalg.inv(mass)
        s_load = steady_integral(a_a - b_a @ k_a, e_load, slice(4 * n, 5 * n))
        limit = self._limit
        if limit is None:
            lim = drive_integral_limit(s_load, self._gain_v, self._capacity(k_x), v_hold)
        else:
            lim = np.full(n, limit)
        return LQRDesign(k, theta_d, v_hold, a, b, k_x, k_i, lim, s_load)

    def _capacity(self, k_x: np.ndarray) -> np.ndarray:
        """Per motor the drive's capacity V_cap: its voltage limit, or where none is set the
        design's own peak: the voltage of a π step of that joint from rest, |K_qq + K_qθ| π."""
        n = self.n
        own = np.abs(np.diagonal(k_x[:, :n]) + np.diagonal(k_x[:, 2 * n : 3 * n])) * math.pi
        return np.where(np.isfinite(self._vlim), self._vlim, own)

    def _reset_rows(self) -> None:
        self._groups = RowGroups(lambda q: np.round(q, 12))
        # The rows' law, refreshed when a set-point changes: K_x transposed (4n, n), θ_d and
        # V_hold (n,) of one design for all rows, or stacked per row (nsim, ...) for several;
        # with the integral also K_I transposed (n, n) (or per row).
        self._law: tuple[np.ndarray, ...] | None = None
        self._integ.reset_batch(self.nsim)
        if self._loop is not None:
            self._loop.reset_batch(self.nsim)

    def _refresh(self, ref: BatchReference) -> None:
        designs = [(rows, self.full_design(ref.q[row])) for row, rows in self._groups.groups]
        n = self.n
        if len(designs) == 1:
            d = designs[0][1]
            kit = d.k_int.T.copy() if d.k_int is not None else np.zeros((n, n))
            kxt = d.k_dev.T.copy() if d.k_dev is not None else d.k.T.copy()
            self._law = (d.k.T.copy(), d.theta_d, d.v_hold, kit, kxt)
        else:
            kt = np.empty((self.nsim, 4 * n, n))
            kxt = np.empty((self.nsim, 4 * n, n))
            kit = np.zeros((self.nsim, n, n))
            theta_d, v_hold = np.empty(self._shape), np.empty(self._shape)
            for rows, d in designs:
                kt[rows], theta_d[rows], v_hold[rows] = d.k.T, d.theta_d, d.v_hold
                kxt[rows] = (d.k if d.k_dev is None else d.k_dev).T
                if d.k_int is not None:
                    kit[rows] = d.k_int.T
            self._law = (kt, theta_d, v_hold, kit, kxt)
        if not self.integral:
            return
        lim = np.empty(self._shape)
        dv_de = np.empty(self._shape)
        for rows, d in designs:
            assert d.limit is not None and d.k_int is not None
            lim[rows], dv_de[rows] = d.limit, -np.diagonal(d.k_int)
        self._integ.limit, self._dv_de = lim, dv_de
        if isinstance(self._loop, LinearLoop):
            self._loop.set_model(
                [
                    (
                        rows,
                        self._key(ref.q[row]),
                        d.a,
                        d.b,
                        np.concatenate((ref.q[row], np.zeros(n), d.theta_d, np.zeros(n))),
                    )
                    for (rows, d), (row, _) in zip(designs, self._groups.groups, strict=True)
                ]
            )

    def _law_volts(self, x: np.ndarray, which: int = 0) -> np.ndarray:
        """V_hold − K x per row (``which`` 4: −K_x x, without V_hold), x (m, 4n) deviations."""
        assert self._law is not None
        kt, v_hold = self._law[which], self._law[2]
        # A stack of one-row products (per-row gains or one broadcast): each row's sums run in
        # the same order for any number of rows, unlike one (nsim, 4n) @ (4n, n) BLAS product.
        out = (x[:, None, :] @ kt)[:, 0]
        return v_hold - out if which == 0 else -out

    def _batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        """V = V_hold − K x̂ − K_x (x − x̂) − K_I e_I (x̂ the nominal loop's deviation; 0 for
        ``error``; no integral: V_hold − K x): the nominal response is the plain LQR's, and the
        deviation x − x̂ with e_I has the augmented design's closed loop."""
        if self._groups.update(ref.q):
            self._refresh(ref)
        assert self._law is not None
        theta_d, kit = self._law[1], self._law[3]
        x = np.concatenate((meas.q - ref.q, meas.dq, meas.theta - theta_d, meas.dtheta), axis=1)
        if not self.integral:
            return self._law_volts(x)
        xn = np.zeros_like(x) if self._loop is None else self._nominal_state(meas, ref)
        integrand = meas.q - ref.q - xn[:, : self.n]
        e_int = self._integ.update(meas.t, integrand, self._dv_de)
        volts = self._law_volts(xn) + self._law_volts(x - xn, 4) - (e_int[:, None, :] @ kit)[:, 0]
        self._integ.record(volts)
        return volts

    def _nominal_state(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        """x̂ (nsim, 4n), the nominal closed loop's deviation at meas.t; it then holds the plain
        law's voltage V_hold − K x̂ at its own state."""
        assert self._law is not None
        theta_d, v_hold = self._law[1], self._law[2]
        loop = self._loop
        if isinstance(loop, NominalLoop):
            nm = loop.advance(meas.t, meas)
            xn = np.concatenate((nm.q - ref.q, nm.dq, nm.theta - theta_d, nm.dtheta), axis=1)
            loop.hold(self._law_volts(xn)[:, 0])
        else:
            assert isinstance(loop, LinearLoop)
            xs = np.concatenate((meas.q, meas.dq, meas.theta, meas.dtheta), axis=1)
            xa = loop.advance(meas.t, xs)
            z = np.zeros_like(ref.q)
            xn = xa - np.concatenate((ref.q, z, theta_d + z, z), axis=1)
            loop.hold(self._law_volts(xn) - v_hold)
        return xn

    def info(self) -> dict[str, Any]:
        s = self.settings
        out: dict[str, Any] = {
            "type": "lqr",
            "q": list(s.q),
            "r": list(s.r),
            "friction_slope": s.friction_slope,
            "integral": s.integral,
        }
        if self.integral:
            out["q_integral"] = list(s.q_integral)
            out["integral_limit"] = s.integral_limit
        if self._last is not None:
            d = self._cache[self._last]
            out["gain_at_last_target"] = d.k.tolist()
            if d.k_dev is not None and d.k_int is not None and d.limit is not None:
                out["deviation_gain_at_last_target"] = d.k_dev.tolist()
                out["integral_gain_at_last_target"] = d.k_int.tolist()
                out["integral_limit_at_last_target"] = d.limit.tolist()
        return out

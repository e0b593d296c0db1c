"""PID baseline ``pid``: PID on the link error through the motor voltage, any n (per joint).

    e = r − q,   e_I' = e,
    V = V_hold(q_d) + kp e + ki e_I + kd (r' − q')

V_hold = g_i(q_d) / G_i is the static holding voltage of the nominal model (gravity
compensation; G = Km/R). r is the reference seen by the loop: with ``reference_filter: true``
(default) the set-point through the prefilter F(s) = ki / (kd s² + kp s + ki), started at the
measured angle (a two-degree-of-freedom PID: F cancels the PID's zeros, so from q_d to q the
rigid model below is the pure (s + ω)³, without the zeros' overshoot and without the step's
kick); with ``false``, r = q_d (and r' its derivative). On a joint where F is not stable
(kp ≤ 0: gravity stiffer than the design, e.g. the base of a hanging chain) r = q_d there.

Default tuning (no explicit gains): pole placement on the *rigid-joint* model of joint i at the
set-point, (M_ii + J_i) q'' + (fv_i + Bm_i) q' + (∂g_i/∂q_i) q = G_i V, closed with the PID:

    (M_ii + J_i) s³ + (fv_i + Bm_i + G kd) s² + (∂g_i/∂q_i + G kp) s + G ki = (M_ii + J_i) (s + ω)³

    kd = (3 ω J_t − B_t) / G,   kp = (3 ω² J_t − ∂g/∂q) / G,   ki = ω³ J_t / G,

J_t = M_ii(q_d) + J_i, B_t = fv_i + Bm_i, with ω = ``bandwidth_fraction`` × ω_j and
ω_j = sqrt(K_i (1/M_ii + 1/J_i)) the joint's resonance (link against rotor on the spring): the
rigid model holds well below it; 0.3 of it (default) keeps the flexible loop's poles
damped (ζ ≥ 0.26 on the paper's arms over 0–180°; docs/design.md, section 'Baselines'). The
flexible loop's own poles (the rule places the rigid model's, not these) are in
:meth:`PIDController.info`. Anti-windup: |e_I| ≤ ``integral_limit`` (``auto``: the e_I that
balances the largest load the drive can hold, (V_cap + |V_hold|)/|ki|) and conditional
integration under the voltage limit.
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
from fjr_mj.controllers.chain import gravity_jacobian, gravity_torque
from fjr_mj.controllers.integral import (
    IntegralState,
    drive_integral_limit,
    parse_integral_limit,
    voltage_limits,
)
from fjr_mj.controllers.lqr import MassMatrix, linearize_at_rest
from fjr_mj.errors import ParameterError
from fjr_mj.numbers import finite
from fjr_mj.params import RobotParams

__all__ = ["PIDSettings", "PIDController", "PIDDesign", "rigid_rule_gains"]


@dataclass(frozen=True)
class PIDSettings:
    """Settings of the ``pid`` controller.

    Attributes:
        kp, ki, kd: explicit gains (V/rad, V/(rad s), V s/rad), the same on every joint; all
            three or none (None: the tuning rule at each set-point).
        bandwidth_fraction: the rule's ω as a fraction of the joint resonance ω_j (> 0).
        gravity_compensation: add the holding voltage g(q_d)/G.
        reference_filter: the prefilter F(s) on the set-point (two-degree-of-freedom PID).
        integral_limit: |e_I| bound, rad s, or ``auto`` (sized by the drive).
    """

    kp: float | None = None
    ki: float | None = None
    kd: float | None = None
    bandwidth_fraction: float = 0.3
    gravity_compensation: bool = True
    reference_filter: bool = True
    integral_limit: Any = "auto"

    def __post_init__(self) -> None:
        given = [g is not None for g in (self.kp, self.ki, self.kd)]
        if any(given) and not all(given):
            raise ParameterError(
                f"pid: give all of kp, ki, kd or none of them (the tuning rule), got "
                f"kp={self.kp!r}, ki={self.ki!r}, kd={self.kd!r}"
            )
        if all(given):
            finite("pid.kp", self.kp)
            finite("pid.ki", self.ki, nonneg=True)
            finite("pid.kd", self.kd, nonneg=True)
        finite("pid.bandwidth_fraction", self.bandwidth_fraction, positive=True)
        if not isinstance(self.gravity_compensation, bool):
            raise ParameterError(
                f"pid.gravity_compensation: expected true or false, got "
                f"{self.gravity_compensation!r}"
            )
        if not isinstance(self.reference_filter, bool):
            raise ParameterError(
                f"pid.reference_filter: expected true or false, got {self.reference_filter!r}"
            )
        parse_integral_limit("pid.integral_limit", self.integral_limit)

    @property
    def explicit(self) -> bool:
        return self.kp is not None


def rigid_rule_gains(
    j_total: np.ndarray, b_total: np.ndarray, g_q: np.ndarray, gain: np.ndarray, omega: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(kp, ki, kd) per joint placing the rigid model's three poles at −ω (module docstring)."""
    kd = (3.0 * omega * j_total - b_total) / gain
    kp = (3.0 * omega**2 * j_total - g_q) / gain
    ki = omega**3 * j_total / gain
    return kp, ki, kd


@dataclass(frozen=True)
class PIDDesign:
    """One set-point's gains (n,) each, holding voltage (n,), ω (n,, rad/s; nan when the gains
    are explicit) and the |e_I| bound (n,, rad s)."""

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    v_hold: np.ndarray
    omega: np.ndarray
    limit: np.ndarray


class PIDController(BatchControllerBase):
    """PID on the link error + gravity compensation + anti-windup (module docstring).

    Batch evaluation: rows are grouped by set-point (gains and V_hold per group), the law is
    elementwise on (nsim, n) arrays.
    """

    def __init__(
        self, nominal: RobotParams, settings: PIDSettings | Mapping[str, Any], control_dt: float
    ) -> None:
        if not isinstance(settings, PIDSettings):
            settings = PIDSettings(**dict(settings))
        self.params = nominal
        self.settings = settings
        self.control_dt = control_dt
        self.n = nominal.n_links
        self._gain = np.array([m.gain for m in nominal.motors])
        self._vlim = voltage_limits(nominal)
        self._mass = MassMatrix(nominal)
        self._limit = parse_integral_limit("pid.integral_limit", settings.integral_limit)
        self._integ = IntegralState(self.n, math.inf, self._vlim)
        self._cache: dict[tuple[float, ...], PIDDesign] = {}
        self._last: tuple[float, ...] | None = None
        self.reset()

    @staticmethod
    def _key(q_d: np.ndarray) -> tuple[float, ...]:
        return tuple(np.round(q_d, 12).tolist())

    def design(self, q_d: np.ndarray) -> PIDDesign:
        """The gains, V_hold and bound at the set-point q_d (n,) (cached)."""
        q_d = np.asarray(q_d, dtype=float).reshape(self.n)
        key = self._key(q_d)
        hit = cached_design(self._cache, key, lambda: self._design(q_d))
        self._last = key
        return hit

    def _design(self, q_d: np.ndarray) -> PIDDesign:
        p, s, n = self.params, self.settings, self.n
        v_hold = gravity_torque(p, q_d) / self._gain
        if not s.gravity_compensation:
            v_hold = np.zeros(n)
        if s.explicit:
            kp, ki, kd = (np.full(n, float(v)) for v in (s.kp, s.ki, s.kd))  # type: ignore[arg-type]
            omega = np.full(n, math.nan)
        else:
            m_ii = np.diagonal(self._mass(q_d)).copy()
            j_m = np.array([mo.inertia for mo in p.motors])
            k_j = np.array([jt.stiffness for jt in p.joints])
            omega = s.bandwidth_fraction * np.sqrt(k_j * (1.0 / m_ii + 1.0 / j_m))
            b_t = np.array(
                [lk.viscous + mo.damping_total for lk, mo in zip(p.links, p.motors, strict=True)]
            )
            g_q = np.diagonal(gravity_jacobian(p, q_d)).copy()
            kp, ki, kd = rigid_rule_gains(m_ii + j_m, b_t, g_q, self._gain, omega)
        if self._limit is not None:
            limit = np.full(n, self._limit)
        elif not np.all(ki > 0):
            limit = np.full(n, math.inf)  # no integral action to size
        else:
            # e_I* = −τ/(G ki) at rest (G V = g − τ, V = V_hold + ki e_I): S = −diag(1/(G ki)).
            v_cap = np.where(np.isfinite(self._vlim), self._vlim, np.abs(kp) * math.pi)
            s_load = np.diag(-1.0 / (self._gain * ki))
            limit = drive_integral_limit(s_load, self._gain, v_cap, v_hold)
        return PIDDesign(kp, ki, kd, v_hold, omega, limit)

    def closed_loop(self, q_d: np.ndarray) -> np.ndarray:
        """The loop linearised at rest at q_d (5n, 5n) in [x, e_I], x = [q − q_d, q', θ − θ_d,
        θ'], e_I' = −(q − q_d) (the law's convention e = q_d − q)."""
        q_d = np.asarray(q_d, dtype=float).reshape(self.n)
        d = self.design(q_d)
        n = self.n
        a, b = linearize_at_rest(self.params, q_d, mass_matrix=self._mass(q_d))
        k = np.zeros((n, 5 * n))  # u = V − V_hold = k [x, e_I]
        idx = np.arange(n)
        k[idx, idx], k[idx, n + idx], k[idx, 4 * n + idx] = -d.kp, -d.kd, d.ki
        out = np.zeros((5 * n, 5 * n))
        out[: 4 * n, : 4 * n] = a
        out[4 * n :, :n] = -np.eye(n)
        out[: 4 * n] += b @ k
        return out

    def _reset_rows(self) -> None:
        self._groups = RowGroups(lambda q: np.round(q, 12))
        self._integ.reset_batch(self.nsim)
        self._rows: tuple[np.ndarray, ...] = ()
        self._filter: np.ndarray | None = None  # (nsim, n, 2): r, r'
        self._t: float | None = None
        self._disc: tuple[float, np.ndarray, np.ndarray] | None = None  # h, Φ, Γ per row
        self._filtered = np.zeros(self._shape, dtype=bool)

    def _refresh(self, ref: BatchReference) -> None:
        out = [np.empty(self._shape) for _ in range(5)]
        for row, rows in self._groups.groups:
            d = self.design(ref.q[row])
            for arr, val in zip(out, (d.kp, d.ki, d.kd, d.v_hold, d.limit), strict=True):
                arr[rows] = val
        self._rows = tuple(out[:4])
        self._integ.limit = out[4]
        self._disc = None
        # The prefilter where it is stable (kp, ki, kd > 0: Hurwitz); elsewhere r = q_d.
        self._filtered = (out[0] > 0) & (out[1] > 0) & (out[2] > 0)

    def _filter_matrices(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Φ (nsim, n, 2, 2) and Γ (nsim, n, 2) of the prefilter held over h (exact; h to
        1e-12 s, so the control period's round-off in t does not redo the matrices)."""
        h = round(h, 12)
        if self._disc is not None and self._disc[0] == h:
            return self._disc[1], self._disc[2]
        kp, ki, kd, _ = self._rows
        phi = np.empty(self._shape + (2, 2))
        gam = np.empty(self._shape + (2,))
        seen: dict[tuple[float, float, float], tuple[np.ndarray, np.ndarray]] = {}
        for i in range(self.nsim):
            for j in range(self.n):
                key = (float(kp[i, j]), float(ki[i, j]), float(kd[i, j]))
                if not self._filtered[i, j]:
                    key = (1.0, 1.0, 1.0)  # unused (r = q_d there): any stable filter
                if key not in seen:
                    big = np.zeros((3, 3))
                    big[0, 1] = 1.0
                    big[1] = (-key[1] / key[2], -key[0] / key[2], key[1] / key[2])
                    e = sla.expm(big * h)
                    seen[key] = (e[:2, :2], e[:2, 2])
                phi[i, j], gam[i, j] = seen[key]
        self._disc = (h, phi, gam)
        return phi, gam

    def _reference(self, meas: BatchMeasurement, ref: BatchReference) -> tuple[Any, Any]:
        """(r, r') (nsim, n) each: the prefiltered set-point, or q_d and its derivative."""
        if not self.settings.reference_filter:
            return ref.q, ref.derivative(1)
        if self._filter is None or self._t is None:
            self._filter = np.stack((meas.q, meas.dq), axis=-1).astype(float)
        elif meas.t > self._t:
            phi, gam = self._filter_matrices(meas.t - self._t)
            # q_d held over the interval (the reference at the interval's start)
            x = self._filter
            self._filter = (phi @ x[..., None])[..., 0] + gam * self._q_held[..., None]
        self._t = meas.t
        self._q_held = np.array(ref.q, dtype=float)
        f = self._filtered
        return (
            np.where(f, self._filter[..., 0], ref.q),
            np.where(f, self._filter[..., 1], ref.derivative(1)),
        )

    def _batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        if self._groups.update(ref.q):
            self._refresh(ref)
        kp, ki, kd, v_hold = self._rows
        r, dr = self._reference(meas, ref)
        e = r - meas.q
        e_int = self._integ.update(meas.t, e, ki)
        volts = v_hold + kp * e + ki * e_int + kd * (dr - meas.dq)
        self._integ.record(volts)
        return volts

    def info(self) -> dict[str, Any]:
        s = self.settings
        out: dict[str, Any] = {
            "type": "pid",
            "kp": s.kp,
            "ki": s.ki,
            "kd": s.kd,
            "bandwidth_fraction": s.bandwidth_fraction,
            "gravity_compensation": s.gravity_compensation,
            "reference_filter": s.reference_filter,
            "integral_limit": s.integral_limit,
        }
        if self._last is not None:
            d = self._cache[self._last]
            q_d = np.array(self._last)
            poles = np.linalg.eigvals(self.closed_loop(q_d))
            out["at_last_target"] = {
                "kp": d.kp.tolist(),
                "ki": d.ki.tolist(),
                "kd": d.kd.tolist(),
                "omega_rad_s": [None if math.isnan(w) else float(w) for w in d.omega],
                "integral_limit": d.limit.tolist(),
                "closed_loop_poles": [[float(z.real), float(z.imag)] for z in poles],
            }
        return out

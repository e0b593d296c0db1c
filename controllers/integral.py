"""Integral action of the H∞ laws: the state e_I, what it integrates, and its anti-windup.

The games of ``fl_hinf`` and ``nl_hinf`` carry e_I as their last state (penalty q6 e_I, eq. 32).
Setting ``integral``: ``model`` (default; e_I' = q − q̂, q̂ the link angle of the nominal closed
loop run alongside the plant: :class:`NominalLoop` for one link, :class:`ChainLoop` for n),
``error`` (e_I' = q − q_d) or ``band`` (q − q_d inside ``integral_band_deg``). Anti-windup:
|e_I| ≤ ``integral_limit`` and conditional integration under a nominal voltage limit
(:class:`IntegralState`). The modes and the evidence behind the default: docs/design.md,
section 'Integral action'.

The baselines (``lqr``, ``pid``, ``fl``) use the same state; ``lqr`` on n links runs its linear
design as the nominal loop (:class:`LinearLoop`). :func:`steady_integral` and
:func:`drive_integral_limit` size the bound from the largest load the drive can hold
(docs/design.md, section 'The integral sized by the drive').
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.linalg as sla

from fjr_mj.controllers.base import BatchMeasurement
from fjr_mj.controllers.feedback_linearization import SingleLinkFJR
from fjr_mj.errors import ParameterError
from fjr_mj.params import RobotParams

__all__ = [
    "INTEGRAL_MODES",
    "IntegralState",
    "NominalLoop",
    "ChainLoop",
    "LinearLoop",
    "voltage_limits",
    "steady_integral",
    "drive_integral_limit",
    "parse_integral_limit",
]

INTEGRAL_MODES = ("model", "error", "band")

#: Largest RK4 step of the nominal loop, s (the default control period: h |λ| ≈ 0.03 for the
#: fastest mode, −(fv + D)/I ≈ −32 s⁻¹, so one RK4 step per interval is exact to ~1e-9).
NOMINAL_STEP_S = 1e-3


def voltage_limits(params: RobotParams) -> np.ndarray:
    """Per motor the nominal model's voltage limit, V (inf where none is set), (n,)."""
    return np.array(
        [math.inf if m.voltage_limit is None else float(m.voltage_limit) for m in params.motors]
    )


class IntegralState:
    """e_I per row and joint: the rectangle rule at the control rate, with anti-windup.

    Args:
        n: joints. limit: |e_I| bound, rad s (a float; or an array broadcast to (nsim, n),
            set on the attribute ``limit``, per row and joint). voltage_limit: (n,) per motor
            (inf: none).
        band: (mode ``band``) integrate only while |integrand| < band, rad.
    """

    def __init__(
        self, n: int, limit: float, voltage_limit: np.ndarray, band: float = math.inf
    ) -> None:
        self.n, self.band = n, float(band)
        self.limit: Any = float(limit)
        self.voltage_limit = np.asarray(voltage_limit, dtype=float).reshape(n)
        self.conditional = bool(np.isfinite(self.voltage_limit).any())
        self.reset_batch(1)

    def reset_batch(self, nsim: int) -> None:
        self.value = np.zeros((nsim, self.n))
        self._t: float | None = None
        self._v_last: np.ndarray | None = None

    def update(
        self, t: float, integrand: np.ndarray, dv_de: np.ndarray | None = None
    ) -> np.ndarray:
        """Advance to time t with the rows' integrands (nsim, n); the integrals (nsim, n).

        ``dv_de`` (nsim, n): the sign of ∂V/∂e_I per row and joint (the law's linear gain on
        e_I through β), for conditional integration on saturation.
        """
        if self._t is not None:
            dt = t - self._t if t > self._t else 0.0
            x = integrand
            if self.band != math.inf:
                x = x * (np.abs(x) < self.band)
            if self.conditional and self._v_last is not None and dv_de is not None:
                v = self._v_last
                push = (np.abs(v) >= self.voltage_limit) & (v * dv_de * x > 0.0)
                x = np.where(push, 0.0, x)
            # np.clip's values, without its Python-level overhead.
            self.value = np.minimum(np.maximum(self.value + dt * x, -self.limit), self.limit)
        self._t = t
        return self.value

    def record(self, v: np.ndarray) -> None:
        """The command of this step (nsim, n), before the motors' saturation."""
        if self.conditional:
            self._v_last = np.array(v, dtype=float)


class NominalLoop:
    """The nominal single-link plant in closed loop with the law without its integral, per row.

    Eq. 40 with the motor friction (the model of :class:`SingleLinkFJR`), RK4 with the voltage
    held over each control interval (steps of at most :data:`NOMINAL_STEP_S`), the voltage
    clipped at the nominal limit. It starts at the first measured state; the controller calls
    :meth:`advance` each control step and :meth:`hold` with the law's voltage at the
    returned state.
    """

    def __init__(self, model: SingleLinkFJR, voltage_limit: float = math.inf) -> None:
        self.model = model
        self.voltage_limit = float(voltage_limit)
        m = model
        fc, mu_k, alpha, beta = m.friction
        self._c = (
            m.stiffness, m.damping, m.mgl, m.fv, 1.0 / m.inertia, 1.0 / m.motor_inertia,
            m.gain, m.bm, fc * mu_k, fc * (1.0 - mu_k), alpha, beta,
        )  # fmt: skip
        self.reset_batch(1)

    def reset_batch(self, nsim: int) -> None:
        self.state: np.ndarray | None = None  # rows q, q', θ, θ', (4, nsim)
        self._t: float | None = None
        self._v = np.zeros(nsim)

    def _rhs(self, s: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The state's derivative (4, nsim) at s (4, nsim) under the voltages v (nsim,)."""
        k, d, mgl, fv, inv_i, inv_j, gain, bm, f_kin, f_static, alpha, beta = self._c
        q, dq, th, dth = s
        out = np.empty_like(s)
        uc = k * (th - q) + d * (dth - dq)
        # Feeny–Moon f2(θ') = fc (mu_k + (1 − mu_k) sech(β θ')) tanh(α θ') (paper eq. 9).
        f2 = (f_kin + f_static / np.cosh(beta * dth)) * np.tanh(alpha * dth)
        out[0] = dq
        out[1] = (uc - mgl * np.sin(q) - fv * dq) * inv_i
        out[2] = dth
        out[3] = (gain * v - bm * dth - f2 - uc) * inv_j
        return out

    def advance(self, t: float, meas: BatchMeasurement) -> BatchMeasurement:
        """The nominal loop's state at time t (from the measured one at the first call)."""
        if self.state is None or self._t is None:
            self.state = np.array([x[:, 0] for x in (meas.q, meas.dq, meas.theta, meas.dtheta)])
        elif t > self._t:
            steps = max(1, math.ceil((t - self._t) / NOMINAL_STEP_S - 1e-9))
            h = (t - self._t) / steps
            s, v = self.state, self._v
            # the four states stacked: each RK4 stage is one operation on all of them, with
            # the same elementwise arithmetic (and so the same bits) as state by state
            for _ in range(steps):
                k1 = self._rhs(s, v)
                k2 = self._rhs(s + (0.5 * h) * k1, v)
                k3 = self._rhs(s + (0.5 * h) * k2, v)
                k4 = self._rhs(s + h * k3, v)
                s = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            self.state = s
        self._t = t
        s = self.state
        return BatchMeasurement(t, s[0][:, None], s[1][:, None], s[2][:, None], s[3][:, None])

    def hold(self, v: np.ndarray) -> None:
        """The voltage (nsim,) the nominal loop holds until the next call."""
        lim = self.voltage_limit
        self._v = np.minimum(np.maximum(v, -lim), lim) if lim != math.inf else np.array(v)


class ChainLoop:
    """The nominal n-link output chain e^(r) = u in closed loop with the law without its
    integral, per row (exact for the jets' linearization of the nominal plant, which makes
    the output error obey the chain; the drive's saturation is not modelled).

    The chain with the input held over an interval h is advanced exactly:
    e_k(t + h) = Σ_{j ≥ k} e_j h^(j−k)/(j−k)! + u h^(r−k)/(r−k)!.
    """

    def __init__(self, order: int) -> None:
        self.order = order
        self.reset_batch(1)

    def reset_batch(self, nsim: int) -> None:
        self.state: np.ndarray | None = None  # (nsim, r, n)
        self._t: float | None = None
        self._u: np.ndarray | None = None

    def advance(self, t: float, err: np.ndarray) -> np.ndarray:
        """The chain's error jet (nsim, r, n) at time t (the measured one at the first call)."""
        r = self.order
        if self.state is None or self._t is None or self._u is None:
            self.state = np.array(err, dtype=float)
        elif t > self._t:
            h = t - self._t
            e, u = self.state, self._u
            new = np.empty_like(e)
            for k in range(r):
                acc = u * (h ** (r - k) / math.factorial(r - k))
                for j in range(r - 1, k - 1, -1):
                    acc = acc + e[:, j] * (h ** (j - k) / math.factorial(j - k))
                new[:, k] = acc
            self.state = new
        self._t = t
        return self.state

    def hold(self, u: np.ndarray) -> None:
        """The chain input (nsim, n) held until the next call."""
        self._u = np.array(u, dtype=float)


class LinearLoop:
    """A linear design's closed loop x' = A x + B u, u = −K x, per row, the input held over each
    control interval (advanced exactly: x ← Φ x + Γ u with [Φ Γ] the top rows of
    expm([[A, B], [0, 0]] h)). The nominal loop of a law designed on the plant linearised at
    rest (``lqr`` on n links): its state is the deviation from the set-point's equilibrium.
    """

    def __init__(self) -> None:
        self._cache: dict[tuple[Any, float], tuple[np.ndarray, np.ndarray]] = {}
        self.reset_batch(1)

    def reset_batch(self, nsim: int) -> None:
        self.state: np.ndarray | None = None  # (nsim, N)
        self._t: float | None = None
        self._u: np.ndarray | None = None
        self._model: list[tuple[Any, Any, np.ndarray, np.ndarray, np.ndarray]] = []

    def set_model(self, groups: list[tuple[Any, Any, np.ndarray, np.ndarray, np.ndarray]]) -> None:
        """Per group of rows ``(rows, key, A, B, x_eq)``: the rows' linear model about the rest
        point x_eq (N,) (key: a design id). The state is absolute: x' = A (x − x_eq) + B u."""
        self._model = groups

    def _discrete(self, key: Any, a: np.ndarray, b: np.ndarray, h: float) -> tuple[Any, Any]:
        hit = self._cache.get((key, h))
        if hit is None:
            n, m = a.shape[0], b.shape[1]
            big = np.zeros((n + m, n + m))
            big[:n, :n], big[:n, n:] = a, b
            e = sla.expm(big * h)
            hit = (e[:n, :n].T.copy(), e[:n, n:].T.copy())  # transposed: rows @ Φᵀ
            if len(self._cache) > 512:
                self._cache.clear()
            self._cache[(key, h)] = hit
        return hit

    def advance(self, t: float, x: np.ndarray) -> np.ndarray:
        """The loop's state (nsim, N) at time t (the measured state x at the first call)."""
        if self.state is None or self._t is None or self._u is None:
            self.state = np.array(x, dtype=float)
        elif t > self._t:
            h = t - self._t
            new = np.empty_like(self.state)
            for rows, key, a, b, x_eq in self._model:
                phi_t, gam_t = self._discrete(key, a, b, h)
                new[rows] = (self.state[rows] - x_eq) @ phi_t + self._u[rows] @ gam_t + x_eq
            self.state = new
        self._t = t
        return self.state

    def hold(self, u: np.ndarray) -> None:
        """The input (nsim, m) held until the next call."""
        self._u = np.array(u, dtype=float)


def steady_integral(a_z: np.ndarray, b_z: np.ndarray, int_rows: Any) -> np.ndarray:
    """The integral states that balance constant inputs at steady state: S with e_I* = S w.

    For a stable closed loop z' = A_z z + B_z w (z holding the integral states at ``int_rows``),
    a constant w gives the rest point z* = −A_z⁻¹ B_z w; S = (−A_z⁻¹ B_z)[int_rows], (n_I, n_w).
    """
    return -np.linalg.solve(a_z, b_z)[int_rows]


def drive_integral_limit(
    s_load: np.ndarray, gain: np.ndarray, v_cap: np.ndarray, v_hold: np.ndarray
) -> np.ndarray:
    """Per joint the |e_I| bound that lets every load the drive can hold be removed, rad s.

    At rest on the target the motors carry gravity and the load: G V = g(q_d) − τ_ext
    (per joint), so a drive of capacity V_cap holds a load on joint j up to
    |τ_j| ≤ G_j (V_cap,j + |V_hold,j|) (the favourable sign; V_hold = g/G). With e_I* = S τ
    (:func:`steady_integral` with τ as input) the bound is the largest |e_I,i| over that box:
    Σ_j |S_ij| G_j (V_cap,j + |V_hold,j|).
    """
    tau_max = np.asarray(gain) * (np.asarray(v_cap) + np.abs(np.asarray(v_hold)))
    return np.abs(np.asarray(s_load)) @ tau_max


def parse_integral_limit(setting: str, value: Any) -> float | None:
    """``integral_limit``: a positive number (rad s) or ``auto`` (None: sized by the drive)."""
    if isinstance(value, str) and value == "auto":
        return None
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not ok or not math.isfinite(float(value)) or not float(value) > 0:
        raise ParameterError(
            f"{setting}: expected a positive number (rad s) or 'auto', got {value!r}"
        )
    return float(value)

"""Feedback linearization of flexible-joint robots: the closed forms and the jet method.

State s = (q, q', θ, θ') per joint, voltage V. Three linearizations live here (the controller
:mod:`fjr_mj.controllers.fl` wraps them through :mod:`fjr_mj.controllers.linearization`):
:class:`SingleLinkFJR` ``flat_*``, the exact flat output y = q + a q' + b θ of one link (any
D ≥ 0); :class:`SingleLinkFJR` ``paper_*``, the paper's 4-chain (eq. 41–46, one link); and
:class:`ChainJet`, exact for n links, by differentiating the analytic chain dynamics
(:mod:`~fjr_mj.controllers.chain_dynamics`) along the state's jet. No MuJoCo import. Derivations:
docs/design.md, section 'Feedback linearization'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fjr_mj.controllers.chain_dynamics import ChainDynamics
from fjr_mj.errors import FjrError, ParameterError
from fjr_mj.friction import feeny_moon
from fjr_mj.params import RobotParams

__all__ = [
    "LinearizationSingularError",
    "SingleLinkFJR",
    "PaperCoefficients",
    "table_v_coefficients",
    "ChainJet",
    "ChainJetEvaluation",
    "f2_friction",
    "flat_output_jet",
    "paper_chain_rhs",
    "solve_stacked",
]


class LinearizationSingularError(FjrError):
    """The linearizing decoupling gain β vanishes (or nearly) where the law is needed."""


def f2_friction(v: np.ndarray | float, fc: Any, mu_k: Any, alpha: Any, beta: Any) -> np.ndarray:
    """Feeny–Moon f2(v) = fc (mu_k + (1 - mu_k) sech(beta v)) tanh(alpha v) (paper eq. 9).

    Positional form of :func:`fjr_mj.friction.feeny_moon` (which imports no MuJoCo).
    """
    return feeny_moon(v, coulomb=fc, mu_k=mu_k, alpha=alpha, beta=beta)


def _friction_arrays(params: RobotParams) -> tuple[np.ndarray, ...]:
    fr = params.frictions
    return tuple(
        np.array([getattr(f, k) for f in fr], dtype=float)
        for k in ("coulomb", "mu_k", "alpha", "beta")
    )


def _require_linear_springs(params: RobotParams) -> None:
    for i, j in enumerate(params.joints):
        if j.stiffness_cubic != 0.0:
            raise ParameterError(
                f"joint[{i + 1}].stiffness_cubic: feedback linearization here assumes a linear "
                f"spring (K3 = 0), got {j.stiffness_cubic!r}"
            )


@dataclass(frozen=True)
class PaperCoefficients:
    """The coefficients of the paper's 4-chain (eq. 43, Table V in its general fv form).

    Attributes (units 1/s, 1/s², 1/s³ ... as their place in q'''' requires):
        a1N, a2N, a3N: of q''', q'', q'. b1N: of sin q. b2N: of q' cos q.
        b3N: of (q'' cos q - q'² sin q). c1: of θ''' (dropped, w7). c2: of θ'' (dropped, w8).
        g: of V. f2: of the friction f2(θ') (K/(JI)).
    """

    a1N: float
    a2N: float
    a3N: float
    b1N: float
    b2N: float
    b3N: float
    c1: float
    c2: float
    g: float
    f2: float


@dataclass(frozen=True)
class SingleLinkFJR:
    """Scalar nominal parameters of a single-link FJR and its closed-form linearizations.

    Build with :meth:`from_params`. All state functions take s = (q, q', θ, θ') as floats, or as
    arrays of one shape (m,) (m states at once, elementwise: the controller's batch); stacked
    results (jets, states) then carry the state index last, (4, m).
    """

    inertia: float
    mgl: float
    fv: float
    stiffness: float
    damping: float
    motor_inertia: float
    bm: float
    gain: float
    friction: tuple[float, float, float, float]

    @classmethod
    def from_params(cls, params: RobotParams) -> SingleLinkFJR:
        """Raises: ParameterError for n ≠ 1 or a cubic spring."""
        if params.n_links != 1:
            raise ParameterError(
                f"model.links: the single-link closed form needs 1 link, got {params.n_links}"
            )
        _require_linear_springs(params)
        link, joint, motor, fr = (
            params.links[0],
            params.joints[0],
            params.motors[0],
            params.frictions[0],
        )
        return cls(
            inertia=link.inertia,
            mgl=link.mass * params.world.gravity * link.com,
            fv=link.viscous,
            stiffness=joint.stiffness,
            damping=joint.damping,
            motor_inertia=motor.inertia,
            bm=motor.damping_total,
            gain=motor.gain,
            friction=(fr.coulomb, fr.mu_k, fr.alpha, fr.beta),
        )

    # --- common pieces -------------------------------------------------------------------
    def f2(self, dtheta: Any) -> Any:
        out = f2_friction(dtheta, *self.friction)
        return out if out.ndim else float(out)

    def spring_torque(self, q: float, dq: float, theta: float, dtheta: float) -> float:
        """Uc = K (θ - q) + D (θ' - q'), N m."""
        return self.stiffness * (theta - q) + self.damping * (dtheta - dq)

    def ddq(self, q: float, dq: float, theta: float, dtheta: float) -> float:
        """q'' = (Uc - mgl sin q - fv q') / I, rad/s²."""
        uc = self.spring_torque(q, dq, theta, dtheta)
        return (uc - self.mgl * np.sin(q) - self.fv * dq) / self.inertia

    def ddtheta(self, q: float, dq: float, theta: float, dtheta: float, v: float) -> float:
        """θ'' = (G V - Bm θ' - f2(θ') - Uc) / J, rad/s²."""
        uc = self.spring_torque(q, dq, theta, dtheta)
        return (self.gain * v - self.bm * dtheta - self.f2(dtheta) - uc) / self.motor_inertia

    def dddq_without_dtheta2(self, q: float, dq: float, theta: float, dtheta: float) -> float:
        """q''' with the D θ'' term dropped: (K(θ'-q') - D q'' - mgl cos q q' - fv q'')/I."""
        return self._jerk0(dq, dtheta, self.ddq(q, dq, theta, dtheta), np.cos(q))

    def _jerk0(self, dq: Any, dtheta: Any, q2: Any, cq: Any) -> Any:
        """:meth:`dddq_without_dtheta2` from q'' and cos q."""
        return (
            self.stiffness * (dtheta - dq) - self.damping * q2 - self.mgl * cq * dq - self.fv * q2
        ) / self.inertia

    def dddq(self, q: float, dq: float, theta: float, dtheta: float, v: float) -> float:
        """The true q''' = (above) + D θ''(V) / I, rad/s³ (depends on the applied V if D > 0)."""
        return (
            self.dddq_without_dtheta2(q, dq, theta, dtheta)
            + self.damping * self.ddtheta(q, dq, theta, dtheta, v) / self.inertia
        )

    def static_theta(self, q: float) -> float:
        """θ that holds the link at rest at q: q + mgl sin q / K."""
        return q + self.mgl * np.sin(q) / self.stiffness

    def holding_voltage(self, q: float) -> float:
        """V that holds the arm at rest at q: mgl sin q / G."""
        return self.mgl * np.sin(q) / self.gain

    # --- 1. exact: the flat output -------------------------------------------------------
    @property
    def flat_denominator(self) -> float:
        """den = D² + D fv - I K."""
        d = self.damping
        return d * d + d * self.fv - self.inertia * self.stiffness

    def flat_coefficients(self) -> tuple[float, float]:
        """(a, b) of y = q + a q' + b θ. Raises ParameterError when den = 0 (no such output)."""
        d = self.damping
        if d == 0.0:
            return 0.0, 0.0
        den = self.flat_denominator
        if abs(den) <= 1e-9 * (d * d + d * self.fv + self.inertia * self.stiffness):
            raise ParameterError(
                "joint.damping: the flat output y = q + a q' + b θ needs D² + D fv ≠ I K, got "
                f"D² + D fv - I K = {den:g}; use exact_form 'jet' (output q, relative degree 3)"
            )
        return d * self.inertia / den, -d * d / den

    def flat_kappa(self, q: float) -> float:
        """κ(q): the coefficient of θ'' in y''''; β = κ G / J."""
        a, _ = self.flat_coefficients()
        i, k, d, fv = self.inertia, self.stiffness, self.damping, self.fv
        c1 = 1.0 - a * (d + fv) / i
        return c1 * k / i - c1 * (d + fv) * d / i**2 - a * (k + self.mgl * np.cos(q)) * d / i**2

    def flat_singular_angles(self) -> tuple[float, ...]:
        """Link angles in [0, π] where β = 0 (D² mgl cos q = D K fv - I K²); empty if none."""
        d = self.damping
        if d == 0.0 or self.mgl == 0.0:
            return ()
        c = (d * self.stiffness * self.fv - self.inertia * self.stiffness**2) / (d * d * self.mgl)
        if abs(c) > 1.0:
            return ()
        return (math.acos(c),)

    def check_flat_regular(self, margin: float = 0.05) -> None:
        """Raise when |κ(q)| falls below ``margin`` × its D = 0 value K/I for some angle q.

        Raises:
            LinearizationSingularError: with the singular angles and the remedy.
        """
        a, _ = self.flat_coefficients()
        kappa_min = min(abs(self.flat_kappa(0.0)), abs(self.flat_kappa(math.pi)))
        crosses = np.sign(self.flat_kappa(0.0)) != np.sign(self.flat_kappa(math.pi))
        scale = self.stiffness / self.inertia
        if crosses or kappa_min < margin * scale:
            ang = ", ".join(f"±{math.degrees(x):.1f}°" for x in self.flat_singular_angles())
            raise LinearizationSingularError(
                "linearization 'exact' (flat output): the decoupling gain β vanishes at link "
                f"angle(s) {ang or 'near 0 or 180°'} (D² mgl cos q = D K fv - I K² with mgl = "
                f"{self.mgl:g} N m); use exact_form 'jet' (output q, relative degree 3)"
            )

    def flat_jet(self, q: float, dq: float, theta: float, dtheta: float) -> np.ndarray:
        """[y, y', y'', y'''] of the flat output at state s (none depends on V), (4,) or (4, m)."""
        return self.flat_linearization(q, dq, theta, dtheta)[0]

    def flat_alpha_beta(
        self, q: float, dq: float, theta: float, dtheta: float
    ) -> tuple[float, float]:
        """(α, β) of y'''' = α(s) + β(s) V."""
        _, alpha, beta = self.flat_linearization(q, dq, theta, dtheta)
        return alpha, beta

    def flat_linearization(self, q: Any, dq: Any, theta: Any, dtheta: Any) -> tuple[Any, Any, Any]:
        """(:meth:`flat_jet`, α, β) at state s in one pass (:func:`flat_output_jet` with the
        measured friction f2(θ'))."""
        jet, alpha, beta = flat_output_jet(self, q, dq, theta, dtheta, friction=self.f2(dtheta))
        return np.array(jet), alpha, beta

    # --- 2. the paper's 4-chain ------------------------------------------------------------
    def paper_coefficients(self) -> PaperCoefficients:
        """Eq. 43 / Table V in the general (fv ≠ 0) form, docs/design.md, section
        'Feedback linearization' (cached)."""
        cached = self.__dict__.get("_paper_coefficients")
        if cached is None:
            cached = self._compute_paper_coefficients()
            object.__setattr__(self, "_paper_coefficients", cached)
        return cached

    def _compute_paper_coefficients(self) -> PaperCoefficients:
        i, j, k, d, fv, bm = (
            self.inertia,
            self.motor_inertia,
            self.stiffness,
            self.damping,
            self.fv,
            self.bm,
        )
        ji = j * i
        return PaperCoefficients(
            a1N=bm / j + (fv + d) / i,
            a2N=(k * (j + i) + bm * (fv + d)) / ji,
            a3N=k * (bm + fv) / ji,
            b1N=k * self.mgl / ji,
            b2N=self.mgl * bm / ji,
            b3N=self.mgl / i,
            c1=d / i,
            c2=d * bm / ji,
            g=k * self.gain / ji,
            f2=k / ji,
        )

    def paper_state(self, q: float, dq: float, theta: float, dtheta: float) -> np.ndarray:
        """x = [q, q', q'', q''' without the D θ'' term] (the loop-breaking choice), (4,)
        or (4, m)."""
        q2 = self.ddq(q, dq, theta, dtheta)
        return np.array([q, dq, q2, self._jerk0(dq, dtheta, q2, np.cos(q))])

    def paper_alpha_beta(self, x: np.ndarray, dtheta: Any) -> tuple[Any, float]:
        """(f_L + f_NL - (K/JI) f2(θ'), g) of eq. 42–45 at the chain state x (disturbance out)."""
        c = self.paper_coefficients()
        return paper_chain_rhs(c, x) - c.f2 * self.f2(dtheta), c.g


def _sin_cos(q: Any) -> tuple[Any, Any]:
    """(sin q, cos q) of a float, an array or a TaylorPoly (its exact truncated series)."""
    if hasattr(q, "sin"):
        return q.sin(), q.cos()
    return np.sin(q), np.cos(q)


def paper_chain_rhs(c: PaperCoefficients, x: Any, *, linear: bool = True) -> Any:
    """f_L + f_NL of eq. 43 at the chain state x = [x1, x2, x3, x4] (``linear=False``: f_NL only).

    f_L = −a1N x4 − a2N x3 − a3N x2, f_NL = −b1N sin x1 − b2N x2 cos x1 −
    b3N (x3 cos x1 − x2² sin x1). The paper's chain written once, for floats, arrays (the
    controllers) or :class:`~fjr_mj.controllers.polynomial.TaylorPoly` (the games' fields).
    """
    x1, x2, x3, x4 = x[0], x[1], x[2], x[3]
    s1, c1 = _sin_cos(x1)
    if not linear:
        return -c.b1N * s1 - c.b2N * x2 * c1 - c.b3N * (x3 * c1 - x2 * x2 * s1)
    return (
        -c.a1N * x4
        - c.a2N * x3
        - c.a3N * x2
        - c.b1N * s1
        - c.b2N * x2 * c1
        - c.b3N * (x3 * c1 - x2 * x2 * s1)
    )


def flat_output_jet(
    model: SingleLinkFJR, q: Any, dq: Any, theta: Any, dtheta: Any, *, friction: Any = 0.0
) -> tuple[list[Any], Any, Any]:
    """([y, y', y'', y'''], α, β) of the flat output y = q + a q' + b θ, y'''' = α + β V.

    The closed forms (docs/design.md, section 'Feedback linearization') written once, for
    floats, arrays (m states elementwise) or :class:`~fjr_mj.controllers.polynomial.TaylorPoly`
    (exact truncated arithmetic, sin q and cos q expanded exactly). ``friction`` is the motor
    friction f2(θ') (it enters through θ'' only: matched, cancelled by V); the games' series
    leave it out (0). With D = 0: y = q, the jet is Spong's.

    Returns:
        The jet rows (none depends on V), α(s) (at V = 0) and β(s) = κ(q) G / J.
    """
    a, b = model.flat_coefficients()
    i, k, d, fv, mgl = model.inertia, model.stiffness, model.damping, model.fv, model.mgl
    c1 = 1.0 - a * (d + fv) / i
    ai = a / i
    sq, cq = _sin_cos(q)
    uc = k * (theta - q) + d * (dtheta - dq)
    q2 = (uc - mgl * sq - fv * dq) / i  # ddq
    k_w = k * (dtheta - dq)
    mgl_cq = mgl * cq
    mgl_cq_dq = mgl_cq * dq
    q3_0 = (k_w - d * q2 - mgl_cq_dq - fv * q2) / i  # dddq_without_dtheta2
    cq_q2 = cq * q2
    sq_dq2 = sq * dq * dq
    jet = [
        q + a * dq + b * theta,
        dq + a * q2 + b * dtheta,
        c1 * q2 + ai * (k_w - mgl_cq_dq),
        c1 * q3_0 + ai * (-k * q2 - mgl * (cq_q2 - sq_dq2)),
    ]
    th2 = (0.0 - model.bm * dtheta - friction - uc) / model.motor_inertia  # at V = 0
    q3 = q3_0 + d * th2 / i
    k_mgl_cq = k + mgl_cq
    alpha = (
        c1 * (k * (th2 - q2) - (d + fv) * q3 + mgl * (sq_dq2 - cq_q2)) / i
        + ai * mgl * sq * dq * q2
        - ai * k_mgl_cq * q3
        + ai * mgl * (cq * dq**3 + 2.0 * sq * dq * q2)
    )
    # κ(q) G / J (flat_kappa with the cos q above).
    kappa = c1 * k / i - c1 * (d + fv) * d / i**2 - a * k_mgl_cq * d / i**2
    return jet, alpha, kappa * model.gain / model.motor_inertia


def table_v_coefficients(params: RobotParams) -> dict[str, float]:
    """The paper's Table V as printed (the fv = 0 derivation), for comparison only."""
    p = SingleLinkFJR.from_params(params)
    i, j, k, d, bm = p.inertia, p.motor_inertia, p.stiffness, p.damping, p.bm
    return {
        "a1N": bm / j + d / i,
        "a2N": ((j + i) * k + d * bm) / (j * i),
        "a3N": k * bm / (j * i),
        "b2N": p.mgl * bm / (j * i),
        "c2": d * bm / (j * i),
    }


# ----------------------------------------------------------------------------------------------
# 3. n links: the analytic chain of the MJCF model


@dataclass(frozen=True)
class ChainJetEvaluation:
    """What :meth:`ChainJet.evaluate` returns at one state (:meth:`ChainJet.evaluate_batch`:
    the same with a leading index of the state on every array).

    Attributes:
        order: relative degree r per joint (4 for D = 0, 3 for D > 0).
        jet: (r, n) rows q, q', ..., q^(r-1).
        alpha, beta: q^(r) = alpha + beta @ V; alpha (n,), beta (n, n).
        mass_matrix: M(q) of the links, (n, n).
    """

    order: int
    jet: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    mass_matrix: np.ndarray


def solve_stacked(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with a x = b for stacks a (m, n, n), b (m, n): for n ≤ 2 the adjugate's closed form,
    elementwise over the batch (a LAPACK call costs more than the arithmetic at this size),
    above one LAPACK solve per row; either way each row's bits do not depend on the others."""
    if a.shape[-1] <= 2:
        return _apply(_inverse(a), b)
    return np.linalg.solve(a, b[..., None])[..., 0]


def _apply(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """a x for stacks a (m, n, n), x (m, n): per column an elementwise product over the batch,
    added in the order k = 0, 1, ..., so that each row's sum runs in one order whatever m is
    (a BLAS product blocks by m; numpy's reduction along a short axis is slow)."""
    acc = a[:, :, 0] * x[:, None, 0]
    for k in range(1, x.shape[1]):
        acc = acc + a[:, :, k] * x[:, None, k]
    return acc


def _inverse(a: np.ndarray) -> np.ndarray:
    """a⁻¹ of a stack (m, n, n): the adjugate over the determinant for n ≤ 2 (elementwise, a
    few operations), LAPACK per matrix above (a symmetric positive M here: no pivot issue)."""
    n = a.shape[-1]
    if n == 1:
        return 1.0 / a
    if n == 2:
        a00, a01, a10, a11 = a[:, 0, 0], a[:, 0, 1], a[:, 1, 0], a[:, 1, 1]
        out = np.empty_like(a)
        det = a00 * a11 - a01 * a10
        out[:, 0, 0], out[:, 1, 1] = a11 / det, a00 / det
        out[:, 0, 1], out[:, 1, 0] = -a01 / det, -a10 / det
        return out
    return np.linalg.inv(a)


def _rows(*rows: np.ndarray) -> np.ndarray:
    """Stack (m, n) arrays into (m, len(rows), n) (np.stack without its wrapper's cost)."""
    out = np.empty((rows[0].shape[0], len(rows), rows[0].shape[1]))
    for i, r in enumerate(rows):
        out[:, i] = r
    return out


class ChainJet:
    """Jets of the link angles of an n-link FJR from the analytic chain dynamics.

    The links' T(q, q', q'') = M q'' + c + g + fv q' and its time derivatives along the state's
    jet come from :mod:`~fjr_mj.controllers.chain_dynamics` (exact Taylor coefficients, every
    body of the MJCF model included, pure numpy): a whole batch of states costs a fixed number
    of numpy operations, with no MuJoCo call.

    Args:
        nominal: the controller's nominal parameters (never the plant's).

    Raises:
        ParameterError: mixed D = 0 and D > 0 joints, or a cubic spring.
    """

    def __init__(self, nominal: RobotParams) -> None:
        _require_linear_springs(nominal)
        d = np.array([j.damping for j in nominal.joints])
        if np.any(d > 0) and not np.all(d > 0):
            raise ParameterError(
                f"joint.damping: the n-link linearization needs every D = 0 or every D > 0, "
                f"got {d.tolist()}"
            )
        self.params = nominal
        self.n = nominal.n_links
        self.order = 3 if np.all(d > 0) else 4
        self.dynamics = ChainDynamics.from_params(nominal)
        self.k = np.array([j.stiffness for j in nominal.joints])
        self.d = d
        self.fv = self.dynamics.viscous
        self.j = np.array([m.inertia for m in nominal.motors])
        self.bm = np.array([m.damping_total for m in nominal.motors])
        self.g = np.array([m.gain for m in nominal.motors])
        self._fr = _friction_arrays(nominal)
        fc, mk, fa, fb = self._fr
        # f2(θ') = fc (mk + (1 - mk) sech(fb θ')) tanh(fa θ') (eq. 9), sech(x) = 2 e / (1 + e²)
        # with e = exp(-|x|) (no overflow): the factors, fb ≥ 0
        self._f2 = (fc, mk, 2.0 * (1.0 - mk), fa, -fb)
        self._nbm_j, self._inv_j = -self.bm / self.j, 1.0 / self.j
        # β = M⁻¹ diag(b): b = D G / J (D > 0) or K G / J (D = 0), (n,)
        self._beta_diag = (self.d if self.order == 3 else self.k) * self.g / self.j

    def link_torque(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """T(q, q', q'') = M(q) q'' + C + g(q) + fv q' on the link joints, N m, (n,)."""
        rows = [np.asarray(x, dtype=float).reshape(1, self.n) for x in (q, dq, ddq)]
        return self.dynamics.torque(*rows)[0]

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) of the link joints, (n, n)."""
        return self.dynamics.mass_matrix(np.asarray(q, dtype=float).reshape(1, self.n))[0]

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

        M q'' = Uc - T(q, q', 0) gives q''. With D > 0: M q''' = K (θ' - q') + D (θ'' - q'')
        - T1, T1 the derivative of T along the jet with q''' = 0 (the M q''' part of dT/dt moved
        left). With D = 0: q''' = M⁻¹ (K (θ' - q') - T1) and M q'''' = K (θ'' - q'') - T2, T2
        the second derivative with q'''' = 0. θ'' = (G V - Bm θ' - f2(θ') - Uc) / J. A fixed
        number of numpy operations whatever m is; each row's numbers are those of
        :meth:`evaluate` on that row alone.
        """
        pt = self.dynamics.at(q, dq)
        mass = pt.mass_matrix
        inv = _inverse(mass)  # one inverse serves every solve below
        rel = dtheta - dq
        uc = self.k * (theta - q) + self.d * rel
        q2 = _apply(inv, uc - pt.bias)
        fc, mk, mk2, fa, nfb = self._f2
        e = np.exp(np.abs(dtheta) * nfb)
        f2 = fc * (mk + mk2 * e / (1.0 + e * e)) * np.tanh(fa * dtheta)
        th2_0 = self._nbm_j * dtheta - (f2 + uc) * self._inv_j  # θ'' at V = 0
        t1 = pt.torque_rate(q2)  # dT/dt with q''' = 0
        w = self.k * rel
        beta = inv * self._beta_diag
        if self.order == 3:
            alpha = _apply(inv, w + self.d * (th2_0 - q2) - t1)
            return ChainJetEvaluation(3, _rows(q, dq, q2), alpha, beta, mass)
        q3 = _apply(inv, w - t1)
        t2 = pt.torque_accel(q2, q3)  # d²T/dt² with q'''' = 0
        alpha = _apply(inv, self.k * (th2_0 - q2) - t2)
        return ChainJetEvaluation(4, _rows(q, dq, q2, q3), alpha, beta, mass)

    def static_theta(self, q: np.ndarray) -> np.ndarray:
        """θ holding the chain at rest at q: q + K⁻¹ T(q, 0, 0)."""
        q = np.asarray(q, dtype=float)
        return q + self.link_torque(q, np.zeros(self.n), np.zeros(self.n)) / self.k

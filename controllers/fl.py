"""Feedback-linearizing controller ``fl``: a linearization plus a linear outer loop, any n.

Per joint the linearized output y obeys y^(r) = α(s) + β(s) V; the law is

    V = β⁻¹ (v - α),        v = y_d^(r) - Σ_{i<r} k_i (y^(i) - y_d^(i))

with the gains k from the outer-loop design (:mod:`fjr_mj.controllers.outer`). Settings:

- ``linearization: exact`` — exact for D ≥ 0. ``exact_form: auto`` picks the closed-form flat
  output y = q + a q' + b θ (r = 4) for one link and the MjModel jet method for n links (output
  q; r = 4 for D = 0, r = 3 for D > 0). ``flat`` / ``jet`` force one of them (``jet`` works for
  n = 1 too, ``flat`` only for n = 1).
- ``linearization: paper`` — the paper's 4-chain (eq. 41–46) with the D-terms left out as
  disturbance and q''' taken without its D θ'' term (this breaks the algebraic loop through
  the held voltage; see :mod:`fjr_mj.controllers.feedback_linearization`). Single link only.

Reference: with ``feedforward: true`` (default) the reference's derivatives enter y_d^(i);
a set-point (a step: no derivatives) gives y_d^(i) = 0 for i ≥ 1. For the flat output with
D > 0, y_d = q_d + a q_d' + b θ_d needs the motor trajectory θ_d that makes q ≡ q_d; it obeys
the stable zero dynamics D(θ_d' - q_d') + K(θ_d - q_d) = I q_d'' + mgl sin q_d + fv q_d'
(rate K/D), which the controller integrates whenever the reference carries derivatives (a
Taylor step between calls, third-order accurate: its θ_d⁽⁴⁾ leaves out I q_d⁽⁵⁾/D); its
y_d'''' does not need q_d^(5) (its coefficient a + b I/D vanishes). For a set-point θ_d is
the static q_d + mgl sin q_d / K.

The model is always the nominal one (the constructor's params); the voltage is held by the
simulator over the control interval (no internal use of it, except by ``paper_jerk: held``).
In a batch every simulation carries the same number of reference derivatives, so whether
the zero dynamics run is decided for the whole batch.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fjr_mj.controllers.base import (
    BatchControllerBase,
    BatchMeasurement,
    BatchReference,
    Measurement,
    ReferenceSample,
)
from fjr_mj.controllers.feedback_linearization import ChainJet, SingleLinkFJR, _solve
from fjr_mj.controllers.outer import OuterLoopSettings, chain_gains, closed_chain
from fjr_mj.errors import ParameterError
from fjr_mj.params import RobotParams

__all__ = ["FLSettings", "FLController"]

_LINEARIZATIONS = ("exact", "paper")
_FORMS = ("auto", "flat", "jet")


@dataclass(frozen=True)
class FLSettings:
    """Settings of the ``fl`` controller.

    Attributes:
        linearization: ``exact`` or ``paper``.
        outer: the outer loop, a mapping (``{type: poles, poles: [...]}``, ``{type: lqr, q, r}``,
            ``{type: hinf, gamma, q, r, bw}``) or :class:`OuterLoopSettings`; default four (or
            r) repeated poles at -4 rad/s.
        exact_form: ``auto``, ``flat`` (single-link flat output) or ``jet`` (MjModel jets).
        feedforward: use the reference's derivatives (True) or treat every sample as a
            set-point (False).
        singular_margin: (flat) smallest admissible |β| relative to its D = 0 value.
        paper_jerk: (paper) how x4 = q''' is formed: ``dropped`` (default: without its D θ''
            term, as eq. 43 treats it) or ``held`` (with θ'' from the last, held voltage: the
            algebraic loop across samples of gain (a1N - k3) D / K; it diverges for the
            paper's numbers and exists to show that).
    """

    linearization: str = "exact"
    outer: Any = field(default_factory=OuterLoopSettings)
    exact_form: str = "auto"
    feedforward: bool = True
    singular_margin: float = 0.05
    paper_jerk: str = "dropped"

    def __post_init__(self) -> None:
        if self.paper_jerk not in ("dropped", "held"):
            raise ParameterError(
                f"fl.paper_jerk: expected one of dropped, held, got {self.paper_jerk!r}"
            )
        if self.linearization not in _LINEARIZATIONS:
            raise ParameterError(
                f"fl.linearization: expected one of {', '.join(_LINEARIZATIONS)}, got "
                f"{self.linearization!r}"
            )
        if self.exact_form not in _FORMS:
            raise ParameterError(
                f"fl.exact_form: expected one of {', '.join(_FORMS)}, got {self.exact_form!r}"
            )
        if not isinstance(self.feedforward, bool):
            raise ParameterError(
                f"fl.feedforward: expected true or false, got {self.feedforward!r}"
            )
        m = self.singular_margin
        if not (isinstance(m, (int, float)) and not isinstance(m, bool) and 0 <= m < 1):
            raise ParameterError(f"fl.singular_margin: expected a number in [0, 1), got {m!r}")
        try:
            outer = OuterLoopSettings.from_mapping(self.outer)
        except ParameterError as e:
            raise ParameterError(f"fl.{e}") from None
        object.__setattr__(self, "outer", outer)


class FLController(BatchControllerBase):
    """Feedback linearization + linear outer loop (see the module docstring).

    Args:
        nominal: the controller's model parameters.
        settings: :class:`FLSettings` (or a mapping of its fields).
        control_dt: control period, s (informational).

    Raises:
        ParameterError: ``paper`` or ``flat`` with n > 1, mixed D, cubic springs, bad outer loop.
        LinearizationSingularError: the flat output's β vanishes at a reachable angle.

    Batch evaluation (:meth:`batch`): the closed forms are elementwise over the rows; the jet
    form calls MuJoCo row by row and vectorises the rest. Per row: the integral outer loop,
    the θ_d zero dynamics of the flat output and the held voltage (``paper_jerk: held``).
    """

    def __init__(
        self, nominal: RobotParams, settings: FLSettings | Mapping[str, Any], control_dt: float
    ) -> None:
        if not isinstance(settings, FLSettings):
            settings = FLSettings(**dict(settings))
        self.params = nominal
        self.settings = settings
        self.control_dt = control_dt
        n = nominal.n_links
        self.n = n
        s = settings
        self._single: SingleLinkFJR | None = None
        self._jet: ChainJet | None = None
        if s.linearization == "paper":
            if n != 1:
                raise ParameterError(
                    f"fl.linearization 'paper': the paper's 4-chain (eq. 41-46) is derived for a "
                    f"single link, got {n} links; use linearization 'exact'"
                )
            self._single = SingleLinkFJR.from_params(nominal)
            self.form = "paper"
            self.order = 4
        else:
            form = s.exact_form
            if form == "auto":
                form = "flat" if n == 1 else "jet"
            if form == "flat":
                if n != 1:
                    raise ParameterError(
                        f"fl.exact_form 'flat': the closed-form flat output is for one link, got "
                        f"{n} links; use 'jet' or 'auto'"
                    )
                self._single = SingleLinkFJR.from_params(nominal)
                self._single.flat_coefficients()
                if s.singular_margin > 0:
                    self._single.check_flat_regular(s.singular_margin)
                self.order = 4
            else:
                self._jet = ChainJet(nominal)
                self.order = self._jet.order
            self.form = form
        self._integral = s.outer.integral
        self._held = self.form == "paper" and s.paper_jerk == "held"
        self.gains = chain_gains(s.outer, self.order + (1 if self._integral else 0))
        self.reset()

    # -- protocol ---------------------------------------------------------------------------
    def _reset_rows(self) -> None:
        shape = self._shape
        # Flat output with D > 0: per row the θ_d of the zero dynamics (None: static θ_d) and
        # its derivatives 0..4 at the last call (m, 5).
        self._theta_f: np.ndarray | None = None
        self._theta_f_jet: np.ndarray | None = None
        self._t_last: float | None = None
        # Integral outer loop: ∫(q - q_d) per row (trapezoid rule) and the last sample.
        self._int_e = np.zeros(shape)
        self._int_t: float | None = None
        self._int_last_e: np.ndarray | None = None
        self._v_held = np.zeros(shape)

    def info(self) -> dict[str, Any]:
        s = self.settings
        out: dict[str, Any] = {
            "type": "fl",
            "linearization": s.linearization,
            "exact_form": s.exact_form,
            "form": self.form,
            "feedforward": s.feedforward,
            "singular_margin": s.singular_margin,
            "paper_jerk": s.paper_jerk,
            "outer": s.outer.to_meta(),
            "relative_degree": self.order,
            "gains": self.gains.tolist(),
            "closed_loop_poles": [
                [p.real, p.imag] for p in np.linalg.eigvals(closed_chain(self.gains))
            ],
        }
        if self.form == "flat" and self._single is not None:
            a, b = self._single.flat_coefficients()
            out["flat_output"] = {"a": a, "b": b}
        if self.form == "paper" and self._single is not None:
            out["paper_coefficients"] = vars(self._single.paper_coefficients()).copy()
        return out

    @property
    def chain_jet(self) -> ChainJet | None:
        """The n-link jet linearization of the nominal MjModel (None for the closed forms)."""
        return self._jet

    def output_jet(self, meas: Measurement) -> np.ndarray:
        """(r, n) rows y, y', ..., y^(r-1) of the linearized output at the measured state."""
        return self.linearize(meas)[0]

    def linearize(self, meas: Measurement) -> tuple[np.ndarray, Any, Any]:
        """(jet (r, n), α, β) with y^(r) = α + β V at the measured state (β scalar for n = 1,
        (n, n) otherwise): for outer loops built elsewhere (e.g. the NL-H∞ layer)."""
        self._single_run("linearize")
        jet, alpha, beta = self.linearize_batch(_one_measurement(meas))
        if self.n == 1:
            return jet[0], float(alpha[0, 0]), float(beta[0, 0, 0])
        return jet[0], alpha[0], beta[0]

    def linearize_batch(self, meas: BatchMeasurement) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(jet (m, r, n), α (m, n), β (m, n, n)) with y^(r) = α + β V per row."""
        return self._evaluate(meas)

    def desired_jet(self, ref: ReferenceSample, t: float) -> np.ndarray:
        """(r + 1, n) rows y_d, ..., y_d^(r). Call once per control step: for the flat output
        with D > 0 it advances the θ_d zero dynamics to time t."""
        self._single_run("desired_jet")
        d = np.asarray(ref.derivatives, dtype=float)
        one = BatchReference(np.asarray(ref.q, dtype=float)[None], d.reshape((1,) + d.shape))
        return self._desired(one, t)[0]

    def desired_jet_batch(self, ref: BatchReference, t: float) -> np.ndarray:
        """(m, r + 1, n): :meth:`desired_jet` per row (advances the rows' zero dynamics)."""
        return self._desired(ref, t)

    def _batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        jet, alpha, beta = self._evaluate(meas)
        yd = self._desired(ref, meas.t)
        r = self.order
        e = jet - yd[:, :r]
        if not self._integral:
            v = yd[:, r] - _gain_row(self.gains, e)
        else:
            v = yd[:, r] - self._integral_term(meas, ref, e)
        if self.n == 1:
            out = (v - alpha) / beta[:, 0]
        else:
            out = _solve(beta, v - alpha)
        if self._held:
            self._v_held = out.copy()
        return out

    # -- internals --------------------------------------------------------------------------
    def _single_run(self, what: str) -> None:
        if self.nsim != 1:
            raise ParameterError(
                f"fl.{what}: sized for a batch of {self.nsim} simulations by reset_batch; use "
                f"the batch method or call reset() first"
            )

    def _evaluate(self, meas: BatchMeasurement) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._jet is not None:
            ev = self._jet.evaluate_batch(meas.q, meas.dq, meas.theta, meas.dtheta)
            return ev.jet, ev.alpha, ev.beta
        p = self._single
        assert p is not None
        s = (meas.q[:, 0], meas.dq[:, 0], meas.theta[:, 0], meas.dtheta[:, 0])
        if self.form == "paper":
            x = p.paper_state(*s)  # (4, m)
            if self._held:
                # The trap: the true q-jerk with the D θ'' of the voltage held since last sample.
                x[3] += p.damping * p.ddtheta(*s, self._v_held[:, 0]) / p.inertia
            f, g = p.paper_alpha_beta(x, s[3])
            return x.T[:, :, None], f[:, None], np.full((x.shape[1], 1, 1), g)
        jet, alpha, beta = p.flat_linearization(*s)
        return jet.T[:, :, None], alpha[:, None], beta[:, None, None]

    def _integral_term(self, meas: BatchMeasurement, ref: BatchReference, e: np.ndarray) -> Any:
        """Σ k_i e^(i) + k_I ∫e with the integral taken of the link error q - q_d, (m, n).

        For the flat output (D > 0) the linearized plant gives q - q_d = (K e_y + D e_y')/c0,
        c0 = K + b (K + mgl cos q_d), so k_I ∫e_y = k_I (c0/K) ∫(q - q_d) - k_I (D/K) e_y: the
        law below has the designed linear closed loop and drives the *link* error to zero
        under model mismatch (an integral of e_y would only zero y - y_d, and y_d itself
        carries the model error).
        """
        eq = meas.q - ref.q
        if self._int_t is not None and self._int_last_e is not None:
            # Trapezoid rule over the sample times.
            self._int_e = self._int_e + 0.5 * (meas.t - self._int_t) * (eq + self._int_last_e)
        self._int_t, self._int_last_e = meas.t, eq
        k_i, k = self.gains[0], self.gains[1:].copy()
        scale: Any = 1.0
        if self.form == "flat" and self._single is not None:
            p = self._single
            a, b = p.flat_coefficients()
            if b != 0.0:
                c0 = p.stiffness + b * (p.stiffness + p.mgl * np.cos(ref.q))
                scale = c0 / p.stiffness
                k[0] -= k_i * p.damping / p.stiffness
        return _gain_row(k, e) + k_i * scale * self._int_e

    def _ref_jet(self, ref: BatchReference, upto: int) -> np.ndarray:
        """(m, upto + 1, n) rows q_d, q_d', ... (zeros without feedforward or derivatives)."""
        q = ref.q
        out = np.zeros((q.shape[0], upto + 1, q.shape[1]))
        out[:, 0] = q
        if self.settings.feedforward:
            d = ref.derivatives[:, :upto]
            out[:, 1 : 1 + d.shape[1]] = d
        return out

    def _desired(self, ref: BatchReference, t: float) -> np.ndarray:
        r = self.order
        if self.form != "flat":
            return self._ref_jet(ref, r)
        p = self._single
        assert p is not None
        a, b = p.flat_coefficients()
        qd = self._ref_jet(ref, 4)[:, :, 0]  # (m, 5)
        has_derivs = self.settings.feedforward and ref.derivatives.shape[1] > 0
        shifted = np.zeros_like(qd)  # rows q_d', ..., q_d'''', 0
        shifted[:, :4] = qd[:, 1:]
        if b == 0.0:
            return (qd + a * shifted)[:, :, None]
        if not has_derivs:
            self._theta_f = None
            y = np.zeros_like(qd)
            y[:, 0] = qd[:, 0] + b * p.static_theta(qd[:, 0])
            return y[:, :, None]
        th = self._advance_theta(p, qd, t)
        # y_d^(k) = q_d^(k) + a q_d^(k+1) + b θ_d^(k); the q_d^(5) terms of k = 4 cancel.
        y = qd + a * shifted + b * th
        return y[:, :, None]

    def _advance_theta(self, p: SingleLinkFJR, qd: np.ndarray, t: float) -> np.ndarray:
        """θ_d and its derivatives 1..4 (without the q_d^(5) part) from the zero dynamics,
        (m, 5) for the rows' reference jets qd (m, 5)."""
        if self._theta_f is None or self._t_last is None:
            self._theta_f = p.static_theta(qd[:, 0])
        else:
            dt = t - self._t_last
            j = self._theta_f_jet
            assert j is not None
            self._theta_f = (
                j[:, 0]
                + dt * j[:, 1]
                + dt**2 / 2 * j[:, 2]
                + dt**3 / 6 * j[:, 3]
                + dt**4 / 24 * j[:, 4]
            )
        self._t_last = t
        i, k, d, fv, mgl = p.inertia, p.stiffness, p.damping, p.fv, p.mgl
        q0, q1, q2, q3, q4 = qd.T
        s, c = np.sin(q0), np.cos(q0)
        # D(θ' - q') + K(θ - q) = I q'' + mgl sin q + fv q' and its derivatives.
        g0 = i * q2 + mgl * s + fv * q1
        g1 = i * q3 + mgl * c * q1 + fv * q2
        g2 = i * q4 + mgl * (c * q2 - s * q1 * q1) + fv * q3
        g3 = mgl * (c * q3 - 3.0 * s * q1 * q2 - c * q1**3) + fv * q4  # + I q_d^(5), dropped
        th = np.empty_like(qd)
        th[:, 0] = self._theta_f
        th[:, 1] = q1 + (g0 - k * (th[:, 0] - q0)) / d
        th[:, 2] = q2 + (g1 - k * (th[:, 1] - q1)) / d
        th[:, 3] = q3 + (g2 - k * (th[:, 2] - q2)) / d
        th[:, 4] = q4 + (g3 - k * (th[:, 3] - q3)) / d
        self._theta_f_jet = th
        return th


def _gain_row(k: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Σ_i k_i e[:, i] for gains k (r,) and error jets e (m, r, n), (m, n).

    A stack of (r,) @ (r, n) products on a C-ordered array: each row's sum runs in the same
    order for any m (the kernel of a stacked product depends on the layout).
    """
    return k @ np.ascontiguousarray(e)


def _one_measurement(meas: Measurement) -> BatchMeasurement:
    f = np.asarray
    return BatchMeasurement(
        meas.t, f(meas.q, dtype=float)[None], f(meas.dq, dtype=float)[None],
        f(meas.theta, dtype=float)[None], f(meas.dtheta, dtype=float)[None],
    )  # fmt: skip

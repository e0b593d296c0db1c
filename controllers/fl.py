"""Feedback-linearizing controller ``fl``: a linearization plus a linear outer loop, any n.

Per joint the linearized output obeys y^(r) = α(s) + β(s) V
(:mod:`fjr_mj.controllers.linearization`); the law is V = β⁻¹ (v − α),
v = y_d^(r) − Σ_{i<r} k_i (y^(i) − y_d^(i)), with the gains k of the outer loop
(:mod:`fjr_mj.controllers.outer`). ``linearization: exact`` (``exact_form`` auto: the flat
output for one link, the MjModel jets for n) or ``paper`` (the paper's 4-chain, one link);
with ``feedforward: true`` (default) the reference's derivatives enter y_d^(i). The model is
always the nominal one. Derivations: docs/design.md, section 'Feedback linearization'.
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
from fjr_mj.controllers.feedback_linearization import ChainJet, SingleLinkFJR, solve_stacked
from fjr_mj.controllers.linearization import (
    EXACT_FORMS,
    LINEARIZATION_KINDS,
    FlatOutput,
    Linearization,
    make_linearization,
)
from fjr_mj.controllers.outer import OuterLoopSettings, chain_gains, closed_chain
from fjr_mj.errors import ParameterError
from fjr_mj.numbers import finite
from fjr_mj.params import RobotParams

__all__ = ["FLSettings", "FLController"]

_LINEARIZATIONS = LINEARIZATION_KINDS
_FORMS = EXACT_FORMS


@dataclass(frozen=True)
class FLSettings:
    """Settings of the ``fl`` controller.

    Attributes:
        linearization: ``exact`` or ``paper``.
        outer: the outer loop, a mapping (``{type: poles, poles: [...]}``, ``{type: lqr, q, r}``,
            ``{type: hinf, gamma, q, r, bw}``) or :class:`OuterLoopSettings`; default r (the
            relative degree) repeated poles at :data:`~fjr_mj.controllers.outer.DEFAULT_POLE`
            (-6 rad/s).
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
        finite("fl.singular_margin", self.singular_margin, nonneg=True, below=1)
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
        self.lin: Linearization = make_linearization(
            nominal,
            s.linearization,
            exact_form=s.exact_form,
            feedforward=s.feedforward,
            singular_margin=s.singular_margin,
            paper_jerk=s.paper_jerk,
        )
        self.form = self.lin.form
        self.order = self.lin.order
        self._single: SingleLinkFJR | None = self.lin.single
        self._jet: ChainJet | None = self.lin.chain_jet
        self._integral = s.outer.integral
        self._held = self.form == "paper" and s.paper_jerk == "held"
        self.gains = chain_gains(s.outer, self.order + (1 if self._integral else 0))
        self.reset()

    # -- protocol ---------------------------------------------------------------------------
    def _reset_rows(self) -> None:
        shape = self._shape
        self.lin.reset_batch(self.nsim)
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
        lin = self.lin.info()
        for key in ("flat_output", "paper_coefficients"):
            if key in lin:
                out[key] = lin[key]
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
            out = solve_stacked(beta, v - alpha)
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
        return self.lin.evaluate(meas, self._v_held if self._held else None)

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
        if isinstance(self.lin, FlatOutput):
            scale, d_over_k = self.lin.link_error_map(ref.q)
            k[0] -= k_i * d_over_k
        return _gain_row(k, e) + k_i * scale * self._int_e

    def _desired(self, ref: BatchReference, t: float) -> np.ndarray:
        return self.lin.desired(ref, t)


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

"""Feedback linearizations of an FJR as one abstraction: per joint y^(r) = α(s) + β(s) V.

Three forms, each a :class:`Linearization`: :class:`PaperChain` (the paper's 4-chain
x = [q, q', q'', q'''] of one link, eq. 41–43), :class:`FlatOutput` (the exact flat output
y = q + a q' + b θ of one link, any D ≥ 0) and :class:`JetChain` (the exact n-link output q
from the nominal MjModel's jets). Each gives the output jet and (α, β) at measured states and
the desired jet of a reference (for the flat output with D > 0 it integrates the zero
dynamics of θ_d, per row). ``fl`` and ``fl_hinf`` build one with :func:`make_linearization`.
Derivations: docs/design.md, section 'Feedback linearization'.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fjr_mj.controllers.base import BatchMeasurement, BatchReference
from fjr_mj.controllers.feedback_linearization import ChainJet, SingleLinkFJR
from fjr_mj.errors import ParameterError
from fjr_mj.params import RobotParams

__all__ = [
    "Linearization",
    "PaperChain",
    "FlatOutput",
    "JetChain",
    "make_linearization",
    "LINEARIZATION_KINDS",
    "EXACT_FORMS",
]

LINEARIZATION_KINDS = ("exact", "paper")
EXACT_FORMS = ("auto", "flat", "jet")


class Linearization:
    """y^(r) = α(s) + β(s) V per joint, at measured states of a batch.

    Attributes:
        form: ``paper``, ``flat`` or ``jet``. order: the chain length r. n: joints.
        feedforward: whether the reference's derivatives enter the desired jet.
        single: the nominal single-link model (closed forms), or None (n links).
        chain_jet: the n-link jet method, or None (closed forms).

    Per-row state (the θ_d zero dynamics of the flat output) is sized by :meth:`reset_batch`.
    """

    form: str
    order: int
    n: int
    single: SingleLinkFJR | None = None
    chain_jet: ChainJet | None = None

    def __init__(self, nominal: RobotParams, *, feedforward: bool = True) -> None:
        self.params = nominal
        self.n = nominal.n_links
        self.feedforward = bool(feedforward)
        self.reset_batch(1)

    def reset_batch(self, nsim: int) -> None:
        """Forget per-row state and size it for ``nsim`` rows."""
        self.nsim = int(nsim)

    def evaluate(
        self, meas: BatchMeasurement, v_held: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(jet (m, r, n), α (m, n), β (m, n, n)) with y^(r) = α + β V per row.

        ``v_held`` (m, n): the voltage being held, for a form that uses it (``PaperChain``
        with ``jerk='held'``); ignored otherwise.
        """
        raise NotImplementedError

    def desired(self, ref: BatchReference, t: float) -> np.ndarray:
        """(m, r + 1, n) rows y_d, ..., y_d^(r) of the references; call once per control step
        (the flat output with D > 0 advances its rows' zero dynamics to time t)."""
        return self.reference_jet(ref, self.order)

    def reference_jet(self, ref: BatchReference, upto: int) -> np.ndarray:
        """(m, upto + 1, n) rows q_d, q_d', ... (zeros without feedforward or derivatives)."""
        q = ref.q
        out = np.zeros((q.shape[0], upto + 1, q.shape[1]))
        out[:, 0] = q
        if self.feedforward:
            d = ref.derivatives[:, :upto]
            out[:, 1 : 1 + d.shape[1]] = d
        return out

    def info(self) -> dict[str, Any]:
        """JSON-ready description (form, order, the form's coefficients)."""
        return {"form": self.form, "relative_degree": self.order}


class PaperChain(Linearization):
    """The paper's 4-chain of one link, x = [q, q', q'', q'''] (eq. 41–43, one link).

    Args:
        nominal: one link. feedforward: as :class:`Linearization`.
        jerk: how x4 = q''' is formed: ``dropped`` (without its D θ'' term, as eq. 43 treats
            it; it breaks the algebraic loop through the held voltage) or ``held`` (with θ''
            of the held voltage: a loop across samples of gain ≈ (a1N − k3) D / K, divergent
            for the paper's numbers; kept to show it).
    """

    form = "paper"
    order = 4

    def __init__(
        self, nominal: RobotParams, *, feedforward: bool = True, jerk: str = "dropped"
    ) -> None:
        self.single = SingleLinkFJR.from_params(nominal)
        self.jerk = jerk
        super().__init__(nominal, feedforward=feedforward)

    def evaluate(
        self, meas: BatchMeasurement, v_held: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = self.single
        assert p is not None
        s = (meas.q[:, 0], meas.dq[:, 0], meas.theta[:, 0], meas.dtheta[:, 0])
        x = p.paper_state(*s)  # (4, m)
        if self.jerk == "held" and v_held is not None:
            # The trap: the true q-jerk with the D θ'' of the voltage held since last sample.
            x[3] += p.damping * p.ddtheta(*s, v_held[:, 0]) / p.inertia
        f, g = p.paper_alpha_beta(x, s[3])
        return x.T[:, :, None], f[:, None], np.full((x.shape[1], 1, 1), g)

    def info(self) -> dict[str, Any]:
        assert self.single is not None
        return {
            **super().info(),
            "paper_jerk": self.jerk,
            "paper_coefficients": vars(self.single.paper_coefficients()).copy(),
        }


class FlatOutput(Linearization):
    """The exact flat output y = q + a q' + b θ of one link (docs/design.md, section
    'Feedback linearization').

    For D > 0 the desired output y_d = q_d + a q_d' + b θ_d needs the motor trajectory θ_d
    that makes q ≡ q_d: it obeys the stable zero dynamics D(θ_d' − q_d') + K(θ_d − q_d) =
    I q_d'' + mgl sin q_d + fv q_d' (rate K/D), integrated per row whenever the reference
    carries derivatives (a Taylor step between calls, third-order accurate: its θ_d⁽⁴⁾ leaves
    out I q_d⁽⁵⁾/D); y_d'''' does not need q_d⁽⁵⁾ (its coefficient a + b I/D vanishes). For a
    set-point θ_d is the static q_d + mgl sin q_d / K. In a batch every row carries the same
    number of reference derivatives, so whether the zero dynamics run is decided per batch.

    Args:
        nominal: one link. feedforward: as :class:`Linearization`.
        singular_margin: smallest admissible |β| relative to its D = 0 value (0: no check).

    Raises:
        ParameterError: no flat output (D² + D fv = I K). LinearizationSingularError: β
            vanishes at a reachable angle.
    """

    form = "flat"
    order = 4

    def __init__(
        self, nominal: RobotParams, *, feedforward: bool = True, singular_margin: float = 0.05
    ) -> None:
        self.single = SingleLinkFJR.from_params(nominal)
        self.coefficients = self.single.flat_coefficients()
        if singular_margin > 0:
            self.single.check_flat_regular(singular_margin)
        super().__init__(nominal, feedforward=feedforward)

    def reset_batch(self, nsim: int) -> None:
        super().reset_batch(nsim)
        # Per row the θ_d of the zero dynamics (None: static θ_d) and its derivatives 0..4 at
        # the last call (m, 5).
        self._theta_f: np.ndarray | None = None
        self._theta_f_jet: np.ndarray | None = None
        self._t_last: float | None = None

    def evaluate(
        self, meas: BatchMeasurement, v_held: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = self.single
        assert p is not None
        s = (meas.q[:, 0], meas.dq[:, 0], meas.theta[:, 0], meas.dtheta[:, 0])
        jet, alpha, beta = p.flat_linearization(*s)
        return jet.T[:, :, None], alpha[:, None], beta[:, None, None]

    def desired(self, ref: BatchReference, t: float) -> np.ndarray:
        p = self.single
        assert p is not None
        a, b = self.coefficients
        qd = self.reference_jet(ref, 4)[:, :, 0]  # (m, 5)
        has_derivs = self.feedforward and ref.derivatives.shape[1] > 0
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

    def link_error_map(self, q_d: np.ndarray) -> tuple[Any, float]:
        """(c0/K, D/K) of the linearized plant's link error q − q_d = (K e_y + D e_y')/c0 at
        the set-points q_d (m, n), c0 = K + b (K + mgl cos q_d); (1, 0) for b = 0."""
        p = self.single
        assert p is not None
        b = self.coefficients[1]
        if b == 0.0:
            return 1.0, 0.0
        c0 = p.stiffness + b * (p.stiffness + p.mgl * np.cos(q_d))
        return c0 / p.stiffness, p.damping / p.stiffness

    def info(self) -> dict[str, Any]:
        a, b = self.coefficients
        return {**super().info(), "flat_output": {"a": a, "b": b}}


class JetChain(Linearization):
    """The exact n-link output q from the nominal MjModel's jets (:class:`ChainJet`):
    relative degree 4 per joint for D = 0, 3 for D > 0 (stable zero dynamics, rate K/D)."""

    form = "jet"

    def __init__(self, nominal: RobotParams, *, feedforward: bool = True) -> None:
        self.chain_jet = ChainJet(nominal)
        self.order = self.chain_jet.order
        super().__init__(nominal, feedforward=feedforward)

    def evaluate(
        self, meas: BatchMeasurement, v_held: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        assert self.chain_jet is not None
        ev = self.chain_jet.evaluate_batch(meas.q, meas.dq, meas.theta, meas.dtheta)
        return ev.jet, ev.alpha, ev.beta


def make_linearization(
    nominal: RobotParams,
    kind: str = "exact",
    *,
    exact_form: str = "auto",
    feedforward: bool = True,
    singular_margin: float = 0.05,
    paper_jerk: str = "dropped",
    setting: str = "fl",
) -> Linearization:
    """The linearization ``kind`` (``paper`` or ``exact``) of the nominal model.

    ``exact_form``: ``auto`` (the flat output for one link, the jets for n), ``flat`` or
    ``jet``. ``setting`` names the caller's settings in error messages.

    Raises:
        ParameterError: ``paper`` or ``flat`` with n > 1, an unknown kind or form.
    """
    n = nominal.n_links
    if kind not in LINEARIZATION_KINDS:
        raise ParameterError(
            f"{setting}.linearization: expected one of {', '.join(LINEARIZATION_KINDS)}, got "
            f"{kind!r}"
        )
    if kind == "paper":
        if n != 1:
            raise ParameterError(
                f"{setting}.linearization 'paper': the paper's 4-chain (eq. 41-46) is derived "
                f"for a single link, got {n} links; use linearization 'exact'"
            )
        return PaperChain(nominal, feedforward=feedforward, jerk=paper_jerk)
    if exact_form not in EXACT_FORMS:
        raise ParameterError(
            f"{setting}.exact_form: expected one of {', '.join(EXACT_FORMS)}, got {exact_form!r}"
        )
    form = exact_form if exact_form != "auto" else ("flat" if n == 1 else "jet")
    if form == "flat":
        if n != 1:
            raise ParameterError(
                f"{setting}.exact_form 'flat': the closed-form flat output is for one link, got "
                f"{n} links; use 'jet' or 'auto'"
            )
        return FlatOutput(nominal, feedforward=feedforward, singular_margin=singular_margin)
    return JetChain(nominal, feedforward=feedforward)

"""Feedback-linearizing controller ``fl``: a linearization plus a linear outer loop, any n.

Per joint the linearized output obeys y^(r) = α(s) + β(s) V
(:mod:`fjr_mj.controllers.linearization`); the law is V = β⁻¹ (v − α),
v = y_d^(r) − Σ_{i<r} k_i (y^(i) − y_d^(i)), with the gains k of the outer loop
(:mod:`fjr_mj.controllers.outer`). ``linearization: exact`` (``exact_form`` auto: the flat
output for one link, the MjModel jets for n) or ``paper`` (the paper's 4-chain, one link);
with ``feedforward: true`` (default) the reference's derivatives enter y_d^(i). The model is
always the nominal one. Derivations: docs/design.md, section 'Feedback linearization'.

Integral action (``integral``): the outer loop is designed on the chain augmented with ∫e
(order r + 1) and e_I integrates ``error`` (q − q_d, the former ``outer.integral: true``) or
``model`` (q − q̂, q̂ the link angle of the nominal closed loop without integral, as for the
H∞ laws: eq. 40 for one link, the exact output chain for n links; bound ``integral_limit``,
``auto`` sized by the largest load the drive can hold; docs/design.md, section 'Baselines').
"""

from __future__ import annotations

import math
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
    RowGroups,
)
from fjr_mj.controllers.chain import gravity_torque, spring_deflection_for_torque
from fjr_mj.controllers.feedback_linearization import ChainJet, SingleLinkFJR, solve_stacked
from fjr_mj.controllers.integral import (
    ChainLoop,
    IntegralState,
    NominalLoop,
    drive_integral_limit,
    parse_integral_limit,
    steady_integral,
    voltage_limits,
)
from fjr_mj.controllers.linearization import (
    EXACT_FORMS,
    LINEARIZATION_KINDS,
    FlatOutput,
    Linearization,
    make_linearization,
)
from fjr_mj.controllers.outer import OuterLoopSettings, chain_gains, closed_chain, plain_outer
from fjr_mj.errors import ParameterError
from fjr_mj.numbers import finite
from fjr_mj.params import RobotParams

__all__ = ["FLSettings", "FLController", "FL_INTEGRAL_MODES"]

#: What the ``fl`` integral state integrates (``none``: no integral state).
FL_INTEGRAL_MODES = ("none", "error", "model")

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
        integral: ``none``, ``error`` (e_I' = q − q_d; the same as ``outer.integral: true``)
            or ``model`` (e_I' = q − q̂ of the nominal closed loop); either designs the outer
            loop on the chain augmented with ∫e.
        integral_limit: (``model``) |e_I| bound, rad s, or ``auto`` (sized by the drive).
    """

    linearization: str = "exact"
    outer: Any = field(default_factory=OuterLoopSettings)
    exact_form: str = "auto"
    feedforward: bool = True
    singular_margin: float = 0.05
    paper_jerk: str = "dropped"
    integral: str = "none"
    integral_limit: Any = "auto"

    def __post_init__(self) -> None:
        if self.integral not in FL_INTEGRAL_MODES:
            raise ParameterError(
                f"fl.integral: expected one of {', '.join(FL_INTEGRAL_MODES)}, got "
                f"{self.integral!r}"
            )
        parse_integral_limit("fl.integral_limit", self.integral_limit)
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
        if self.integral == "none" and outer.integral:
            object.__setattr__(self, "integral", "error")
        if self.integral == "model" and self.paper_jerk == "held":
            raise ParameterError(
                "fl.integral: 'model' needs paper_jerk 'dropped' (the held jerk's loop across "
                "samples has no nominal closed loop to refer to)"
            )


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
        self._integral = s.integral != "none"
        self._held = self.form == "paper" and s.paper_jerk == "held"
        self.gains = chain_gains(s.outer, self.order + (1 if self._integral else 0))
        self._model = s.integral == "model"
        # The nominal loop's law (model): the design without the integral entry.
        self.gains_plain = chain_gains(plain_outer(s.outer), self.order) if self._model else None
        self._vlim = voltage_limits(nominal)
        self._limit = parse_integral_limit("fl.integral_limit", s.integral_limit)
        self._integ = IntegralState(n, math.inf, self._vlim)
        self._loop: NominalLoop | ChainLoop | None = None
        if self._model:
            if self._single is not None:
                self._loop = NominalLoop(self._single, float(self._vlim[0]))
            else:
                self._loop = ChainLoop(self.order)
        self._limits: dict[tuple[float, ...], np.ndarray] = {}
        self._mass = None
        if self._model and n > 1 and self._limit is None:
            from fjr_mj.controllers.lqr import MassMatrix

            # M(q_d) for sizing the bound: its own MjModel, built here, never in the loop.
            self._mass = MassMatrix(nominal)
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
        self._integ.reset_batch(self.nsim)
        if self._loop is not None:
            self._loop.reset_batch(self.nsim)
        self._groups = RowGroups(lambda q: np.round(q, 12))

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
        if self._model:
            return self._batch_model(meas, ref)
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

    def _voltage(self, v: np.ndarray, alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
        """V = β⁻¹ (v − α) per row, (m, n)."""
        if self.n == 1:
            return (v - alpha) / beta[:, 0]
        return solve_stacked(beta, v - alpha)

    def _integral_scale(self, q_d: np.ndarray) -> tuple[Any, Any]:
        """(c0/K, D/K) of the flat output's link error map at q_d (module :meth:`_integral_term`);
        (1, 0) for the outputs y = q."""
        if isinstance(self.lin, FlatOutput):
            return self.lin.link_error_map(q_d)
        return 1.0, 0.0

    def _batch_model(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        """The law with the model-referenced integral: e_I' = q − q̂ (see the module docstring).

        v = y_d^(r) − k⁰·ê − k·δ − k_I Z: the nominal loop (error jet ê) runs the plain design
        k⁰ (:func:`~fjr_mj.controllers.outer.plain_outer`), so the nominal response is the
        plain law's, and the deviation δ = e − ê obeys the augmented chain
        δ^(r) = −Σ k_i δ^(i) − k_I Z, Z' = δ_0 (for the flat output Z = (c0/K) e_I − (D/K) δ_0,
        the link error map of :meth:`_integral_term`)."""
        m, r = meas.q.shape[0], self.order
        yd = self._desired(ref, meas.t)
        if self._groups.update(ref.q):
            self._refresh_limits(ref)
        loop = self._loop
        if isinstance(loop, NominalLoop):
            nominal = loop.advance(meas.t, meas)
            both = BatchMeasurement(
                meas.t,
                *(np.concatenate((a, b)) for a, b in zip(
                    (meas.q, meas.dq, meas.theta, meas.dtheta),
                    (nominal.q, nominal.dq, nominal.theta, nominal.dtheta),
                    strict=True,
                )),
            )  # fmt: skip
            jet, alpha, beta = self._evaluate(both)
            err2 = jet - np.concatenate((yd, yd))[:, :r]
            e, e_m = err2[:m], err2[m:]
            integrand = meas.q - nominal.q
        else:
            assert isinstance(loop, ChainLoop)
            jet, alpha, beta = self._evaluate(meas)
            e = jet - yd[:, :r]
            e_m = loop.advance(meas.t, e)
            integrand = meas.q - ref.q - e_m[:, 0]
        k_i, k = self.gains[0], self.gains[1:]
        k0 = self.gains_plain
        assert k0 is not None
        scale, d_over_k = self._integral_scale(ref.q)
        dv_de = -k_i * scale / np.diagonal(beta[:m], axis1=1, axis2=2)
        e_int = self._integ.update(meas.t, integrand, dv_de)
        delta = e - e_m
        u_m = -_gain_row(k0, e_m)  # the plain law on the nominal loop's error jet
        u = u_m - _gain_row(k, delta) - k_i * scale * e_int + k_i * d_over_k * delta[:, 0]
        if isinstance(loop, NominalLoop):
            v2 = np.concatenate((u, u_m)) + np.concatenate((yd, yd))[:, r]
            volts2 = self._voltage(v2, alpha, beta)
            volts = volts2[:m]
            loop.hold(volts2[m:, 0])
        else:
            volts = self._voltage(u + yd[:, r], alpha, beta)
            loop.hold(u_m)
        self._integ.record(volts)
        return volts

    def _refresh_limits(self, ref: BatchReference) -> None:
        lim = np.empty(self._shape)
        for row, rows in self._groups.groups:
            lim[rows] = self.integral_limit_at(ref.q[row])
        self._integ.limit = lim

    def rest_gains(self, q_d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The law linearised at rest at q_d (n,): (K_eq (n, 4n), K_I,eq (n, n), V_hold (n,),
        x_eq (4n,)) with V ≈ V_hold − K_eq (s − x_eq) − K_I,eq e_I, s = [q, q', θ, θ'].

        K_eq by central differences of the law without integral (its jets are smooth; step
        1e-6 rad: error ~1e-10 relative); K_I,eq = β⁻¹ k_I (c0/K) at rest."""
        n = self.n
        q_d = np.asarray(q_d, dtype=float).reshape(n)
        tau = gravity_torque(self.params, q_d)
        x_eq = np.concatenate((q_d, np.zeros(n), q_d + spring_deflection_for_torque(
            self.params, tau), np.zeros(n)))  # fmt: skip
        h = 1e-6
        pts = np.concatenate((x_eq[None], x_eq + h * np.eye(4 * n), x_eq - h * np.eye(4 * n)))
        q, dq, th, dth = (pts[:, i * n : (i + 1) * n] for i in range(4))
        jet, alpha, beta = self.lin.evaluate(BatchMeasurement(0.0, q, dq, th, dth))
        scale, d_over_k = self._integral_scale(q_d[None])
        if self._integral:
            k_i, k = self.gains[0], self.gains[1:].copy()
            k[0] -= k_i * float(np.asarray(d_over_k).ravel()[0])
        else:
            k_i, k = 0.0, self.gains
        v = -_gain_row(k, jet - jet[:1])
        volts = self._voltage(v, alpha, beta)
        v_hold = volts[0]
        k_eq = -((volts[1 : 1 + 4 * n] - volts[1 + 4 * n :]) / (2 * h)).T
        beta0 = beta[0].reshape(n, n)
        k_int = np.linalg.solve(beta0, np.eye(n)) * k_i * float(np.asarray(scale).ravel()[0])
        return k_eq, k_int, v_hold, x_eq

    def integral_limit_at(self, q_d: np.ndarray) -> np.ndarray:
        """The |e_I| bound (n,) at set-point q_d: ``integral_limit``, or (``auto``) the e_I that
        balances the largest load the drive can hold (:func:`drive_integral_limit`) on the law
        linearised at rest (:meth:`rest_gains`) and the plant's (A, B)."""
        key = tuple(np.round(np.asarray(q_d, dtype=float), 12).tolist())
        hit = self._limits.get(key)
        if hit is not None:
            return hit
        n = self.n
        if self._limit is not None:
            out = np.full(n, self._limit)
        else:
            from fjr_mj.controllers.lqr import augmented_plant, linearize_at_rest, link_mass_matrix

            q_d = np.asarray(q_d, dtype=float).reshape(n)
            mass = link_mass_matrix(self.params, q_d) if self._mass is None else self._mass(q_d)
            # with the friction's slope at rest: the law cancels the model's friction
            a, b = linearize_at_rest(self.params, q_d, friction_slope=True, mass_matrix=mass)
            k_eq, k_int, v_hold, _ = self.rest_gains(q_d)
            a_a, b_a = augmented_plant(a, b)
            a_z = a_a - b_a @ np.hstack((k_eq, k_int))
            e_load = np.zeros((5 * n, n))
            e_load[n : 2 * n] = np.linalg.inv(mass)
            s_load = steady_integral(a_z, e_load, slice(4 * n, 5 * n))
            own = np.abs(np.diagonal(k_eq[:, :n]) + np.diagonal(k_eq[:, 2 * n : 3 * n])) * math.pi
            v_cap = np.where(np.isfinite(self._vlim), self._vlim, own)
            gain = np.array([mo.gain for mo in self.params.motors])
            out = drive_integral_limit(s_load, gain, v_cap, v_hold)
        if len(self._limits) > 256:
            self._limits.clear()
        self._limits[key] = out
        return out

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

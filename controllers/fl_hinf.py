"""``fl_hinf``, the paper's proposal: feedback linearization, then the Taylor-series H∞ law.

Per link the game (eq. 27, 32, 46) e' = A e + B u + Σ_j g_j(e) w_j, h = [q1 e1, q2 e2, q6 e_I],
on the linearization's chain (:mod:`fjr_mj.controllers.linearization`: the paper's 4-chain by
default for one link, the exact flat output or n-link jets), solved to ``degree`` by the
Taylor series (:mod:`fjr_mj.controllers.hinf_game`), and the voltage of eq. 45. The fields
g_j come from :mod:`fjr_mj.controllers.uncertainty`, one design per set-point (cached on a
grid); the integral state from :mod:`fjr_mj.controllers.integral`. Choices, maths and the
measured evidence behind the defaults: docs/design.md, section 'H∞ and the Taylor-series HJI'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from fjr_mj.controllers.base import (
    BatchControllerBase,
    BatchMeasurement,
    BatchReference,
    RowGroups,
)
from fjr_mj.controllers.feedback_linearization import solve_stacked
from fjr_mj.controllers.hinf_game import (
    GameDesign,
    GameSettings,
    RowLaws,
    as_settings,
    chain_drift,
    check_gamma_length,
    design_game,
    design_targets_rad,
    game_penalty,
    rowwise_dot,
    set_point_keys,
    unit_column,
    with_integral_row,
)
from fjr_mj.controllers.integral import ChainLoop, IntegralState, NominalLoop, voltage_limits
from fjr_mj.controllers.linearization import Linearization, make_linearization
from fjr_mj.controllers.polynomial import TaylorPoly, stack, variables
from fjr_mj.controllers.uncertainty import (
    DisturbanceField,
    UncertainParameter,
    chain_fields,
    chain_n_fields,
    chain_rhs,
    flat_chain_fields,
    parse_uncertain,
)
from fjr_mj.errors import ParameterError
from fjr_mj.params import RobotParams

__all__ = ["FLHinfSettings", "FLHinfController"]

_LINEARIZATIONS = ("auto", "exact", "paper")
_DRIFTS = ("f_L", "chain")
#: The coupled n-link design builds its fields to degree − this (see FLHinfController._design).
_COUPLED_FIELD_DROP = 2


@dataclass(frozen=True)
class FLHinfSettings(GameSettings):
    """Settings of ``fl_hinf``: those of :class:`GameSettings` (r weighs the chain input, in
    rad/s⁴ for the 4-chain; the default ``uncertain`` is the paper's a1N … b3N, w7, w8 for one
    link, link.mass and motor.inertia for n) and:

    Attributes:
        linearization: ``auto`` (``paper`` for one link, ``exact`` for n links), ``paper``
            (one link) or ``exact``.
        drift: ``f_L`` (keep f_L in A, eq. 46) or ``chain`` (cancel it: A a chain). One link
            only; with ``exact`` the flat chain's whole α(s) is cancelled and f_L(e) (the
            paper's coefficients) put back, so that A is the same as for ``paper``. For n links
            A is always the chain.
        coupled: (n > 1) one game on all links' stacked states instead of one per link.
        design_targets_deg: per link for n > 1 (a list of lists), one list for n = 1.
        integral_limit: |e_I| bound, rad s. The default, 20, is sized by the largest load a
            24 V drive can hold: on paper_sec6 at rest the law needs e_I = 2.21 rad s per N m
            of constant link load (the law differenced at rest at 180°), and the drive holds
            up to G (V_lim + |V_hold|) = 8.8 N m there, so 19.4 rad s; the former 1 rad s
            (sized to the integrator study's own mismatch cases, which need at most 0.67)
            left a 0.6 N m load at 180° as a permanent 5.7° offset.
    """

    linearization: str = "auto"
    drift: str = "f_L"
    coupled: bool = False
    integral_limit: float = 20.0

    law: ClassVar[str] = "fl_hinf"

    def __post_init__(self) -> None:
        if self.linearization not in _LINEARIZATIONS:
            raise ParameterError(
                f"fl_hinf.linearization: expected one of {', '.join(_LINEARIZATIONS)}, got "
                f"{self.linearization!r}"
            )
        if self.drift not in _DRIFTS:
            raise ParameterError(
                f"fl_hinf.drift: expected one of {', '.join(_DRIFTS)}, got {self.drift!r}"
            )
        super().__post_init__()
        if not isinstance(self.coupled, bool):
            raise ParameterError(f"fl_hinf.coupled: expected true or false, got {self.coupled!r}")
        if self.uncertain is not None:
            parse_uncertain(self.uncertain, allowed="chain", setting="fl_hinf.uncertain", n_links=7)
            object.__setattr__(self, "uncertain", tuple(self.uncertain))


class FLHinfController(BatchControllerBase):
    """Feedback linearization + Taylor-series nonlinear H∞ (the paper's proposal).

    Args:
        nominal: the controller's model parameters.
        settings: :class:`FLHinfSettings` or a mapping of its fields.
        control_dt: control period, s (the integral state's step).

    Raises:
        ParameterError: bad settings (``paper`` with n > 1, a chain coefficient for n > 1, ...).
        InfeasibleError: (when designing) no stabilising solution for the γ given.

    Batch evaluation: the linearization and the integral state are per row; rows are grouped
    by the design cell of their set-point, and the cells' laws run on all rows at once
    (:class:`RowLaws`).
    """

    def __init__(
        self,
        nominal: RobotParams,
        settings: Any,
        control_dt: float,
        designs: dict[Any, Any] | None = None,
    ) -> None:
        s = as_settings(FLHinfSettings, settings)
        self.settings = s
        self.params = nominal
        self.control_dt = float(control_dt)
        self.n = nominal.n_links
        self.linearization = s.linearization
        if self.linearization == "auto":
            self.linearization = "paper" if self.n == 1 else "exact"
        self.uncertain = parse_uncertain(
            s.uncertain
            if s.uncertain is not None or self.n == 1
            else ("link.mass", "motor.inertia"),
            allowed="chain",
            setting="fl_hinf.uncertain",
            n_links=self.n,
        )
        if self.n > 1:
            bad = [u.name for u in self.uncertain if u.kind != "physical"]
            if bad:
                raise ParameterError(
                    f"fl_hinf.uncertain: {bad} are coefficients of the single-link chain; for "
                    f"{self.n} links give physical names such as 'link.mass'"
                )
        check_gamma_length("fl_hinf.gamma", s.gamma, self.uncertain)
        self.lin: Linearization = make_linearization(nominal, self.linearization, setting="fl_hinf")
        self.order = self.lin.order
        self.integral = s.q6 > 0
        self.n_state = self.order + (1 if self.integral else 0)
        self._single = self.lin.single
        self._drift = s.drift if self.n == 1 else "chain"
        self._fL: np.ndarray | None = None
        if self._drift == "f_L" and self._single is not None:
            c = self._single.paper_coefficients()
            self._fL = np.array([-c.a3N, -c.a2N, -c.a1N])  # f_L = -a3N x2 - a2N x3 - a1N x4
        self._designs: dict[tuple[int, ...], list[GameDesign]] = {}
        # cells solved by any controller of this design (a DesignCache's), else its own
        self._solved: dict[Any, Any] = designs if designs is not None else {}
        vlim = voltage_limits(nominal)
        band = math.radians(s.integral_band_deg) if s.integral == "band" else math.inf
        self._integ = IntegralState(self.n, s.integral_limit, vlim, band)
        self._loop: NominalLoop | ChainLoop | None = None
        if self.integral and s.integral == "model":
            if self._single is not None:
                self._loop = NominalLoop(self._single, float(vlim[0]))
            else:
                self._loop = ChainLoop(self.order)
        for tgt in design_targets_rad(s.design_targets_deg, self.n, "fl_hinf.design_targets_deg"):
            self.design_for(tgt)
        self.reset()

    # -- design -------------------------------------------------------------------------------
    def _key(self, q_d: np.ndarray) -> tuple[int, ...]:
        grid = math.radians(self.settings.design_grid_deg)
        return tuple(int(round(float(v) / grid)) for v in q_d)

    def design_for(self, q_d: np.ndarray) -> list[GameDesign]:
        """The design(s) for set-point q_d (rad, (n,)): one per link, or one coupled; cached."""
        key = self._key(np.atleast_1d(q_d))
        if key not in self._designs:
            grid = math.radians(self.settings.design_grid_deg)
            qk = np.array(key, dtype=float) * grid
            if key not in self._solved:
                self._solved[key] = self._design(qk)
            self._designs[key] = self._solved[key]
        return self._designs[key]

    def _single_design(self, q_d: float) -> GameDesign:
        s = self.settings
        m = self._single
        assert m is not None
        deg = s.degree
        n = self.n_state
        e = variables(n, deg)
        c = m.paper_coefficients()
        x = [e[0] + q_d, e[1], e[2], e[3]]
        keep = self._drift == "f_L"
        last = -c.a1N * e[3] - c.a2N * e[2] - c.a3N * e[1] if keep else None
        f = chain_drift(e, 4, last)
        if self.integral:
            f = with_integral_row(f, 4)
        # Voltage applied at u = 0 (for the Δg V term of g / physical uncertainties).
        v0 = (-1.0 / c.g) * chain_rhs(c, x, linear=not keep)
        if self.lin.form == "flat":
            # Exact chain: physical fields from the flat output's own series (eq. 31 at the
            # same chain state z); chain coefficients / w7, w8 keep the paper's fields.
            fields = flat_chain_fields(
                m, self.uncertain, q_d=q_d, n_state=n, degree=deg, kept_drift=last,
                params=self.params, voltage=v0,
            )  # fmt: skip
        else:
            fields = chain_fields(
                m, self.uncertain, q_d=q_d, n_state=n, degree=deg, voltage=v0, params=self.params
            )
        h = game_penalty(e, s.q1, s.q2, s.q6, 4 if self.integral else None)
        info = {
            "q_d_deg": math.degrees(q_d),
            "drift": self._drift,
            "fields_model": self._fields_model(),
        }
        return design_game(
            f, [unit_column(n, 3, deg)], fields, h, r=s.r, gamma=s.gamma, degree=deg, info=info
        )

    def _fields_model(self) -> str:
        """How the disturbance fields are built (for info())."""
        if self.n > 1:
            return "exact series of the n-link chain in the output jet (M⁻¹ as a power series)"
        if self.lin.form != "flat":
            return "paper chain eq. 43 (exact Taylor series about q_d)"
        phys = any(u.kind == "physical" for u in self.uncertain)
        other = any(u.kind != "physical" for u in self.uncertain)
        exact = "physical names: exact series of the flat chain (Φ⁻¹ composed)"
        paper = "chain coefficients/w7/w8: paper chain fields on the flat error jet" + (
            " (exact, D = 0)" if self._single is not None and self._single.damping == 0.0
            else " (approximate, D > 0)"
        )  # fmt: skip
        return "; ".join(([exact] if phys else []) + ([paper] if other else []))

    def _design(self, q_d: np.ndarray) -> list[GameDesign]:
        if self.n == 1:
            return [self._single_design(float(q_d[0]))]
        s = self.settings
        deg = s.degree
        r, ns = self.order, self.n_state
        if not s.coupled:
            out = []
            for i in range(self.n):
                e = variables(ns, deg)
                f = chain_drift(e, r, None)
                if self.integral:
                    f = with_integral_row(f, r)
                # Exact series of the chain in link i's own jet (the other links held at 0).
                index = [[k if l_ == i else None for l_ in range(self.n)] for k in range(r)]
                polys = chain_n_fields(
                    self.params, self.uncertain, q_d=q_d, order=r, index=index, n_vars=ns,
                    degree=deg,
                )  # fmt: skip
                fields = []
                for u, d in zip(self.uncertain, polys, strict=True):
                    rows: list[TaylorPoly | float] = [0.0] * ns
                    rows[r - 1] = d[i]
                    fields.append(DisturbanceField(u, stack(rows), r - 1))
                h = game_penalty(e, s.q1, s.q2, s.q6, r if self.integral else None)
                info = {
                    "link": i + 1,
                    "q_d_deg": math.degrees(float(q_d[i])),
                    "fields_model": self._fields_model(),
                }
                out.append(
                    design_game(
                        f,
                        [unit_column(ns, r - 1, deg)],
                        fields,
                        h,
                        r=s.r,
                        gamma=s.gamma,
                        degree=deg,
                        info=info,
                    )
                )
            return out
        # coupled: stacked states [link1 (ns) | link2 (ns) | ...]
        N = ns * self.n
        e = variables(N, deg)
        rows_f: list[TaylorPoly | float] = []
        for i in range(self.n):
            o = i * ns
            rows_f += [e[o + k + 1] for k in range(r - 1)] + [0.0 * e[0]]
            if self.integral:
                rows_f.append(e[o])
        f = stack(rows_f)
        index = [[l_ * ns + k for l_ in range(self.n)] for k in range(r)]
        # The HJI to degree d sees a field only to degree d − 2 (in V_x g gᵀ V_xᵀ both V_x have
        # degree ≥ 1): building the series no higher keeps 28 states fast (7 links: 16 s at
        # degree 4 against 0.15 s at 2) and changes no coefficient of V or of the law.
        polys = chain_n_fields(
            self.params, self.uncertain, q_d=q_d, order=r, index=index, n_vars=N,
            degree=max(deg - _COUPLED_FIELD_DROP, 1),
        )  # fmt: skip
        fields = []
        for i in range(self.n):
            o = i * ns
            for u, dj in zip(self.uncertain, polys, strict=True):
                d = dj[i]
                rows2: list[TaylorPoly | float] = [0.0] * N
                rows2[o + r - 1] = d
                name = UncertainParameter(f"{u.name}@link{i + 1}", u.alpha, u.form)
                fields.append(DisturbanceField(name, stack(rows2), o + r - 1))
        hrows = []
        for i in range(self.n):
            o = i * ns
            hrows += [s.q1 * e[o], s.q2 * e[o + 1]]
            if self.integral:
                hrows.append(s.q6 * e[o + r])
        g = [unit_column(N, i * ns + r - 1, deg) for i in range(self.n)]
        gam = s.gamma
        if isinstance(gam, tuple):
            gam = tuple(gam) * self.n
        info = {
            "coupled": True,
            "q_d_deg": np.degrees(q_d).tolist(),
            "fields_model": self._fields_model(),
        }
        return [design_game(f, g, fields, stack(hrows), r=s.r, gamma=gam, degree=deg, info=info)]

    # -- protocol -----------------------------------------------------------------------------
    def _reset_rows(self) -> None:
        self.lin.reset_batch(self.nsim)
        self._integ.reset_batch(self.nsim)
        if self._loop is not None:
            self._loop.reset_batch(self.nsim)
        self._groups = RowGroups(set_point_keys(math.radians(self.settings.design_grid_deg)))
        # Per law (one per link, or the coupled one) the rows' laws, refreshed on new cells;
        # per row and joint the law's linear gain on e_I (for conditional integration).
        self._row_laws: list[RowLaws] = []
        self._row_laws_beside: list[RowLaws] = []  # over 2 nsim rows (_batch_beside_nominal)
        self._k_int = np.zeros(self._shape)

    def info(self) -> dict[str, Any]:
        s = self.settings
        return {
            "type": "fl_hinf",
            "linearization": self.linearization,
            "form": self.lin.form,
            "relative_degree": self.order,
            "degree": s.degree,
            **s.weights_meta(),
            "integral_state": self.integral,
            "drift": self._drift,
            "coupled": s.coupled and self.n > 1,
            "uncertain": [u.to_meta() for u in self.uncertain],
            "fields_model": self._fields_model(),
            "default_note": (
                "one link: 'paper' linearization with f_L kept in A (eq. 46) meets the 5 s claim "
                "on paper_sec6; cancelling f_L too (drift 'chain') does not (docs/design.md, "
                "section 'H∞ and the Taylor-series HJI')"
            ),
            "designs": [d.to_meta() for ds in list(self._designs.values())[:6] for d in ds],
        }

    def _update_laws(self, ref: BatchReference) -> None:
        """Refresh the rows' laws (and their gains on e_I) when a row changes design cell."""
        if not self._groups.update(ref.q):
            return
        groups = [(rows, self.design_for(ref.q[row])) for row, rows in self._groups.groups]
        self._row_laws = [
            RowLaws([(rows, designs[j].law) for rows, designs in groups], self.nsim)
            for j in range(len(groups[0][1]))
        ]
        if isinstance(self._loop, NominalLoop):
            # the same laws over the measured rows stacked on the nominal loop's rows
            m = self.nsim
            self._row_laws_beside = [
                RowLaws([(_doubled(rows, m), designs[j].law) for rows, designs in groups], 2 * m)
                for j in range(len(groups[0][1]))
            ]
        if self.integral:
            ns, r = self.n_state, self.order
            for rows, designs in groups:
                if self.n > 1 and self.settings.coupled:  # one gain (n, n ns)
                    k = designs[0].gain
                    self._k_int[rows] = [k[i, i * ns + r] for i in range(self.n)]
                else:
                    self._k_int[rows] = [d.gain[0, r] for d in designs]

    def _input(
        self, err: np.ndarray, e_int: np.ndarray | None, laws: list[RowLaws] | None = None
    ) -> np.ndarray:
        """The chain input u (m, n) of the rows' laws (``laws``, default the batch's rows') at
        the error jets err (m, r, n)."""
        # Per link the game's state [e, e', ..., e^(r-1) (, e_I)]: (m, n_state, n).
        states = err if e_int is None else np.concatenate((err, e_int[:, None, :]), axis=1)
        laws = self._row_laws if laws is None else laws
        if self.n > 1 and self.settings.coupled:
            # One game on the stacked states [link 1 | link 2 | ...].
            return laws[0](states.transpose(0, 2, 1).reshape(states.shape[0], -1))
        if self.n == 1:
            return laws[0](states[:, :, 0])
        return np.concatenate([law(states[:, :, i]) for i, law in enumerate(laws)], axis=1)

    def _voltage(
        self, u: np.ndarray, err: np.ndarray, alpha: np.ndarray, beta: np.ndarray, yd: np.ndarray
    ) -> np.ndarray:
        """V = β⁻¹ (v − α), v = u + y_d^(r) (+ f_L(e), eq. 46), (m, n)."""
        v = u + yd[:, self.order]
        if self.n == 1:
            if self._fL is not None:  # f_L(e) stays in the loop (eq. 46)
                v += rowwise_dot(err[:, 1:4, 0], self._fL)[:, None]
            return (v - alpha) / beta[:, 0]
        return solve_stacked(beta, v - alpha)

    def _batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        lin = self.lin
        yd = lin.desired(ref, meas.t)  # (m, r + 1, n)
        self._update_laws(ref)
        loop = self._loop
        if self.integral and isinstance(loop, NominalLoop):
            return self._batch_beside_nominal(meas, yd, loop)
        jet, alpha, beta = lin.evaluate(meas)  # (m, r, n), (m, n), (m, n, n)
        r = self.order
        err = jet - yd[:, :r]  # (m, r, n)
        if not self.integral:
            return self._voltage(self._input(err, None), err, alpha, beta, yd)
        if isinstance(loop, ChainLoop):
            e_m = loop.advance(meas.t, err)
            integrand = meas.q - ref.q - e_m[:, 0]
        else:
            integrand = meas.q - ref.q
        dv_de = self._k_int / np.diagonal(beta, axis1=1, axis2=2)
        e_int = self._integ.update(meas.t, integrand, dv_de)
        volts = self._voltage(self._input(err, e_int), err, alpha, beta, yd)
        self._integ.record(volts)
        if isinstance(loop, ChainLoop):  # it holds the law's input without the integral
            loop.hold(self._input(e_m, np.zeros_like(e_int)))
        return volts

    def _batch_beside_nominal(
        self, meas: BatchMeasurement, yd: np.ndarray, loop: NominalLoop
    ) -> np.ndarray:
        """:meth:`_batch` with the integral's nominal loop: the measured rows and the nominal
        loop's rows go through the linearization and the laws as one stack of 2m rows, each
        nominal row m + i under row i's law and without the integral (every row's arithmetic
        is its own, so a row's bits do not depend on what it is stacked with; half the calls
        of two passes, the calls being what costs)."""
        m, r = meas.q.shape[0], self.order
        nominal = loop.advance(meas.t, meas)
        both = BatchMeasurement(
            meas.t,
            np.concatenate((meas.q, nominal.q)),
            np.concatenate((meas.dq, nominal.dq)),
            np.concatenate((meas.theta, nominal.theta)),
            np.concatenate((meas.dtheta, nominal.dtheta)),
        )
        jet, alpha, beta = self.lin.evaluate(both)  # (2m, r, n), (2m, n), (2m, n, n)
        yd2 = np.concatenate((yd, yd))
        err = jet - yd2[:, :r]
        dv_de = self._k_int / np.diagonal(beta[:m], axis1=1, axis2=2)
        e_int = self._integ.update(meas.t, meas.q - nominal.q, dv_de)
        # the nominal loop holds the law's input at its own state, without the integral
        e_int2 = np.concatenate((e_int, np.zeros_like(e_int)))
        u = self._input(err, e_int2, self._row_laws_beside)
        volts2 = self._voltage(u, err, alpha, beta, yd2)
        volts = volts2[:m]
        self._integ.record(volts)
        loop.hold(volts2[m:, 0])
        return volts


def _doubled(rows: Any, m: int) -> Any:
    """Rows of a batch of m, and the same rows of a second stack of m below it."""
    if isinstance(rows, slice) and rows == slice(None):
        return rows
    idx = np.arange(m)[rows]
    return np.concatenate((idx, idx + m))

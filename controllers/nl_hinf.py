"""``nl_hinf``, the paper's comparator (§6.1): the Taylor-series H∞ law on the nonlinear plant.

The same series as ``fl_hinf`` solved on the single-link plant itself, state
s = [q − q_d, q', θ − θ_d, θ'] (θ_d the static motor angle of q_d), input u = V − V_hold(q_d)
(the holding voltage as feed-forward), f from the nominal model with sin q expanded about q_d,
fields from uncertain physical parameters (eq. 31), penalty [q1 e1, q2 q', q6 e_I]; no
linearization. The Feeny–Moon friction is not in the polynomial model; with
``cancel_friction`` the measured θ' gives f2(θ') and f2/G is fed forward. Maths and evidence:
docs/design.md, section 'H∞ and the Taylor-series HJI'.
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
from fjr_mj.controllers.feedback_linearization import SingleLinkFJR, f2_friction
from fjr_mj.controllers.hinf_game import (
    GameDesign,
    GameSettings,
    RowLaws,
    as_settings,
    check_gamma_length,
    design_game,
    design_targets_rad,
    game_penalty,
    set_point_keys,
    unit_column,
    with_integral_row,
)
from fjr_mj.controllers.integral import IntegralState, NominalLoop, voltage_limits
from fjr_mj.controllers.polynomial import variables
from fjr_mj.controllers.uncertainty import parse_uncertain, plant_fields, plant_rhs
from fjr_mj.errors import ParameterError
from fjr_mj.params import RobotParams

__all__ = ["NLHinfSettings", "NLHinfController"]


@dataclass(frozen=True)
class NLHinfSettings(GameSettings):
    """Settings of ``nl_hinf``: those of :class:`GameSettings` (r weighs volts²; the default
    ``uncertain`` is every parameter with a Tables I–II tolerance: link.mass, link.com,
    link.inertia, motor.*, world.gravity) and:

    Attributes:
        cancel_friction: add f2(θ')/G (measured θ') as feed-forward.
        integral_limit: |e_I| bound, rad s. The default, 6, is sized by the largest load a
            24 V drive can hold: the law needs e_I = 0.61 rad s per N m of constant link load
            at rest at 180° on paper_sec6, and the drive holds up to 8.8 N m there (5.3 rad s).
    """

    r: float = 0.1
    cancel_friction: bool = True
    integral_limit: float = 6.0

    law: ClassVar[str] = "nl_hinf"

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.cancel_friction, bool):
            raise ParameterError(
                f"nl_hinf.cancel_friction: expected true or false, got {self.cancel_friction!r}"
            )
        if self.uncertain is not None:
            parse_uncertain(self.uncertain, allowed="plant", setting="nl_hinf.uncertain", n_links=1)
            object.__setattr__(self, "uncertain", tuple(self.uncertain))


class NLHinfController(BatchControllerBase):
    """Taylor-series nonlinear H∞ on the nonlinear single-link plant (the paper's comparator).

    Args:
        nominal: the controller's model parameters (one link).
        settings: :class:`NLHinfSettings` or a mapping of its fields.
        control_dt: control period, s.

    Raises:
        ParameterError: n ≠ 1 or bad settings. InfeasibleError: no stabilising design.

    Batch evaluation: per row the error state, integral and the set-point's equilibrium
    (θ_d, V_hold); rows are grouped by design cell, the cells' laws run on all rows at once
    (:class:`RowLaws`).
    """

    def __init__(
        self,
        nominal: RobotParams,
        settings: Any,
        control_dt: float,
        designs: dict[Any, Any] | None = None,
    ) -> None:
        s = as_settings(NLHinfSettings, settings)
        if nominal.n_links != 1:
            raise ParameterError(
                f"nl_hinf: the comparator is built for one link (paper §6.1), got {nominal.n_links}"
            )
        self.settings = s
        self.params = nominal
        self.control_dt = float(control_dt)
        self.n = 1
        self.model = SingleLinkFJR.from_params(nominal)
        self.uncertain = parse_uncertain(s.uncertain, allowed="plant", setting="nl_hinf.uncertain")
        check_gamma_length("nl_hinf.gamma", s.gamma, self.uncertain)
        self.integral = s.q6 > 0
        self.n_state = 4 + (1 if self.integral else 0)
        self._designs: dict[int, GameDesign] = {}
        # cells solved by any controller of this design (a DesignCache's), else its own
        self._solved: dict[Any, Any] = designs if designs is not None else {}
        vlim = voltage_limits(nominal)
        band = math.radians(s.integral_band_deg) if s.integral == "band" else math.inf
        self._integ = IntegralState(1, s.integral_limit, vlim, band)
        self._loop = (
            NominalLoop(self.model, float(vlim[0]))
            if self.integral and s.integral == "model"
            else None
        )
        for tgt in design_targets_rad(s.design_targets_deg, 1, "nl_hinf.design_targets_deg"):
            self.design_for(float(tgt[0]))
        self.reset()

    def _key(self, q_d: float) -> int:
        return int(round(q_d / math.radians(self.settings.design_grid_deg)))

    def design_for(self, q_d: float) -> GameDesign:
        """The design for set-point q_d (rad), cached on the grid."""
        key = self._key(q_d)
        if key not in self._designs:
            qk = key * math.radians(self.settings.design_grid_deg)
            if key not in self._solved:
                self._solved[key] = self._design(qk)
            self._designs[key] = self._solved[key]
        return self._designs[key]

    def _design(self, q_d: float) -> GameDesign:
        s, m = self.settings, self.model
        deg, n = s.degree, self.n_state
        e = variables(n, deg)
        th_d, v_hold = m.static_theta(q_d), m.holding_voltage(q_d)
        f = plant_rhs(m, e, q_d=q_d, theta_d=th_d, v=v_hold)
        if self.integral:
            f = with_integral_row(f, 4)
        # f(0) = 0 up to round-off of sin(q_d): zero the constant term exactly.
        f.coef[:, 0] = 0.0
        gcol = unit_column(n, 3, deg) * (m.gain / m.motor_inertia)
        fields = plant_fields(self.params, self.uncertain, q_d=q_d, n_state=n, degree=deg)
        h = game_penalty(e, s.q1, s.q2, s.q6, 4 if self.integral else None)
        info = {"q_d_deg": math.degrees(q_d), "theta_d": th_d, "v_hold": v_hold}
        return design_game(f, [gcol], fields, h, r=s.r, gamma=s.gamma, degree=deg, info=info)

    def _reset_rows(self) -> None:
        self._integ.reset_batch(self.nsim)
        if self._loop is not None:
            self._loop.reset_batch(self.nsim)
        self._groups = RowGroups(set_point_keys(math.radians(self.settings.design_grid_deg)))
        self._row_laws: RowLaws | None = None
        self._k_int = np.zeros(self._shape)
        self._theta_d = np.zeros(self.nsim)
        self._v_hold = np.zeros(self.nsim)

    def info(self) -> dict[str, Any]:
        s = self.settings
        return {
            "type": "nl_hinf",
            "degree": s.degree,
            **s.weights_meta(),
            "integral_state": self.integral,
            "cancel_friction": s.cancel_friction,
            "uncertain": [u.to_meta() for u in self.uncertain],
            "designs": [d.to_meta() for d in list(self._designs.values())[:6]],
        }

    def _voltage(self, meas: BatchMeasurement, q_d: np.ndarray, e_int: Any) -> np.ndarray:
        """V (m,) of the rows' laws at the measured states, e_I given (None: no integral)."""
        m = self.model
        e = np.empty((q_d.shape[0], self.n_state))
        e[:, 0] = meas.q[:, 0] - q_d
        e[:, 1] = meas.dq[:, 0]
        e[:, 2] = meas.theta[:, 0] - self._theta_d
        e[:, 3] = meas.dtheta[:, 0]
        if e_int is not None:
            e[:, 4] = e_int[:, 0]
        assert self._row_laws is not None
        v = self._v_hold + self._row_laws(e)[:, 0]
        if self.settings.cancel_friction:
            v += f2_friction(meas.dtheta[:, 0], *m.friction) / m.gain
        return v

    def _batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        m = self.model
        q_d = ref.q[:, 0]
        if self._groups.update(ref.q):
            groups = [(rows, self.design_for(float(q_d[row]))) for row, rows in self._groups.groups]
            self._row_laws = RowLaws([(rows, d.law) for rows, d in groups], self.nsim)
            if self.integral:
                for rows, d in groups:
                    self._k_int[rows] = d.gain[0, 4]
        if self._groups.q_changed:
            # The design is expanded about the grid point; the equilibrium (θ_d, V_hold) and
            # the error are the actual set-point's, so the loop settles on q_d itself.
            self._theta_d = m.static_theta(q_d)
            self._v_hold = m.holding_voltage(q_d)
        if not self.integral:
            return self._voltage(meas, q_d, None)[:, None]
        loop = self._loop
        if loop is not None:
            nominal = loop.advance(meas.t, meas)
            integrand = meas.q - nominal.q
        else:
            integrand = meas.q - ref.q
        e_int = self._integ.update(meas.t, integrand, self._k_int)
        v = self._voltage(meas, q_d, e_int)[:, None]
        self._integ.record(v)
        if loop is not None:
            # The nominal loop holds the law's voltage at its own state, without the integral.
            loop.hold(self._voltage(nominal, q_d, np.zeros_like(e_int)))
        return v

"""Motor-side PD with gravity compensation: the classic FJR baseline (Tomei 1991), any n.

    θ_d = q_d + δ(g(q_d)),   δ: the spring deflection that carries the gravity torque
    V   = kp (θ_d - θ) - kd θ' + (R / Km) g(q_d)

kp in V/rad and kd in V s/rad act on the motor angle only (collocated, so passive); the last
term is the voltage that holds the arm at q_d at rest (back-EMF and friction vanish there).
With ``gravity_compensation: false`` it is plain PD on the motor with θ_d = q_d.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from fjr_mj.controllers.base import BatchControllerBase, BatchMeasurement, BatchReference
from fjr_mj.controllers.chain import gravity_torque, spring_deflection_for_torque
from fjr_mj.errors import ParameterError
from fjr_mj.params import RobotParams

__all__ = ["PDSettings", "PDController"]


@dataclass(frozen=True)
class PDSettings:
    """Attributes: kp: V/rad; kd: V s/rad; gravity_compensation: add g(q_d) and its deflection."""

    kp: float = 20.0
    kd: float = 5.0
    gravity_compensation: bool = True

    def __post_init__(self) -> None:
        if not self.kp > 0:
            raise ParameterError(f"pd.kp: expected a positive gain in V/rad, got {self.kp!r}")
        if not self.kd >= 0:
            raise ParameterError(f"pd.kd: expected a gain >= 0 in V s/rad, got {self.kd!r}")


class PDController(BatchControllerBase):
    """Motor-side PD + gravity compensation at the reference (see module docstring).

    Batch evaluation: θ_d and V_hold are per row (each simulation its own set-point), cached
    on the bytes of the batch's q_d, so a set-point reference costs four array operations per
    call.
    """

    def __init__(self, nominal: RobotParams, settings: PDSettings, control_dt: float) -> None:
        self.params = nominal
        self.settings = settings
        self.control_dt = control_dt
        self.n = nominal.n_links
        self._gain = np.array([m.gain for m in nominal.motors])
        self._kp, self._kd = float(settings.kp), float(settings.kd)  # settings are frozen
        self.reset()

    def _reset_rows(self) -> None:
        # (q_d bytes) -> θ_d, V_hold (nsim, n): a set-point reference repeats q_d every call,
        # and the gravity torque plus the spring's Newton solve dominate the call otherwise.
        self._cache_key: bytes | None = None
        self._theta_d = np.zeros(self._shape)
        self._v_hold = np.zeros(self._shape)

    def setpoint(self, q_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(θ_d, V_hold) at the set-points q_d, (m, n) each (rows independent)."""
        q_d = np.asarray(q_d, dtype=float)
        if not self.settings.gravity_compensation:
            return q_d.copy(), np.zeros_like(q_d)
        tau_g = gravity_torque(self.params, q_d)
        return q_d + spring_deflection_for_torque(self.params, tau_g), tau_g / self._gain

    def _batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        q_d = ref.q
        key = q_d.tobytes()
        if key != self._cache_key:
            if q_d.shape[0] > 1 and (q_d == q_d[0]).all():
                theta_d, v_hold = self.setpoint(q_d[:1])  # one set-point for all rows
            else:
                theta_d, v_hold = self.setpoint(q_d)
            self._theta_d, self._v_hold = theta_d, v_hold
            self._cache_key = key
        kp, kd = self._kp, self._kd
        if self.nsim == 1:
            # A single run (the batch of one): the same operations, in the same order, on
            # Python floats, ~2x cheaper than four numpy operations on (1, n) arrays and
            # IEEE-identical to them elementwise (tests/test_batch_controllers.py compares).
            return np.array(
                [
                    [
                        kp * (td - th) - kd * dth + vh
                        for td, th, dth, vh in zip(
                            self._theta_d[0].tolist(),
                            meas.theta[0].tolist(),
                            meas.dtheta[0].tolist(),
                            self._v_hold[0].tolist(),
                            strict=True,
                        )
                    ]
                ]
            )
        return kp * (self._theta_d - meas.theta) - kd * meas.dtheta + self._v_hold

    def info(self) -> dict[str, Any]:
        return {"type": "pd", **asdict(self.settings)}

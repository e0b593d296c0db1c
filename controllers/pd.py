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

from fjr_mj.controllers.base import Measurement, ReferenceSample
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


class PDController:
    """Motor-side PD + gravity compensation at the reference (see module docstring)."""

    def __init__(self, nominal: RobotParams, settings: PDSettings, control_dt: float) -> None:
        self.params = nominal
        self.settings = settings
        self.control_dt = control_dt
        self._gain = np.array([m.gain for m in nominal.motors])
        self._kp, self._kd = float(settings.kp), float(settings.kd)  # settings are frozen
        # (q_d bytes) -> (θ_d, V_hold) as lists of Python floats: a set-point reference repeats
        # q_d every call, and the gravity torque plus the spring's Newton solve dominate the
        # call otherwise.
        self._cache_key: bytes | None = None
        self._cache: tuple[list[float], list[float]] = ([], [])

    def reset(self) -> None:
        pass

    def __call__(self, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
        q_d = ref.q
        key = q_d.tobytes()
        if key != self._cache_key:
            if self.settings.gravity_compensation:
                tau_g = gravity_torque(self.params, q_d)
                theta_d = q_d + spring_deflection_for_torque(self.params, tau_g)
                v_hold = tau_g / self._gain
            else:
                theta_d, v_hold = np.array(q_d, dtype=float), np.zeros(len(q_d))
            self._cache = (theta_d.tolist(), v_hold.tolist())
            self._cache_key = key
        theta_d, v_hold = self._cache
        kp, kd = self._kp, self._kd
        # Scalar math on Python floats: for the few motors of an arm this is ~2x cheaper than
        # four numpy operations on tiny arrays, and IEEE-identical to them elementwise.
        return np.array(
            [
                kp * (td - th) - kd * dth + vh
                for td, th, dth, vh in zip(
                    theta_d, meas.theta.tolist(), meas.dtheta.tolist(), v_hold, strict=True
                )
            ]
        )

    def info(self) -> dict[str, Any]:
        return {"type": "pd", **asdict(self.settings)}

"""Controller types by name: their settings dataclass and how to build them."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any

from fjr_mj.controllers.base import Controller
from fjr_mj.controllers.pd import PDController, PDSettings
from fjr_mj.errors import ParameterError
from fjr_mj.params import RobotParams

__all__ = ["ControllerType", "CONTROLLERS", "register", "build_controller"]


@dataclass(frozen=True)
class ControllerType:
    """A named control law.

    Attributes:
        name: the YAML ``type``.
        settings: frozen dataclass of its settings (defaults in the dataclass; validation in
            its ``__post_init__``).
        build: ``build(nominal_params, settings, control_dt_s) -> Controller``.
        doc: one line for ``fjr-mj list``.
        shares_designs: whether ``build`` takes ``designs=``, a dict of solved set-point
            cells that controllers of one design share
            (:class:`~fjr_mj.controllers.designs.DesignCache`).
    """

    name: str
    settings: type
    build: Callable[..., Controller]
    doc: str
    shares_designs: bool = False

    def build_shared(
        self, nominal: RobotParams, settings: Any, control_dt_s: float, cache: Any = None
    ) -> Controller:
        """``build``, with the solved designs of ``cache`` (a
        :class:`~fjr_mj.controllers.designs.DesignCache`; None: none shared)."""
        if cache is None or not self.shares_designs:
            return self.build(nominal, settings, control_dt_s)
        cells = cache.cells(self.name, settings, nominal, control_dt_s)
        return self.build(nominal, settings, control_dt_s, designs=cells)


CONTROLLERS: dict[str, ControllerType] = {}


def register(ctype: ControllerType) -> ControllerType:
    CONTROLLERS[ctype.name] = ctype
    return ctype


register(
    ControllerType(
        name="pd",
        settings=PDSettings,
        build=PDController,
        doc="motor-side PD (V/rad, V s/rad) with gravity compensation at the reference",
    )
)


def build_controller(
    type_name: str, nominal: RobotParams, control_dt_s: float, settings: Mapping[str, Any]
) -> Controller:
    """Build controller ``type_name`` from a settings mapping (keys checked against its dataclass).

    Raises:
        ParameterError: unknown type or unknown setting key, naming the valid ones.
    """
    if type_name not in CONTROLLERS:
        raise ParameterError(
            f"controller type {type_name!r} is unknown; valid types: {', '.join(CONTROLLERS)}"
        )
    ctype = CONTROLLERS[type_name]
    valid = [f.name for f in fields(ctype.settings)]
    unknown = [k for k in settings if k not in valid]
    if unknown:
        raise ParameterError(
            f"controller {type_name!r}: unknown setting(s) {', '.join(map(repr, unknown))}; "
            f"valid settings: {', '.join(valid)}"
        )
    return ctype.build(nominal, ctype.settings(**settings), control_dt_s)


def _register_fl_lqr() -> None:
    # Imported here, after ControllerType/register exist (fl, lqr, pid import nothing from here).
    from fjr_mj.controllers.fl import FLController, FLSettings
    from fjr_mj.controllers.lqr import LQRController, LQRSettings
    from fjr_mj.controllers.pid import PIDController, PIDSettings

    register(
        ControllerType(
            name="fl",
            settings=FLSettings,
            build=FLController,
            doc="feedback linearization (exact | paper) + linear outer loop (poles | lqr | hinf)",
        )
    )
    register(
        ControllerType(
            name="lqr",
            settings=LQRSettings,
            build=LQRController,
            doc=(
                "LQR on the plant linearised at the target, holding voltage as feed-forward; "
                "integral: model | error adds the model-referenced (or plain) integral"
            ),
        )
    )
    register(
        ControllerType(
            name="pid",
            settings=PIDSettings,
            build=PIDController,
            doc=(
                "PID on the link error through the voltage, gravity compensation, anti-windup; "
                "default gains: rigid-joint triple pole at 0.3 of the joint resonance"
            ),
        )
    )


_register_fl_lqr()


def _register_hinf() -> None:
    # The Taylor-series nonlinear H-infinity controllers (paper §4-6).
    from fjr_mj.controllers.fl_hinf import FLHinfController, FLHinfSettings
    from fjr_mj.controllers.nl_hinf import NLHinfController, NLHinfSettings

    register(
        ControllerType(
            name="fl_hinf",
            settings=FLHinfSettings,
            build=FLHinfController,
            doc="feedback linearization + Taylor-series nonlinear H-inf (paper eq. 27-46)",
            shares_designs=True,
        )
    )
    register(
        ControllerType(
            name="nl_hinf",
            settings=NLHinfSettings,
            build=NLHinfController,
            doc="Taylor-series nonlinear H-inf on the nonlinear plant (the paper's comparator)",
            shares_designs=True,
        )
    )


_register_hinf()

"""Feeny–Moon motor-side friction (paper eq. 9): the formula, and the plugin configuration.

    f2(v) = fc (mu_k + (1 - mu_k) sech(beta v)) tanh(alpha v)

:func:`feeny_moon` is the formula in numpy, in the plugin's order of operations (the
controllers' models use it, and the tests check the plugin against it); :func:`plugin_config`
configures one ``fjr.feeny_moon`` instance (:mod:`fjr_mj.plugin`) per motor joint. This module
does not import MuJoCo. The formula, the plugin and the timestep bound it sets: docs/design.md,
sections 'Physics' and 'The friction plugin'.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from fjr_mj.params import FrictionParams

__all__ = ["feeny_moon", "feeny_moon_derivative", "plugin_config", "PLUGIN_KEYS"]

#: The plugin's ``<config>`` keys besides ``joint``, in :class:`FrictionParams` field order.
PLUGIN_KEYS = ("coulomb", "mu_k", "alpha", "beta")


def plugin_config(friction: FrictionParams, joint: str) -> dict[str, str]:
    """The ``fjr.feeny_moon`` instance configuration for motor joint ``joint``.

    Values are written with ``repr``, the shortest text that reads back as the same double, so
    the plugin's parsed parameters equal the :class:`FrictionParams` bit for bit, padded with
    spaces to :data:`PLUGIN_VALUE_WIDTH` characters: models of one structure then have
    configuration texts of one length, so a batch can hold each simulation's friction as a
    per-simulation model field.
    """
    out = {"joint": joint}
    for key in PLUGIN_KEYS:
        out[key] = repr(float(getattr(friction, key))).ljust(PLUGIN_VALUE_WIDTH)
    return out


#: Width of a configuration value: the longest ``repr`` of a double (``-2.2250738585072014e-308``).
PLUGIN_VALUE_WIDTH = 24


def _sech(x: np.ndarray) -> np.ndarray:
    # 2 e^{-|x|} / (1 + e^{-2|x|}): no overflow for large |x| (cosh would overflow past ~710).
    e = np.exp(-np.abs(x))
    return 2.0 * e / (1.0 + e * e)


def feeny_moon(
    v: ArrayLike, *, coulomb: ArrayLike, mu_k: ArrayLike, alpha: ArrayLike, beta: ArrayLike
) -> np.ndarray:
    """Feeny–Moon friction torque f2(v) (paper eq. 9, sech for the paper's cosh⁻¹).

    Args:
        v: motor speed θ', rad/s (any shape; the parameters broadcast against it).
        coulomb: fc, N m. mu_k: kinetic/static ratio in [0, 1]. alpha: tanh steepness, s/rad.
        beta: Stribeck decay rate, s/rad.

    Returns:
        f2(v) = fc (mu_k + (1 - mu_k) sech(beta v)) tanh(alpha v), N m, same shape as the
        broadcast of the inputs. The plant feels -f2(θ').
    """
    v = np.asarray(v, dtype=float)
    fc, mk, a, b = (np.asarray(x, dtype=float) for x in (coulomb, mu_k, alpha, beta))
    return fc * (mk + (1.0 - mk) * _sech(b * v)) * np.tanh(a * v)


def feeny_moon_derivative(
    v: ArrayLike, *, coulomb: ArrayLike, mu_k: ArrayLike, alpha: ArrayLike, beta: ArrayLike
) -> np.ndarray:
    """df2/dv, N m s/rad (same arguments as :func:`feeny_moon`).

    d/dv [fc s(v) tanh(alpha v)] with s = mu_k + (1 - mu_k) sech(beta v):
    fc [-(1 - mu_k) beta sech(beta v) tanh(beta v) tanh(alpha v) + s alpha sech²(alpha v)].
    At v = 0 it is fc alpha (the slope that bounds an explicit integrator's timestep).
    """
    v = np.asarray(v, dtype=float)
    fc, mk, a, b = (np.asarray(x, dtype=float) for x in (coulomb, mu_k, alpha, beta))
    sb = _sech(b * v)
    sa = _sech(a * v)
    s = mk + (1.0 - mk) * sb
    return fc * (-(1.0 - mk) * b * sb * np.tanh(b * v) * np.tanh(a * v) + s * a * sa * sa)

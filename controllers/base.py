"""The controller protocol: what the simulator calls at the control rate.

A controller is built once with its *nominal* parameters (never the perturbed plant's), the
control period and its settings, then called every ``control_dt`` with the measured state and
the reference; it returns one voltage per motor, held zero-order until the next call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Measurement", "ReferenceSample", "Controller"]


@dataclass(frozen=True)
class Measurement:
    """Measured state at time t (what the paper assumes available: full state).

    Attributes:
        t: time, s.
        q, dq: link angles (rad, from hanging down) and rates (rad/s), shape (n,).
        theta, dtheta: motor angles (link side of the gearbox) and rates, shape (n,).
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at time t.

    Attributes:
        q: commanded link angles, rad, shape (n,).
        derivatives: shape (k, n): rows are q_ref', q_ref'', ... up to the order the reference
            provides (k may be 0; a step has k = 0 and all derivatives are zero).
    """

    q: np.ndarray
    derivatives: np.ndarray

    def derivative(self, order: int) -> np.ndarray:
        """q_ref^(order) (order ≥ 1), zeros beyond what the reference provides."""
        if order == 0:
            return self.q
        if order <= self.derivatives.shape[0]:
            return self.derivatives[order - 1]
        return np.zeros_like(self.q)


@runtime_checkable
class Controller(Protocol):
    """Called at the control rate; returns the voltages to hold over the next interval."""

    def reset(self) -> None:
        """Forget internal state (integrators, held voltages) before a new run."""
        ...

    def __call__(self, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
        """Voltages, V, shape (n,), before the motor's saturation."""
        ...

    def info(self) -> dict[str, Any]:
        """JSON-ready settings and design data, written into the run's meta."""
        ...

"""The controller protocol: what the simulator calls at the control rate.

A controller is built once with its *nominal* parameters (never the perturbed plant's), the
control period and its settings, then called every ``control_dt`` with the measured state and
the reference; it returns one voltage per motor, held zero-order until the next call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "Measurement",
    "ReferenceSample",
    "Controller",
    "BatchMeasurement",
    "BatchReference",
    "as_batch_controller",
]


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


@dataclass(frozen=True)
class BatchMeasurement:
    """Measured states of nsim simulations at one time t (rows: simulations)."""

    t: float
    q: np.ndarray
    dq: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray

    def row(self, i: int) -> Measurement:
        return Measurement(self.t, self.q[i], self.dq[i], self.theta[i], self.dtheta[i])


@dataclass(frozen=True)
class BatchReference:
    """References of nsim simulations at one time: q (nsim, n), derivatives (nsim, k, n)."""

    q: np.ndarray
    derivatives: np.ndarray

    def row(self, i: int) -> ReferenceSample:
        return ReferenceSample(self.q[i], self.derivatives[i])


class _PerRow:
    def __init__(self, ctrl: Any) -> None:
        self._proto = ctrl
        self._rows: list[Any] = []

    def reset_batch(self, nsim: int) -> None:
        import copy

        if nsim == 1:
            self._rows = [self._proto]
        else:
            self._rows = [copy.deepcopy(self._proto) for _ in range(nsim)]
        for c in self._rows:
            if hasattr(c, "reset"):
                c.reset()

    def batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        return np.array(
            [
                np.asarray(c(meas.row(i), ref.row(i)), dtype=float).reshape(-1)
                for i, c in enumerate(self._rows)
            ]
        )

    def info(self) -> dict[str, Any]:
        return self._proto.info() if hasattr(self._proto, "info") else {}


def as_batch_controller(ctrl: Any) -> Any:
    """ctrl itself when it has ``batch``; else a per-row wrapper (one deep copy per row)."""
    if hasattr(ctrl, "batch") and hasattr(ctrl, "reset_batch"):
        return ctrl
    return _PerRow(ctrl)

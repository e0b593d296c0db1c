"""Reference trajectories for the link angles: steps, smooth rest-to-rest ramps, sines, multisines.

Every reference is a frozen dataclass of plain tuples (picklable, hashable) with one entry per
link, SI radians; ``sample(t)`` returns a :class:`ReferenceSample` with the angle and its exact
derivatives up to order 4. :class:`StepReference`, :class:`SmoothStepReference` (a degree-9
rest-to-rest polynomial), :class:`SineReference` and :class:`MultisineReference` (Schroeder
phases by default). Their formulas: docs/design.md, section 'Reference trajectories'.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from fjr_mj.controllers.base import ReferenceSample

__all__ = [
    "Reference",
    "StepReference",
    "SmoothStepReference",
    "SineReference",
    "MultisineReference",
    "DERIVATIVE_ORDER",
    "schroeder_phases",
]

DERIVATIVE_ORDER = 4
"""Every reference provides q_ref', ..., q_ref'''' (rows of ``ReferenceSample.derivatives``)."""


@runtime_checkable
class Reference(Protocol):
    """What the simulator and controllers need of a reference."""

    @property
    def n_links(self) -> int: ...

    @property
    def label(self) -> str:
        """Short, filename-safe text for run ids (e.g. ``90deg``)."""
        ...

    def sample(self, t: float) -> ReferenceSample:
        """q_ref(t), rad, shape (n,), and derivatives, shape (4, n)."""
        ...

    def grid(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`sample` at every t[k] at once: q (N, n) and derivatives (N, 4, n)."""
        ...

    def to_meta(self) -> dict[str, Any]:
        """JSON-ready description (``type`` plus its parameters, degrees where named ``_deg``)."""
        ...


def _tuple(x: float | Sequence[float]) -> tuple[float, ...]:
    arr = np.atleast_1d(np.asarray(x, dtype=float))
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"expected a number or a non-empty list of numbers, got {x!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"expected finite numbers, got {x!r}")
    return tuple(float(v) for v in arr)


def _deg(values: tuple[float, ...]) -> list[float]:
    return [round(math.degrees(v), 9) for v in values]


def _fmt(x: float) -> str:
    """Compact number for labels: 90.0 -> '90', 0.25 -> '0.25'."""
    return f"{x:.6g}"


def _angles_label(values: tuple[float, ...]) -> str:
    degs = [math.degrees(v) for v in values]
    if all(abs(d - degs[0]) < 1e-9 for d in degs):
        return f"{_fmt(degs[0])}deg"
    return "_".join(_fmt(d) for d in degs) + "deg"


@dataclass(frozen=True)
class StepReference:
    """A constant target from t = 0 (a step from wherever the arm starts).

    Attributes:
        target_rad: commanded link angles, rad, one per link.
    """

    target_rad: tuple[float, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "target_rad", _tuple(self.target_rad))

    @property
    def n_links(self) -> int:
        return len(self.target_rad)

    def _constant(self) -> ReferenceSample:
        # Built once (the hot loop samples it every control step); read-only arrays.
        cached = self.__dict__.get("_sample")
        if cached is None:
            q = np.array(self.target_rad)
            d = np.zeros((DERIVATIVE_ORDER, q.size))
            q.flags.writeable = False
            d.flags.writeable = False
            cached = ReferenceSample(q=q, derivatives=d)
            object.__setattr__(self, "_sample", cached)
        return cached

    @property
    def label(self) -> str:
        return _angles_label(self.target_rad)

    @property
    def final_rad(self) -> tuple[float, ...]:
        """The angle the reference settles at (the step's target)."""
        return self.target_rad

    def sample(self, t: float) -> ReferenceSample:
        return self._constant()

    def grid(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = self._constant()
        N = len(t)
        return np.broadcast_to(s.q, (N, *s.q.shape)), np.broadcast_to(
            s.derivatives, (N, *s.derivatives.shape)
        )

    def to_meta(self) -> dict[str, Any]:
        return {"type": "step", "target_deg": _deg(self.target_rad)}


# Degree-9 rest-to-rest polynomial s(τ) = Σ c_k τ^k (k = 5..9): s(0)=0, s(1)=1, s^(j)(0) =
# s^(j)(1) = 0 for j = 1..4.
_SMOOTH_COEFFS = np.array([0, 0, 0, 0, 0, 126.0, -420.0, 540.0, -315.0, 70.0])


def _horner_tables() -> tuple[tuple[float, ...], ...]:
    """Coefficients of s^(j)(τ) = Σ_k c_k k!/(k-j)! τ^(k-j), j = 0..4, highest power first."""
    tables = []
    for j in range(DERIVATIVE_ORDER + 1):
        coeffs = [float(_SMOOTH_COEFFS[k]) * math.perm(k, j) for k in range(j, _SMOOTH_COEFFS.size)]
        tables.append(tuple(reversed(coeffs)))
    return tuple(tables)


_SMOOTH_HORNER = _horner_tables()


def _smooth_jet(tau: float) -> list[float]:
    """s and its τ-derivatives 1..4 of the degree-9 blend at τ (clamped to [0, 1])."""
    if tau <= 0.0:
        return [0.0] * (DERIVATIVE_ORDER + 1)
    if tau >= 1.0:
        return [1.0] + [0.0] * DERIVATIVE_ORDER
    out = []
    for table in _SMOOTH_HORNER:  # Horner in Python floats: this runs every control step
        acc = 0.0
        for c in table:
            acc = acc * tau + c
        out.append(acc)
    return out


@dataclass(frozen=True)
class SmoothStepReference:
    """A rest-to-rest ramp from ``initial_rad`` to ``target_rad`` over ``ramp_s`` seconds.

    q_ref(t) = q0 + (q1 - q0) s((t - start_s) / ramp_s) with the degree-9 blend s of the module
    docstring; q_ref^(j) = (q1 - q0) s^(j)(τ) / ramp_s^j.

    Attributes:
        initial_rad: start angles, rad (the run's initial link angles).
        target_rad: final angles, rad.
        ramp_s: duration of the ramp, s (> 0).
        start_s: time the ramp begins, s (≥ 0); q_ref = initial_rad before it.
    """

    initial_rad: tuple[float, ...]
    target_rad: tuple[float, ...]
    ramp_s: float
    start_s: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "initial_rad", _tuple(self.initial_rad))
        object.__setattr__(self, "target_rad", _tuple(self.target_rad))
        if len(self.initial_rad) != len(self.target_rad):
            raise ValueError(
                f"initial_rad has {len(self.initial_rad)} entries, target_rad "
                f"{len(self.target_rad)}: expected one per link each"
            )
        if not (math.isfinite(self.ramp_s) and self.ramp_s > 0):
            raise ValueError(f"ramp_s: expected a positive duration in s, got {self.ramp_s!r}")
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise ValueError(f"start_s: expected a time >= 0 in s, got {self.start_s!r}")

    @property
    def n_links(self) -> int:
        return len(self.target_rad)

    @property
    def label(self) -> str:
        return "smooth" + _angles_label(self.target_rad)

    @property
    def final_rad(self) -> tuple[float, ...]:
        return self.target_rad

    def sample(self, t: float) -> ReferenceSample:
        q0, dq = self._arrays()
        jet = _smooth_jet((t - self.start_s) / self.ramp_s)
        inv = 1.0 / self.ramp_s
        rows = [jet[j] * inv**j for j in range(1, DERIVATIVE_ORDER + 1)]
        return ReferenceSample(q=q0 + jet[0] * dq, derivatives=np.outer(rows, dq))

    def grid(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # sample()'s Horner scheme and scalings, elementwise over τ: the same roundings.
        q0, dq = self._arrays()
        tau = (np.asarray(t, dtype=float) - self.start_s) / self.ramp_s
        inside = (tau > 0.0) & (tau < 1.0)
        jets = []
        for j, table in enumerate(_SMOOTH_HORNER):
            acc = np.zeros_like(tau)
            for c in table:
                acc = acc * tau + c
            done = 1.0 if j == 0 else 0.0
            jets.append(np.where(inside, acc, np.where(tau >= 1.0, done, 0.0)))
        inv = 1.0 / self.ramp_s
        q = q0 + jets[0][:, None] * dq
        d = np.stack([(jets[j] * inv**j)[:, None] * dq for j in range(1, 5)], axis=1)
        return q, d

    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        cached = self.__dict__.get("_cache")
        if cached is None:
            q0 = np.array(self.initial_rad)
            cached = (q0, np.array(self.target_rad) - q0)
            object.__setattr__(self, "_cache", cached)
        return cached

    def to_meta(self) -> dict[str, Any]:
        return {
            "type": "smooth_step",
            "initial_deg": _deg(self.initial_rad),
            "target_deg": _deg(self.target_rad),
            "ramp_s": self.ramp_s,
            "start_s": self.start_s,
        }


def _sine_rows(t: float, omega: float, phase: float) -> list[float]:
    """d^j/dt^j sin(ω t + φ) for j = 0..4 (= ω^j sin(ω t + φ + j π/2))."""
    arg = omega * t + phase
    sn, cs = math.sin(arg), math.cos(arg)
    w2 = omega * omega
    return [sn, omega * cs, -w2 * sn, -w2 * omega * cs, w2 * w2 * sn]


@dataclass(frozen=True)
class SineReference:
    """q_ref(t) = offset + amplitude sin(2π f t + phase), per link.

    Attributes:
        offset_rad, amplitude_rad: rad, one per link.
        frequency_hz: f, Hz (> 0).
        phase_rad: φ, rad.
    """

    offset_rad: tuple[float, ...]
    amplitude_rad: tuple[float, ...]
    frequency_hz: float
    phase_rad: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "offset_rad", _tuple(self.offset_rad))
        object.__setattr__(self, "amplitude_rad", _tuple(self.amplitude_rad))
        if len(self.offset_rad) != len(self.amplitude_rad):
            raise ValueError("offset_rad and amplitude_rad: expected one entry per link each")
        if not (math.isfinite(self.frequency_hz) and self.frequency_hz > 0):
            raise ValueError(f"frequency_hz: expected a positive number, got {self.frequency_hz!r}")

    @property
    def n_links(self) -> int:
        return len(self.offset_rad)

    @property
    def label(self) -> str:
        return f"sine{_fmt(self.frequency_hz)}Hz"

    def sample(self, t: float) -> ReferenceSample:
        off, amp = self._arrays()
        rows = _sine_rows(t, 2 * math.pi * self.frequency_hz, self.phase_rad)
        return ReferenceSample(q=off + rows[0] * amp, derivatives=np.outer(rows[1:], amp))

    def grid(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        off, amp = self._arrays()
        omega = 2 * math.pi * self.frequency_hz
        arg = omega * np.asarray(t, dtype=float) + self.phase_rad
        sn, cs = np.sin(arg), np.cos(arg)
        w2 = omega * omega
        rows = [sn, omega * cs, -w2 * sn, -w2 * omega * cs, w2 * w2 * sn]
        q = off + rows[0][:, None] * amp
        d = np.stack([r[:, None] * amp for r in rows[1:]], axis=1)
        return q, d

    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        cached = self.__dict__.get("_cache")
        if cached is None:
            cached = (np.array(self.offset_rad), np.array(self.amplitude_rad))
            object.__setattr__(self, "_cache", cached)
        return cached

    def to_meta(self) -> dict[str, Any]:
        return {
            "type": "sine",
            "offset_deg": _deg(self.offset_rad),
            "amplitude_deg": _deg(self.amplitude_rad),
            "frequency_hz": self.frequency_hz,
            "phase_deg": round(math.degrees(self.phase_rad), 9),
        }


def schroeder_phases(n: int) -> tuple[float, ...]:
    """Schroeder phases φ_k = -π k (k - 1) / n, k = 1..n (low crest factor, equal amplitudes)."""
    return tuple(-math.pi * k * (k - 1) / n for k in range(1, n + 1))


@dataclass(frozen=True)
class MultisineReference:
    """q_ref(t) = offset + Σ_k a_k sin(2π f_k t + φ_k), the same sum on every link.

    Attributes:
        offset_rad: rad, one per link.
        amplitudes_rad: a_k, rad, one per frequency.
        frequencies_hz: f_k, Hz (> 0), distinct.
        phases_rad: φ_k, rad, one per frequency (default: :func:`schroeder_phases`).
    """

    offset_rad: tuple[float, ...]
    amplitudes_rad: tuple[float, ...]
    frequencies_hz: tuple[float, ...]
    phases_rad: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "offset_rad", _tuple(self.offset_rad))
        freqs = _tuple(self.frequencies_hz)
        object.__setattr__(self, "frequencies_hz", freqs)
        amps = _tuple(self.amplitudes_rad)
        if len(amps) == 1 and len(freqs) > 1:
            amps = amps * len(freqs)
        object.__setattr__(self, "amplitudes_rad", amps)
        phases = (
            schroeder_phases(len(freqs)) if self.phases_rad is None else _tuple(self.phases_rad)
        )
        object.__setattr__(self, "phases_rad", phases)
        if not len(amps) == len(phases) == len(freqs):
            raise ValueError(
                f"multisine: expected one amplitude and phase per frequency ({len(freqs)}), got "
                f"{len(amps)} amplitudes and {len(phases)} phases"
            )
        if any(not f > 0 for f in freqs):
            raise ValueError(f"frequencies_hz: expected positive numbers, got {list(freqs)}")
        if len(set(freqs)) != len(freqs):
            raise ValueError(f"frequencies_hz: expected distinct values, got {list(freqs)}")

    @property
    def n_links(self) -> int:
        return len(self.offset_rad)

    @property
    def label(self) -> str:
        return f"multisine{len(self.frequencies_hz)}f"

    def sample(self, t: float) -> ReferenceSample:
        # Row j = Σ_k a_k ω_k^j sin(ω_k t + φ_k + j π/2) = (S @ sin(arg) + C @ cos(arg))_j.
        off, omega, phase, s_mat, c_mat = self._arrays()
        arg = omega * t + phase
        rows = s_mat @ np.sin(arg) + c_mat @ np.cos(arg)
        return ReferenceSample(q=off + rows[0], derivatives=np.outer(rows[1:], np.ones_like(off)))

    def grid(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        off, omega, phase, s_mat, c_mat = self._arrays()
        arg = np.asarray(t, dtype=float)[:, None] * omega + phase  # (N, K)
        rows = np.sin(arg) @ s_mat.T + np.cos(arg) @ c_mat.T  # (N, 5)
        q = off + rows[:, :1]
        d = rows[:, 1:, None] * np.ones_like(off)
        return q, d

    def _arrays(self) -> tuple[np.ndarray, ...]:
        cached = self.__dict__.get("_cache")
        if cached is None:
            a = np.array(self.amplitudes_rad)
            w = 2 * math.pi * np.array(self.frequencies_hz)
            zero = np.zeros_like(a)
            s_mat = np.stack([a, zero, -a * w**2, zero, a * w**4])
            c_mat = np.stack([zero, a * w, zero, -a * w**3, zero])
            cached = (np.array(self.offset_rad), w, np.array(self.phases_rad), s_mat, c_mat)
            object.__setattr__(self, "_cache", cached)
        return cached

    def to_meta(self) -> dict[str, Any]:
        return {
            "type": "multisine",
            "offset_deg": _deg(self.offset_rad),
            "amplitude_deg": _deg(self.amplitudes_rad),
            "frequencies_hz": list(self.frequencies_hz),
            "phases_deg": _deg(self.phases_rad),  # type: ignore[arg-type]
        }

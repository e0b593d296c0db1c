"""Disturbances of a run: external link torques, as :class:`Impact` pulses and :class:`Load`
constant torques, and their piecewise-constant profile on the physics steps.

Both act through the link dof's ``qfrc_applied``, an external torque on the link side of the
joint (added to the link's equation of motion, positive along +q). A disturbance covering
[start, end) acts on the physics steps j with j h in [start, end), h the timestep, so a run's
disturbance torques change only at step boundaries, and a batch applies each change once
(:func:`merged_events`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from fjr_mj.errors import ParameterError
from fjr_mj.numbers import finite as _finite_number

__all__ = ["Impact", "Load", "Disturbance", "pulse_profile", "merged_events"]


@dataclass(frozen=True)
class Impact:
    """A torque pulse on link joint ``link`` (its dof's ``qfrc_applied``).

    Attributes:
        link: 1-based link number.
        at_s: start of the pulse, s.
        torque_Nm: torque, N m (positive along +q).
        duration_s: the pulse acts on the physics steps starting in [at_s, at_s + duration_s).
    """

    link: int
    at_s: float
    torque_Nm: float
    duration_s: float

    def __post_init__(self) -> None:
        if not isinstance(self.link, int) or isinstance(self.link, bool) or self.link < 1:
            raise ParameterError(f"impact.link: expected a link number >= 1, got {self.link!r}")
        _finite_number("impact.at_s", self.at_s, nonneg=True)
        _finite_number("impact.torque_Nm", self.torque_Nm)
        _finite_number("impact.duration_s", self.duration_s, positive=True)

    def to_meta(self) -> dict[str, Any]:
        """JSON-ready: ``{"type": "impact", "link", "at_s", "torque_Nm", "duration_s"}``."""
        return {"type": "impact", **asdict(self)}


@dataclass(frozen=True)
class Load:
    """A constant external torque on link joint ``link`` (its dof's ``qfrc_applied``) over an
    interval: a payload, a hand pushing, a gravity model error.

    Attributes:
        link: 1-based link number.
        torque_Nm: torque, N m (positive along +q).
        from_s: start, s.
        until_s: end, s (> from_s); None: to the end of the run. The load acts on the physics
            steps starting in [from_s, until_s), as an :class:`Impact` does on its pulse.
    """

    link: int
    torque_Nm: float
    from_s: float = 0.0
    until_s: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.link, int) or isinstance(self.link, bool) or self.link < 1:
            raise ParameterError(f"load.link: expected a link number >= 1, got {self.link!r}")
        _finite_number("load.torque_Nm", self.torque_Nm)
        _finite_number("load.from_s", self.from_s, nonneg=True)
        if self.until_s is not None:
            _finite_number("load.until_s", self.until_s)
            if not self.until_s > self.from_s:
                raise ParameterError(
                    f"load.until_s: expected a time after from_s = {self.from_s:g} s (or null: "
                    f"to the end), got {self.until_s!r}"
                )

    def to_meta(self) -> dict[str, Any]:
        """JSON-ready: ``{"type": "load", "link", "torque_Nm", "from_s", "until_s"}``."""
        return {"type": "load", **asdict(self)}


#: What ``disturbances`` of a run may hold.
Disturbance = Impact | Load


def _interval(d: Disturbance) -> tuple[float, float]:
    """[start, end) of a disturbance, s (end inf: to the end of the run)."""
    if isinstance(d, Impact):
        return d.at_s, d.at_s + d.duration_s
    return d.from_s, math.inf if d.until_s is None else d.until_s


def pulse_profile(
    impacts: Sequence[Disturbance], n_links: int, timestep: float, n_steps: int
) -> list[tuple[int, np.ndarray]]:
    """Piecewise-constant link torques of impacts and loads as (first physics step, torque (n,))
    change points."""
    edges: set[int] = set()
    spans: list[tuple[int, int, int, float]] = []
    for imp in impacts:
        if imp.link > n_links:
            kind = "impact" if isinstance(imp, Impact) else "load"
            raise ParameterError(
                f"{kind}.link: link {imp.link} out of range; links are numbered 1..{n_links}"
            )
        # Step j covers [j h, (j+1) h); it is inside the interval when j h ∈ [start, end).
        start, end = _interval(imp)
        j0 = math.ceil(start / timestep - 1e-9)
        j1 = n_steps if math.isinf(end) else math.ceil(end / timestep - 1e-9)
        j0, j1 = min(j0, n_steps), min(j1, n_steps)
        if j1 > j0:
            spans.append((j0, j1, imp.link - 1, imp.torque_Nm))
            edges.update((j0, j1))
    out: list[tuple[int, np.ndarray]] = []
    for e in sorted(edges):
        tau = np.zeros(n_links)
        for j0, j1, i, torque in spans:
            if j0 <= e < j1:
                tau[i] += torque
        out.append((e, tau))
    return out


def merged_events(
    dists: Sequence[Sequence[Disturbance]], n: int, timestep: float, n_steps: int
) -> list[tuple[int, list[tuple[int, np.ndarray]]]]:
    """Every simulation's impact and load change points merged:
    (physics step, [(sim, torque (n,))])."""
    merged: dict[int, list[tuple[int, np.ndarray]]] = {}
    for i, ds in enumerate(dists):
        for e, tau in pulse_profile(ds, n, timestep, n_steps):
            merged.setdefault(e, []).append((i, tau))
    return sorted(merged.items())

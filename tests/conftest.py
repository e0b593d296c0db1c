"""Shared fixtures: parameter presets and a step reference."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from fjr_mj.controllers.base import ReferenceSample
from fjr_mj.params import RobotParams, preset


class StepReference:
    """q_ref(t) = target for t ≥ at_s, else initial (all derivatives zero)."""

    def __init__(
        self, target: Sequence[float] | float, *, at_s: float = 0.0, initial: float = 0.0
    ) -> None:
        self.target = np.atleast_1d(np.asarray(target, dtype=float))
        self.at_s = at_s
        n = self.target.shape[0]
        self._after = ReferenceSample(q=self.target, derivatives=np.zeros((0, n)))
        self._before = ReferenceSample(q=np.full(n, float(initial)), derivatives=np.zeros((0, n)))

    def sample(self, t: float) -> ReferenceSample:
        return self._after if t >= self.at_s else self._before


@pytest.fixture
def paper_table() -> RobotParams:
    """paper_table preset, one link (friction on: DEFAULT_FRICTION)."""
    return preset("paper_table")


@pytest.fixture
def paper_table_frictionless() -> RobotParams:
    """paper_table preset, one link, Feeny–Moon friction off."""
    return preset("paper_table").with_values({"friction.coulomb": 0.0})


@pytest.fixture
def step_reference() -> type[StepReference]:
    """The StepReference class: ``step_reference([np.pi / 2])``."""
    return StepReference

"""The package's error base class: every error a user can cause derives from it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = ["FjrError", "ScenarioError", "ParameterError", "InfeasibleError"]


class FjrError(ValueError):
    """Base class of every user-facing fjr_mj error (a ValueError)."""


class ParameterError(FjrError):
    """A physical parameter is out of range, inconsistent, or names an unknown field."""


class ScenarioError(FjrError):
    """A scenario file is malformed; the message names the file, key path and expectation.

    Attributes:
        problems: the problems as data (:class:`fjr_mj.scenario.Problem`: ``path``, a tuple of
            keys and indices, ``message``, ``line``, ``column``); empty where not collected.
        source: the file (or ``<scenario>``), None where not known.
    """

    def __init__(
        self, message: str, *, problems: Sequence[Any] = (), source: str | None = None
    ) -> None:
        super().__init__(message)
        self.problems = tuple(problems)
        self.source = source


class InfeasibleError(FjrError):
    """A design problem has no solution (e.g. no stabilising H-infinity Riccati solution)."""

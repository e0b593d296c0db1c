"""The package's error base class: every error a user can cause derives from it."""

from __future__ import annotations

__all__ = ["FjrError", "ScenarioError", "ParameterError", "InfeasibleError"]


class FjrError(ValueError):
    """Base class of every user-facing fjr_mj error (a ValueError)."""


class ParameterError(FjrError):
    """A physical parameter is out of range, inconsistent, or names an unknown field."""


class ScenarioError(FjrError):
    """A scenario file is malformed; the message names the file, key path and expectation."""


class InfeasibleError(FjrError):
    """A design problem has no solution (e.g. no stabilising H-infinity Riccati solution)."""

"""A loaded scenario: the validated file (:class:`~fjr_mj.scenario.schema.Scenario`, which
holds only what the file says), where it came from, and its resolution."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from fjr_mj.scenario.problems import KeyPath, Problems
from fjr_mj.scenario.resolve import Resolved, resolve
from fjr_mj.scenario.schema import Scenario

__all__ = ["Loaded", "resolved"]


@dataclass(frozen=True)
class Loaded:
    """What loading a scenario returns (:func:`fjr_mj.scenario.load_scenario`).

    The schema's keys read through (``loaded.duration_s`` is ``loaded.scenario.duration_s``),
    so a Loaded reads like the file it came from.

    Attributes:
        scenario: the validated keys, as written (defaults filled in).
        resolution: what its runs are expanded from (:class:`~fjr_mj.scenario.resolve.Resolved`).
        source: the file (or ``<scenario>``), for messages.
        positions: 1-based (line, column) of the file's keys and list items, by key path.
    """

    scenario: Scenario
    resolution: Resolved
    source: str = "<scenario>"
    positions: Mapping[KeyPath, tuple[int, int]] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The scenario's name (the ``name`` key, else the file's stem)."""
        return self.resolution.name

    def resolved(self) -> Resolved:
        """:attr:`resolution` (the name older callers use)."""
        return self.resolution

    def problems(self) -> Problems:
        """An empty :class:`~fjr_mj.scenario.problems.Problems` that reports at this file's
        positions."""
        return Problems(self.source, self.positions)

    def __getattr__(self, name: str) -> Any:
        # only for names a Loaded lacks: the schema's keys and methods (never private names,
        # so that copying and pickling, which look some up before the fields exist, work)
        if name.startswith("_") or name in {f.name for f in fields(Loaded)}:
            raise AttributeError(name)
        return getattr(self.scenario, name)


def resolved(
    scenario: Scenario | Loaded,
    source: str = "<scenario>",
    positions: Mapping[KeyPath, tuple[int, int]] | None = None,
) -> Loaded:
    """A :class:`Loaded` (a Loaded is returned as it is; a bare Scenario is resolved here).

    Raises:
        ScenarioError: as :func:`fjr_mj.scenario.resolve.resolve`.
    """
    if isinstance(scenario, Loaded):
        return scenario
    pos = dict(positions or {})
    return Loaded(scenario, resolve(scenario, source, pos), source, pos)

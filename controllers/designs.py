"""Solved set-point designs shared between controllers of one design.

A :class:`DesignCache` keeps, per design (controller type, settings, nominal parameters,
control period), the designs solved for each set-point cell. Every controller built with the
same design in a process that holds the cache uses one dict of cells
(:meth:`DesignCache.cells`), so no HJI is solved twice for one cell: the scenario check fills
it (:mod:`fjr_mj.scenario.resolve`), the calibration's batches and the runs in that process
read and extend it. A design is a pure function of its key (the laws are immutable), so a run
gives the same numbers with a cached design as with a fresh one.
"""

from __future__ import annotations

from typing import Any

__all__ = ["DesignCache"]


class DesignCache:
    """Designs by (type, settings, nominal, control period), then by set-point cell."""

    def __init__(self) -> None:
        self._cells: dict[Any, dict[Any, Any]] = {}

    def cells(self, type_name: str, settings: Any, nominal: Any, control_dt: float) -> dict:
        """The cells of one design: a dict ``cell -> design`` its controllers share (a fresh,
        unshared dict when the key cannot be hashed)."""
        key = (type_name, settings, nominal, float(control_dt))
        try:
            return self._cells.setdefault(key, {})
        except TypeError:  # unhashable settings: nothing shared
            return {}

    def __len__(self) -> int:
        """Cells solved, over every design."""
        return sum(len(c) for c in self._cells.values())

    def __getstate__(self) -> dict[str, Any]:
        # a copy sent to another process starts empty (it solves its own cells there)
        return {"_cells": {}}

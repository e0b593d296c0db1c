"""Problems found in a scenario: key path and file position as data, raised as one error."""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from fjr_mj.errors import ScenarioError

__all__ = ["KeyPath", "Problem", "Problems", "key_text", "show"]

#: A key path as data: mapping keys and sequence indices, e.g. ("controllers", 0, "kp").
KeyPath = tuple[str | int, ...]
#: 1-based (line, column) of keys and items, by key path.
Positions = Mapping[KeyPath, tuple[int, int]]

#: Problems listed in a message at most (ScenarioError.problems holds them all).
MAX_LISTED = 10

_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def key_text(path: Iterable[Any]) -> str:
    """``controllers[0].kp``, ``overrides["link[3].mass"]``; ``(top level)`` for ()."""
    out = ""
    for p in path:
        if isinstance(p, int) and not isinstance(p, bool):
            out += f"[{p}]"
        elif _IDENT.match(str(p)):
            out += ("." if out else "") + str(p)
        else:  # a lone surrogate is written as its escape, so the message can be printed
            out += '["' + str(p).encode("utf-8", "backslashreplace").decode("utf-8") + '"]'
    return out or "(top level)"


def show(x: Any) -> str:
    """A short repr for messages."""
    if isinstance(x, int) and not isinstance(x, bool) and abs(x) >= 10**80:
        return f"an integer of {len(str(abs(x)))} digits" if abs(x) < 10**4000 else "a huge integer"
    s = repr(x)
    return s if len(s) <= 80 else s[:77] + "..."


@dataclass(frozen=True)
class Problem:
    """One problem: where (key path; line and column, 1-based, when known) and what."""

    path: KeyPath
    message: str
    line: int | None = None
    column: int | None = None

    @property
    def key(self) -> str:
        return key_text(self.path)

    def located(self, source: str) -> str:
        """``file:line:col`` (or just the file when the position is unknown)."""
        return f"{source}:{self.line}:{self.column}" if self.line is not None else source

    def text(self, source: str) -> str:
        where = self.located(source)
        return f"{where}: {self.key}: {self.message}" if self.path else f"{where}: {self.message}"


def position(path: KeyPath, positions: Positions | None) -> tuple[int, int] | None:
    """The position of ``path``, else of its nearest enclosing key."""
    if not positions:
        return None
    for k in range(len(path), -1, -1):
        if path[:k] in positions:
            return positions[path[:k]]
    return None


class Problems:
    """Collects problems; :meth:`raise_if_any` raises them as one :class:`ScenarioError`."""

    def __init__(self, source: str, positions: Positions | None = None) -> None:
        self.source = source
        self.positions = positions
        self.items: list[Problem] = []
        self._seen: set[tuple[KeyPath, str]] = set()

    def __bool__(self) -> bool:
        return bool(self.items)

    def add(self, path: Iterable[str | int], message: str) -> None:
        path = tuple(path)
        if (path, message) in self._seen:
            return
        self._seen.add((path, message))
        pos = position(path, self.positions)
        line, col = pos if pos is not None else (None, None)
        self.items.append(Problem(path, message, line, col))

    def add_problem(self, problem: Problem) -> None:
        """Add a problem whose position is already known."""
        self._seen.add((problem.path, problem.message))
        self.items.append(problem)

    def has(self, prefix: KeyPath) -> bool:
        """Whether a problem was found at or under ``prefix``."""
        return any(p.path[: len(prefix)] == prefix for p in self.items)

    def error(self) -> ScenarioError:
        src = self.source
        if len(self.items) == 1:
            msg = self.items[0].text(src)
        else:
            lines = [f"{src}: {len(self.items)} problems:"]
            lines += [f"  {p.text(src)}" for p in self.items[:MAX_LISTED]]
            if len(self.items) > MAX_LISTED:
                lines.append(f"  ... and {len(self.items) - MAX_LISTED} more")
            msg = "\n".join(lines)
        return ScenarioError(msg, problems=self.items, source=src)

    def raise_if_any(self) -> None:
        if self.items:
            raise self.error()

"""Loading: scenario files read as YAML 1.2 (ruamel.yaml), with limits, then validated.

A file is refused, with its position, when it is larger than :data:`MAX_FILE_BYTES`, is not
UTF-8 text, nests deeper than :data:`MAX_DEPTH`, holds more than :data:`MAX_NODES` values
once its aliases are expanded (alias bombs), or has a duplicate or complex (list or mapping)
key, or more than one document.
"""

from __future__ import annotations

import codecs
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import ValidationError
from ruamel.yaml import YAML
from ruamel.yaml import events as ev
from ruamel.yaml.error import MarkedYAMLError, YAMLError
from ruamel.yaml.reader import ReaderError

from fjr_mj.errors import ScenarioError
from fjr_mj.scenario.loaded import Loaded, resolved
from fjr_mj.scenario.paths import locate_scenario
from fjr_mj.scenario.problems import KeyPath, Problem, Problems, show
from fjr_mj.scenario.schema import Scenario, add_validation_errors

__all__ = [
    "MAX_FILE_BYTES",
    "MAX_DEPTH",
    "MAX_NODES",
    "MAX_INT_DIGITS",
    "read_yaml",
    "load_scenario",
    "parse_scenario",
    "with_duration",
]

#: Scenario files larger than this are refused (64 KiB; the built-in ones are below 4 KiB).
MAX_FILE_BYTES = 64 * 1024
#: Nesting of lists and mappings at most (the built-in scenarios use 5).
MAX_DEPTH = 32
#: Values (scalars, lists, mappings) in a file at most, counted with aliases expanded.
MAX_NODES = 100_000

#: Digits of a decimal integer at most (Python refuses to convert more than 4300; the
#: largest integer a scenario takes, a seed below 2**63, has 19; integers beyond the float
#: range, 309 digits, are refused after reading, by the value they are given to).
MAX_INT_DIGITS = 1000

Positions = dict[KeyPath, tuple[int, int]]

_INT = re.compile(r"[-+]?[0-9][0-9_]*")


def _long_int(e: Any) -> str | None:
    """Why a plain scalar is refused as an integer of too many digits (None: it is not)."""
    if not isinstance(e, ev.ScalarEvent) or e.style is not None or e.tag is not None:
        return None
    digits = len(e.value.lstrip("+-").replace("_", ""))
    if digits > MAX_INT_DIGITS and _INT.fullmatch(e.value):
        return f"an integer of {digits} digits; expected at most {MAX_INT_DIGITS} digits"
    return None


# --------------------------------------------------------------------------------------------
# Bytes -> text
# --------------------------------------------------------------------------------------------


def _read(node: Any, source: str) -> bytes:
    too_big = f"{source}: larger than {MAX_FILE_BYTES // 1024} KiB, the limit for a scenario file"
    try:
        if isinstance(node, Path):
            if node.stat().st_size > MAX_FILE_BYTES:
                raise ScenarioError(too_big)
            with node.open("rb") as f:
                raw = f.read(MAX_FILE_BYTES + 1)
        else:
            raw = node.read_bytes()
    except OSError as e:
        raise ScenarioError(f"{source}: cannot read the file: {e.strerror or e}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(too_big)
    return raw


def _line_col(raw: bytes, offset: int) -> tuple[int, int]:
    start = raw.rfind(b"\n", 0, offset) + 1
    col = len(raw[start:offset].decode("utf-8", errors="replace")) + 1
    return raw.count(b"\n", 0, offset) + 1, col


def decode(raw: bytes, source: str) -> str:
    """UTF-8 text (a byte-order mark allowed).

    Raises:
        ScenarioError: binary data or another encoding, with the position of the first bad byte.
    """
    if raw.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        raise ScenarioError(f"{source}: UTF-16 text; save the file as UTF-8")
    nul = raw.find(b"\x00")
    if nul >= 0:
        line, col = _line_col(raw, nul)
        raise ScenarioError(f"{source}:{line}:{col}: a binary file (NUL byte), not YAML text")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line, col = _line_col(raw, e.start)
        raise ScenarioError(
            f"{source}:{line}:{col}: not UTF-8 text (byte 0x{raw[e.start]:02x}); "
            "save the file as UTF-8"
        ) from None


# --------------------------------------------------------------------------------------------
# Text -> data and positions
# --------------------------------------------------------------------------------------------


@dataclass
class _Frame:
    mapping: bool
    path: KeyPath
    anchor: str | None
    start: int
    keys: dict[Any, int] = field(default_factory=dict)
    key: Any = None
    want_key: bool = True
    index: int = 0


class _Stop(Exception):
    pass


def _flow_key_hint(text: str, line: int, col: int) -> str:
    """How to write a bracketed key that a flow mapping cannot hold as a plain word."""
    lines = text.splitlines()
    if line >= len(lines):
        return ""
    s = lines[line]
    start = max(s.rfind("{", 0, col), s.rfind(",", 0, col)) + 1
    m = re.match(r"\s*([^\s:,{}]+)", s[start:])
    key = m[1] if m else "link[2].mass"
    return (
        f'; in a flow mapping {{...}} quote a key with brackets, {{"{key}": ...}}, or write '
        f"the mapping in block style, one '{key}: ...' per line"
    )


def _syntax_error(e: YAMLError, text: str, source: str) -> ScenarioError:
    if isinstance(e, ReaderError):
        before = text[: e.position]
        line, col = before.count("\n") + 1, len(before) - (before.rfind("\n") + 1) + 1
        return ScenarioError(
            f"{source}:{line}:{col}: invalid YAML: character {e.character!r} is not allowed"
        )
    if isinstance(e, MarkedYAMLError):
        mark = e.problem_mark or e.context_mark
        where = f":{mark.line + 1}:{mark.column + 1}" if mark is not None else ""
        detail = f"{e.context}, {e.problem}" if e.context else str(e.problem)
        if mark is not None and "flow mapping" in str(e.context) and "got '['" in str(e.problem):
            detail += _flow_key_hint(text, mark.line, mark.column)
        return ScenarioError(f"{source}{where}: invalid YAML: {detail}")
    return ScenarioError(f"{source}: invalid YAML: {e}")


def _scan(text: str, problems: Problems) -> Positions:
    """Walk the YAML events once: the position of every key and item, and the limits."""
    positions: Positions = {}
    frames: list[_Frame] = []
    anchors: dict[str, tuple[int, bool, Any]] = {}  # name -> (values, is a collection, scalar)
    count = 0
    docs = 0

    def stop(path: KeyPath, mark: Any, message: str) -> None:
        problems.add_problem(Problem(path, message, mark.line + 1, mark.column + 1))
        raise _Stop

    for e in YAML(typ="safe", pure=True).parse(text):
        mark = e.start_mark
        if isinstance(e, ev.DocumentStartEvent):
            docs += 1
            if docs > 1:
                stop((), mark, "expected one YAML document, found a second one")
            if e.version is not None and tuple(e.version) != (1, 2):
                stop((), mark, "a %YAML directive other than 1.2; scenario files are YAML 1.2")
            continue
        if isinstance(e, (ev.SequenceEndEvent, ev.MappingEndEvent)):
            f = frames.pop()
            if f.anchor is not None:
                anchors[f.anchor] = (count - f.start + 1, True, None)
            continue
        if not isinstance(e, ev.NodeEvent):
            continue
        top = frames[-1] if frames else None
        alias = anchors.get(e.anchor) if isinstance(e, ev.AliasEvent) else None
        if isinstance(e, ev.AliasEvent) and alias is None:
            stop(top.path if top else (), mark, f"unknown alias *{e.anchor}")
        if top is not None and top.mapping and top.want_key:
            if _long_int(e) is not None:
                stop(top.path, mark, f"a key that is {_long_int(e)}")
            if isinstance(e, ev.ScalarEvent) or (alias is not None and not alias[1]):
                key = e.value if isinstance(e, ev.ScalarEvent) else alias[2]  # type: ignore[index]
                path = top.path + (key,)
                if key in top.keys:
                    stop(path, mark, f"duplicate key (first at line {top.keys[key]})")
                top.keys[key] = mark.line + 1
                top.key, top.want_key = key, False
                positions[path] = (mark.line + 1, mark.column + 1)
                if isinstance(e, ev.ScalarEvent) and e.anchor is not None:
                    anchors[e.anchor] = (1, False, e.value)
                count += 1
                continue
            stop(
                top.path,
                mark,
                "a list or mapping used as a key (a complex key); keys are names such as "
                "kp or link[2].mass",
            )
        if top is None:
            path = ()
        elif top.mapping:
            path = top.path + (top.key,)
            top.want_key = True
        else:
            path = top.path + (top.index,)
            top.index += 1
        positions.setdefault(path, (mark.line + 1, mark.column + 1))
        if _long_int(e) is not None:  # at its key, as the schema's problems are
            line, col = positions[path]
            problems.add_problem(Problem(path, str(_long_int(e)), line, col))
            raise _Stop
        count += alias[0] if alias is not None else 1
        if count > MAX_NODES:
            stop(path, mark, f"more than {MAX_NODES} values (aliases expanded); too large")
        if isinstance(e, ev.CollectionStartEvent):
            frames.append(_Frame(isinstance(e, ev.MappingStartEvent), path, e.anchor, count))
            if len(frames) > MAX_DEPTH:
                stop(path, mark, f"nested deeper than {MAX_DEPTH} levels")
        elif isinstance(e, ev.ScalarEvent) and e.anchor is not None:
            anchors[e.anchor] = (1, False, e.value)
    return positions


def read_yaml(text: str, source: str) -> tuple[Any, Positions]:
    """YAML 1.2 text -> ``(data, positions)``: plain Python values, and the 1-based (line,
    column) of every key and list item by key path.

    Raises:
        ScenarioError: YAML syntax, or one of the limits in the module docstring.
    """
    problems = Problems(source)
    try:
        positions = _scan(text, problems)
        data = YAML(typ="safe", pure=True).load(text)
    except _Stop:
        raise problems.error() from None
    except YAMLError as e:
        raise _syntax_error(e, text, source) from None
    return data, positions


# --------------------------------------------------------------------------------------------
# Data -> Scenario
# --------------------------------------------------------------------------------------------


def _non_finite(x: Any, path: KeyPath, problems: Problems) -> set[KeyPath]:
    """Report .nan, .inf and integers beyond the float range, anywhere; their paths."""
    out: set[KeyPath] = set()
    stack: list[tuple[Any, KeyPath]] = [(x, path)]
    while stack:
        v, p = stack.pop()
        if isinstance(v, Mapping):
            stack.extend((w, p + (k,)) for k, w in reversed(list(v.items())))
        elif isinstance(v, (list, tuple)):
            stack.extend((w, p + (i,)) for i, w in reversed(list(enumerate(v))))
        elif isinstance(v, float) and not math.isfinite(v):
            yaml = ".nan" if math.isnan(v) else ("-.inf" if v < 0 else ".inf")
            problems.add(p, f"expected a finite number, got {yaml}")
            out.add(p)
        elif isinstance(v, int) and not isinstance(v, bool) and abs(v) > 1.7976931348623157e308:
            problems.add(p, "expected a number within the float range (|x| < 1.8e308)")
            out.add(p)
    return out


def parse_scenario(
    data: Any,
    *,
    source: str = "<scenario>",
    default_name: str | None = None,
    positions: Mapping[KeyPath, tuple[int, int]] | None = None,
) -> Loaded:
    """Validate and resolve scenario data (the YAML's mapping).

    Args:
        data: the mapping.
        source: the file, for messages.
        default_name: the name when there is no ``name`` key.
        positions: (line, column) by key path, for messages (:func:`read_yaml`).

    Raises:
        ScenarioError: every problem found (file, key path, position, what was expected).
    """
    problems = Problems(source, positions)
    what = "a mapping of scenario keys (model, controllers, reference, ...)"
    if data is None:
        problems.add((), f"the file is empty; expected {what}")
    elif not isinstance(data, Mapping):
        problems.add((), f"expected {what}, got {show(data)}")
    problems.raise_if_any()
    skip = _non_finite(data, (), problems)
    try:
        scn = Scenario.model_validate(data)
    except ValidationError as e:
        add_validation_errors(e, problems, data=data, skip=frozenset(skip))
    problems.raise_if_any()
    if scn.name is None and default_name is not None:
        scn = scn.model_copy(update={"name": default_name})
    return resolved(scn, source, positions)


def load_scenario(path: str | os.PathLike[str]) -> Loaded:
    """Read, validate and resolve a scenario file or built-in name (``examples/step_pd``).

    Returns:
        The :class:`~fjr_mj.scenario.loaded.Loaded` scenario: its keys, its resolution and
        where it came from.

    Raises:
        ScenarioError: an unreadable or odd file, YAML syntax, schema or physics problems (all
            of them, each with the file, line and column, key path and what was expected).
    """
    node, source = locate_scenario(path)
    text = decode(_read(node, source), source)
    data, positions = read_yaml(text, source)
    return parse_scenario(
        data, source=source, default_name=Path(node.name).stem, positions=positions
    )


def with_duration(scenario: Loaded, duration_s: float) -> Loaded:
    """A copy with another duration (e.g. ``--duration`` for a quick look).

    Disturbances at or after the new end are dropped (they would never act).

    Raises:
        ScenarioError: a non-positive duration.
    """
    data = scenario.model_dump(by_alias=True, exclude_unset=True)
    data["duration_s"] = duration_s
    data["name"] = scenario.name
    if "disturbances" in data:
        data["disturbances"] = [
            d for d in data["disturbances"] if d.get("at_s", d.get("from_s", 0.0)) < duration_s
        ]
    return parse_scenario(data, source=scenario.source, positions=scenario.positions)

"""Content hashes of runs: what ``--resume`` compares to decide which runs to redo.

A run's hash covers every field of its :class:`~fjr_mj.scenario.RunSpec` except ``id`` and
``index`` (its name and position), taken generically from the dataclass fields through a
canonical JSON, plus the fjr_mj version. Editing a scenario therefore changes the hash of
exactly the runs whose plant, nominal model, controller, reference, initial state,
disturbances, timing or seed changed.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import math
from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ["canonical", "canonical_json", "content_hash", "run_hash", "scenario_hash"]

#: RunSpec fields left out of the hash: the run's name and position, not its content.
UNHASHED_FIELDS = frozenset({"id", "index"})


#: field names per dataclass type (dataclasses.fields is slow, and a spec has ~150 values)
_FIELDS: dict[type, tuple[str, ...]] = {}


def canonical(x: Any) -> Any:
    """A JSON-ready, order-independent image of ``x`` that tells apart what simulates apart.

    Dataclasses become their class name and fields; mappings are sorted by key; tuples and
    lists become lists; arrays keep dtype and shape; floats keep every bit (``repr``), and
    non-finite floats are spelled out. Objects of any other type fall back to ``repr``.
    """
    t = type(x)
    if t is float:  # the common cases first, in the order of the general rules below
        return x if math.isfinite(x) else {"__float__": repr(x)}
    if t is str or t is int or t is bool or x is None:
        return x
    names = _FIELDS.get(t)
    if names is None and dataclasses.is_dataclass(x) and not isinstance(x, type):
        names = _FIELDS[t] = tuple(f.name for f in dataclasses.fields(x))
    if names is not None:
        out: dict[str, Any] = {"__class__": t.__qualname__}
        for name in names:
            out[name] = canonical(getattr(x, name))
        return out
    if isinstance(x, enum.Enum):
        return {"__enum__": type(x).__qualname__, "value": canonical(x.value)}
    if isinstance(x, bool) or x is None or isinstance(x, str):
        return x
    if isinstance(x, int):
        return x
    if isinstance(x, float):
        return x if math.isfinite(x) else {"__float__": repr(x)}
    if isinstance(x, Mapping):
        items = [[canonical(k), canonical(v)] for k, v in x.items()]
        return {"__map__": sorted(items, key=lambda kv: json.dumps(kv[0], sort_keys=True))}
    if isinstance(x, (list, tuple)):
        return [canonical(v) for v in x]
    if isinstance(x, (set, frozenset)):
        return {"__set__": sorted((canonical(v) for v in x), key=json.dumps)}
    try:
        import numpy as np
    except ImportError:  # pragma: no cover - numpy is a dependency
        np = None  # type: ignore[assignment]
    if np is not None:
        if isinstance(x, np.ndarray):
            return {
                "__ndarray__": x.dtype.str,
                "shape": list(x.shape),
                "data": canonical(x.tolist()),
            }
        if isinstance(x, np.generic):
            return canonical(x.item())
    if isinstance(x, complex):
        return {"__complex__": [canonical(x.real), canonical(x.imag)]}
    return {"__repr__": f"{type(x).__qualname__}:{x!r}"}


def canonical_json(x: Any) -> str:
    """``canonical(x)`` as compact JSON with sorted keys (the text that is hashed)."""
    return json.dumps(canonical(x), sort_keys=True, separators=(",", ":"), allow_nan=False)


def content_hash(kind: str, value: Any) -> str:
    """16 hex digits of SHA-256 of ``{"fjr_mj": version, kind: value}`` (:func:`canonical_json`):
    what a value of this kind simulates, under this fjr_mj version."""
    from fjr_mj import __version__

    text = canonical_json({"fjr_mj": __version__, kind: value})
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def run_hash(spec: Any) -> str:
    """The content hash of one run (:func:`content_hash`), from its spec's fields."""
    fields = {
        f.name: getattr(spec, f.name)
        for f in dataclasses.fields(spec)
        if f.name not in UNHASHED_FIELDS
    }
    return content_hash("run", fields)


def scenario_hash(name: str, runs: Iterable[tuple[str, str]]) -> str:
    """The hash of a whole expansion: its name and every (run id, run hash), in order."""
    text = json.dumps([name, [list(r) for r in runs]], separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]

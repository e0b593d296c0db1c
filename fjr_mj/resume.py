"""What ``--resume`` keeps: a finished run is reused only when its files prove it.

A run of the folder's journal (``.fjr_mj/journal.jsonl``) is kept when its journal entry is
well formed, its hash equals the run's, and its ``<id>.npz`` verifies (:func:`npz_problem`):
the zip opens and every member's CRC matches, it holds every array of
:data:`fjr_mj.recording.NpzRun.ARRAYS` and ``meta`` with consistent shapes, and the meta's
``id``, ``run_hash`` and ``status`` are this run's. A run whose journal line is missing or
unreadable (a torn last line, a hand edit) but whose npz verifies gets its entry rebuilt
from the npz (:func:`rebuilder`: the metrics recomputed from the stored arrays, as the sweep
computed them from the same float64 values). Anything else is simulated again, with a
one-line notice saying why. ``summary.json`` is never read back: a sweep rewrites it from
these entries.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["npz_problem", "entry_problem", "rebuilder", "DONE_STATUSES"]

DONE_STATUSES = ("completed", "diverged")


def npz_problem(
    path: Path, run_id: str, run_hash: str, status: str | None = None
) -> tuple[dict[str, Any] | None, str | None]:
    """``(meta, None)`` when ``path`` holds run ``run_id`` with hash ``run_hash`` whole and
    readable (and, if given, with that ``status``); else ``(None, why)`` in a few words."""
    from fjr_mj.recording import NpzRun

    if not path.is_file():
        return None, "missing"
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            lacking = [a for a in (*NpzRun.ARRAYS, "meta") if f"{a}.npy" not in names]
            if lacking:
                return None, f"lacks the array(s) {', '.join(lacking)}"
            torn = zf.testzip()  # reads every member: its CRC-32 must match
            if torn is not None:
                return None, f"corrupt ({torn} does not match its checksum)"
            why = _shape_problem({a: _header(zf, f"{a}.npy") for a in NpzRun.ARRAYS})
            if why:
                return None, why
            with zf.open("meta.npy") as f:
                meta = json.loads(str(np.lib.format.read_array(f, allow_pickle=False)))
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError, RecursionError) as e:
        return None, f"unreadable (truncated or not an npz: {_brief(e)})"
    if not isinstance(meta, dict):
        return None, "its meta is not a JSON object"
    if meta.get("id") != run_id:
        return None, f"holds the results of run {str(meta.get('id'))[:80]!r}, not this one"
    if meta.get("run_hash") != run_hash:
        return None, (
            f"holds another run's results (its run_hash {str(meta.get('run_hash'))[:20]!r} "
            f"is not this run's {run_hash!r})"
        )
    if status is not None and meta.get("status") != status:
        return None, f"its meta says {meta.get('status')!r} where the journal says {status!r}"
    if meta.get("status") not in DONE_STATUSES:
        return None, f"its meta holds no finished run (status {meta.get('status')!r})"
    return meta, None


def _header(zf: zipfile.ZipFile, name: str) -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) from an npy member's header, without reading its data."""
    with zf.open(name) as f:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ValueError(f"{name}: npy format {version} is not one numpy.savez writes")
    return tuple(shape), np.dtype(dtype)


def _shape_problem(headers: Mapping[str, tuple[tuple[int, ...], np.dtype]]) -> str | None:
    """Why the arrays' shapes do not fit one run (``t`` (N,), the others (N, n)), or None."""
    n = headers["t"][0][:1]
    for name, (shape, dtype) in headers.items():
        want = 1 if name == "t" else 2
        if dtype.kind != "f" or len(shape) != want or shape[:1] != n:
            return f"its array {name} has shape {shape} and dtype {dtype}, not one run's"
    return None


def _brief(e: BaseException) -> str:
    text = str(e) or type(e).__name__
    return text if len(text) <= 120 else text[:117] + "..."


def entry_problem(entry: Mapping[str, Any]) -> str | None:
    """Why a journal entry cannot be reused as it is (None: it can): a finished status, a
    text or null reason, and metrics that are an object of finite numbers, booleans, text
    or nulls (what the sweep writes; JSON's NaN would not survive the rewrite)."""
    if entry.get("status") not in DONE_STATUSES:
        return f"status {entry.get('status')!r} is not a finished run's"
    if not (entry.get("reason") is None or isinstance(entry.get("reason"), str)):
        return "its reason is neither text nor null"
    metrics = entry.get("metrics")
    if metrics is None:
        return None
    if not isinstance(metrics, dict):
        return "its metrics are not an object"
    for k, v in metrics.items():
        if isinstance(v, float) and not math.isfinite(v):
            return f"its metric {k!r} is {v}"
        if not (v is None or isinstance(v, (bool, int, float, str))):
            return f"its metric {k!r} is not a number"
    return None


def rebuilder(specs: Sequence[Any]) -> Callable[[str, str, Path, dict[str, Any]], dict | None]:
    """A function ``(run id, hash, npz path, verified meta) -> journal entry`` for the runs
    of ``specs``: status and reason from the meta, metrics recomputed from the npz's arrays
    by the sweep's own code (None when it cannot: the run is then simulated again)."""
    by_id = {s.id: s for s in specs}

    def rebuild(rid: str, hash_: str, path: Path, meta: dict[str, Any]) -> dict | None:
        spec = by_id.get(rid)
        if spec is None:
            return None
        from fjr_mj.recording import load_run
        from fjr_mj.scenario import jsonable
        from fjr_mj.simulator import RunStatus
        from fjr_mj.sweep import outcome_of

        run = load_run(path)
        res = _Stored(run, RunStatus(meta["status"]), meta.get("reason"))
        try:
            outcome = outcome_of(spec, res)
        except Exception:
            return None
        if outcome.status != meta["status"]:
            return None
        entry = {
            "id": rid,
            "hash": hash_,
            "status": outcome.status,
            "reason": outcome.reason,
            "metrics": jsonable(outcome.metrics),
        }
        return entry if entry_problem(entry) is None else None

    return rebuild


class _Stored:
    """A result-like view of a verified npz for the metrics code: its arrays, the status
    and reason its meta records."""

    def __init__(self, run: Any, status: Any, reason: str | None) -> None:
        self._run, self.status, self.reason = run, status, reason

    def __getattr__(self, name: str) -> Any:
        return getattr(self._run, name)

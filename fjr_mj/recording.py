"""The rerun recording of a scenario run (``DIR/recording.rrd``), with a default blueprint.

:func:`write_recording` logs every run's metrics on the ``run`` time line and the time series
of a bounded selection of runs (:func:`select_series_runs`) under ``runs/<id>/``: angles,
voltages, deflection, error and the arm in 3-D, each run in its own colour
(:func:`run_color`), sent by columns into a recording stream of its own. :func:`load_run`
reads a run's npz back. The entities and the blueprint: docs/design.md, section 'The
recording'.
"""

from __future__ import annotations

import colorsys
import heapq
import json
import os
import tempfile
import uuid
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fjr_mj.numbers import is_finite
from fjr_mj.recording_blueprint import default_blueprint

__all__ = [
    "APPLICATION_ID",
    "MAX_SERIES_RUNS",
    "NpzRun",
    "load_run",
    "forward_kinematics",
    "run_color",
    "series_colors",
    "select_series_runs",
    "planned_series",
    "series_note",
    "log_run",
    "log_metrics",
    "log_metrics_table",
    "default_blueprint",
    "write_recording",
]

APPLICATION_ID = "fjr_mj"
ROBOT_RATE_HZ = 50.0

#: Default of ``write_recording(max_series_runs=...)``: how many runs keep their full time
#: series. Measured on 500 runs of 8 s at 1 kHz with 2 links: each run with series adds about
#: 2.5 MB and 45 ms to ``rerun rrd verify`` (which decodes every chunk); the metrics of all
#: 500 runs take 0.1 MB. With 30 such a recording stays near 75 MB and 1.3 s to decode, however
#: large the sweep, and 30 runs are about as many as one overview plot can tell apart.
MAX_SERIES_RUNS = 30

#: Reference and commanded-voltage series: greys, one per link (run colours are never grey).
_GREYS = ((150, 150, 150), (95, 95, 95), (205, 205, 205), (60, 60, 60), (235, 235, 235))
_REF_ALPHA = 110  # the reference arm in 3-D: see-through

# matplotlib's tab10 without its grey (kept for references and commands), then golden-angle
# hues: distinct for the first tens of runs.
_TAB10 = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (188, 189, 34),
    (23, 190, 207),
)

# Reasons a run's series are kept, in the round-robin order of select_series_runs.
_CATEGORIES = ("first", "diverged", "worst IAE", "largest overshoot")


# --------------------------------------------------------------------------------------------
# Runs read back from npz files
# --------------------------------------------------------------------------------------------


class NpzRun:
    """A run read on demand from an npz of :func:`fjr_mj.sweep.save_npz`.

    Each array attribute (``t``, ``q_link``, ``dq_link``, ``q_motor``, ``dq_motor``,
    ``voltage``, ``voltage_command``, ``q_ref``) is read from the file when accessed and not
    kept, so holding many of these costs only their paths; ``meta`` (the JSON) is read once.
    """

    #: the arrays of an npz besides ``meta`` (also ``fjr_mj.sweep.ARRAY_NAMES``, which writes them)
    ARRAYS = (
        "t",
        "q_link",
        "dq_link",
        "q_motor",
        "dq_motor",
        "voltage",
        "voltage_command",
        "q_ref",
    )

    def __init__(self, path: str | Path, status: str | None = None) -> None:
        self.path = Path(path)
        self._meta: dict[str, Any] | None = None
        self._status = status  # known to the caller (a sweep's summary): no read for it

    def __getattr__(self, name: str) -> np.ndarray:
        if name in NpzRun.ARRAYS:
            with np.load(self.path, allow_pickle=False) as z:
                return np.asarray(z[name], dtype=float)
        raise AttributeError(name)

    def read(self, *names: str) -> list[np.ndarray]:
        """Several arrays in one opening of the file (each attribute opens it anew)."""
        with np.load(self.path, allow_pickle=False) as z:
            return [np.asarray(z[name], dtype=float) for name in names]

    @property
    def meta(self) -> dict[str, Any]:
        """The npz's ``meta`` (params, reference, status, ...)."""
        if self._meta is None:
            with np.load(self.path, allow_pickle=False) as z:
                self._meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
        return self._meta

    @property
    def id(self) -> str:
        return str(self.meta.get("id", self.path.stem))

    @property
    def status(self) -> str:
        if self._status is not None:
            return self._status
        return str(self.meta.get("status", "completed"))

    @property
    def reason(self) -> str | None:
        return self.meta.get("reason")

    def __repr__(self) -> str:
        return f"NpzRun({str(self.path)!r})"


def load_run(npz_path: str | Path, status: str | None = None) -> NpzRun:
    """The run of an npz written by :func:`fjr_mj.sweep.save_npz`, its arrays read on demand
    (``status``: the run's status when the caller knows it, else read from the file's meta).

    Raises:
        FileNotFoundError: no such file.
    """
    path = Path(npz_path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such npz")
    return NpzRun(path, status)


# --------------------------------------------------------------------------------------------
# Geometry, colours, selection
# --------------------------------------------------------------------------------------------


def forward_kinematics(q_link: np.ndarray, lengths: Sequence[float]) -> np.ndarray:
    """Joint positions of the planar chain, m, shape (N, n + 1, 3): base, joints 2..n, tip.

    Angles are relative (absolute φ_j = q_1 + ... + q_j) from hanging down, hinge axes along
    +y: joint j+1 sits at p_j + l_j (-sin φ_j, 0, -cos φ_j) (as MuJoCo places the bodies).
    """
    q = np.atleast_2d(np.asarray(q_link, dtype=float))
    phi = np.cumsum(q, axis=1)
    ell = np.asarray(lengths, dtype=float)
    steps = np.stack([-ell * np.sin(phi), np.zeros_like(phi), -ell * np.cos(phi)], axis=-1)
    out = np.zeros((q.shape[0], q.shape[1] + 1, 3))
    out[:, 1:] = np.cumsum(steps, axis=1)
    return out


def run_color(index: int) -> tuple[int, int, int]:
    """The colour of the ``index``-th run with series (tab10 less grey, then golden-angle hues)."""
    if index < len(_TAB10):
        return _TAB10[index]
    h = (index * 0.618033988749895) % 1.0
    r, g, b = colorsys.hsv_to_rgb(h, 0.7, 0.85)
    return (round(255 * r), round(255 * g), round(255 * b))


def _shade(color: Sequence[int], link: int) -> tuple[int, int, int]:
    """Link ``link`` (0-based) of a run: the colour itself for link 1, then in turn darker
    (towards black) and lighter (towards white) by 45 %, 70 %, ...: neighbouring links differ
    in lightness both ways, not by ever smaller steps."""
    c = [float(x) for x in color[:3]]
    if link == 0:
        return (round(c[0]), round(c[1]), round(c[2]))
    f = min(0.45 + 0.25 * ((link - 1) // 2), 0.85)
    if link % 2 == 1:
        out = [x * (1.0 - f) for x in c]
    else:
        out = [x + (255.0 - x) * f for x in c]
    return (round(out[0]), round(out[1]), round(out[2]))


def _complement(color: Sequence[int]) -> tuple[int, int, int]:
    """The colour half-way round the hue circle (same saturation and value): the motor side."""
    h, s, v = colorsys.rgb_to_hsv(*(x / 255.0 for x in color[:3]))
    r, g, b = colorsys.hsv_to_rgb((h + 0.5) % 1.0, s, v)
    return (round(255 * r), round(255 * g), round(255 * b))


def series_colors(color: Sequence[int], n: int) -> dict[str, list[tuple[int, int, int]]]:
    """The colours of one run's series, per link (``n`` links), told apart within each view:

    - ``link``: q_k, its error, deflection, applied voltage and 3-D links: the run colour,
      shaded per link (:func:`_shade`);
    - ``motor``: θ_k and the 3-D motor ticks: the complementary hue, shaded the same way;
    - ``ref`` and ``command``: q_ref,k and the commanded voltage: greys, one per link.
    """
    motor = _complement(color)
    greys = [_GREYS[k % len(_GREYS)] for k in range(n)]
    return {
        "link": [_shade(color, k) for k in range(n)],
        "motor": [_shade(motor, k) for k in range(n)],
        "ref": greys,
        "command": greys,
    }


def _finite(x: Any) -> float | None:
    return float(x) if is_finite(x) else None


class _Selector:
    """Streaming :func:`select_series_runs`: per reason, the best ``limit`` candidates, and the
    payloads of the runs still among them (at most ``len(_CATEGORIES) * limit``)."""

    def __init__(self, limit: int | None) -> None:
        self.limit = limit
        self.count = 0
        self.heaps: dict[str, list[tuple[Any, ...]]] = {c: [] for c in _CATEGORIES}
        self.refs: dict[str, int] = {}
        self.held: dict[str, Any] = {}

    def offer(self, rid: str, metrics: Mapping[str, Any] | None, diverged: bool, payload: Any):
        i = self.count
        self.count += 1
        m = metrics or {}
        keys = {
            "first": 0.0,
            "diverged": 0.0 if diverged else None,
            "worst IAE": _finite(m.get("iae_rad_s")),
            "largest overshoot": _finite(m.get("overshoot_pct")),
        }
        for cat, key in keys.items():
            if key is None:
                continue
            item = (key, -i, rid)  # larger is better; ties: the earlier run
            heap = self.heaps[cat]
            if self.limit is None or len(heap) < self.limit:
                heapq.heappush(heap, item)
            elif self.limit > 0 and item > heap[0]:
                self._drop(heapq.heapreplace(heap, item)[2])
            else:
                continue
            self.refs[rid] = self.refs.get(rid, 0) + 1
            self.held[rid] = payload

    def _drop(self, rid: str) -> None:
        self.refs[rid] -= 1
        if self.refs[rid] == 0:
            del self.refs[rid], self.held[rid]

    def chosen(self) -> list[tuple[str, str]]:
        """``(id, reason)`` in run order: round robin over the reasons, best first in each."""
        ranked = {c: [it[2] for it in sorted(h, reverse=True)] for c, h in self.heaps.items()}
        order = {it[2]: -it[1] for h in self.heaps.values() for it in h}
        if self.limit is None or self.count <= self.limit:  # every run fits
            return [(rid, "every run") for rid in sorted(order, key=order.__getitem__)]
        limit = min(self.limit, len(order))
        picked: dict[str, str] = {}
        pos = dict.fromkeys(_CATEGORIES, 0)
        while len(picked) < limit:
            progressed = False
            for cat in _CATEGORIES:
                lst = ranked[cat]
                while pos[cat] < len(lst) and lst[pos[cat]] in picked:
                    pos[cat] += 1
                if pos[cat] < len(lst) and len(picked) < limit:
                    rank = pos[cat] + 1
                    picked[lst[pos[cat]]] = cat if cat == "first" else f"{cat} #{rank}"
                    pos[cat] += 1
                    progressed = True
            if not progressed:
                break
        return sorted(picked.items(), key=lambda kv: order[kv[0]])


def select_series_runs(
    runs: Iterable[tuple[str, Mapping[str, Any] | None, bool]], max_series_runs: int | None
) -> list[tuple[str, str]]:
    """The runs whose full time series a recording keeps, and why.

    Every run when there are at most ``max_series_runs``. Otherwise a round robin, one run at
    a time, over: the first runs (sweep order: the nominal point and first samples), diverged
    runs (earliest first), the worst IAE and the largest overshoot (ties: the earlier run),
    skipping runs already taken, until ``max_series_runs``. Deterministic; one pass.

    Args:
        runs: ``(id, metrics or None, diverged)`` in sweep order (ids unique).
        max_series_runs: the bound (None: every run; 0: none).

    Returns:
        ``(id, reason)`` in sweep order; reason ``every run``, or ``first``, ``diverged #k``,
        ``worst IAE #k``, ``largest overshoot #k``.
    """
    sel = _Selector(max_series_runs)
    for rid, metrics, diverged in runs:
        sel.offer(rid, metrics, diverged, None)
    return sel.chosen()


def planned_series(
    metrics: Mapping[str, Mapping[str, Any] | None], max_series_runs: int | None
) -> list[tuple[str, str]]:
    """The runs whose series :func:`write_recording` keeps when given ``metrics`` (run id ->
    metrics of summary.json, in sweep order; None for a failed run), and why: what the end
    message of ``fjr-mj run`` names."""
    return select_series_runs(
        ((rid, m, m.get("bounded") is False) for rid, m in metrics.items() if m), max_series_runs
    )


def series_note(chosen: Sequence[tuple[str, str]], total: int, shown: int = 8) -> str:
    """``series of all 12 runs`` or ``series of 30 of 500 runs: a, b, ... (22 more)``."""
    if len(chosen) >= total:
        return f"series of all {total} runs" if total != 1 else "series of the run"
    ids = [rid for rid, _ in chosen]
    more = f", ... ({len(ids) - shown} more)" if len(ids) > shown else ""
    listed = f": {', '.join(ids[:shown])}{more}" if ids else ""
    return f"series of {len(ids)} of {total} runs{listed}"


# --------------------------------------------------------------------------------------------
# Logging
# --------------------------------------------------------------------------------------------


def _lengths(result: Any, n: int) -> list[float]:
    try:
        return [float(link["length"]) for link in result.meta["params"]["link"]][:n]
    except (KeyError, TypeError, AttributeError):
        return [0.5] * n


def _status(result: Any) -> str:
    s = getattr(result, "status", None)
    if s is None:
        s = (getattr(result, "meta", None) or {}).get("status", "completed")
    return str(getattr(s, "value", s))


def _n_links(result: Any) -> int:
    try:
        return len(result.meta["params"]["link"])
    except (KeyError, TypeError, AttributeError):
        return int(np.asarray(result.q_link).reshape(np.asarray(result.t).size, -1).shape[1])


def log_run(
    rec: Any,
    run_id: str,
    result: Any,
    *,
    lengths: Sequence[float] | None = None,
    color: Sequence[int] | None = None,
) -> None:
    """Send one run's time series and 3-D drawing to the recording ``rec`` by columns.

    Args:
        rec: an ``rr.RecordingStream``.
        run_id: the run's id (entity paths ``runs/<run_id>/...``).
        result: a SimResult (or anything with its arrays and ``meta["params"]``).
        lengths: link lengths, m (default: from ``result.meta``).
        color: the run's colour (default: :func:`run_color` (0)).
    """
    import rerun as rr

    t = np.asarray(result.t, dtype=float)
    if t.size == 0:
        return
    q = np.asarray(result.q_link, dtype=float).reshape(t.size, -1)
    n = q.shape[1]
    theta = np.asarray(result.q_motor, dtype=float).reshape(t.size, n)
    ref = np.asarray(result.q_ref, dtype=float).reshape(t.size, n)
    volt = np.asarray(result.voltage, dtype=float).reshape(t.size, n)
    vcmd = np.asarray(result.voltage_command, dtype=float).reshape(t.size, n)
    col = tuple(color) if color is not None else run_color(0)
    base = f"runs/{run_id}"
    time = [rr.TimeColumn("time", duration=t)]
    deg = np.degrees
    pal = series_colors(col, n)
    series: list[tuple[str, np.ndarray, str, Sequence[int]]] = []
    for i in range(n):
        k = i + 1
        c = pal["link"][i]
        series += [
            (f"angle_deg/q{k}", deg(q[:, i]), f"{run_id} q{k}", c),
            (f"angle_deg/theta{k}", deg(theta[:, i]), f"{run_id} θ{k}", pal["motor"][i]),
            (f"angle_deg/ref{k}", deg(ref[:, i]), f"{run_id} ref{k}", pal["ref"][i]),
            (f"voltage_V/applied{k}", volt[:, i], f"{run_id} V{k} applied", c),
            (f"voltage_V/command{k}", vcmd[:, i], f"{run_id} V{k} command", pal["command"][i]),
            (f"deflection_deg/joint{k}", deg(theta[:, i] - q[:, i]), f"{run_id} θ{k}-q{k}", c),
            (f"error_deg/link{k}", deg(ref[:, i] - q[:, i]), f"{run_id} e{k}", c),
        ]
    for path, values, name, c in series:
        rec.log(f"{base}/{path}", rr.SeriesLines(names=name, colors=[c]), static=True)
        rec.send_columns(
            f"{base}/{path}",
            indexes=time,
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)),
        )

    # The robot at about ROBOT_RATE_HZ.
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    stride = max(1, int(round(1.0 / (ROBOT_RATE_HZ * dt))))
    sel = np.arange(0, t.size, stride)
    ts = t[sel]
    ell = list(lengths) if lengths is not None else _lengths(result, n)
    reach = float(np.sum(ell))
    pts = forward_kinematics(q[sel], ell)  # (M, n+1, 3)
    ref_pts = forward_kinematics(ref[sel], ell)
    m = sel.size
    rtime = [rr.TimeColumn("time", duration=ts)]

    rec.log(f"{base}/robot", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    a = 0.25 * reach
    rec.log(
        f"{base}/robot/axes",
        rr.Arrows3D(
            vectors=[(a, 0, 0), (0, a, 0), (0, 0, a)],
            colors=[(220, 60, 60), (60, 180, 60), (60, 90, 220)],
            labels=["x", "y", "z"],
        ),
        static=True,
    )
    ang = np.linspace(0.0, 2 * np.pi, 73)
    circle = np.stack([reach * np.sin(ang), np.zeros_like(ang), reach * np.cos(ang)], axis=1)
    rec.log(
        f"{base}/robot/reach",
        rr.LineStrips3D([circle], colors=[(150, 150, 150, 70)], radii=[0.003]),
        static=True,
    )

    # strips as one (samples, points, 3) array: rerun's numpy path, not a Python loop per strip
    def send(path: str, style: Any, columns: Any) -> None:
        # static style once, then the per-sample geometry in one send_columns call
        rec.log(f"{base}/robot/{path}", style, static=True)
        rec.send_columns(f"{base}/robot/{path}", indexes=rtime, columns=columns)

    send(
        "links",
        rr.LineStrips3D.from_fields(colors=[col], radii=[0.012]),
        rr.LineStrips3D.columns(strips=pts).partition([1] * m),
    )
    send(
        "reference",
        rr.LineStrips3D.from_fields(colors=[(*_GREYS[0], _REF_ALPHA)], radii=[0.006]),
        rr.LineStrips3D.columns(strips=ref_pts).partition([1] * m),
    )
    send(
        "joints",
        rr.Points3D.from_fields(colors=[(40, 40, 40)], radii=[0.025]),
        rr.Points3D.columns(positions=pts[:, :n].reshape(-1, 3)).partition([n] * m),
    )
    # Motor ticks: from joint i along the motor's absolute angle φ_{i-1} + θ_i.
    th = theta[sel]
    phi_prev = np.concatenate([np.zeros((m, 1)), np.cumsum(q[sel], axis=1)[:, :-1]], axis=1)
    mot = phi_prev + th
    tick = 0.35 * np.asarray(ell)
    ends = pts[:, :n] + np.stack(
        [-tick * np.sin(mot), np.zeros_like(mot), -tick * np.cos(mot)], axis=-1
    )
    ticks = np.stack([pts[:, :n], ends], axis=2).reshape(m * n, 2, 3)
    send(
        "motors",
        rr.LineStrips3D.from_fields(colors=[pal["motor"][0]], radii=[0.008]),
        rr.LineStrips3D.columns(strips=ticks).partition([n] * m),
    )


def _metric_keys(rows: Sequence[Mapping[str, Any] | None]) -> list[str]:
    from fjr_mj.metrics import METRIC_KEYS

    keys = list(METRIC_KEYS)
    extra = sorted(
        {k for m in rows if m for k, v in m.items() if k not in keys and _finite(v) is not None}
    )
    return keys + extra


def log_metrics(
    rec: Any,
    ids: Sequence[str],
    metrics: Sequence[Mapping[str, Any] | None],
    labels: Sequence[str] | None = None,
    levels: Sequence[str] | None = None,
    status: Sequence[str] | None = None,
) -> None:
    """Send every run's metrics on the ``run`` time line (sequence = position in ``ids``).

    ``metrics/<key>`` gets one scalar per run where the value is a finite number (None, a
    failed run's missing metrics, gives no row); ``metrics/bounded`` 1 or 0; ``metrics/run``
    a text log of ``labels`` (default: the ids) at ``levels`` (default ``INFO``);
    ``metrics/table`` the table of :func:`log_metrics_table` (``status``: per run).
    """
    import rerun as rr

    idx = np.arange(len(ids))
    for key in _metric_keys(metrics):
        vals = [_finite((m or {}).get(key)) for m in metrics]
        have = np.array([v is not None for v in vals], dtype=bool)
        if not have.any():
            continue
        rec.log(f"metrics/{key}", rr.SeriesPoints(names=key, marker_sizes=[3.0]), static=True)
        rec.send_columns(
            f"metrics/{key}",
            indexes=[rr.TimeColumn("run", sequence=idx[have])],
            columns=rr.Scalars.columns(scalars=[v for v in vals if v is not None]),
        )
    bounded = [(i, m["bounded"]) for i, m in enumerate(metrics) if m and "bounded" in m]
    if bounded:
        rec.log(
            "metrics/bounded", rr.SeriesPoints(names="bounded", marker_sizes=[3.0]), static=True
        )
        rec.send_columns(
            "metrics/bounded",
            indexes=[rr.TimeColumn("run", sequence=[i for i, _ in bounded])],
            columns=rr.Scalars.columns(scalars=[1.0 if b else 0.0 for _, b in bounded]),
        )
    if len(ids):
        rec.send_columns(
            "metrics/run",
            indexes=[rr.TimeColumn("run", sequence=idx)],
            columns=rr.TextLog.columns(
                text=list(labels if labels is not None else ids),
                level=list(levels if levels is not None else ["INFO"] * len(ids)),
            ),
        )
        log_metrics_table(rec, ids, metrics, status)


#: Significant digits of the metrics table (the exact values: ``metrics/<key>``, summary.json).
TABLE_DIGITS = 4
#: The yes/no metrics the table shows as booleans (after the numbers).
TABLE_FLAGS = ("bounded", "settled")


def _rounded(v: Any) -> float | None:
    """``v`` to :data:`TABLE_DIGITS` significant digits (None where not a finite number)."""
    x = _finite(v)
    return None if x is None else float(f"{x:.{TABLE_DIGITS}g}")


def log_metrics_table(
    rec: Any,
    ids: Sequence[str],
    metrics: Sequence[Mapping[str, Any] | None],
    status: Sequence[str] | None = None,
) -> None:
    """``metrics/table``: one row per run on the ``run`` time line, the run's ``id`` and
    ``status`` and one column per metric, rounded to :data:`TABLE_DIGITS` significant digits
    (empty where undefined: a failed run, a step metric without a step)."""
    import pyarrow as pa
    import rerun as rr

    if not len(ids):
        return
    cols: dict[str, Any] = {"id": [str(r) for r in ids]}
    cols["status"] = list(status) if status is not None else ["completed"] * len(ids)
    for key in _metric_keys(metrics):
        if key == "bounded":
            continue
        vals = [_rounded((m or {}).get(key)) for m in metrics]
        if any(v is not None for v in vals):
            cols[key] = pa.array(vals, type=pa.float64())
    for key in TABLE_FLAGS:  # yes/no metrics, as booleans
        flags = [(m or {}).get(key) for m in metrics]
        flags = [f if isinstance(f, bool) else None for f in flags]
        if any(f is not None for f in flags):
            cols[key] = pa.array(flags, type=pa.bool_())
    rec.send_columns(
        "metrics/table",
        indexes=[rr.TimeColumn("run", sequence=np.arange(len(ids)))],
        columns=rr.AnyValues.columns(**cols),
    )


# --------------------------------------------------------------------------------------------
# Blueprint and file
# --------------------------------------------------------------------------------------------


def _pairs(runs: Iterable[Any]) -> Iterable[tuple[str, Any]]:
    for item in runs:
        if isinstance(item, tuple) and len(item) == 2:
            yield str(item[0]), item[1]
        else:  # a run object that knows its id (NpzRun)
            yield str(item.id), item


def write_recording(
    path: str | Path,
    runs: Iterable[tuple[str, Any]],
    *,
    scenario: str = "scenario",
    recording_id: str | None = None,
    metrics: Mapping[str, Mapping[str, Any] | None] | None = None,
    max_series_runs: int | None = MAX_SERIES_RUNS,
) -> Path:
    """Write one ``.rrd``: every run's metrics, the series of a bounded selection, a blueprint.

    ``runs`` is iterated once. With ``metrics``, the selection is made from them first and each
    selected run is logged as it comes, so no run is held; without, every run's metrics are
    computed from its arrays and only the runs still candidates are held (at most
    4 · ``max_series_runs``) and logged at the end. Either way ``runs`` may yield
    :class:`NpzRun` objects, read on demand.

    Args:
        path: output file.
        runs: ``(run_id, result)`` pairs in sweep order (result: a SimResult, an
            :class:`NpzRun`, or None for a failed run: metrics only), or :class:`NpzRun`.
        scenario: the scenario name (the recording's name in the viewer).
        recording_id: default: a fresh UUID (every recording its own source in the viewer).
        metrics: run id -> metrics of summary.json, in sweep order (None for a failed run). A
            run without an entry gets :func:`fjr_mj.metrics.compute_metrics` of its arrays (no
            step target: no overshoot).
        max_series_runs: how many runs keep their full time series (see
            :func:`select_series_runs`; None: every run, 0: none).

    Returns:
        The path written.

    The file opens in its own layout, in the web viewer and the native one: the blueprint is
    the file's first store, sent as active and default. It can only be made once the runs with
    series are known, so the data go to a scratch file next to ``path`` first and are copied
    after the blueprint (about 1.5x the time of writing them once).
    """
    import rerun as rr
    import rerun.chunk

    path = Path(path)
    rid = recording_id or str(uuid.uuid4())
    fd, name = tempfile.mkstemp(prefix=".rec", suffix=".rrd", dir=path.parent)
    os.close(fd)
    scratch = Path(name)
    try:
        data = rr.RecordingStream(APPLICATION_ID, recording_id=rid, send_properties=False)
        data.save(scratch)
        log = _Logging(data, metrics, max_series_runs)
        for run_id, res in _pairs(runs):
            log.add(run_id, res)
        bp = log.finish(scenario)
        data.flush()
        data.disconnect()
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=rid, send_properties=False)
        rec.save(path)
        rec.send_blueprint(bp, make_active=True, make_default=True)  # first: no click needed
        rec.send_recording_name(scenario)
        rr.send_chunks(rerun.chunk.RrdReader(scratch).store(), recording=rec)
        rec.flush()
        rec.disconnect()
    finally:
        scratch.unlink(missing_ok=True)
    return path


class _Logging:
    """One pass over the runs of :func:`write_recording`: series of the selected runs, bands
    of the Monte Carlo groups, then (:meth:`finish`) metrics, the about text and the blueprint."""

    def __init__(
        self,
        rec: Any,
        metrics: Mapping[str, Mapping[str, Any] | None] | None,
        max_series_runs: int | None,
    ) -> None:
        self.rec, self.metrics, self.limit = rec, metrics, max_series_runs
        self.planned: dict[str, str] | None = None
        if metrics is not None:
            self.planned = dict(planned_series(metrics, max_series_runs))
        self.colour = {rid: k for k, rid in enumerate(self.planned or {})}
        self.sel = _Selector(max_series_runs)
        self.logged: list[tuple[str, int, float]] = []  # (id, links, reach)
        self.ids: list[str] = []
        self.rows: list[Mapping[str, Any] | None] = []
        self.status: list[str] = []
        self.groups: dict[tuple[str, str], Any] = {}  # (controller, reference) -> BandBuilder

    def series(self, rid: str, res: Any, k: int) -> None:
        n = _n_links(res)
        log_run(self.rec, rid, res, color=run_color(k))
        self.logged.append((rid, n, float(np.sum(_lengths(res, n)))))

    def add(self, rid: str, res: Any) -> None:
        m = self.metrics.get(rid) if self.metrics is not None else None
        if res is None:
            st = "failed"
        else:
            if m is None:
                m = _computed_metrics(res)
            st = _status(res)
            if st == "completed" and m is not None and m.get("bounded") is False:
                st = "diverged"
            if self.planned is None:
                self.sel.offer(rid, m, st != "completed", res)
            elif rid in self.planned:
                self.series(rid, res, self.colour[rid])
            self._band(rid, res, st)
        self.ids.append(rid)
        self.rows.append(m)
        self.status.append(st)

    def _band(self, rid: str, res: Any, st: str) -> None:
        """A Monte Carlo sample (its meta has ``mc_sample``) joins its group's band."""
        from fjr_mj.bands import BandBuilder

        meta = getattr(res, "meta", None)
        if not isinstance(meta, Mapping) or meta.get("mc_sample") is None:
            return
        ctrl = meta.get("controller") or {}
        label = str(ctrl.get("label", ctrl.get("type", "controller")))
        key = (label, json.dumps(meta.get("reference"), sort_keys=True, default=str))
        self.groups.setdefault(key, BandBuilder()).add(rid, res, st == "completed")

    def _log_bands(self) -> list[tuple[str, str]]:
        from fjr_mj.bands import log_bands

        out: list[tuple[str, str]] = []
        labels = [label for label, _ in self.groups]
        for i, ((label, _), builder) in enumerate(self.groups.items()):
            bands = builder.bands()
            if bands is None:
                continue
            slug = "".join(ch if ch.isalnum() or ch in "_-" else "_" for ch in label) or "group"
            if labels.count(label) > 1:
                slug, label = f"{slug}_{i + 1}", f"{label} #{i + 1}"
            base = f"samples/{slug}"
            log_bands(self.rec, base, bands)
            out.append((base, f"all {bands.completed} samples: {label}"))
        return out

    def finish(self, scenario: str) -> Any:
        """Log what needs every run, and return the blueprint."""
        import rerun as rr

        if self.planned is None:
            chosen = self.sel.chosen()
            for k, (rid, _) in enumerate(chosen):
                self.series(rid, self.sel.held[rid], k)
        else:
            done = {rid for rid, _, _ in self.logged}
            chosen = [(rid, why) for rid, why in self.planned.items() if rid in done]
        why = dict(chosen)
        labels = [
            rid
            + ("" if st == "completed" else f" ({st})")
            + (f": series, {why[rid]}" if rid in why else "")
            for rid, st in zip(self.ids, self.status, strict=True)
        ]
        levels = [{"completed": "INFO", "diverged": "WARN"}.get(st, "ERROR") for st in self.status]
        log_metrics(self.rec, self.ids, self.rows, labels, levels, self.status)
        bands = self._log_bands()
        text = _about(scenario, self.ids, self.status, chosen, self.limit, bands)
        self.rec.log("about", rr.TextDocument(text, media_type="text/markdown"), static=True)
        return default_blueprint(
            [r for r, _, _ in self.logged],
            [n for _, n, _ in self.logged],
            reach=[x for _, _, x in self.logged],
            bands=bands,
        )


def _computed_metrics(res: Any) -> dict[str, Any] | None:
    from fjr_mj.metrics import compute_metrics

    try:
        return compute_metrics(
            res.t, res.q_link, res.q_motor, res.voltage, res.q_ref,
            bounded=_status(res) == "completed",
        )  # fmt: skip
    except Exception:  # arrays of a foreign shape: the run still gets its series
        return None


def _about(
    scenario: str,
    ids: Sequence[str],
    status: Sequence[str],
    chosen: Sequence[tuple[str, str]],
    limit: int | None,
    bands: Sequence[tuple[str, str]] = (),
) -> str:
    counts = {s: status.count(s) for s in dict.fromkeys(status)}
    lines = [
        f"# {scenario}",
        "",
        f"{len(ids)} runs ({', '.join(f'{v} {k}' for k, v in counts.items()) or 'none'}).",
        "Metrics of every run: the **metrics** tab (one row per run, time line `run`).",
        "",
        f"Full time series for {len(chosen)} runs (`max_series_runs` = {limit}): every run "
        "when there are no more than that, else the first runs, diverged runs, the worst IAE "
        "and the largest overshoot in turn. The npz files of `fjr-mj run` hold every run's "
        "series.",
        "",
    ]
    lines += [f"- `{rid}`: {reason}" for rid, reason in chosen]
    if bands:
        lines += [
            "",
            "Monte Carlo: the **all samples** tabs show, over the completed samples, "
            "the median, 5-95 % and min-max of link angle, tracking error and voltage:",
        ]
        lines += [f"- {name}" for _, name in bands]
    return "\n".join(lines)

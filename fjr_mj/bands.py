"""Bands of many runs over one time grid: the all-samples view of a Monte Carlo.

:class:`BandBuilder` takes the runs of one group (one controller, one reference) one at a time,
keeps each completed run's link angle, tracking error and voltage on a thinned common time grid
(at most :data:`BAND_POINTS` instants), and :meth:`BandBuilder.bands` returns, per quantity and
link, the pointwise minimum, 5th percentile, median, 95th percentile and maximum over the runs
(``numpy.percentile``, linear interpolation between order statistics). Used by the recording
(:mod:`fjr_mj.recording`) and the Monte Carlo report figure (:mod:`fjr_mj.report_mc`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "BAND_POINTS",
    "PERCENTILES",
    "QUANTITIES",
    "BandBuilder",
    "Bands",
    "log_bands",
    "band_tab",
]

#: Time points of a band: a figure or a plot is about a thousand pixels wide.
BAND_POINTS = 1000
#: The statistics of a band, in order: name -> percentile (0: minimum, 100: maximum).
PERCENTILES = {"min": 0.0, "p5": 5.0, "median": 50.0, "p95": 95.0, "max": 100.0}
#: The quantities banded: name -> unit. ``angle_deg`` is q (deg), ``error_deg`` q_ref − q (deg),
#: ``voltage_V`` the applied voltage (V).
QUANTITIES = {"angle_deg": "deg", "error_deg": "deg", "voltage_V": "V"}


@dataclass
class Bands:
    """The bands of one group.

    Attributes:
        t: the common time grid, s, shape (M,).
        stats: ``stats[quantity][name]``: shape (M, n), for each of :data:`QUANTITIES` and
            :data:`PERCENTILES`.
        reference_deg: the first run's q_ref on the grid, deg, shape (M, n).
        completed: how many runs make the band.
        left_out: ids of the runs not in it (diverged, failed, another number of links).
    """

    t: np.ndarray
    stats: dict[str, dict[str, np.ndarray]]
    reference_deg: np.ndarray
    completed: int
    left_out: list[str] = field(default_factory=list)


class BandBuilder:
    """Collects the runs of one group; memory: runs x :data:`BAND_POINTS` x links x 3 floats."""

    def __init__(self, points: int = BAND_POINTS) -> None:
        self.points = int(points)
        self.t: np.ndarray | None = None
        self._full_t: np.ndarray | None = None
        self._pick: np.ndarray | None = None
        self.n: int | None = None
        self.rows: dict[str, list[np.ndarray]] = {q: [] for q in QUANTITIES}
        self.reference_deg: np.ndarray | None = None
        self.left_out: list[str] = []

    def add(self, run_id: str, result: object, completed: bool) -> None:
        """Add one run (a SimResult or anything with ``t``, ``q_link``, ``q_ref``, ``voltage``).

        Runs that did not complete, and runs with another number of links than the first, are
        only counted in ``left_out``. A run on another time grid is interpolated onto the
        first one's (linear; outside its span, its end values).
        """
        if not completed:
            self.left_out.append(run_id)
            return
        names = ("t", "q_link", "q_ref", "voltage")
        read = getattr(result, "read", None)  # an npz run: one opening for the four arrays
        got = read(*names) if callable(read) else [getattr(result, k) for k in names]
        t, q, ref, volt = (np.asarray(a, dtype=float) for a in got)
        if t.size == 0:
            self.left_out.append(run_id)
            return
        q = q.reshape(t.size, -1)
        n = q.shape[1]
        if self.n is not None and n != self.n:
            self.left_out.append(run_id)
            return
        ref, volt = ref.reshape(t.size, n), volt.reshape(t.size, n)
        if self.t is None:
            self.n = n
            self._full_t = t
            pick = np.unique(np.linspace(0, t.size - 1, min(t.size, self.points)).round())
            self._pick = pick.astype(np.intp)
            self.t = t[self._pick]
            self.reference_deg = np.degrees(ref[self._pick])
        values = {"angle_deg": np.degrees(q), "error_deg": np.degrees(ref - q), "voltage_V": volt}
        same = self._full_t is not None and np.array_equal(t, self._full_t)
        for name, v in values.items():
            if same:
                self.rows[name].append(v[self._pick])
            else:
                cols = [np.interp(self.t, t, v[:, k]) for k in range(n)]
                self.rows[name].append(np.stack(cols, axis=1))

    @property
    def completed(self) -> int:
        return len(self.rows["angle_deg"])

    def bands(self) -> Bands | None:
        """The pointwise statistics of the runs added (None when no run completed)."""
        if self.t is None or self.completed == 0 or self.reference_deg is None:
            return None
        pcts = list(PERCENTILES.values())
        stats: dict[str, dict[str, np.ndarray]] = {}
        for name, rows in self.rows.items():
            arr = np.stack(rows)  # (runs, M, n)
            vals = np.percentile(arr, pcts, axis=0)  # (5, M, n)
            stats[name] = dict(zip(PERCENTILES, vals, strict=True))
        return Bands(self.t, stats, self.reference_deg, self.completed, list(self.left_out))


#: Line width (points) and lightening towards white of each statistic's line: the median bold,
#: the 5–95 % pair thinner and lighter, the extremes faint.
_STAT_STYLE = {"min": (0.6, 0.7), "p5": (1.0, 0.4), "median": (2.0, 0.0), "p95": (1.0, 0.4),
               "max": (0.6, 0.7)}  # fmt: skip
_LINK_COLORS = ((31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (140, 86, 75))
_STAT_LABEL = {"min": "min", "p5": "5 %", "median": "median", "p95": "95 %", "max": "max"}


def _lighter(color: tuple[int, int, int], f: float) -> tuple[int, int, int]:
    r, g, b = (round(c + (255 - c) * f) for c in color)
    return (r, g, b)


def log_bands(rec: object, base: str, bands: Bands) -> None:
    """Send one group's bands to the recording ``rec`` under ``base`` (``samples/<group>``):
    ``<base>/<quantity>/link<k>/<stat>`` (k from 1) for each of :data:`QUANTITIES` and
    :data:`PERCENTILES`, and ``<base>/angle_deg/ref<k>`` (the first run's reference), on the
    ``time`` time line."""
    import rerun as rr

    time = [rr.TimeColumn("time", duration=bands.t)]
    n = bands.reference_deg.shape[1]

    def send(path: str, name: str, color: tuple[int, int, int], width: float, y: np.ndarray):
        rec.log(path, rr.SeriesLines(names=name, colors=[color], widths=[width]), static=True)  # type: ignore[attr-defined]
        rec.send_columns(path, indexes=time, columns=rr.Scalars.columns(scalars=y))  # type: ignore[attr-defined]

    for k in range(n):
        base_color = _LINK_COLORS[k % len(_LINK_COLORS)]
        for quantity, unit in QUANTITIES.items():
            for stat, (width, light) in _STAT_STYLE.items():
                what = {"angle_deg": "q", "error_deg": "e", "voltage_V": "V"}[quantity]
                send(f"{base}/{quantity}/link{k + 1}/{stat}",
                     f"{what}{k + 1} {_STAT_LABEL[stat]} ({unit})",
                     _lighter(base_color, light), width,
                     np.asarray(bands.stats[quantity][stat][:, k], dtype=float))  # fmt: skip
        send(
            f"{base}/angle_deg/ref{k + 1}",
            f"ref{k + 1} (deg)",
            (120, 120, 120),
            1.0,
            np.asarray(bands.reference_deg[:, k], dtype=float),
        )


def band_tab(base: str, name: str) -> object:
    """The blueprint tab of one group's bands: angle, error and voltage, one plot each."""
    import rerun.blueprint as rrb

    return rrb.Vertical(
        rrb.TimeSeriesView(origin=f"/{base}/angle_deg", name="link angle over samples (deg)"),
        rrb.TimeSeriesView(origin=f"/{base}/error_deg", name="tracking error over samples (deg)"),
        rrb.TimeSeriesView(origin=f"/{base}/voltage_V", name="voltage over samples (V)"),
        name=name,
    )

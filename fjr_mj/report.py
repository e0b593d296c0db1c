"""Figures from the outputs of ``fjr-mj run``, laid out like the paper's §6, and the analyses
behind them (pure numpy on the ``summary.json`` and ``<id>.npz`` of a run folder).

:func:`write_report` (``fjr-mj report DIR [--out FIGDIR]``) draws the figures a folder's runs
call for (:func:`figure_kinds`: steps, impacts, sweeps, Monte Carlo, Bode); :func:`figure`
returns one as a matplotlib Figure. Analyses used by the figures and by :mod:`fjr_mj.reproduce`:
:func:`time_to_fraction`, :func:`impact_recovery`, :func:`frequency_response`,
:func:`chain_theory`, :func:`linear_model_response`. Which figure shows what, and how:
docs/design.md, section 'Report figures'.
"""

from __future__ import annotations

import json
import math
from collections import OrderedDict
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fjr_mj.errors import FjrError
from fjr_mj.outdir import record_outputs

__all__ = [
    "ReportError",
    "RunData",
    "RunSet",
    "load_runs",
    "figure_kinds",
    "figure",
    "write_report",
    "diverged_at",
    "time_to_fraction",
    "impact_recovery",
    "frequency_response",
    "chain_theory",
    "linear_model",
    "linear_model_response",
    "poles_zeros_hz",
    "chain_gains",
    "plot_steps",
    "plot_voltage",
    "plot_impacts",
    "plot_sweep",
    "plot_bode",
    "steps_figure",
    "voltage_figure",
    "impacts_figure",
    "sweep_figure",
    "bode_figure",
    "PNG_MAGIC",
    "ANALYSIS_FILE",
    "agg_pyplot",
    "line_colors",
    "save_figure",
]

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

#: Line styles by controller order: proposal solid, comparator dashed (the paper's figures).
_STYLES: tuple[Any, ...] = ("-", "--", "-.", ":", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 2)))


class ReportError(FjrError):
    """A run folder that cannot be reported on (no summary.json, unreadable files)."""


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunData:
    """One run of a run folder: its summary entry and (when it has one) its npz.

    Attributes:
        id: the run id (``<id>.npz``).
        controller: the controller's label (its ``type`` unless the scenario set ``label``).
        controller_type: the registered type.
        settings: the controller's settings (without ``type`` and ``label``).
        reference: the reference's meta (``{"type", "target_deg" | "offset_deg", ...}``).
        overrides: ``{"set": {...}, "scale": {...}}`` applied to the preset for the plant.
        status: ``completed``, ``diverged`` or ``failed``.
        reason: why it diverged or failed.
        metrics: the metrics of summary.json (None for a failed run).
        mc_sample: the Monte Carlo sample index (None outside Monte Carlo).
        arrays: the npz arrays (``t`` (N,), the others (N, n)); None when there is no npz.
            From a folder (:func:`load_runs`) a mapping that reads the file when first used
            and keeps the arrays of the runs read last (:data:`ARRAY_CACHE_BYTES`), so that
            a large Monte Carlo is not held in memory at once.
        meta: the npz's ``meta`` (None when there is no npz).
        calibration: the run's calibration record (``controller.calibration`` of summary.json,
            :mod:`fjr_mj.calibration`; None when its settings were not calibrated).
        analysis: the run's entry of the folder's ``analysis.json`` (numbers derived from its
            arrays by :mod:`fjr_mj.reproduce`; None when the folder has none).
    """

    id: str
    controller: str
    controller_type: str
    settings: dict[str, Any]
    reference: dict[str, Any]
    overrides: dict[str, Any]
    status: str
    reason: str | None
    metrics: dict[str, Any] | None
    mc_sample: int | None
    arrays: Mapping[str, np.ndarray] | None = field(default=None, repr=False)
    meta: dict[str, Any] | None = field(default=None, repr=False)
    calibration: dict[str, Any] | None = None
    analysis: dict[str, Any] | None = field(default=None, repr=False)

    @property
    def has_data(self) -> bool:
        return self.arrays is not None and self.arrays["t"].size > 0

    @property
    def target_deg(self) -> float | None:
        """The step target of link 1, degrees (None for sines and multisines)."""
        tgt = self.reference.get("target_deg")
        if tgt is None:
            return None
        first = tgt[0] if isinstance(tgt, list) else tgt
        if isinstance(first, list):
            first = first[0]
        return float(first)

    @property
    def n_links(self) -> int:
        """Links of the run (from its meta, else its arrays or reference; 1 if unknown). The
        meta first: it is read with the folder, the arrays only when used."""
        try:
            return len(self.meta["params"]["link"])  # type: ignore[index]
        except (KeyError, TypeError):
            pass
        if self.arrays is not None and np.asarray(self.arrays["q_link"]).ndim == 2:
            return int(np.asarray(self.arrays["q_link"]).shape[1])
        tgt = self.reference.get("target_deg", self.reference.get("offset_deg"))
        return len(tgt) if isinstance(tgt, list) else 1

    @property
    def targets_deg(self) -> tuple[float, ...] | None:
        """The step target of every link, degrees (None for sines and multisines)."""
        tgt = self.reference.get("target_deg")
        if tgt is None:
            return None
        vals = list(tgt) if isinstance(tgt, list) else [tgt]
        if vals and isinstance(vals[0], list):
            vals = list(vals[0])
        n = self.n_links
        if len(vals) == 1 and n > 1:
            vals = vals * n
        return tuple(float(v) for v in vals)

    @property
    def duration_s(self) -> float:
        """Last logged time, s (0 without data)."""
        return float(self.arrays["t"][-1]) if self.has_data else 0.0  # type: ignore[index]

    def series(self, name: str, link: int = 0) -> np.ndarray:
        """Column ``link`` of array ``name`` up to the first non-finite sample (SI units)."""
        if self.arrays is None:
            raise ReportError(f"run {self.id}: has no npz (status {self.status})")
        a = np.asarray(self.arrays[name], dtype=float)
        col = a if a.ndim == 1 else a[:, link]
        return col[: self._finite_len()]

    def _finite_len(self) -> int:
        assert self.arrays is not None
        cols = [np.asarray(self.arrays[k], dtype=float) for k in ("q_link", "q_ref", "voltage")]
        ok = np.all(np.isfinite(np.column_stack([c.reshape(c.shape[0], -1) for c in cols])), axis=1)
        ok &= np.isfinite(np.asarray(self.arrays["t"], dtype=float))
        return int(np.argmin(ok)) if not ok.all() else int(ok.size)

    @property
    def impacts(self) -> list[dict[str, Any]]:
        """The impacts of the run's meta (``{"link", "at_s", "torque_Nm", "duration_s"}``)."""
        if self.meta is None:
            return []
        return [d for d in self.meta.get("disturbances", []) if d.get("type", "impact") == "impact"]


@dataclass(frozen=True)
class RunSet:
    """The runs of one folder written by ``fjr-mj run`` (summary order)."""

    scenario: str
    path: Path
    runs: tuple[RunData, ...]

    def controllers(self) -> list[str]:
        """Controller labels in order of first appearance (the scenario's order)."""
        out: list[str] = []
        for r in self.runs:
            if r.controller not in out:
                out.append(r.controller)
        return out

    def targets(self) -> list[float]:
        """Distinct step targets (deg) in order of first appearance."""
        out: list[float] = []
        for r in self.runs:
            t = r.target_deg
            if t is not None and t not in out:
                out.append(t)
        return out

    def target_keys(self) -> list[tuple[float, ...]]:
        """Distinct per-link step targets (deg) in order of first appearance."""
        out: list[tuple[float, ...]] = []
        for r in self.runs:
            t = r.targets_deg
            if t is not None and t not in out:
                out.append(t)
        return out

    def n_links(self) -> int:
        """The most links of any run (1 for an empty folder)."""
        return max((r.n_links for r in self.runs), default=1)

    def varying_overrides(self) -> list[tuple[str, str]]:
        """(``set``|``scale``, name) of the overrides that differ between runs (the sweep)."""
        keys: list[tuple[str, str]] = []
        for kind in ("set", "scale"):
            names: list[str] = []
            for r in self.runs:
                for k in (r.overrides or {}).get(kind, {}):
                    if k not in names:
                        names.append(k)
            for k in names:
                vals = {json.dumps((r.overrides or {}).get(kind, {}).get(k)) for r in self.runs}
                if len(vals) > 1:
                    keys.append((kind, k))
        return keys

    def sweep_label(self, run: RunData) -> str:
        """``link.mass x0.5`` (scale) / ``joint.stiffness = 3`` (set) for the varying keys."""
        parts = []
        for kind, k in self.varying_overrides():
            v = (run.overrides or {}).get(kind, {}).get(k)
            if kind == "scale":
                parts.append(f"{k} x{1.0 if v is None else v:g}")
            else:
                parts.append(f"{k} = {v}")
        return ", ".join(parts)

    def select(
        self,
        *,
        controller: str | None = None,
        target_deg: float | None = None,
        scale: dict[str, float] | None = None,
    ) -> list[RunData]:
        """Runs matching every given criterion (a missing scale key counts as 1)."""
        out = []
        for r in self.runs:
            if controller is not None and r.controller != controller:
                continue
            if target_deg is not None and (
                r.target_deg is None or not math.isclose(r.target_deg, target_deg, abs_tol=1e-9)
            ):
                continue
            if scale is not None:
                have = (r.overrides or {}).get("scale", {})
                if any(not math.isclose(have.get(k, 1.0), v) for k, v in scale.items()):
                    continue
            out.append(r)
        return out


def load_runs(path: str | Path) -> RunSet:
    """Read a folder written by ``fjr-mj run`` (or :func:`fjr_mj.sweep.write_outputs`).

    Args:
        path: the folder holding ``summary.json`` and the ``<id>.npz`` files.

    Returns:
        The :class:`RunSet`; runs without an npz (failed runs, deleted files) have
        ``arrays = None``.

    Raises:
        ReportError: no folder, no ``summary.json``, or a summary that is not the expected JSON.
    """
    root = Path(path)
    if not root.is_dir():
        raise ReportError(f"{root}: no such folder (expected the --out folder of fjr-mj run)")
    sfile = root / "summary.json"
    if not sfile.is_file():
        raise ReportError(
            f"{root}: no summary.json here; expected the --out folder of 'fjr-mj run' "
            "(summary.json and <id>.npz)"
        )
    try:
        summary = json.loads(sfile.read_text(encoding="utf-8"))
        entries = summary["runs"]
        name = str(summary.get("scenario", root.name))
        if not isinstance(entries, list):
            raise TypeError("runs is not a list")
    except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError) as e:
        raise ReportError(
            f"{sfile}: expected JSON {{'scenario', 'runs': [...]}} as written by fjr-mj run, "
            f"got an unreadable file ({type(e).__name__}: {e})"
        ) from None
    analysis = _load_analysis(root)
    runs = []
    for i, e in enumerate(entries):
        try:
            rid = str(e["id"])
            ctrl = dict(e.get("controller") or {})
        except (KeyError, TypeError):
            raise ReportError(f"{sfile}: runs[{i}]: expected an object with an 'id'") from None
        ctype = str(ctrl.pop("type", "?"))
        label = str(ctrl.pop("label", ctype))
        calibration = ctrl.pop("calibration", None)
        arrays, meta = _load_npz(root / f"{rid}.npz")
        runs.append(
            RunData(
                id=rid,
                controller=label,
                controller_type=ctype,
                settings=ctrl,
                reference=dict(e.get("reference") or {}),
                overrides=dict(e.get("overrides") or {}),
                status=str(e.get("status", "?")),
                reason=e.get("reason"),
                metrics=e.get("metrics"),
                mc_sample=e.get("mc_sample"),
                arrays=arrays,
                meta=meta,
                calibration=calibration,
                analysis=analysis.get(rid),
            )
        )
    return RunSet(scenario=name, path=root, runs=tuple(runs))


#: Per-run numbers derived from the npz arrays, next to summary.json (written by
#: :func:`fjr_mj.reproduce.write_analysis`): what a folder without its npz files is judged from.
ANALYSIS_FILE = "analysis.json"


def _load_analysis(root: Path) -> dict[str, Any]:
    path = root / ANALYSIS_FILE
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        runs = data["runs"]
        if not isinstance(runs, dict):
            raise TypeError("runs is not a mapping")
    except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError) as e:
        raise ReportError(f"{path}: unreadable ({type(e).__name__}: {e})") from None
    return runs


#: Bytes of npz arrays the runs of :func:`load_runs` keep in memory together: the runs read
#: last (least recently used dropped first). 64 MiB: some 250 single-link runs of 4 s.
ARRAY_CACHE_BYTES = 64 * 2**20

#: path -> (its arrays, their bytes), least recently used first
_ARRAY_CACHE: OrderedDict[Path, tuple[dict[str, np.ndarray], int]] = OrderedDict()
_ARRAY_CACHE_SIZE = [0]


def _forget_arrays(path: Path) -> None:
    dropped = _ARRAY_CACHE.pop(path, None)
    if dropped is not None:
        _ARRAY_CACHE_SIZE[0] -= dropped[1]


def _read_arrays(path: Path) -> dict[str, np.ndarray]:
    hit = _ARRAY_CACHE.get(path)
    if hit is not None:
        _ARRAY_CACHE.move_to_end(path)
        return hit[0]
    try:
        with np.load(path, allow_pickle=False) as z:
            got = {k: np.asarray(z[k]) for k in z.files if k != "meta"}
    except Exception as e:  # changed or removed since it was listed
        raise ReportError(f"{path}: unreadable npz ({type(e).__name__}: {e})") from None
    for a in got.values():
        a.setflags(write=False)  # shared by every reader of the cache
    size = sum(a.nbytes for a in got.values())
    _ARRAY_CACHE[path] = (got, size)
    _ARRAY_CACHE_SIZE[0] += size
    while _ARRAY_CACHE_SIZE[0] > ARRAY_CACHE_BYTES and len(_ARRAY_CACHE) > 1:
        _forget_arrays(next(iter(_ARRAY_CACHE)))
    return got


class _NpzArrays(Mapping[str, np.ndarray]):
    """The arrays of one ``<id>.npz``, read from the file when first used (read-only)."""

    def __init__(self, path: Path, names: Sequence[str]) -> None:
        self.path = path
        self._names = tuple(names)

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._names:
            raise KeyError(name)
        return _read_arrays(self.path)[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)


def _load_npz(path: Path) -> tuple[Mapping[str, np.ndarray] | None, dict[str, Any] | None]:
    """The run's arrays (read on first use) and its meta (read now, with the file's list of
    arrays: a truncated or foreign file is reported here)."""
    if not path.is_file():
        return None, None
    try:
        with np.load(path, allow_pickle=False) as z:
            names = [k for k in z.files if k != "meta"]
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
    except Exception as e:  # a truncated or foreign file: report it, do not crash
        raise ReportError(f"{path}: unreadable npz ({type(e).__name__}: {e})") from None
    for k in ("t", "q_link", "q_ref", "voltage"):
        if k not in names:
            raise ReportError(f"{path}: expected array {k!r}, found {sorted(names)}")
    _forget_arrays(path)  # a rewritten file is read again
    return _NpzArrays(path, names), meta


# --------------------------------------------------------------------------------------------
# Analyses (pure numpy)
# --------------------------------------------------------------------------------------------


def time_to_fraction(run: RunData, fraction: float = 0.9) -> float | None:
    """First time (s) the link reaches ``fraction`` of its step (linear interpolation).

    Returns:
        The time, or None when the run has no data, no step target or never got there.
    """
    if not run.has_data or run.target_deg is None:
        return None
    t, q = run.series("t"), run.series("q_link")
    if q.size == 0:
        return None
    q0, qt = float(q[0]), math.radians(run.target_deg)
    if abs(qt - q0) < 1e-9:
        return None
    s = (q - q0) / (qt - q0)
    idx = np.flatnonzero(s >= fraction)
    if idx.size == 0:
        return None
    k = int(idx[0])
    if k == 0:
        return float(t[0])
    frac = (fraction - s[k - 1]) / (s[k] - s[k - 1])
    return float(t[k - 1] + frac * (t[k] - t[k - 1]))


def impact_recovery(run: RunData, *, band_deg: float = 1.0, index: int = 0) -> dict[str, Any]:
    """How an impact was rejected: the peak deviation after it and the recovery time.

    Recovery time = time from the impact's start until |q − q_ref| stays below ``band_deg``
    for the rest of the run (0 if it never left the band): :func:`fjr_mj.metrics.recovery`,
    the definition the run metrics use too.

    Args:
        run: a run with impacts in its meta.
        band_deg: the band, degrees.
        index: which impact (0: the first).

    Returns:
        ``{"at_s", "peak_deviation_deg", "recovery_s", "recovered"}``: ``recovered`` False when
        the run ends (or diverges) outside the band; ``recovery_s`` is then the time from the
        impact to the end of the data (a lower bound).

    Raises:
        ReportError: no data, or no such impact in the run.
    """
    from fjr_mj.metrics import recovery

    imps = run.impacts
    if not run.has_data or index >= len(imps):
        raise ReportError(f"run {run.id}: no impact #{index} with data to analyse")
    at = float(imps[index]["at_s"])
    link = int(imps[index].get("link", 1)) - 1
    t = run.series("t", link)
    truncated = t.size < np.asarray(run.arrays["t"]).size  # type: ignore[index]
    e = run.series("q_ref", link) - run.series("q_link", link)
    rec = recovery(t, e, at, band_deg=band_deg, complete=not truncated)
    if rec is None:
        raise ReportError(f"run {run.id}: the data ends before the impact at {at:g} s")
    return rec


def frequency_response(
    run: RunData, *, settle_s: float = 2.0, link: int = 0
) -> dict[str, np.ndarray]:
    """The measured q_ref → q_link response at the multisine's frequencies.

    Least squares of [1, cos ω_k t, sin ω_k t] over the window from ``settle_s`` (at most half
    the run) to the end, for q_ref and q_link; the ratio of the complex amplitudes. Exact for a
    window of whole periods of every component (the paper scenario's grid); otherwise still a
    consistent estimate as long as the window spans a few periods of the lowest frequency.

    Returns:
        ``{"frequencies_hz" (k,), "response" (k,) complex, "reliable" (k,) bool (the window
        spans at least one period of that frequency; shorter windows, e.g. of ``--duration``
        runs, give unreliable estimates), "residual_rms_rad", "window_s"}``.

    Raises:
        ReportError: not a multisine/sine run, or no data.
    """
    ref = run.reference
    if ref.get("type") == "multisine":
        freqs = np.asarray(ref["frequencies_hz"], dtype=float)
    elif ref.get("type") == "sine":
        freqs = np.asarray([ref["frequency_hz"]], dtype=float)
    else:
        raise ReportError(f"run {run.id}: expected a multisine or sine reference, got {ref}")
    if not run.has_data:
        raise ReportError(f"run {run.id}: no data ({run.status})")
    t = run.series("t", link)
    y, u = run.series("q_link", link), run.series("q_ref", link)
    t0 = min(settle_s, 0.5 * float(t[-1]))
    sel = t >= t0 - 1e-9
    t, y, u = t[sel], y[sel], u[sel]
    w = 2 * np.pi * freqs
    basis = np.column_stack([np.ones_like(t), np.cos(np.outer(t, w)), np.sin(np.outer(t, w))])
    cy, *_ = np.linalg.lstsq(basis, y, rcond=None)
    cu, *_ = np.linalg.lstsq(basis, u, rcond=None)
    k = freqs.size
    # a cos + b sin = Re[(a - i b) e^{iωt}]
    yk = cy[1 : 1 + k] - 1j * cy[1 + k :]
    uk = cu[1 : 1 + k] - 1j * cu[1 + k :]
    with np.errstate(divide="ignore", invalid="ignore"):
        h = yk / uk
    span = float(t[-1] - t[0]) + float(np.median(np.diff(t))) if t.size > 1 else 0.0
    return {
        "frequencies_hz": freqs,
        "response": h,
        "reliable": freqs * span >= 1.0 - 1e-6,
        "residual_rms_rad": np.asarray(float(np.sqrt(np.mean((y - basis @ cy) ** 2)))),
        "window_s": np.asarray([float(t[0]), float(t[-1])]),
    }


def chain_gains(run: RunData) -> list[float] | None:
    """The outer loop's gains [k0, k1, k2, k3] of a linearizing controller (from its info)."""
    info = (run.meta or {}).get("controller") or {}
    g = info.get("gains")
    if isinstance(g, list) and g and all(isinstance(x, (int, float)) for x in g):
        return [float(x) for x in g]
    return None


def chain_theory(gains: Sequence[float], frequencies_hz: np.ndarray) -> np.ndarray:
    """Theory of the linearized loop: y/y_d = k0 / (s^r + k_{r-1} s^{r-1} + … + k0).

    For the default outer loop (repeated poles) this is the paper's "four repetitive poles".

    Args:
        gains: [k0, k1, …, k_{r-1}] (r = the chain's length, 4 for one link).
        frequencies_hz: (k,) frequencies.

    Returns:
        (k,) complex response.
    """
    s = 2j * np.pi * np.asarray(frequencies_hz, dtype=float)
    den = s ** len(gains)
    for i, g in enumerate(gains):
        den = den + g * s**i
    return gains[0] / den


def linear_model(run: RunData) -> Any:
    """python-control StateSpace of the run's loop (plant from its meta, controller rebuilt from
    its settings) linearised about the multisine's offset or the step target.

    Raises:
        ReportError: the run has no meta or the loop cannot be linearised (reason included).
    """
    if run.meta is None:
        raise ReportError(f"run {run.id}: no npz meta to rebuild the loop from")
    from fjr_mj.controllers.registry import build_controller
    from fjr_mj.linear import closed_loop_statespace
    from fjr_mj.params import RobotParams

    try:
        plant = RobotParams.from_meta(run.meta["params"])
        nominal = RobotParams.from_meta(run.meta.get("nominal_params", run.meta["params"]))
        ctrl = build_controller(
            run.controller_type, nominal, float(run.meta["control_dt"]), _settings_for_build(run)
        )
        ref = run.reference
        off = ref.get("offset_deg", ref.get("target_deg"))
        off = off if isinstance(off, list) else [off] * plant.n_links
        return closed_loop_statespace(plant, ctrl, np.radians(np.asarray(off, dtype=float)))
    except Exception as e:
        raise ReportError(
            f"run {run.id}: cannot linearise the loop: {type(e).__name__}: {e}"
        ) from None


def _settings_for_build(run: RunData) -> dict[str, Any]:
    """The settings of summary.json, with nested settings (``fl``'s ``outer``) cut down to the
    keys the controller's info reports: summary.json lists every field of the nested dataclass
    (``q``, ``r``, ``gamma`` … of a ``poles`` outer loop), which the nested type rejects."""
    settings = dict(run.settings)
    info = (run.meta or {}).get("controller") or {}
    for k, v in list(settings.items()):
        if isinstance(v, dict) and isinstance(info.get(k), dict):
            settings[k] = {kk: vv for kk, vv in v.items() if kk in info[k]}
    return settings


def linear_model_response(run: RunData, frequencies_hz: np.ndarray, *, link: int = 0) -> np.ndarray:
    """Frequency response of :func:`linear_model` (link → the same link, 0-based) at
    ``frequencies_hz``."""
    import control

    sys = linear_model(run)
    w = 2 * np.pi * np.asarray(frequencies_hz, dtype=float)
    resp = control.frequency_response(sys[link, link], w)
    return np.asarray(resp.complex).reshape(-1)


def poles_zeros_hz(run: RunData) -> dict[str, list[float]]:
    """Poles and zeros of :func:`linear_model` (link 1 → link 1) as natural frequencies, Hz."""
    import control

    sys = linear_model(run)[0, 0]
    poles = np.asarray(control.poles(sys))
    zeros = np.asarray(control.zeros(sys))
    return {
        "poles_hz": sorted(float(abs(p)) / (2 * np.pi) for p in poles),
        "zeros_hz": sorted(float(abs(z)) / (2 * np.pi) for z in zeros),
        "poles": [complex(p) for p in poles],  # type: ignore[dict-item]
        "zeros": [complex(z) for z in zeros],  # type: ignore[dict-item]
    }


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------


def agg_pyplot() -> Any:
    """``matplotlib.pyplot`` on the non-interactive Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _style(ctrls: Sequence[str], name: str) -> Any:
    return _STYLES[ctrls.index(name) % len(_STYLES)] if name in ctrls else "-"


def line_colors(n: int) -> list[Any]:
    """``n`` line colours of the report's figures (matplotlib's tab10, repeating)."""
    plt = agg_pyplot()
    cmap = plt.get_cmap("tab10")
    return [cmap(i % 10) for i in range(max(n, 1))]


def _deg(v: float) -> str:
    return f"{v:g}°"


def _key_label(key: tuple[float, ...] | None) -> str:
    """``90°`` for one link, ``30°/10°`` for two; empty without a step target."""
    return "/".join(_deg(v) for v in key) if key is not None else ""


def _link_title(link: int, n: int, runs: Iterable[RunData], prefix: str = "") -> str:
    """``link 2: targets 10°, 20°`` (``targets 10°, 20°`` for one link): the distinct step
    targets of that link among ``runs``."""
    vals: list[float] = []
    for r in runs:
        t = r.targets_deg
        if t is not None and link < len(t) and t[link] not in vals:
            vals.append(t[link])
    what = ("target " if len(vals) == 1 else "targets ") + ", ".join(_deg(v) for v in vals)
    parts = [p for p in (prefix, f"link {link + 1}" if n > 1 else "") if p]
    head = ", ".join(parts)
    if not vals:
        return head
    return f"{head}: {what}" if head else what


def diverged_at(run: RunData) -> float | None:
    """Last finite sample time of a diverged run, s (None for other runs or without data)."""
    if run.status != "diverged" or not run.has_data:
        return None
    t = run.series("t")
    return float(t[-1]) if t.size else None


def _label(run: RunData, extra: str = "") -> str:
    s = run.controller + (f" {extra}" if extra else "")
    at = diverged_at(run)
    if at is not None:
        s += f" (diverged at t = {at:.3g} s)"
    elif run.status != "completed":
        s += f" ({run.status})"
    return s


class _Panel:
    """One axes and its run curves: at :meth:`finish`, the y range of the completed runs (and
    the references) holds, a diverged run is clipped to it, and every run that stopped early is
    marked at its end (``x``; diverged runs with ``diverged at t = … s``)."""

    #: Margin around the completed runs' range, a fraction of its span.
    PAD = 0.1

    def __init__(self, ax: Any) -> None:
        self.ax = ax
        self.curves: list[tuple[RunData, np.ndarray, np.ndarray, Any]] = []
        self.context: list[np.ndarray] = []

    def plot(self, run: RunData, t: np.ndarray, y: np.ndarray, color: Any, *, step: bool = False,
             **kw: Any) -> None:  # fmt: skip
        if step:
            self.ax.step(t, y, where="post", color=color, **kw)
        else:
            self.ax.plot(t, y, color=color, **kw)
        self.curves.append((run, t, y, color))

    def reference(self, t: np.ndarray, y: np.ndarray, color: Any) -> None:
        self.ax.plot(t, y, color=color, lw=0.8, alpha=0.5, linestyle=(0, (1, 1)))
        self.context.append(y)

    def limits(self) -> tuple[float, float] | None:
        """The range of the completed runs and references, padded (None without any)."""
        ok = [y for r, _, y, _ in self.curves if r.status == "completed" and y.size]
        ok += [y for y in self.context if y.size]
        if not ok:
            return None
        lo, hi = min(float(np.min(y)) for y in ok), max(float(np.max(y)) for y in ok)
        span = hi - lo
        pad = self.PAD * span if span > 0 else max(self.PAD * abs(hi), 1.0)
        return lo - pad, hi + pad

    def finish(self) -> None:
        lim = self.limits()
        stopped = [c for c in self.curves if c[0].status != "completed" and c[2].size]
        clip = lim is not None and any(
            float(np.min(y)) < lim[0] or float(np.max(y)) > lim[1] for _, _, y, _ in stopped
        )
        if clip:
            self.ax.set_ylim(*lim)  # type: ignore[misc]
        for run, t, y, c in stopped:
            ye = float(np.clip(y[-1], *lim)) if clip else float(y[-1])  # type: ignore[misc]
            self.ax.plot([t[-1]], [ye], "x", color=c, ms=8, mew=2, clip_on=False)
            at = diverged_at(run)
            if at is not None:
                off = " (off scale)" if clip and ye != float(y[-1]) else ""
                # inside the axes: below a marker on the top edge, above one elsewhere
                top = clip and ye >= lim[1]  # type: ignore[index]
                self.ax.annotate(f"diverged at t = {at:.3g} s{off}", (t[-1], ye),
                                 xytext=(-6, -6 if top else 6), textcoords="offset points",
                                 ha="right", va="top" if top else "bottom", fontsize=7,
                                 color=c)  # fmt: skip


def save_figure(fig: Any, path: Path) -> Path:
    """Write ``fig`` as a PNG at ``path`` (creating its folder), close it, return ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    agg_pyplot().close(fig)
    return path


def _no_data(ax: Any, text: str = "no data") -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")


def _plotted(runs: Iterable[RunData]) -> list[RunData]:
    return [r for r in runs if r.has_data and r.series("t").size > 0]


def _keys_of(runs: Iterable[RunData]) -> list[tuple[float, ...] | None]:
    out: list[tuple[float, ...] | None] = []
    for r in runs:
        if r.targets_deg not in out:
            out.append(r.targets_deg)
    return out


def steps_figure(
    rs: RunSet,
    *,
    what: str = "angle",
    controllers: Sequence[str] | None = None,
    targets: Sequence[float] | None = None,
    title: str | None = None,
) -> Any:
    """Link angle (deg) or tracking error q_ref − q (deg) against time, one axes per link,
    every run (paper Fig. 5, 6). Colour = target, line style = controller (first solid,
    second dashed); each axes' title lists that link's targets."""
    plt = agg_pyplot()
    ctrls = list(controllers) if controllers is not None else rs.controllers()
    tgts = list(targets) if targets is not None else rs.targets()
    runs = [r for r in _plotted(rs.runs) if r.controller in ctrls]
    runs = [r for r in runs if r.target_deg is None or r.target_deg in tgts]
    keys = _keys_of(runs)
    cols = line_colors(len(keys))
    n = rs.n_links()
    fig, axes = plt.subplots(n, 1, figsize=(8, 4.5 if n == 1 else 2.6 * n + 0.8), sharex=True,
                             squeeze=False)  # fmt: skip
    label = "link angle (deg)" if what == "angle" else "tracking error (deg)"
    for k in range(n):
        ax = axes[k, 0]
        panel = _Panel(ax)
        drawn_ref: set[Any] = set()
        for r in (r for r in runs if k < r.n_links):
            key = r.targets_deg
            c = cols[keys.index(key)]
            t = r.series("t", k)
            q, ref = np.degrees(r.series("q_link", k)), np.degrees(r.series("q_ref", k))
            y = q if what == "angle" else ref - q
            panel.plot(r, t, y, c, linestyle=_style(ctrls, r.controller), lw=1.4,
                       label=_label(r, _key_label(key)))  # fmt: skip
            if what == "angle" and key is not None and key not in drawn_ref:
                panel.reference(t, ref, c)
                drawn_ref.add(key)
        if what != "angle":
            ax.axhline(0.0, color="0.6", lw=0.6)
        panel.finish()
        if not runs:
            _no_data(ax)
        ax.set_ylabel(label if n == 1 else f"link {k + 1}\n{label}")
        ax.grid(True, alpha=0.3)
        ax.set_title(_link_title(k, n, runs), fontsize=9, loc="left")
    axes[-1, 0].set_xlabel("time (s)")
    if runs:
        axes[0, 0].legend(fontsize=7, ncol=1, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.suptitle(title or f"{rs.scenario}: {'link angle' if what == 'angle' else 'tracking error'}")
    return fig


def plot_steps(rs: RunSet, path: str | Path, **kw: Any) -> Path:
    """:func:`steps_figure` written to ``path`` (PNG)."""
    return save_figure(steps_figure(rs, **kw), Path(path))


def voltage_figure(
    rs: RunSet,
    *,
    controllers: Sequence[str] | None = None,
    targets: Sequence[float] | None = None,
    overlay: bool = False,
    title: str | None = None,
) -> Any:
    """Motor voltage (V) against time (paper Fig. 7): one row per controller (their ranges
    differ by orders of magnitude), or with ``overlay`` one row (the paper's layout); one
    column per link."""
    plt = agg_pyplot()
    ctrls = list(controllers) if controllers is not None else rs.controllers()
    tgts = list(targets) if targets is not None else rs.targets()
    plotted = [r for r in _plotted(rs.runs) if r.target_deg is None or r.target_deg in tgts]
    keys = _keys_of(plotted)
    cols, ctrl_cols = line_colors(len(keys)), line_colors(len(ctrls))
    rows, n = (1 if overlay else max(len(ctrls), 1)), rs.n_links()
    fig, axes = plt.subplots(rows, n, figsize=(8 if n == 1 else 5.5 * n, 2.2 * rows + 1.0),
                             sharex=True, squeeze=False)  # fmt: skip
    panels = {(i, k): _Panel(axes[i, k]) for i in range(rows) for k in range(n)}
    for i, name in enumerate(ctrls):
        row = 0 if overlay else i
        runs = [r for r in plotted if r.controller == name]
        for k in range(n):
            ax, panel = axes[row, k], panels[(row, k)]
            for r in (r for r in runs if k < r.n_links):
                # one target on one axes: colour the controllers apart (else colour = target)
                c = ctrl_cols[i] if overlay and len(keys) == 1 else cols[keys.index(r.targets_deg)]
                panel.plot(r, r.series("t", k), r.series("voltage", k), c, step=True, lw=1.0,
                           linestyle=_style(ctrls, name) if overlay else "-",
                           label=_label(r, _key_label(r.targets_deg)))  # fmt: skip
            if not runs and not overlay:
                _no_data(ax, f"{name}: no data")
            if runs and k == n - 1:
                ax.legend(fontsize=7, loc="upper right")
            if not overlay:
                ax.set_title(_link_title(k, n, runs, prefix=name), fontsize=9, loc="left")
            elif i == 0:
                ax.set_title(_link_title(k, n, plotted), fontsize=9, loc="left")
    for (_, k), panel in panels.items():
        panel.finish()
        panel.ax.grid(True, alpha=0.3)
        if k == 0:
            panel.ax.set_ylabel("voltage (V)")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(title or f"{rs.scenario}: motor voltage")
    return fig


def plot_voltage(rs: RunSet, path: str | Path, **kw: Any) -> Path:
    """:func:`voltage_figure` written to ``path`` (PNG)."""
    return save_figure(voltage_figure(rs, **kw), Path(path))


def impacts_figure(rs: RunSet, *, title: str | None = None) -> Any:
    """Link angle and tracking error (deg) of every link with the impacts shaded, one column
    per target (paper Fig. 8)."""
    plt = agg_pyplot()
    ctrls, keys = rs.controllers(), rs.target_keys() or [None]  # type: ignore[list-item]
    cols = line_colors(len(ctrls))
    n = rs.n_links()
    fig, axes = plt.subplots(2 * n, len(keys), figsize=(4.2 * len(keys) + 1.5, 3.0 * n + 3.0),
                             sharex=True, squeeze=False)  # fmt: skip
    for j, key in enumerate(keys):
        runs = [r for r in _plotted(rs.runs) if r.targets_deg == key]
        for k in range(n):
            pa, pe = _Panel(axes[2 * k, j]), _Panel(axes[2 * k + 1, j])
            for r in (r for r in runs if k < r.n_links):
                c = cols[ctrls.index(r.controller)]
                t = r.series("t", k)
                q, ref = np.degrees(r.series("q_link", k)), np.degrees(r.series("q_ref", k))
                ls = _style(ctrls, r.controller)
                pa.plot(r, t, q, c, linestyle=ls, lw=1.2, label=_label(r))
                pe.plot(r, t, ref - q, c, linestyle=ls, lw=1.2)
            pa.finish()
            pe.finish()
            head = f"target {_key_label(key)}" if key is not None else rs.scenario
            pa.ax.set_title(_link_title(k, n, runs) if n > 1 else head, fontsize=9)
        for d in runs[0].impacts if runs else []:
            link = int(d.get("link", 1)) - 1
            for ax in axes[2 * link : 2 * link + 2, j]:
                ax.axvspan(d["at_s"], d["at_s"] + d["duration_s"], color="red", alpha=0.25)
                ax.axvline(d["at_s"], color="red", lw=0.6, alpha=0.6)
            axes[2 * link, j].annotate(
                f"impact {d['torque_Nm']:g} N m, {1e3 * d['duration_s']:g} ms",
                (d["at_s"], 1.0), xycoords=("data", "axes fraction"), fontsize=7,
                color="red", va="top", ha="left",
            )  # fmt: skip
        if not runs:
            _no_data(axes[0, j])
        axes[-1, j].set_xlabel("time (s)")
        for ax in axes[:, j]:
            ax.grid(True, alpha=0.3)
    for k in range(n):
        which = f"link {k + 1} " if n > 1 else "link "
        axes[2 * k, 0].set_ylabel(f"{which}angle (deg)")
        axes[2 * k + 1, 0].set_ylabel(f"{which if n > 1 else ''}tracking error (deg)")
    legend: dict[str, Any] = {}  # every run of every column, once
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            legend.setdefault(lab, h)
    if legend:
        fig.legend(list(legend.values()), list(legend), fontsize=7, loc="center left",
                   bbox_to_anchor=(1.0, 0.5))  # fmt: skip
    fig.suptitle(title or f"{rs.scenario}: impacts")
    fig.tight_layout()
    return fig


def plot_impacts(rs: RunSet, path: str | Path, **kw: Any) -> Path:
    """:func:`impacts_figure` written to ``path`` (PNG)."""
    return save_figure(impacts_figure(rs, **kw), Path(path))


def sweep_figure(
    rs: RunSet, *, controllers: Sequence[str] | None = None, title: str | None = None
) -> Any:
    """Robustness overlays (paper Fig. 10–12): link angle (deg) per sweep point or Monte Carlo
    sample, one row per controller and link, one column per target."""
    plt = agg_pyplot()
    ctrls = list(controllers) if controllers is not None else rs.controllers()
    keys = rs.target_keys() or [None]  # type: ignore[list-item]
    n = rs.n_links()
    mc = any(r.mc_sample is not None for r in rs.runs)
    labels: list[str] = []
    for r in rs.runs:
        lab = f"sample {r.mc_sample}" if mc else rs.sweep_label(r)
        if lab not in labels:
            labels.append(lab)
    cols = line_colors(len(labels))
    rows = len(ctrls) * n
    fig, axes = plt.subplots(
        rows, len(keys), figsize=(4.0 * len(keys) + 1.5, 2.3 * rows + 0.8),
        sharex=True, squeeze=False,
    )  # fmt: skip
    for i, name in enumerate(ctrls):
        for j, key in enumerate(keys):
            runs = [r for r in _plotted(rs.runs) if r.controller == name and r.targets_deg == key]
            for k in range(n):
                ax = axes[i * n + k, j]
                panel = _Panel(ax)
                mine = [r for r in runs if k < r.n_links]
                if mc and len(mine) > MAX_TRACES:
                    _band_panel(panel, mine, k)
                    mine = []
                for r in mine:
                    lab = f"sample {r.mc_sample}" if mc else rs.sweep_label(r)
                    lab_r = None if mc else _label(r, lab).replace(f"{name} ", "", 1)
                    panel.plot(r, r.series("t", k), np.degrees(r.series("q_link", k)),
                               cols[labels.index(lab)], lw=0.9 if mc else 1.2,
                               alpha=0.7 if mc else 1.0, label=lab_r)  # fmt: skip
                if runs:
                    r0 = runs[0]
                    panel.reference(r0.series("t", k), np.degrees(r0.series("q_ref", k)), "0.3")
                    if not mc:
                        ax.legend(fontsize=6, loc="lower right")
                else:
                    _no_data(ax)
                panel.finish()
                ax.grid(True, alpha=0.3)
                if n > 1:
                    ax.set_title(_link_title(k, n, runs), fontsize=8, loc="left")
                elif i == 0:
                    ax.set_title(f"target {_key_label(key)}" if key is not None else "", fontsize=9)
                if j == 0:
                    which = f"link {k + 1} " if n > 1 else "link "
                    ax.set_ylabel(f"{name}\n{which}angle (deg)", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    what = "Monte Carlo samples" if mc else ", ".join(k for _, k in rs.varying_overrides())
    fig.suptitle(title or f"{rs.scenario}: {what}")
    fig.tight_layout()
    return fig


#: Monte Carlo samples of one panel drawn as traces; beyond it the completed ones are drawn
#: as bands (median, 5–95 %, min–max) and only the runs that stopped early as traces (at most
#: this many), so that a figure of thousands of samples stays readable and small.
MAX_TRACES = 50
#: Time points of a band (a figure is about a thousand pixels wide).
BAND_POINTS = 1000


def _band_panel(panel: _Panel, runs: Sequence[RunData], k: int) -> None:
    """Link k of many Monte Carlo samples: bands of the completed runs over the first one's
    time grid (thinned to :data:`BAND_POINTS`), traces of the others."""
    ax = panel.ax
    done = [r for r in runs if r.status == "completed"]
    stopped = [r for r in runs if r.status != "completed"]
    if done:
        t_all = done[0].series("t", k)
        pick = np.unique(np.linspace(0, t_all.size - 1, min(t_all.size, BAND_POINTS)).round())
        pick = pick.astype(np.intp)
        t = t_all[pick]
        ys = np.empty((len(done), t.size))
        for row, r in enumerate(done):
            tr, y = r.series("t", k), np.degrees(r.series("q_link", k))
            same = tr.size == t_all.size and np.array_equal(tr, t_all)
            ys[row] = y[pick] if same else np.interp(t, tr, y)
        lo, p5, med, p95, hi = np.percentile(ys, [0, 5, 50, 95, 100], axis=0)
        ax.fill_between(t, lo, hi, color="C0", alpha=0.15, lw=0, label="min–max")
        ax.fill_between(t, p5, p95, color="C0", alpha=0.35, lw=0, label="5–95 %")
        ax.plot(t, med, color="C0", lw=1.0, label=f"median of {len(done)} completed")
        panel.context += [lo, hi]
    colors = line_colors(max(1, min(len(stopped), MAX_TRACES)))
    for c, r in zip(colors, stopped[:MAX_TRACES], strict=False):
        panel.plot(r, r.series("t", k), np.degrees(r.series("q_link", k)), c, lw=0.9)
    if stopped:
        more = len(stopped) - MAX_TRACES
        extra = f"; {more} more not drawn" if more > 0 else ""
        ax.plot([], [], color="0.4", lw=0.9, label=f"{len(stopped)} stopped early{extra}")
    ax.legend(fontsize=6, loc="lower right")


def plot_sweep(rs: RunSet, path: str | Path, **kw: Any) -> Path:
    """:func:`sweep_figure` written to ``path`` (PNG)."""
    return save_figure(sweep_figure(rs, **kw), Path(path))


def bode_figure(rs: RunSet, *, title: str | None = None, settle_s: float = 2.0) -> Any:
    """Bode magnitude (dB) and phase (deg) against Hz (paper Fig. 9), one column per link:
    measured q_ref → q_link (markers; fitted from ``settle_s``, see
    :func:`frequency_response`), theory of the linearized loop (four repeated poles, solid
    black) and the loop linearised by python-control (dashed), per controller."""
    plt = agg_pyplot()
    n = rs.n_links()
    fig, axes = plt.subplots(2, n, figsize=(8 if n == 1 else 5.5 * n, 6.5), sharex=True,
                             squeeze=False)  # fmt: skip
    ctrls = rs.controllers()
    cols = line_colors(len(ctrls))
    notes: list[str] = []
    for k in range(n):
        am, ap = axes[0, k], axes[1, k]
        theory_drawn: list[list[float]] = []
        any_data = False
        for r in rs.runs:
            if not r.has_data or r.reference.get("type") not in ("multisine", "sine"):
                continue
            if k >= r.n_links:
                continue
            fr = frequency_response(r, settle_s=settle_s, link=k)
            f, h = fr["frequencies_hz"], fr["response"]
            c = cols[ctrls.index(r.controller)]
            fine = np.geomspace(f.min() / 2, f.max() * 2, 300)
            ok = np.isfinite(h) & (np.abs(h) > 0)
            good, bad = ok & fr["reliable"], ok & ~fr["reliable"]
            mag, ph = 20 * np.log10(np.abs(h[ok])), np.degrees(np.unwrap(np.angle(h[ok])))
            sel_good, sel_bad = good[ok], bad[ok]
            am.semilogx(f[good], mag[sel_good], "o", color=c, label=f"{_label(r)} measured")
            ap.semilogx(f[good], ph[sel_good], "o", color=c)
            if bad.any():
                am.semilogx(f[bad], mag[sel_bad], "o", mfc="none", color=c,
                            label=f"{r.controller}: window < 1 period (unreliable)")  # fmt: skip
                ap.semilogx(f[bad], ph[sel_bad], "o", mfc="none", color=c)
            any_data = any_data or bool(ok.any())
            g = chain_gains(r)
            if g is not None and g not in theory_drawn:
                th = chain_theory(g, fine)
                lab = f"theory: {len(g)} repeated poles" if len(theory_drawn) == 0 else "theory"
                am.semilogx(fine, 20 * np.log10(np.abs(th)), "-", color="k", lw=1.2, label=lab)
                ap.semilogx(fine, np.degrees(np.unwrap(np.angle(th))), "-", color="k", lw=1.2)
                theory_drawn.append(g)
            try:
                lm = linear_model_response(r, fine, link=k)
                am.semilogx(fine, 20 * np.log10(np.abs(lm)), "--", color=c, lw=1.2,
                            label=f"{r.controller} linearised loop (python-control)")  # fmt: skip
                ap.semilogx(fine, np.degrees(np.unwrap(np.angle(lm))), "--", color=c, lw=1.2)
            except ReportError as e:
                if str(e) not in notes:
                    notes.append(str(e))
        if not any_data:
            _no_data(am)
        if n > 1:
            am.set_title(f"link {k + 1}", fontsize=9, loc="left")
        ap.set_xlabel("frequency (Hz)")
        for ax in (am, ap):
            ax.grid(True, which="both", alpha=0.3)
        if any_data and k == 0:
            am.legend(fontsize=7, loc="lower left")
    axes[0, 0].set_ylabel("magnitude (dB)")
    axes[1, 0].set_ylabel("phase (deg)")
    if notes:
        axes[1, 0].text(0.01, 0.02, "\n".join(notes)[:300], transform=axes[1, 0].transAxes,
                        fontsize=6, color="0.4")  # fmt: skip
    fig.suptitle(title or f"{rs.scenario}: frequency response q_ref → q_link")
    return fig


def plot_bode(rs: RunSet, path: str | Path, **kw: Any) -> Path:
    """:func:`bode_figure` written to ``path`` (PNG)."""
    return save_figure(bode_figure(rs, **kw), Path(path))


_KINDS = ("bode", "monte_carlo", "sweep", "impacts", "link_angle", "tracking_error", "voltage")


def figure_kinds(rs: RunSet) -> list[str]:
    """The figures a folder gets (docs/design.md, section 'Report figures'): a subset of ``bode``,
    ``monte_carlo``, ``sweep``, ``impacts``, ``link_angle``, ``tracking_error``, ``voltage``."""
    if any(r.reference.get("type") in ("multisine", "sine") for r in rs.runs):
        return ["bode"]
    if any(r.mc_sample is not None for r in rs.runs):
        return ["monte_carlo"]
    if rs.varying_overrides():
        return ["sweep"]
    if any(r.impacts for r in rs.runs):
        return ["impacts", "voltage"]
    return ["link_angle", "tracking_error", "voltage"]


def write_report(
    run_dir: str | Path | RunSet, fig_dir: str | Path | None = None, *, prefix: str | None = None
) -> list[Path]:
    """Write and return the PNG figures of one run folder, ``<prefix>_<kind>.png`` for each of
    :func:`figure_kinds`; recorded in its manifest if inside (``--overwrite`` removes them).

    Args:
        run_dir: the ``--out`` folder of ``fjr-mj run``, or its :func:`load_runs` already read.
        fig_dir: where to write (default ``run_dir/figures``).
        prefix: file name prefix (default: the scenario name).

    Raises:
        ReportError: no summary.json, unreadable outputs.
    """
    rs = run_dir if isinstance(run_dir, RunSet) else load_runs(run_dir)
    out = Path(fig_dir) if fig_dir is not None else rs.path / "figures"
    name = prefix or _safe(rs.scenario)
    paths = [save_figure(figure(rs, kind), out / f"{name}_{kind}.png") for kind in figure_kinds(rs)]
    return record_outputs(rs.path, paths)


def figure(rs: RunSet, kind: str) -> Any:
    """The matplotlib Figure of one of :func:`figure_kinds` (not saved; close it when done)."""
    if kind == "bode":
        return bode_figure(rs)
    if kind == "monte_carlo":
        from fjr_mj.report_mc import monte_carlo_figure

        return monte_carlo_figure(rs)
    if kind == "sweep":
        return sweep_figure(rs)
    if kind == "impacts":
        return impacts_figure(rs)
    if kind == "voltage":
        return voltage_figure(rs)
    if kind in ("link_angle", "tracking_error"):
        return steps_figure(rs, what="angle" if kind == "link_angle" else "error")
    raise ReportError(f"unknown figure kind {kind!r}; expected one of {_KINDS}")


# The figure helpers that fjr_mj.report_mc (the Monte Carlo figure) draws with.
Panel = _Panel
plotted = _plotted
no_data = _no_data
key_label = _key_label
link_title = _link_title


def _safe(s: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in s)

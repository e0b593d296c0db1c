"""Reproduce the paper's §6 (Akbari et al., Fig. 5–12): run every scenario of
``scenarios/paper/``, draw the figures, and check each claim against the numbers measured,
under the settings the verdict depends on (``fjr-mj reproduce``).

:func:`write_analysis` keeps the few numbers the claims take from the npz arrays,
:func:`evaluate_claims` judges the claims from the run folders' JSON alone (so a committed
reproduction is re-judged without npz files) and :func:`write_markdown` renders
REPRODUCTION.md; the verdict thresholds are the module constants below. The outputs, the
settings and ``--quick``: docs/design.md, section 'The reproduction'.
"""

from __future__ import annotations

import inspect
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fjr_mj import impact_study as _impact_study
from fjr_mj import load_study as _load_study
from fjr_mj import studies as _studies
from fjr_mj.front import analyse_front, front_settings, plan_front
from fjr_mj.front_compare import compare_at_equal_effort
from fjr_mj.headline import fig8_note, headline_markdown, load_fronts
from fjr_mj.report import (
    ANALYSIS_FILE,
    ReportError,
    RunData,
    RunSet,
    chain_gains,
    chain_theory,
    frequency_response,
    impact_recovery,
    linear_model_response,
    load_runs,
    plot_bode,
    plot_impacts,
    plot_steps,
    plot_sweep,
    plot_voltage,
    poles_zeros_hz,
    time_to_fraction,
)
from fjr_mj.sensitivity import (
    effort_matched_flips,
    flip_text,
    flips_for,
    knife_edge,
    load_flips,
    pulse_flips,
)
from fjr_mj.stats import clopper_pearson

__all__ = [
    "PAPER_SCENARIOS",
    "FRONT_SCENARIOS",
    "STEP_SETTINGS",
    "STUDIES",
    "PROPOSAL",
    "COMPARATOR",
    "Claim",
    "Reproduction",
    "quick_scenario",
    "reproduce",
    "analyse_run",
    "write_analysis",
    "evaluate_claims",
    "run_studies",
    "write_figures",
    "write_markdown",
    "rejudge",
    "fmt",
]

#: The scenarios, by built-in name; the folder under DIR/runs is the part after ``paper/``.
PAPER_SCENARIOS: tuple[str, ...] = (
    "paper/fig05_07_steps",
    "paper/fig05_07_matched",
    "paper/fig05_07_drive",
    "paper/fig08_impacts",
    "paper/fig09_frequency_response",
    "paper/fig10_mass",
    "paper/fig11_motor_inertia",
    "paper/fig12_stiffness",
    "paper/monte_carlo_tolerances",
    "paper/load_rejection",
)
#: The effort-performance fronts (scenarios with a ``front:`` key) the headline is computed
#: from: the nominal steps, the impacts, the mismatched plants.
FRONT_SCENARIOS: tuple[str, ...] = (
    "paper/fronts_steps",
    "paper/fronts_impacts",
    "paper/fronts_mismatch",
)
#: The scenario folders the Fig. 5–7 claims are judged on, in order: the paper's setting
#: first (the row's own verdict), then the alternatives.
STEP_SETTINGS: tuple[str, ...] = ("fig05_07_steps", "fig05_07_matched", "fig05_07_drive")
#: Controller labels of the paper's proposal and comparator in those scenarios.
PROPOSAL, COMPARATOR = "fl_hinf", "nl_hinf"
FRF_LABELS = {"paper": "fl_paper", "exact": "fl_exact"}
#: The studies (:mod:`fjr_mj.studies`, :mod:`fjr_mj.impact_study`): (name, function, plot
#: function, what it varies).
STUDIES: tuple[tuple[str, Callable[..., Any], Callable[..., Any], str], ...] = (
    ("integrator_tradeoff", _studies.integrator_tradeoff, _studies.plot_integrator_tradeoff,
     "the integrator setting"),
    ("gamma_study", _studies.gamma_study, _studies.plot_gamma_study, "γ"),
    ("impact_size", _impact_study.impact_size_study, _impact_study.plot_impact_size_study,
     "the impact's size"),
    ("load_size", _load_study.load_study, _load_study.plot_load_study, "the load's size"),
)  # fmt: skip

#: "settled by t = 5 s" (Fig. 5) and "compensated at less than 5 s" (Fig. 8).
SETTLE_BY_S = 5.0
#: The pulse of the Fig. 8 scenario (scenarios/paper/fig08_impacts.yaml), N m for 50 ms.
IMPACT_NM = 3.0
#: Residuals are read over the run's last window, s (the runs' own ``residual_window_s``).
RESIDUAL_WINDOW_S = 1.0
#: An error that still changes faster than this over that window is "still moving", never
#: a "steady error", deg/s.
MOVING_DEG_S = 0.1
#: A constant load is "removed" when max |e| over the run's last window is within this, deg.
LOAD_REMOVED_DEG = 0.1
#: Impact recovery: |q − q_ref| stays below this after the impact, deg.
IMPACT_BAND_DEG = 1.0
#: Fig. 8 needs a settled loop when the impact hits: |q − q_ref| over the PRE_IMPACT_S before
#: it at most SETTLED_DEG, else the claim is NOT MEASURED.
PRE_IMPACT_S, SETTLED_DEG = 0.5, 0.1
#: "High overshoot" (Fig. 5): the comparator's overshoot at least HIGH_OVERSHOOT_PCT of the step
#: (high in itself) and at least OVERSHOOT_MARGIN_PCT points above the proposal's (higher).
HIGH_OVERSHOOT_PCT, OVERSHOOT_MARGIN_PCT = 10.0, 5.0
#: "Delay" (Fig. 5): the comparator reaches 90 % of the step (and, for HOLDS, 50 %) later than
#: the proposal, by more than this, s (50 control periods).
LAG_MARGIN_S = 0.05
#: "Larger" / "more" (Fig. 6 IAE, Fig. 7 voltage variation and peaks): by more than this,
#: relative; closer numbers are equal (e.g. two peaks at one voltage limit, or calibrated to one
#: target within its 1 % tolerance).
COMPARE_REL = 0.05
#: A measured frequency response "differs from theory" beyond these, dB / deg.
FRF_DEV_DB, FRF_DEV_DEG = 1.0, 10.0
#: "Around 0.3 and 0.45 Hz": the band searched for extra poles and zeros, Hz.
FRF_BAND_HZ = (0.2, 0.6)
#: A pole or zero of the linearised loop counts as a designed chain pole within this (relative).
POLE_MATCH_REL = 0.02
#: The frequency response is fitted from this time on (s), long enough for the paper loop's
#: slow poles to forget the start; FRF_SHORT_SETTLE_S is the former window, shown for contrast.
FRF_SETTLE_S, FRF_SHORT_SETTLE_S = 8.0, 2.0

QUICK_S = 1.0
QUICK_MC_SAMPLES = 2
QUICK_FRONT_POINTS = 2

HOLDS, PARTLY, FAILS, NOT_MEASURED = "HOLDS", "PARTLY", "DOES NOT HOLD", "NOT MEASURED"
VERDICTS = (HOLDS, PARTLY, FAILS, NOT_MEASURED)

#: The file of what ran (top level of DIR).
INFO_FILE = "reproduction.json"
#: Settings named in each verdict's "measured with ...", where the controller has them.
SHOWN_SETTINGS = ("r", "gamma", "degree", "q6", "integral", "integral_band_deg", "integral_limit")


# --------------------------------------------------------------------------------------------
# Claims
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Claim:
    """One row of the claim table.

    Attributes:
        key: a stable identifier (``fig5_settling``).
        figure: the paper's figure (``Fig. 5``; ``added`` for checks the paper lacks).
        claim: what the paper says, in brief.
        scenario: the scenario folder under ``runs/`` of the row's own verdict (the paper's
            setting).
        run_ids: the runs that measured it.
        measured: the numbers (finite floats), by name; units in the names.
        lower_bounds: names in ``measured`` that are lower bounds (the event did not happen
            within the run: e.g. never settled, the value is the run's length).
        text: the numbers as REPRODUCTION.md shows them.
        verdict: HOLDS, PARTLY, DOES NOT HOLD or NOT MEASURED.
        reason: why.
        settings: the verdict under each setting run, the first being this row's own:
            ``{"scenario", "setting", "verdict", "reason", "text", "run_ids", "measured",
            "lower_bounds"}``.
        depends: what the verdict depends on and how it moves, in a sentence or two.
        flips: what would flip the verdict (:mod:`fjr_mj.sensitivity`): each threshold of its
            rule with the range a reviewer could choose and the value where the verdict
            changes, and each alternative rule with its verdict. A flip inside its range is
            also said in ``reason``.
    """

    key: str
    figure: str
    claim: str
    scenario: str
    run_ids: tuple[str, ...]
    measured: dict[str, float]
    lower_bounds: tuple[str, ...]
    text: str
    verdict: str
    reason: str
    settings: tuple[dict[str, Any], ...] = ()
    depends: str = ""
    flips: tuple[dict[str, Any], ...] = ()

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["run_ids"] = list(self.run_ids)
        d["lower_bounds"] = list(self.lower_bounds)
        d["settings"] = [dict(s) for s in self.settings]
        d["flips"] = [dict(f) for f in self.flips]
        return d


class _Missing(Exception):
    """A run a claim needs is absent or has no data."""


def fmt(x: float, lower_bound: bool = False) -> str:
    """How REPRODUCTION.md writes a number: 3 significant digits (``>`` for a lower bound)."""
    s = f"{x:.3g}"
    return f"> {s}" if lower_bound else s


def _run(rs: RunSet, controller: str, target: float | None = None, **kw: Any) -> RunData:
    runs = rs.select(controller=controller, target_deg=target, **kw)
    if not runs:
        raise _Missing(f"no run of {controller!r}" + (f" at {target:g} deg" if target else ""))
    r = runs[0]
    if r.status == "failed" or r.metrics is None:
        raise _Missing(f"run {r.id} failed: {r.reason}")
    return r


class _Measure:
    """Collects the numbers of one claim (finite floats; lower bounds marked)."""

    def __init__(self) -> None:
        self.values: dict[str, float] = {}
        self.lower: list[str] = []
        self.ids: list[str] = []

    def add(self, name: str, value: float | None, run: RunData, *, bound: float) -> float:
        """Store ``value``, or ``bound`` as a lower bound when the value is None/not finite."""
        if run.id not in self.ids:
            self.ids.append(run.id)
        if value is None or not math.isfinite(value):
            self.values[name] = float(bound)
            self.lower.append(name)
            return math.inf
        self.values[name] = float(value)
        return float(value)

    def put(self, name: str, value: float, run: RunData | None = None) -> float:
        if run is not None and run.id not in self.ids:
            self.ids.append(run.id)
        if value is None or not math.isfinite(value):
            raise _Missing(f"{name}: not a finite number ({value})")
        self.values[name] = float(value)
        return float(value)

    def show(self, name: str) -> str:
        return fmt(self.values[name], name in self.lower)


def _metric(run: RunData, key: str) -> float | None:
    v = (run.metrics or {}).get(key)
    return None if v is None else float(v)


def _settling(run: RunData) -> float | None:
    """Settling time, None unless the run completed and settled."""
    return _metric(run, "settling_time_s") if run.status == "completed" else None


def _more(a: float, b: float) -> bool:
    """a is larger than b by more than :data:`COMPARE_REL` (relative)."""
    return a > b * (1.0 + COMPARE_REL)


def _need(v: float | None, run: RunData) -> float:
    if v is None:
        raise _Missing(f"run {run.id}: the metric is undefined ({run.status})")
    return v


# --------------------------------------------------------------------------------------------
# What a claim takes from a run's arrays: analysis.json
# --------------------------------------------------------------------------------------------


def _turns(run: RunData) -> float:
    """Reversals of the voltage's direction (sign changes of ΔV beyond 1 mV)."""
    dv = np.diff(run.series("voltage"))
    dv = dv[np.abs(dv) > 1e-3]
    return float(np.count_nonzero(np.diff(np.sign(dv)) != 0)) if dv.size > 1 else 0.0


def _pairs(z: Any) -> list[list[float]]:
    return [[float(np.real(v)), float(np.imag(v))] for v in np.atleast_1d(z)]


def _complex(pairs: Any) -> np.ndarray:
    a = np.asarray(pairs, dtype=float).reshape(-1, 2)
    return a[:, 0] + 1j * a[:, 1]


def _impact(run: RunData, index: int) -> dict[str, Any]:
    rec = dict(impact_recovery(run, band_deg=IMPACT_BAND_DEG, index=index))
    d = run.impacts[index]
    link = int(d.get("link", 1)) - 1
    t = run.series("t", link)
    e = np.degrees(np.abs(run.series("q_ref", link) - run.series("q_link", link)))
    at = float(d["at_s"])
    pre = (t >= at - PRE_IMPACT_S - 1e-12) & (t < at - 1e-12)
    rec["pre_impact_error_deg"] = float(e[pre].max()) if pre.any() else None
    rec.update(_pulse_response(run, d, link, pre))
    return rec


def _pulse_response(run: RunData, d: dict[str, Any], link: int, pre: np.ndarray) -> dict[str, Any]:
    """What the controller did while the pulse acted: the mean change of its voltage from the
    holding voltage before the impact, V, and the signed deviation q − q_ref at the pulse's
    end, deg. A change of the deviation's sign pushes the link the way the impact did (a
    positive voltage drives q up)."""
    t = run.series("t", link)
    at, dur = float(d["at_s"]), float(d.get("duration_s", 0.0))
    during = (t >= at - 1e-12) & (t < at + dur - 1e-12)
    if not during.any() or not pre.any():
        return {}
    v = run.series("voltage", link)
    dev = np.degrees(run.series("q_link", link) - run.series("q_ref", link))
    end = int(np.flatnonzero(during)[-1]) + 1
    if end >= t.size:
        return {}
    return {
        "pulse_voltage_change_V": float(v[during].mean() - v[pre].mean()),
        "pulse_end_deviation_deg": float(dev[end]),
    }


def _frf_analysis(run: RunData) -> dict[str, Any]:
    fr = frequency_response(run, settle_s=FRF_SETTLE_S)
    f, h = fr["frequencies_hz"], fr["response"]
    out: dict[str, Any] = {
        "frequencies_hz": [float(x) for x in f],
        "response": _pairs(h),
        "window_s": [float(x) for x in fr["window_s"]],
        "gains": chain_gains(run),
    }
    try:
        j = (run.meta or {})["params"]["joint"][0]
        out["K_over_D_Hz"] = float(j["stiffness"]) / float(j["damping"]) / (2 * np.pi)
    except (KeyError, IndexError, TypeError, ZeroDivisionError):
        pass
    try:
        lm = linear_model_response(run, f)
        pz = poles_zeros_hz(run)
    except ReportError as e:
        out["model_error"] = str(e)
        return out
    out["model_response"] = _pairs(lm)
    out["poles"] = _pairs(pz["poles"])
    out["zeros"] = _pairs(pz["zeros"])
    short = frequency_response(run, settle_s=FRF_SHORT_SETTLE_S)
    out["short_window_s"] = [float(x) for x in short["window_s"]]
    out["short_window_vs_model_dB"] = float(
        np.abs(20 * np.log10(np.abs(short["response"] / lm))).max()
    )
    return out


def analyse_run(run: RunData) -> dict[str, Any]:
    """The numbers the claims take from one run's arrays (JSON-ready): ``t10_s``, ``t50_s``,
    ``t90_s`` (times to 10/50/90 % of the step, None when never reached), ``voltage_turns``,
    ``impacts`` (per impact: :func:`fjr_mj.report.impact_recovery` plus
    ``pre_impact_error_deg``) and, for multisine runs, ``frf`` (measured response fitted from
    :data:`FRF_SETTLE_S`, the outer loop's gains, the linearised loop's response, poles and
    zeros, the fit from :data:`FRF_SHORT_SETTLE_S` against it, K/D). Empty without data."""
    out: dict[str, Any] = {}
    if not run.has_data:
        return out
    out["duration_s"] = run.duration_s
    if run.target_deg is not None:
        for f in (0.1, 0.5, 0.9):
            out[f"t{round(100 * f)}_s"] = time_to_fraction(run, f)
    out["voltage_turns"] = _turns(run)
    if run.impacts:
        imps = []
        for i in range(len(run.impacts)):
            try:
                imps.append(_impact(run, i))
            except ReportError as e:
                imps.append({"error": str(e)})
        out["impacts"] = imps
    loads = [d for d in (run.meta or {}).get("disturbances", []) if d.get("type") == "load"]
    if loads:
        out["loads"] = loads
    if run.reference.get("type") in ("multisine", "sine"):
        out["frf"] = _frf_analysis(run)
    return out


def write_analysis(run_dir: str | Path) -> Path:
    """Write ``run_dir/analysis.json``: :func:`analyse_run` of every run with an npz."""
    from fjr_mj.scenario import jsonable

    rs = load_runs(run_dir)
    runs = {r.id: analyse_run(r) for r in rs.runs if r.has_data}
    path = Path(run_dir) / ANALYSIS_FILE
    path.write_text(json.dumps(jsonable({"runs": runs}), indent=1) + "\n", encoding="utf-8")
    return path


def _an(run: RunData) -> dict[str, Any]:
    """The run's analysis: from analysis.json when the folder had one, else from its arrays."""
    if run.analysis is not None:
        return run.analysis
    if not run.has_data:
        raise _Missing(f"run {run.id}: no analysis.json entry and no npz")
    return analyse_run(run)


# --------------------------------------------------------------------------------------------
# The rules
# --------------------------------------------------------------------------------------------


def _claim_fig5_settling(rs: RunSet) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    parts, late = [], []
    for tg in (90.0, 120.0, 180.0):
        r = _run(rs, PROPOSAL, tg)
        st = m.add(f"settling_s@{tg:g}", _settling(r), r, bound=_duration(r))
        parts.append(f"{tg:g}°: {m.show(f'settling_s@{tg:g}')} s")
        if st > SETTLE_BY_S:
            late.append(f"{tg:g}°")
    text = f"{PROPOSAL} settling (2 %): " + ", ".join(parts)
    if not late:
        return m, text, HOLDS, f"every step settles within the 2 % band by {SETTLE_BY_S:g} s"
    if len(late) < 3:
        return m, text, PARTLY, f"settles by {SETTLE_BY_S:g} s except at {', '.join(late)}"
    return m, text, FAILS, f"no step settles by {SETTLE_BY_S:g} s"


def _claim_fig5_overshoot(rs: RunSet) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    p, c = _run(rs, PROPOSAL, 180.0), _run(rs, COMPARATOR, 180.0)
    op = m.put("overshoot_pct_proposal@180", _need(_metric(p, "overshoot_pct"), p), p)
    oc = m.put("overshoot_pct_comparator@180", _need(_metric(c, "overshoot_pct"), c), c)
    text = f"overshoot at 180°: {COMPARATOR} {fmt(oc)} %, {PROPOSAL} {fmt(op)} %"
    high = oc >= HIGH_OVERSHOOT_PCT
    higher = oc >= op + OVERSHOOT_MARGIN_PCT
    if high and higher:
        return m, text, HOLDS, (
            f"the comparator's overshoot is high (≥ {HIGH_OVERSHOOT_PCT:g} %) and "
            f"≥ {OVERSHOOT_MARGIN_PCT:g} points above the proposal's"
        )  # fmt: skip
    if high:
        return m, text, PARTLY, (
            f"high (≥ {HIGH_OVERSHOOT_PCT:g} %), but within {OVERSHOOT_MARGIN_PCT:g} points of "
            "the proposal's"
        )  # fmt: skip
    if higher:
        return m, text, PARTLY, (
            f"≥ {OVERSHOOT_MARGIN_PCT:g} points above the proposal's, but not high "
            f"(< {HIGH_OVERSHOOT_PCT:g} %)"
        )  # fmt: skip
    return m, text, FAILS, (
        f"not high (< {HIGH_OVERSHOOT_PCT:g} % of the step) and not {OVERSHOOT_MARGIN_PCT:g} "
        f"points above the proposal's ({fmt(oc - op)} points)"
    )  # fmt: skip


def _claim_fig5_lag(rs: RunSet) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    p, c = _run(rs, PROPOSAL, 90.0), _run(rs, COMPARATOR, 90.0)
    ap, ac = _an(p), _an(c)
    got = {}
    for frac in (10, 50, 90):
        for who, r, a in (("proposal", p, ap), ("comparator", c, ac)):
            got[(who, frac)] = m.add(f"t{frac}_s_{who}@90", a.get(f"t{frac}_s"), r,
                                     bound=_duration(r))  # fmt: skip
    m.add("settling_s_proposal@90", _settling(p), p, bound=_duration(p))
    m.add("settling_s_comparator@90", _settling(c), c, bound=_duration(c))
    text = (
        f"at 90°, time to 50 % / 90 % of the step: {COMPARATOR} "
        f"{m.show('t50_s_comparator@90')} / {m.show('t90_s_comparator@90')} s, {PROPOSAL} "
        f"{m.show('t50_s_proposal@90')} / {m.show('t90_s_proposal@90')} s; settling: "
        f"{COMPARATOR} {m.show('settling_s_comparator@90')} s, {PROPOSAL} "
        f"{m.show('settling_s_proposal@90')} s"
    )
    for f in (50, 90):
        if math.isinf(got[("comparator", f)]) and math.isinf(got[("proposal", f)]):
            raise _Missing(f"neither reaches {f} % of the 90° step within the run")
    late = {f: got[("comparator", f)] > got[("proposal", f)] + LAG_MARGIN_S for f in (50, 90)}
    if late[50] and late[90]:
        return m, text, HOLDS, "the comparator reaches 50 % and 90 % of the step later"
    if late[90]:
        return m, text, PARTLY, "the comparator reaches 90 % later, but 50 % no later"
    sc = m.values["settling_s_comparator@90"]
    sp = m.values["settling_s_proposal@90"]
    why = "no delay: the comparator reaches 90 % of the step first"
    if late[50]:
        why += " (it is later to 50 % only)"
    if sc > sp:
        why += "; it settles later through its overshoot and tail, not a delay"
    return m, text, FAILS, why


def _claim_fig6_error(rs: RunSet) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    vals = {}
    for tg in (90.0, 180.0):
        for who, lab in (("proposal", PROPOSAL), ("comparator", COMPARATOR)):
            r = _run(rs, lab, tg)
            vals[(who, tg)] = m.put(f"iae_rad_s_{who}@{tg:g}", _need(_metric(r, "iae_rad_s"), r), r)
    text = (
        f"IAE (rad s) at 180°: {COMPARATOR} {fmt(vals[('comparator', 180.0)])}, {PROPOSAL} "
        f"{fmt(vals[('proposal', 180.0)])}; at 90°: {COMPARATOR} "
        f"{fmt(vals[('comparator', 90.0)])}, {PROPOSAL} {fmt(vals[('proposal', 90.0)])}"
    )
    hi180 = _more(vals[("comparator", 180.0)], vals[("proposal", 180.0)])
    lo90 = _more(vals[("proposal", 90.0)], vals[("comparator", 90.0)])
    by = f"by more than {100 * COMPARE_REL:g} %"
    if hi180 and lo90:
        return m, text, HOLDS, f"larger error at 180°, smaller at 90° for the comparator ({by})"
    if hi180 or lo90:
        ok = "larger at 180°" if hi180 else "smaller at 90°"
        bad = "not smaller at 90°" if hi180 else "not larger at 180°"
        return m, text, PARTLY, f"the comparator's error is {ok} but {bad} ({by})"
    return m, text, FAILS, f"neither part of the claim ({by})"


def _claim_fig7_voltage(rs: RunSet) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    p, c = _run(rs, PROPOSAL, 180.0), _run(rs, COMPARATOR, 180.0)
    out = {}
    for who, r in (("proposal", p), ("comparator", c)):
        out[(who, "tv")] = m.put(f"voltage_tv_V_{who}@180", _need(_metric(r, "voltage_tv_V"), r), r)
        out[(who, "pk")] = m.put(
            f"peak_voltage_V_{who}@180", _need(_metric(r, "peak_voltage_V"), r), r
        )
        turns = _an(r).get("voltage_turns") if (r.analysis or r.has_data) else None
        if turns is not None:
            m.put(f"voltage_turns_{who}@180", float(turns), r)
    text = (
        f"at 180°: voltage TV {COMPARATOR} {fmt(out[('comparator', 'tv')])} V, {PROPOSAL} "
        f"{fmt(out[('proposal', 'tv')])} V; peak |V| {COMPARATOR} "
        f"{fmt(out[('comparator', 'pk')])} V, {PROPOSAL} {fmt(out[('proposal', 'pk')])} V"
    )
    if "voltage_turns_comparator@180" in m.values and "voltage_turns_proposal@180" in m.values:
        text += (
            f"; direction reversals {COMPARATOR} {fmt(m.values['voltage_turns_comparator@180'])}"
            f", {PROPOSAL} {fmt(m.values['voltage_turns_proposal@180'])}"
        )
    pk_c, pk_p = out[("comparator", "pk")], out[("proposal", "pk")]
    equal_pk = not _more(pk_c, pk_p) and not _more(pk_p, pk_c)
    more_tv = _more(out[("comparator", "tv")], out[("proposal", "tv")])
    more_pk = _more(pk_c, pk_p)
    if more_tv and more_pk:
        return m, text, HOLDS, "the comparator's voltage varies more and peaks higher"
    if more_tv or more_pk:
        if more_tv:
            why = "peaks no higher" if not equal_pk else "peaks the same (within 5 %)"
            return m, text, PARTLY, f"the comparator's voltage varies more but {why}"
        return m, text, PARTLY, "the comparator's voltage peaks higher but varies less"
    if equal_pk:
        return m, text, FAILS, (
            "the comparator's voltage varies no more than the proposal's; the peaks are equal "
            f"(within {100 * COMPARE_REL:g} %)"
        )  # fmt: skip
    if _more(out[("proposal", "tv")], out[("comparator", "tv")]):
        return m, text, FAILS, "the opposite: the proposal's voltage varies more and peaks higher"
    return m, text, FAILS, "the comparator's voltage varies no more and peaks lower"


def _recovery(m: _Measure, rs: RunSet, tg: float) -> float:
    r = _run(rs, PROPOSAL, tg)
    imps = _an(r).get("impacts") or []
    if not imps:
        raise _Missing(f"run {r.id}: no impact within the run")
    if "error" in imps[0]:
        raise _Missing(str(imps[0]["error"]))
    rec = imps[0]
    pre = rec.get("pre_impact_error_deg")
    if pre is not None:
        m.put(f"pre_impact_error_deg@{tg:g}", pre, r)
        if pre > SETTLED_DEG:
            raise _Missing(
                f"run {r.id}: the loop had not settled when the impact hit (|q - q_ref| up to "
                f"{fmt(pre)}° in the {PRE_IMPACT_S:g} s before it; at most {SETTLED_DEG:g}°)"
            )
    m.put(f"impact_peak_deviation_deg@{tg:g}", rec["peak_deviation_deg"], r)
    name = f"impact_recovery_s@{tg:g}"
    return m.add(name, rec["recovery_s"] if rec["recovered"] else None, r, bound=rec["recovery_s"])


def _pre_text(m: _Measure, tgs: Sequence[float]) -> str:
    pre = [m.values[f"pre_impact_error_deg@{tg:g}"] for tg in tgs
           if f"pre_impact_error_deg@{tg:g}" in m.values]  # fmt: skip
    if not pre:
        return ""
    return f"; error before the impact at most {fmt(max(pre))}°"


def _claim_fig8_fast(rs: RunSet) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    recs = {tg: _recovery(m, rs, tg) for tg in (60.0, 90.0)}
    text = f"{PROPOSAL} back within {IMPACT_BAND_DEG:g}° after the impact: " + ", ".join(
        f"{tg:g}°: {m.show(f'impact_recovery_s@{tg:g}')} s (peak "
        f"{fmt(m.values[f'impact_peak_deviation_deg@{tg:g}'])}°)"
        for tg in recs
    )
    text += _pre_text(m, list(recs))
    slow = [f"{tg:g}°" for tg, v in recs.items() if v >= SETTLE_BY_S]
    if not slow:
        return m, text, HOLDS, f"both recover within {SETTLE_BY_S:g} s"
    if len(slow) == 1:
        return m, text, PARTLY, f"not within {SETTLE_BY_S:g} s at {slow[0]}"
    return m, text, FAILS, f"neither recovers within {SETTLE_BY_S:g} s"


def _pulse_text(rs: RunSet, m: _Measure) -> str:
    """Why the upright recovers late: what the proposal's voltage did during the pulse, and
    the other controllers' recovery from the same impact at 180°."""
    out = ""
    r = _run(rs, PROPOSAL, 180.0)
    rec = (_an(r).get("impacts") or [{}])[0]
    dv, dev = rec.get("pulse_voltage_change_V"), rec.get("pulse_end_deviation_deg")
    if dv is not None and dev is not None:
        m.put("pulse_voltage_change_V@180", dv, r)
        m.put("pulse_end_deviation_deg@180", dev, r)
        peak = m.values["impact_peak_deviation_deg@180"]
        how = ("with the impact (the same sign as the deviation)" if dv * dev > 0
               else "against the impact")  # fmt: skip
        out += (
            f"; during the pulse its voltage moves {fmt(dv)} V, {how}, and the deviation "
            f"grows from {fmt(abs(dev))}° at the pulse's end to {fmt(peak)}°"
        )
    others = []
    for lab in sorted({x.controller for x in rs.runs} - {PROPOSAL}):
        try:
            o = _run(rs, lab, 180.0)
            imp = (_an(o).get("impacts") or [{}])[0]
        except _Missing:
            continue
        if "recovery_s" in imp:
            m.add(f"impact_recovery_s_{lab}@180", imp["recovery_s"] if imp["recovered"]
                      else None, o, bound=imp["recovery_s"])  # fmt: skip
            others.append(f"`{lab}` {m.show(f'impact_recovery_s_{lab}@180')} s")
    if others:
        out += "; the same impact at 180° is recovered by " + ", ".join(others)
    return out


def _claim_fig8_slow(rs: RunSet) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    recs = {tg: _recovery(m, rs, tg) for tg in (60.0, 90.0, 180.0)}
    text = (
        f"{PROPOSAL} recovery at 180°: {m.show('impact_recovery_s@180')} s (peak "
        f"{fmt(m.values['impact_peak_deviation_deg@180'])}°), against "
        f"{m.show('impact_recovery_s@60')} s at 60° and {m.show('impact_recovery_s@90')} s at 90°"
    ) + _pre_text(m, list(recs))
    text += _pulse_text(rs, m)
    r180 = recs[180.0]
    if r180 >= SETTLE_BY_S:
        return m, text, HOLDS, f"the upright takes {SETTLE_BY_S:g} s or more to recover"
    if r180 > max(recs[60.0], recs[90.0]):
        return (
            m,
            text,
            PARTLY,
            (f"recovery at 180° is the slowest of the three but under {SETTLE_BY_S:g} s"),
        )
    return m, text, FAILS, "the upright recovers no slower than 60° and 90°"


def _frf(m: _Measure, rs: RunSet, mode: str) -> dict[str, Any]:
    label = FRF_LABELS[mode]
    r = _run(rs, label)
    a = _an(r).get("frf")
    if not a:
        raise _Missing(f"run {r.id}: no frequency-response analysis")
    g = a.get("gains")
    if g is None:
        raise _Missing(f"run {r.id}: its controller reports no outer-loop gains")
    f = np.asarray(a["frequencies_hz"], dtype=float)
    h = _complex(a["response"])
    th = chain_theory(g, f)
    dev = h / th
    db, deg = 20 * np.log10(np.abs(dev)), np.degrees(np.angle(dev))
    k = int(np.argmax(np.abs(db)))
    band = (f >= FRF_BAND_HZ[0]) & (f <= FRF_BAND_HZ[1])
    m.put(f"{mode}_max_dev_from_theory_dB", float(np.abs(db).max()), r)
    m.put(f"{mode}_max_dev_from_theory_at_Hz", float(f[k]))
    m.put(f"{mode}_max_dev_from_theory_deg", float(np.abs(deg).max()))
    m.put(f"{mode}_band_dev_from_theory_dB", float(np.abs(db[band]).max()) if band.any() else 0.0)
    m.put(f"{mode}_band_dev_from_theory_deg", float(np.abs(deg[band]).max()) if band.any() else 0.0)
    m.put(f"{mode}_fit_from_s", float(a["window_s"][0]))
    out: dict[str, Any] = {"run": r, "analysis": a}
    if "model_error" in a:
        out["model_error"] = a["model_error"]
        return out
    lm = _complex(a["model_response"])
    m.put(f"{mode}_measured_vs_model_dB", float(np.abs(20 * np.log10(np.abs(h / lm))).max()))
    if "short_window_vs_model_dB" in a:
        m.put(f"{mode}_measured_vs_model_dB_fit_from_{FRF_SHORT_SETTLE_S:g}s",
              float(a["short_window_vs_model_dB"]))  # fmt: skip
    poles, zeros = _complex(a["poles"]), _complex(a["zeros"])
    designed = np.roots([1.0, *reversed(g)])
    near = lambda p: np.min(np.abs(designed - p)) <= POLE_MATCH_REL * max(abs(p), 1e-9)  # noqa: E731
    extra_p = [p for p in poles if not near(p)]
    kept = len(poles) - len(extra_p)
    hz = lambda z: abs(z) / (2 * np.pi)  # noqa: E731
    in_band = lambda zs: [hz(z) for z in zs if FRF_BAND_HZ[0] <= hz(z) <= FRF_BAND_HZ[1]]  # noqa: E731
    out["extra_poles_hz"] = sorted(in_band(extra_p))
    out["zeros_hz"] = sorted(in_band(zeros))
    out["all_extra_poles"] = len(extra_p)
    out["all_zeros"] = len(zeros)
    out["designed"] = designed
    out["designed_kept"] = kept
    out["poles"] = sorted(poles, key=abs)
    m.put(f"{mode}_model_designed_poles_kept", float(kept))
    m.put(f"{mode}_model_extra_poles_in_band", float(len(out["extra_poles_hz"])))
    m.put(f"{mode}_model_zeros_in_band", float(len(out["zeros_hz"])))
    for i, v in enumerate(out["extra_poles_hz"]):
        m.put(f"{mode}_model_extra_pole{i + 1}_Hz", v)
    for i, v in enumerate(out["zeros_hz"]):
        m.put(f"{mode}_model_zero{i + 1}_Hz", v)
    if "K_over_D_Hz" in a:
        m.put(f"{mode}_K_over_D_Hz", float(a["K_over_D_Hz"]))
    return out


def _pole_text(p: complex) -> str:
    f = abs(p) / (2 * np.pi)
    if abs(p.imag) <= 1e-9 * max(abs(p), 1.0):
        return f"{fmt(f)} Hz (real)"
    return f"{fmt(f)} Hz (pair, ζ {fmt(-p.real / abs(p))})"


def _poles_text(poles: Sequence[complex]) -> str:
    out, seen = [], []
    for p in poles:
        if p.imag < -1e-12 and any(abs(q - p.conjugate()) < 1e-9 * max(abs(p), 1) for q in seen):
            continue
        seen.append(p)
        out.append(_pole_text(p))
    return ", ".join(out) or "none"


def _frf_text(m: _Measure, mode: str, out: dict[str, Any]) -> str:
    v = m.values
    s = (
        f"{FRF_LABELS[mode]}: measured (fit from {fmt(v[f'{mode}_fit_from_s'])} s) vs "
        f"four-repeated-pole theory up to {fmt(v[f'{mode}_max_dev_from_theory_dB'])} dB (at "
        f"{fmt(v[f'{mode}_max_dev_from_theory_at_Hz'])} Hz) / "
        f"{fmt(v[f'{mode}_max_dev_from_theory_deg'])}°"
    )
    if "model_error" in out:
        return s + f"; linearised loop unavailable ({out['model_error']})"
    hz = lambda xs: ", ".join(f"{fmt(x)} Hz" for x in xs) or "none"  # noqa: E731
    d = out["designed"]
    s += (
        f"; linearised loop (python-control; matches the measurement within "
        f"{fmt(v[f'{mode}_measured_vs_model_dB'])} dB) keeps {out['designed_kept']} of the "
        f"{len(d)} designed poles ({fmt(float(np.mean(d.real)))} rad/s, "
        f"{fmt(float(np.mean(np.abs(d))) / (2 * np.pi))} Hz); its poles: "
        f"{_poles_text(out['poles'])}; zeros in {FRF_BAND_HZ[0]:g}–{FRF_BAND_HZ[1]:g} Hz: "
        f"{hz(out['zeros_hz'])}"
    )
    return s


def _kd_note(m: _Measure, out: dict[str, Any], mode: str) -> str:
    """', its zero sits at K/D = … Hz (...)' when a zero sits there."""
    kd = m.values.get(f"{mode}_K_over_D_Hz")
    if kd is None:
        return ""
    if any(abs(z - kd) <= POLE_MATCH_REL * kd for z in out.get("zeros_hz", [])):
        return f"; its zero sits at K/D = {fmt(kd)} Hz (the joint spring/damper corner)"
    return ""


def _claim_fig9_paper(rs: RunSet) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    out = _frf(m, rs, "paper")
    text = _frf_text(m, "paper", out)
    v = m.values
    deviates = (
        v["paper_band_dev_from_theory_dB"] > FRF_DEV_DB
        or v["paper_band_dev_from_theory_deg"] > FRF_DEV_DEG
    )
    if "model_error" in out:
        return m, text, PARTLY if deviates else FAILS, "no linear model to locate poles/zeros"
    features = bool(out["extra_poles_hz"] or out["zeros_hz"])
    kept = out["designed_kept"] >= len(out["designed"])
    if deviates and features and kept:
        return m, text, HOLDS, (
            "the measured response leaves the four-pole theory in the band, and the linearised "
            "loop has the four designed poles and poles/zeros in the band besides"
            + _kd_note(m, out, "paper")
        )  # fmt: skip
    if deviates and features:
        return m, text, PARTLY, (
            "the response leaves the four-pole theory, with poles near 0.3 Hz and a zero in the "
            "band as the paper says" + _kd_note(m, out, "paper") + "; but not besides the four "
            f"repeated poles: the paper-linearized loop keeps {out['designed_kept']} of them"
        )  # fmt: skip
    if deviates or features:
        return m, text, PARTLY, "only one of: a deviation in the band, poles/zeros in the band"
    return m, text, FAILS, "the measured response follows the four-pole theory"


def _claim_fig9_exact(rs: RunSet) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    out = _frf(m, rs, "exact")
    text = _frf_text(m, "exact", out)
    v = m.values
    deviates = (
        v["exact_max_dev_from_theory_dB"] > FRF_DEV_DB
        or v["exact_max_dev_from_theory_deg"] > FRF_DEV_DEG
    )
    if "model_error" in out:
        return m, text, FAILS if deviates else HOLDS, "no linear model to locate poles/zeros"
    if not deviates and not out["all_extra_poles"]:
        return m, text, HOLDS, "q follows the four-pole theory"
    if not out["all_extra_poles"]:
        return (
            m,
            text,
            PARTLY,
            (
                "the loop's poles are exactly the designed four, but q_ref → q has zeros"
                + _kd_note(m, out, "exact")
                + ": the exact linearization makes its flat output y = q + a q' + b θ (not q) "
                "follow the theory"
            ),
        )
    return m, text, FAILS, "the loop has poles besides the designed four"


def _residual(run: RunData) -> tuple[float | None, float | None]:
    """(max |e| deg, max |ė| deg/s) over the run's last window (metrics ``residual_max_deg``,
    ``residual_rate_deg_s``); from the arrays when the summary predates those metrics."""
    res, rate = _metric(run, "residual_max_deg"), _metric(run, "residual_rate_deg_s")
    if res is not None and rate is not None:
        return res, rate
    if not run.has_data or run.status != "completed":
        return None, None
    t = run.series("t")
    e = np.degrees(run.series("q_ref") - run.series("q_link"))
    w = t > t[-1] - RESIDUAL_WINDOW_S
    if np.count_nonzero(w) < 2:
        return None, None
    return float(np.abs(e[w]).max()), float(np.abs(np.diff(e[w]) / np.diff(t[w])).max())


def _settled(run: RunData) -> bool:
    """The run held the 2 % band over its last window (metric ``settled``); for a summary that
    predates it, that it has a settling time."""
    v = (run.metrics or {}).get("settled")
    if v is not None:
        return bool(v) and run.status == "completed"
    return _settling(run) is not None


def _robust_counts(m: _Measure, runs: Sequence[RunData]) -> dict[str, Any]:
    """Counts and windowed residuals of the robustness runs (into ``m``)."""
    bounded = [r for r in runs if r.status == "completed"]
    settled = [r for r in bounded if _settled(r)]
    m.put("runs", float(len(runs)))
    m.put("bounded", float(len(bounded)))
    m.put("settled", float(len(settled)))
    m.ids.extend(r.id for r in runs)
    worst_st = max((_settling(r) or math.inf) for r in runs)
    m.add("worst_settling_s", None if math.isinf(worst_st) else worst_st, runs[0],
          bound=max(_duration(r) for r in runs))  # fmt: skip
    left = [(r, *_residual(r)) for r in bounded if not _settled(r)]
    left = [x for x in left if x[1] is not None]
    moving = [x for x in left if x[2] > MOVING_DEG_S]
    steady = [x for x in left if x[2] <= MOVING_DEG_S]
    m.put("still_moving", float(len(moving)))
    m.put("steady_error", float(len(steady)))
    res = [x for x in (_residual(r)[0] for r in bounded) if x is not None]
    if res:
        m.put("worst_residual_max_deg", max(res))
    if moving:
        m.put("worst_residual_rate_deg_s", max(x[2] for x in moving))
    if steady:
        m.put("worst_steady_error_deg", max(x[1] for x in steady))
    os_v = [x for x in (_metric(r, "overshoot_pct") for r in bounded) if x is not None]
    if os_v:
        m.put("worst_overshoot_pct", max(os_v))
    return {"bounded": bounded, "settled": settled, "moving": moving, "steady": steady,
            "res": res}  # fmt: skip


def _where(rs: RunSet, r: RunData) -> str:
    who = f"sample {r.mc_sample}" if r.mc_sample is not None else (rs.sweep_label(r) or r.id)
    return f"{who}, {r.target_deg:g}°"


def _robust(rs: RunSet, name: str) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    runs = [r for r in rs.runs if r.controller == PROPOSAL]
    if not runs:
        raise _Missing(f"no run of {PROPOSAL!r}")
    failed = [r for r in runs if r.status == "failed" or r.metrics is None]
    if failed:
        raise _Missing(f"run {failed[0].id} failed: {failed[0].reason}")
    c = _robust_counts(m, runs)
    n = len(runs)
    b_ci = clopper_pearson(len(c["bounded"]), n)
    s_ci = clopper_pearson(len(c["settled"]), n)
    text = (
        f"{PROPOSAL} over {name}: bounded {b_ci.text()}, settle (2 %) within the run "
        f"{s_ci.text()}; worst settling {m.show('worst_settling_s')} s"
    )
    if c["res"]:
        text += (f", worst |error| over the last {RESIDUAL_WINDOW_S:g} s "
                 f"{fmt(max(c['res']))}°")  # fmt: skip
    if c["moving"]:
        r, res, rate = max(c["moving"], key=lambda x: x[1])
        text += (f"; {len(c['moving'])} still moving at the end (faster than "
                 f"{MOVING_DEG_S:g} °/s), the largest {fmt(res)}° at {fmt(rate)} °/s "
                 f"({_where(rs, r)})")  # fmt: skip
    if c["steady"]:
        r, res, _ = max(c["steady"], key=lambda x: x[1])
        text += f"; {len(c['steady'])} hold a steady error, up to {fmt(res)}° ({_where(rs, r)})"
    if "worst_overshoot_pct" in m.values:
        text += f", worst overshoot {fmt(m.values['worst_overshoot_pct'])} %"
    if len(c["bounded"]) < n:
        return m, text, FAILS, f"{n - len(c['bounded'])} run(s) diverged"
    if len(c["settled"]) < n:
        parts = []
        if c["moving"]:
            parts.append(f"{len(c['moving'])} run(s) still converge at the run's end")
        if c["steady"]:
            parts.append(f"{len(c['steady'])} keep a steady error")
        if not parts:  # a summary without the windowed metrics and no arrays to read them from
            parts.append(f"{n - len(c['settled'])} run(s) end outside it")
        return m, text, PARTLY, (
            "stable at every point (the paper's 'guarantee the system stability'), but not "
            "every run reaches the 2 % band within the run: " + ", ".join(parts)
        )  # fmt: skip
    return m, text, HOLDS, "every point stays bounded and settles within the run"


def _claim_load(rs: RunSet) -> tuple[_Measure, str, str, str]:
    """Every law with an integral removes the scenario's constant load at each set-point:
    max |e| over the run's last window within LOAD_REMOVED_DEG and no longer moving."""
    m = _Measure()
    parts, removed, kept = [], [], []
    for lab in rs.controllers():
        for r in rs.select(controller=lab):
            if r.status != "completed" or r.metrics is None:
                kept.append(f"`{lab}` at {r.target_deg:g}° ({r.status})")
                continue
            res, rate = _residual(r)
            if res is None or rate is None:
                raise _Missing(f"run {r.id}: no windowed residual")
            tg = f"{r.target_deg:g}"
            m.put(f"residual_max_deg_{lab}@{tg}", res, r)
            m.put(f"residual_rate_deg_s_{lab}@{tg}", rate, r)
            ok = res <= LOAD_REMOVED_DEG and rate <= MOVING_DEG_S
            how = f" (still moving, {fmt(rate)} °/s)" if rate > MOVING_DEG_S else ""
            (removed if ok else kept).append(f"`{lab}` at {tg}°" + ("" if ok else how))
            parts.append(f"`{lab}` {tg}°: {fmt(res)}°")
    load = next((float(d["torque_Nm"]) for r in rs.runs if r.analysis is not None or r.has_data
                 for d in _an(r).get("loads", ())), None)  # fmt: skip
    if load is not None:
        m.put("load_Nm", load)
    text = (f"max |error| over the run's last window under a constant "
            f"{fmt(load) if load is not None else '?'} N m load: " + ", ".join(parts))
    if not kept:
        return m, text, HOLDS, "every law with an integral removes it at every set-point"
    if removed:
        return m, text, PARTLY, "removed by " + ", ".join(removed) + "; not by " + ", ".join(kept)
    return m, text, FAILS, "no law removes it: " + ", ".join(kept)


def _duration(r: RunData) -> float:
    """The run's length: from its arrays, else from its analysis.json entry (0 if unknown)."""
    if r.has_data:
        return r.duration_s
    return float((r.analysis or {}).get("duration_s") or 0.0)


_Evaluator = Callable[[RunSet], tuple[_Measure, str, str, str]]

#: The rules' thresholds by name, for :func:`fjr_mj.sensitivity.flips_for`.
_RULE_CONSTANTS: dict[str, float] = {
    "SETTLE_BY_S": SETTLE_BY_S, "HIGH_OVERSHOOT_PCT": HIGH_OVERSHOOT_PCT,
    "OVERSHOOT_MARGIN_PCT": OVERSHOOT_MARGIN_PCT, "LAG_MARGIN_S": LAG_MARGIN_S,
    "COMPARE_REL": COMPARE_REL, "FRF_DEV_DB": FRF_DEV_DB, "FRF_DEV_DEG": FRF_DEV_DEG,
}  # fmt: skip

#: (key, figure, claim, scenario folder of the paper's setting, evaluator)
CLAIMS: tuple[tuple[str, str, str, str, _Evaluator], ...] = (
    ("fig5_settling", "Fig. 5", "the proposal settles by t = 5 s at 90°, 120°, 180°",
     "fig05_07_steps", _claim_fig5_settling),
    ("fig5_overshoot", "Fig. 5", "the comparator has a high overshoot at 180°",
     "fig05_07_steps", _claim_fig5_overshoot),
    ("fig5_lag", "Fig. 5", "the comparator lags (delay) at 90°", "fig05_07_steps",
     _claim_fig5_lag),
    ("fig6_error", "Fig. 6", "the comparator's tracking error is larger at 180°, smaller at 90°",
     "fig05_07_steps", _claim_fig6_error),
    ("fig7_voltage", "Fig. 7",
     "at 180° the comparator's voltage alternates more, with larger positive/negative peaks",
     "fig05_07_steps", _claim_fig7_voltage),
    ("fig8_fast", "Fig. 8", "impacts are compensated in less than 5 s at 60° and 90°",
     "fig08_impacts", _claim_fig8_fast),
    ("fig8_slow", "Fig. 8", "at 180° the impact's effect lasts a long time", "fig08_impacts",
     _claim_fig8_slow),
    ("fig9_paper", "Fig. 9", "paper linearization: besides the four repeated poles, poles and "
     "zeros around 0.3 Hz and 0.45 Hz", "fig09_frequency_response", _claim_fig9_paper),
    ("fig9_exact", "Fig. 9", "exact linearization (theory): four repeated poles only",
     "fig09_frequency_response", _claim_fig9_exact),
    ("fig10_mass", "Fig. 10", "robust to m·l ± 50 % (steps 90°, 160°)", "fig10_mass",
     lambda rs: _robust(rs, "link mass ×0.5/×1/×1.5")),
    ("fig11_motor_inertia", "Fig. 11", "robust to J ± 20 % (steps 90°, 150°)",
     "fig11_motor_inertia", lambda rs: _robust(rs, "motor inertia ×0.8/×1/×1.2")),
    ("fig12_stiffness", "Fig. 12", "robust to K ± 20 % (several steps)", "fig12_stiffness",
     lambda rs: _robust(rs, "joint stiffness ×0.8/×1/×1.2")),
    ("mc_tolerances", "added", "(not in the paper) robust to every Tables I–II tolerance at once",
     "monte_carlo_tolerances", lambda rs: _robust(rs, "the Monte Carlo samples")),
    ("load_removed", "added", "(not in the paper) a constant load the 24 V drive can hold "
     "(2 N m) is removed by every law with an integral", "load_rejection", _claim_load),
)  # fmt: skip

#: The scenario folders each claim is judged on (default: its own one only).
CLAIM_SETTINGS: dict[str, tuple[str, ...]] = {
    key: STEP_SETTINGS
    for key in ("fig5_settling", "fig5_overshoot", "fig5_lag", "fig6_error", "fig7_voltage")
}
#: The studies whose figure says how each claim moves with a controller setting.
CLAIM_STUDIES: dict[str, tuple[str, ...]] = {
    "fig5_settling": ("integrator_tradeoff", "gamma_study"),
    "fig5_overshoot": ("integrator_tradeoff",),
    "load_removed": ("load_size",),
    "fig10_mass": ("integrator_tradeoff", "gamma_study"),
    "fig11_motor_inertia": ("integrator_tradeoff", "gamma_study"),
    "fig12_stiffness": ("integrator_tradeoff", "gamma_study"),
    "mc_tolerances": ("integrator_tradeoff", "gamma_study"),
}
#: Settings a claim depends on that no run varies (said in its ``depends``).
CLAIM_NOTES: dict[str, str] = {
    "fig8_fast": "the impact, which the paper does not size: 3 N m for 50 ms on a loop at rest "
    "at its set-point (a larger or longer pulse recovers later)",
    "fig8_slow": "the impact, which the paper does not size: 3 N m for 50 ms on a loop at rest "
    "at its set-point (a larger or longer pulse recovers later)",
    "fig10_mass": "m·l ± 50 % realised as link.mass ×0.5/×1.5 (the inertia I kept)",
}


def _folder_error(root: Path, folder: str) -> str | None:
    """The recorded reason a folder was not run (a calibration that failed), if any."""
    try:
        mode = json.loads((root / folder / "reproduce.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    err = mode.get("error")
    return str(err) if err else None


def _setting_label(rs: RunSet) -> str:
    """What a step scenario's runs were run with, read from its summary: calibration records
    and a voltage limit among the overrides."""
    parts = []
    cal = next((r.calibration for r in rs.runs if r.calibration), None)
    if cal is not None:
        on = (cal.get("on") or {}).get("reference") or {}
        tg = on.get("target_deg")
        tg = tg[0] if isinstance(tg, list) and tg else tg
        unit = {"peak_voltage_V": "V", "voltage_tv_V": "V", "voltage_energy_V2s": "V² s"}.get(
            cal.get("metric"), ""
        )
        parts.append(
            f"matched effort ({cal.get('metric')} {fmt(float(cal['target']))} {unit} at "
            f"{fmt(float(tg))}°)"
            if tg is not None
            else f"matched effort ({cal.get('metric')} {fmt(float(cal['target']))} {unit})"
        )
    lim = None
    for r in rs.runs:
        v = ((r.overrides or {}).get("set") or {}).get("motor.voltage_limit")
        if v is not None:
            lim = float(v)
            break
    parts.append(f"{fmt(lim)} V drive (saturation on)" if lim is not None else "no voltage limit")
    if cal is None:
        parts.insert(0, "defaults")
    return ", ".join(parts)


def _as_run(rs: RunSet, labels: Sequence[str]) -> str:
    """``fl_hinf r = 0.001, gamma = 20, ...; nl_hinf r = 0.1, ...`` from the runs' settings."""
    out = []
    for lab in labels:
        run = next((r for r in rs.runs if r.controller == lab), None)
        if run is None:
            continue
        items = []
        for k in SHOWN_SETTINGS:
            # the band matters only to the integral mode that uses it
            if k == "integral_band_deg" and run.settings.get("integral", "band") != "band":
                continue
            if k in run.settings and run.settings[k] is not None:
                v = run.settings[k]
                v = v[0] if isinstance(v, list) and len(v) == 1 else v
                items.append(f"{k} = {fmt(float(v)) if isinstance(v, (int, float)) else v}")
        if "outer" in run.settings and isinstance(run.settings["outer"], dict):
            o = run.settings["outer"]
            poles = o.get("poles")
            items.append(f"outer {o.get('type')}" + (f" {poles}" if poles else " (default)"))
        if items:
            out.append(f"{lab} " + ", ".join(items))
    return "; ".join(out)


def _study_status(root: Path) -> dict[str, dict[str, Any]]:
    """studies/<name>.json of a reproduction folder, by name (missing: NOT MEASURED)."""
    out = {}
    for name, _, _, _ in STUDIES:
        path = root / "studies" / f"{name}.json"
        try:
            out[name] = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            out[name] = {"study": name, "status": f"{NOT_MEASURED}: not run into this folder"}
    return out


def _depends(key: str, entries: Sequence[dict[str, Any]], primary: RunSet | None,
             studies: dict[str, dict[str, Any]]) -> str:  # fmt: skip
    """What a verdict depends on and how it moves, as sentences (no final full stop)."""
    parts: list[str] = []
    if len(entries) > 1:
        verdicts = [e["verdict"] for e in entries]
        if len(set(verdicts)) > 1:
            parts.append("; ".join(f"{e['verdict']} at {e['setting']}" for e in entries))
        elif len({e["reason"] for e in entries}) > 1:
            parts.append(
                f"{verdicts[0]} under every setting run, for different reasons: "
                + "; ".join(f"at {e['setting']}, {e['reason']}" for e in entries)
            )
        else:
            parts.append(
                f"{verdicts[0]} under every setting run: "
                + "; ".join(e["setting"] for e in entries)
            )
    elif entries:
        parts.append(f"{entries[0]['verdict']} at {entries[0]['setting']}")
    if key in CLAIM_NOTES:
        parts.append("It depends on " + CLAIM_NOTES[key])
    if key.startswith("fig9") and entries and entries[0]["measured"]:
        mode = "paper" if key == "fig9_paper" else "exact"
        v = entries[0]["measured"]
        long_db = v.get(f"{mode}_measured_vs_model_dB")
        short_db = v.get(f"{mode}_measured_vs_model_dB_fit_from_{FRF_SHORT_SETTLE_S:g}s")
        if long_db is not None and short_db is not None:
            parts.append(
                f"It depends on the fit window: from {fmt(v[f'{mode}_fit_from_s'])} s the "
                f"measurement and the linearised loop agree within {fmt(long_db)} dB, from "
                f"{FRF_SHORT_SETTLE_S:g} s within {fmt(short_db)} dB (the start's transient)"
            )
    if primary is not None:
        labels = list(FRF_LABELS.values()) if key.startswith("fig9") else [PROPOSAL, COMPARATOR]
        as_run = _as_run(primary, labels)
        if as_run:
            parts.append(f"Measured with {as_run}")
    for name in CLAIM_STUDIES.get(key, ()):
        what = next(w for n, _, _, w in STUDIES if n == name)
        st = studies.get(name, {})
        status = str(st.get("status", NOT_MEASURED))
        if status.startswith("measured"):
            parts.append(f"How it moves with {what}: the study {name} (figures/{name}.png, rows "
                         f"in studies/{name}.json)")  # fmt: skip
        else:
            parts.append(f"How it moves with {what}: {status}")
    return ". ".join(parts)


def _evaluate(fn: _Evaluator, rs: RunSet | str) -> dict[str, Any]:
    if isinstance(rs, str):
        return {"verdict": NOT_MEASURED, "reason": rs, "text": "", "run_ids": [],
                "measured": {}, "lower_bounds": []}  # fmt: skip
    try:
        m, shown, verdict, reason = fn(rs)
    except _Missing as e:
        return {"verdict": NOT_MEASURED, "reason": str(e), "text": "", "run_ids": [],
                "measured": {}, "lower_bounds": []}  # fmt: skip
    return {"verdict": verdict, "reason": reason, "text": shown, "run_ids": list(m.ids),
            "measured": dict(m.values), "lower_bounds": list(m.lower)}  # fmt: skip


def evaluate_claims(runs_root: str | Path) -> list[Claim]:
    """Evaluate every claim from the run folders under ``runs_root`` alone
    (``<scenario>/summary.json``, its ``analysis.json`` and, where there is no analysis.json,
    its npz files), under each setting in :data:`CLAIM_SETTINGS`.

    A claim whose scenario folder, run or data is missing is NOT MEASURED with the reason.
    """
    root = Path(runs_root)
    studies = _study_status(root.parent)
    sets: dict[str, RunSet | str] = {}

    def get(folder: str) -> RunSet | str:
        if folder not in sets:
            err = _folder_error(root, folder)
            try:
                sets[folder] = load_runs(root / folder) if err is None else f"not run: {err}"
            except ReportError as e:
                sets[folder] = str(e)
        return sets[folder]

    rows = []
    for key, fig, text, scn, fn in CLAIMS:
        entries = []
        for folder in CLAIM_SETTINGS.get(key, (scn,)):
            rs = get(folder)
            e = _evaluate(fn, rs)
            label = _setting_label(rs) if isinstance(rs, RunSet) else "not run"
            entries.append({"scenario": folder, "setting": label, **e})
        own = entries[0]
        flips = tuple(flips_for(key, own["measured"], own["verdict"], _RULE_CONSTANTS))
        if key == "fig7_voltage" and own["measured"]:
            front = load_fronts(root).get("fronts_steps")
            if front is not None:
                flips += tuple(effort_matched_flips(front, rel=COMPARE_REL,
                                                    reported=own["verdict"]))
        if key == "load_removed" and "load_Nm" in own["measured"]:
            flips += tuple(load_flips(studies.get("load_size", {}).get("rows") or [],
                                      used_nm=own["measured"]["load_Nm"]))
        if key.startswith("fig8") and own["measured"]:
            flips += tuple(pulse_flips(
                key, studies.get("impact_size", {}).get("rows") or [], controller=PROPOSAL,
                used_nm=IMPACT_NM, deadline_s=SETTLE_BY_S, reported=own["verdict"]))  # fmt: skip
        edges = knife_edge(flips)
        if edges:
            own["reason"] += "; a knife edge: it flips " + "; ".join(edges)
        primary = get(scn)
        rows.append(
            Claim(
                key, fig, text, scn, tuple(own["run_ids"]), dict(own["measured"]),
                tuple(own["lower_bounds"]), own["text"], own["verdict"], own["reason"],
                settings=tuple(entries),
                depends=_depends(key, entries, primary if isinstance(primary, RunSet) else None,
                                 studies),
                flips=flips,
            )
        )  # fmt: skip
    return rows


# --------------------------------------------------------------------------------------------
# Studies (fjr_mj.studies, when present)
# --------------------------------------------------------------------------------------------


def _call(fn: Callable[..., Any], **kw: Any) -> Any:
    """Call ``fn`` with those of ``kw`` its signature accepts."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return fn()
    if any(p.kind == p.VAR_KEYWORD for p in params.values()):
        return fn(**kw)
    return fn(**{k: v for k, v in kw.items() if k in params})


def run_studies(
    out_dir: str | Path,
    names: Sequence[str] | None = None,
    *,
    quick: bool = False,
    workers: int | None = None,
    log: Callable[[str], None] | None = None,
) -> dict[str, str]:
    """Run the studies of :mod:`fjr_mj.studies` (``integrator_tradeoff``, ``gamma_study``)
    into ``out_dir/studies/<name>.json`` (``{"study", "status", "rows"}``) and their figures
    into ``out_dir/figures/<name>.png``.

    A study that raises is NOT MEASURED with the error (the rest of the reproduction goes
    on). In quick mode none runs. Returns the status by name (``measured`` or why not).
    """
    from fjr_mj.scenario import jsonable

    say = log or (lambda s: None)
    out = Path(out_dir)
    (out / "studies").mkdir(parents=True, exist_ok=True)
    chosen = [s for s in STUDIES if names is None or s[0] in names]
    status: dict[str, str] = {}
    for name, fn, plot, _ in chosen:
        rows: Any = None
        if quick:
            st = f"{NOT_MEASURED}: studies are not run in --quick mode"
        else:
            say(f"reproduce: study {name}")
            try:
                rows = _call(fn, workers=workers, progress=False)
                plot(rows, out / "figures" / f"{name}.png")
                st = "measured"
            except Exception as e:  # a study's own failure must not lose the reproduction
                st = f"{NOT_MEASURED}: {fn.__module__}.{fn.__name__} raised {type(e).__name__}: {e}"
                rows = None
        status[name] = st
        doc = {"study": name, "status": st, "rows": jsonable(rows) if rows is not None else []}
        (out / "studies" / f"{name}.json").write_text(
            json.dumps(doc, indent=1) + "\n", encoding="utf-8"
        )
    return status


# --------------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------------


def folder_name(scenario: str) -> str:
    """``paper/fig05_07_steps`` -> ``fig05_07_steps`` (the folder under ``runs/``)."""
    return scenario.replace("\\", "/").rstrip("/").split("/")[-1].removesuffix(".yaml")


def quick_scenario(scn: Any, *, horizon_s: float = QUICK_S, mc_samples: int = QUICK_MC_SAMPLES):
    """A copy of ``scn`` for ``--quick``: duration ≤ ``horizon_s``, impacts and loads after the
    end moved to half the horizon (so that the impact analysis still has one), Monte Carlo and
    front points capped."""
    from fjr_mj.scenario import parse_scenario

    data = scn.model_dump(by_alias=True, exclude_unset=True)
    t_end = min(float(scn.duration_s), float(horizon_s))
    data["duration_s"] = t_end
    data["name"] = scn.resolved().name
    if "disturbances" in data:
        moved = []
        for d in data["disturbances"]:
            d = dict(d)
            if d.get("type", "impact") == "load":
                if float(d.get("from_s", 0.0)) >= t_end:
                    d["from_s"] = 0.5 * t_end
                    if d.get("until_s") is not None:
                        d["until_s"] = 0.75 * t_end
            elif d["at_s"] >= t_end:
                d["at_s"] = 0.5 * t_end
                d["duration_s"] = min(d.get("duration_s", 0.05), 0.25 * t_end)
            moved.append(d)
        data["disturbances"] = moved
    if "front" in data:
        fr = dict(data["front"])
        fr["points"] = min(int(fr.get("points", QUICK_FRONT_POINTS)), QUICK_FRONT_POINTS)
        data["front"] = fr
    if "monte_carlo" in data:
        mc = dict(data["monte_carlo"])
        mc["samples"] = min(int(mc["samples"]), int(mc_samples))
        data["monte_carlo"] = mc
    return parse_scenario(data, source=scn.source)


@dataclass(frozen=True)
class Reproduction:
    """What :func:`reproduce` did: the claims, files and timing."""

    out_dir: Path
    claims: list[Claim]
    figures: list[Path]
    n_runs: int
    wall_s: float
    workers: int
    quick: bool
    scenarios: tuple[str, ...] = field(default=PAPER_SCENARIOS)
    failed: tuple[str, ...] = ()
    not_run: tuple[str, ...] = ()
    studies: dict[str, str] = field(default_factory=dict)


def reproduce(
    out_dir: str | Path = "reproduction",
    *,
    quick: bool = False,
    quick_s: float = QUICK_S,
    workers: int | None = None,
    scenarios: Sequence[str] | None = None,
    studies: Sequence[str] | None = None,
    recording: bool = False,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> Reproduction:
    """Run the paper's scenarios and studies, write runs/, studies/, figures/, claims.json,
    reproduction.json and REPRODUCTION.md.

    Args:
        out_dir: the output folder (created).
        quick: short horizons for CI (see :func:`quick_scenario`); no studies.
        quick_s: the quick horizon, s.
        workers: processes for all batches together (default:
            :func:`fjr_mj.sweep.default_workers`, one per CPU for all but the smallest sets
            of runs).
        scenarios: built-in names or paths (default :data:`PAPER_SCENARIOS`). Claims are
            evaluated from every scenario folder under ``out_dir/runs``, so running a subset
            into an existing reproduction refreshes those folders and keeps the others (the
            Scenarios table of REPRODUCTION.md says which mode each folder came from); a claim
            whose folder is absent is NOT MEASURED.
        studies: names of :data:`STUDIES` to run (default: all of them when ``scenarios`` is
            None, none otherwise); the others' files are kept.
        recording: also write each scenario's ``recording.rrd``.
        progress: a progress bar on a TTY.
        log: where to print progress lines (None: nowhere).

    Returns:
        A :class:`Reproduction`.

    Raises:
        ScenarioError: a scenario does not load (a calibration that fails only marks its
            scenario not run).
    """
    from fjr_mj import workflow
    from fjr_mj.errors import ScenarioError
    from fjr_mj.sweep import default_workers, run_all, write_outputs

    say = log or (lambda s: None)
    out = Path(out_dir)
    names = tuple(scenarios) if scenarios is not None else PAPER_SCENARIOS + FRONT_SCENARIOS
    if studies is None:
        studies = [s[0] for s in STUDIES] if scenarios is None else []
    t0 = time.perf_counter()
    loaded, context = [], workflow.Context()  # one calibration store for all scenarios
    not_run: list[str] = []
    for name in names:
        scn = workflow.load(name)
        if quick:
            scn = quick_scenario(scn, horizon_s=quick_s)
        folder = folder_name(name)
        if scn.calibrate is not None:
            say(f"reproduce: calibrating {folder}")
        try:
            specs = workflow.prepare(scn, context)
        except ScenarioError as e:
            if scn.calibrate is None:
                raise
            not_run.append(f"{folder}: {e}")
            run_dir = out / "runs" / folder
            run_dir.mkdir(parents=True, exist_ok=True)
            for stale in (run_dir / "summary.json", run_dir / ANALYSIS_FILE):
                stale.unlink(missing_ok=True)
            mode = {"quick": quick, "duration_s": scn.duration_s, "runs": 0, "error": str(e)}
            (run_dir / "reproduce.json").write_text(json.dumps(mode) + "\n", encoding="utf-8")
            continue
        plan = None
        if scn.front is not None:
            plan = plan_front(front_settings(scn, specs), specs)
            specs = list(plan.specs)
        loaded.append((folder, scn, specs, plan))
    all_specs = [s for _, _, sp, _ in loaded for s in sp]
    n = workers if workers is not None else default_workers(all_specs)
    n = max(1, min(n, len(all_specs) or 1))
    say(f"reproduce: {len(loaded)} scenario(s), {len(all_specs)} run(s) as batches, {n} "
        "process(es)" + (f", quick ({quick_s:g} s horizons)" if quick else ""))  # fmt: skip
    outcomes = run_all(all_specs, workers=n, progress=progress) if all_specs else []
    failed = []
    i = 0
    for folder, scn, sp, plan in loaded:
        mine = outcomes[i : i + len(sp)]
        i += len(sp)
        run_dir = out / "runs" / folder
        write_outputs(scn.resolved().name, mine, run_dir, recording=recording)
        if plan is not None:
            _write_front(plan, run_dir)
        else:
            write_analysis(run_dir)
        mode = {"quick": quick, "duration_s": scn.duration_s, "runs": len(sp)}
        (run_dir / "reproduce.json").write_text(json.dumps(mode) + "\n", encoding="utf-8")
        failed += [f"{folder}/{o.id}: {o.reason}" for o in mine if o.failed]
    status = run_studies(out, studies, quick=quick, workers=workers, log=say) if studies else {}
    wall = time.perf_counter() - t0
    say(f"reproduce: runs done in {wall:.1f} s; drawing figures")
    figures = write_figures(out / "runs", out / "figures")
    claims = evaluate_claims(out / "runs")
    rep = Reproduction(
        out_dir=out, claims=claims, figures=figures, n_runs=len(all_specs), wall_s=wall,
        workers=n, quick=quick, scenarios=names, failed=tuple(failed), not_run=tuple(not_run),
        studies=status,
    )  # fmt: skip
    (out / "claims.json").write_text(
        json.dumps([c.to_json() for c in claims], indent=2) + "\n", encoding="utf-8"
    )
    _write_info(rep)
    write_markdown(out)
    say(f"reproduce: wrote {out / 'REPRODUCTION.md'} in {time.perf_counter() - t0:.1f} s")
    return rep


def _write_front(plan: Any, run_dir: Path) -> None:
    """A front folder's front.json, front.csv and front.png, from its summary.json."""
    from fjr_mj.front_run import write_front

    rows = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))["runs"]
    front = analyse_front(plan, rows)
    write_front(front, compare_at_equal_effort(front), run_dir)


def _write_info(rep: Reproduction) -> Path:
    from fjr_mj import __version__

    out = rep.out_dir
    figs = sorted({p.relative_to(out).as_posix() for p in rep.figures if p.is_relative_to(out)}
                  | {f"figures/{p.name}" for p in (out / "figures").glob("*.png")})  # fmt: skip
    info = {
        "version": __version__,
        "command": "fjr-mj reproduce" + (" --quick" if rep.quick else ""),
        "scenarios": list(rep.scenarios),
        "runs": rep.n_runs,
        "wall_s": round(rep.wall_s, 1),
        "workers": rep.workers,
        "quick": rep.quick,
        "failed": list(rep.failed),
        "not_run": list(rep.not_run),
        "figures": figs,
    }
    path = out / INFO_FILE
    path.write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    return path


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------

_PAIR = [PROPOSAL, COMPARATOR]
_PAIR_NOTE = f"proposal {PROPOSAL} solid, comparator {COMPARATOR} dashed"


def effort_figure(sets: Sequence[tuple[str, RunSet]], *, target_deg: float = 180.0) -> Any:
    """Link angle (deg) and voltage (V, symmetric log scale) of every controller at one target,
    one column per setting (default, matched effort, drive)."""
    from fjr_mj.report import agg_pyplot, line_colors

    plt = agg_pyplot()
    ctrls: list[str] = []
    for _, rs in sets:
        ctrls += [c for c in rs.controllers() if c not in ctrls]
    cols = line_colors(len(ctrls))
    fig, axes = plt.subplots(2, max(len(sets), 1), figsize=(4.6 * max(len(sets), 1), 6.4),
                             sharex=True, squeeze=False)  # fmt: skip
    for j, (title, rs) in enumerate(sets):
        for r in rs.select(target_deg=target_deg):
            if not r.has_data:
                continue
            c = cols[ctrls.index(r.controller)]
            ls = "-" if r.controller == PROPOSAL else "--" if r.controller == COMPARATOR else ":"
            lw = 1.6 if r.controller in _PAIR else 1.0
            pk = _metric(r, "peak_voltage_V")
            lab = r.controller + (f" (peak {fmt(pk)} V)" if pk is not None else "")
            t = r.series("t")
            axes[0, j].plot(t, np.degrees(r.series("q_link")), color=c, ls=ls, lw=lw, label=lab)
            axes[1, j].step(t, r.series("voltage"), where="post", color=c, ls=ls, lw=lw)
        axes[0, j].axhline(target_deg, color="0.5", lw=0.6, ls=(0, (1, 1)))
        axes[0, j].set_title(title, fontsize=9)
        axes[1, j].set_yscale("symlog", linthresh=10.0)
        axes[1, j].set_xlabel("time (s)")
        axes[0, j].legend(fontsize=7, loc="lower right")
        for ax in axes[:, j]:
            ax.grid(True, alpha=0.3)
    axes[0, 0].set_ylabel("link angle (deg)")
    axes[1, 0].set_ylabel("voltage (V, symlog)")
    fig.suptitle(f"Step to {target_deg:g}° at default effort, at matched effort and under a "
                 f"voltage limit ({_PAIR_NOTE})")  # fmt: skip
    fig.tight_layout()
    return fig


def write_figures(runs_root: str | Path, fig_dir: str | Path) -> list[Path]:
    """The paper's figures and the added ones from the run folders present under
    ``runs_root`` (folders without npz files draw nothing)."""
    from fjr_mj.report import save_figure

    root, figs = Path(runs_root), Path(fig_dir)
    out: list[Path] = []

    def rs_of(name: str) -> RunSet | None:
        try:
            rs = load_runs(root / name)
        except ReportError:
            return None
        return rs if any(r.has_data for r in rs.runs) else None

    if (rs := rs_of("fig05_07_steps")) is not None:
        out.append(plot_steps(rs, figs / "fig05_link_angle.png", controllers=_PAIR,
                              title=f"Fig. 5: link position ({_PAIR_NOTE})"))  # fmt: skip
        out.append(plot_steps(rs, figs / "fig05_link_angle_baselines.png",
                              title="Fig. 5 with the baselines: link position"))  # fmt: skip
        out.append(plot_steps(rs, figs / "fig06_tracking_error.png", what="error",
                              controllers=_PAIR, targets=[90.0, 180.0],
                              title=f"Fig. 6: tracking error ({_PAIR_NOTE})"))  # fmt: skip
        out.append(plot_steps(rs, figs / "fig06_tracking_error_baselines.png", what="error",
                              title="Fig. 6 with the baselines: tracking error"))  # fmt: skip
        out.append(plot_voltage(rs, figs / "fig07_voltage_180.png", controllers=_PAIR,
                                targets=[180.0], overlay=True,
                                title=f"Fig. 7: motor voltage, 180° ({_PAIR_NOTE})"))  # fmt: skip
        out.append(plot_voltage(rs, figs / "fig07_voltage_baselines.png",
                                title="Fig. 7 with the baselines: motor voltage"))  # fmt: skip
    for folder, tag, what in (("fig05_07_matched", "matched", "at matched effort"),
                              ("fig05_07_drive", "drive", "under the 24 V drive")):  # fmt: skip
        if (rs := rs_of(folder)) is not None:
            out.append(plot_steps(rs, figs / f"fig05_link_angle_{tag}.png",
                                  title=f"Fig. 5 {what}: link position"))  # fmt: skip
            out.append(plot_voltage(rs, figs / f"fig07_voltage_180_{tag}.png", controllers=_PAIR,
                                    targets=[180.0], overlay=True,
                                    title=f"Fig. 7 {what}: motor voltage, 180° "
                                    f"({_PAIR_NOTE})"))  # fmt: skip
    import textwrap

    sets = [(textwrap.fill(f"{f}: {_setting_label(rs)}", 48), rs) for f in STEP_SETTINGS
            if (rs := rs_of(f)) is not None]  # fmt: skip
    if len(sets) > 1:
        out.append(save_figure(effort_figure(sets), figs / "matched_effort_steps.png"))
    if (rs := rs_of("fig08_impacts")) is not None:
        out.append(plot_impacts(rs, figs / "fig08_impacts.png",
                                title="Fig. 8: impacts on the link at rest at 60°, 90°, "
                                "180°"))  # fmt: skip
    if (rs := rs_of("fig09_frequency_response")) is not None:
        out.append(plot_bode(rs, figs / "fig09_frequency_response.png", settle_s=FRF_SETTLE_S,
                             title="Fig. 9: frequency response of the linearized loop, "
                             f"q_ref → q_link (fit from {FRF_SETTLE_S:g} s)"))  # fmt: skip
    for name, fig, what in (
        ("fig10_mass", "Fig. 10", "link mass ×0.5/×1/×1.5 (m·l ± 50 %)"),
        ("fig11_motor_inertia", "Fig. 11", "motor inertia ×0.8/×1/×1.2 (J ± 20 %)"),
        ("fig12_stiffness", "Fig. 12", "joint stiffness ×0.8/×1/×1.2 (K ± 20 %)"),
        ("monte_carlo_tolerances", "Added", "Monte Carlo within Tables I–II tolerances"),
    ):
        if (rs := rs_of(name)) is not None:
            out.append(plot_sweep(rs, figs / f"{name}.png", title=f"{fig}: {what}"))
    return out


# --------------------------------------------------------------------------------------------
# REPRODUCTION.md, from the files alone
# --------------------------------------------------------------------------------------------

_BASELINE_COLS = (
    ("settle s", "settling_time_s"),
    ("overshoot %", "overshoot_pct"),
    ("sse deg", "steady_state_error_deg"),
    ("IAE rad s", "iae_rad_s"),
    ("peak V", "peak_voltage_V"),
    ("TV V", "voltage_tv_V"),
)


def _md(text: str) -> str:
    """Text for a Markdown table cell: ``|`` escaped, no line breaks."""
    return text.replace("|", "\\|").replace("\n", " ")


def _cell(v: Any) -> str:
    return "–" if v is None else fmt(float(v))


def _baseline_table(rs: RunSet, impacts: bool = False) -> list[str]:
    head = ["controller", "target", "status"] + [h for h, _ in _BASELINE_COLS]
    if impacts:
        head += [f"impact recovery s ({IMPACT_BAND_DEG:g}°)", "impact peak deg"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rs.runs:
        row = [r.controller, f"{r.target_deg:g}°" if r.target_deg is not None else "–", r.status]
        row += [_cell((r.metrics or {}).get(k)) for _, k in _BASELINE_COLS]
        if impacts:
            try:
                rec = (_an(r).get("impacts") or [{}])[0]
                row += [
                    fmt(rec["recovery_s"], not rec["recovered"]),
                    fmt(rec["peak_deviation_deg"]),
                ]
            except (_Missing, KeyError, ReportError):
                row += ["–", "–"]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _robust_table(rs: RunSet) -> list[str]:
    head = ["controller", "bounded", "settled (2 %)", "worst settle s", "worst sse deg",
            "worst overshoot %"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in rs.controllers():
        runs = [r for r in rs.runs if r.controller == c]
        ok = [r for r in runs if r.status == "completed"]
        st = [_settling(r) for r in ok]
        settled = [x for x in st if x is not None]
        worst_st = (fmt(max(settled)) if len(settled) == len(runs) else
                    f"> {fmt(max(_duration(r) for r in runs))}") if runs else "–"  # fmt: skip
        sse = [x for x in (_metric(r, "steady_state_error_deg") for r in ok) if x is not None]
        osv = [x for x in (_metric(r, "overshoot_pct") for r in ok) if x is not None]
        lines.append(
            f"| {c} | {len(ok)}/{len(runs)} | {len(settled)}/{len(runs)} | {worst_st} | "
            f"{fmt(max(sse)) if sse else '–'} | {fmt(max(osv)) if osv else '–'} |"
        )
    return lines


def _calibration_table(rs: RunSet) -> list[str]:
    head = ["controller", "knob", "scenario's value", "calibrated value", "factor", "achieved",
            "target", "rounds", "runs"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    seen = set()
    for r in rs.runs:
        cal = r.calibration
        if not cal or r.controller in seen:
            continue
        seen.add(r.controller)

        def show(v: Any) -> str:
            if isinstance(v, dict):
                return ", ".join(f"{k} {show(x)}" for k, x in v.items())
            if isinstance(v, list):
                vals = [show(x) for x in v]
                return vals[0] if len(vals) == 1 else "[" + ", ".join(vals) + "]"
            return fmt(float(v)) if isinstance(v, (int, float)) else str(v)

        lines.append(
            f"| {r.controller} | {cal['knob']} | {_md(show(cal['base']))} | "
            f"{_md(show(cal['value']))} | ×{fmt(float(cal['scale']))} | "
            f"{fmt(float(cal['achieved']))} | {fmt(float(cal['target']))} ± "
            f"{fmt(100 * float(cal['tolerance']))} % | {cal['iterations']} | "
            f"{cal['evaluations']} |"
        )
    return lines


def _study_table(rows: Sequence[dict[str, Any]], limit: int = 40) -> list[str]:
    """A table of any list of flat dicts (columns: the union of their scalar keys)."""
    keys: list[str] = []
    for r in rows:
        for k, v in r.items():
            if k not in keys and (v is None or isinstance(v, (int, float, str, bool))):
                keys.append(k)
    if not keys:
        return []

    def cell(v: Any) -> str:
        if v is None:
            return "–"
        if isinstance(v, bool):
            return str(v).lower()
        if isinstance(v, (int, float)):
            return fmt(float(v))
        return _md(str(v))

    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows[:limit]:
        lines.append("| " + " | ".join(cell(r.get(k)) for k in keys) + " |")
    if len(rows) > limit:
        lines.append(f"\n({len(rows) - limit} more rows in the JSON)")
    return lines


def _rules() -> list[str]:
    return [
        f'- Settling: the 2 % band of the step (`settling_time_s`); "by 5 s" = at most '
        f"{SETTLE_BY_S:g} s. `>` marks a lower bound: it never happened within the run.",
        f'- High overshoot (Fig. 5, claim 2): "high" = the comparator\'s overshoot at least '
        f"{HIGH_OVERSHOOT_PCT:g} % of the step, and higher = at least "
        f"{OVERSHOOT_MARGIN_PCT:g} points above the proposal's. Both: HOLDS; one: PARTLY; "
        "neither: DOES NOT HOLD.",
        f'- Lag (Fig. 5, claim 3): "delay" = the comparator reaches the command later: later '
        f"than the proposal to 90 % of the step (by more than {LAG_MARGIN_S:g} s). Later to 50 %"
        " and to 90 %: HOLDS; to 90 % only: PARTLY; not later to 90 % (it reaches the command "
        "first): DOES NOT HOLD, whatever happens at 50 %. Settling times are shown but do not "
        "count: a later settling after an earlier rise is overshoot and tail (claim 2), not "
        "delay.",
        "- Tracking error (Fig. 6): IAE = ∫|q_ref − q| dt (`iae_rad_s`); larger or smaller = by "
        f"more than {100 * COMPARE_REL:g} %.",
        "- Voltage (Fig. 7): total variation Σ|ΔV| (`voltage_tv_V`) and peak |V| "
        f"(`peak_voltage_V`); more or larger = by more than {100 * COMPARE_REL:g} %, so that two"
        " peaks at one voltage limit, or calibrated to one target, are equal. Direction "
        "reversals of V are shown for information.",
        f"- Impact recovery (Fig. 8): each run starts at rest at its set-point "
        f"(`initial.at_reference`) and is hit by 3 N m for 50 ms at t = 1 s (the paper gives no"
        f" size; see the scenario file); recovery = time from the impact until |q − q_ref| "
        f'stays below {IMPACT_BAND_DEG:g}°; "less than 5 s" = below {SETTLE_BY_S:g} s, '
        f'"long" = {SETTLE_BY_S:g} s or more (slowest of the three but under {SETTLE_BY_S:g} s: '
        f"PARTLY). The loop must be settled when the impact hits (|q − q_ref| ≤ "
        f"{SETTLED_DEG:g}° over the {PRE_IMPACT_S:g} s before it), else NOT MEASURED.",
        f"- Frequency response (Fig. 9): the measured q_ref → q_link response (least squares on"
        f" the multisine's frequencies over whole periods, fitted from {FRF_SETTLE_S:g} s: the "
        f"paper loop's slow poles need that long to forget the start) against the theory "
        f'k0/(s⁴ + k3 s³ + k2 s² + k1 s + k0) of the outer loop\'s gains; "differs" = more than'
        f" {FRF_DEV_DB:g} dB or {FRF_DEV_DEG:g}°. Poles and zeros are those of the loop "
        f"linearised by python-control (`fjr_mj.linear.closed_loop_statespace`, rebuilt from "
        f"the run's meta); a pole within {100 * POLE_MATCH_REL:g} % of a designed one is a kept "
        f"designed pole, the others are extra; extra poles and zeros are searched in "
        f"{FRF_BAND_HZ[0]:g}–{FRF_BAND_HZ[1]:g} Hz. The paper's claim (claim 8) HOLDS when the "
        "response differs in the band, the loop has poles/zeros there, and it keeps the four "
        "designed poles besides; without the four it is PARTLY.",
        "- Robustness (Fig. 10–12, Monte Carlo): every run of the proposal bounded and settled "
        "(2 %) within the run = HOLDS; all bounded but some not settled = PARTLY (stable, with "
        "steady errors); any diverged = DOES NOT HOLD. m·l ± 50 % is a scale of the plant's "
        "link.mass (the gravity torque m g lc scales; the inertia I is kept).",
        "- Settings: the Fig. 5–7 claims are judged on three scenarios, the paper's setting "
        "(`fig05_07_steps`, its verdict is the row's) and two alternatives: matched effort "
        "(`fig05_07_matched`: each controller's effort knob calibrated, `fjr_mj.calibration`) and"
        " a realistic drive (`fig05_07_drive`: a voltage limit, saturation on).",
    ]


def write_markdown(out_dir: str | Path) -> Path:
    """Write ``out_dir/REPRODUCTION.md`` from the files of a reproduction folder alone
    (reproduction.json, claims.json, runs/*/summary.json and analysis.json, studies/*.json):
    the same folder always renders the same text."""
    out = Path(out_dir)
    info = json.loads((out / INFO_FILE).read_text(encoding="utf-8"))
    rows = [_claim_from_json(d) for d in json.loads((out / "claims.json").read_text("utf-8"))]
    studies = _study_status(out)
    counts = {v: sum(c.verdict == v for c in rows) for v in VERDICTS}
    quick = bool(info.get("quick"))
    L: list[str] = [
        "# Reproduction of Akbari et al., §6 (Fig. 5–12)",
        "",
        f"Generated by `{info.get('command', 'fjr-mj reproduce')}` (fjr_mj {info.get('version')})"
        f": {info.get('runs')} runs of {len(info.get('scenarios', []))} scenarios "
        f"(`scenarios/paper/`) in {float(info.get('wall_s', 0)):.0f} s on {info.get('workers')}"
        " worker(s), calibration and studies included. Every number below is read back from "
        "the run outputs under `runs/`: each scenario's `summary.json` (metrics, settings as "
        "run, calibration records) and `analysis.json` (the few numbers taken from the npz "
        "arrays); `claims.json` holds the same rows, and this file is rendered from those files "
        "alone (`fjr_mj.reproduce.write_markdown`).",
        "",
    ]
    if quick:
        L += [
            "> **Quick mode**: every run is cut to a short horizon, impacts are moved inside it, "
            "Monte Carlo is capped and the studies are not run. The pipeline ran; the numbers "
            "and verdicts below are **not** a reproduction of the paper. Run `fjr-mj reproduce` "
            "without `--quick`.",
            "",
        ]
    L += _headline_section(out, rows)
    L += [
        f"Verdicts: {counts[HOLDS]} HOLDS, {counts[PARTLY]} PARTLY, {counts[FAILS]} DOES NOT "
        f"HOLD, {counts[NOT_MEASURED]} NOT MEASURED.",
        "",
        "These are the verdicts at the paper's setting: the controllers' defaults, no voltage "
        "limit. The Fig. 5–7 claims are also judged at matched effort and under a realistic "
        "drive (last column, and the table further down); what each verdict depends on, and how"
        " it moves, follows the table.",
        "",
        "Proposal = `fl_hinf` (feedback linearization + Taylor-series nonlinear H∞, the "
        "paper's 4-chain linearization), comparator = `nl_hinf` (the series on the nonlinear "
        "plant); plant preset `paper_sec6` (m = 0.7 kg, L = 0.55 m).",
        "",
        "| # | Fig. | claim | measured | scenario / runs | verdict | other settings |",
        "|---|---|---|---|---|---|---|",
    ]
    for i, c in enumerate(rows, 1):
        ids = ", ".join(f"`{x}`" for x in c.run_ids[:4])
        if len(c.run_ids) > 4:
            ids += f" … ({len(c.run_ids)} runs)"
        others = "; ".join(f"`{s['scenario']}`: {s['verdict']}" for s in c.settings[1:]) or "–"
        L.append(
            f"| {i} | {c.figure} | {_md(c.claim)} | {_md(c.text or '–')} | `{c.scenario}`"
            f"{': ' + ids if ids else ''} | **{c.verdict}**: {_md(c.reason)} | {_md(others)} |"
        )
    L += ["", "## What each verdict depends on", ""]
    L += [f"{i}. {c.figure}, {c.claim}: {c.depends or '–'}." for i, c in enumerate(rows, 1)]
    L += ["", "## What would flip each verdict", "",
          "Each threshold of a verdict's rule, with the range a reviewer could reasonably choose "
          "instead and the value at which the verdict changes (read off the measured numbers), "
          "and each alternative rule with the verdict it gives. A flip inside its range is "
          "called a knife edge in the verdict's own cell.", ""]  # fmt: skip
    for i, c in enumerate(rows, 1):
        fl = "; ".join(flip_text(f) for f in c.flips) or "no threshold or alternative rule listed"
        L.append(f"{i}. {c.figure}, {c.claim}: {fl}.")
    multi = [c for c in rows if len(c.settings) > 1]
    if multi:
        cols = [s["scenario"] for s in multi[0].settings]
        labels = {s["scenario"]: s["setting"] for c in multi for s in c.settings}
        L += ["", "## The Fig. 5–7 claims under each setting", ""]
        L += [f"- `{f}`: {labels.get(f, 'not run')}" for f in cols]
        L += ["", "| # | claim | " + " | ".join(f"`{f}`" for f in cols) + " |",
              "|---|---|" + "---|" * len(cols)]  # fmt: skip
        for c in multi:
            i = rows.index(c) + 1
            by = {s["scenario"]: s for s in c.settings}
            L.append(f"| {i} | {_md(c.claim)} | " + " | ".join(
                f"**{by[f]['verdict']}**" if f in by else "–" for f in cols) + " |")  # fmt: skip
        L += ["", "What each was measured as:", ""]
        for c in multi:
            L += [f"**{rows.index(c) + 1}. {c.figure}: {_md(c.claim)}**", ""]
            for s in c.settings:
                L.append(
                    f"- `{s['scenario']}` ({s['setting']}): **{s['verdict']}**: "
                    f"{_md(s['reason'])}" + (f". {_md(s['text'])}" if s["text"] else "")
                )
            L.append("")
    root = out / "runs"

    def rs_of(folder: str) -> RunSet | None:
        if _folder_error(root, folder) is not None:
            return None
        try:
            return load_runs(root / folder)
        except ReportError:
            return None

    L += _settings_section(
        rs_of("fig05_07_steps"), rs_of("fig05_07_matched"), rs_of("fig05_07_drive")
    )
    L += ["## Matched effort: the calibration", ""]
    rs_m = rs_of("fig05_07_matched")
    err = _folder_error(root, "fig05_07_matched")
    if rs_m is not None:
        L += [
            "Each controller's effort knob was searched (`fjr_mj.calibration`: bracketing, "
            "bisection and a log-log secant, batched) until its peak voltage on the nominal "
            "plant's 180° step was within the tolerance of the target; `summary.json` holds the"
            " settings as run and this record for every run of `fig05_07_matched`.",
            "",
            *_calibration_table(rs_m),
            "",
        ]
    else:
        L += [f"{NOT_MEASURED}: {err or 'fig05_07_matched was not run into this folder'}", ""]
    L += ["## How the numbers become verdicts", "", *_rules(), ""]
    L += ["## Studies (fjr_mj.studies)", ""]
    for name, fn, _, what in STUDIES:
        st = studies[name]
        status = str(st.get("status"))
        L += [f"### {name}: how the verdicts move with {what}", ""]
        if status.startswith("measured"):
            L += [f"Measured (`{fn.__module__}.{fn.__name__}`); figure `figures/{name}.png`, "
                  "rows in "
                  f"`studies/{name}.json`.", ""]  # fmt: skip
            L += [*_study_table(st.get("rows") or []), ""]
        else:
            L += [f"{status}.", ""]
    L += ["## Scenarios", "", "| folder | runs | horizon s | mode |", "|---|---|---|---|"]
    mixed = False
    folders = []
    for c in rows:
        for s in c.settings or ({"scenario": c.scenario},):
            if s["scenario"] not in folders:
                folders.append(s["scenario"])
    for folder in sorted(folders):
        try:
            mode = json.loads((root / folder / "reproduce.json").read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            L.append(f"| `{folder}` | – | – | not run |")
            continue
        mixed = mixed or bool(mode.get("quick")) != quick
        state = "quick" if mode.get("quick") else "full"
        if mode.get("error"):
            state += ": not run, calibration failed"
        L.append(f"| `{folder}` | {mode.get('runs')} | {mode.get('duration_s'):g} | {state} |")
    if mixed:
        L += ["", "> **Mixed**: some folders come from an earlier run in the other mode."]
    L += [""]
    L += ["## Baselines and the comparator on the same scenarios", ""]
    for folder, title, imp in (
        ("fig05_07_steps", "Steps (Fig. 5–7), defaults, no voltage limit", False),
        ("fig05_07_matched", "Steps (Fig. 5–7) at matched effort", False),
        ("fig05_07_drive", "Steps (Fig. 5–7) under the 24 V drive", False),
        ("fig08_impacts", "Impacts (Fig. 8)", True),
    ):
        if (rs := rs_of(folder)) is None:
            continue
        L += [f"### {title}: `{folder}`", "", *_baseline_table(rs, impacts=imp), ""]
    for folder, title in (
        ("fig10_mass", "m·l ± 50 % (Fig. 10)"),
        ("fig11_motor_inertia", "J ± 20 % (Fig. 11)"),
        ("fig12_stiffness", "K ± 20 % (Fig. 12)"),
        ("monte_carlo_tolerances", "Monte Carlo, Tables I–II tolerances"),
    ):
        if (rs := rs_of(folder)) is None:
            continue
        L += [f"### {title}: `{folder}`", "", *_robust_table(rs), ""]
    if info.get("not_run"):
        L += ["## Scenarios not run (calibration failed)", ""]
        L += [f"- {_md(x)}" for x in info["not_run"]] + [""]
    if info.get("failed"):
        L += ["## Runs that failed (internal errors)", ""]
        L += [f"- {x}" for x in info["failed"]] + [""]
    L += ["## Figures", ""]
    for rel in info.get("figures", []):
        L.append(f"- [{Path(rel).stem}]({rel})")
    L.append("")
    path = out / "REPRODUCTION.md"
    path.write_text("\n".join(L), encoding="utf-8")
    return path


def _headline_section(out: Path, rows: Sequence[Claim]) -> list[str]:
    """The answer first: the headline computed from the fronts under ``out/runs``, with the
    Fig. 8 mechanism measured by claim 7."""
    slow = next((c.measured for c in rows if c.key == "fig8_slow"), {})
    return headline_markdown(load_fronts(out / "runs"), fig8_note(slow, PROPOSAL))


def _settings_section(
    default: RunSet | None, matched: RunSet | None, drive: RunSet | None
) -> list[str]:
    """Why the alternative settings are what they are (numbers from the paper_sec6 preset)."""
    from fjr_mj.params import preset

    p = preset("paper_sec6", 1)
    link, mot = p.links[0], p.motors[0]
    tau = link.mass * p.world.gravity * link.com
    hold = mot.resistance * tau / mot.torque_constant
    L = ["## The settings", ""]
    lim = None
    for r in drive.runs if drive is not None else ():
        v = ((r.overrides or {}).get("set") or {}).get("motor.voltage_limit")
        if v is not None:
            lim = float(v)
            break
    if lim is not None:
        L.append(
            f"- **The {fmt(lim)} V drive** (`fig05_07_drive`): the same motor (Km = "
            f"{fmt(mot.torque_constant)} N m/A, R = {fmt(mot.resistance)} Ω, Kb = "
            f"{fmt(mot.backemf_constant)} V s/rad) saturating at {fmt(lim)} V, the common "
            f"industrial DC supply. Holding the arm horizontal takes R m g lc / Km = "
            f"{fmt(hold)} V, so the limit is {fmt(lim / hold)}× that: a stall torque of "
            f"{fmt(mot.torque_constant * lim / mot.resistance)} N m against at most "
            f"{fmt(tau)} N m of gravity. Its no-load speed, {fmt(lim / mot.backemf_constant)} "
            f"rad/s, still allows a 180° move well within the paper's 5 s. Every default asks "
            f"for more on the 180° step, so every controller saturates and peaks at "
            f"{fmt(lim)} V: the drive matches their peak effort."
        )
    cal = next((r.calibration for r in matched.runs if r.calibration), None) if matched else None
    if cal is not None:
        spend = ""
        peaks = [(pk, r.controller) for r in (default.select(target_deg=180.0) if default else [])
                 if (pk := _metric(r, "peak_voltage_V")) is not None]  # fmt: skip
        if peaks:
            (lo, a), (hi, b) = min(peaks), max(peaks)
            spend = (f" At their defaults the controllers spend from {fmt(lo)} V (`{a}`) to "
                     f"{fmt(hi)} V (`{b}`) there.")  # fmt: skip
        L.append(
            f"- **Matched effort** (`fig05_07_matched`): every controller calibrated to a "
            f"{fmt(float(cal['target']))} V peak on the nominal plant's 180° step, then run "
            f"at 90°, 120° and 180° with those settings.{spend} The level is chosen in "
            "`scenarios/paper/fig05_07_matched.yaml`: the lowest round one every controller "
            "reached when it was written, `fl_hinf`'s peak at 180° having a floor near 125 V "
            "(at γ = 20 it turns back up beyond r ≈ 0.018)."
        )
    return [*L, ""] if len(L) > 2 else []


def rejudge(out_dir: str | Path) -> list[Claim]:
    """Judge a reproduction folder's runs again and rewrite its claims.json and
    REPRODUCTION.md, without simulating: for a change of rules or of the report's text (the
    runs' JSON files are what the verdicts are computed from)."""
    out = Path(out_dir)
    claims = evaluate_claims(out / "runs")
    (out / "claims.json").write_text(
        json.dumps([c.to_json() for c in claims], indent=2) + "\n", encoding="utf-8"
    )
    write_markdown(out)
    return claims


def _claim_from_json(d: dict[str, Any]) -> Claim:
    return Claim(
        key=d["key"], figure=d["figure"], claim=d["claim"], scenario=d["scenario"],
        run_ids=tuple(d["run_ids"]), measured=dict(d["measured"]),
        lower_bounds=tuple(d["lower_bounds"]), text=d["text"], verdict=d["verdict"],
        reason=d["reason"], settings=tuple(d.get("settings", ())), depends=d.get("depends", ""),
        flips=tuple(d.get("flips", ())),
    )  # fmt: skip


def main_cli(args: Any) -> int:
    """The body of ``fjr-mj reproduce`` (called from :mod:`fjr_mj.cli`). ``--only`` takes
    scenario names, and ``study/<name>`` for a study of :data:`STUDIES`."""
    only = list(args.only or [])
    scenarios = [x for x in only if not x.startswith("study/")]
    studies = [x.removeprefix("study/") for x in only if x.startswith("study/")]
    rep = reproduce(
        args.out,
        quick=args.quick,
        workers=args.workers,
        scenarios=(scenarios or ([] if studies else None)) if only else None,
        studies=studies if only else None,
        recording=args.recording,
        progress=not args.quiet,
        log=None if args.quiet else (lambda s: print(s, file=sys.stderr)),
    )
    if not args.quiet:
        if rep.quick:
            print(
                "reproduce --quick: a smoke check of the pipeline on short horizons; these "
                "verdicts are NOT the paper's (run `fjr-mj reproduce` without --quick)"
            )
        width = max(len(c.key) for c in rep.claims)
        for c in rep.claims:
            extra = ""
            if len(c.settings) > 1:
                extra = "  [" + ", ".join(s["verdict"] for s in c.settings) + "]"
            print(f"{c.key.ljust(width)}  {c.verdict:13s}  {c.text or c.reason}{extra}")
        for name, st in rep.studies.items():
            print(f"study {name}: {st}")
    for f in rep.not_run:
        print(f"NOT RUN (calibration failed): {f}", file=sys.stderr)
    for f in rep.failed:
        print(f"FAILED (internal error): {f}", file=sys.stderr)
    return 1 if rep.failed else 0

"""Reproduce the paper's §6 (Akbari et al., Fig. 5–12): run every scenario of
``scenarios/paper/``, draw the figures, and check each claim against the numbers measured.

    fjr-mj reproduce [--out DIR] [--quick] [--workers N] [--only NAME ...] [--recording]

writes::

    DIR/REPRODUCTION.md     the claim table (claim, measured number, scenario and run ids,
                            HOLDS / PARTLY / DOES NOT HOLD / NOT MEASURED and why), baselines
    DIR/claims.json         the same rows, machine-readable
    DIR/figures/*.png       the paper's figures (fjr_mj.report)
    DIR/runs/<scenario>/    summary.json and <id>.npz of each scenario (as fjr-mj run writes)

Every number of the claim table is read back from the files under ``DIR/runs`` (summary.json
metrics, or an analysis of the npz arrays in :mod:`fjr_mj.report`), never typed in:
:func:`evaluate_claims` takes only the run folders. The thresholds that turn a number into a
verdict are the module constants below, and REPRODUCTION.md states them.

All runs of all scenarios go through one :func:`fjr_mj.sweep.run_all` (batches; ``--workers``
processes, default 1), as
``fjr-mj run`` does for one scenario. ``--quick`` (CI) shortens every run to ``QUICK_S``
seconds, moves an impact that would fall after the end to half the horizon, and caps Monte
Carlo at ``QUICK_MC_SAMPLES`` samples: the pipeline and the table's shape are exercised, the
numbers are not the paper's.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fjr_mj.report import (
    ReportError,
    RunData,
    RunSet,
    chain_gains,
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

__all__ = [
    "PAPER_SCENARIOS",
    "PROPOSAL",
    "COMPARATOR",
    "Claim",
    "Reproduction",
    "quick_scenario",
    "reproduce",
    "evaluate_claims",
    "write_figures",
    "write_markdown",
    "fmt",
]

#: The scenarios, by built-in name; the folder under DIR/runs is the part after ``paper/``.
PAPER_SCENARIOS: tuple[str, ...] = (
    "paper/fig05_07_steps",
    "paper/fig08_impacts",
    "paper/fig09_frequency_response",
    "paper/fig10_mass",
    "paper/fig11_motor_inertia",
    "paper/fig12_stiffness",
    "paper/monte_carlo_tolerances",
)
#: Controller labels of the paper's proposal and comparator in those scenarios.
PROPOSAL, COMPARATOR = "fl_hinf", "nl_hinf"
FRF_LABELS = {"paper": "fl_paper", "exact": "fl_exact"}

#: "settled by t = 5 s" (Fig. 5) and "compensated at less than 5 s" (Fig. 8).
SETTLE_BY_S = 5.0
#: Impact recovery: |q − q_ref| stays below this after the impact, deg.
IMPACT_BAND_DEG = 1.0
#: "High overshoot": the comparator's exceeds the proposal's by at least this, % of the step.
OVERSHOOT_MARGIN_PCT = 5.0
#: A measured frequency response "differs from theory" beyond these, dB / deg.
FRF_DEV_DB, FRF_DEV_DEG = 1.0, 10.0
#: "Around 0.3 and 0.45 Hz": the band searched for extra poles and zeros, Hz.
FRF_BAND_HZ = (0.2, 0.6)
#: A pole or zero of the linearised loop counts as a designed chain pole within this (relative).
POLE_MATCH_REL = 0.02

QUICK_S = 1.0
QUICK_MC_SAMPLES = 2

HOLDS, PARTLY, FAILS, NOT_MEASURED = "HOLDS", "PARTLY", "DOES NOT HOLD", "NOT MEASURED"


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
        scenario: the scenario folder under ``runs/``.
        run_ids: the runs that measured it.
        measured: the numbers (finite floats), by name; units in the names.
        lower_bounds: names in ``measured`` that are lower bounds (the event did not happen
            within the run: e.g. never settled, the value is the run's length).
        text: the numbers as REPRODUCTION.md shows them.
        verdict: HOLDS, PARTLY, DOES NOT HOLD or NOT MEASURED.
        reason: why.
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

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["run_ids"] = list(self.run_ids)
        d["lower_bounds"] = list(self.lower_bounds)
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
        if not math.isfinite(value):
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


def _claim_fig5_settling(rs: RunSet) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    parts, late = [], []
    for tg in (90.0, 120.0, 180.0):
        r = _run(rs, PROPOSAL, tg)
        st = m.add(f"settling_s@{tg:g}", _settling(r), r, bound=r.duration_s)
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
    if oc >= op + OVERSHOOT_MARGIN_PCT:
        return (
            m,
            text,
            HOLDS,
            f"the comparator overshoots by ≥ {OVERSHOOT_MARGIN_PCT:g} points more",
        )
    if oc > op:
        return (
            m,
            text,
            PARTLY,
            (
                f"the comparator overshoots more, but by less than {OVERSHOOT_MARGIN_PCT:g} points "
                "of the step: not the paper's 'high overshoot'"
            ),
        )
    return m, text, FAILS, "the comparator does not overshoot more than the proposal"


def _need(v: float | None, run: RunData) -> float:
    if v is None:
        raise _Missing(f"run {run.id}: the metric is undefined ({run.status})")
    return v


def _claim_fig5_lag(rs: RunSet) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    p, c = _run(rs, PROPOSAL, 90.0), _run(rs, COMPARATOR, 90.0)
    tp = m.add("t90_s_proposal@90", time_to_fraction(p, 0.9), p, bound=p.duration_s)
    tc = m.add("t90_s_comparator@90", time_to_fraction(c, 0.9), c, bound=c.duration_s)
    sp = m.add("settling_s_proposal@90", _settling(p), p, bound=p.duration_s)
    sc = m.add("settling_s_comparator@90", _settling(c), c, bound=c.duration_s)
    text = (
        f"at 90°, time to 90 % of the step: {COMPARATOR} {m.show('t90_s_comparator@90')} s, "
        f"{PROPOSAL} {m.show('t90_s_proposal@90')} s; settling: {COMPARATOR} "
        f"{m.show('settling_s_comparator@90')} s, {PROPOSAL} {m.show('settling_s_proposal@90')} s"
    )
    later = [tc > tp, sc > sp]
    if all(later):
        return m, text, HOLDS, "the comparator reaches 90 % and settles later"
    if any(later):
        which = "settles later but rises faster" if later[1] else "rises later but settles sooner"
        return m, text, PARTLY, f"the comparator {which}"
    return m, text, FAILS, "the comparator rises and settles sooner than the proposal"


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
    hi180 = vals[("comparator", 180.0)] > vals[("proposal", 180.0)]
    lo90 = vals[("comparator", 90.0)] < vals[("proposal", 90.0)]
    if hi180 and lo90:
        return m, text, HOLDS, "larger error at 180°, smaller at 90° for the comparator"
    if hi180 or lo90:
        ok = "larger at 180°" if hi180 else "smaller at 90°"
        bad = "not smaller at 90°" if hi180 else "not larger at 180°"
        return m, text, PARTLY, f"the comparator's error is {ok} but {bad}"
    return m, text, FAILS, "neither part of the claim"


def _turns(run: RunData) -> float:
    """Reversals of the voltage's direction (sign changes of ΔV beyond 1 mV)."""
    dv = np.diff(run.series("voltage"))
    dv = dv[np.abs(dv) > 1e-3]
    return float(np.count_nonzero(np.diff(np.sign(dv)) != 0)) if dv.size > 1 else 0.0


def _claim_fig7_voltage(rs: RunSet) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    p, c = _run(rs, PROPOSAL, 180.0), _run(rs, COMPARATOR, 180.0)
    out = {}
    for who, r in (("proposal", p), ("comparator", c)):
        out[(who, "tv")] = m.put(f"voltage_tv_V_{who}@180", _need(_metric(r, "voltage_tv_V"), r), r)
        out[(who, "pk")] = m.put(
            f"peak_voltage_V_{who}@180", _need(_metric(r, "peak_voltage_V"), r), r
        )
        if r.has_data:
            m.put(f"voltage_turns_{who}@180", _turns(r), r)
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
    more_tv = out[("comparator", "tv")] > out[("proposal", "tv")]
    more_pk = out[("comparator", "pk")] > out[("proposal", "pk")]
    if more_tv and more_pk:
        return m, text, HOLDS, "the comparator's voltage varies more and peaks higher"
    if more_tv or more_pk:
        return (
            m,
            text,
            PARTLY,
            (
                "the comparator's voltage "
                + ("varies more" if more_tv else "peaks higher")
                + " but "
                + ("does not peak higher" if more_tv else "varies less")
            ),
        )
    return m, text, FAILS, "the opposite: the proposal's voltage varies more and peaks higher"


def _recovery(m: _Measure, rs: RunSet, tg: float) -> float:
    r = _run(rs, PROPOSAL, tg)
    if not r.impacts:
        raise _Missing(f"run {r.id}: no impact within the run")
    try:
        rec = impact_recovery(r, band_deg=IMPACT_BAND_DEG)
    except ReportError as e:
        raise _Missing(str(e)) from None
    m.put(f"impact_peak_deviation_deg@{tg:g}", rec["peak_deviation_deg"], r)
    name = f"impact_recovery_s@{tg:g}"
    return m.add(name, rec["recovery_s"] if rec["recovered"] else None, r, bound=rec["recovery_s"])


def _claim_fig8_fast(rs: RunSet) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    recs = {tg: _recovery(m, rs, tg) for tg in (60.0, 90.0)}
    text = f"{PROPOSAL} back within {IMPACT_BAND_DEG:g}° after the impact: " + ", ".join(
        f"{tg:g}°: {m.show(f'impact_recovery_s@{tg:g}')} s (peak "
        f"{fmt(m.values[f'impact_peak_deviation_deg@{tg:g}'])}°)"
        for tg in recs
    )
    slow = [f"{tg:g}°" for tg, v in recs.items() if v >= SETTLE_BY_S]
    if not slow:
        return m, text, HOLDS, f"both recover within {SETTLE_BY_S:g} s"
    if len(slow) == 1:
        return m, text, PARTLY, f"not within {SETTLE_BY_S:g} s at {slow[0]}"
    return m, text, FAILS, f"neither recovers within {SETTLE_BY_S:g} s"


def _claim_fig8_slow(rs: RunSet) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    recs = {tg: _recovery(m, rs, tg) for tg in (60.0, 90.0, 180.0)}
    text = (
        f"{PROPOSAL} recovery at 180°: {m.show('impact_recovery_s@180')} s (peak "
        f"{fmt(m.values['impact_peak_deviation_deg@180'])}°), against "
        f"{m.show('impact_recovery_s@60')} s at 60° and {m.show('impact_recovery_s@90')} s at 90°"
    )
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
    if not r.has_data:
        raise _Missing(f"run {r.id}: no data")
    g = chain_gains(r)
    if g is None:
        raise _Missing(f"run {r.id}: the controller's info has no outer-loop gains")
    from fjr_mj.report import chain_theory

    fr = frequency_response(r)
    f, h = fr["frequencies_hz"], fr["response"]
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
    out: dict[str, Any] = {"db": db, "deg": deg, "band": band, "run": r}
    try:
        lm = linear_model_response(r, f)
        m.put(f"{mode}_measured_vs_model_dB", float(np.abs(20 * np.log10(np.abs(h / lm))).max()))
        pz = poles_zeros_hz(r)
    except ReportError as e:
        out["model_error"] = str(e)
        return out
    designed = np.roots([1.0, *reversed(g)])
    extra_p = [
        p for p in pz["poles"]
        if np.min(np.abs(designed - p)) > POLE_MATCH_REL * max(abs(p), 1e-9)
    ]  # fmt: skip
    in_band = lambda zs: [abs(z) / (2 * np.pi) for z in zs  # noqa: E731
                          if FRF_BAND_HZ[0] <= abs(z) / (2 * np.pi) <= FRF_BAND_HZ[1]]  # fmt: skip
    out["extra_poles_hz"] = sorted(in_band(extra_p))
    out["zeros_hz"] = sorted(in_band(pz["zeros"]))
    out["all_extra_poles"] = len(extra_p)
    out["all_zeros"] = len(pz["zeros"])
    m.put(f"{mode}_model_extra_poles_in_band", float(len(out["extra_poles_hz"])))
    m.put(f"{mode}_model_zeros_in_band", float(len(out["zeros_hz"])))
    for i, v in enumerate(out["extra_poles_hz"]):
        m.put(f"{mode}_model_extra_pole{i + 1}_Hz", v)
    for i, v in enumerate(out["zeros_hz"]):
        m.put(f"{mode}_model_zero{i + 1}_Hz", v)
    return out


def _frf_text(m: _Measure, mode: str, out: dict[str, Any]) -> str:
    v = m.values
    s = (
        f"{FRF_LABELS[mode]}: measured vs four-repeated-pole theory up to "
        f"{fmt(v[f'{mode}_max_dev_from_theory_dB'])} dB (at "
        f"{fmt(v[f'{mode}_max_dev_from_theory_at_Hz'])} Hz) / "
        f"{fmt(v[f'{mode}_max_dev_from_theory_deg'])}°"
    )
    if "model_error" in out:
        return s + f"; linearised loop unavailable ({out['model_error']})"
    hz = lambda xs: ", ".join(f"{fmt(x)} Hz" for x in xs) or "none"  # noqa: E731
    return s + (
        f"; linearised loop (python-control, matches the measurement within "
        f"{fmt(v[f'{mode}_measured_vs_model_dB'])} dB): poles besides the designed four in "
        f"{FRF_BAND_HZ[0]:g}–{FRF_BAND_HZ[1]:g} Hz: {hz(out['extra_poles_hz'])}; zeros there: "
        f"{hz(out['zeros_hz'])}"
    )


def _kd_note(m: _Measure, out: dict[str, Any], mode: str) -> str:
    """', one at K/D = … Hz (the joint's spring/damper corner)' when a zero sits there."""
    r = out["run"]
    try:
        j = (r.meta or {})["params"]["joint"][0]
        kd = float(j["stiffness"]) / float(j["damping"]) / (2 * np.pi)
    except (KeyError, IndexError, TypeError, ZeroDivisionError):
        return ""
    m.put(f"{mode}_K_over_D_Hz", kd)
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
    if deviates and features:
        return (
            m,
            text,
            HOLDS,
            (
                "the measured response leaves the four-pole theory in the band and the linearised "
                "loop has poles/zeros there" + _kd_note(m, out, "paper")
            ),
        )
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


def _robust(rs: RunSet, name: str) -> tuple[_Measure, str, str, str]:
    m = _Measure()
    runs = [r for r in rs.runs if r.controller == PROPOSAL]
    if not runs:
        raise _Missing(f"no run of {PROPOSAL!r}")
    failed = [r for r in runs if r.status == "failed" or r.metrics is None]
    if failed:
        raise _Missing(f"run {failed[0].id} failed: {failed[0].reason}")
    bounded = [r for r in runs if r.status == "completed"]
    settled = [r for r in bounded if _settling(r) is not None]
    m.put("runs", float(len(runs)))
    m.put("bounded", float(len(bounded)))
    m.put("settled", float(len(settled)))
    for r in runs:
        m.ids.append(r.id)
    worst_st = max((_settling(r) or math.inf) for r in runs)
    m.add("worst_settling_s", None if math.isinf(worst_st) else worst_st, runs[0],
          bound=max(r.duration_s for r in runs))  # fmt: skip
    sse = [_metric(r, "steady_state_error_deg") for r in bounded]
    sse_v = [x for x in sse if x is not None]
    if sse_v:
        m.put("worst_steady_error_deg", max(sse_v))
    os_v = [x for x in (_metric(r, "overshoot_pct") for r in bounded) if x is not None]
    if os_v:
        m.put("worst_overshoot_pct", max(os_v))
    worst = max(bounded, key=lambda r: _metric(r, "steady_state_error_deg") or 0.0, default=None)
    text = (
        f"{PROPOSAL} over {name}: {len(bounded)}/{len(runs)} bounded, {len(settled)}/{len(runs)} "
        f"settle (2 %) within the run; worst settling {m.show('worst_settling_s')} s"
    )
    if sse_v:
        text += f", worst steady error {fmt(max(sse_v))}°"
        if worst is not None:
            where = (
                f"sample {worst.mc_sample}"
                if worst.mc_sample is not None
                else (rs.sweep_label(worst) or worst.id)
            )
            text += f" ({where}, "
            text += f"{worst.target_deg:g}°)"
    if os_v:
        text += f", worst overshoot {fmt(max(os_v))} %"
    if len(bounded) < len(runs):
        return m, text, FAILS, f"{len(runs) - len(bounded)} run(s) diverged"
    if len(settled) < len(runs):
        return (
            m,
            text,
            PARTLY,
            (
                "stable at every point (the paper's 'guarantee the system stability'), but not "
                "every run reaches the 2 % band: steady errors remain at the extremes"
            ),
        )
    return m, text, HOLDS, "every point stays bounded and settles within the run"


_Evaluator = Callable[[RunSet], tuple[_Measure, str, str, str]]

#: (key, figure, claim, scenario folder, evaluator)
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
)  # fmt: skip


def evaluate_claims(runs_root: str | Path) -> list[Claim]:
    """Evaluate every claim from the run folders under ``runs_root`` (``<scenario>/summary.json``
    and its npz files) alone.

    A claim whose scenario folder, run or data is missing is NOT MEASURED with the reason.
    """
    root = Path(runs_root)
    sets: dict[str, RunSet | str] = {}
    rows = []
    for key, fig, text, scn, fn in CLAIMS:
        if scn not in sets:
            try:
                sets[scn] = load_runs(root / scn)
            except ReportError as e:
                sets[scn] = str(e)
        rs = sets[scn]
        if isinstance(rs, str):
            rows.append(Claim(key, fig, text, scn, (), {}, (), "", NOT_MEASURED, rs))
            continue
        try:
            m, shown, verdict, reason = fn(rs)
        except _Missing as e:
            rows.append(Claim(key, fig, text, scn, (), {}, (), "", NOT_MEASURED, str(e)))
            continue
        rows.append(
            Claim(key, fig, text, scn, tuple(m.ids), dict(m.values), tuple(m.lower), shown,
                  verdict, reason)
        )  # fmt: skip
    return rows


# --------------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------------


def folder_name(scenario: str) -> str:
    """``paper/fig05_07_steps`` -> ``fig05_07_steps`` (the folder under ``runs/``)."""
    return scenario.replace("\\", "/").rstrip("/").split("/")[-1].removesuffix(".yaml")


def quick_scenario(scn: Any, *, horizon_s: float = QUICK_S, mc_samples: int = QUICK_MC_SAMPLES):
    """A copy of ``scn`` for ``--quick``: duration ≤ ``horizon_s``, impacts after the end moved
    to half the horizon (so that the impact analysis still has one), Monte Carlo capped."""
    from fjr_mj.scenario import parse_scenario

    data = scn.model_dump(by_alias=True, exclude_unset=True)
    t_end = min(float(scn.duration_s), float(horizon_s))
    data["duration_s"] = t_end
    data["name"] = scn.resolved().name
    if "disturbances" in data:
        moved = []
        for d in data["disturbances"]:
            d = dict(d)
            if d["at_s"] >= t_end:
                d["at_s"] = 0.5 * t_end
                d["duration_s"] = min(d.get("duration_s", 0.05), 0.25 * t_end)
            moved.append(d)
        data["disturbances"] = moved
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


def reproduce(
    out_dir: str | Path = "reproduction",
    *,
    quick: bool = False,
    quick_s: float = QUICK_S,
    workers: int | None = None,
    scenarios: Sequence[str] | None = None,
    recording: bool = False,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> Reproduction:
    """Run the paper's scenarios, write runs/, figures/, claims.json and REPRODUCTION.md.

    Args:
        out_dir: the output folder (created).
        quick: short horizons for CI (see :func:`quick_scenario`).
        quick_s: the quick horizon, s.
        workers: processes for all batches together (default 1: one process, each batch
            stepped on one thread per CPU).
        scenarios: built-in names or paths (default :data:`PAPER_SCENARIOS`). Claims are
            evaluated from every scenario folder under ``out_dir/runs``, so running a subset
            into an existing reproduction refreshes those folders and keeps the others (the
            Scenarios table of REPRODUCTION.md says which mode each folder came from); a claim
            whose folder is absent is NOT MEASURED.
        recording: also write each scenario's ``recording.rrd``.
        progress: a progress bar on a TTY.
        log: where to print progress lines (None: nowhere).

    Returns:
        A :class:`Reproduction`.

    Raises:
        ScenarioError: a scenario does not load.
    """
    from fjr_mj.scenario import expand, load_scenario
    from fjr_mj.sweep import run_all, write_outputs

    say = log or (lambda s: None)
    out = Path(out_dir)
    names = tuple(scenarios) if scenarios is not None else PAPER_SCENARIOS
    loaded = []
    for name in names:
        scn = load_scenario(name)
        if quick:
            scn = quick_scenario(scn, horizon_s=quick_s)
        loaded.append((folder_name(name), scn, expand(scn)))
    specs = [s for _, _, sp in loaded for s in sp]
    n = workers if workers is not None else 1
    n = max(1, min(n, len(specs)))
    say(f"reproduce: {len(loaded)} scenario(s), {len(specs)} run(s) as batches, {n} process(es)"
        + (f", quick ({quick_s:g} s horizons)" if quick else ""))  # fmt: skip
    t0 = time.perf_counter()
    outcomes = run_all(specs, workers=n, progress=progress)
    wall = time.perf_counter() - t0
    failed = []
    i = 0
    for folder, scn, sp in loaded:
        mine = outcomes[i : i + len(sp)]
        i += len(sp)
        run_dir = out / "runs" / folder
        write_outputs(scn.resolved().name, mine, run_dir, recording=recording)
        mode = {"quick": quick, "duration_s": scn.duration_s, "runs": len(sp)}
        (run_dir / "reproduce.json").write_text(json.dumps(mode) + "\n", encoding="utf-8")
        failed += [f"{folder}/{o.id}: {o.reason}" for o in mine if o.failed]
    say(f"reproduce: runs done in {wall:.1f} s; drawing figures")
    figures = write_figures(out / "runs", out / "figures")
    claims = evaluate_claims(out / "runs")
    rep = Reproduction(
        out_dir=out, claims=claims, figures=figures, n_runs=len(specs), wall_s=wall, workers=n,
        quick=quick, scenarios=names, failed=tuple(failed),
    )  # fmt: skip
    (out / "claims.json").write_text(
        json.dumps([c.to_json() for c in claims], indent=2) + "\n", encoding="utf-8"
    )
    write_markdown(rep, out / "REPRODUCTION.md")
    say(f"reproduce: wrote {out / 'REPRODUCTION.md'} in {time.perf_counter() - t0:.1f} s")
    return rep


# --------------------------------------------------------------------------------------------
# Figures and REPRODUCTION.md
# --------------------------------------------------------------------------------------------

_PAIR = [PROPOSAL, COMPARATOR]
_PAIR_NOTE = f"proposal {PROPOSAL} solid, comparator {COMPARATOR} dashed"


def write_figures(runs_root: str | Path, fig_dir: str | Path) -> list[Path]:
    """The paper's figures from the run folders present under ``runs_root``."""
    root, figs = Path(runs_root), Path(fig_dir)
    out: list[Path] = []

    def rs_of(name: str) -> RunSet | None:
        try:
            return load_runs(root / name)
        except ReportError:
            return None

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
    if (rs := rs_of("fig08_impacts")) is not None:
        out.append(plot_impacts(rs, figs / "fig08_impacts.png",
                                title="Fig. 8: impacts on the link at 60°, 90°, 180°"))  # fmt: skip
    if (rs := rs_of("fig09_frequency_response")) is not None:
        out.append(plot_bode(rs, figs / "fig09_frequency_response.png",
                             title="Fig. 9: frequency response of the linearized loop, "
                             "q_ref → q_link"))  # fmt: skip
    for name, fig, what in (
        ("fig10_mass", "Fig. 10", "link mass ×0.5/×1/×1.5 (m·l ± 50 %)"),
        ("fig11_motor_inertia", "Fig. 11", "motor inertia ×0.8/×1/×1.2 (J ± 20 %)"),
        ("fig12_stiffness", "Fig. 12", "joint stiffness ×0.8/×1/×1.2 (K ± 20 %)"),
        ("monte_carlo_tolerances", "Added", "Monte Carlo within Tables I–II tolerances"),
    ):
        if (rs := rs_of(name)) is not None:
            out.append(plot_sweep(rs, figs / f"{name}.png", title=f"{fig}: {what}"))
    return out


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
                rec = impact_recovery(r, band_deg=IMPACT_BAND_DEG)
                row += [
                    fmt(rec["recovery_s"], not rec["recovered"]),
                    fmt(rec["peak_deviation_deg"]),
                ]
            except ReportError:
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
                    f"> {fmt(max(r.duration_s for r in runs))}") if runs else "–"  # fmt: skip
        sse = [x for x in (_metric(r, "steady_state_error_deg") for r in ok) if x is not None]
        osv = [x for x in (_metric(r, "overshoot_pct") for r in ok) if x is not None]
        lines.append(
            f"| {c} | {len(ok)}/{len(runs)} | {len(settled)}/{len(runs)} | {worst_st} | "
            f"{fmt(max(sse)) if sse else '–'} | {fmt(max(osv)) if osv else '–'} |"
        )
    return lines


def write_markdown(rep: Reproduction, path: str | Path) -> Path:
    """REPRODUCTION.md: the claim table, the details, the baselines, the figures."""
    from fjr_mj import __version__

    out = Path(path)
    rows = rep.claims
    counts = {v: sum(c.verdict == v for c in rows) for v in (HOLDS, PARTLY, FAILS, NOT_MEASURED)}
    L: list[str] = [
        "# Reproduction of Akbari et al., §6 (Fig. 5–12)",
        "",
        f"Generated by `fjr-mj reproduce{' --quick' if rep.quick else ''}` (fjr_mj "
        f"{__version__}): {rep.n_runs} runs of {len(rep.scenarios)} scenarios "
        f"(`scenarios/paper/`) in {rep.wall_s:.0f} s on {rep.workers} worker(s). Every number "
        "below is read back from the run outputs under `runs/` (summary.json metrics, or the "
        "npz arrays through `fjr_mj.report`); `claims.json` holds the same rows.",
        "",
    ]
    if rep.quick:
        L += [
            "> **Quick mode**: every run is cut to a short horizon, impacts are moved inside it "
            "and Monte Carlo is capped. The pipeline ran; the numbers and verdicts below are "
            "**not** a reproduction of the paper. Run `fjr-mj reproduce` without `--quick`.",
            "",
        ]
    L += [
        f"Verdicts: {counts[HOLDS]} HOLDS, {counts[PARTLY]} PARTLY, {counts[FAILS]} DOES NOT "
        f"HOLD, {counts[NOT_MEASURED]} NOT MEASURED.",
        "",
        "Proposal = `fl_hinf` (feedback linearization + Taylor-series nonlinear H∞, the "
        "paper's 4-chain linearization), comparator = `nl_hinf` (the series on the nonlinear "
        "plant), both with the defaults of `controllers/hinf.py`; plant preset `paper_sec6` "
        "(m = 0.7 kg, L = 0.55 m).",
        "",
        "| # | Fig. | claim | measured | scenario / runs | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for i, c in enumerate(rows, 1):
        ids = ", ".join(f"`{x}`" for x in c.run_ids[:4])
        if len(c.run_ids) > 4:
            ids += f" … ({len(c.run_ids)} runs)"
        L.append(
            f"| {i} | {c.figure} | {_md(c.claim)} | {_md(c.text or '–')} | `{c.scenario}`"
            f"{': ' + ids if ids else ''} | **{c.verdict}**: {_md(c.reason)} |"
        )
    L += [
        "",
        "## How the numbers become verdicts",
        "",
        f'- Settling: the 2 % band of the step (`settling_time_s`); "by 5 s" = at most '
        f"{SETTLE_BY_S:g} s. `>` marks a lower bound: it never happened within the run.",
        f"- High overshoot (Fig. 5): the comparator's overshoot at least {OVERSHOOT_MARGIN_PCT:g}"
        " points of the step above the proposal's; above it by less is PARTLY.",
        "- Lag (Fig. 5): time to 90 % of the step and settling time, both later = HOLDS.",
        "- Tracking error (Fig. 6): IAE = ∫|q_ref − q| dt (`iae_rad_s`).",
        "- Voltage (Fig. 7): total variation Σ|ΔV| (`voltage_tv_V`) and peak |V| "
        "(`peak_voltage_V`); direction reversals of V are shown for information.",
        f"- Impact recovery (Fig. 8): time from the impact until |q − q_ref| stays below "
        f'{IMPACT_BAND_DEG:g}°; "less than 5 s" = below {SETTLE_BY_S:g} s, "long" = '
        f"{SETTLE_BY_S:g} s or more (slowest of the three but under {SETTLE_BY_S:g} s: PARTLY). "
        "Impact: 3 N m for 50 ms at t = 4 s (the paper gives no size; see the scenario file).",
        f"- Frequency response (Fig. 9): the measured q_ref → q_link response (least squares on"
        f" the multisine's frequencies over whole periods) against the theory k0/(s⁴ + k3 s³ + "
        f'k2 s² + k1 s + k0) of the outer loop\'s gains; "differs" = more than {FRF_DEV_DB:g} dB'
        f" or {FRF_DEV_DEG:g}°. Poles and zeros are those of the loop linearised by "
        f"python-control (`fjr_mj.linear.closed_loop_statespace`, rebuilt from the run's "
        f"meta), searched in {FRF_BAND_HZ[0]:g}–{FRF_BAND_HZ[1]:g} Hz; a pole within "
        f"{100 * POLE_MATCH_REL:g} % of a designed one is not extra.",
        "- Robustness (Fig. 10–12, Monte Carlo): every run of the proposal bounded and settled "
        "(2 %) within the run = HOLDS; all bounded but some not settled = PARTLY (stable, with "
        "steady errors); any diverged = DOES NOT HOLD. m·l ± 50 % is a scale of the plant's "
        "link.mass (the gravity torque m g lc scales; the inertia I is kept).",
        "",
    ]
    L += ["## Scenarios", "", "| folder | runs | horizon s | mode |", "|---|---|---|---|"]
    mixed = False
    for folder in sorted({c.scenario for c in rows}):
        try:
            mode = json.loads((rep.out_dir / "runs" / folder / "reproduce.json").read_text())
        except (OSError, json.JSONDecodeError):
            L.append(f"| `{folder}` | – | – | not run |")
            continue
        mixed = mixed or bool(mode.get("quick")) != rep.quick
        L.append(
            f"| `{folder}` | {mode.get('runs')} | {mode.get('duration_s'):g} | "
            f"{'quick' if mode.get('quick') else 'full'} |"
        )
    if mixed:
        L += ["", "> **Mixed**: some folders come from an earlier run in the other mode."]
    L += [""]
    L += ["## Baselines and the comparator on the same scenarios", ""]
    root = rep.out_dir / "runs"
    for folder, title, imp in (
        ("fig05_07_steps", "Steps (Fig. 5–7)", False),
        ("fig08_impacts", "Impacts (Fig. 8)", True),
    ):
        try:
            rs = load_runs(root / folder)
        except ReportError:
            continue
        L += [f"### {title}: `{folder}`", "", *_baseline_table(rs, impacts=imp), ""]
    for folder, title in (
        ("fig10_mass", "m·l ± 50 % (Fig. 10)"),
        ("fig11_motor_inertia", "J ± 20 % (Fig. 11)"),
        ("fig12_stiffness", "K ± 20 % (Fig. 12)"),
        ("monte_carlo_tolerances", "Monte Carlo, Tables I–II tolerances"),
    ):
        try:
            rs = load_runs(root / folder)
        except ReportError:
            continue
        L += [f"### {title}: `{folder}`", "", *_robust_table(rs), ""]
    if rep.failed:
        L += ["## Runs that failed (internal errors)", ""]
        L += [f"- {x}" for x in rep.failed] + [""]
    L += ["## Figures", ""]
    for p in rep.figures:
        rel = p.relative_to(rep.out_dir) if p.is_relative_to(rep.out_dir) else p
        L.append(f"- [{p.stem}]({rel.as_posix()})")
    L.append("")
    out.write_text("\n".join(L), encoding="utf-8")
    return out


def main_cli(args: Any) -> int:
    """The body of ``fjr-mj reproduce`` (called from :mod:`fjr_mj.cli`)."""
    rep = reproduce(
        args.out,
        quick=args.quick,
        workers=args.workers,
        scenarios=args.only or None,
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
            print(f"{c.key.ljust(width)}  {c.verdict:13s}  {c.text or c.reason}")
    for f in rep.failed:
        print(f"FAILED (internal error): {f}", file=sys.stderr)
    return 1 if rep.failed else 0

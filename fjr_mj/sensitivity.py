"""What would flip each verdict of the reproduction: its rule's thresholds and the alternative
rules a reviewer could pick, each with the value at which the verdict changes.

Every verdict of :mod:`fjr_mj.reproduce` compares measured numbers with thresholds (a
deadline, a margin, a band). A verdict changes exactly where a threshold crosses one of the
numbers it is compared with, so the flip points are read off the claim's own measured values,
with no further simulation. For each threshold this module lists the range a reviewer could
reasonably choose instead (stated with the threshold), the value inside or outside it where the
verdict flips, and the verdict beyond; for each alternative rule (t10 instead of t90, one
criterion instead of two), the verdict it gives.

A flip inside its listed range makes the verdict a knife edge: :func:`knife_edge` says so and
the report writes it into the verdict cell.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

__all__ = ["Flip", "flips_for", "knife_edge", "flip_text"]

HOLDS, PARTLY, FAILS = "HOLDS", "PARTLY", "DOES NOT HOLD"


@dataclass(frozen=True)
class Flip:
    """One way a verdict could change.

    Attributes:
        rule: the threshold or rule, in words, with its unit (``"deadline of 'settles by', s"``).
        used: the threshold as the verdict used it (a number), or the rule's name.
        low, high: the range of the threshold a reviewer could reasonably choose (None for an
            alternative rule).
        flips_at: the threshold at which the verdict changes (None: it does not change for any
            value, or the entry is an alternative rule).
        verdict: the verdict beyond ``flips_at`` (for a threshold) or under the rule.
        inside: the verdict changes inside [low, high] (a threshold), or the alternative rule
            gives another verdict than the one reported.
    """

    rule: str
    used: float | str
    low: float | None
    high: float | None
    flips_at: float | None
    verdict: str
    inside: bool

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _g(x: float) -> str:
    return f"{x:.3g}"


def flip_text(f: Mapping[str, Any], *, bold: bool = True) -> str:
    """One sentence for a flip record (its JSON form); ``bold`` marks the verdict for
    Markdown."""
    b = "**" if bold else ""
    if f["low"] is None:
        return f"under {f['rule']}: {b}{f['verdict']}{b}"
    rng = f"{_g(f['low'])}–{_g(f['high'])}"
    if f["flips_at"] is None:
        return f"{f['rule']} {_g(f['used'])} (range {rng}): never flips"
    where = "inside" if f["inside"] else "outside"
    side = "below" if f["flips_at"] < f["used"] else "above"
    return (
        f"{f['rule']} {_g(f['used'])} (range {rng}): {b}{f['verdict']}{b} {side} "
        f"{_g(f['flips_at'])}, {where} the range"
    )


def knife_edge(flips: Sequence[Mapping[str, Any]]) -> list[str]:
    """The flips that change the verdict inside their own range, as sentences."""
    return [flip_text(f, bold=False) for f in flips if f["inside"]]


def _threshold(
    rule: str,
    used: float,
    rng: tuple[float, float],
    verdict_at: Callable[[float], str],
    candidates: Sequence[float],
) -> Flip:
    """The flip of a threshold nearest to ``used``: the verdict is re-evaluated just beyond
    each candidate crossing (the measured values it is compared with), on either side."""
    here = verdict_at(used)
    best: tuple[float, str] | None = None
    for c in sorted({float(x) for x in candidates if math.isfinite(x) and x > 0}):
        for side in (c * (1 - 1e-9), c * (1 + 1e-9)):
            v = verdict_at(side)
            if v != here and (best is None or abs(side - used) < abs(best[0] - used)):
                best = (c, v)
    lo, hi = rng
    if best is None:
        return Flip(rule, used, lo, hi, None, here, False)
    return Flip(rule, used, lo, hi, best[0], best[1], lo <= best[0] <= hi)


def _alt(rule: str, verdict: str, reported: str) -> Flip:
    return Flip(rule, rule, None, None, None, verdict, verdict != reported)


def _get(m: Mapping[str, float], key: str) -> float:
    return float(m.get(key, math.nan))


# --------------------------------------------------------------------------------------------
# Per claim. Each takes the claim's measured values and the constants its rule used.
# --------------------------------------------------------------------------------------------


def _settling(m: Mapping[str, float], c: Mapping[str, Any], reported: str) -> list[Flip]:
    st = [_get(m, f"settling_s@{tg:g}") for tg in (90, 120, 180)]

    def at(d: float) -> str:
        late = sum(s > d for s in st)
        return HOLDS if late == 0 else FAILS if late == len(st) else PARTLY

    d = float(c["SETTLE_BY_S"])
    return [_threshold("deadline of 'settles by', s", d, (0.8 * d, 1.2 * d), at, st)]


def _overshoot(m: Mapping[str, float], c: Mapping[str, Any], reported: str) -> list[Flip]:
    op, oc = _get(m, "overshoot_pct_proposal@180"), _get(m, "overshoot_pct_comparator@180")
    hi, mg = float(c["HIGH_OVERSHOOT_PCT"]), float(c["OVERSHOOT_MARGIN_PCT"])

    def verdict(h: float, g: float) -> str:
        a, b = oc >= h, oc >= op + g
        return HOLDS if a and b else PARTLY if a or b else FAILS

    return [
        _threshold("'high' overshoot, % of the step", hi, (5.0, 20.0),
                   lambda h: verdict(h, mg), [oc]),
        _threshold("overshoot margin over the proposal, points", mg, (2.0, 10.0),
                   lambda g: verdict(hi, g), [oc - op]),
    ]  # fmt: skip


def _lag(m: Mapping[str, float], c: Mapping[str, Any], reported: str) -> list[Flip]:
    margin = float(c["LAG_MARGIN_S"])

    def later(f: int, mg: float = margin) -> bool:
        return _get(m, f"t{f}_s_comparator@90") > _get(m, f"t{f}_s_proposal@90") + mg

    out = [
        _alt(f"the t{f} rule alone (time to {f} % of the step)",
             HOLDS if later(f) else FAILS, reported)
        for f in (10, 50, 90)
    ]  # fmt: skip

    def at(mg: float) -> str:
        a, b = later(50, mg), later(90, mg)
        return HOLDS if a and b else PARTLY if b else FAILS

    gaps = [_get(m, f"t{f}_s_comparator@90") - _get(m, f"t{f}_s_proposal@90") for f in (50, 90)]
    out.append(_threshold("lag margin, s", margin, (0.01, 0.2), at, gaps))
    return out


def _ratio_flip(rule: str, rel: float, a: float, b: float) -> float:
    """The relative margin at which 'a larger than b by more than rel' changes: a / b − 1."""
    return a / b - 1.0 if b > 0 else math.inf


def _error(m: Mapping[str, float], c: Mapping[str, Any], reported: str) -> list[Flip]:
    rel = float(c["COMPARE_REL"])
    ic180, ip180 = _get(m, "iae_rad_s_comparator@180"), _get(m, "iae_rad_s_proposal@180")
    ic90, ip90 = _get(m, "iae_rad_s_comparator@90"), _get(m, "iae_rad_s_proposal@90")

    def at(r: float) -> str:
        a, b = ic180 > ip180 * (1 + r), ip90 > ic90 * (1 + r)
        return HOLDS if a and b else PARTLY if a or b else FAILS

    cands = [_ratio_flip("", rel, ic180, ip180), _ratio_flip("", rel, ip90, ic90)]
    return [_threshold("'larger' margin, relative", rel, (0.0, 0.1), at, cands)]


def _voltage(m: Mapping[str, float], c: Mapping[str, Any], reported: str) -> list[Flip]:
    rel = float(c["COMPARE_REL"])
    tc, tp = _get(m, "voltage_tv_V_comparator@180"), _get(m, "voltage_tv_V_proposal@180")
    pc, pp = _get(m, "peak_voltage_V_comparator@180"), _get(m, "peak_voltage_V_proposal@180")

    def at(r: float) -> str:
        a, b = tc > tp * (1 + r), pc > pp * (1 + r)
        return HOLDS if a and b else PARTLY if a or b else FAILS

    cands = [_ratio_flip("", rel, tc, tp), _ratio_flip("", rel, pc, pp)]
    return [_threshold("'more' margin, relative", rel, (0.0, 0.1), at, cands)]


def _recovery_fast(m: Mapping[str, float], c: Mapping[str, Any], reported: str) -> list[Flip]:
    rec = [_get(m, f"impact_recovery_s@{tg}") for tg in (60, 90)]

    def at(d: float) -> str:
        slow = sum(r >= d for r in rec)
        return HOLDS if slow == 0 else PARTLY if slow == 1 else FAILS

    d = float(c["SETTLE_BY_S"])
    return [_threshold("recovery deadline, s", d, (0.8 * d, 1.2 * d), at, rec)]


def _recovery_slow(m: Mapping[str, float], c: Mapping[str, Any], reported: str) -> list[Flip]:
    r60, r90, r180 = (_get(m, f"impact_recovery_s@{tg}") for tg in (60, 90, 180))

    def at(d: float) -> str:
        if r180 >= d:
            return HOLDS
        return PARTLY if r180 > max(r60, r90) else FAILS

    d = float(c["SETTLE_BY_S"])
    return [_threshold("'long' recovery, s", d, (0.8 * d, 1.2 * d), at, [r180])]


def _frf(mode: str) -> Callable[[Mapping[str, float], Mapping[str, Any], str], list[Flip]]:
    """Fig. 9: the 'deviates from theory' criterion (gain beyond FRF_DEV_DB or phase beyond
    FRF_DEV_DEG; over the band for the paper mode, anywhere for the exact one)."""

    def flips(m: Mapping[str, float], c: Mapping[str, Any], reported: str) -> list[Flip]:
        key = "band" if mode == "paper" else "max"
        db = _get(m, f"{mode}_{key}_dev_from_theory_dB")
        deg = _get(m, f"{mode}_{key}_dev_from_theory_deg")
        t_db, t_deg = float(c["FRF_DEV_DB"]), float(c["FRF_DEV_DEG"])
        features = (_get(m, f"{mode}_model_extra_poles_in_band") > 0
                    or _get(m, f"{mode}_model_zeros_in_band") > 0)  # fmt: skip
        kept = _get(m, f"{mode}_model_designed_poles_kept") >= 4

        def verdict(a: float, b: float) -> str:
            dev = db > a or deg > b
            if mode == "exact":
                # with poles besides the designed four it fails whatever the deviation
                return reported if reported == FAILS else (PARTLY if dev else HOLDS)
            if dev and features:
                return HOLDS if kept else PARTLY
            return PARTLY if dev or features else FAILS

        return [
            _threshold("'deviates from theory' in gain, dB", t_db, (0.5, 3.0),
                       lambda a: verdict(a, t_deg), [db]),
            _threshold("'deviates from theory' in phase, deg", t_deg, (5.0, 30.0),
                       lambda b: verdict(t_db, b), [deg]),
        ]  # fmt: skip

    return flips


def _robust(m: Mapping[str, float], c: Mapping[str, Any], reported: str) -> list[Flip]:
    out: list[Flip] = []
    runs = _get(m, "runs")
    settled = _get(m, "settled")
    if math.isfinite(runs) and math.isfinite(settled) and settled < runs:
        out.append(_alt("a rule that asks only boundedness (the paper's 'stability')",
                        HOLDS, reported))  # fmt: skip
        moving, steady = _get(m, "still_moving"), _get(m, "steady_error")
        if moving > 0 and steady == 0 and _get(m, "bounded") == runs:
            out.append(_alt("a rule that accepts a run still converging at its end",
                            HOLDS, reported))  # fmt: skip
    return out


_BY_KEY: dict[str, Callable[[Mapping[str, float], Mapping[str, Any], str], list[Flip]]] = {
    "fig5_settling": _settling,
    "fig5_overshoot": _overshoot,
    "fig5_lag": _lag,
    "fig6_error": _error,
    "fig7_voltage": _voltage,
    "fig8_fast": _recovery_fast,
    "fig8_slow": _recovery_slow,
    "fig9_paper": _frf("paper"),
    "fig9_exact": _frf("exact"),
    "fig10_mass": _robust,
    "fig11_motor_inertia": _robust,
    "fig12_stiffness": _robust,
    "mc_tolerances": _robust,
}


def flips_for(
    key: str, measured: Mapping[str, float], verdict: str, constants: Mapping[str, Any]
) -> list[dict[str, Any]]:
    """The flip records (JSON) of claim ``key``, from its measured values and the rule's
    ``constants`` (the module constants of :mod:`fjr_mj.reproduce` by name). A claim not
    measured, or of a key this module does not know, has none."""
    fn = _BY_KEY.get(key)
    if fn is None or not measured:
        return []
    try:
        return [f.to_json() for f in fn(measured, constants, verdict)]
    except (KeyError, ValueError, ZeroDivisionError):
        return []


def pulse_flips(
    key: str,
    rows: Sequence[Mapping[str, Any]],
    *,
    controller: str,
    used_nm: float,
    deadline_s: float,
    reported: str,
) -> list[dict[str, Any]]:
    """The Fig. 8 verdicts over the impact's size, from the rows of
    :func:`fjr_mj.impact_study.impact_size_study`: the pulse torque at which the verdict of
    ``key`` (``fig8_fast`` or ``fig8_slow``) changes, by linear interpolation of the recovery
    times between the study's torques. Range: the study's torques."""
    from fjr_mj.impact_study import crossing

    sel = [r for r in rows if r.get("controller") == controller]
    torques = sorted({float(r["torque_Nm"]) for r in sel})
    if key not in ("fig8_fast", "fig8_slow") or len(torques) < 2:
        return []

    def rec(tq: float, tg: float) -> float | None:
        hit = [r for r in sel if r["torque_Nm"] == tq and r["target_deg"] == tg]
        return hit[0]["recovery_s"] if hit else None

    inf = math.inf
    if key == "fig8_slow":
        ys = [rec(tq, 180.0) for tq in torques]
        beyond = HOLDS if reported != HOLDS else PARTLY
    else:
        ys = [max(rec(tq, 60.0) or inf, rec(tq, 90.0) or inf) for tq in torques]
        beyond = PARTLY if reported == HOLDS else HOLDS
    at = crossing(torques, ys, deadline_s)
    lo, hi = torques[0], torques[-1]
    f = Flip("impact pulse torque (50 ms), N m", used_nm, lo, hi, at,
             beyond if at is not None else reported, at is not None and lo <= at <= hi)
    return [f.to_json()]


def load_flips(rows: Sequence[Mapping[str, Any]], *, used_nm: float) -> list[dict[str, Any]]:
    """The load claim's verdict over the load's size, from the rows of
    :func:`fjr_mj.load_study.load_study`: at a load L, each (law, set-point) counts as
    removing it when the study removed the largest load it tried at or below L; HOLDS when all
    do, DOES NOT HOLD when none does. Range: the study's loads."""
    if not rows:
        return []
    pairs = sorted({(r["controller"], r["target_deg"]) for r in rows})

    def at(load: float) -> str:
        ok = []
        for lab, tg in pairs:
            sel = [r for r in rows if r["controller"] == lab and r["target_deg"] == tg
                   and r["load_Nm"] <= load]  # fmt: skip
            ok.append(True if not sel else bool(max(sel, key=lambda r: r["load_Nm"])["removed"]))
        return HOLDS if all(ok) else FAILS if not any(ok) else PARTLY

    loads = [float(r["load_Nm"]) for r in rows]
    f = _threshold("constant load, N m", used_nm, (min(loads), max(loads)), at, loads)
    return [f.to_json()]


def effort_matched_flips(front: Any, *, rel: float, reported: str,
                         proposal: str = "fl_hinf",
                         comparator: str = "nl_hinf") -> list[dict[str, Any]]:
    """Claim 5 (Fig. 7: the comparator's voltage alternates more, with larger peaks) judged at
    matched effort on the steps' front (:class:`fjr_mj.front.Front`): at the geometric middle
    of the two laws' common range of one effort measure, the other two measures of each law
    are read off its curve (:func:`fjr_mj.front_compare.curve_at`, log-log) and compared with
    the claim's own rule (more by ``rel``). One alternative rule per matching: peak-matched
    (only the variation can differ), energy-matched, TV-matched (only the peak can differ)."""
    from fjr_mj.front_compare import curve_at

    try:
        p, c = front.curve(proposal), front.curve(comparator)
    except KeyError:
        return []
    out = []
    axes = {"peak": "peak_voltage_V:worst", "energy": "voltage_energy_V2s:mean",
            "TV": "voltage_tv_V:mean"}  # fmt: skip
    for name, x in axes.items():
        spans = []
        for cv in (p, c):
            xs = [q.values.get(x) for q in cv.points if q.usable and q.values.get(x)]
            spans.append((min(xs), max(xs)) if xs else None)
        if None in spans or max(s[0] for s in spans) > min(s[1] for s in spans):
            continue
        mid = math.sqrt(max(s[0] for s in spans) * min(s[1] for s in spans))
        val = {}
        for k in ("peak", "TV"):
            if k == name:
                continue
            vp, vc = curve_at(p, x, mid, axes[k]), curve_at(c, x, mid, axes[k])
            if vp is None or vc is None:
                break
            val[k] = vc > vp * (1 + rel)
        else:
            more_tv, more_pk = val.get("TV", False), val.get("peak", False)
            v = HOLDS if more_tv and more_pk else PARTLY if more_tv or more_pk else FAILS
            unit = {"peak": "V", "energy": "V² s", "TV": "V"}[name]
            out.append(_alt(f"{name}-matched effort on the steps' front (at {mid:.3g} {unit})",
                            v, reported).to_json())
    return out

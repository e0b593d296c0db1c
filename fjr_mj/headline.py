"""The reproduction's plain answer, computed from its effort-performance fronts: which law
reaches a given performance at the least effort, where each one wins, and what the paper's
conclusion becomes at equal effort.

Each front folder (``runs/fronts_*``, written by :func:`fjr_mj.front_run.run_front`) holds one
task set: the nominal steps, the impacts, the mismatched plants. For each set, each way of
matching effort (worst-case peak voltage, mean energy, mean voltage TV) and each performance
axis, the curves are compared at equal effort over the effort range where all of them exist
(:func:`fjr_mj.front_compare.compare_at_equal_effort`); a law "wins" there over the share of
that range (in log effort) where its performance is the lowest. The same is done per task
(one step size, one impact position), with effort still matched over the whole set.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from fjr_mj.front import Front, FrontCurve
from fjr_mj.front_compare import Comparison, compare_at_equal_effort

__all__ = ["FRONT_SETS", "EFFORTS", "Match", "matches", "winner_shares", "headline",
           "load_fronts", "task_front", "least_effort"]  # fmt: skip

#: (folder under runs/, what its task set is, its performance axes).
FRONT_SETS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("fronts_steps", "the nominal steps (90°, 120°, 180°)",
     ("iae_rad_s:mean", "settling_time_s:worst")),
    ("fronts_impacts", "the impacts on a loop at rest (60°, 90°, 180°)",
     ("impact_recovery_s:mean", "iae_rad_s:mean")),
    ("fronts_mismatch", "the mismatched plants (m ×0.5/×1.5 with K ×0.8/×1.2; 90°, 160°)",
     ("iae_rad_s:mean", "residual_max_deg:worst")),
)  # fmt: skip
#: The ways of matching effort, each over the whole task set.
EFFORTS: tuple[tuple[str, str], ...] = (
    ("peak_voltage_V:worst", "worst-case peak voltage"),
    ("voltage_energy_V2s:mean", "mean energy ∫V² dt"),
    ("voltage_tv_V:mean", "mean voltage variation Σ|ΔV|"),
)
PROPOSAL, COMPARATOR = "fl_hinf", "nl_hinf"
#: Performance metrics in words.
WORDS = {"iae_rad_s": "IAE", "settling_time_s": "settling time", "overshoot_pct": "overshoot",
         "residual_max_deg": "windowed residual", "impact_recovery_s": "impact recovery time"}
UNITS = {"iae_rad_s": "rad s", "settling_time_s": "s", "overshoot_pct": "%",
         "residual_max_deg": "°", "impact_recovery_s": "s"}


def _words(axis: str) -> str:
    metric, agg = axis.split(":")
    return f"{agg} {WORDS.get(metric, metric)}"


@dataclass(frozen=True)
class Match:
    """One comparison at equal effort, boiled down.

    Attributes:
        folder, effort, perf: the task set's folder and the two axes.
        overlap: the effort range compared (None: the curves do not overlap).
        shares: per law, the share of the overlap (log effort) where it is lowest.
        flips: ``(effort, before, after)`` where the winner changes.
        pair: the proposal's share against the comparator alone (None without both, or
            without an overlap of the two).
    """

    folder: str
    effort: str
    perf: str
    overlap: tuple[float, float] | None
    shares: dict[str, float]
    flips: tuple[tuple[float, str, str], ...]
    pair: float | None

    @property
    def winner(self) -> str | None:
        return max(self.shares, key=self.shares.__getitem__) if self.shares else None

    def to_json(self) -> dict[str, Any]:
        return {"folder": self.folder, "effort": self.effort, "perf": self.perf,
                "overlap": None if self.overlap is None else list(self.overlap),
                "shares": dict(self.shares), "flips": [list(f) for f in self.flips],
                "proposal_share_against_comparator": self.pair}  # fmt: skip


def winner_shares(cmp: Comparison) -> dict[str, float]:
    """Each law's share of the overlap, in log effort, where it has the lowest performance:
    the segments between the comparison's flips, weighted by their log length."""
    if cmp.overlap is None:
        return {}
    lo, hi = cmp.overlap
    first = next((w for _, _, w in cmp.samples if w is not None), None)
    edges = [lo, *(f.effort for f in cmp.flips), hi]
    winners = [first, *(f.after for f in cmp.flips)]
    span = math.log(hi / lo) if hi > lo else 0.0
    out: dict[str, float] = {}
    for a, b, w in zip(edges[:-1], edges[1:], winners, strict=True):
        if w is None:
            continue
        part = math.log(b / a) / span if span > 0 else 1.0
        out[w] = out.get(w, 0.0) + part
    return out


def task_front(front: Front, task: int, metric: str, effort_axis: str) -> Front:
    """The front of one task of the set: each point keeps its effort matched over the whole
    set (``effort_axis``) and takes that task's own value of ``metric`` as ``metric:task``."""
    axis = f"{metric}:mean"  # one task: its value is its mean and its worst
    curves = []
    for c in front.curves:
        pts = []
        for p in c.points:
            v = p.tasks[task].get(metric) if task < len(p.tasks) else None
            pts.append(replace(p, values={effort_axis: p.values.get(effort_axis), axis: v}))
        curves.append(FrontCurve(c.label, c.controller_type, c.knob, c.knob_text,
                                 c.effort_rises, tuple(pts), dict(c.variant)))  # fmt: skip
    return Front(front.scenario, (front.tasks[task],), effort_axis, axis, tuple(curves))


def _match(folder: str, front: Front, effort: str, perf: str) -> Match:
    cmp = compare_at_equal_effort(front, effort, perf)
    labels = {c.label for c in front.curves}
    pair = None
    if {PROPOSAL, COMPARATOR} <= labels:
        two = compare_at_equal_effort(front, effort, perf, labels=(PROPOSAL, COMPARATOR))
        if two.overlap is not None:
            pair = winner_shares(two).get(PROPOSAL, 0.0)
    return Match(folder, effort, perf, cmp.overlap, winner_shares(cmp),
                 tuple((f.effort, f.before, f.after) for f in cmp.flips), pair)  # fmt: skip


def load_fronts(runs_root: str | Path) -> dict[str, Front]:
    """The fronts of :data:`FRONT_SETS` found under ``runs_root`` (``<folder>/front.json``)."""
    out = {}
    for folder, _, _ in FRONT_SETS:
        p = Path(runs_root) / folder / "front.json"
        if p.is_file():
            out[folder] = Front.from_json(json.loads(p.read_text(encoding="utf-8")))
    return out


def matches(fronts: Mapping[str, Front]) -> list[Match]:
    """Every (task set, effort matching, performance axis) comparison."""
    out = []
    for folder, _, perfs in FRONT_SETS:
        if folder not in fronts:
            continue
        for effort, _ in EFFORTS:
            for perf in perfs:
                out.append(_match(folder, fronts[folder], effort, perf))
    return out


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def _g(x: float) -> str:
    return f"{x:.3g}"


def _shares_text(m: Match) -> str:
    order = sorted(m.shares.items(), key=lambda kv: -kv[1])
    return ", ".join(f"`{lab}` {_pct(s)}" for lab, s in order if s >= 0.005)


def _per_task(front: Front, effort: str, metric: str) -> list[tuple[str, str | None]]:
    out = []
    for j, name in enumerate(front.tasks):
        tf = task_front(front, j, metric, effort)
        cmp = compare_at_equal_effort(tf, effort, f"{metric}:mean")
        sh = winner_shares(cmp)
        out.append((name, max(sh, key=sh.__getitem__) if sh else None))
    return out


def _floor(curve: FrontCurve, effort: str) -> float | None:
    """A curve's lowest reachable effort: the least over its usable knob values."""
    xs = [x for p in curve.points if p.usable and (x := p.values.get(effort)) is not None]
    return min(xs) if xs else None


def _floors(front: Front, effort: str) -> list[str]:
    """Each curve's lowest reachable effort, as text."""
    return [f"`{c.label}` {_g(f)}" for c in front.curves if (f := _floor(c, effort)) is not None]


def _gap(front: Front, m: Match) -> str:
    """', e.g. at 184 V: nl_hinf 1.6 rad s against lqr's 2.3 (+44 %)' at the overlap's
    geometric middle."""
    from fjr_mj.front_compare import at_equal_effort

    if m.overlap is None:
        return ""
    mid = math.sqrt(m.overlap[0] * m.overlap[1])
    vals = {k: v for k, v in at_equal_effort(front, m.effort, mid, m.perf).items()
            if v is not None}  # fmt: skip
    if len(vals) < 2:
        return ""
    order = sorted(vals, key=vals.__getitem__)
    a, b = order[0], order[1]
    unit = UNITS.get(m.perf.split(":")[0], "")
    return (f"; e.g. at {_g(mid)} V: `{a}` {_g(vals[a])} {unit} against the next best, `{b}`, "
            f"{_g(vals[b])} (+{100 * (vals[b] / vals[a] - 1):.0f} %)")


def _series_floor(front: Front, effort: str) -> str:
    """Where the proposal's effort floor comes from: its degree-2 variant against degree 4."""
    labels = {c.label: c for c in front.curves}
    two = next((lab for lab in labels if lab.startswith(PROPOSAL) and "degree=2" in lab), None)
    if PROPOSAL not in labels or two is None:
        return ""

    f4, f2 = _floor(labels[PROPOSAL], effort), _floor(labels[two], effort)
    if f4 is None or f2 is None or f4 <= 1.5 * f2:
        return ""
    return (f" `{PROPOSAL}` cannot go below {_g(f4)} V however its knob is set, while the same "
            f"design at degree 2 (the linear H∞ law) reaches {_g(f2)} V: the floor comes from "
            "the truncated series' higher-degree terms, not from the method.")


def least_effort(curve: FrontCurve, effort: str, perf: str, level: float) -> float | None:
    """The least effort at which ``curve`` reaches a performance of ``level`` or better:
    the lowest effort of a usable knob value at or below the level, or of a crossing of the
    level between neighbouring usable knob values (log-log interpolation); None if it never
    gets there."""
    pts = [(p.values.get(effort), p.values.get(perf)) for p in curve.points if p.usable]
    cand = [x for x, y in pts if x is not None and y is not None and y <= level]
    for (x0, y0), (x1, y1) in zip(pts, pts[1:], strict=False):
        if None in (x0, y0, x1, y1) or (y0 - level) * (y1 - level) >= 0:
            continue
        if min(x0, x1, y0, y1, level) > 0:
            s = math.log(level / y0) / math.log(y1 / y0)
            cand.append(math.exp(math.log(x0) + s * math.log(x1 / x0)))
        else:
            cand.append(x0 + (level - y0) * (x1 - x0) / (y1 - y0))
    return min(cand) if cand else None


def _levels(front: Front, perf: str) -> list[float]:
    """Performance levels to read the least efforts at: the best level that every law
    reaches (the worst of their best values) and, if different, the median of every usable
    knob value's performance."""
    best = []
    for c in front.curves:
        ys = [p.values.get(perf) for p in c.points if p.usable]
        ys = [y for y in ys if y is not None]
        if ys:
            best.append(min(ys))
    every = [y for c in front.curves for p in c.points if p.usable
             and (y := p.values.get(perf)) is not None]  # fmt: skip
    out = []
    if best:
        out.append(max(best))
    if every:
        med = sorted(every)[len(every) // 2]
        if not out or abs(med - out[0]) > 0.05 * out[0]:
            out.append(med)
    return out


def _least_effort_text(front: Front, effort: str, ename: str, perf: str) -> list[str]:
    unit = UNITS.get(perf.split(":")[0], "")
    out = []
    for level in _levels(front, perf):
        need = {c.label: least_effort(c, effort, perf, level) for c in front.curves}
        have = sorted((v, k) for k, v in need.items() if v is not None)
        never = [k for k, v in need.items() if v is None]
        if not have:
            continue
        txt = (f"  To reach a {_words(perf)} of {_g(level)} {unit}, the least {ename} each law "
               "needs: " + ", ".join(f"`{k}` {_g(v)}" for v, k in have))  # fmt: skip
        if never:
            txt += "; never reached by " + ", ".join(f"`{k}`" for k in never)
        out.append(txt + ".")
    return out


def _set_lines(folder: str, what: str, perfs: tuple[str, ...], front: Front,
               by: Mapping[tuple[str, str, str], Match]) -> list[str]:
    """The sentences of one task set: its winner and margin, the least efforts, the set
    judged otherwise, task by task, the effort floors and what flips the winner."""
    first, ename = EFFORTS[0]
    m = by[(folder, first, perfs[0])]
    least = _least_effort_text(front, first, ename, perfs[0])
    fl = _floors(front, first)
    floors = [f"  The least {ename} each law reaches on this set (V): " + ", ".join(fl) + "."
              + _series_floor(front, first)] if fl else []  # fmt: skip
    if m.overlap is None:
        return [f"On {what}, the laws' curves do not all overlap in {ename}: they are "
                f"compared by the least effort each needs for a given {_words(perfs[0])} "
                "instead.", *least, *floors]  # fmt: skip
    lo, hi = m.overlap
    S = [f"On {what}, **`{m.winner}`** reaches a given {_words(perfs[0])} at the least "
         f"{ename}: at equal effort it is the lowest over {_pct(m.shares[m.winner])} of the "
         f"range where every curve exists ({_g(lo)}–{_g(hi)} V; {_shares_text(m)})"
         f"{_gap(front, m)}.", *least]  # fmt: skip
    others = [f"`{o.winner}` at equal {en}" for e, en in EFFORTS[1:]
              if (o := by[(folder, e, perfs[0])]).winner is not None]  # fmt: skip
    second = by[(folder, first, perfs[1])]
    if second.winner is not None:
        others.append(f"`{second.winner}` on {_words(perfs[1])} at equal {ename}")
    if others:
        S.append("  The same set judged otherwise: " + "; ".join(others) + ".")
    tasks = _per_task(front, first, perfs[0].split(":")[0])
    if len(tasks) > 1:
        S.append("  Task by task (effort still matched over the whole set): " + "; ".join(
            f"{name}: `{w}`" if w else f"{name}: no overlap" for name, w in tasks) + ".")
    flips = [f for e, _ in EFFORTS for pf in perfs for f in by[(folder, e, pf)].flips]
    S += [*floors, "  What would flip it: " + (
        "; ".join(f"at {_g(e)} the lowest changes from `{b}` to `{a}`" for e, b, a in m.flips)
        or f"no effort inside the overlap changes the winner on {_words(perfs[0])}")
        + (f"; over all {len(EFFORTS)} effort matchings and both performance axes the winner "
           f"changes {len(flips)} time(s)") + "."]  # fmt: skip
    return S


def _pairs(by: Mapping[tuple[str, str, str], Match]) -> list[tuple[str, str, float]]:
    """(task set, effort matching, the proposal's share against the comparator alone)."""
    out = []
    for folder, what, perfs in FRONT_SETS:
        for effort, ename in EFFORTS:
            m = by.get((folder, effort, perfs[0]))
            if m is not None and m.pair is not None:
                out.append((what, ename, m.pair))
    return out


def headline(fronts: Mapping[str, Front], notes: Sequence[str] = ()) -> dict[str, Any]:
    """The headline as ``{"sentences": [...], "matches": [...]}``: plain sentences first
    (who is best at equal effort on each set, the least effort for a given performance,
    where each law wins and why, the paper's conclusion at equal effort, what would flip
    it), then every comparison's numbers. ``notes``: measured mechanisms to add to the
    'why' (e.g. Fig. 8 at 180°)."""
    ms = matches(fronts)
    if not ms:
        return {"sentences": ["NOT MEASURED: no effort-performance front was run into this "
                              "folder (scenarios/paper/fronts_*.yaml)."],
                "matches": []}  # fmt: skip
    by = {(m.folder, m.effort, m.perf): m for m in ms}
    S: list[str] = []
    for folder, what, perfs in FRONT_SETS:
        if folder not in fronts:
            S.append(f"On {what}: NOT MEASURED (no front).")
        else:
            S += _set_lines(folder, what, perfs, fronts[folder], by)
    pair_lines = _pairs(by)
    if pair_lines:
        wins = [x for x in pair_lines if x[2] > 0.5]
        S.append(
            f"The paper's conclusion at equal effort: the proposal `{PROPOSAL}` beats the "
            f"comparator `{COMPARATOR}` in {len(wins)} of the {len(pair_lines)} (task set, "
            "effort) comparisons, on the first performance axis of each set: "
            + "; ".join(f"{w}, {e}: `{PROPOSAL}` lowest over {_pct(p)} of the overlap"
                        for w, e, p in pair_lines) + "."
        )  # fmt: skip
    S.extend(notes)
    S.insert(0, _in_short(fronts, by, pair_lines))
    return {"sentences": S, "matches": [m.to_json() for m in ms]}


def _cheapest(front: Front, effort: str, perf: str) -> str | None:
    """The law that needs the least effort for the tightest performance level of
    :func:`_levels` that at least two laws reach."""
    best = None
    for level in sorted(_levels(front, perf)):
        need = {c.label: least_effort(c, effort, perf, level) for c in front.curves}
        have = sorted((v, k) for k, v in need.items() if v is not None)
        if len(have) >= 2:
            best = have[0][1]
            break
    return best


def _in_short(fronts: Mapping[str, Front], by: Mapping[tuple[str, str, str], Match],
              pair_lines: Sequence[tuple[str, str, float]]) -> str:
    """One sentence: who wins each task set at equal effort, and how the proposal fares."""
    effort = EFFORTS[0][0]
    parts = []
    for folder, what, perfs in FRONT_SETS:
        if folder not in fronts:
            continue
        m = by[(folder, effort, perfs[0])]
        w = m.winner if m.overlap is not None else _cheapest(fronts[folder], effort, perfs[0])
        if w is not None:
            parts.append(f"`{w}` on {what.split(' (')[0].removeprefix('the ')}")
    wins = sum(p > 0.5 for _, _, p in pair_lines)
    tail = (f"; the paper's proposal `{PROPOSAL}` beats its comparator `{COMPARATOR}` in "
            f"{wins} of {len(pair_lines)} equal-effort comparisons") if pair_lines else ""
    return ("**In short**: at equal effort (matched over every task of a set) the best law is "
            + "; ".join(parts) + tail + ".")  # fmt: skip


def fig8_note(measured: Mapping[str, float], proposal: str = PROPOSAL) -> list[str]:
    """Why the upright impact lasts (Fig. 8 at 180°), from claim 7's measured values
    (``pulse_voltage_change_V@180``, ``pulse_end_deviation_deg@180``,
    ``impact_peak_deviation_deg@180``); empty without them."""
    v = measured
    if "pulse_voltage_change_V@180" not in v or "pulse_end_deviation_deg@180" not in v:
        return []
    how = ("pushes with the impact" if v["pulse_voltage_change_V@180"]
           * v["pulse_end_deviation_deg@180"] > 0 else "pushes against the impact")  # fmt: skip
    return [
        f"Why the upright impact lasts (Fig. 8 at 180°): during the pulse `{proposal}`'s "
        f"voltage moves {_g(v['pulse_voltage_change_V@180'])} V and {how}: its chain "
        "states are computed from the nominal model, which does not know the impact "
        "torque, so the link's jerk looks like the law's own doing; the deviation grows "
        f"from {_g(abs(v['pulse_end_deviation_deg@180']))}° at the pulse's end to "
        f"{_g(v['impact_peak_deviation_deg@180'])}°. That is a controller-made effect, "
        "not the upright's physics: the other laws recover from the same impact faster "
        "(claim 7)."
    ]  # fmt: skip


def headline_markdown(fronts: Mapping[str, Front], notes: Sequence[str] = ()) -> list[str]:
    """REPRODUCTION.md's opening section: :func:`headline` as a Markdown list."""
    head = headline(fronts, notes)
    L = ["## The answer at equal effort", "",
         "Computed from the effort-performance fronts (`runs/fronts_*/front.json`, figures "
         "`runs/fronts_*/front.png`): every law's effort knob swept over a log range, every "
         "knob value run on the whole task set, and the laws compared where their curves "
         "overlap in effort (log-log interpolation between knob values). \"Lowest over X %\" "
         "is the share of that effort range, in log effort, where the law's performance is "
         "the best.", ""]  # fmt: skip
    cell = lambda x: x.strip().replace("|", "\\|").replace("\n", " ")  # noqa: E731
    L += [f"- {cell(x)}" if not x.startswith("  ") else f"  - {cell(x)}"
          for x in head["sentences"]]  # fmt: skip
    return [*L, ""]

"""The headline's reading of fronts, on hand-made fronts whose answer is known."""

from __future__ import annotations

import math

import pytest

from fjr_mj.front import Front, FrontCurve, FrontPoint
from fjr_mj.front_compare import compare_at_equal_effort
from fjr_mj.headline import headline, task_front, winner_shares

X, Y = "peak_voltage_V:worst", "iae_rad_s:mean"


def _curve(label: str, pts: list[tuple[float, float, list[float]]]) -> FrontCurve:
    """pts: (effort, mean perf, per-task iae)."""
    points = tuple(
        FrontPoint(k=k, factor=float(k + 1), knob_value=k, run_ids=(), statuses=(),
                   marks=(), values={X: x, Y: y},
                   tasks=tuple({"iae_rad_s": v} for v in per))  # fmt: skip
        for k, (x, y, per) in enumerate(pts)
    )
    return FrontCurve(label, label, "r", "r", False, points)


def _front() -> Front:
    # a: y = 100 / x (log-log straight); b: y = 1 on [10, 1000]: they cross at x = 100.
    # Task 0 is won by a everywhere, task 1 by b everywhere; the means cross at 100.
    a = _curve("fl_hinf", [(10.0, 10.0, [1.0, 19.0]), (1000.0, 0.1, [0.01, 0.6])])
    b = _curve("nl_hinf", [(10.0, 1.0, [1.5, 0.5]), (1000.0, 1.0, [1.5, 0.5])])
    return Front("t", ("90deg", "180deg"), X, Y, (a, b))


def test_winner_shares_split_the_log_overlap_at_the_flip():
    cmp = compare_at_equal_effort(_front(), X, Y)
    # the flip sits at x = 100, the log-midpoint of [10, 1000]: half of the range each
    assert cmp.flips[0].effort == pytest.approx(100.0, rel=1e-9)
    sh = winner_shares(cmp)
    assert sh["nl_hinf"] == pytest.approx(0.5, abs=1e-9)
    assert sh["fl_hinf"] == pytest.approx(0.5, abs=1e-9)
    assert math.fsum(sh.values()) == pytest.approx(1.0)


def test_task_front_keeps_the_set_s_effort_and_takes_the_task_s_performance():
    f = _front()
    t0, t1 = task_front(f, 0, "iae_rad_s", X), task_front(f, 1, "iae_rad_s", X)
    assert t0.curves[0].points[1].values == {X: 1000.0, "iae_rad_s:mean": 0.01}
    assert winner_shares(compare_at_equal_effort(t0, X, "iae_rad_s:mean")) == {"fl_hinf": 1.0}
    assert winner_shares(compare_at_equal_effort(t1, X, "iae_rad_s:mean")) == {"nl_hinf": 1.0}


def test_headline_without_fronts_says_not_measured():
    assert headline({})["sentences"][0].startswith("NOT MEASURED")


def test_least_effort_reads_the_crossing_of_the_level_by_hand():
    from fjr_mj.headline import least_effort

    # y = 100 / x from x = 10 to 1000 (log-log straight): y = 2 is reached at x = 50 exactly
    c = _curve("a", [(10.0, 10.0, [10.0]), (1000.0, 0.1, [0.1])])
    assert least_effort(c, X, Y, 2.0) == pytest.approx(50.0, rel=1e-12)
    assert least_effort(c, X, Y, 20.0) == 10.0  # the cheapest knob value is already better
    assert least_effort(c, X, Y, 0.01) is None  # never that good

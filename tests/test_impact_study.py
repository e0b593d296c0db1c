"""The impact-size study: its recovery time and crossing read by hand on synthetic signals,
and a tiny batch whose peak deviation grows with the pulse as the impulse does."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fjr_mj.impact_study import crossing, impact_size_study, recovery_time
from fjr_mj.sensitivity import pulse_flips

DOCS = Path(__file__).resolve().parents[1] / "docs" / "reproduction"


def test_recovery_time_is_the_last_exit_from_the_band():
    t = np.arange(0.0, 10.0, 0.001)
    # |e| = 3 exp(-(t - 1)) after t = 1: leaves 1° for good at t = 1 + ln 3
    e = np.where(t >= 1.0, 3.0 * np.exp(-(t - 1.0)), 0.0)
    # one control period (1 ms) of grid resolution
    assert recovery_time(t, e, 1.0, 1.0) == pytest.approx(np.log(3.0), abs=1e-3)
    assert recovery_time(t, np.zeros_like(t), 1.0, 1.0) == 0.0
    assert recovery_time(t, np.where(t > 9.0, 2.0, 0.0), 1.0, 1.0) is None


def test_crossing_interpolates_linearly_and_treats_none_as_above():
    assert crossing([2.0, 4.0], [3.0, 7.0], 5.0) == pytest.approx(3.0)
    assert crossing([1.0, 2.0, 3.0], [9.0, 6.0, 3.0], 5.0) == pytest.approx(2.0 + 1.0 / 3.0)
    assert crossing([1.0, 2.0], [1.0, None], 5.0) == 2.0
    assert crossing([1.0, 2.0], [1.0, 2.0], 5.0) is None


def test_a_larger_pulse_deviates_further():
    rows = impact_size_study((2.0, 4.0), targets_deg=(90.0,),
                             controllers=(("lqr", "lqr", {}),), duration_s=3.0)  # fmt: skip
    assert [r["status"] for r in rows] == ["completed", "completed"]
    small, big = rows
    # the pulse is short against the loop (50 ms, poles near 6 rad/s): the link speed jump is
    # nearly the impulse over I, so the peak deviation scales close to the torque (x2 here),
    # within the loop's reaction during the pulse (well under 20 %)
    assert big["peak_deviation_deg"] / small["peak_deviation_deg"] == pytest.approx(2.0, rel=0.2)
    assert 0.0 < small["recovery_s"] <= big["recovery_s"]


def test_the_committed_pulse_flip_lies_between_the_grid_points_that_disagree():
    path = DOCS / "studies" / "impact_size.json"
    if not path.is_file():
        pytest.skip("no committed impact-size study")
    rows = json.loads(path.read_text())["rows"]
    (f,) = pulse_flips("fig8_slow", rows, controller="fl_hinf", used_nm=3.0, deadline_s=5.0,
                       reported="PARTLY")  # fmt: skip
    rec = {r["torque_Nm"]: r["recovery_s"] for r in rows
           if r["controller"] == "fl_hinf" and r["target_deg"] == 180.0}  # fmt: skip
    below = max(t for t, v in rec.items() if v is not None and v < 5.0)
    above = min(t for t, v in rec.items() if v is None or v >= 5.0)
    assert below < f["flips_at"] < above and f["verdict"] == "HOLDS"

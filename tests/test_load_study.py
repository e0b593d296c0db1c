"""The load-size study's holding capacity and reading, by hand."""

from __future__ import annotations

import math

import pytest

from fjr_mj.load_study import holding_capacity, largest_removed
from fjr_mj.params import preset
from fjr_mj.sensitivity import load_flips


def test_holding_capacity_is_full_voltage_torque_less_gravity():
    p = preset("paper_sec6", 1)
    # paper_sec6: Km = 3.3, R = 9, m = 0.7, lc = 0.275, g = 9.8: (3.3/9) 24 = 8.8 N m at
    # 180° (no gravity torque), less 0.7 9.8 0.275 = 1.8865 N m at 90°
    assert holding_capacity(p, math.pi, 24.0) == pytest.approx(8.8, abs=1e-12)
    assert holding_capacity(p, math.pi / 2, 24.0) == pytest.approx(8.8 - 1.8865, rel=1e-12)


def _rows(removed_90: list[bool], removed_180: list[bool]) -> list[dict]:
    out = []
    for tg, flags in ((90.0, removed_90), (180.0, removed_180)):
        for i, ok in enumerate(flags):
            out.append({"controller": "a", "target_deg": tg, "fraction": 0.25 * (i + 1),
                        "load_Nm": float(i + 1), "removed": ok})  # fmt: skip
    return out


def test_largest_removed_stops_at_the_first_load_left_standing():
    rows = _rows([True, True, False, True], [False, True, True, True])
    assert largest_removed(rows, "a") == {90.0: 0.5, 180.0: None}


def test_the_load_flip_is_where_the_first_set_point_gives_way():
    # 90° removes 1 and 2 N m, 180° removes up to 3 N m: HOLDS at 2 N m, PARTLY from 3 N m
    (f,) = load_flips(_rows([True, True, False, False], [True, True, True, False]), used_nm=2.0)
    assert (f["flips_at"], f["verdict"], f["inside"]) == (3.0, "PARTLY", True)

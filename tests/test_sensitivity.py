"""The flip points of the reproduction's verdicts, checked through the real rules: moving a
rule's threshold just past the value fjr_mj.sensitivity names really flips the verdict that
fjr_mj.reproduce computes from the committed runs, to the verdict it names, and moving it just
short of that value does not."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fjr_mj import reproduce
from fjr_mj.sensitivity import flip_text, knife_edge

DOCS = Path(__file__).resolve().parents[1] / "docs" / "reproduction"

# the rule's threshold (Flip.rule) -> the reproduce constant it is, and the tuple slot if the
# constant is one of a pair set together
CONSTANT = {
    "deadline of 'settles by', s": "SETTLE_BY_S",
    "recovery deadline, s": "SETTLE_BY_S",
    "'long' recovery, s": "SETTLE_BY_S",
    "'high' overshoot, % of the step": "HIGH_OVERSHOOT_PCT",
    "overshoot margin over the proposal, points": "OVERSHOOT_MARGIN_PCT",
    "lag margin, s": "LAG_MARGIN_S",
    "'larger' margin, relative": "COMPARE_REL",
    "'more' margin, relative": "COMPARE_REL",
    "'deviates from theory' in gain, dB": "FRF_DEV_DB",
    "'deviates from theory' in phase, deg": "FRF_DEV_DEG",
}


def _cases() -> list[tuple[str, dict]]:
    path = DOCS / "claims.json"
    if not path.is_file():
        return []
    rows = json.loads(path.read_text())
    # the rules' own thresholds; the impact-size flip is checked in test_impact_study
    return [(r["key"], f) for r in rows for f in r.get("flips", ())
            if f["flips_at"] is not None and f["rule"] in CONSTANT]  # fmt: skip


def _verdict(key: str, monkeypatch: pytest.MonkeyPatch, name: str, value: float) -> str:
    monkeypatch.setattr(reproduce, name, value)
    claim = next(c for c in reproduce.CLAIMS if c[0] == key)
    folder = reproduce.load_runs(DOCS / "runs" / claim[3])
    return reproduce._evaluate(claim[4], folder)["verdict"]


@pytest.mark.parametrize(("key", "flip"), _cases(), ids=lambda x: x if isinstance(x, str) else "")
def test_moving_the_threshold_past_its_flip_point_flips_the_real_verdict(key, flip, monkeypatch):
    name = CONSTANT[flip["rule"]]
    here = _verdict(key, monkeypatch, name, flip["used"])
    at = flip["flips_at"]
    # 1e-6 relative either side of the crossing: the flip value is a measured number printed
    # nowhere, so a threshold that near it lies on one side or the other with no ambiguity
    beyond = at * (1 - 1e-6) if at < flip["used"] else at * (1 + 1e-6)
    short = at * (1 + 1e-6) if at < flip["used"] else at * (1 - 1e-6)
    assert _verdict(key, monkeypatch, name, beyond) == flip["verdict"] != here
    assert _verdict(key, monkeypatch, name, short) == here


def test_a_flip_inside_its_range_is_a_knife_edge_in_words():
    f = {"rule": "'long' recovery, s", "used": 5.0, "low": 4.0, "high": 6.0, "flips_at": 4.81,
         "verdict": "HOLDS", "inside": True}
    want = "'long' recovery, s 5 (range 4–6): HOLDS below 4.81, inside the range"
    assert knife_edge([f]) == [want]
    assert knife_edge([{**f, "inside": False, "flips_at": 3.0}]) == []
    assert "never flips" in flip_text({**f, "flips_at": None, "inside": False})


def _front_point(k: int, peak: float, energy: float, tv: float):
    from fjr_mj.front import FrontPoint

    return FrontPoint(k=k, factor=1.0 + k, knob_value=k, run_ids=(), statuses=(), marks=(),
                      values={"peak_voltage_V:worst": peak, "voltage_energy_V2s:mean": energy,
                              "voltage_tv_V:mean": tv}, tasks=())  # fmt: skip


def test_claim_5_at_each_effort_matching_read_off_a_hand_made_front():
    from fjr_mj.front import Front, FrontCurve
    from fjr_mj.sensitivity import effort_matched_flips

    # proposal: TV = peak, energy = 10 peak; comparator: TV = 2 peak, energy = 40 peak (log-log
    # straight lines). At equal peak the comparator varies twice as much (PARTLY: more TV,
    # equal peak); at equal energy it peaks at a quarter and varies half as much (FAILS); at
    # equal TV it peaks at half (FAILS).
    def curve(label, tv, en):
        pts = tuple(_front_point(k, p, en * p, tv * p) for k, p in enumerate((10.0, 1000.0)))
        return FrontCurve(label, label, "r", "r", False, pts)

    front = Front("t", (), "peak_voltage_V:worst", "iae_rad_s:mean",
                  (curve("fl_hinf", 1.0, 10.0), curve("nl_hinf", 2.0, 40.0)))
    got = {f["rule"].split("-")[0]: f["verdict"]
           for f in effort_matched_flips(front, rel=0.05, reported="DOES NOT HOLD")}
    assert got == {"peak": "PARTLY", "energy": "DOES NOT HOLD", "TV": "DOES NOT HOLD"}

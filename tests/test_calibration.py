"""Matched-effort calibration (fjr_mj.calibration): every controller hits its target to the
stated tolerance, the run it was measured on shows it, the records reach the runs' meta, the
search on made-up metrics (bracketing, bisection, a turn, divergence), clear failures, the
``calibrate`` key's validation, and ``fjr-mj check`` saying what will be calibrated without
simulating."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import fjr_mj.calibration as cal
from fjr_mj.cli import main
from fjr_mj.errors import ScenarioError
from fjr_mj.scenario import load_scenario
from fjr_mj.sweep import run_all, write_outputs
from fjr_mj.workflow import prepare as expand  # the runs, calibrated

ALL_FIVE = """\
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: fl, linearization: exact}
  - {type: lqr}
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: [90, 180]}
duration_s: 0.3
calibrate:
  metric: peak_voltage_V
  target: 150
  on: {target_deg: 180}
"""


def _scenario(tmp_path: Path, text: str, name: str = "s.yaml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return load_scenario(path)


def test_every_controller_hits_the_target_within_the_tolerance(tmp_path):
    # The five controllers of the paper scenarios, each calibrated on its own knob to a 150 V
    # peak on the 180° step (0.3 s: the peaks come within the first 0.1 s).
    scn = _scenario(tmp_path, ALL_FIVE)
    specs = expand(scn)
    by_label: dict[str, Any] = {}
    for s in specs:
        rec = s.calibration
        assert rec is not None, s.id
        assert rec["metric"] == "peak_voltage_V" and rec["target"] == 150.0
        assert rec["tolerance"] == 0.01
        assert abs(rec["achieved"] - 150.0) <= 0.01 * 150.0, (s.id, rec)
        assert rec["iterations"] >= 1 and rec["evaluations"] >= rec["iterations"]
        by_label.setdefault(s.controller_label, (s, rec))
    knobs = {lab: rec["knob"] for lab, (_, rec) in by_label.items()}
    assert knobs == {"fl_hinf": "r", "nl_hinf": "r", "fl": "outer.poles", "lqr": "r",
                     "pd": "kp, kd"}  # fmt: skip
    # The settings as run are the knob at its calibrated value.
    s, rec = by_label["fl_hinf"]
    assert s.controller_settings.r == pytest.approx(0.001 * rec["scale"]) == rec["value"]
    s, rec = by_label["pd"]
    assert (s.controller_settings.kp, s.controller_settings.kd) == pytest.approx(
        (80 * rec["scale"], 15 * rec["scale"])
    )
    s, rec = by_label["fl"]
    assert s.controller_settings.outer.poles == pytest.approx([-6.0 * rec["scale"]] * 4)
    # The scenario's own 180° run is the calibration run: its metric is the achieved value.
    outcomes = run_all(specs, progress=False)
    for o in outcomes:
        if o.spec.reference.final_rad[0] > 3.0:
            assert o.metrics["peak_voltage_V"] == o.spec.calibration["achieved"], o.id
    # The record and the settings as run reach summary.json and each npz's meta.
    out = write_outputs("s", outcomes, tmp_path / "out", recording=False)
    summary = json.loads((out / "summary.json").read_text())
    for entry in summary["runs"]:
        assert entry["controller"]["calibration"]["knob"] in knobs.values()
    z = np.load(out / f"{outcomes[0].id}.npz")
    meta = json.loads(str(z["meta"]))
    assert meta["calibration"]["achieved"] == outcomes[0].spec.calibration["achieved"]


def test_only_the_listed_controllers_are_calibrated(tmp_path):
    text = ALL_FIVE.replace("on: {target_deg: 180}", "on: {target_deg: 180}\n  controllers: [pd]")
    specs = expand(_scenario(tmp_path, text))
    for s in specs:
        assert (s.calibration is not None) == (s.controller_label == "pd"), s.id


def test_a_target_out_of_reach_fails_at_its_key(tmp_path):
    text = ALL_FIVE.replace("target: 150", "target: 1.0e7").replace(
        "on: {target_deg: 180}", "on: {target_deg: 180}\n  controllers: [pd]"
    )
    with pytest.raises(ScenarioError) as e:
        expand(_scenario(tmp_path, text))
    msg = str(e.value)
    assert "s.yaml:12:3: calibrate.target: controller 'pd' cannot reach peak_voltage_V" in msg
    assert "kp, kd × [0.001, 1000]" in msg and "would need more effort" in msg


def test_a_knob_whose_effort_turns_back_is_searched_only_on_its_own_branch(tmp_path):
    # fl_hinf's peak voltage at 180° falls with r down to about 125 V near r = 0.018 and rises
    # again beyond (gamma = 20): 60 V is out of its reach, and the search says where it turns.
    text = ALL_FIVE.replace("target: 150", "target: 60").replace(
        "on: {target_deg: 180}", "on: {target_deg: 180}\n  controllers: [fl_hinf]"
    )
    with pytest.raises(ScenarioError, match="not monotone: it turns back between") as e:
        expand(_scenario(tmp_path, text))
    assert "would need less effort" in str(e.value)


def test_check_says_what_will_be_calibrated_without_simulating(tmp_path, capsys, monkeypatch):
    path = tmp_path / "s.yaml"
    path.write_text(ALL_FIVE, encoding="utf-8")

    def boom(*a, **k):
        raise AssertionError("check must not calibrate")

    monkeypatch.setattr(cal, "calibrate", boom)
    monkeypatch.setattr(cal, "calibrate_controllers", boom)
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "10 run(s)" in out
    assert "calibrate: peak_voltage_V = 150 V ± 1 % on a step to 180°" in out
    assert "not run by check" in out
    assert "fl_hinf: r, the weight on the chain input" in out
    assert "fl: outer-loop bandwidth ω" in out and "pd: gain scale s" in out


@pytest.mark.parametrize(
    ("replace", "where", "message"),
    [
        (("metric: peak_voltage_V", "metric: peak"), "11:3: calibrate.metric",
         "expected one of peak_voltage_V, voltage_tv_V, voltage_energy_V2s"),
        (("target: 150", "target: -1"), "12:3: calibrate.target",
         "expected a value greater than 0"),
        (("on: {target_deg: 180}", "on: {target_deg: 180, at: 1}"), "13:25: calibrate.on.at",
         "unknown key; valid keys: target_deg"),
        (("on: {target_deg: 180}", "on: {target_deg: 180}\n  tolerance: 0.5"),
         "14:3: calibrate.tolerance", "expected a value less than or equal to 0.2"),
        (("on: {target_deg: 180}", "on: {target_deg: 180}\n  controllers: [fl_hinf, foo]"),
         "14:26: calibrate.controllers[1]", "no controller labelled 'foo'"),
        (("on: {target_deg: 180}", "on: {target_deg: [180, 90]}"),
         "13:8: calibrate.on.target_deg", "expected a number or a list of 1 number"),
        (("reference: {type: step, target_deg: [90, 180]}",
          "reference: {type: sine, amplitude_deg: 5, frequency_hz: 1}"),
         "10:1: calibrate", "expected a step or smooth_step reference to calibrate on"),
        (("duration_s: 0.3", "duration_s: 0.3\ninitial: {at_reference: true}"),
         "10:11: initial.at_reference", "calibrate needs a run that moves"),
    ],
)  # fmt: skip
def test_bad_calibrate_keys_are_refused_with_their_position(tmp_path, replace, where, message):
    text = ALL_FIVE.replace(*replace)
    assert text != ALL_FIVE
    with pytest.raises(ScenarioError) as e:
        _scenario(tmp_path, text)
    msg = str(e.value)
    assert f"s.yaml:{where}: {message}" in msg, msg


def test_at_reference_and_q_link_deg_exclude_each_other(tmp_path):
    text = ALL_FIVE.replace(
        "duration_s: 0.3", "duration_s: 0.3\ninitial: {q_link_deg: 3, at_reference: true}"
    )
    with pytest.raises(ScenarioError, match="initial.q_link_deg: expected either q_link_deg or "):
        _scenario(tmp_path, text)


def test_at_reference_starts_each_run_at_rest_at_its_set_point(tmp_path):
    text = """\
model: {links: 1, preset: paper_sec6}
controllers: [{type: pd, kp: 80, kd: 15}]
reference: {type: step, target_deg: [60, 180]}
initial: {at_reference: true}
duration_s: 0.2
"""
    specs = expand(_scenario(tmp_path, text))
    assert [s.initial_q_rad for s in specs] == [(math.radians(60),), (math.radians(180),)]
    for o in run_all(specs, progress=False):
        np.testing.assert_allclose(o.result.q_link[:, 0], o.spec.initial_q_rad[0], atol=1e-9)


# --------------------------------------------------------------------------------------------
# The search on made-up metrics (run_batch replaced: metric = f(knob factor))
# --------------------------------------------------------------------------------------------


@dataclass
class _Outcome:
    status: str
    metrics: dict[str, Any] | None


PD_ONLY = """\
model: {links: 1, preset: paper_sec6}
controllers: [{type: pd, kp: 10, kd: 2}]
reference: {type: step, target_deg: 90}
duration_s: 0.2
calibrate: {metric: peak_voltage_V, target: TARGET, on: {target_deg: 90}, tolerance: TOL}
"""


def _fake(f):
    """Replace the simulations: a pd run's peak voltage is f(kp / 10); None: it diverged.
    Returns the batch sizes it was called with, and ``calibrate(scenario, store=None)`` on it."""
    calls: list[int] = []

    def run_batch(specs, **kw):
        calls.append(len(specs))
        out = []
        for s in specs:
            m = f(s.controller_settings.kp / 10.0)
            out.append(_Outcome("diverged", None) if m is None else
                       _Outcome("completed", {"peak_voltage_V": m}))  # fmt: skip
        return out

    def calibrate(scn, store=None):
        from fjr_mj.scenario import expand as plain

        store = store if store is not None else cal.CalibrationStore()
        return cal.calibrate_controllers(scn, plain(scn)[0], store, run=run_batch)

    return calls, calibrate


def _pd(tmp_path, target, tol=0.01):
    text = PD_ONLY.replace("TARGET", repr(target)).replace("TOL", repr(tol))
    return _scenario(tmp_path, text)


@pytest.mark.parametrize("target", [0.37, 3.7, 37.0, 370.0, 3700.0])
@pytest.mark.parametrize("tol", [0.01, 1e-4])
def test_the_search_brackets_then_bisects_to_the_tolerance(tmp_path, monkeypatch, target, tol):
    calls, calibrate = _fake(lambda s: 12.0 * s**1.7 + 0.3 * math.sin(s))
    (res,) = calibrate(_pd(tmp_path, target, tol)).values()
    rec = res.record
    assert abs(rec["achieved"] - target) <= tol * target
    s = rec["scale"]
    assert rec["achieved"] == pytest.approx(12.0 * s**1.7 + 0.3 * math.sin(s), rel=1e-12)
    assert res.settings.kp == pytest.approx(10.0 * rec["scale"])
    assert rec["iterations"] == len(calls) <= cal.MAX_ROUNDS
    assert rec["evaluations"] == sum(calls) <= 2 * len(calls)


def test_the_search_stops_at_the_scenarios_own_setting_when_it_is_on_target(tmp_path, monkeypatch):
    _, calibrate = _fake(lambda s: 50.0 * s)
    (res,) = calibrate(_pd(tmp_path, 50.2)).values()
    assert res.record["scale"] == 1.0 and res.record["iterations"] == 1


def test_a_diverging_run_closes_the_range_on_its_side(tmp_path, monkeypatch):
    # effort rises with the gain; beyond ×3 the loop diverges; 100 V needs ×2
    _, calibrate = _fake(lambda s: None if s > 3.0 else 50.0 * s)
    (res,) = calibrate(_pd(tmp_path, 100.0)).values()
    assert abs(res.record["achieved"] - 100.0) <= 1.0
    with pytest.raises(ScenarioError, match="the run diverges at ×"):
        calibrate(_pd(tmp_path, 400.0))


def test_a_plateau_out_of_reach_is_unreachable(tmp_path, monkeypatch):
    # a voltage limit: the peak never exceeds 24 V
    _, calibrate = _fake(lambda s: min(24.0, 10.0 * s))
    with pytest.raises(ScenarioError, match="cannot reach peak_voltage_V = 30 .* gives .* to 24"):
        calibrate(_pd(tmp_path, 30.0))
    (res,) = calibrate(_pd(tmp_path, 23.5)).values()
    assert res.record["achieved"] < 24.0


def test_a_store_passed_again_searches_nothing_again(tmp_path):
    calls, calibrate = _fake(lambda s: 50.0 * s)
    scn = _pd(tmp_path, 80.0)
    store = cal.CalibrationStore()
    first = calibrate(scn, store)
    n = len(calls)
    assert n > 0 and len(store.used()) == 1
    again = calibrate(scn, store)  # rebuilt from the record: the same settings, no run
    assert len(calls) == n
    assert again[0].settings == first[0].settings
    assert json.dumps(again[0].record) == json.dumps(store.used().popitem()[1])
    assert calibrate(scn) is not None and len(calls) > n  # a fresh store searches again


def test_a_metric_that_jumps_over_the_target_fails_after_the_last_round(tmp_path, monkeypatch):
    # e.g. an impact's response reaching a voltage limit above some gain: no value near 20
    _, calibrate = _fake(lambda s: 10.0 * s if s < 1.5 else 24.0)
    with pytest.raises(ScenarioError, match=r"after 12 rounds \(nearest .* it jumps from 1"):
        calibrate(_pd(tmp_path, 20.0))


TWO_CALIBRATED = """\
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: lqr}
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: [90]}
duration_s: 0.2
calibrate: {metric: peak_voltage_V, target: 120, on: {target_deg: 90}}
"""


def test_resume_takes_the_calibration_the_folder_keeps(tmp_path, monkeypatch):
    """--resume in a new process rebuilds the calibrated settings from the folder's records
    (no search, no run: the outputs stay as they were); a record that does not fit the
    controller any more is searched again, to the same settings."""
    import fjr_mj.sweep as sweep

    path = tmp_path / "cal.yaml"
    path.write_text(TWO_CALIBRATED, encoding="utf-8")
    out = tmp_path / "out"
    args = ["run", str(path), "--out", str(out), "--quiet", "--no-recording", "--workers", "1"]
    assert main(args) == 0
    kept = json.loads((out / ".fjr_mj" / sweep.CALIBRATION_FILE).read_text())
    assert len(kept) == 2 and {r["knob"] for r in kept.values()} == {"r", "kp, kd"}
    summary = (out / "summary.json").read_bytes()

    simulated: list[int] = []
    real = sweep.run_batch

    def counting(specs, **kw):
        simulated.append(len(specs))
        return real(specs, **kw)

    monkeypatch.setattr(sweep, "run_batch", counting)
    assert main(args + ["--resume"]) == 0  # its store is loaded from the folder
    assert simulated == [] and (out / "summary.json").read_bytes() == summary

    bad = {k: dict(r, scale=r["scale"] * 1.5) for k, r in kept.items()}  # value != knob(scale)
    (out / ".fjr_mj" / sweep.CALIBRATION_FILE).write_text(json.dumps(bad))
    assert main(args + ["--resume"]) == 0
    assert simulated  # searched again
    assert (out / "summary.json").read_bytes() == summary

"""The workflow's stages (fjr_mj.workflow): ``fjr-mj check`` and ``fjr-mj view`` of a
calibrated scenario simulate nothing, expansion simulates nothing, the calibration stage
returns new specs and keeps what it found in the store it is given, and a spec stage plugs in
between expansion and the run."""

from __future__ import annotations

import dataclasses

import pytest

import fjr_mj.simulator as simulator
from fjr_mj import workflow
from fjr_mj.calibration import CalibrationStore
from fjr_mj.cli import main, view_model
from fjr_mj.scenario import expand

MATCHED = "paper/fig05_07_matched"

PD_CALIBRATED = """\
model: {links: 1, preset: paper_sec6}
controllers: [{type: pd, kp: 10, kd: 2}, {type: lqr}]
reference: {type: step, target_deg: [45, 90]}
duration_s: 0.2
calibrate: {metric: peak_voltage_V, target: 30, on: {target_deg: 90}, controllers: [pd]}
"""


@pytest.fixture
def simulations(monkeypatch):
    """The batch entry point counted: every simulation goes through BatchSimulator.run."""
    calls: list[int] = []
    real = simulator.BatchSimulator.run

    def counting(self, *a, **k):
        calls.append(1)
        return real(self, *a, **k)

    monkeypatch.setattr(simulator.BatchSimulator, "run", counting)
    return calls


def test_check_and_view_of_a_calibrated_scenario_simulate_nothing(simulations, capsys):
    assert main(["check", MATCHED]) == 0
    assert "calibrate: peak_voltage_V = 150 V" in capsys.readouterr().out
    model, data, what = view_model(MATCHED)
    assert "fig05_07_matched" in what and model.nplugin == 1
    assert simulations == []


def test_expansion_simulates_nothing_and_the_calibration_stage_does(simulations, tmp_path):
    path = tmp_path / "cal.yaml"
    path.write_text(PD_CALIBRATED, encoding="utf-8")
    scn = workflow.load(path)
    plain = expand(scn)
    assert simulations == [] and all(s.calibration is None for s in plain)
    store = CalibrationStore()
    specs = workflow.prepare(scn, workflow.Context(store))
    assert simulations, "the counter sees the calibration's batches"  # the control case
    # new specs: only pd's settings and record replaced, everything else as expanded
    assert [s.id for s in specs] == [s.id for s in plain]
    for before, after in zip(plain, specs, strict=True):
        if before.controller_type == "pd":
            assert after.calibration is not None
            assert after.controller_settings != before.controller_settings
            assert dataclasses.replace(after, controller_settings=before.controller_settings,
                                       calibration=None) == before  # fmt: skip
        else:
            assert after == before
    (key,) = store.used()  # what the folder would keep
    n = len(simulations)
    again = workflow.prepare(scn, workflow.Context(store))  # the same store: no search
    assert len(simulations) == n and again == specs


def test_a_spec_stage_plugs_in_between_expansion_and_the_run(tmp_path):
    seen: list[int] = []

    def double_duration(loaded, specs, context):
        seen.append(len(specs))
        return [dataclasses.replace(s, duration_s=2 * s.duration_s) for s in specs]

    scn = workflow.load("examples/step_pd", duration_s=0.1)
    stages = (*workflow.SPEC_STAGES, ("double", double_duration))
    specs = workflow.prepare(scn, stages=stages)
    assert seen == [len(specs)] and {s.duration_s for s in specs} == {0.2}
    assert [name for name, _ in workflow.SPEC_STAGES] == ["calibrate"]


def test_the_python_api_is_the_workflow():
    import fjr_mj

    assert fjr_mj.run_scenario is workflow.run_scenario
    outcomes = fjr_mj.run_scenario("examples/step_pd", duration_s=0.05, progress=False)
    assert outcomes and all(o.status == "completed" for o in outcomes)

"""The workflow's stages (fjr_mj.workflow): ``fjr-mj check`` and ``fjr-mj view`` of a
calibrated scenario simulate nothing, expansion simulates nothing, the calibration stage
returns new specs and keeps what it found in the store it is given, a spec stage plugs in
between expansion and the run, and a calibrated sweep in one process solves each set-point
design cell once (the designs the check solved are the runs' own, bit for bit)."""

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


HINF_CALIBRATED = """\
model: {links: 1, preset: paper_sec6}
controllers: [{type: nl_hinf}, {type: fl_hinf}]
reference: {type: step, target_deg: [90, 180]}
duration_s: 0.3
calibrate: {metric: peak_voltage_V, target: 60, on: {target_deg: 180}, controllers: [nl_hinf]}
"""


@pytest.fixture
def hji_solves(monkeypatch):
    """Every set-point design solved (one HJI each for one link), as (law, settings, nominal,
    control period, cell)."""
    from fjr_mj.controllers.fl_hinf import FLHinfController
    from fjr_mj.controllers.nl_hinf import NLHinfController

    solved: list[tuple] = []
    for cls in (FLHinfController, NLHinfController):
        real = cls._design

        def counting(self, q_d, real=real, cls=cls):
            cell = self._key(q_d)
            solved.append((cls.__name__, self.settings, self.params, self.control_dt, cell))
            return real(self, q_d)

        monkeypatch.setattr(cls, "_design", counting)
    return solved


def test_a_calibrated_sweep_solves_each_design_cell_once(hji_solves, tmp_path):
    # check (load), the calibration's batches and the runs, one batch per run, in one
    # process: every (design, set-point cell) solved once
    path = tmp_path / "hinf.yaml"
    path.write_text(HINF_CALIBRATED, encoding="utf-8")
    scn = workflow.load(path)
    after_check = len(hji_solves)
    assert after_check > 0  # the check solved the designs at the set-points
    ctx = workflow.Context()
    specs = workflow.prepare(scn, ctx)
    res = workflow.run(scn, specs, tmp_path / "out", ctx, workers=1, batch_size=1,
                       recording=False, progress=False)  # fmt: skip
    assert res.state == "done" and len(res.records) == 4
    assert all(r.status == "completed" for r in res.records)
    assert len(hji_solves) > after_check  # the search's candidates are designs of their own
    assert len(set(hji_solves)) == len(hji_solves), "a design cell solved twice"
    assert len(scn.resolution.designs) == len(hji_solves)


def test_without_the_cache_the_same_sweep_solves_cells_again(hji_solves, tmp_path):
    # the control case: batches that do not share designs solve the check's cells again
    from fjr_mj.sweep import run_all

    path = tmp_path / "hinf.yaml"
    path.write_text(HINF_CALIBRATED.replace("calibrate", "#"), encoding="utf-8")
    scn = workflow.load(path)
    run_all(expand(scn), workers=1, batch_size=1, progress=False)
    assert len(set(hji_solves)) < len(hji_solves)


def test_shared_designs_give_the_runs_bit_for_bit(tmp_path):
    import numpy as np

    from fjr_mj.sweep import ARRAY_NAMES, run_all

    path = tmp_path / "hinf.yaml"
    path.write_text(HINF_CALIBRATED.replace("calibrate", "#"), encoding="utf-8")
    scn = workflow.load(path)
    specs = expand(scn)
    fresh = run_all(specs, workers=1, progress=False)
    shared = run_all(specs, workers=1, batch_size=1, progress=False,
                     designs=scn.resolution.designs)  # fmt: skip
    for a, b in zip(fresh, shared, strict=True):
        assert a.metrics == b.metrics
        for name in ARRAY_NAMES:
            np.testing.assert_array_equal(getattr(a.result, name), getattr(b.result, name))

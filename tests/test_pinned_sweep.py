"""Sweep and simulator behaviours no other test pinned (issue 20, item 6). Expectations come
from a second path in the same test: each run alone (the batch of one) against the batched
run, bit for bit; a fresh folder against a resumed one, byte for byte; hand values (targets,
sample counts, zeros for a dead row)."""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import json
import math
from pathlib import Path

import numpy as np

import fjr_mj.sweep as sweep
from fjr_mj.controllers.registry import build_controller
from fjr_mj.params import preset
from fjr_mj.reference import StepReference
from fjr_mj.scenario import expand, parse_scenario
from fjr_mj.simulator import BatchSimulator, Impact, RunStatus
from fjr_mj.sweep import run_all, run_one, run_sweep

BASE = {
    "name": "pinned",
    "model": {"links": 1, "preset": "paper_sec6"},
    "controllers": [
        {"type": "pd", "kp": 40, "kd": 10, "label": "a"},
        {"type": "pd", "kp": 20, "kd": 10, "label": "b"},
    ],
    "reference": {"type": "step", "target_deg": [30, 60, 90]},
    "duration_s": 0.1,
}
ARRAYS = ("t", "q_link", "dq_link", "q_motor", "dq_motor", "voltage", "q_ref")


def _specs(data=None):
    return expand(parse_scenario(data or BASE, source="<test>"))


def _same_result(a, b) -> None:
    for k in ARRAYS:
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


class _Counting:
    """Wraps run_batch (in-process runs) and records the ids it simulated."""

    def __init__(self, monkeypatch):
        self.ids: list[str] = []
        real = sweep.run_batch

        def wrapped(specs, **kw):
            self.ids += [s.id for s in specs]
            return real(specs, **kw)

        monkeypatch.setattr(sweep, "run_batch", wrapped)


def _folder_bytes(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.glob("*.npz"))} | {
        "summary.json": (d / "summary.json").read_bytes()
    }


# -- batching ------------------------------------------------------------------------------------


def test_batch_size_splitting_a_controllers_runs_keeps_each_groups_references():
    """2 controllers x 3 targets stepped in batches of 2, so a controller's runs (and one
    controller object's row groups) are split across batches: every run logs its own target
    as q_ref (hand value: radians of the spec's target) and equals the run alone, bit for bit."""
    specs = _specs()
    out = run_all(specs, batch_size=2, workers=1, progress=False)
    for s, o in zip(specs, out, strict=True):
        assert o.status == "completed", o.reason
        target = math.radians(float(s.id.split("-")[2].removesuffix("deg")))
        np.testing.assert_allclose(o.result.q_ref, target, rtol=0, atol=1e-15)
        _same_result(o.result, run_one(s).result)


def test_run_all_with_runs_of_different_durations():
    """Runs of 0.05 s and 0.12 s interleaved: each keeps its own length (N = duration / 1 ms)
    and its own arrays (= the run alone, bit for bit), in the order of the specs."""
    specs = _specs()[:4]
    durations = [0.05, 0.12, 0.12, 0.05]
    specs = [dataclasses.replace(s, duration_s=d) for s, d in zip(specs, durations, strict=True)]
    out = run_all(specs, workers=1, progress=False)
    assert [o.spec.id for o in out] == [s.id for s in specs]
    for s, o, d in zip(specs, out, durations, strict=True):
        assert o.status == "completed", o.reason
        assert len(o.result.t) == round(d / 1e-3)
        _same_result(o.result, run_one(s).result)


class _Boom:
    """A batch controller: row i outputs 1e9 V from t ≥ 0.02 s where ``boom[i]``, else a PD
    law on the motor angle; it records every measurement it is given."""

    def __init__(self, boom):
        self.boom = np.asarray(boom, dtype=bool)
        self.seen: list[tuple[float, np.ndarray]] = []

    def reset_batch(self, nsim):
        assert nsim == len(self.boom)
        self.seen = []

    def batch(self, meas, ref):
        self.seen.append((meas.t, np.hstack([meas.q, meas.dq, meas.theta, meas.dtheta])))
        u = 20.0 * (ref.q - meas.theta) - 5.0 * meas.dtheta
        if meas.t >= 0.02:
            u[self.boom] = 1e9
        return u

    def info(self):
        return {"type": "boom"}


def test_diverged_rows_are_hidden_from_the_controller_and_from_the_other_rows():
    """Row 0 is driven to divergence; from its divergence on the controller reads it as zeros
    (never NaN or a huge state), and row 1's run equals the same run in a batch of its own."""
    p = preset("paper_sec6", 1)
    ref = StepReference((math.radians(60),))
    both = _Boom([True, False])
    res = BatchSimulator([p, p]).run([both, both], [ref, ref], duration_s=0.3)
    assert res[0].status is RunStatus.DIVERGED and res[1].status is RunStatus.COMPLETED
    t_dead = res[0].t[-1]  # its last logged sample is before the divergence
    after = [x for t, x in both.seen if t > t_dead + 1e-3]
    assert after, "the batch went on after row 0 diverged"
    for x in after:
        np.testing.assert_array_equal(x[0], 0.0)
        assert np.isfinite(x[1]).all()
    alone = _Boom([False])
    (solo,) = BatchSimulator([p]).run([alone], [ref], duration_s=0.3)
    _same_result(res[1], solo)


def test_a_diverged_run_after_an_impact_has_no_impact_recovery():
    """An impact of 1e7 N m blows the run up: it diverges, and its impact metrics are None
    (undefined), never a recovery time read off the truncated arrays."""
    data = dict(BASE, controllers=[BASE["controllers"][0]], duration_s=0.3)
    data["reference"] = {"type": "step", "target_deg": 60}
    data["disturbances"] = [{"type": "impact", "link": 1, "at_s": 0.05, "torque_Nm": 1e7}]
    (spec,) = _specs(data)
    assert spec.disturbances == (Impact(link=1, at_s=0.05, torque_Nm=1e7, duration_s=0.05),)
    out = run_one(spec)
    assert out.status == "diverged", (out.status, out.reason)
    assert out.metrics["impact_recovery_s"] is None
    assert out.metrics["impact_peak_deviation_deg"] is None
    # ...while the same impact at 1 N m is recovered (the metric is defined there).
    data["disturbances"][0]["torque_Nm"] = 1.0
    (mild,) = _specs(data)
    ok = run_one(dataclasses.replace(mild, duration_s=0.3))
    assert ok.status == "completed" and ok.metrics["impact_peak_deviation_deg"] is not None


# -- resume ------------------------------------------------------------------------------------


def test_resume_after_a_deleted_npz_redoes_that_run_only(tmp_path, monkeypatch):
    specs = _specs()
    first, fresh = tmp_path / "first", tmp_path / "fresh"
    assert run_sweep("pinned", specs, first, progress=False, recording=False).state == "done"
    run_sweep("pinned", specs, fresh, progress=False, recording=False)
    gone = specs[3].id
    (first / f"{gone}.npz").unlink()
    counting = _Counting(monkeypatch)
    res = run_sweep("pinned", specs, first, resume=True, progress=False, recording=False)
    assert res.state == "done" and counting.ids == [gone]
    assert _folder_bytes(first) == _folder_bytes(fresh)


def test_a_second_resume_simulates_nothing_and_changes_nothing(tmp_path, monkeypatch):
    specs = _specs()
    d = tmp_path / "out"
    run_sweep("pinned", specs, d, progress=False, recording=False)
    (d / f"{specs[0].id}.npz").unlink()
    run_sweep("pinned", specs, d, resume=True, progress=False, recording=False)
    after_first = _folder_bytes(d)
    journal = (d / ".fjr_mj" / "journal.jsonl").read_text()
    counting = _Counting(monkeypatch)
    res = run_sweep("pinned", specs, d, resume=True, progress=False, recording=False)
    assert res.state == "done" and counting.ids == [] and res.simulated == 0
    assert res.kept == len(specs)
    assert _folder_bytes(d) == after_first
    entries = [json.loads(x) for x in (d / ".fjr_mj" / "journal.jsonl").read_text().splitlines()]
    assert {e["id"] for e in entries} == {s.id for s in specs}
    assert len(journal.splitlines()) >= len(specs)


class _Broken(cf.ThreadPoolExecutor):
    """An executor whose every task fails as a broken pool: every run ends ``not run``."""

    def submit(self, fn, *a, **k):
        fut: cf.Future = cf.Future()
        fut.set_exception(cf.BrokenExecutor("gone"))
        return fut


def test_not_run_outcomes_never_enter_the_journal_and_are_run_on_resume(tmp_path, monkeypatch):
    """The journal lists finished runs only: runs that never ran are not journaled (else a
    resume could keep them); a resume then simulates exactly them."""
    specs = _specs()[:3]
    d = tmp_path / "out"
    with _Broken(1) as ex:
        res = run_sweep("pinned", specs, d, executor=ex, progress=False, recording=False)
    assert [r.status for r in res.records] == ["not run"] * 3
    jpath = d / ".fjr_mj" / "journal.jsonl"
    lines = jpath.read_text().splitlines() if jpath.exists() else []
    assert [json.loads(x) for x in lines if x.strip()] == []
    summary = json.loads((d / "summary.json").read_text())
    assert [r["status"] for r in summary["runs"]] == ["not run"] * 3
    counting = _Counting(monkeypatch)
    res = run_sweep("pinned", specs, d, resume=True, progress=False, recording=False)
    assert sorted(counting.ids) == sorted(s.id for s in specs)
    assert [r.status for r in res.records] == ["completed"] * 3
    entries = [json.loads(x) for x in jpath.read_text().splitlines()]
    assert sorted(e["id"] for e in entries) == sorted(s.id for s in specs)
    assert all(e["status"] == "completed" for e in entries)


# -- the friction plugin's per-simulation configuration -------------------------------------------


def test_plugin_values_of_unequal_text_length_step_in_one_batch_each_with_its_own_friction():
    """Two plants whose friction values print to texts of different lengths (0.1 against
    0.123456789012345, 50 against 47.5) in one batch: the padded configuration keeps one model
    structure (the plugin text becomes a per-simulation field, not a fallback to one model per
    simulation), and each simulation equals its run alone bit for bit. The two frictions give
    different runs, so a batch that used one friction for both would fail the comparison."""
    p = preset("paper_sec6", 1)
    q = p.with_values({"friction.coulomb": 0.123456789012345, "friction.alpha": 47.5})
    assert len(repr(q.frictions[0].coulomb)) != len(repr(p.frictions[0].coulomb))
    ref = StepReference((math.radians(60),))

    def pd():
        return build_controller("pd", p, 1e-3, {})

    sim = BatchSimulator([p, q])
    assert sim.per_sim_fields and all("plugin" in f for f in sim.per_sim_fields), sim.per_sim_fields
    c = pd()
    res = sim.run([c, c], [ref, ref], duration_s=0.3)
    for plant, r in zip((p, q), res, strict=True):
        (alone,) = BatchSimulator([plant]).run([pd()], [ref], duration_s=0.3)
        _same_result(r, alone)
    assert not np.array_equal(res[0].q_motor, res[1].q_motor)

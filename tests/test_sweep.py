"""run_one / run_all: parallel equals serial, failures stay local, any Executor plugs in."""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import json

import numpy as np
import pytest

from fjr_mj.scenario import expand, parse_scenario
from fjr_mj.sweep import ARRAY_NAMES, format_table, run_all, run_one, save_npz, summary

SCENARIO = {
    "name": "sweep_test",
    "model": {"links": 1, "preset": "paper_sec6"},
    "controllers": [{"type": "pd", "kp": 40, "kd": 10}],
    "reference": {"type": "step", "target_deg": [60]},
    "duration_s": 0.4,
    "sweep": {"scale": {"link.mass": [0.5, 1.0, 1.5]}},
}


@pytest.fixture(scope="module")
def specs():
    return expand(parse_scenario(SCENARIO, source="<test>"))


@pytest.fixture(scope="module")
def serial(specs):
    return run_all(specs, workers=1, progress=False)


def _same(a, b):
    assert [o.id for o in a] == [o.id for o in b]
    for x, y in zip(a, b, strict=True):
        assert x.status == y.status and x.reason == y.reason
        assert json.dumps(x.metrics) == json.dumps(y.metrics)
        for name in ARRAY_NAMES:
            np.testing.assert_array_equal(getattr(x.result, name), getattr(y.result, name))


def test_serial_runs_complete(serial):
    assert [o.status for o in serial] == ["completed"] * 3
    assert all(o.metrics["bounded"] for o in serial)
    # Heavier plant, same (nominal) controller: different responses.
    assert not np.array_equal(serial[0].result.q_link, serial[2].result.q_link)


def test_process_pool_equals_serial(specs, serial):
    with cf.ProcessPoolExecutor(max_workers=2) as pool:
        parallel = run_all(specs, executor=pool, progress=False)
    _same(parallel, serial)


def test_default_workers_equals_serial(specs, serial):
    _same(run_all(specs, workers=2, progress=False), serial)


def test_default_workers_rule(specs):
    """A pool of one process per CPU only for sweeps of POOL_MIN_STEPS physics steps or more
    (and at least two runs); the count is capped by the runs."""
    from fjr_mj import sweep

    # 3 runs x 0.4 s at 0.5 ms = 2400 steps, far below 2^19
    assert sweep.default_workers(specs, cpus=2) == 1
    long = [dataclasses.replace(s, duration_s=100.0) for s in specs]  # 3 x 200 000 steps
    assert sweep.default_workers(long, cpus=2) == 2
    assert sweep.default_workers(long, cpus=16) == 3
    assert sweep.default_workers(long, cpus=1) == 1
    assert sweep.default_workers(long[:1], cpus=16) == 1  # one run: nothing to share
    # the threshold itself: steps counted as runs x samples x steps per sample x links
    per_run = round(100.0 / long[0].control_dt_s) * 2 * long[0].n_links
    assert per_run * 2 < sweep.POOL_MIN_STEPS <= per_run * 3
    assert sweep.default_workers(long[:2], cpus=2) == 1


def test_default_workers_stay_in_process_where_workers_are_not_forked(specs, monkeypatch):
    """Under spawn or forkserver a worker re-imports the caller's __main__ (an unguarded script
    would start its sweep again): the default is then this process."""
    import multiprocessing

    from fjr_mj import sweep

    long = [dataclasses.replace(s, duration_s=100.0) for s in specs]
    for method, want in (("fork", 2), ("spawn", 1), ("forkserver", 1)):
        monkeypatch.setattr(multiprocessing, "get_start_method", lambda *a, m=method: m)
        assert sweep.default_workers(long, cpus=2) == want


def test_pool_batches_come_in_whole_rounds_of_equal_size(specs):
    """With N workers the runs are cut into whole rounds of N near-equal batches of at most
    MAX_BATCH_RUNS (no worker left with a longer last batch); in one process, full batches."""
    from fjr_mj import sweep

    many = [dataclasses.replace(specs[0], id=f"r{i}", index=i) for i in range(1000)]
    assert [len(c) for c in sweep._plan(many, None, 2)] == [250] * 4
    assert [len(c) for c in sweep._plan(many[:600], None, 2)] == [150] * 4
    assert [len(c) for c in sweep._plan(many[:64], None, 2)] == [32, 32]
    assert [len(c) for c in sweep._plan(many[:3], None, 2)] == [2, 1]
    assert [len(c) for c in sweep._plan(many[:600], None, 1)] == [256, 256, 88]
    assert [len(c) for c in sweep._plan(many[:600], 100, 2)] == [100] * 6  # as asked


def test_no_workers_given_runs_the_default_pool(specs, serial, monkeypatch):
    """workers=None takes default_workers' answer; the pool's outcomes equal serial ones."""
    from fjr_mj import sweep

    pools = []
    real = sweep._on_pool
    monkeypatch.setattr(sweep, "POOL_MIN_STEPS", 1)
    monkeypatch.setattr(sweep, "usable_cpus", lambda: 2)
    monkeypatch.setattr(
        sweep, "_on_pool", lambda n, c, t, *a: pools.append((n, t)) or real(n, c, t, *a)
    )
    _same(run_all(specs, progress=False), serial)
    assert pools == [(2, 1)]  # two processes, one thread each
    pools.clear()
    run_all(specs, progress=False, nthread=1)  # threads asked for: this process
    run_all(specs, progress=False, workers=1)
    assert pools == []


def test_thread_pool_plugs_in(specs, serial):
    with cf.ThreadPoolExecutor(max_workers=2) as pool:
        threaded = run_all(specs, executor=pool, progress=False)
    _same(threaded, serial)


def test_failing_run_does_not_lose_the_others(specs):
    bad = dataclasses.replace(specs[1], controller_type="no_such_law")
    out = run_all([specs[0], bad, specs[2]], workers=2, progress=False)
    assert [o.status for o in out] == ["completed", "failed", "completed"]
    assert out[1].reason == "KeyError: \"controller type 'no_such_law' is not registered\""
    assert out[1].result is None and out[1].metrics is None and out[1].traceback


@pytest.mark.parametrize("mode", ["serial", "threads"])
def test_controller_that_raises(specs, monkeypatch, mode, register_raising_controller):
    register_raising_controller(0.1)
    bad = dataclasses.replace(specs[0], controller_type="raises")
    todo = [bad, specs[1]]
    if mode == "serial":
        out = run_all(todo, workers=1, progress=False)
    else:
        with cf.ThreadPoolExecutor(2) as pool:
            out = run_all(todo, executor=pool, progress=False)
    assert out[0].status == "failed"
    assert out[0].reason == "RuntimeError: controller exploded"
    assert out[0].controller_info == {"type": "raises"}
    assert out[1].status == "completed"


def test_outputs(tmp_path, serial):
    path = save_npz(serial[0], tmp_path)
    with np.load(path) as z:
        assert set(z.files) == set(ARRAY_NAMES) | {"meta"}
        meta = json.loads(str(z["meta"]))
    assert meta["params"]["link"][0]["mass"] == pytest.approx(0.35)
    assert meta["nominal_params"]["link"][0]["mass"] == 0.7
    assert meta["controller"] == {
        "type": "pd",
        "kp": 40.0,
        "kd": 10.0,
        "gravity_compensation": True,
    }
    for key in ("timestep", "control_dt", "integrator", "disturbances", "reference", "seed"):
        assert key in meta
    s = summary("sweep_test", serial)
    assert s["scenario"] == "sweep_test"
    assert s["runs"][0]["overrides"] == {"set": {}, "scale": {"link.mass": 0.5}}
    assert set(s["runs"][0]) >= {
        "id",
        "controller",
        "reference",
        "overrides",
        "status",
        "reason",
        "metrics",
    }
    table = format_table(serial)
    assert table.splitlines()[0].split()[:3] == ["id", "status", "rise_s"]
    assert len(table.splitlines()) == 2 + len(serial)


def test_run_one_is_deterministic(specs):
    a, b = run_one(specs[0]), run_one(specs[0])
    _same([a], [b])


def test_impact_disturbance_reaches_the_plant():
    data = dict(
        SCENARIO,
        sweep=None,
        duration_s=0.4,
        disturbances=[
            {"type": "impact", "link": 1, "at_s": 0.1, "torque_Nm": 3.0, "duration_s": 0.05}
        ],
    )
    data.pop("sweep")
    (hit,) = expand(parse_scenario(data, source="<test>"))
    calm = dataclasses.replace(hit, disturbances=())
    a, b = run_one(hit), run_one(calm)
    assert a.status == b.status == "completed"
    k = int(0.1 / hit.control_dt_s)
    np.testing.assert_array_equal(a.result.q_link[: k + 1], b.result.q_link[: k + 1])
    assert a.result.q_link[-1, 0] > b.result.q_link[-1, 0] + 1e-3  # pushed along +q
    assert a.result.meta["disturbances"][0]["torque_Nm"] == 3.0


def test_run_scenario_python_api(tmp_path):
    from fjr_mj.workflow import run_scenario

    out = run_scenario(
        "examples/sweep_pd",
        out_dir=tmp_path,
        workers=1,
        duration_s=0.1,
        recording=False,
        progress=False,
    )
    assert [o.status for o in out] == ["completed"] * 3
    assert (tmp_path / "summary.json").exists()
    assert (tmp_path / f"{out[0].id}.npz").exists()
    assert not (tmp_path / "recording.rrd").exists()


def test_the_recordings_npz_reader_knows_every_array_the_sweep_writes():
    from fjr_mj.recording import NpzRun
    from fjr_mj.sweep import ARRAY_NAMES

    assert NpzRun.ARRAYS == ARRAY_NAMES

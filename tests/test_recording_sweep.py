"""The recording of a sweep stopped part way: what finished is written, and the end message of
``fjr-mj run`` says which runs the recording holds series for."""

from __future__ import annotations

import concurrent.futures as cf
import threading
from collections import defaultdict

import rerun.chunk

from fjr_mj.recording import planned_series, series_note
from fjr_mj.scenario import expand, parse_scenario
from fjr_mj.sweep import run_sweep

SCENARIO = {
    "name": "rec_interrupt",
    "model": {"links": 1, "preset": "paper_sec6"},
    "controllers": [{"type": "pd", "kp": 40, "kd": 20}],
    "reference": {"type": "step", "target_deg": [30]},
    "duration_s": 0.2,
    "monte_carlo": {"samples": 6, "seed": 3},
}


class StopsAfterFirst(cf.Executor):
    """Runs the first task at once; every later one ends a second later as if Ctrl-C hit
    while the sweep waited for it (by then the first batch is long written: milliseconds)."""

    def __init__(self) -> None:
        self.n = 0
        self.timers: list[threading.Timer] = []

    def submit(self, fn, /, *args, **kwargs):  # type: ignore[override]
        fut: cf.Future = cf.Future()
        self.n += 1
        if self.n == 1:
            fut.set_result(fn(*args, **kwargs))
        else:
            timer = threading.Timer(1.0, fut.set_exception, (KeyboardInterrupt(),))
            timer.start()
            self.timers.append(timer)
        return fut


def test_an_interrupted_sweep_writes_the_recording_of_what_finished(tmp_path):
    specs = expand(parse_scenario(SCENARIO, source="<test>"))
    res = run_sweep("rec_interrupt", specs, tmp_path, executor=StopsAfterFirst(), workers=3,
                    batch_size=2, progress=False)  # fmt: skip
    assert res.state == "interrupted"
    done = [r.id for r in res.records if r.status == "completed"]
    assert done and len(done) < len(specs)  # part of the sweep
    rrd = tmp_path / "recording.rrd"
    assert rrd.is_file()
    rows: dict[str, int] = defaultdict(int)
    for chunk in rerun.chunk.RrdReader(rrd).store().stream():
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.num_rows
    # the metrics table holds the finished runs only (not-run ones are left out) ...
    assert rows["/metrics/table"] == len(done)
    # ... and each of them has its series (fewer than max_series_runs)
    assert {p.split("/")[2] for p in rows if p.startswith("/runs/")} == set(done)


def test_the_end_message_names_the_runs_with_series():
    metrics = {f"r{i:03d}": {"iae_rad_s": float(i), "bounded": True} for i in range(100)}
    chosen = planned_series(metrics, 5)
    assert [rid for rid, _ in chosen] == ["r000", "r001", "r002", "r098", "r099"]
    assert series_note(chosen, 100) == "series of 5 of 100 runs: r000, r001, r002, r098, r099"
    assert series_note(planned_series(metrics, None), 100) == "series of all 100 runs"
    many = planned_series(metrics, 30)
    assert series_note(many, 100).endswith(", ... (22 more)")

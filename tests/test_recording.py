"""The rerun recording: entity paths, sample counts, blueprint; forward kinematics."""

from __future__ import annotations

import math
from collections import defaultdict

import mujoco
import numpy as np
import pytest
import rerun.chunk

from fjr_mj.params import preset
from fjr_mj.recording import forward_kinematics, write_recording
from fjr_mj.scenario import expand, parse_scenario
from fjr_mj.sweep import run_all


def _rows(path) -> dict[str, int]:
    """Temporal rows per entity path, read back with rerun.chunk.RrdReader."""
    rows: dict[str, int] = defaultdict(int)
    for chunk in rerun.chunk.RrdReader(path).store().stream():
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.num_rows
    return dict(rows)


@pytest.fixture(scope="module")
def outcomes():
    data = {
        "name": "rec_test",
        "model": {"links": 2, "preset": "paper_table"},
        # Saturated: applied and commanded voltages differ, so their series can be told apart.
        "overrides": {"motor.voltage_limit": 5.0},
        "controllers": [{"type": "pd", "kp": 40, "kd": 10}],
        "reference": {"type": "step", "target_deg": [[30, 10], 20]},
        "duration_s": 0.5,
    }
    return run_all(expand(parse_scenario(data)), workers=1, progress=False)


def test_recording_holds_every_run(tmp_path, outcomes):
    path = write_recording(
        tmp_path / "recording.rrd", [(o.id, o.result) for o in outcomes], scenario="rec_test"
    )
    rows = _rows(path)
    n = outcomes[0].result.t.size  # 500 control samples
    for o in outcomes:
        base = f"/runs/{o.id}"
        for k in (1, 2):
            for sub in (
                f"angle_deg/q{k}",
                f"angle_deg/theta{k}",
                f"angle_deg/ref{k}",
                f"voltage_V/applied{k}",
                f"voltage_V/command{k}",
                f"deflection_deg/joint{k}",
                f"error_deg/link{k}",
            ):
                assert rows[f"{base}/{sub}"] == n, sub
        # The robot at ~50 Hz: 1 ms control -> every 20th sample.
        for sub in ("robot/links", "robot/joints", "robot/motors", "robot/reference"):
            assert rows[f"{base}/{sub}"] == math.ceil(n / 20), sub
    reader = rerun.chunk.RrdReader(path)
    assert len(reader.recordings()) == 1
    assert reader.recordings()[0].application_id == "fjr_mj"
    assert len(reader.blueprints()) == 1


def test_recording_values_are_degrees(tmp_path, outcomes):
    o = outcomes[0]
    res = o.result
    path = write_recording(tmp_path / "r.rrd", [(o.id, res)], scenario="x")
    values: dict[str, list[float]] = defaultdict(list)
    times: dict[str, list[object]] = defaultdict(list)
    for chunk in rerun.chunk.RrdReader(path).store().stream():
        if chunk.entity_path.startswith(f"/runs/{o.id}/") and not chunk.is_static:
            batch = chunk.to_record_batch()
            if "Scalars:scalars" not in batch.schema.names:
                continue  # the 3-D robot
            sub = chunk.entity_path.removeprefix(f"/runs/{o.id}/")
            values[sub] += [v[0] for v in batch.column("Scalars:scalars").to_pylist()]
            times[sub] += batch.column("time").to_pylist()
    assert np.any(res.voltage != res.voltage_command)
    deg = np.degrees
    for k in (1, 2):
        i = k - 1
        # Each series from the run's arrays, as the entity names say (signs included).
        want = {
            f"angle_deg/q{k}": deg(res.q_link[:, i]),
            f"angle_deg/theta{k}": deg(res.q_motor[:, i]),
            f"angle_deg/ref{k}": deg(res.q_ref[:, i]),
            f"voltage_V/applied{k}": res.voltage[:, i],
            f"voltage_V/command{k}": res.voltage_command[:, i],
            f"deflection_deg/joint{k}": deg(res.q_motor[:, i] - res.q_link[:, i]),
            f"error_deg/link{k}": deg(res.q_ref[:, i] - res.q_link[:, i]),
        }
        for sub, expected in want.items():
            # float64 scalars stored as is: only the degree conversion's rounding
            np.testing.assert_allclose(values[sub], expected, rtol=1e-12, atol=1e-12, err_msg=sub)
            assert len(times[sub]) == res.t.size, sub


def test_forward_kinematics_matches_mujoco():
    from fjr_mj.model import build_model

    p = preset("paper_sec6", 3)
    m = build_model(p)
    d = mujoco.MjData(m)
    q = np.array([0.4, -1.1, 2.0])
    for i, qi in enumerate(q, start=1):
        d.qpos[m.joint(f"link{i}").qposadr[0]] = qi
    mujoco.mj_forward(m, d)
    pts = forward_kinematics(q[None], [x.length for x in p.links])[0]
    for i in (2, 3):
        np.testing.assert_allclose(pts[i - 1], d.body(f"link{i}").xpos, atol=1e-12)


def test_failed_runs_are_skipped(tmp_path, outcomes):
    path = write_recording(tmp_path / "r.rrd", [("a", None), (outcomes[0].id, outcomes[0].result)])
    rows = _rows(path)
    assert rows  # the completed run is there (all() of nothing would pass)
    assert all(p.startswith(f"/runs/{outcomes[0].id}") for p in rows)


def test_blueprint_has_views_per_run(tmp_path, outcomes):
    path = write_recording(tmp_path / "r.rrd", [(o.id, o.result) for o in outcomes])
    reader = rerun.chunk.RrdReader(path)
    origins = set()
    for chunk in reader.store(store=reader.blueprints()[0]).stream():
        if chunk.entity_path.startswith("/view/"):
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if "origin" in name.lower():
                    origins.update(v[0] for v in batch.column(name).to_pylist() if v)
    assert "/runs" in origins  # the overview
    for o in outcomes:
        for sub in ("angle_deg", "voltage_V", "error_deg", "deflection_deg", "robot"):
            assert f"/runs/{o.id}/{sub}" in origins

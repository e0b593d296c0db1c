"""The rerun recording, read back with rerun.chunk.RrdReader: entity paths, sample counts,
values, the 3-D drawing against forward kinematics, recording ids, the blueprint (every run
with series reachable, camera, ground), colours and names; the bounded series selection of
large sweeps; runs read from npz files."""

from __future__ import annotations

import itertools
import math
import uuid
from collections import defaultdict
from pathlib import Path

import mujoco
import numpy as np
import pyarrow as pa
import pytest
import rerun.chunk

from fjr_mj.params import preset
from fjr_mj.recording import (
    MAX_SERIES_RUNS,
    forward_kinematics,
    load_run,
    select_series_runs,
    write_recording,
)
from fjr_mj.scenario import expand, parse_scenario
from fjr_mj.sweep import run_all, save_npz

# Geometry is stored as float32: 0.5 m arms carry ~3e-8 m of rounding; 1e-6 m bounds it.
F32_ATOL_M = 1e-6


def _rows(path) -> dict[str, int]:
    """Temporal rows per entity path, read back with rerun.chunk.RrdReader."""
    rows: dict[str, int] = defaultdict(int)
    for chunk in rerun.chunk.RrdReader(path).store().stream():
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.num_rows
    return dict(rows)


def _temporal(path, entity: str, column: str, timeline: str = "time"):
    """(times, values) of one component column of one entity, in time order."""
    times, values = [], []
    for chunk in rerun.chunk.RrdReader(path).store().stream():
        if chunk.entity_path == entity and not chunk.is_static:
            batch = chunk.to_record_batch()
            if column not in batch.schema.names:
                continue
            tcol = batch.column(timeline)
            if pa.types.is_duration(tcol.type):
                times += list(tcol.cast(pa.int64()).to_numpy() / 1e9)
            else:
                times += tcol.to_pylist()
            values += batch.column(column).to_pylist()
    order = np.argsort(times, kind="stable")
    return [times[i] for i in order], [values[i] for i in order]


def _static(path) -> dict[str, dict[str, object]]:
    """Static components: {entity: {column: first value}}."""
    out: dict[str, dict[str, object]] = defaultdict(dict)
    for chunk in rerun.chunk.RrdReader(path).store().stream():
        if chunk.is_static:
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if ":" in name:
                    out[chunk.entity_path][name] = batch.column(name).to_pylist()[-1]
    return dict(out)


def _blueprint(path) -> dict[str, dict[str, object]]:
    """The blueprint's components, {entity: {column: last value}}."""
    reader = rerun.chunk.RrdReader(path)
    (bp,) = reader.blueprints()
    out: dict[str, dict[str, object]] = defaultdict(dict)
    for chunk in reader.store(store=bp).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:
                out[chunk.entity_path.lstrip("/")][name] = batch.column(name).to_pylist()[-1]
    return dict(out)


def _reachable_views(bp: dict[str, dict[str, object]]) -> list[dict[str, object]]:
    """Views reachable from the viewport's root container, depth first, with their tab."""
    root = uuid.UUID(bytes=bytes(bp["viewport"]["ViewportBlueprint:root_container"][0]))
    views: list[dict[str, object]] = []

    def walk(node: str, tab: str | None) -> None:
        entry = bp[node]
        if node.startswith("view/"):
            views.append({**entry, "id": node, "tab": tab})
            return
        name = (entry.get("ContainerBlueprint:display_name") or [None])[0]
        for child in entry["ContainerBlueprint:contents"]:
            walk(child, tab if tab is not None else name)

    walk(f"container/{root}", None)
    return views


def _origin(view: dict[str, object]) -> str:
    return view["ViewBlueprint:space_origin"][0]  # type: ignore[index]


@pytest.fixture(scope="module")
def outcomes():
    data = {
        "name": "rec_test",
        "model": {"links": 2, "preset": "paper_table"},
        # Saturated: applied and commanded voltages differ, so their series can be told apart.
        # Unequal links: a joint drawn at the wrong link's length shows.
        "overrides": {"motor.voltage_limit": 5.0, "link[2].length": 0.3},
        "controllers": [{"type": "pd", "kp": 40, "kd": 10}],
        "reference": {"type": "step", "target_deg": [[30, 10], 20]},
        "duration_s": 0.5,
    }
    return run_all(expand(parse_scenario(data)), workers=1, progress=False)


class Synthetic:
    """A run with the SimResult attributes: q_link of run i ramps to i/10 rad."""

    live = 0
    peak = 0

    def __init__(self, i: int, *, n: int = 2, samples: int = 200, status: str = "completed"):
        t = np.arange(samples) * 1e-3
        self.t = t
        ramp = np.outer(np.minimum(t / t[-1], 1.0), np.full(n, 0.1 * i))
        self.q_link = ramp
        self.dq_link = np.zeros_like(ramp)
        self.q_motor = ramp + 0.01
        self.dq_motor = np.zeros_like(ramp)
        self.voltage = np.ones_like(ramp)
        self.voltage_command = 2 * np.ones_like(ramp)
        self.q_ref = np.full_like(ramp, 0.1 * i)
        self.status = status
        self.meta = {"params": {"link": [{"length": 0.4 + 0.1 * k} for k in range(n)]}}
        Synthetic.live += 1
        Synthetic.peak = max(Synthetic.peak, Synthetic.live)

    def __del__(self) -> None:
        Synthetic.live -= 1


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
    # Metrics: one row per run on the `run` time line.
    assert rows["/metrics/run"] == len(outcomes)
    assert rows["/metrics/iae_rad_s"] == len(outcomes)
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


def test_metrics_of_every_run_are_scalars(tmp_path, outcomes):
    path = write_recording(tmp_path / "r.rrd", [(o.id, o.result) for o in outcomes],
                           metrics={o.id: o.metrics for o in outcomes})  # fmt: skip
    for key in ("iae_rad_s", "overshoot_pct", "peak_voltage_V", "peak_deflection_rad"):
        idx, vals = _temporal(path, f"/metrics/{key}", "Scalars:scalars", timeline="run")
        assert idx == list(range(len(outcomes))), key
        # stored as float64: exactly summary.json's values
        assert [v[0] for v in vals] == [o.metrics[key] for o in outcomes], key
    _, bounded = _temporal(path, "/metrics/bounded", "Scalars:scalars", timeline="run")
    assert [v[0] for v in bounded] == [1.0] * len(outcomes)
    _, text = _temporal(path, "/metrics/run", "TextLog:text", timeline="run")
    for o, line in zip(outcomes, text, strict=True):
        assert line[0].startswith(o.id)


def test_robot_drawing_is_the_forward_kinematics(tmp_path, outcomes):
    o = outcomes[0]
    res = o.result
    l1, l2 = (link["length"] for link in res.meta["params"]["link"])
    assert (l1, l2) == (0.53, 0.3)  # the fixture's unequal links
    path = write_recording(tmp_path / "r.rrd", [(o.id, res)])
    sel = np.arange(0, res.t.size, 20)  # ~50 Hz of a 1 kHz run
    q1, q2 = res.q_link[sel, 0], res.q_link[sel, 1]
    # Written out: relative angles from hanging down, hinge along +y.
    elbow = np.stack([-l1 * np.sin(q1), 0 * q1, -l1 * np.cos(q1)], axis=1)
    tip = elbow + np.stack([-l2 * np.sin(q1 + q2), 0 * q1, -l2 * np.cos(q1 + q2)], axis=1)
    base = np.zeros_like(elbow)

    times, strips = _temporal(path, f"/runs/{o.id}/robot/links", "LineStrips3D:strips")
    np.testing.assert_allclose(times, res.t[sel], rtol=0, atol=1e-9)  # ns time stamps
    got = np.array([s[0] for s in strips])  # one strip per sample: base, elbow, tip
    np.testing.assert_allclose(got, np.stack([base, elbow, tip], axis=1), atol=F32_ATOL_M)

    _, joints = _temporal(path, f"/runs/{o.id}/robot/joints", "Points3D:positions")
    np.testing.assert_allclose(np.array(joints), np.stack([base, elbow], 1), atol=F32_ATOL_M)

    # Motor ticks: 0.35 l_i long from joint i at the motor's absolute angle.
    th1, th2 = res.q_motor[sel, 0], res.q_motor[sel, 1]
    end1 = 0.35 * l1 * np.stack([-np.sin(th1), 0 * th1, -np.cos(th1)], axis=1)
    end2 = elbow + 0.35 * l2 * np.stack([-np.sin(q1 + th2), 0 * q1, -np.cos(q1 + th2)], axis=1)
    _, ticks = _temporal(path, f"/runs/{o.id}/robot/motors", "LineStrips3D:strips")
    want = np.stack([np.stack([base, end1], 1), np.stack([elbow, end2], 1)], axis=1)
    np.testing.assert_allclose(np.array(ticks), want, atol=F32_ATOL_M)

    # Reference pose from q_ref.
    r1, r2 = res.q_ref[sel, 0], res.q_ref[sel, 1]
    relbow = np.stack([-l1 * np.sin(r1), 0 * r1, -l1 * np.cos(r1)], axis=1)
    rtip = relbow + np.stack([-l2 * np.sin(r1 + r2), 0 * r1, -l2 * np.cos(r1 + r2)], axis=1)
    _, rstrips = _temporal(path, f"/runs/{o.id}/robot/reference", "LineStrips3D:strips")
    np.testing.assert_allclose(
        np.array([s[0] for s in rstrips]), np.stack([base, relbow, rtip], 1), atol=F32_ATOL_M
    )

    # Static axes at the base and the reach circle, radius l1 + l2, in the x-z plane.
    static = _static(path)
    arrows = np.array(static[f"/runs/{o.id}/robot/axes"]["Arrows3D:vectors"])
    np.testing.assert_allclose(arrows, 0.25 * (l1 + l2) * np.eye(3), atol=F32_ATOL_M)
    circle = np.array(static[f"/runs/{o.id}/robot/reach"]["LineStrips3D:strips"][0])
    np.testing.assert_allclose(np.linalg.norm(circle, axis=1), l1 + l2, atol=F32_ATOL_M)
    np.testing.assert_allclose(circle[:, 1], 0.0, atol=F32_ATOL_M)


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


def test_failed_runs_have_no_series(tmp_path, outcomes):
    o = outcomes[0]
    path = write_recording(tmp_path / "r.rrd", [("a", None), (o.id, o.result)])
    rows = _rows(path)
    runs = {p.split("/")[2] for p in rows if p.startswith("/runs/")}
    assert runs == {o.id}
    _, text = _temporal(path, "/metrics/run", "TextLog:text", timeline="run")
    _, level = _temporal(path, "/metrics/run", "TextLog:level", timeline="run")
    assert text[0] == ["a (failed)"] and level[0] == ["ERROR"]


def test_two_recordings_are_two_sources(tmp_path, outcomes):
    pairs = [(o.id, o.result) for o in outcomes]
    a = write_recording(tmp_path / "a.rrd", pairs, scenario="rec_test")
    b = write_recording(tmp_path / "b.rrd", pairs, scenario="rec_test")
    (ra,), (rb,) = rerun.chunk.RrdReader(a).recordings(), rerun.chunk.RrdReader(b).recordings()
    assert ra.recording_id != rb.recording_id
    c = write_recording(tmp_path / "c.rrd", pairs, recording_id="given")
    assert rerun.chunk.RrdReader(c).recordings()[0].recording_id == "given"


def test_every_run_is_reachable_in_the_blueprint(tmp_path):
    n_runs = 30  # beyond the 24 tabs of old
    path = write_recording(
        tmp_path / "r.rrd",
        [(f"run{i:02d}", Synthetic(i)) for i in range(n_runs)],
        max_series_runs=n_runs,
    )
    bp = _blueprint(path)
    views = _reachable_views(bp)
    by_origin = {_origin(v): v for v in views}
    for i in range(n_runs):
        rid = f"run{i:02d}"
        for sub in ("angle_deg", "voltage_V", "error_deg", "deflection_deg", "robot"):
            assert by_origin[f"/runs/{rid}/{sub}"]["tab"] == rid, (rid, sub)
    overview = bp[f"{by_origin['/runs']['id']}/ViewContents"]["ViewContents:query"]
    assert set(overview) == {
        f"/runs/run{i:02d}/angle_deg/q{k}" for i in range(n_runs) for k in (1, 2)
    }
    metrics = by_origin["/metrics/table"]
    assert metrics["ViewBlueprint:class_identifier"] == ["Dataframe"]
    assert bp[f"{metrics['id']}/DataframeQuery"]["DataframeQuery:timeline"] == ["run"]


def test_colours_and_names_follow_the_run(tmp_path):
    n_runs = 12
    path = write_recording(tmp_path / "r.rrd", [(f"r{i}", Synthetic(i)) for i in range(n_runs)])
    static = _static(path)
    colours = []
    for i in range(n_runs):
        b = f"/runs/r{i}"
        c = static[f"{b}/angle_deg/q1"]["SeriesLines:colors"]
        # the same colour for the run's link 1 in the overview and its tab (one entity), its
        # error and applied voltage, and its 3-D links
        assert static[f"{b}/error_deg/link1"]["SeriesLines:colors"] == c
        assert static[f"{b}/voltage_V/applied1"]["SeriesLines:colors"] == c
        assert static[f"{b}/robot/links"]["LineStrips3D:colors"] == c
        colours.append(c[0])
        for sub in ("angle_deg/q1", "angle_deg/q2", "angle_deg/theta1", "error_deg/link2"):
            assert static[f"{b}/{sub}"]["SeriesLines:names"][0].startswith(f"r{i} "), sub
    assert len(set(colours)) == n_runs  # told apart


def test_camera_frames_the_arm_at_any_angle(tmp_path):
    path = write_recording(tmp_path / "r.rrd", [("a", Synthetic(1)), ("b", Synthetic(2, n=3))])
    bp = _blueprint(path)
    robots = [v for v in _reachable_views(bp) if _origin(v).endswith("/robot")]
    assert {_origin(v) for v in robots} == {"/runs/a/robot", "/runs/b/robot"}
    half_fov = math.radians(55.0 / 2)  # rerun's default vertical field of view of a 3-D eye
    for v in robots:
        n = 2 if _origin(v) == "/runs/a/robot" else 3
        reach = sum(0.4 + 0.1 * k for k in range(n))  # Synthetic's link lengths
        eye = bp[f"{v['id']}/EyeControls3D"]
        pos = np.array(eye["EyeControls3D:position"][0])
        target = np.array(eye["EyeControls3D:look_target"][0])
        np.testing.assert_allclose(target, 0.0)  # the base
        assert eye["EyeControls3D:eye_up"] == [[0.0, 0.0, 1.0]]
        axis = (target - pos) / np.linalg.norm(target - pos)
        # Tip hanging, upright, horizontal both ways (and a bit out of the plane): inside
        # the view cone.
        for tip in ([0, 0, -1], [0, 0, 1], [1, 0, 0], [-1, 0, 0], [0, 0.2, 0.98]):
            d = reach * np.asarray(tip, dtype=float) - pos
            angle = math.acos(float(np.dot(d, axis) / np.linalg.norm(d)))
            assert angle < half_fov, (tip, math.degrees(angle))
        # A ground grid below the lowest reachable point (Hesse form: z = d).
        grid = bp[f"{v['id']}/LineGrid3D"]
        assert grid["LineGrid3D:visible"] == [True]
        nx, ny, nz, dist = grid["LineGrid3D:plane"][0]
        assert (nx, ny, nz) == (0.0, 0.0, 1.0) and dist < -reach
    assert bp["time_panel"]["TimePanelBlueprint:timeline"] == ["time"]


# --------------------------------------------------------------------------------------------
# Large sweeps: a bounded selection of runs keeps its series
# --------------------------------------------------------------------------------------------


def test_small_sweeps_keep_every_run():
    runs = [(f"r{i}", {"iae_rad_s": float(i)}, False) for i in range(5)]
    assert select_series_runs(runs, 5) == [(f"r{i}", "every run") for i in range(5)]
    assert select_series_runs(runs, None) == [(f"r{i}", "every run") for i in range(5)]
    assert select_series_runs(runs, 0) == []


def test_large_sweeps_keep_first_diverged_and_extreme_runs():
    # 100 runs; IAE grows with i except a spike at 40; overshoot largest at 10, 20, 30;
    # runs 55 and 77 diverged.
    metrics = {}
    for i in range(100):
        metrics[f"r{i:03d}"] = {
            "iae_rad_s": 1000.0 if i == 40 else float(i),
            "overshoot_pct": {10: 50.0, 20: 40.0, 30: 30.0}.get(i, 1.0),
        }
    runs = [(rid, m, rid in ("r055", "r077")) for rid, m in metrics.items()]
    got = select_series_runs(runs, 9)
    # Round robin over first / diverged / worst IAE / largest overshoot, one run each:
    # round 1: r000, r055, r040, r010; round 2: r001, r077, r099, r020; round 3: r002 (9th).
    want = {
        "r000": "first",
        "r055": "diverged #1",
        "r040": "worst IAE #1",
        "r010": "largest overshoot #1",
        "r001": "first",
        "r077": "diverged #2",
        "r099": "worst IAE #2",
        "r020": "largest overshoot #2",
        "r002": "first",
    }
    assert got == sorted(want.items())  # in sweep order (the ids sort as the sweep)
    assert select_series_runs(list(runs), 9) == got  # deterministic


def test_ties_go_to_the_earlier_run():
    runs = [(f"r{i}", {"iae_rad_s": 1.0}, False) for i in range(10)]
    # first: r0, r1; IAE (all tied): r0 taken -> r1 taken -> r2 ... round robin picks r0
    # (first), r1 (IAE, the earliest not taken), r2 (first), r3 (IAE).
    assert [r for r, _ in select_series_runs(runs, 4)] == ["r0", "r1", "r2", "r3"]


def test_large_sweep_recording_streams_and_bounds_series(tmp_path):
    n_runs, limit = 60, 5
    metrics = {f"r{i:02d}": {"iae_rad_s": float(i), "bounded": True} for i in range(n_runs)}
    read: list[str] = []

    class Lazy(Synthetic):
        """Records which runs had their arrays read."""

        def __init__(self, rid: str, i: int):
            super().__init__(i)
            self._rid = rid
            self._arrays = {k: self.__dict__.pop(k) for k in ("t", "q_link", "q_motor",
                            "q_ref", "voltage", "voltage_command")}  # fmt: skip

        def __getattr__(self, name):
            if name in ("_arrays", "_rid"):
                raise AttributeError(name)
            if name in self._arrays:
                read.append(self._rid)
                return self._arrays[name]
            raise AttributeError(name)

    Synthetic.live = Synthetic.peak = 0
    gen = ((f"r{i:02d}", Lazy(f"r{i:02d}", i)) for i in range(n_runs))  # iterable once
    path = write_recording(tmp_path / "r.rrd", gen, metrics=metrics, max_series_runs=limit)
    rows = _rows(path)
    series = sorted({p.split("/")[2] for p in rows if p.startswith("/runs/")})
    # first: r00, r01, r02 ; worst IAE: r59, r58 (round robin: r00, r59, r01, r58, r02)
    assert series == ["r00", "r01", "r02", "r58", "r59"]
    assert sorted(set(read)) == series  # the other runs' arrays were never read
    assert rows["/metrics/iae_rad_s"] == n_runs  # but every run's metrics are there
    # With metrics the selection comes first: no run is held, only the one being logged and
    # the one before it are alive.
    assert Synthetic.peak <= 2
    views = _reachable_views(_blueprint(path))
    assert {_origin(v).split("/")[2] for v in views if _origin(v).endswith("/robot")} == set(series)


def test_without_metrics_only_candidates_are_held(tmp_path):
    n_runs, limit = 60, 5
    Synthetic.live = Synthetic.peak = 0
    gen = ((f"r{i:02d}", Synthetic(i)) for i in range(n_runs))
    path = write_recording(tmp_path / "r.rrd", gen, max_series_runs=limit)
    # metrics computed from the arrays: IAE grows with i (q_ref = 0.1 i, q ramps to it)
    series = sorted({p.split("/")[2] for p in _rows(path) if p.startswith("/runs/")})
    assert series == ["r00", "r01", "r02", "r58", "r59"]
    # Candidates of two reasons (first, IAE; no overshoot without a step target) alive at
    # once, plus the run being offered and the one before it.
    assert Synthetic.peak <= 2 * limit + 2


def test_diverged_runs_keep_series(tmp_path):
    runs = [(f"r{i:02d}", Synthetic(i, status="diverged" if i == 33 else "completed"))
            for i in range(40)]  # fmt: skip
    path = write_recording(tmp_path / "r.rrd", runs, max_series_runs=2)
    series = {p.split("/")[2] for p in _rows(path) if p.startswith("/runs/")}
    assert series == {"r00", "r33"}  # first, then the diverged one
    _, text = _temporal(path, "/metrics/run", "TextLog:text", timeline="run")
    assert text[33] == ["r33 (diverged): series, diverged #1"]


def test_the_readme_states_the_default_bound():
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    assert f"`max_series_runs` runs ({MAX_SERIES_RUNS} by default)" in readme


# --------------------------------------------------------------------------------------------
# Runs read back from npz
# --------------------------------------------------------------------------------------------


def test_load_run_reads_an_npz_of_the_sweep(tmp_path, outcomes):
    o = outcomes[1]
    npz = save_npz(o, tmp_path)
    run = load_run(npz)
    for name in ("t", "q_link", "dq_link", "q_motor", "dq_motor", "voltage",
                 "voltage_command", "q_ref"):  # fmt: skip
        np.testing.assert_array_equal(getattr(run, name), getattr(o.result, name), err_msg=name)
    assert run.id == o.id and run.status == "completed"
    assert run.meta["params"]["link"][1]["length"] == 0.3
    with pytest.raises(FileNotFoundError):
        load_run(tmp_path / "missing.npz")
    # A recording from the npz equals one from the result.
    a = write_recording(tmp_path / "a.rrd", [(o.id, o.result)])
    b = write_recording(tmp_path / "b.rrd", [run])  # a bare NpzRun knows its id
    for entity in (f"/runs/{o.id}/angle_deg/q2", f"/runs/{o.id}/robot/links"):
        col = "Scalars:scalars" if "angle" in entity else "LineStrips3D:strips"
        assert _temporal(a, entity, col) == _temporal(b, entity, col)


def test_load_run_needs_no_memory_between_reads(tmp_path, outcomes):
    npz = save_npz(outcomes[0], tmp_path)
    run = load_run(Path(npz))
    _ = run.q_link
    assert "q_link" not in vars(run)  # read on demand, not cached


# --------------------------------------------------------------------------------------------
# Opens in its own layout; the metrics table; colours; the Monte Carlo bands
# --------------------------------------------------------------------------------------------


def _messages(path) -> list[tuple[str, object]]:
    """The file's messages in order, from rerun 0.41's framing (pinned <0.42 in pyproject):
    after the 12-byte ``RRF2`` header, (kind u64 LE, length u64 LE, protobuf payload) until
    kind 0. Kinds 1 SetStoreInfo, 2 ArrowMsg, 3 BlueprintActivationCommand. An ArrowMsg's
    field 1 is its StoreId, whose field 1 is the store kind (1 recording, 2 blueprint); an
    activation command's fields 2 and 3 are make_active and make_default."""
    import struct

    def varint(b: bytes, i: int) -> tuple[int, int]:
        x = shift = 0
        while True:
            c = b[i]
            i += 1
            x |= (c & 0x7F) << shift
            shift += 7
            if not c & 0x80:
                return x, i

    def fields(b: bytes) -> dict[int, object]:
        out: dict[int, object] = {}
        i = 0
        while i < len(b):
            key, i = varint(b, i)
            wire = key & 7
            if wire == 0:
                v, i = varint(b, i)
            elif wire == 2:
                n, i = varint(b, i)
                v, i = b[i : i + n], i + n
            elif wire in (1, 5):
                n = 8 if wire == 1 else 4
                v, i = b[i : i + n], i + n
            else:
                raise AssertionError(f"wire type {wire}")
            out.setdefault(key >> 3, v)
        return out

    data = Path(path).read_bytes()
    assert data[:4] == b"RRF2"
    i, out = 12, []
    while i + 16 <= len(data):
        kind, n = struct.unpack_from("<QQ", data, i)
        payload = data[i + 16 : i + 16 + n]
        i += 16 + n
        if kind == 0:
            break
        f = fields(payload)
        if kind == 2:
            store = {1: "recording", 2: "blueprint"}[fields(f[1])[1]]  # type: ignore[arg-type]
            out.append(("arrow", store))
        elif kind == 3:
            out.append(("activate", (bool(f.get(2, 0)), bool(f.get(3, 0)))))
        else:
            out.append(("store_info", None))
    return out


def test_the_blueprint_comes_first_active_and_default(tmp_path):
    # The viewer lays a recording out with whatever blueprint it holds when the data arrive:
    # the blueprint must precede every recording chunk, and be active as well as default so
    # that an earlier fjr_mj layout the viewer remembers does not win either.
    path = write_recording(tmp_path / "r.rrd", [(f"r{i}", Synthetic(i)) for i in range(3)])
    msgs = _messages(path)
    arrows = [m for m in msgs if m[0] in ("arrow", "activate")]
    first_rec = arrows.index(("arrow", "recording"))
    before = arrows[:first_rec]
    assert before and all(m in (("arrow", "blueprint"), ("activate", (True, True))) for m in before)
    assert ("activate", (True, True)) in before
    assert ("arrow", "blueprint") not in arrows[first_rec:]  # one blueprint, all of it first
    reader = rerun.chunk.RrdReader(path)
    assert len(reader.blueprints()) == 1 and len(reader.recordings()) == 1
    assert reader.blueprints()[0].application_id == reader.recordings()[0].application_id
    # The data survived the copy after the blueprint: every series row is there.
    assert _rows(path)["/runs/r2/angle_deg/q1"] == 200
    assert not [p for p in tmp_path.iterdir() if p.name != "r.rrd"]  # no scratch file left


def _table(path) -> dict[str, list[object]]:
    cols: dict[str, list[object]] = defaultdict(list)
    for chunk in rerun.chunk.RrdReader(path).store().stream():
        if chunk.entity_path == "/metrics/table":
            batch = chunk.to_record_batch()
            order = np.argsort(batch.column("run").to_numpy(), kind="stable")
            for name in batch.schema.names:
                if name != "rerun.controls.RowId":
                    vals = batch.column(name).to_pylist()
                    cols[name] += [vals[j] for j in order]
    return dict(cols)


def test_metrics_table_names_each_run_one_rounded_column_per_metric(tmp_path, outcomes):
    metrics = {o.id: o.metrics for o in outcomes}
    metrics["x-failed"] = None
    runs = [(o.id, o.result) for o in outcomes] + [("x-failed", None)]
    path = write_recording(tmp_path / "r.rrd", runs, metrics=metrics)
    table = _table(path)
    ids = [o.id for o in outcomes] + ["x-failed"]
    assert table["run"] == list(range(len(ids)))  # one row per run, in sweep order
    assert [v[0] for v in table["id"]] == ids
    assert [v[0] for v in table["status"]] == ["completed"] * len(outcomes) + ["failed"]
    from fjr_mj.metrics import METRIC_KEYS

    keys = [k for k in METRIC_KEYS if k != "bounded"]
    defined = [k for k in keys if any(o.metrics.get(k) is not None for o in outcomes)]
    assert {"iae_rad_s", "overshoot_pct", "peak_voltage_V"} <= set(defined)
    flags = [k for k in ("bounded", "settled") if any(k in o.metrics for o in outcomes)]
    assert "bounded" in flags
    assert set(table) == {"run", "id", "status", *defined, *flags}  # one column per metric
    for k in flags:  # yes/no as booleans; empty for the failed run
        assert [v[0] if v else None for v in table[k]] == [
            o.metrics.get(k) for o in outcomes
        ] + [None]
    for key in defined:
        got = [v[0] if v else None for v in table[key]]  # one value per row
        assert got[-1] is None  # undefined for the failed run: empty, not 0 or NaN
        for o, v in zip(outcomes, got, strict=False):
            exact = o.metrics[key]
            if exact is None:
                assert v is None
                continue
            # 4 significant digits: x = m 10^e (1 <= m < 10) is off by at most half a unit
            # of the 4th digit, 0.5 10^(e-3) <= 0.5e-3 |x| (1e-9: the float of the decimal)
            assert abs(v - exact) <= 0.5e-3 * abs(exact) * (1 + 1e-9), (key, v, exact)
            assert float(f"{v:.4g}") == v, v  # already at 4 digits: nothing more shown


def _lab(rgb) -> np.ndarray:
    """CIE L*a*b* (D65) of an sRGB colour, written out here (the module never uses Lab)."""
    c = np.asarray(rgb[:3], dtype=float) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    m = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    xyz = m @ lin / np.array([0.95047, 1.0, 1.08883])
    d = 6 / 29
    f = np.where(xyz > d**3, np.cbrt(xyz), xyz / (3 * d * d) + 4 / 29)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


# CIE76 ΔE of about 2.3 is a just-noticeable difference; lines on a plot read as different
# colours from about 10. Measured minimum over runs 0-39 with 1-3 links: 14.1 (brown run).
MIN_DELTA_E = 12.0


def test_series_colours_are_distinct_within_each_view(tmp_path):
    runs = [(f"r{i:02d}", Synthetic(i, n=1 + i % 3, samples=20)) for i in range(40)]
    path = write_recording(tmp_path / "r.rrd", runs, max_series_runs=40)
    static = _static(path)
    views = {"angle_deg": [], "voltage_V": [], "error_deg": [], "deflection_deg": []}
    for rid, _ in runs:
        for view in views:
            colours = {
                e: v["SeriesLines:colors"][0]
                for e, v in static.items()
                if e.startswith(f"/runs/{rid}/{view}/") and "SeriesLines:colors" in v
            }
            assert colours, (rid, view)
            labs = {e: _lab(struct_rgb(c)) for e, c in colours.items()}
            for (a, la), (b, lb) in itertools.combinations(labs.items(), 2):
                d = float(np.linalg.norm(la - lb))
                assert d >= MIN_DELTA_E, (a, b, d)


def struct_rgb(packed: int) -> tuple[int, int, int]:
    """rerun stores a colour as one u32, 0xRRGGBBAA."""
    return ((packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255)


class MCSample(Synthetic):
    """Monte Carlo sample i of 0..N: link 1 ramps to i/10 rad, link 2 to -i/20 rad."""

    def __init__(self, i: int, *, status: str = "completed", samples: int = 300):
        super().__init__(i, samples=samples, status=status)
        self.q_link = self.q_link * np.array([1.0, -0.5])
        self.voltage = np.outer(np.ones(samples), [2.0 * i, -float(i)])
        self.meta = {**self.meta, "mc_sample": i, "controller": {"type": "pd"},
                     "reference": {"type": "step", "target_deg": [10, 0]}}  # fmt: skip


def test_monte_carlo_gets_an_all_samples_band(tmp_path):
    # 21 completed samples i = 0..20, plus one diverged that must stay out of the band.
    runs = [(f"mc{i:02d}", MCSample(i)) for i in range(21)]
    runs.insert(5, ("mc-div", MCSample(99, status="diverged")))
    path = write_recording(tmp_path / "r.rrd", runs, max_series_runs=3)
    base = "/samples/pd"
    t = np.arange(300) * 1e-3
    ramp = np.minimum(t / t[-1], 1.0)
    # numpy's linear percentile over 21 values i = 0..20 sits at position p/100 * 20: the
    # 5 % at sample 1, the median at 10, the 95 % at 19 (exactly, no interpolation).
    for stat, i in {"min": 0, "p5": 1, "median": 10, "p95": 19, "max": 20}.items():
        times, q1 = _temporal(path, f"{base}/angle_deg/link1/{stat}", "Scalars:scalars")
        np.testing.assert_allclose(times, t, atol=1e-9)  # 300 < BAND_POINTS: every sample
        np.testing.assert_allclose([v[0] for v in q1], np.degrees(0.1 * i * ramp), rtol=1e-12,
                                   atol=1e-12, err_msg=stat)  # fmt: skip
        # link 2 ramps the other way: its 5 % is sample 19's, its maximum sample 0's
        _, q2 = _temporal(path, f"{base}/angle_deg/link2/{stat}", "Scalars:scalars")
        np.testing.assert_allclose([v[0] for v in q2], np.degrees(-0.05 * (20 - i) * ramp),
                                   rtol=1e-12, atol=1e-12, err_msg=stat)  # fmt: skip
        _, e1 = _temporal(path, f"{base}/error_deg/link1/{stat}", "Scalars:scalars")
        # e = q_ref - q = 0.1 i (1 - ramp): decreasing in nothing but i, so the same order
        np.testing.assert_allclose([v[0] for v in e1], np.degrees(0.1 * i * (1 - ramp)),
                                   rtol=1e-12, atol=1e-12, err_msg=stat)  # fmt: skip
        _, v1 = _temporal(path, f"{base}/voltage_V/link1/{stat}", "Scalars:scalars")
        np.testing.assert_allclose([v[0] for v in v1], 2.0 * i, rtol=1e-12, err_msg=stat)
    bp = _blueprint(path)
    views = {_origin(v): v for v in _reachable_views(bp)}
    for q in ("angle_deg", "error_deg", "voltage_V"):
        assert views[f"{base}/{q}"]["tab"] == "all 21 samples: pd"
    about = _static(path)["/about"]["TextDocument:text"][0]
    assert "all 21 samples: pd" in about


def test_a_sweep_without_monte_carlo_gets_no_band(tmp_path):
    path = write_recording(tmp_path / "r.rrd", [(f"r{i}", Synthetic(i)) for i in range(3)])
    assert not [e for e in _rows(path) if e.startswith("/samples")]

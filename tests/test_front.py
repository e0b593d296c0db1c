"""Effort-performance fronts (fjr_mj.front): a tiny front of 2 controllers x 3 knob values x 2
tasks equals, point for point, the single runs of its specs (bit for bit); the front.json
round trip; the marks; the interpolation against hand-computed linear and power-law cases;
the comparison's flips; the ``front`` key's validation; ``fjr-mj front`` end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from fjr_mj.cli import main
from fjr_mj.errors import ScenarioError
from fjr_mj.front import (
    EFFORT_METRICS,
    PERFORMANCE_METRICS,
    Front,
    FrontCurve,
    FrontPoint,
    analyse_front,
    front_settings,
    front_specs,
    plan_front,
)
from fjr_mj.front_compare import at_equal_effort, compare_at_equal_effort, curve_at
from fjr_mj.front_run import run_front
from fjr_mj.scenario import expand, load_scenario, parse_scenario
from fjr_mj.sweep import run_one

ROOT = Path(__file__).resolve().parents[1] / "scenarios"

TINY = {
    "name": "tiny_front",
    "model": {"links": 1, "preset": "paper_sec6"},
    "controllers": [{"type": "pd", "kp": 80.0, "kd": 15.0}, {"type": "lqr"}],
    "reference": {"type": "step", "target_deg": [30.0, 60.0]},
    "duration_s": 0.6,
    "front": {"points": 3, "factor": [0.5, 2.0], "factors": {"lqr": [0.1, 10.0]}},
}
METRICS = (*EFFORT_METRICS, *PERFORMANCE_METRICS)


def _tiny(**front):
    data = json.loads(json.dumps(TINY))
    data["front"].update(front)
    return parse_scenario(data)


@pytest.fixture(scope="module")
def tiny_front(tmp_path_factory):
    out = tmp_path_factory.mktemp("front")
    res = run_front(_tiny(), out, workers=1, recording=False, progress=False, signals=False)
    assert res.front is not None and res.sweep.state == "done"
    return res, out


def test_front_specs_are_pure_and_cover_controllers_knobs_and_tasks():
    scn = _tiny()
    specs = expand(scn)
    settings = front_settings(scn, specs)
    fs = front_specs(settings, specs)
    assert len(fs) == 2 * 3 * 2
    assert len({s.id for s in fs}) == len(fs)  # unique ids: resume works per run
    assert [s.index for s in fs] == list(range(len(fs)))
    assert fs == front_specs(settings, specs)  # deterministic
    pd = [s for s in fs if s.controller_label == "pd"]
    # the pd knob scales kp and kd by the factor (one multiplication: exact to 1 ulp)
    for s, c in zip(pd[::2], settings.factors("pd"), strict=True):
        assert s.controller_settings.kp == pytest.approx(80.0 * c, rel=1e-15)
        assert s.controller_settings.kd == pytest.approx(15.0 * c, rel=1e-15)
    assert settings.factors("pd") == (0.5, pytest.approx(1.0, rel=1e-15), 2.0)
    lqr = [s for s in fs if s.controller_label == "lqr"]
    base = specs[-1].controller_settings.r  # a number or one entry per input
    scaled = lqr[0].controller_settings.r
    if isinstance(base, tuple):
        assert scaled == pytest.approx(tuple(0.1 * float(v) for v in base), rel=1e-15)
    else:
        assert scaled == pytest.approx(0.1 * base, rel=1e-15)
    # every knob value runs the whole task set: the base specs' references, in order
    assert [s.reference for s in pd[:2]] == [s.reference for s in specs[:2]]


def test_tiny_front_points_equal_single_runs_bit_for_bit(tiny_front):
    res, _ = tiny_front
    front = res.front
    scn = _tiny()
    specs = expand(scn)
    plan = plan_front(front_settings(scn, specs), specs)
    alone = {s.id: run_one(s) for s in plan.specs}  # each spec simulated on its own
    assert len(front.curves) == 2
    for curve in front.curves:
        assert len(curve.points) == 3
        for p in curve.points:
            assert len(p.tasks) == 2
            for rid, task in zip(p.run_ids, p.tasks, strict=True):
                single = alone[rid]
                assert single.status == "completed"
                for m in METRICS:
                    # the same float (or both unavailable); a key the runs lack today is None
                    assert task[m] == single.metrics.get(m), (rid, m)
            # aggregates by hand: worst = the larger of the two tasks, mean = their half-sum
            for m in ("peak_voltage_V", "voltage_energy_V2s", "voltage_tv_V", "iae_rad_s",
                      "residual_max_deg"):  # fmt: skip
                a, b = (alone[r].metrics[m] for r in p.run_ids)
                assert p.values[f"{m}:worst"] == max(a, b)
                assert p.values[f"{m}:mean"] == (a + b) / 2


def test_front_effort_rises_along_each_knob(tiny_front):
    # physics sanity: pd's peak voltage rises with its gain scale, lqr's falls as r rises
    front = tiny_front[0].front
    pd = [p.values["peak_voltage_V:worst"] for p in front.curve("pd").points]
    lqr = [p.values["peak_voltage_V:worst"] for p in front.curve("lqr").points]
    assert pd == sorted(pd) and lqr == sorted(lqr, reverse=True)


def test_front_json_round_trip_and_summary_rows(tiny_front):
    res, out = tiny_front
    data = json.loads((out / "front.json").read_text())
    assert Front.from_json(data) == res.front
    assert data["comparison"]["effort_axis"] == "peak_voltage_V:worst"
    rows = json.loads((out / "summary.json").read_text())["runs"]
    scn = _tiny()
    specs = expand(scn)
    plan = plan_front(front_settings(scn, specs), specs)
    assert analyse_front(plan, rows) == res.front  # from summary.json: the same front
    assert (out / "front.png").stat().st_size > 1000
    lines = (out / "front.csv").read_text().splitlines()
    assert len(lines) == 1 + 6 and lines[0].startswith("label,type,knob,k,factor")


def test_marks_and_missing_keys_from_rows():
    scn = _tiny()
    specs = expand(scn)
    plan = plan_front(front_settings(scn, specs), specs)
    base = {m: 1.0 for m in METRICS if m != "residual_max_deg"}
    rows = []
    for r in plan.runs:
        metrics = dict(base)
        status = "completed"
        if r.label == "pd" and r.k == 1 and r.task == 1:
            status = "diverged"
        if r.label == "lqr" and r.k == 0 and r.task == 0:
            metrics["settling_time_s"] = None  # a step that never settles
        if r.label == "lqr" and r.k == 2:
            metrics["settled"] = False  # the windowed flag wins over the settling time
        rows.append({"id": r.spec.id, "status": status, "metrics": metrics})
    rows = [row for row in rows if not row["id"].endswith("-k02-60deg")]  # one row missing
    front = analyse_front(plan, rows)
    pd, lqr = front.curve("pd"), front.curve("lqr")
    assert pd.points[0].marks == ()
    assert pd.points[1].marks == ("diverged",) and not pd.points[1].usable
    assert pd.points[2].marks == ("failed",)  # its 60 deg run has no row: not run
    assert lqr.points[0].marks == ("unsettled",) and lqr.points[0].usable
    assert lqr.points[0].values["settling_time_s:worst"] is None
    assert lqr.points[0].values["iae_rad_s:mean"] == 1.0
    assert lqr.points[2].marks == ("failed", "unsettled")
    assert pd.points[0].values["residual_max_deg:worst"] is None  # a key the runs lack
    # no impacts in the task set: impact recovery applies to no task, so it is unavailable
    assert pd.points[0].values["impact_recovery_s:mean"] is None


def _point(k, x, y, marks=()):
    values = {"peak_voltage_V:worst": x, "iae_rad_s:mean": y}
    return FrontPoint(k, 1.0, None, (), (), tuple(marks), values, ())


def _curve(label, pts, marks=None):
    marks = marks or {}
    points = tuple(_point(k, x, y, marks.get(k, ())) for k, (x, y) in enumerate(pts))
    return FrontCurve(label, "pd", "kp, kd", "", True, points)


def _front(*curves):
    return Front("hand", ("a",), "peak_voltage_V:worst", "iae_rad_s:mean", tuple(curves))


X, Y = "peak_voltage_V:worst", "iae_rad_s:mean"


def test_interpolation_linear_case_by_hand():
    a = _curve("a", [(1.0, 10.0), (3.0, 30.0), (5.0, 50.0)])  # y = 10 x
    # linear: 10 + (30 - 10) (2 - 1) / (3 - 1) = 20; 30 + 20 (4.5 - 3) / 2 = 45
    assert curve_at(a, X, 2.0, Y, "linear") == pytest.approx(20.0, rel=1e-15)
    assert curve_at(a, X, 4.5, Y, "linear") == pytest.approx(45.0, rel=1e-15)
    assert curve_at(a, X, 3.0, Y, "linear") == 30.0  # a knob value: exactly its point
    assert curve_at(a, X, 0.5, Y) is None and curve_at(a, X, 6.0, Y) is None  # outside
    # log-log: y = 10 x is a power law (slope 1), so log-log interpolation is exact too;
    # the tolerance is a few ulps of exp(log(.)) round-off
    assert curve_at(a, X, 2.0, Y) == pytest.approx(20.0, rel=1e-13)


def test_interpolation_power_law_loglog_and_breaks():
    b = _curve("b", [(1.0, 100.0), (10.0, 10.0), (100.0, 1.0)])  # y = 100 / x
    x = math.sqrt(10.0)
    assert curve_at(b, X, x, Y) == pytest.approx(100.0 / x, rel=1e-13)  # exact in log-log
    # linear interpolation of the same points: 100 + (10 - 100) (x - 1) / 9
    assert curve_at(b, X, x, Y, "linear") == pytest.approx(100 - 90 * (x - 1) / 9, rel=1e-15)
    # a diverged knob value breaks the curve on both sides of it
    broken = _curve("c", [(1.0, 100.0), (10.0, 10.0), (100.0, 1.0)], {1: ("diverged",)})
    assert curve_at(broken, X, x, Y) is None and curve_at(broken, X, 10.0, Y) is None
    # unsettled knob values stay on the curve
    kept = _curve("d", [(1.0, 100.0), (10.0, 10.0), (100.0, 1.0)], {1: ("unsettled",)})
    assert curve_at(kept, X, x, Y) == pytest.approx(100.0 / x, rel=1e-13)


def test_interpolation_non_monotone_curve_takes_the_best_crossing():
    # effort 1 -> 4 -> 2 along the knob: at effort 3 the pieces give 10 - 2 (3 - 1) = 6 and
    # 1 + (4 - 1) (3 - 2) / (4 - 2) = 2.5; the lower one is what the knob reaches there
    c = _curve("c", [(1.0, 10.0), (4.0, 4.0), (2.0, 1.0)])
    assert curve_at(c, X, 3.0, Y, "linear") == pytest.approx(2.5, rel=1e-15)


def test_at_equal_effort_and_the_flip_by_hand():
    a = _curve("a", [(1.0, 1.0), (4.0, 4.0)])  # y = x
    b = _curve("b", [(2.0, 3.0), (8.0, 1.5)])  # y = 3 - (x - 2) / 4
    front = _front(a, b)
    at = at_equal_effort(front, X, 3.0, Y, scale="linear")
    assert at["a"] == pytest.approx(3.0, rel=1e-15)
    assert at["b"] == pytest.approx(2.75, rel=1e-15)
    assert at_equal_effort(front, X, 1.5, Y, scale="linear") == {"a": 1.5, "b": None}
    cmp = compare_at_equal_effort(front, X, Y, scale="linear")
    assert cmp.overlap == (2.0, 4.0)  # where both curves exist
    # x = 3 - (x - 2) / 4  ->  x = 2.8: a below, b above; bisection to 1e-12 relative
    assert len(cmp.flips) == 1
    assert cmp.flips[0].effort == pytest.approx(2.8, rel=1e-10)
    assert (cmp.flips[0].before, cmp.flips[0].after) == ("a", "b")
    assert cmp.samples[0][2] == "a" and cmp.samples[-1][2] == "b"
    assert "2.8 to 4: b lowest" in "\n".join(cmp.text())
    # log-log: y = x against y = 8 / x cross at sqrt(8), exactly in log-log
    c = _curve("c", [(1.0, 8.0), (2.0, 4.0), (8.0, 1.0)])
    cmp = compare_at_equal_effort(_front(a, c), X, Y)
    assert cmp.flips[0].effort == pytest.approx(math.sqrt(8.0), rel=1e-10)
    # no overlap: said so
    far = _curve("far", [(10.0, 1.0), (20.0, 0.5)])
    cmp = compare_at_equal_effort(_front(a, far), X, Y)
    assert cmp.overlap is None and cmp.flips == () and "do not overlap" in cmp.text()[0]


def test_front_key_validation():
    with pytest.raises(ScenarioError, match=r"front\.controllers\[0\].*no controller labelled"):
        scn = _tiny(controllers=["nope"])
        front_settings(scn, expand(scn))
    with pytest.raises(ScenarioError, match=r"front\.factor.*low < high"):
        scn = _tiny(factor=[2.0, 1.0])
        front_settings(scn, expand(scn))
    with pytest.raises(ScenarioError, match=r"front\.x"):
        _tiny(x="iae_rad_s:mean")  # not an effort axis
    with pytest.raises(ScenarioError, match=r"front\.points"):
        _tiny(points=1)
    scn = load_scenario("examples/step_pd")
    with pytest.raises(ScenarioError, match="front:"):
        front_settings(scn, expand(scn))


def test_every_builtin_front_plans(tmp_path):
    files = [p for p in ROOT.rglob("*.yaml") if "front:" in p.read_text()]
    assert files, "no built-in front scenario"
    for path in files:
        scn = load_scenario(path)
        specs = expand(scn)
        plan = plan_front(front_settings(scn, specs), specs)
        # one curve per variant of a controller (1 when it has none listed)
        variants = dict(plan.settings.variants)
        assert len(plan.specs) == scn.front.points * sum(
            len(variants.get(s.controller_label, ((),)))
            for s in specs if s.controller_label in dict(plan.settings.ranges)
        )


def test_cli_front_writes_front_and_resumes(tmp_path, capsys):
    out = tmp_path / "f"
    args = ["front", "examples/front_pd_lqr", "--out", str(out), "--duration", "0.3"]
    assert main([*args, "--workers", "1", "--quiet"]) == 0
    first = json.loads((out / "front.json").read_text())
    assert {"front.json", "front.csv", "front.png", "summary.json"} <= {
        p.name for p in out.iterdir()
    }
    # resume: every run is kept by its hash, the front is the same
    assert main([*args, "--resume", "--x", "voltage_energy_V2s:mean"]) == 0
    again = json.loads((out / "front.json").read_text())
    assert again["curves"] == first["curves"]
    assert again["comparison"]["effort_axis"] == "voltage_energy_V2s:mean"
    assert "lowest" in capsys.readouterr().out


def test_cli_check_describes_the_front_without_running(capsys):
    assert main(["check", "examples/front_pd_lqr"]) == 0
    text = capsys.readouterr().out
    assert "front: 5 knob values x 4 run(s) = 20 front run(s), one sweep" in text
    assert "lqr: r, the weight" in text


def test_variants_are_curves_of_their_own():
    # front.variants (gamma, degree, or any setting): the settings replaced, then the knob
    # applied on top; one curve per variant, its runs' labels and ids carrying it
    scn = _tiny(variants={"pd": [{"kd": 10.0}, {"kd": 20.0, "kp": 40.0}]})
    specs = expand(scn)
    plan = plan_front(front_settings(scn, specs), specs)
    assert [c for c, _ in plan.curves] == ["pd+kd=10", "pd+kd=20+kp=40", "lqr"]
    assert len(plan.specs) == 3 * 3 * 2
    runs = [r for r in plan.runs if r.label == "pd+kd=20+kp=40"]
    assert all(r.spec.id.split("-")[1] == "pd+kd=20+kp=40" for r in runs)
    for r in runs:
        c = plan.settings.factors("pd")[r.k]
        assert r.spec.controller_settings.kd == pytest.approx(20.0 * c, rel=1e-15)
        assert r.spec.controller_settings.kp == pytest.approx(40.0 * c, rel=1e-15)
    rows = [{"id": s.id, "status": "completed", "metrics": {}} for s in plan.specs]
    front = analyse_front(plan, rows)
    assert front.curve("pd+kd=10").variant == {"kd": 10.0}
    assert Front.from_json(json.loads(json.dumps(front.to_json()))) == front
    with pytest.raises(ScenarioError, match=r"front\.variants\.pd\[0\].*cannot make 'pd'"):
        scn = _tiny(variants={"pd": [{"nope": 1.0}]})
        front_settings(scn, expand(scn))


def test_impact_recovery_aggregates_over_impact_tasks():
    data = json.loads(json.dumps(TINY))
    data["disturbances"] = [{"type": "impact", "link": 1, "at_s": 0.3, "torque_Nm": 1.0}]
    scn = parse_scenario(data)
    specs = expand(scn)
    plan = plan_front(front_settings(scn, specs), specs)
    rows = []
    for r in plan.runs:
        rec = 0.25 if r.task == 0 else 0.5  # binary fractions: the mean is exact
        rows.append({"id": r.spec.id, "status": "completed", "metrics": {"impact_recovery_s": rec}})
    p = analyse_front(plan, rows).curve("pd").points[0]
    assert p.values["impact_recovery_s:worst"] == 0.5
    assert p.values["impact_recovery_s:mean"] == 0.375


def test_interrupted_front_writes_no_front_and_resume_completes_it(
    tiny_front, tmp_path, monkeypatch
):
    import fjr_mj.sweep as sweep

    ref = tiny_front[0]  # the same front, uninterrupted, in other batches
    real = sweep.iter_chunks

    def stops_after_one(*args, **kwargs):
        gen = real(*args, **kwargs)
        yield next(gen)
        gen.close()
        raise KeyboardInterrupt  # as SIGINT between two batches

    out = tmp_path / "cut"
    out.mkdir()
    (out / "front.json").write_text("{}")  # an earlier front: must not pass for this one
    monkeypatch.setattr(sweep, "iter_chunks", stops_after_one)
    cut = run_front(
        _tiny(), out, workers=1, batch_size=4, recording=False, progress=False, signals=False
    )
    assert cut.sweep.state == "interrupted" and cut.front is None
    assert not (out / "front.json").exists()
    monkeypatch.setattr(sweep, "iter_chunks", real)
    again = run_front(
        _tiny(),
        out,
        workers=1,
        batch_size=4,
        recording=False,
        progress=False,
        signals=False,
        resume=True,
    )
    assert again.sweep.kept == 4 and again.front == ref.front

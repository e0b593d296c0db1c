"""fjr-mj in-process: run writes its files, bad input exits 2 without a traceback, list."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fjr_mj.cli import main
from fjr_mj.sweep import ARRAY_NAMES

TINY = """\
name: tiny
model: {links: 2, preset: paper_table}
controllers:
  - {type: pd, kp: 40, kd: 10}
reference: {type: step, target_deg: [[30, 10], 20]}
duration_s: 0.3
"""


def test_run_writes_summary_npz_and_recording(tmp_path, capsys):
    scn = tmp_path / "tiny.yaml"
    scn.write_text(TINY)
    out = tmp_path / "out"
    assert main(["run", str(scn), "--out", str(out), "--workers", "1"]) == 0
    captured = capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "tiny"
    ids = [r["id"] for r in summary["runs"]]
    assert ids == ["000-pd-30_10deg", "001-pd-20deg"]
    run = summary["runs"][0]
    assert run["status"] == "completed" and run["reason"] is None
    assert run["controller"] == {"type": "pd", "kp": 40.0, "kd": 10.0, "gravity_compensation": True}
    assert run["reference"] == {"type": "step", "target_deg": [30.0, 10.0]}
    assert run["metrics"]["bounded"] is True and "per_link" in run["metrics"]
    for rid in ids:
        with np.load(out / f"{rid}.npz") as z:
            assert set(z.files) == set(ARRAY_NAMES) | {"meta"}
            n = z["t"].shape[0]
            assert z["t"].shape == (300,) and n == 300
            for name in ARRAY_NAMES[1:]:
                assert z[name].shape == (n, 2), name
            meta = json.loads(str(z["meta"]))
        assert set(meta["params"]) == {"link", "joint", "motor", "friction", "gravity"}
        for key in (
            "nominal_params",
            "timestep",
            "control_dt",
            "integrator",
            "disturbances",
            "controller",
            "reference",
            "seed",
        ):
            assert key in meta
    assert (out / "recording.rrd").stat().st_size > 0
    # The table: a header, a rule, one row per run.
    lines = captured.out.strip().splitlines()
    assert lines[0].split()[:2] == ["id", "status"]
    assert lines[2].startswith("000-pd-30_10deg  completed")


def test_duration_override(tmp_path):
    scn = tmp_path / "tiny.yaml"
    scn.write_text(TINY)
    out = tmp_path / "o"
    assert (
        main(
            [
                "run",
                str(scn),
                "--out",
                str(out),
                "--workers",
                "1",
                "--duration",
                "0.1",
                "--no-recording",
                "--quiet",
            ]
        )
        == 0
    )
    with np.load(out / "001-pd-20deg.npz") as z:
        assert z["t"].shape == (100,)
    assert not (out / "recording.rrd").exists()


@pytest.mark.parametrize(
    "text, expected",
    [
        (
            TINY.replace("kp: 40", "kp: forty"),
            "4:16: controllers[0].kp: expected a valid number, got 'forty'",
        ),
        (TINY + "colour: red\n", "7:1: colour: unknown key"),
        (
            TINY.replace("target_deg: [[30, 10], 20]", "target_deg: [[30]]"),
            "5:38: reference.target_deg[0]: expected a list of 2 numbers",
        ),
    ],
)
def test_bad_file_exits_2_without_traceback(tmp_path, capsys, text, expected):
    scn = tmp_path / "bad.yaml"
    scn.write_text(text)
    assert main(["run", str(scn), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {scn}:{expected}")
    assert "Traceback" not in err
    assert not (tmp_path / "o").exists()


ONE_LINK = TINY.replace("links: 2", "links: 1").replace("[[30, 10], 20]", "30")
# (id, file bytes, what the message says after "error: <file>:")
BAD_INPUT = [
    ("not UTF-8", TINY.encode() + b"description: caf\xe9\n", "7:17: not UTF-8 text (byte 0xe9)"),
    ("binary", b"\x7fELF\x02\x01\x00\x00", "1:7: a binary file (NUL byte), not YAML text"),
    (
        "alias bomb",
        (
            "a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n"
            + "".join(
                f"{y}: &{y} [{', '.join(['*' + x] * 10)}]\n"
                for x, y in zip("abcde", "bcdef", strict=True)
            )
            + TINY
        ).encode(),
        "5:36: e[7]: more than 100000 values",
    ),
    (
        "NaN gain",
        TINY.replace("kd: 10", "kd: .nan").encode(),
        "4:24: controllers[0].kd: expected a finite",
    ),
    (
        "too many steps",
        TINY.replace("duration_s: 0.3", "duration_s: 6e3\ncontrol_dt_s: 0.01").encode(),
        "6:1: duration_s: expected at most 10000000 physics steps per run, got duration_s / "
        "timestep_s = 6000 s / 0.0005 s = 1.2e+07 steps",
    ),
    (
        "infeasible gamma",
        ONE_LINK.replace("{type: pd, kp: 40, kd: 10}", "{type: fl_hinf, gamma: 0.05}").encode(),
        "4:21: controllers[0].gamma: no feasible design at the set-point 30 deg",
    ),
    (
        "too many samples",
        (TINY + "monte_carlo: {samples: 100000000}\n").encode(),
        "7:15: monte_carlo.samples: expected at most 20000 runs per scenario",
    ),
    (
        "ambiguous targets",
        TINY.replace("[[30, 10], 20]", "[30, 10]").encode(),
        "5:25: reference.target_deg: a list of numbers is ambiguous on a 2-link model; write "
        "[[30, 10]] for one run",
    ),
]


@pytest.mark.parametrize("command", ["run", "check"])
@pytest.mark.parametrize(
    "raw, expected", [(r, e) for _, r, e in BAD_INPUT], ids=[i for i, *_ in BAD_INPUT]
)
def test_bad_input_exits_2_before_running_and_writes_nothing(
    tmp_path, capsys, monkeypatch, command, raw, expected
):
    import fjr_mj.sweep

    def no_run(*a, **k):
        raise AssertionError("a run started")

    monkeypatch.setattr(fjr_mj.sweep, "run_all", no_run)
    scn = tmp_path / "bad.yaml"
    scn.write_bytes(raw)
    out = tmp_path / "o"
    out.mkdir()
    args = ["run", str(scn), "--out", str(out)] if command == "run" else ["check", str(scn)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {scn}:{expected}"), err
    assert "Traceback" not in err
    assert list(out.iterdir()) == []


def test_odd_paths_exit_2_and_write_nothing(tmp_path, capsys):
    scn = tmp_path / "tiny.yaml"
    scn.write_text(TINY)
    for args, expected in [
        (["check", ""], "error: scenario: expected a path, got an empty one ('')"),
        (["run", str(tmp_path), "--out", str(tmp_path / "o")], f"error: {tmp_path}: is a folder"),
        (["run", str(scn), "--out", ""], "error: --out: expected a path, got an empty one ('')"),
        (["run", str(scn), "--out", str(scn)], f"error: --out {scn}: exists and is not a folder"),
        (
            ["run", str(scn), "--out", str(scn / "o")],
            f"error: --out {scn / 'o'}: {scn} is a file, so the folder cannot be created there",
        ),
    ]:
        assert main(args) == 2, args
        err = capsys.readouterr().err
        assert err.startswith(expected), err
        assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.yaml"]
    assert scn.read_text() == TINY


def test_missing_file_and_bad_usage_exit_2(tmp_path, capsys):
    assert main(["run", str(tmp_path / "none.yaml"), "--out", str(tmp_path)]) == 2
    assert "no such scenario file" in capsys.readouterr().err
    assert main(["run"]) == 2
    assert "the following arguments are required" in capsys.readouterr().err
    assert main(["frobnicate"]) == 2


def test_crashed_run_exits_1(tmp_path, capsys, monkeypatch):
    from fjr_mj.simulator import BatchSimulator

    def boom(*a, **k):
        raise RuntimeError("internal")

    monkeypatch.setattr(BatchSimulator, "run", boom)
    scn = tmp_path / "tiny.yaml"
    scn.write_text(TINY)
    assert main(["run", str(scn), "--out", str(tmp_path / "o"), "--workers", "1"]) == 1
    err = capsys.readouterr().err
    assert "000-pd-30_10deg: FAILED (internal error): RuntimeError: internal" in err
    # One traceback per distinct failure, in errors.log, none on the terminal.
    assert "Traceback" not in err and "tracebacks: " in err
    log = (tmp_path / "o" / "errors.log").read_text()
    assert log.startswith("=== RuntimeError: internal\nruns (2): ")
    assert log.count("=== ") == 1 and "Traceback (most recent call last)" in log
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert [r["status"] for r in summary["runs"]] == ["failed", "failed"]


def test_list_mentions_models_presets_controllers_scenarios(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for text in (
        "models:",
        "single_link.xml",
        "n-link chain 1..7",
        "presets:",
        "paper_table",
        "paper_sec6",
        "controllers:",
        "pd:",
        "kp=20.0",
        "scenarios:",
        "examples/step_pd",
    ):
        assert text in out, text


def test_check_lists_runs(capsys):
    assert main(["check", "examples/sweep_pd"]) == 0
    out = capsys.readouterr().out
    assert "3 run(s)" in out and "002-pd-90deg-link.mass=x1.5" in out


def test_bench_hji_missing_is_reported(capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "fjr_mj.bench_hji", None)  # makes the import fail
    assert main(["bench", "hji"]) == 1
    assert "fjr_mj.bench_hji is not available" in capsys.readouterr().err


def test_builtin_name_runs(tmp_path):
    assert (
        main(
            [
                "run",
                "examples/step_pd",
                "--out",
                str(tmp_path),
                "--duration",
                "0.05",
                "--workers",
                "1",
                "--quiet",
                "--no-recording",
            ]
        )
        == 0
    )
    assert Path(tmp_path / "summary.json").exists()


def test_diverged_run_is_a_result_exit_0(tmp_path, capsys):
    scn = tmp_path / "div.yaml"
    # A 50 ms control period with a huge gain: the sampled loop is unstable.
    scn.write_text(
        "model: {links: 1, preset: paper_sec6}\n"
        "controllers: [{type: pd, kp: 20000, kd: 0}]\n"
        "reference: {type: step, target_deg: 90}\n"
        "control_dt_s: 0.05\nduration_s: 2\n"
    )
    assert main(["run", str(scn), "--out", str(tmp_path / "o"), "--workers", "1"]) == 0
    assert "000-pd-90deg: diverged: speeds beyond the bound" in capsys.readouterr().err
    run = json.loads((tmp_path / "o" / "summary.json").read_text())["runs"][0]
    assert run["status"] == "diverged" and run["metrics"]["bounded"] is False
    assert run["reason"].startswith("speeds beyond the bound")


def test_bench_measure_smoke():
    # fjr_mj.bench at toy sizes: the figures are consistent with each other (the timings
    # themselves are the benchmark's business, not a test's).
    from fjr_mj.bench import measure, measure_sweep

    r = measure(duration_s=0.05, repeat=1)
    assert r["physics_steps"] == 100  # 0.05 s at 0.5 ms
    assert r["friction_instances"] == 1
    for key in ("closed_loop_s", "bare_step_s"):
        assert r[key] > 0, key
    assert r["ratio_vs_bare"] == r["closed_loop_s"] / r["bare_step_s"]
    s = measure_sweep(samples=3, duration_s=0.05)
    assert s["physics_steps"] == 3 * 100
    assert s["ratio_vs_bare_serial"]["bare_serial"] == 1.0
    for k in ("pd", "fl_hinf"):
        assert s["runs_per_s"][k] == 3 / s["seconds"][k]
        # the drift-corrected ratio is the Monte Carlo's per-step time over the bare serial
        # per-step time measured beside it
        us = s["seconds"][k] / s["physics_steps"] * 1e6
        assert abs(s["ratio_vs_adjacent_bare"][k] - us / s["bare_serial_adjacent_us"][k]) < 1e-9


def test_view_opens_the_viewer_on_a_model_or_a_scenario_run(monkeypatch, capsys):
    # No display here: the viewer's launch is replaced by a recorder of what it was given.
    import mujoco
    import mujoco.viewer

    seen = []
    monkeypatch.setattr("fjr_mj.cli.display_problem", lambda: None)  # as if on a desktop
    monkeypatch.setattr(mujoco.viewer, "launch", lambda m, d: seen.append((m, d)))
    assert main(["view", "models/single_link.xml"]) == 0
    assert main(["view", "examples/sweep_pd", "--run", "002-pd-90deg-link.mass=x1.5"]) == 0
    (m1, _), (m2, d2) = seen
    for m in (m1, m2):  # friction on: the plugin instance with its configuration
        assert m.nplugin == 1
        d = mujoco.MjData(m)
        d.qvel[:] = [0.4, 0.0]
        mujoco.mj_forward(m, d)
        assert d.qfrc_passive[0] < -0.05  # -f2(0.4) with fc = 0.1, mu_k 0.6, tanh(20) ≈ 1
    assert m2.body("link1").mass[0] == 0.7 * 1.5  # the run's own plant (paper_sec6 × 1.5)
    assert main(["view", "examples/sweep_pd", "--run", "nope"]) == 2
    assert "no such run" in capsys.readouterr().err

    def no_display(m, d):
        raise RuntimeError("could not initialize GLFW")

    monkeypatch.setattr(mujoco.viewer, "launch", no_display)
    assert main(["view", "models/single_link.xml"]) == 1
    assert "needs a display" in capsys.readouterr().err

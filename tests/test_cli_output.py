"""What ``fjr-mj`` prints for scripts and for people: ``--json``, the aggregate table of a
large sweep, ``--overwrite`` removing every output the tools wrote, the public API's names."""

from __future__ import annotations

import json

from fjr_mj.cli import main

TINY = """\
name: tiny
model: {links: 1, preset: paper_table}
controllers:
  - {type: pd, kp: 40, kd: 10}
reference: {type: step, target_deg: [30, 20]}
duration_s: 0.2
"""


def _run(tmp_path, text=TINY, *extra: str, out_name: str = "out") -> tuple[int, object]:
    scn = tmp_path / "s.yaml"
    scn.write_text(text)
    out = tmp_path / out_name
    rc = main(["run", str(scn), "--out", str(out), "--workers", "1", "--no-recording", *extra])
    return rc, out


def test_run_json_prints_the_summary_and_nothing_else_on_stdout(tmp_path, capsys):
    rc, out = _run(tmp_path, TINY, "--json")
    assert rc == 0
    captured = capsys.readouterr()
    # stdout is exactly summary.json's document (parsed: the same object, not just similar)
    assert json.loads(captured.out) == json.loads((out / "summary.json").read_text())
    assert [r["id"] for r in json.loads(captured.out)["runs"]] == ["000-pd-30deg", "001-pd-20deg"]
    # the table and the end message went to stderr instead
    assert "settle_s" in captured.err and "wrote" in captured.err


def test_run_json_with_bad_input_prints_nothing_on_stdout(tmp_path, capsys):
    rc, _ = _run(tmp_path, TINY.replace("kp: 40", "kp: nope"), "--json")
    assert rc == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "kp" in captured.err


class _Rec:
    """A stand-in for a RunRecord: what the tables read."""

    def __init__(self, i: int, status: str, metrics: dict | None) -> None:
        self.id, self.status, self.metrics, self.reason = f"{i:03d}", status, metrics, None


def test_aggregate_counts_and_percentiles_by_hand():
    from fjr_mj.table import format_aggregate

    # 25 completed runs with iae = 1, 2, ..., 25 (shuffled), settled for the odd ones, plus a
    # diverged run whose huge voltage must not enter the statistics, and a failed one.
    order = [(7 * k) % 25 + 1 for k in range(25)]  # a permutation of 1..25
    recs = [
        _Rec(i, "completed", {"iae_rad_s": float(v), "settled": v % 2 == 1, "peak_voltage_V": 2.0})
        for i, v in enumerate(order)
    ]
    recs += [_Rec(25, "diverged", {"peak_voltage_V": 2.1e12}), _Rec(26, "failed", None)]
    text = format_aggregate(recs)
    assert text.splitlines()[0].startswith(
        "27 runs: 25 completed, 1 diverged, 1 failed, 0 not run; 13 settled"
    )
    row = {line.split()[0]: line.split()[1:] for line in text.splitlines()[3:]}
    # order statistics x_(1..25) = 1..25; linear interpolation at p: x at rank 1 + p (n - 1):
    # median rank 13 -> 13; 5 %: 1 + 0.05 * 24 = 2.2; 95 %: 1 + 0.95 * 24 = 23.8; worst 25
    assert row["iae"] == ["25", "13.000", "2.200", "23.800", "25.000"]
    assert row["peak_V"] == ["25", "2.00", "2.00", "2.00", "2.00"]  # the diverged run left out
    assert row["rise_s"] == ["0", "-", "-", "-", "-"]  # no run defines it
    assert "settled" not in row  # counted in the title instead


MANY = TINY.replace(
    "target_deg: [30, 20]", "target_deg: [" + ", ".join(str(5 + k) for k in range(21)) + "]"
)


def test_more_than_20_runs_print_the_aggregate_and_table_full_every_row(tmp_path, capsys):
    rc, _ = _run(tmp_path, MANY)
    assert rc == 0
    out = capsys.readouterr().out
    assert out.startswith("21 runs: 21 completed, 0 diverged, 0 failed, 0 not run;")
    assert "median" in out and "020-pd-25deg" not in out
    rc, _ = _run(tmp_path, MANY, "--table", "full", "--resume")
    assert rc == 0
    out = capsys.readouterr().out
    assert "median" not in out
    assert all(f"{k:03d}-pd-{5 + k}deg" in out for k in range(21))  # one row per run
    # and a small sweep can ask for the aggregate
    rc, _ = _run(tmp_path, TINY, "--table", "aggregate", out_name="small")
    assert rc == 0 and capsys.readouterr().out.startswith("2 runs: 2 completed")


OTHER = TINY.replace("name: tiny", "name: other")


def test_overwrite_removes_the_report_figures_and_keeps_user_files(tmp_path, capsys):
    rc, out = _run(tmp_path, TINY)
    assert rc == 0
    assert main(["report", str(out)]) == 0
    figures = sorted((out / "figures").glob("*.png"))
    assert figures  # fjr-mj report wrote into DIR/figures
    manifest = json.loads((out / ".fjr_mj" / "manifest.json").read_text())
    assert {f"figures/{p.name}" for p in figures} <= set(manifest["files"])
    (out / "notes.txt").write_text("mine")
    (out / "figures" / "mine.png").write_bytes(b"not fjr-mj's")
    rc, _ = _run(tmp_path, OTHER, "--overwrite")
    assert rc == 0
    assert not any((out / "figures" / p.name).exists() for p in figures)
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "figures" / "mine.png").read_bytes() == b"not fjr-mj's"
    # without a user file there, the emptied figures/ folder goes too
    assert main(["report", str(out)]) == 0
    (out / "figures" / "mine.png").unlink()
    rc, _ = _run(tmp_path, TINY, "--overwrite")
    assert rc == 0 and not (out / "figures").exists()


def test_report_elsewhere_is_not_recorded(tmp_path, capsys):
    rc, out = _run(tmp_path, TINY)
    assert rc == 0
    assert main(["report", str(out), "--out", str(tmp_path / "figs")]) == 0
    assert list((tmp_path / "figs").glob("*.png"))
    manifest = json.loads((out / ".fjr_mj" / "manifest.json").read_text())
    assert not any(f.startswith("figures/") or f.endswith(".png") for f in manifest["files"])


def test_a_manifest_entry_leaving_the_folder_is_never_removed(tmp_path, capsys):
    # a hand-edited manifest listing ../outside.txt or a path through a linked folder
    rc, out = _run(tmp_path, TINY)
    assert rc == 0
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("x")
    (tmp_path / "up.txt").write_text("x")
    (out / "link").symlink_to(outside, target_is_directory=True)
    mpath = out / ".fjr_mj" / "manifest.json"
    manifest = json.loads(mpath.read_text())
    manifest["files"] += ["../up.txt", "link/keep.txt"]
    mpath.write_text(json.dumps(manifest))
    rc, _ = _run(tmp_path, OTHER, "--overwrite")
    assert rc == 0
    assert (tmp_path / "up.txt").exists() and (outside / "keep.txt").exists()


FRONT = json.dumps(
    {
        "name": "tiny_front",
        "model": {"links": 1, "preset": "paper_sec6"},
        "controllers": [{"type": "pd", "kp": 80.0, "kd": 15.0}],
        "reference": {"type": "step", "target_deg": [30.0]},
        "duration_s": 0.2,
        "front": {"points": 3, "factor": [0.5, 2.0]},
    }
)


def test_overwrite_removes_the_front_files(tmp_path, capsys):
    scn = tmp_path / "front.yaml"
    scn.write_text(FRONT)
    out = tmp_path / "out"
    assert main(["front", str(scn), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    from fjr_mj.front_run import FRONT_FILES

    assert all((out / n).is_file() for n in FRONT_FILES)
    manifest = json.loads((out / ".fjr_mj" / "manifest.json").read_text())
    assert set(FRONT_FILES) <= set(manifest["files"])
    rc, _ = _run(tmp_path, OTHER, "--overwrite")
    assert rc == 0
    assert not any((out / n).exists() for n in FRONT_FILES)


def test_dir_of_the_package_is_its_public_api():
    import fjr_mj

    names = dir(fjr_mj)
    assert names == sorted([*fjr_mj.__all__, "__version__"])
    for helper in ("os", "importlib", "Any", "typing", "annotations"):
        assert helper not in names and not hasattr(fjr_mj, helper), helper
    for name in fjr_mj.__all__:  # each listed name resolves
        assert getattr(fjr_mj, name) is not None, name


def test_front_json_prints_front_json_and_nothing_else_on_stdout(tmp_path, capsys):
    scn = tmp_path / "front.yaml"
    scn.write_text(FRONT)
    out = tmp_path / "out"
    assert main(["front", str(scn), "--out", str(out), "--workers", "1", "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out) == json.loads((out / "front.json").read_text())
    assert "wrote" in captured.err

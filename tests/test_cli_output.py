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

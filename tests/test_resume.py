"""--resume keeps only what its files prove: every npz verified (it opens, its checksums
match, it holds every array, its meta names this run and its run_hash), a torn or edited
journal rebuilt from the verified npz files, a garbage summary rewritten; anything else is
simulated again with a one-line notice. --out names the file system cannot hold: exit 2.

Every expectation is a fresh, uninterrupted run of the same scenario in another folder: the
sweep is deterministic, so a resumed folder must hold the same bytes (summary.json) and the
same arrays as that one.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

import fjr_mj.sweep as sweep
from fjr_mj.cli import main
from fjr_mj.outdir import OutputError, check_path_limits
from fjr_mj.resume import npz_problem
from fjr_mj.runhash import run_hash
from fjr_mj.scenario import expand, parse_scenario

SCENARIO = {
    "name": "resumed",
    "model": {"links": 1, "preset": "paper_sec6"},
    "controllers": [{"type": "pd", "kp": 40, "kd": 10}],
    "reference": {"type": "step", "target_deg": [45]},
    "duration_s": 0.2,
    "sweep": {"scale": {"link.mass": [0.8, 1.0, 1.2]}},
}


class _Simulated:
    """Records the ids each sweep simulates (the runs step in this process)."""

    def __init__(self, monkeypatch):
        self.ids: list[str] = []
        real = sweep.run_batch

        def counting(specs, **kw):
            self.ids += [s.id for s in specs]
            return real(specs, **kw)

        monkeypatch.setattr(sweep, "run_batch", counting)

    def take(self) -> list[str]:
        ids, self.ids = sorted(self.ids), []
        return ids


def _write(tmp_path: Path, data: dict | None = None, name: str = "s.yaml") -> Path:
    p = tmp_path / name
    p.write_text(json.dumps(data or SCENARIO))
    return p


def _run(scn: Path, out: Path, *extra: str) -> int:
    return main(["run", str(scn), "--out", str(out), "--quiet", "--workers", "1", *extra])


def _ids(scn: Path) -> list[str]:
    return [s.id for s in expand(parse_scenario(json.loads(scn.read_text()), source="<t>"))]


def _assert_same(out: Path, fresh: Path) -> None:
    """The resumed folder holds what an uninterrupted run wrote: summary bytes, npz arrays."""
    assert (out / "summary.json").read_bytes() == (fresh / "summary.json").read_bytes()
    names = sorted(p.name for p in fresh.glob("*.npz"))
    assert sorted(p.name for p in out.glob("*.npz")) == names and names
    for n in names:
        with np.load(out / n) as a, np.load(fresh / n) as b:
            assert a.files == b.files
            for k in a.files:
                np.testing.assert_array_equal(a[k], b[k], err_msg=f"{n}:{k}")


@pytest.fixture
def folders(tmp_path, monkeypatch):
    """(scenario, a finished folder to damage, a fresh run's folder, the simulation counter)."""
    scn = _write(tmp_path)
    out, fresh = tmp_path / "out", tmp_path / "fresh"
    assert _run(scn, fresh, "--no-recording") == 0
    assert _run(scn, out, "--no-recording") == 0
    return scn, out, fresh, _Simulated(monkeypatch)


def _notices(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if ln.startswith("--resume: ")]


def test_truncated_npz_is_simulated_again_not_a_traceback(tmp_path, monkeypatch, capsys):
    scn = _write(tmp_path)
    out, fresh = tmp_path / "out", tmp_path / "fresh"
    assert _run(scn, out) == 0 and _run(scn, fresh) == 0  # with recordings: they read the npz
    first = _ids(scn)[0]
    npz = out / f"{first}.npz"
    npz.write_bytes(npz.read_bytes()[: npz.stat().st_size // 2])  # a copy cut short
    sim = _Simulated(monkeypatch)
    capsys.readouterr()
    assert _run(scn, out, "--resume") == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert _notices(err) == [
        f"--resume: {first}.npz: unreadable (truncated or not an npz: File is not a zip file); "
        "simulating it again"
    ]
    assert sim.take() == [first]
    _assert_same(out, fresh)
    assert (out / "recording.rrd").stat().st_size > 0


def test_npz_of_another_run_is_not_kept(folders, tmp_path, capsys):
    scn, out, fresh, sim = folders
    a, b, _ = _ids(scn)
    (out / f"{a}.npz").write_bytes((out / f"{b}.npz").read_bytes())  # b's valid file as a's
    # the same id from an edited scenario: a valid npz whose run_hash is not this run's
    edited = _write(tmp_path, dict(SCENARIO, controllers=[{"type": "pd", "kp": 41, "kd": 10}]),
                    "edited.yaml")  # fmt: skip
    other = tmp_path / "other"
    assert _run(edited, other, "--no-recording") == 0
    (out / f"{b}.npz").write_bytes((other / f"{b}.npz").read_bytes())
    sim.take()
    capsys.readouterr()
    assert _run(scn, out, "--resume", "--no-recording") == 0
    notes = _notices(capsys.readouterr().err)
    assert len(notes) == 2
    assert notes[0].startswith(f"--resume: {a}.npz: holds the results of run '{b}', not this")
    assert notes[1].startswith(f"--resume: {b}.npz: holds another run's results (its run_hash")
    assert sim.take() == sorted([a, b])
    _assert_same(out, fresh)


def test_deleted_npz_is_simulated_again(folders, capsys):
    scn, out, fresh, sim = folders
    gone = _ids(scn)[1]
    (out / f"{gone}.npz").unlink()
    capsys.readouterr()
    assert _run(scn, out, "--resume", "--no-recording") == 0
    assert _notices(capsys.readouterr().err) == [
        f"--resume: {gone}.npz: missing; simulating it again"
    ]
    assert sim.take() == [gone]
    _assert_same(out, fresh)


def test_npz_lacking_an_array_or_with_a_bad_checksum(folders, capsys):
    scn, out, fresh, sim = folders
    a, b, _ = _ids(scn)
    src = (out / f"{a}.npz").read_bytes()
    with zipfile.ZipFile(out / f"{b}.npz") as z:
        members = {n: z.read(n) for n in z.namelist()}
    with zipfile.ZipFile(out / f"{a}.npz", "w") as z:  # a's file without q_ref
        for n, data in members.items():
            if n != "q_ref.npy":
                z.writestr(n, data)
    flipped = bytearray((out / f"{b}.npz").read_bytes())
    flipped[len(flipped) // 2] ^= 0xFF  # one byte inside an array's data: the CRC catches it
    (out / f"{b}.npz").write_bytes(bytes(flipped))
    assert len(src) > 0
    capsys.readouterr()
    assert _run(scn, out, "--resume", "--no-recording") == 0
    notes = _notices(capsys.readouterr().err)
    assert notes[0] == f"--resume: {a}.npz: lacks the array(s) q_ref; simulating it again"
    assert notes[1].startswith(f"--resume: {b}.npz: corrupt (") and len(notes) == 2
    assert sim.take() == sorted([a, b])
    _assert_same(out, fresh)


def test_torn_journal_line_is_rebuilt_from_the_verified_npz(folders, capsys):
    scn, out, fresh, sim = folders
    journal = out / ".fjr_mj" / "journal.jsonl"
    lines = journal.read_text().splitlines(keepends=True)
    last = json.loads(lines[-1])["id"]
    journal.write_text("".join(lines[:-1]) + lines[-1][:40])  # the last line cut by a crash
    capsys.readouterr()
    assert _run(scn, out, "--resume", "--no-recording") == 0
    notes = _notices(capsys.readouterr().err)
    assert notes[0].endswith("1 line(s) unreadable (line 3; cut short by a crash, or edited): "
                             "skipped")  # fmt: skip
    assert notes[1] == f"--resume: {last}: its journal entry is missing; rebuilt from its " \
        "verified npz"  # fmt: skip
    assert sim.take() == []  # its npz proved it: nothing simulated
    # the rebuilt metrics (from the stored float64 arrays) are those the sweep wrote
    _assert_same(out, fresh)
    rebuilt = [json.loads(ln) for ln in journal.read_text().splitlines()]
    assert [e["id"] for e in rebuilt] == _ids(scn)


def test_hand_edited_journal_entries(folders, capsys):
    scn, out, fresh, sim = folders
    journal = out / ".fjr_mj" / "journal.jsonl"
    entries = [json.loads(ln) for ln in journal.read_text().splitlines()]
    a, b, c = (e["id"] for e in entries)
    entries[0]["metrics"]["iae_rad_s"] = float("nan")  # JSON NaN: not writable back
    entries[1]["status"] = "diverged"  # the npz says completed
    entries[2]["metrics"] = ["not", "metrics"]
    text = "".join(json.dumps(e) + "\n" for e in entries) + "[1, 2]\n"
    journal.write_text(text)
    capsys.readouterr()
    assert _run(scn, out, "--resume", "--no-recording") == 0
    notes = _notices(capsys.readouterr().err)
    assert len(notes) == 4 and "1 line(s) unreadable (line 4" in notes[0]
    assert notes[1] == (
        f"--resume: {a}: its journal entry is malformed (its metric 'iae_rad_s' is nan); "
        "rebuilt from its verified npz"
    )
    assert notes[2] == (
        f"--resume: {b}.npz: its meta says 'completed' where the journal says 'diverged'; "
        "simulating it again"
    )
    assert notes[3].startswith(f"--resume: {c}: its journal entry is malformed (its metrics")
    assert sim.take() == [b]
    _assert_same(out, fresh)


def test_garbage_summary_is_rewritten_and_a_garbage_manifest_refused(folders, capsys):
    scn, out, fresh, sim = folders
    (out / "summary.json").write_text('{"scenario": "resumed", "runs": [tor')
    assert _run(scn, out, "--resume", "--no-recording") == 0
    assert sim.take() == []  # summary.json is never read back: rebuilt from the journal
    _assert_same(out, fresh)
    manifest = out / ".fjr_mj" / "manifest.json"
    good = manifest.read_text()
    for bad in ("{not json", '{"scenario": "resumed", "files": 5}', "\xff\xfe"):
        manifest.write_text(bad, encoding="latin-1")
        capsys.readouterr()
        assert _run(scn, out, "--resume", "--no-recording") == 2
        err = capsys.readouterr().err
        assert "its manifest" in err and "unreadable" in err and "Traceback" not in err, err
    manifest.write_text(good)
    assert _run(scn, out, "--resume", "--no-recording") == 0 and sim.take() == []


def test_a_second_resume_after_a_first_keeps_everything(folders, capsys):
    scn, out, fresh, sim = folders
    ids = _ids(scn)
    (out / f"{ids[0]}.npz").write_bytes(b"PK\x03\x04 cut")
    (out / f"{ids[2]}.npz").unlink()
    assert _run(scn, out, "--resume", "--no-recording") == 0
    assert sim.take() == sorted([ids[0], ids[2]])
    capsys.readouterr()
    assert _run(scn, out, "--resume", "--no-recording") == 0
    assert _notices(capsys.readouterr().err) == []  # everything it wrote verifies
    assert sim.take() == []
    _assert_same(out, fresh)


def test_npz_problem_accepts_what_the_sweep_writes(folders):
    scn, out, _, _ = folders
    specs = expand(parse_scenario(json.loads(scn.read_text()), source="<t>"))
    for s in specs:
        meta, why = npz_problem(out / f"{s.id}.npz", s.id, run_hash(s), "completed")
        assert why is None and meta is not None and meta["run_hash"] == run_hash(s)
    s = specs[0]
    assert npz_problem(out / f"{s.id}.npz", s.id, run_hash(s), "diverged")[0] is None
    assert npz_problem(out / "nope.npz", "nope", "0", None) == (None, "missing")


# -- --out the file system cannot hold ----------------------------------------------------------


def test_out_names_too_long_are_refused_before_anything_runs(tmp_path, capsys, monkeypatch):
    scn = _write(tmp_path)
    sim = _Simulated(monkeypatch)
    long_name = tmp_path / ("a" * 300)
    deep = tmp_path.joinpath(*(["d" * 200] * 21))  # each name fits, the path (> 4096) not
    for out in (long_name, long_name / "sub", tmp_path / "x" / ("b" * 256), deep):
        capsys.readouterr()
        assert main(["run", str(scn), "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: --out: the ") and "Traceback" not in err, err
        assert "bytes per name" in err or "path is" in err
        with pytest.raises(OutputError):
            sweep.run_sweep("resumed", [], out, progress=False)  # the Python face too
    assert sim.take() == [] and sorted(p.name for p in tmp_path.iterdir()) == ["s.yaml"]
    check_path_limits(tmp_path / ("a" * 255))  # the longest name that fits: accepted
    with pytest.raises(OutputError, match="not a valid file name"):
        check_path_limits("out-\udc80\ud800")  # a lone surrogate no file system encodes


def test_a_file_name_of_255_bytes_is_written_through_its_temporary_name(tmp_path):
    from fjr_mj.outdir import atomic_write_text

    target = tmp_path / ("r" * 251 + ".npz")  # NAME_MAX exactly: the temporary name is cut
    atomic_write_text(target, "whole")
    assert target.read_text() == "whole" and [p.name for p in tmp_path.iterdir()] == [target.name]


def test_report_and_reproduce_refuse_an_out_too_long(tmp_path, capsys):
    long_name = str(tmp_path / ("f" * 300))
    for argv in (["report", str(tmp_path), "--out", long_name],
                 ["reproduce", "--quick", "--out", long_name]):  # fmt: skip
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "bytes per name" in err and "Traceback" not in err, err
    assert list(tmp_path.iterdir()) == []  # nothing written, nothing run


def test_a_lost_journal_is_rebuilt_from_every_verified_npz(folders, capsys):
    scn, out, fresh, sim = folders
    (out / ".fjr_mj" / "journal.jsonl").unlink()
    capsys.readouterr()
    assert _run(scn, out, "--resume", "--no-recording") == 0
    notes = _notices(capsys.readouterr().err)
    assert notes == [
        f"--resume: {rid}: its journal entry is missing; rebuilt from its verified npz"
        for rid in _ids(scn)
    ]
    assert sim.take() == []
    _assert_same(out, fresh)


def test_a_diverged_run_is_kept_and_rebuilt_like_a_completed_one(tmp_path, monkeypatch, capsys):
    # a 50 ms control period with a huge gain: the sampled loop is unstable (test_cli's case)
    div = dict(SCENARIO, name="diverging", duration_s=2, control_dt_s=0.05,
               controllers=[{"type": "pd", "kp": 20000, "kd": 0}])  # fmt: skip
    div.pop("sweep")
    scn = _write(tmp_path, div)
    out, fresh = tmp_path / "out", tmp_path / "fresh"
    assert _run(scn, out, "--no-recording") == 0 and _run(scn, fresh, "--no-recording") == 0
    (rid,) = _ids(scn)
    assert json.loads((out / "summary.json").read_text())["runs"][0]["status"] == "diverged"
    sim = _Simulated(monkeypatch)
    assert _run(scn, out, "--resume", "--no-recording") == 0 and sim.take() == []
    (out / ".fjr_mj" / "journal.jsonl").write_text("")
    capsys.readouterr()
    assert _run(scn, out, "--resume", "--no-recording") == 0 and sim.take() == []
    assert _notices(capsys.readouterr().err) == [
        f"--resume: {rid}: its journal entry is missing; rebuilt from its verified npz"
    ]
    _assert_same(out, fresh)  # status, reason and metrics (nulls included) as the sweep wrote

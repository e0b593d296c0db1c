"""Sweeps that lose nothing: atomic writes, streaming, resume by hash, faults, the owned
--out folder, the lock, and Dask giving what a local run gives."""

from __future__ import annotations

import dataclasses
import errno
import gc
import json
import logging
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time
import weakref
from pathlib import Path

import numpy as np
import pytest

import fjr_mj.sweep as sweep
from fjr_mj.cli import main
from fjr_mj.controllers.pd import PDSettings
from fjr_mj.controllers.registry import CONTROLLERS, ControllerType
from fjr_mj.outdir import TMP_PREFIX, OutputError, OutputFolder, atomic_write
from fjr_mj.pool import WorkerDied, WorkerPool
from fjr_mj.runhash import run_hash
from fjr_mj.scenario import expand, parse_scenario
from fjr_mj.sweep import ARRAY_NAMES, RunOutcome, run_all, run_sweep, save_npz

BASE = {
    "name": "robust",
    "model": {"links": 1, "preset": "paper_sec6"},
    "controllers": [
        {"type": "pd", "kp": 40, "kd": 10, "label": "a"},
        {"type": "pd", "kp": 20, "kd": 10, "label": "b"},
    ],
    "reference": {"type": "step", "target_deg": [60]},
    "duration_s": 0.2,
    "sweep": {"scale": {"link.mass": [0.5, 1.0, 1.5]}},
}


def _specs(data=None):
    return expand(parse_scenario(data or BASE, source="<test>"))


def _files(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir()) if p.is_file()}


def _same_npz(a: Path, b: Path) -> None:
    na, nb = sorted(p.name for p in a.glob("*.npz")), sorted(p.name for p in b.glob("*.npz"))
    assert na == nb and na
    for name in na:
        with np.load(a / name) as x, np.load(b / name) as y:
            assert x.files == y.files
            for k in x.files:
                np.testing.assert_array_equal(x[k], y[k], err_msg=f"{name}:{k}")


def _same_outputs(a: Path, b: Path) -> None:
    assert (a / "summary.json").read_bytes() == (b / "summary.json").read_bytes()
    _same_npz(a, b)
    ma = json.loads((a / ".fjr_mj" / "manifest.json").read_text())
    mb = json.loads((b / ".fjr_mj" / "manifest.json").read_text())
    assert ma == mb


class _Counting:
    """Wraps run_batch (in-process runs) and records the ids it simulated."""

    def __init__(self, monkeypatch):
        self.ids: list[str] = []
        real = sweep.run_batch

        def wrapped(specs, **kw):
            self.ids += [s.id for s in specs]
            return real(specs, **kw)

        monkeypatch.setattr(sweep, "run_batch", wrapped)


# -- run identity ------------------------------------------------------------------------------


def test_run_hash_covers_content_not_name():
    a, b = _specs()[:2]
    assert run_hash(a) == run_hash(dataclasses.replace(a))
    assert run_hash(a) == run_hash(dataclasses.replace(a, id="other", index=99))
    assert run_hash(a) != run_hash(b)  # another plant
    s = a.controller_settings
    assert run_hash(a) != run_hash(
        dataclasses.replace(a, controller_settings=dataclasses.replace(s, kp=s.kp + 1e-12))
    )
    assert run_hash(a) != run_hash(dataclasses.replace(a, seed=a.seed + 1))
    assert run_hash(a) != run_hash(dataclasses.replace(a, duration_s=0.3))


# -- atomic writes ------------------------------------------------------------------------------


def test_crash_mid_write_leaves_no_partial_file(tmp_path):
    target = tmp_path / "x.npz"
    target.write_bytes(b"old and whole")

    def half_then_crash(f):
        f.write(b"PK\x03\x04 half")
        raise KeyboardInterrupt  # a crash in the middle of the write

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, half_then_crash)
    assert target.read_bytes() == b"old and whole"
    assert [p.name for p in tmp_path.iterdir()] == ["x.npz"]  # no temporary left


def test_npz_crash_mid_savez_is_invisible(tmp_path, monkeypatch):
    (o,) = run_all(_specs()[:1], progress=False)
    real = sweep.atomic_write

    def crashing(path, write):
        def cut_short(f):
            write(f)
            f.truncate(100)  # as if the disk filled in the middle of the file
            raise OSError(errno.ENOSPC, "No space left on device")

        return real(path, cut_short)

    monkeypatch.setattr(sweep, "atomic_write", crashing)
    with pytest.raises(sweep.OutputWriteError, match="No space left on device"):
        save_npz(o, tmp_path)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(sweep, "atomic_write", real)
    path = save_npz(o, tmp_path)
    with np.load(path) as z:
        assert set(z.files) == set(ARRAY_NAMES) | {"meta"}
        assert json.loads(str(z["meta"]))["run_hash"] == run_hash(o.spec)


# -- streaming ----------------------------------------------------------------------------------


def test_parent_keeps_no_result_once_a_batch_is_written(tmp_path, monkeypatch):
    real = sweep.run_batch
    refs: list[weakref.ref] = []
    alive_at_start: list[int] = []

    def watched(specs, **kw):
        gc.collect()
        alive_at_start.append(sum(r() is not None for r in refs))
        out = real(specs, **kw)
        refs.extend(weakref.ref(o.result) for o in out)
        return out

    monkeypatch.setattr(sweep, "run_batch", watched)
    res = run_sweep("robust", _specs(), tmp_path, batch_size=2, progress=False)
    assert res.state == "done" and len(alive_at_start) == 3
    assert alive_at_start == [0, 0, 0]  # each batch's results freed before the next ran
    gc.collect()
    assert all(r() is None for r in refs)
    assert all(isinstance(r, sweep.RunRecord) for r in res.records)
    assert len(list(tmp_path.glob("*.npz"))) == 6


def test_summary_is_written_as_runs_finish(tmp_path, monkeypatch):
    seen = []
    real = sweep.run_batch

    def peek(specs, **kw):
        s = tmp_path / "summary.json"
        if s.exists():
            seen.append([r["status"] for r in json.loads(s.read_text())["runs"]])
        return real(specs, **kw)

    monkeypatch.setattr(sweep, "run_batch", peek)
    monkeypatch.setattr(sweep, "SUMMARY_INTERVAL_S", 0.0)
    monkeypatch.setattr(sweep, "SUMMARY_SHARE", 1e9)  # rewritten after every batch
    run_sweep("robust", _specs(), tmp_path, batch_size=3, progress=False, recording=False)
    assert seen[0] == ["not run"] * 6
    assert seen[1] == ["completed"] * 3 + ["not run"] * 3


# -- resume ------------------------------------------------------------------------------------


def test_resume_after_edit_redoes_exactly_the_changed_runs(tmp_path, monkeypatch):
    first = tmp_path / "first"
    assert run_sweep("robust", _specs(), first, progress=False).state == "done"
    edited = json.loads(json.dumps(BASE))
    edited["controllers"][1]["kp"] = 25  # controller b only
    counting = _Counting(monkeypatch)
    res = run_sweep("robust", _specs(edited), first, resume=True, progress=False)
    assert res.state == "done" and res.kept == 3 and res.simulated == 3
    assert sorted(counting.ids) == sorted(s.id for s in _specs(edited) if "-b-" in s.id)
    fresh = tmp_path / "fresh"
    run_sweep("robust", _specs(edited), fresh, progress=False)
    _same_outputs(first, fresh)


def test_resume_redoes_failed_and_drops_runs_no_longer_there(
    tmp_path, monkeypatch, register_raising_controller
):
    specs = _specs()
    register_raising_controller(0.05)
    broken = [dataclasses.replace(specs[0], controller_type="raises")] + specs[1:]
    res = run_sweep("robust", broken, tmp_path, progress=False)
    assert [r.status for r in res.records][:2] == ["failed", "completed"]
    counting = _Counting(monkeypatch)
    fewer = specs[:4]
    res = run_sweep("robust", fewer, tmp_path, resume=True, progress=False)
    assert counting.ids == [specs[0].id]
    assert sorted(p.stem for p in tmp_path.glob("*.npz")) == sorted(s.id for s in fewer)
    assert not (tmp_path / "errors.log").exists()


# -- faults ------------------------------------------------------------------------------------


class _Kills:
    """Kills its own (worker) process at the first control step; once when MARKER is set
    and the marker file exists (the retry then runs normally)."""

    MARKER: str | None = None

    def __init__(self, nominal, settings, control_dt):
        pass

    def reset(self):
        pass

    def __call__(self, meas, ref):
        if self.MARKER is None or not os.path.exists(self.MARKER):
            if self.MARKER is not None:
                Path(self.MARKER).touch()
            os.kill(os.getpid(), signal.SIGKILL)
        return np.zeros(1)

    def info(self):
        return {"type": "kills"}


fork_only = pytest.mark.skipif(
    mp.get_start_method() != "fork", reason="the test controller reaches workers by fork"
)


@fork_only
@pytest.mark.parametrize("once", [True, False])
def test_dead_worker_costs_only_its_runs_retried_once(tmp_path, monkeypatch, once):
    monkeypatch.setitem(CONTROLLERS, "kills", ControllerType("kills", PDSettings, _Kills, ""))
    monkeypatch.setattr(_Kills, "MARKER", str(tmp_path / "died") if once else None)
    specs = _specs()
    todo = list(specs)
    todo[2] = dataclasses.replace(specs[2], controller_type="kills")
    out = run_all(todo, workers=2, batch_size=2, progress=False)
    statuses = [o.status for o in out]
    if once:
        assert statuses == ["completed"] * 6
        assert (tmp_path / "died").exists()
    else:
        assert statuses == ["completed"] * 2 + ["failed"] + ["completed"] * 3
        assert out[2].reason == (
            "the worker process died (killed by SIGKILL) (also when retried alone)"
        )
    ref = run_all(specs, progress=False)
    for i in (0, 1, 3, 4, 5):
        np.testing.assert_array_equal(out[i].result.q_link, ref[i].result.q_link)


def _tell_and_sleep(path):
    Path(path).write_text(str(os.getpid()))
    time.sleep(60)


@fork_only
def test_pool_reports_the_task_a_killed_worker_held(tmp_path):
    pidfile = tmp_path / "pid"
    got = {}
    with WorkerPool(2) as pool:
        pool.submit("slow", _tell_and_sleep, str(pidfile))
        pool.submit("quick", sum, [1, 2])
        for key, ok, value in pool.results():
            got[key] = (ok, value)
            if key == "quick":
                while not (pidfile.exists() and pidfile.read_text()):
                    time.sleep(0.01)
                os.kill(int(pidfile.read_text()), signal.SIGKILL)
            if key == "slow":
                pool.submit("after", sum, [3, 4])  # a fresh worker takes it
    assert got["quick"] == (True, 3) and got["after"] == (True, 7)
    ok, err = got["slow"]
    assert not ok and isinstance(err, WorkerDied) and err.exitcode == -signal.SIGKILL
    assert str(err) == "the worker process died (killed by SIGKILL)"


def test_errors_log_one_traceback_per_distinct_failure(
    tmp_path, monkeypatch, register_raising_controller
):
    register_raising_controller(0.05)
    specs = _specs()
    todo = [dataclasses.replace(s, controller_type="raises") for s in specs[:3]]
    todo += [dataclasses.replace(specs[3], controller_type="no_such_law")] + specs[4:]
    res = run_sweep("robust", todo, tmp_path, progress=False, recording=False)
    assert [r.status for r in res.records] == ["failed"] * 4 + ["completed"] * 2
    log = (tmp_path / "errors.log").read_text()
    heads = [line for line in log.splitlines() if line.startswith("=== ")]
    assert heads == [
        "=== RuntimeError: controller exploded",
        "=== KeyError: \"controller type 'no_such_law' is not registered\"",
    ]
    assert "runs (3): " + ", ".join(s.id for s in specs[:3]) in log
    assert "RuntimeError: controller exploded" in log and "no_such_law" in log
    table = sweep.format_table(res.records)
    row = next(line for line in table.splitlines() if line.startswith(specs[0].id))
    assert row.endswith("RuntimeError: controller exploded")


def test_broken_executor_leaves_runs_not_run_not_failed(monkeypatch):
    import concurrent.futures as cf

    class Broken(cf.ThreadPoolExecutor):
        def submit(self, fn, *a, **k):
            fut: cf.Future = cf.Future()
            fut.set_exception(cf.BrokenExecutor("gone"))
            return fut

    with Broken(1) as ex:
        out = run_all(_specs()[:2], executor=ex, progress=False)
    assert [o.status for o in out] == ["not run"] * 2
    assert "BrokenExecutor" in out[0].reason


# -- the CLI and the folder ----------------------------------------------------------------------

TINY = """\
name: {name}
model: {{links: 1, preset: paper_sec6}}
controllers: [{{type: pd, kp: 40, kd: 10}}]
reference: {{type: step, target_deg: [30, 60, 90]}}
duration_s: 0.1
"""


def _scn(tmp_path, name="tiny"):
    p = tmp_path / f"{name}.yaml"
    p.write_text(TINY.format(name=name))
    return str(p)


def test_another_scenario_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "out"
    a, b = _scn(tmp_path, "alpha"), _scn(tmp_path, "beta")
    assert main(["run", a, "--out", str(out), "--quiet"]) == 0
    (out / "notes.txt").write_text("mine")
    before = _files(out)
    assert main(["run", b, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "holds the outputs of scenario 'alpha', not 'beta'" in err and "--overwrite" in err
    assert _files(out) == before
    assert main(["run", b, "--out", str(out), "--quiet", "--resume"]) == 2
    assert main(["run", b, "--out", str(out), "--quiet", "--overwrite", "--duration", "0.05"]) == 0
    after = _files(out)
    assert after["notes.txt"] == b"mine"
    assert json.loads(after["summary.json"])["scenario"] == "beta"
    manifest = json.loads((out / ".fjr_mj" / "manifest.json").read_text())
    assert manifest["scenario"] == "beta"
    assert set(after) == {"notes.txt"} | set(manifest["files"]) - {"errors.log"}


def test_outputs_without_a_manifest_are_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    assert main(["run", _scn(tmp_path), "--out", str(out), "--quiet"]) == 2
    assert "no fjr-mj manifest records (summary.json)" in capsys.readouterr().err
    assert main(["run", _scn(tmp_path), "--out", str(out), "--quiet", "--overwrite"]) == 0


def test_second_process_is_refused_by_the_lock(tmp_path, capsys):
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time\n"
            "from fjr_mj.outdir import OutputFolder\n"
            "with OutputFolder(sys.argv[1]):\n"
            "    print('held', flush=True)\n"
            "    time.sleep(60)\n",
            str(out),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        assert main(["run", _scn(tmp_path), "--out", str(out), "--quiet"]) == 2
        assert "another fjr-mj process is writing into this folder" in capsys.readouterr().err
        assert not (out / "summary.json").exists()
    finally:
        holder.kill()
        holder.wait(10)
    assert main(["run", _scn(tmp_path), "--out", str(out), "--quiet"]) == 0


def test_unwritable_out_exits_2_before_simulating(tmp_path, capsys, monkeypatch):
    counting = _Counting(monkeypatch)
    import fjr_mj.outdir as outdir

    def refuse(*a, **k):
        raise PermissionError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(outdir.tempfile, "mkstemp", refuse)
    assert main(["run", _scn(tmp_path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1].endswith("cannot write here: Read-only file system")
    assert "Traceback" not in err and counting.ids == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
def test_read_only_out_exits_2(tmp_path, capsys):
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    try:
        assert main(["run", _scn(tmp_path), "--out", str(out), "--quiet"]) == 2
    finally:
        out.chmod(0o755)
    assert "--out" in capsys.readouterr().err


def test_no_room_exits_2_before_simulating(tmp_path, capsys, monkeypatch):
    import shutil

    counting = _Counting(monkeypatch)
    monkeypatch.setattr(shutil, "disk_usage", lambda p: shutil._ntuple_diskusage(10, 10, 1000))
    assert main(["run", _scn(tmp_path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "too little room: the outputs need about" in err and "Traceback" not in err
    assert counting.ids == [] and not list((tmp_path / "o").glob("*.npz"))


def test_disk_full_during_the_sweep_exits_1_and_keeps_what_was_written(
    tmp_path, capsys, monkeypatch
):
    real, calls = sweep.atomic_write, []

    def filling(path, write):
        calls.append(1)
        if len(calls) < 3:
            return real(path, write)

        def partial(f):
            f.write(b"PK partial")
            raise OSError(errno.ENOSPC, "No space left on device")

        return real(path, partial)

    monkeypatch.setattr(sweep, "atomic_write", filling)  # the npz writes
    out = tmp_path / "o"
    scn = _scn(tmp_path)
    args = ["run", scn, "--out", str(out), "--quiet", "--batch-size", "1"]
    assert main(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0] and "Traceback" not in err[0]
    runs = json.loads((out / "summary.json").read_text())["runs"]
    assert [r["status"] for r in runs] == ["completed", "completed", "not run"]
    assert sorted(p.stem for p in out.glob("*.npz")) == [r["id"] for r in runs[:2]]
    for p in out.glob("*.npz"):
        with np.load(p) as z:
            assert z["t"].shape == (100,)
    assert not list(out.glob(TMP_PREFIX + "*"))
    monkeypatch.setattr(sweep, "atomic_write", real)
    assert main(args + ["--resume"]) == 0
    fresh = tmp_path / "fresh"
    assert main(["run", scn, "--out", str(fresh), "--quiet"]) == 0
    _same_outputs(out, fresh)


# -- workers write their own npz ---------------------------------------------------------------


def test_pool_workers_stage_the_npz_the_parent_would_write(tmp_path, monkeypatch):
    """In a local pool each worker writes its runs' npz (staged, renamed by the parent as it
    records them): the folder equals an in-process run's, and no arrays reach the parent."""
    seen = []
    real_add = sweep._Writer.add

    def add(self, outcomes):
        seen.extend(type(o.result).__name__ for o in outcomes)
        return real_add(self, outcomes)

    monkeypatch.setattr(sweep._Writer, "add", add)
    specs = _specs()
    pooled = run_sweep("robust", specs, tmp_path / "pool", workers=2, batch_size=2, progress=False)
    assert pooled.state == "done" and seen == ["StagedNpz"] * len(specs)
    seen.clear()
    alone = run_sweep("robust", specs, tmp_path / "one", workers=1, progress=False)
    assert alone.state == "done" and seen == ["SimResult"] * len(specs)
    _same_outputs(tmp_path / "pool", tmp_path / "one")
    assert not list((tmp_path / "pool").glob(TMP_PREFIX + "*"))


@fork_only
def test_a_worker_that_cannot_write_hands_its_arrays_to_the_parent(tmp_path, monkeypatch):
    """A staging write that fails in a worker (its disk full, say) sends the runs back with
    their arrays: the parent writes them, and a disk full there too is the sweep's
    write failure, with what was written kept and no temporary file left."""
    from fjr_mj.outdir import OutputWriteError

    def full(path, write):
        raise OutputWriteError(Path(path), OSError(errno.ENOSPC, "No space left on device"))

    monkeypatch.setattr(sweep, "stage_write", full)  # reaches the workers by fork
    specs = _specs()
    res = run_sweep("robust", specs, tmp_path / "a", workers=2, batch_size=2, progress=False)
    assert res.state == "done"
    run_sweep("robust", specs, tmp_path / "b", workers=1, progress=False)
    _same_outputs(tmp_path / "a", tmp_path / "b")

    real, calls = sweep.atomic_write, []

    def filling(path, write):  # the parent's own writes: the first batch's two, then full
        calls.append(1)
        if len(calls) <= 2 or not str(path).endswith(".npz"):
            return real(path, write)
        raise OutputWriteError(Path(path), OSError(errno.ENOSPC, "No space left on device"))

    monkeypatch.setattr(sweep, "atomic_write", filling)
    res = run_sweep("robust", specs, tmp_path / "c", workers=2, batch_size=2, progress=False)
    assert res.state == "write_failed" and "No space left on device" in res.error
    runs = json.loads((tmp_path / "c" / "summary.json").read_text())["runs"]
    done = [r["id"] for r in runs if r["status"] == "completed"]
    assert len(done) == 2 and {r["status"] for r in runs} == {"completed", "not run"}
    assert sorted(p.stem for p in (tmp_path / "c").glob("*.npz")) == sorted(done)


def test_closing_the_folder_removes_files_staged_but_never_recorded(tmp_path):
    from fjr_mj.outdir import stage_write

    with OutputFolder(tmp_path / "o") as folder:
        staged = stage_write(folder.path / "run.npz", lambda f: f.write(b"data"))
        assert staged.name.startswith(TMP_PREFIX) and staged.read_bytes() == b"data"
    assert not staged.exists() and not (tmp_path / "o" / "run.npz").exists()


# -- interrupts: a real fjr-mj process ---------------------------------------------------------

MC = """\
name: mc_interrupt
model: {links: 1, preset: paper_sec6}
controllers: [{type: pd, kp: 40, kd: 20}]
reference: {type: step, target_deg: [60]}
duration_s: 4.0
monte_carlo: {samples: 32, seed: 3}
"""


def _group_alive(pgid: int) -> list[int]:
    alive = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            alive.append(int(d.name))
    return alive


def _interrupt(tmp_path, sig, *, to_group, where):
    scn = tmp_path / "mc.yaml"
    scn.write_text(MC)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "fjr_mj.cli", "run", str(scn), "--out", str(out), "--quiet"]
    cmd += ["--no-recording", "--batch-size", "2", *where]
    p = subprocess.Popen(cmd, start_new_session=True, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        # a run's npz under its own name (pathlib's glob also sees the workers' staged
        # temporary files, which are not runs yet)
        while not [f for f in out.glob("*.npz") if not f.name.startswith(TMP_PREFIX)]:
            assert p.poll() is None, p.stderr.read()
            assert time.monotonic() < deadline
            time.sleep(0.02)
        if to_group:
            os.killpg(p.pid, sig)
        else:
            p.send_signal(sig)
        rc = p.wait(timeout=20)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    err = p.stderr.read()
    assert rc == 128 + sig, err
    time.sleep(0.2)
    assert _group_alive(p.pid) == []  # no worker left behind
    runs = json.loads((out / "summary.json").read_text())["runs"]
    done = [r["id"] for r in runs if r["status"] == "completed"]
    rest = [r for r in runs if r["status"] != "completed"]
    assert done and rest, "the interrupt came before the first or after the last batch"
    assert {r["status"] for r in rest} == {"not run"}
    assert rest[0]["reason"] == f"not run: interrupted by {signal.Signals(sig).name}"
    assert sorted(p.stem for p in out.glob("*.npz")) == sorted(done)  # no staged file left
    assert f"continue with: fjr-mj run {scn} --out {out} --resume" in err
    return scn, out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigint_to_the_group_then_resume_equals_an_uninterrupted_run(tmp_path):
    scn, out = _interrupt(tmp_path, signal.SIGINT, to_group=True, where=["--workers", "2"])
    assert main(["run", str(scn), "--out", str(out), "--quiet", "--no-recording", "--resume"]) == 0
    fresh = tmp_path / "fresh"
    assert main(["run", str(scn), "--out", str(fresh), "--quiet", "--no-recording"]) == 0
    _same_outputs(out, fresh)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("workers", ["1", "2"])
def test_sigterm_to_the_parent_keeps_finished_runs(tmp_path, workers):
    _interrupt(tmp_path, signal.SIGTERM, to_group=False, where=["--workers", workers])


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_dask_local_cluster_leaves_no_worker(tmp_path, sig):
    pytest.importorskip("distributed")
    _interrupt(tmp_path, sig, to_group=True, where=["--executor", "dask-local:2"])


# -- Dask ---------------------------------------------------------------------------------------


def test_executor_strings():
    from fjr_mj.executors import ExecutorError, parse_executor

    assert parse_executor("dask-local:3").local_workers == 3
    assert parse_executor("tcp://127.0.0.1:8786").address == "tcp://127.0.0.1:8786"
    for bad in ("dask", "dask-local:x", "dask-local:0", "http://x:1", "tcp://x"):
        with pytest.raises(ExecutorError):
            parse_executor(bad)


def test_dask_scheduler_gives_what_a_local_run_gives(tmp_path):
    distributed = pytest.importorskip("distributed")
    scn = tmp_path / "s.yaml"
    scn.write_text(json.dumps(dict(BASE, name="dasked")))
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        protocol="tcp",  # a real scheduler address, as a remote cluster has
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=logging.ERROR,
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        on_dask = tmp_path / "dask"
        args = ["run", str(scn), "--quiet", "--batch-size", "2"]
        assert main(args + ["--out", str(on_dask), "--executor", address]) == 0
    local = tmp_path / "local"
    assert main(args + ["--out", str(local)]) == 0
    _same_outputs(on_dask, local)
    assert (on_dask / "recording.rrd").stat().st_size > 0


@pytest.mark.slow
def test_dask_local_cluster_from_the_cli(tmp_path):
    pytest.importorskip("distributed")
    scn = tmp_path / "s.yaml"
    scn.write_text(json.dumps(dict(BASE, name="dasked")))
    args = ["run", str(scn), "--quiet", "--no-recording"]
    assert main(args + ["--out", str(tmp_path / "d"), "--executor", "dask-local:1"]) == 0
    assert main(args + ["--out", str(tmp_path / "l")]) == 0
    _same_outputs(tmp_path / "d", tmp_path / "l")


def test_outcome_type_is_unchanged():
    assert {f.name for f in dataclasses.fields(RunOutcome)} >= {"spec", "status", "result"}
    with pytest.raises(OutputError):
        OutputFolder(__file__).open()  # a file, not a folder


@pytest.mark.slow
def test_bench_memory_and_executor_figures_smoke():
    from fjr_mj.bench import measure_executors, measure_memory

    mem = measure_memory((4, 8), duration_s=0.05)
    assert set(mem) == {"streamed", "held", "worker_streamed", "worker_held"}
    assert all(set(v) == {4, 8} for v in mem.values())
    rates = measure_executors(samples=4, duration_s=0.05)
    assert len(rates) == 3 and all(v > 0 for v in rates.values())


def test_the_summary_rewritten_from_cached_entries_is_the_summary(tmp_path):
    # summary.json is assembled from each run's entry text (a sweep caches them): the file must
    # be exactly the JSON dump of summary() of the same runs (for none, one and several runs)
    outcomes = run_all(_specs()[:3], progress=False)
    for k in (0, 1, 3):
        texts = [sweep._entry_text(o) for o in outcomes[:k]]
        dumped = json.dumps(sweep.summary("scn", outcomes[:k]), indent=2) + "\n"
        assert sweep._summary_from_entries("scn", texts) == dumped
        sweep.write_summary("scn", outcomes[:k], tmp_path)
        assert (tmp_path / "summary.json").read_text(encoding="utf-8") == dumped

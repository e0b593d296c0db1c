"""``fjr-mj view`` without a display: a message naming what is missing and what to do
instead, exit 2, no MuJoCo window attempted and no MUJOCO_LOG.TXT in the working directory."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from fjr_mj.cli import display_problem, main

MODEL = str(Path(__file__).resolve().parents[1] / "models" / "single_link.xml")


@pytest.mark.skipif(sys.platform in ("darwin", "win32"), reason="X11/Wayland display check")
def test_no_display_says_what_to_do(monkeypatch, tmp_path, capsys):
    import mujoco.viewer

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.chdir(tmp_path)
    tried = []
    monkeypatch.setattr(mujoco.viewer, "launch", lambda m, d: tried.append(m))
    assert display_problem() is not None
    assert main(["view", MODEL]) == 2
    err = capsys.readouterr().err
    assert "DISPLAY" in err and "WAYLAND_DISPLAY" in err  # what is missing
    for hint in ("xvfb-run", "fjr-mj report", "rerun --bind 127.0.0.1"):  # what to do
        assert hint in err, hint
    assert tried == []  # MuJoCo's viewer never started: it would exit the process
    assert list(tmp_path.iterdir()) == []  # no MUJOCO_LOG.TXT


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="X11 display check")
def test_unreachable_display_in_a_real_process(tmp_path):
    # A DISPLAY that names no server: GLFW is probed first, so MuJoCo's viewer does not exit
    # the process with "ERROR: could not initialize GLFW" and a MUJOCO_LOG.TXT.
    env = {"PATH": "/usr/bin:/bin", "DISPLAY": ":97", "HOME": str(tmp_path)}
    p = subprocess.run([sys.executable, "-m", "fjr_mj.cli", "view", MODEL], cwd=tmp_path,
                       env=env, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert p.returncode == 2, p.stderr
    assert "needs a window" in p.stderr and "xvfb-run" in p.stderr
    assert "Traceback" not in p.stderr
    assert list(tmp_path.iterdir()) == []

"""A recording opened in rerun's web viewer, in headless Chromium (slow; skipped without
``chromium``, the ``rerun`` CLI or ``websockets``).

Everything listens on 127.0.0.1 only: ``rerun --web-viewer --bind 127.0.0.1`` on two free
ports, Chromium's DevTools endpoint on a third. The viewer draws on a canvas, so the layout
cannot be read from the page: the test checks that the page rendered (a screenshot that is a
real, non-uniform PNG) and keeps it for a person to look at (``FJR_MJ_SCREENSHOT_DIR``; run
this file as a script to take one: ``python tests/test_recording_browser.py FILE.rrd OUT.png``).
That the file opens in its own tabs is pinned by tests/test_recording.py, which reads the
blueprint store and the order of the file's messages back.
"""

from __future__ import annotations

import asyncio
import base64
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import pytest

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rerun_binary() -> str | None:
    try:
        import rerun_cli  # the binary inside the rerun-sdk wheel, not its Python wrapper

        exe = Path(rerun_cli.__file__).with_name("rerun")
        return str(exe) if exe.is_file() else None
    except ImportError:
        return shutil.which("rerun")


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


async def _capture(page_url: str, out: Path, wait_s: float, chromium: str) -> None:
    import websockets

    port = _free_port()
    profile = tempfile.mkdtemp(prefix="fjr-chromium-")
    proc = subprocess.Popen(
        [chromium, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--window-size=1600,1000",
         f"--remote-debugging-port={port}", "--remote-debugging-address=127.0.0.1",
         f"--user-data-dir={profile}", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=2) as r:
                    pages = [p for p in json.load(r) if p["type"] == "page"]
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.2)
        async with websockets.connect(pages[0]["webSocketDebuggerUrl"], max_size=2**28) as ws:
            ids = iter(range(1, 1_000_000))

            async def call(method: str, **params: object) -> dict:
                n = next(ids)
                await ws.send(json.dumps({"id": n, "method": method, "params": params}))
                while True:
                    msg = json.loads(await ws.recv())
                    if msg.get("id") == n:
                        return msg.get("result", {})

            await call("Page.enable")
            await call("Page.navigate", url=page_url)
            await asyncio.sleep(wait_s)  # the wasm viewer loads, then streams the file
            shot = await call("Page.captureScreenshot", format="png")
            out.write_bytes(base64.b64decode(shot["data"]))
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        shutil.rmtree(profile, ignore_errors=True)


def screenshot(rrd: Path, out: Path, *, wait_s: float = 60.0) -> Path:
    """Serve ``rrd`` with rerun's web viewer on 127.0.0.1 and screenshot it in Chromium."""
    rerun, chromium = _rerun_binary(), _chromium()
    if rerun is None or chromium is None:
        raise RuntimeError("needs the rerun CLI and chromium")
    web, grpc = _free_port(), _free_port()
    home = tempfile.mkdtemp(prefix="fjr-rerun-")  # a fresh viewer profile
    env = {**os.environ, "XDG_DATA_HOME": home, "XDG_CONFIG_HOME": home, "BROWSER": "true"}
    server = subprocess.Popen(
        [rerun, "--bind", "127.0.0.1", "--web-viewer", "--web-viewer-port", str(web),
         "--port", str(grpc), str(rrd)],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        time.sleep(3)
        proxy = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
        asyncio.run(_capture(f"http://127.0.0.1:{web}/?url={proxy}", out, wait_s, chromium))
    finally:
        server.terminate()
        server.wait(timeout=20)
        shutil.rmtree(home, ignore_errors=True)
    return out


@pytest.mark.slow
def test_a_recording_renders_in_the_web_viewer(tmp_path):
    pytest.importorskip("websockets")
    if _rerun_binary() is None or _chromium() is None:
        pytest.skip("needs the rerun CLI and chromium (apt-get install chromium)")
    import matplotlib.image

    from fjr_mj.scenario import parse_scenario
    from fjr_mj.workflow import run_scenario

    data = {
        "name": "browser_check",
        "model": {"links": 2, "preset": "paper_table"},
        "controllers": [{"type": "pd", "kp": 80, "kd": 15}],
        "reference": {"type": "step", "target_deg": [[90, 0]]},
        "duration_s": 1.0,
        "monte_carlo": {"samples": 4, "seed": 1},
    }
    run_scenario(parse_scenario(data), out_dir=tmp_path, workers=1, progress=False)
    png = screenshot(tmp_path / "recording.rrd", tmp_path / "web_viewer.png")
    keep = os.environ.get("FJR_MJ_SCREENSHOT_DIR")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(png, Path(keep) / png.name)
    assert png.read_bytes()[:8] == PNG_MAGIC
    img = matplotlib.image.imread(png)
    assert img.shape[1] >= 1500  # the window size asked for
    # a rendered viewer, not a blank page: many distinct colours
    colours = np.unique((img[..., :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 50


if __name__ == "__main__":
    wait = float(sys.argv[3]) if len(sys.argv) > 3 else 60.0
    print(screenshot(Path(sys.argv[1]), Path(sys.argv[2]), wait_s=wait))

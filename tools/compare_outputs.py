"""Byte-identity check of fjr_mj's outputs between two commits (a restructuring must not move a
byte).

    python tools/compare_outputs.py OLD_REF [NEW_REF]   (NEW_REF default: the working tree)

Each side is exported (``git archive``) to a temporary folder, given this checkout's compiled
friction plugin, and runs, as ``python -m fjr_mj`` from that folder:

- ``run`` of a few built-in scenarios (a step, a sweep, a Monte Carlo, impacts, and the
  calibrated ``paper/fig05_07_matched``) at short durations, with their recordings;
- ``reproduce --quick`` of two paper scenarios (REPRODUCTION.md, claims.json, the runs).

Then every output file is compared byte for byte: summary.json, REPRODUCTION.md, claims.json,
reproduce.json, analysis.json, the calibration store. An npz is compared by its contents (each
array's dtype, shape and bytes; the meta's JSON text), since its zip members carry the time they
were written; in its meta the controllers' ``design_time_s`` (the wall time of an HJI solve) is
masked. Left out: the journal, the manifest and reproduction.json (they hold wall times), PNG
figures and .rrd recordings (build stamps); in REPRODUCTION.md the wall-time phrase ("in N s on
W worker(s)") is masked. Exit status 0 when all agree. ``--keep DIR`` keeps both sides' outputs
(DIR/old_out, DIR/new_out); ``--compare A B`` compares two output trees written before.
"""

from __future__ import annotations

import filecmp
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: (scenario, --duration) run with ``fjr-mj run``.
RUNS = (
    ("examples/step_pd", "2"),
    ("examples/sweep_pd", "1"),
    ("examples/monte_carlo_pd", "1"),
    ("examples/impact_pd", "3"),
    ("examples/two_link_pd", "1"),
    ("paper/fig05_07_matched", None),  # the calibrated one, at its own 8 s
)
#: scenarios of ``fjr-mj reproduce --quick``.
REPRODUCE = ("paper/fig05_07_steps", "paper/fig05_07_matched", "paper/fig08_impacts")

SKIP_NAMES = {"journal.jsonl", "manifest.json", "reproduction.json", "recording.rrd"}
SKIP_SUFFIXES = {".png", ".rrd", ".log", ".lock"}
WALL = re.compile(rb"in \d+ s on \d+")
DESIGN_TIME = re.compile(r'"design_time_s": [0-9.eE+-]+')


def _npz_same(a: Path, b: Path) -> bool:
    import numpy as np

    with np.load(a) as za, np.load(b) as zb:
        if sorted(za.files) != sorted(zb.files):
            return False
        for k in za.files:
            x, y = za[k], zb[k]
            if k == "meta":
                mx, my = (DESIGN_TIME.sub('"design_time_s": 0', str(v)) for v in (x, y))
                if mx != my:
                    return False
            elif x.dtype != y.dtype or x.shape != y.shape or x.tobytes() != y.tobytes():
                return False
    return True


def _export(ref: str | None, into: Path) -> Path:
    """The tree of ``ref`` (None: the working tree, untracked files included) in ``into``."""
    if ref is None:
        shutil.copytree(ROOT, into, ignore=shutil.ignore_patterns(".git", "__pycache__", "*.egg-info"))
    else:
        into.mkdir(parents=True)
        tar = subprocess.run(["git", "-C", str(ROOT), "archive", ref], check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", str(into)], input=tar.stdout, check=True)
    for so in (ROOT / "fjr_mj").glob("*.so"):
        shutil.copy2(so, into / "fjr_mj" / so.name)
    return into


def _run(tree: Path, out: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONHASHSEED="0")
    py = [sys.executable, "-m", "fjr_mj"]
    for name, duration in RUNS:
        cmd = [*py, "run", name, "--out", str(out / "run" / name.replace("/", "_")), "--quiet"]
        if duration is not None:
            cmd += ["--duration", duration]
        subprocess.run(cmd, cwd=tree, env=env, check=True)
    cmd = [*py, "reproduce", "--quick", "--quiet", "--out", str(out / "reproduce")]
    for name in REPRODUCE:
        cmd += ["--only", name]
    subprocess.run(cmd, cwd=tree, env=env, check=True)


def _files(top: Path) -> dict[str, Path]:
    out = {}
    for p in sorted(top.rglob("*")):
        if p.is_file() and p.name not in SKIP_NAMES and p.suffix not in SKIP_SUFFIXES:
            out[str(p.relative_to(top))] = p
    return out


def compare(a: Path, b: Path) -> list[str]:
    """The differences between two output trees, as lines (empty: identical)."""
    fa, fb = _files(a), _files(b)
    diffs = [f"only in the old outputs: {k}" for k in sorted(set(fa) - set(fb))]
    diffs += [f"only in the new outputs: {k}" for k in sorted(set(fb) - set(fa))]
    for k in sorted(set(fa) & set(fb)):
        if k.endswith(".npz"):
            same = _npz_same(fa[k], fb[k])
        elif k.endswith("REPRODUCTION.md"):
            same = WALL.sub(b"", fa[k].read_bytes()) == WALL.sub(b"", fb[k].read_bytes())
        else:
            same = filecmp.cmp(fa[k], fb[k], shallow=False)
        if not same:
            diffs.append(f"differs: {k}")
    return diffs


def main(argv: list[str]) -> int:
    if argv[:1] == ["--compare"] and len(argv) == 3:  # two output trees already written
        diffs = compare(Path(argv[1]), Path(argv[2]))
        print("\n".join(diffs) or "identical")
        return 1 if diffs else 0
    keep = None
    if "--keep" in argv:
        i = argv.index("--keep")
        keep, argv = Path(argv[i + 1]), argv[:i] + argv[i + 2 :]
    if not 1 <= len(argv) <= 2:
        print(__doc__, file=sys.stderr)
        return 2
    old_ref, new_ref = argv[0], (argv[1] if len(argv) == 2 else None)
    with tempfile.TemporaryDirectory(prefix="fjr_mj_compare_") as tmp:
        t = keep if keep is not None else Path(tmp)
        outs = []
        for side, ref in (("old", old_ref), ("new", new_ref)):
            tree = _export(ref, t / f"{side}_tree")
            _run(tree, t / "out")  # one path for both: the outputs name their folder
            (t / "out").rename(t / f"{side}_out")
            outs.append(t / f"{side}_out")
        n = len(_files(outs[0]))
        diffs = compare(*outs)
    for d in diffs:
        print(d)
    print(f"{n} output file(s) compared: " + ("identical" if not diffs else f"{len(diffs)} differ"))
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

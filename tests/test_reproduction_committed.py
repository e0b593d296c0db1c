"""The committed reproduction (docs/reproduction) re-judged from its committed files.

What is committed per scenario is what the verdicts are computed from: ``summary.json``
(metrics, settings as run, calibration records), ``analysis.json`` (the few numbers taken from
the npz arrays) and ``reproduce.json``; the npz files and recordings are not (``.gitignore``).
These tests copy only those JSON files, so they judge exactly what a checkout holds:

- every claim row, under every setting, is recomputed by the current rules and equals
  claims.json;
- REPRODUCTION.md is rendered again from the files and equals the committed text, so each
  verdict, number and reason there is the one claims.json holds;
- the matched-effort calibration hit its target to its stated tolerance, and the 180° run
  shows the achieved value.

Floats recomputed here are compared at a relative tolerance (``RTOL``), never bit for bit.
After changing a rule or a scenario, regenerate: ``fjr-mj reproduce --out docs/reproduction``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from fjr_mj.reproduce import (
    CLAIMS,
    FRONT_SCENARIOS,
    INFO_FILE,
    NOT_MEASURED,
    PAPER_SCENARIOS,
    evaluate_claims,
    folder_name,
    write_markdown,
)

DOCS = Path(__file__).resolve().parents[1] / "docs" / "reproduction"
REGENERATE = (
    "the committed report disagrees with this code beyond rounding; on a plain clone this is a "
    "bug in the commit, not in your setup (please report it); whoever changed a rule or a "
    "scenario regenerates it with `fjr-mj reproduce --out docs/reproduction`"
)
# Recomputed floats go through numpy/scipy reductions, whose last bits depend on the versions
# pip resolves (numpy 2.4.6 rounds one committed value 1 ulp differently): they are compared
# at this relative tolerance, well above rounding (1e-16 per operation, a few hundred
# operations) and far below the report's printed precision (3-4 significant digits).
RTOL = 1e-12


def assert_json_close(got: object, want: object, path: str = "") -> None:
    """``got == want`` for JSON values, with floats compared at ``RTOL``."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and sorted(got) == sorted(want), path
        for k in want:
            assert_json_close(got[k], want[k], f"{path}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), path
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            assert_json_close(g, w, f"{path}[{i}]")
    elif isinstance(want, float) and not isinstance(got, bool) and isinstance(got, int | float):
        assert got == pytest.approx(want, rel=RTOL, abs=0.0), path
    else:
        assert got == want, path


@pytest.fixture(scope="module")
def committed(tmp_path_factory) -> Path:
    """A copy of docs/reproduction's committed files (JSON and REPRODUCTION.md; no npz)."""
    if not (DOCS / "claims.json").is_file():
        pytest.skip("no committed reproduction")
    out = tmp_path_factory.mktemp("committed")
    for p in DOCS.rglob("*"):
        if p.is_file() and p.suffix in (".json", ".md"):
            dest = out / p.relative_to(DOCS)
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(p, dest)
    return out


def test_every_paper_scenario_has_its_committed_outputs(committed):
    info = json.loads((committed / INFO_FILE).read_text())
    assert not info["quick"], "the committed reproduction must be a full one; " + REGENERATE
    assert info["scenarios"] == list(PAPER_SCENARIOS + FRONT_SCENARIOS), REGENERATE
    for s in PAPER_SCENARIOS:
        folder = committed / "runs" / folder_name(s)
        mode = json.loads((folder / "reproduce.json").read_text())
        assert not mode["quick"], s
        assert (folder / "summary.json").is_file() or mode.get("error"), s
        assert not list(folder.glob("*.npz"))  # judged from the JSON alone


def test_the_committed_verdicts_are_recomputed_from_the_committed_runs(committed):
    rows = json.loads((committed / "claims.json").read_text())
    assert [r["key"] for r in rows] == [c[0] for c in CLAIMS], REGENERATE
    again = [c.to_json() for c in evaluate_claims(committed / "runs")]
    for want, got in zip(rows, again, strict=True):
        try:
            assert_json_close(got, want, want["key"])
        except AssertionError as err:
            raise AssertionError(
                f"{want['key']}: claims.json differs from its runs at {err}; " + REGENERATE
            ) from None


def test_the_committed_markdown_is_rendered_from_the_committed_files(committed):
    text = (committed / "REPRODUCTION.md").read_text()
    write_markdown(committed)
    assert (committed / "REPRODUCTION.md").read_text() == text, REGENERATE


def test_the_committed_markdown_states_each_verdict_of_claims_json(committed):
    md = (committed / "REPRODUCTION.md").read_text()
    rows = json.loads((committed / "claims.json").read_text())
    for i, r in enumerate(rows, 1):
        cell = r["reason"].replace("|", "\\|")
        assert f"| **{r['verdict']}**: {cell} |" in md, r["key"]
        assert r["text"].replace("|", "\\|") in md, r["key"]
        assert f"{i}. {r['figure']}, {r['claim']}: {r['depends']}." in md, r["key"]
        for s in r["settings"][1:]:
            assert f"`{s['scenario']}` ({s['setting']}): **{s['verdict']}**" in md, r["key"]


def test_the_committed_calibration_hit_its_target(committed):
    folder = committed / "runs" / "fig05_07_matched"
    mode = json.loads((folder / "reproduce.json").read_text())
    if mode.get("error"):
        pytest.fail(f"fig05_07_matched was not run: {mode['error']}")
    runs = json.loads((folder / "summary.json").read_text())["runs"]
    assert runs
    for r in runs:
        rec = r["controller"]["calibration"]
        assert abs(rec["achieved"] - rec["target"]) <= rec["tolerance"] * rec["target"], r["id"]
        assert rec["on"]["plant"] == "nominal"
        if r["reference"]["target_deg"] == rec["on"]["reference"]["target_deg"]:
            # this run is the calibration run (nominal plant, same reference and timing)
            assert r["metrics"][rec["metric"]] == rec["achieved"], r["id"]


def test_no_committed_claim_is_left_unmeasured_but_the_studies(committed):
    rows = json.loads((committed / "claims.json").read_text())
    for r in rows:
        for s in r["settings"]:
            assert s["verdict"] != NOT_MEASURED, f"{r['key']} / {s['scenario']}: {s['reason']}"

"""Every scenario file under scenarios/ (recursive: files added later are covered too) loads,
runs a short horizon without MuJoCo warnings, is deterministic and stays finite."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fjr_mj.scenario import expand, load_scenario, with_duration
from fjr_mj.sweep import ARRAY_NAMES, run_one

ROOT = Path(__file__).resolve().parents[1] / "scenarios"
FILES = sorted(p for p in ROOT.rglob("*") if p.suffix in (".yaml", ".yml"))
SHORT_S = 0.3
MAX_RUNS = 2  # per file: the first and the last run of a large expansion


def test_there_are_scenario_files():
    assert len(FILES) >= 5


@pytest.mark.parametrize("path", FILES, ids=[str(p.relative_to(ROOT)) for p in FILES])
def test_scenario_file(path):
    scn = load_scenario(path)
    specs = expand(scn)
    assert specs, "no runs"
    short = expand(with_duration(scn, min(SHORT_S, scn.duration_s)))
    picked = short if len(short) <= MAX_RUNS else [short[0], short[-1]]
    for spec in picked:
        a, b = run_one(spec), run_one(spec)
        # Completed = no divergence and no MuJoCo warning (the simulator stops on either).
        assert a.status == "completed", f"{spec.id}: {a.reason}\n{a.traceback or ''}"
        for name in ARRAY_NAMES:
            x, y = getattr(a.result, name), getattr(b.result, name)
            assert np.all(np.isfinite(x)), f"{spec.id}: {name} not finite"
            np.testing.assert_array_equal(x, y, err_msg=f"{spec.id}: {name} not deterministic")
        assert a.metrics == b.metrics

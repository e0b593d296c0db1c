"""fjr-mj bench nlink at toy sizes: the figures hang together (the timings themselves are the
benchmark's business, not a test's)."""

from __future__ import annotations

import pytest

from fjr_mj import bench
from fjr_mj.cli import main


def test_measure_nlink_smoke() -> None:
    r = bench.measure_nlink(
        samples=2, duration_s=0.04, single_duration_s=0.02, repeat=1, cases=(("fl", 2),)
    )
    (row,) = r["rows"]
    assert (row["law"], row["links"]) == ("fl", 2)
    s, m = row["single"], row["monte_carlo"]
    assert s["steps"] == 40  # 0.02 s at 0.5 ms
    assert s["ratio"] == s["closed_s"] / s["bare_s"]
    assert m["failed"] == 0
    assert m["ratio"] == pytest.approx(m["per_step_us"] / m["bare_us"], rel=1e-12)


def test_bench_nlink_is_a_cli_choice(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[bool] = []
    monkeypatch.setattr(bench, "main_nlink", lambda quick=False: seen.append(quick) or 0)
    assert main(["bench", "nlink", "--quick"]) == 0
    assert seen == [True]

"""fjr-mj reproduce: every paper scenario runs (short horizon), every claim row is measured from
the run outputs (finite numbers, no missing keys), a row regenerated from summary.json equals
what was written, the output layout, quick mode, and the verdict rules on hand-made runs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fjr_mj.cli import main
from fjr_mj.report import PNG_MAGIC, RunData, RunSet
from fjr_mj.reproduce import (
    CLAIMS,
    COMPARATOR,
    HOLDS,
    NOT_MEASURED,
    PAPER_SCENARIOS,
    PARTLY,
    PROPOSAL,
    evaluate_claims,
    fmt,
    folder_name,
    quick_scenario,
    reproduce,
)
from fjr_mj.scenario import expand, load_scenario

SHORT_S = 0.3  # the CI horizon of this test: the numbers are not the paper's, the pipeline is

#: Measured keys each claim must report (beyond these, rows may add more).
EXPECTED_KEYS = {
    "fig5_settling": {"settling_s@90", "settling_s@120", "settling_s@180"},
    "fig5_overshoot": {"overshoot_pct_proposal@180", "overshoot_pct_comparator@180"},
    "fig5_lag": {"t90_s_proposal@90", "t90_s_comparator@90", "settling_s_proposal@90",
                 "settling_s_comparator@90"},
    "fig6_error": {"iae_rad_s_proposal@90", "iae_rad_s_comparator@90", "iae_rad_s_proposal@180",
                   "iae_rad_s_comparator@180"},
    "fig7_voltage": {"voltage_tv_V_proposal@180", "voltage_tv_V_comparator@180",
                     "peak_voltage_V_proposal@180", "peak_voltage_V_comparator@180"},
    "fig8_fast": {"impact_recovery_s@60", "impact_recovery_s@90"},
    "fig8_slow": {"impact_recovery_s@60", "impact_recovery_s@90", "impact_recovery_s@180"},
    "fig9_paper": {"paper_max_dev_from_theory_dB", "paper_band_dev_from_theory_dB",
                   "paper_model_extra_poles_in_band", "paper_model_zeros_in_band"},
    "fig9_exact": {"exact_max_dev_from_theory_dB", "exact_model_extra_poles_in_band",
                   "exact_model_zeros_in_band"},
    "fig10_mass": {"runs", "bounded", "settled", "worst_settling_s"},
    "fig11_motor_inertia": {"runs", "bounded", "settled", "worst_settling_s"},
    "fig12_stiffness": {"runs", "bounded", "settled", "worst_settling_s"},
    "mc_tolerances": {"runs", "bounded", "settled", "worst_settling_s"},
}  # fmt: skip


@pytest.fixture(scope="module")
def rep(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro") / "out"
    return reproduce(out, quick=True, quick_s=SHORT_S, workers=2, progress=False)


def test_every_paper_scenario_file_is_listed():
    root = Path(__file__).resolve().parents[1] / "scenarios" / "paper"
    files = sorted(p.stem for p in root.glob("*.yaml"))
    assert files == sorted(folder_name(s) for s in PAPER_SCENARIOS)
    assert {c[3] for c in CLAIMS} <= set(files)


def test_output_layout(rep):
    out = rep.out_dir
    assert (out / "REPRODUCTION.md").is_file() and (out / "claims.json").is_file()
    for s in PAPER_SCENARIOS:
        summary = json.loads((out / "runs" / folder_name(s) / "summary.json").read_text())
        assert summary["runs"], s
        for r in summary["runs"]:
            # Every run of every paper scenario completes at the short horizon (no failure, no
            # divergence) and has its npz.
            assert r["status"] == "completed", f"{s}/{r['id']}: {r['reason']}"
            assert (out / "runs" / folder_name(s) / f"{r['id']}.npz").is_file()
    pngs = sorted((out / "figures").glob("*.png"))
    assert {p.name for p in pngs} >= {
        "fig05_link_angle.png", "fig06_tracking_error.png", "fig07_voltage_180.png",
        "fig08_impacts.png", "fig09_frequency_response.png", "fig10_mass.png",
        "fig11_motor_inertia.png", "fig12_stiffness.png", "monte_carlo_tolerances.png",
    }  # fmt: skip
    for p in pngs:
        assert p.read_bytes()[:8] == PNG_MAGIC and p.stat().st_size > 2000, p
    md = (out / "REPRODUCTION.md").read_text()
    for p in pngs:
        assert f"figures/{p.name}" in md


def test_every_claim_row_is_measured_with_finite_numbers(rep):
    rows = json.loads((rep.out_dir / "claims.json").read_text())
    assert [r["key"] for r in rows] == [c[0] for c in CLAIMS]
    for r in rows:
        assert r["verdict"] != NOT_MEASURED, f"{r['key']}: {r['reason']}"
        assert r["run_ids"], r["key"]
        missing = EXPECTED_KEYS[r["key"]] - set(r["measured"])
        assert not missing, f"{r['key']}: missing {sorted(missing)}"
        for k, v in r["measured"].items():
            assert isinstance(v, float) and math.isfinite(v), f"{r['key']}.{k} = {v!r}"
        assert set(r["lower_bounds"]) <= set(r["measured"])
        assert r["text"] and r["reason"]


def test_a_row_regenerated_from_summary_matches_what_reproduce_wrote(rep):
    # Fig. 7 and Fig. 6 rows straight from summary.json, with no fjr_mj code in between.
    summary = json.loads((rep.out_dir / "runs" / "fig05_07_steps" / "summary.json").read_text())

    def metric(label, target, key):
        def name(r):
            return r["controller"].get("label", r["controller"]["type"])

        (run,) = [
            r
            for r in summary["runs"]
            if name(r) == label and r["reference"]["target_deg"] == [target]
        ]
        return run["id"], run["metrics"][key]

    rows = {r["key"]: r for r in json.loads((rep.out_dir / "claims.json").read_text())}
    md = (rep.out_dir / "REPRODUCTION.md").read_text()
    v7 = rows["fig7_voltage"]
    for who, label in (("proposal", PROPOSAL), ("comparator", COMPARATOR)):
        for key, name in (("voltage_tv_V", "voltage_tv_V"), ("peak_voltage_V", "peak_voltage_V")):
            rid, value = metric(label, 180.0, key)
            assert v7["measured"][f"{name}_{who}@180"] == value
            assert rid in v7["run_ids"] and f"`{rid}`" in md
            assert fmt(value) in v7["text"]
    v6 = rows["fig6_error"]
    for who, label in (("proposal", PROPOSAL), ("comparator", COMPARATOR)):
        for tg in (90.0, 180.0):
            _, value = metric(label, tg, "iae_rad_s")
            assert v6["measured"][f"iae_rad_s_{who}@{tg:g}"] == value
    assert v7["text"].replace("|", "\\|") in md and v6["text"] in md
    # Re-evaluating the written folders gives the same rows (nothing but the files is used).
    again = [c.to_json() for c in evaluate_claims(rep.out_dir / "runs")]
    assert again == list(rows.values())


def test_quick_scenario_keeps_the_impact_and_caps_monte_carlo():
    scn = quick_scenario(load_scenario("paper/fig08_impacts"), horizon_s=1.0)
    assert scn.duration_s == 1.0
    assert [d.at_s for d in scn.disturbances] == [0.5]
    mc = quick_scenario(load_scenario("paper/monte_carlo_tolerances"), mc_samples=2)
    assert mc.monte_carlo is not None and mc.monte_carlo.samples == 2
    assert len(expand(mc)) == 2 * 2 * len(mc.controllers)


def test_cli_reproduce_only_one_scenario(tmp_path, capsys):
    out = tmp_path / "r"
    rc = main(["reproduce", "--out", str(out), "--quick", "--workers", "1", "--quiet",
               "--only", "paper/fig09_frequency_response"])  # fmt: skip
    assert rc == 0
    rows = {r["key"]: r for r in json.loads((out / "claims.json").read_text())}
    assert rows["fig9_paper"]["verdict"] != NOT_MEASURED
    assert rows["fig5_settling"]["verdict"] == NOT_MEASURED
    assert "no such folder" in rows["fig5_settling"]["reason"]
    assert (out / "figures" / "fig09_frequency_response.png").is_file()
    assert main(["reproduce", "--out", str(out), "--workers", "0"]) == 2


# --------------------------------------------------------------------------------------------
# The verdict rules on hand-made run sets
# --------------------------------------------------------------------------------------------


def _run(label, target, metrics, status="completed"):
    t = np.linspace(0, 8, 9)
    arrays = {k: np.zeros((t.size, 1)) for k in ("q_link", "q_ref", "voltage")}
    arrays["t"] = t
    return RunData(
        id=f"{label}-{target:g}", controller=label, controller_type=label, settings={},
        reference={"type": "step", "target_deg": [target]}, overrides={}, status=status,
        reason=None, metrics=metrics, mc_sample=None, arrays=arrays, meta={},
    )  # fmt: skip


def _claim(key):
    return next(c[4] for c in CLAIMS if c[0] == key)


@pytest.mark.parametrize(
    ("proposal", "comparator", "verdict"),
    [(1.0, 12.0, HOLDS), (1.0, 3.0, PARTLY), (4.0, 3.0, "DOES NOT HOLD")],
)
def test_overshoot_verdict(proposal, comparator, verdict):
    rs = RunSet("x", Path("."), (
        _run(PROPOSAL, 180.0, {"overshoot_pct": proposal}),
        _run(COMPARATOR, 180.0, {"overshoot_pct": comparator}),
    ))  # fmt: skip
    m, _, v, _ = _claim("fig5_overshoot")(rs)
    assert v == verdict
    assert m.values == {"overshoot_pct_proposal@180": proposal,
                        "overshoot_pct_comparator@180": comparator}  # fmt: skip


def test_settling_verdict_marks_a_run_that_never_settled_as_a_lower_bound():
    rs = RunSet("x", Path("."), (
        _run(PROPOSAL, 90.0, {"settling_time_s": 2.0}),
        _run(PROPOSAL, 120.0, {"settling_time_s": 3.0}),
        _run(PROPOSAL, 180.0, {"settling_time_s": None}),
    ))  # fmt: skip
    m, text, v, _ = _claim("fig5_settling")(rs)
    assert v == PARTLY and "180°" in _
    assert m.values["settling_s@180"] == 8.0 and m.lower == ["settling_s@180"]
    assert "> 8 s" in text


def test_robustness_verdict_fails_on_a_diverged_run():
    rs = RunSet("x", Path("."), (
        _run(PROPOSAL, 90.0, {"settling_time_s": 2.0, "steady_state_error_deg": 0.1,
                              "overshoot_pct": 1.0}),
        _run(PROPOSAL, 160.0, {"settling_time_s": None, "steady_state_error_deg": None,
                               "overshoot_pct": 0.0}, status="diverged"),
    ))  # fmt: skip
    m, _, v, reason = _claim("fig10_mass")(rs)
    assert v == "DOES NOT HOLD" and "diverged" in reason
    assert m.values["bounded"] == 1.0 and m.values["runs"] == 2.0


@pytest.mark.slow
def test_full_horizon_steps_and_frequency_response(tmp_path):
    # The full-length Fig. 5-7 and Fig. 9 scenarios (17 runs, ~20 s on 2 cores): the verdicts
    # measured when this test was written (fjr-mj reproduce, paper_sec6, hinf.py defaults).
    rep = reproduce(
        tmp_path / "full",
        scenarios=["paper/fig05_07_steps", "paper/fig09_frequency_response"],
        workers=2,
        progress=False,
    )
    rows = {c.key: c for c in rep.claims}
    assert rows["fig5_settling"].verdict == HOLDS
    assert rows["fig9_paper"].verdict == HOLDS
    assert rows["fig9_exact"].verdict == PARTLY
    # Fig. 9: the measurement agrees with the python-control linearisation of the same loop
    # (the multisine is 0.5° per component, so nonlinearity stays small): within 0.5 dB for the
    # exact loop; the paper loop's fast pole (~30 Hz) and the held voltage leave ~3-4 dB at 3 Hz.
    assert rows["fig9_exact"].measured["exact_measured_vs_model_dB"] < 0.5
    assert rows["fig9_paper"].measured["paper_measured_vs_model_dB"] < 6.0

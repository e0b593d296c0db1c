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
    FAILS,
    FRF_LABELS,
    FRONT_SCENARIOS,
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
    "fig5_lag": {"t50_s_proposal@90", "t50_s_comparator@90", "t90_s_proposal@90",
                 "t90_s_comparator@90", "settling_s_proposal@90", "settling_s_comparator@90"},
    "fig6_error": {"iae_rad_s_proposal@90", "iae_rad_s_comparator@90", "iae_rad_s_proposal@180",
                   "iae_rad_s_comparator@180"},
    "fig7_voltage": {"voltage_tv_V_proposal@180", "voltage_tv_V_comparator@180",
                     "peak_voltage_V_proposal@180", "peak_voltage_V_comparator@180"},
    "fig8_fast": {"impact_recovery_s@60", "impact_recovery_s@90", "pre_impact_error_deg@60",
                  "pre_impact_error_deg@90"},
    "fig8_slow": {"impact_recovery_s@60", "impact_recovery_s@90", "impact_recovery_s@180"},
    "fig9_paper": {"paper_max_dev_from_theory_dB", "paper_band_dev_from_theory_dB",
                   "paper_model_extra_poles_in_band", "paper_model_zeros_in_band",
                   "paper_model_designed_poles_kept", "paper_fit_from_s"},
    "fig9_exact": {"exact_max_dev_from_theory_dB", "exact_model_extra_poles_in_band",
                   "exact_model_zeros_in_band"},
    "fig10_mass": {"runs", "bounded", "settled", "worst_settling_s"},
    "fig11_motor_inertia": {"runs", "bounded", "settled", "worst_settling_s"},
    "fig12_stiffness": {"runs", "bounded", "settled", "worst_settling_s"},
    "mc_tolerances": {"runs", "bounded", "settled", "worst_settling_s"},
    "load_removed": {"load_Nm", "residual_max_deg_fl_hinf@90", "residual_rate_deg_s_fl_hinf@90"},
}  # fmt: skip


@pytest.fixture(scope="module")
def rep(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro") / "out"
    return reproduce(out, quick=True, quick_s=SHORT_S, workers=2, progress=False)


def test_every_paper_scenario_file_is_listed():
    root = Path(__file__).resolve().parents[1] / "scenarios" / "paper"
    files = sorted(p.stem for p in root.glob("*.yaml"))
    assert files == sorted(folder_name(s) for s in PAPER_SCENARIOS + FRONT_SCENARIOS)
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


#: Claims whose events lie beyond the CI horizon: NOT MEASURED there, and saying why.
BEYOND_SHORT_HORIZON = {"fig5_lag": "within the run"}


def test_every_claim_row_is_measured_with_finite_numbers(rep):
    rows = json.loads((rep.out_dir / "claims.json").read_text())
    assert [r["key"] for r in rows] == [c[0] for c in CLAIMS]
    for r in rows:
        for s in r["settings"]:
            # every setting's scenario ran (the calibration of fig05_07_matched included)
            assert "not run" not in s["reason"], f"{r['key']} / {s['scenario']}: {s['reason']}"
        if r["key"] in BEYOND_SHORT_HORIZON and r["verdict"] == NOT_MEASURED:
            assert BEYOND_SHORT_HORIZON[r["key"]] in r["reason"], r["reason"]
            continue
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


def test_markdown_tables_are_read_from_the_runs(rep):
    """REPRODUCTION.md's verdict count, baseline rows and robustness rows, rebuilt here from
    claims.json and summary.json alone."""
    md = (rep.out_dir / "REPRODUCTION.md").read_text()
    rows = json.loads((rep.out_dir / "claims.json").read_text())
    n = {v: sum(r["verdict"] == v for r in rows) for v in (HOLDS, PARTLY, FAILS, NOT_MEASURED)}
    assert (f"Verdicts: {n[HOLDS]} HOLDS, {n[PARTLY]} PARTLY, {n[FAILS]} DOES NOT HOLD, "
            f"{n[NOT_MEASURED]} NOT MEASURED.") in md  # fmt: skip
    cols = ("settling_time_s", "overshoot_pct", "steady_state_error_deg", "iae_rad_s",
            "peak_voltage_V", "voltage_tv_V")  # fmt: skip
    summary = json.loads((rep.out_dir / "runs" / "fig05_07_steps" / "summary.json").read_text())
    for r in summary["runs"]:
        label = r["controller"].get("label", r["controller"]["type"])
        (tg,) = r["reference"]["target_deg"]
        cells = ["–" if r["metrics"].get(k) is None else fmt(r["metrics"][k]) for k in cols]
        assert f"| {label} | {tg:g}° | {r['status']} | " + " | ".join(cells) + " |" in md, r["id"]
    for folder in ("fig10_mass", "monte_carlo_tolerances"):
        summary = json.loads((rep.out_dir / "runs" / folder / "summary.json").read_text())
        by: dict[str, list] = {}
        for r in summary["runs"]:
            by.setdefault(r["controller"].get("label", r["controller"]["type"]), []).append(r)
        for label, runs in by.items():
            ok = [r for r in runs if r["status"] == "completed"]
            st = [r for r in ok if r["metrics"].get("settling_time_s") is not None]
            assert f"| {label} | {len(ok)}/{len(runs)} | {len(st)}/{len(runs)} | " in md, label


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
    # The linearised loops' poles and zeros do not depend on the (quick) horizon. Both have
    # the zero of q/y_d = 1 + (D/K) s at K/D (test_linear.py); the exact loop has no pole
    # besides the designed four (so it cannot be DOES NOT HOLD), the paper loop has some in
    # 0.2-0.6 Hz (measured 0.27 and 0.32 Hz at 90°).
    kd_hz = 3.33 / 1.2 / (2 * math.pi)
    for mode in ("paper", "exact"):
        got = rows[f"fig9_{mode}"]["measured"]
        assert got[f"{mode}_model_zeros_in_band"] == 1.0
        np.testing.assert_allclose(got[f"{mode}_model_zero1_Hz"], kd_hz, rtol=1e-6)
    assert rows["fig9_exact"]["measured"]["exact_model_extra_poles_in_band"] == 0.0
    assert rows["fig9_exact"]["verdict"] in (HOLDS, PARTLY)
    assert rows["fig9_paper"]["measured"]["paper_model_extra_poles_in_band"] >= 1.0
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
    [
        (1.0, 12.0, HOLDS),  # high and 11 points above
        (8.0, 12.0, PARTLY),  # high, but within 5 points of the proposal's
        (1.0, 7.0, PARTLY),  # 6 points above, but not high
        (1.9, 3.16, FAILS),  # the paper's Fig. 5 as measured: neither
        (4.0, 3.0, FAILS),
    ],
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


def _response_run(
    label,
    target,
    *,
    tau,
    metrics=None,
    impacts=(),
    voltage=None,
    t_end=12.0,
    delay=0.0,
    pre_error_deg=0.0,
):
    """A first-order step response q = target (1 − e^{−(t − delay)/τ}), or, with impacts, q at
    the target (``pre_error_deg`` below it) knocked 5° off at the first impact and back as
    5° e^{−(t − at)/τ}."""
    t = np.arange(0.0, t_end, 1e-3)
    tgt = math.radians(target)
    if impacts:
        at = impacts[0]["at_s"]
        before = tgt - math.radians(pre_error_deg)
        q = np.where(t < at, before, tgt - math.radians(5.0) * np.exp(-(t - at) / tau))
    else:
        q = tgt * (1.0 - np.exp(-np.clip(t - delay, 0.0, None) / tau))
    v = np.zeros_like(t) if voltage is None else voltage(t)
    arrays = {"t": t, "q_link": q[:, None], "q_ref": np.full((t.size, 1), tgt),
              "voltage": v[:, None]}  # fmt: skip
    return RunData(
        id=f"{label}-{target:g}", controller=label, controller_type=label, settings={},
        reference={"type": "step", "target_deg": [target]}, overrides={}, status="completed",
        reason=None, metrics=dict(metrics or {}), mc_sample=None, arrays=arrays,
        meta={"disturbances": [dict(d) for d in impacts]},
    )  # fmt: skip


@pytest.mark.parametrize(
    ("tau_c", "delay_c", "settle_c", "verdict", "why"),
    [
        # the proposal: τ = 0.5 s, t50 = 0.347 s, t90 = 1.151 s
        (1.0, 0.0, 3.0, HOLDS, "reaches 50 % and 90 % of the step later"),
        (0.55, 0.0, 3.0, PARTLY, "reaches 90 % later, but 50 % no later"),  # +0.03 / +0.12 s
        (0.35, 0.2, 3.0, FAILS, "reaches 90 % of the step first (it is later to 50 % only)"),
        (0.25, 0.0, 3.0, FAILS, "settles later through its overshoot and tail, not a delay"),
        (0.25, 0.0, 1.5, FAILS, "no delay: the comparator reaches 90 % of the step first"),
    ],
)
def test_lag_verdict(tau_c, delay_c, settle_c, verdict, why):
    rs = RunSet("x", Path("."), (
        _response_run(PROPOSAL, 90.0, tau=0.5, metrics={"settling_time_s": 2.0}),
        _response_run(COMPARATOR, 90.0, tau=tau_c, delay=delay_c,
                      metrics={"settling_time_s": settle_c}),
    ))  # fmt: skip
    m, _, v, reason = _claim("fig5_lag")(rs)
    assert v == verdict and why in reason
    # 90 % of a first-order step at τ ln 10 (+ delay); linear interpolation on the 1 ms grid of
    # an exponential: error ≲ (1 ms)² / (8 τ²) relative.
    np.testing.assert_allclose(m.values["t90_s_proposal@90"], 0.5 * math.log(10), rtol=1e-5)
    np.testing.assert_allclose(m.values["t50_s_proposal@90"], 0.5 * math.log(2), rtol=1e-5)
    np.testing.assert_allclose(m.values["t90_s_comparator@90"],
                               delay_c + tau_c * math.log(10), rtol=1e-4)  # fmt: skip
    assert m.values["settling_s_comparator@90"] == settle_c


def test_lag_is_not_measured_when_neither_reaches_the_step():
    import fjr_mj.reproduce as rp

    rs = RunSet("x", Path("."), (
        _response_run(PROPOSAL, 90.0, tau=50.0, metrics={"settling_time_s": None}),
        _response_run(COMPARATOR, 90.0, tau=60.0, metrics={"settling_time_s": None}),
    ))  # fmt: skip
    with pytest.raises(rp._Missing, match="within the run"):
        _claim("fig5_lag")(rs)


@pytest.mark.parametrize(
    ("iae", "verdict"),
    [
        ({(PROPOSAL, 180): 1.0, (COMPARATOR, 180): 2.0, (PROPOSAL, 90): 2.0,
          (COMPARATOR, 90): 1.0}, HOLDS),
        ({(PROPOSAL, 180): 1.0, (COMPARATOR, 180): 2.0, (PROPOSAL, 90): 1.0,
          (COMPARATOR, 90): 2.0}, PARTLY),
        ({(PROPOSAL, 180): 2.0, (COMPARATOR, 180): 1.0, (PROPOSAL, 90): 2.0,
          (COMPARATOR, 90): 1.0}, PARTLY),
        ({(PROPOSAL, 180): 2.0, (COMPARATOR, 180): 1.0, (PROPOSAL, 90): 1.0,
          (COMPARATOR, 90): 2.0}, FAILS),
    ],
)  # fmt: skip
def test_tracking_error_verdict(iae, verdict):
    rs = RunSet("x", Path("."), tuple(
        _run(who, float(tg), {"iae_rad_s": v}) for (who, tg), v in iae.items()
    ))  # fmt: skip
    m, _, v, _ = _claim("fig6_error")(rs)
    assert v == verdict
    for (who, tg), val in iae.items():
        name = "proposal" if who == PROPOSAL else "comparator"
        assert m.values[f"iae_rad_s_{name}@{tg}"] == val


@pytest.mark.parametrize(
    ("tv_c", "peak_c", "verdict"),
    [(50.0, 30.0, HOLDS), (50.0, 10.0, PARTLY), (5.0, 30.0, PARTLY), (5.0, 10.0, FAILS),
     (50.0, 20.9, PARTLY), (5.0, 20.9, FAILS), (20.5, 30.0, PARTLY)],  # within 5 %: equal
)  # fmt: skip
def test_voltage_verdict(tv_c, peak_c, verdict):
    # The comparator's voltage 10 sin(2π t) over 2 s turns 4 times; the proposal's ramp never.
    rs = RunSet("x", Path("."), (
        _response_run(PROPOSAL, 180.0, tau=0.5, t_end=2.0, voltage=lambda t: 3.0 * t,
                      metrics={"voltage_tv_V": 20.0, "peak_voltage_V": 20.0}),
        _response_run(COMPARATOR, 180.0, tau=0.5, t_end=2.0,
                      voltage=lambda t: 10.0 * np.sin(2 * np.pi * t),
                      metrics={"voltage_tv_V": tv_c, "peak_voltage_V": peak_c}),
    ))  # fmt: skip
    m, _, v, _ = _claim("fig7_voltage")(rs)
    assert v == verdict
    assert m.values["voltage_tv_V_comparator@180"] == tv_c
    assert m.values["peak_voltage_V_comparator@180"] == peak_c
    assert m.values["voltage_turns_comparator@180"] == 4.0
    assert m.values["voltage_turns_proposal@180"] == 0.0


_IMPACT = ({"type": "impact", "link": 1, "at_s": 1.0, "torque_Nm": 3.0, "duration_s": 0.05},)


def _impact_set(recovery_s: dict[float, float]) -> RunSet:
    # 5° off, back as e^{−t/τ}: inside the 1° band after τ ln 5 = the wanted recovery time.
    return RunSet("x", Path("."), tuple(
        _response_run(PROPOSAL, tg, tau=rec / math.log(5.0), impacts=_IMPACT)
        for tg, rec in recovery_s.items()
    ))  # fmt: skip


@pytest.mark.parametrize(
    ("rec", "verdict"),
    [({60.0: 2.0, 90.0: 3.0}, HOLDS), ({60.0: 2.0, 90.0: 7.0}, PARTLY),
     ({60.0: 6.0, 90.0: 7.0}, FAILS)],
)  # fmt: skip
def test_impact_fast_verdict(rec, verdict):
    m, _, v, _ = _claim("fig8_fast")(_impact_set(rec))
    assert v == verdict
    for tg, want in rec.items():
        # The first 1 ms sample back inside the band.
        assert 0.0 <= m.values[f"impact_recovery_s@{tg:g}"] - want < 1.01e-3
        np.testing.assert_allclose(m.values[f"impact_peak_deviation_deg@{tg:g}"], 5.0, rtol=1e-9)


@pytest.mark.parametrize(
    ("rec", "verdict"),
    [({60.0: 2.0, 90.0: 3.0, 180.0: 7.0}, HOLDS), ({60.0: 2.0, 90.0: 3.0, 180.0: 4.0}, PARTLY),
     ({60.0: 3.0, 90.0: 4.0, 180.0: 2.0}, FAILS)],
)  # fmt: skip
def test_impact_slow_verdict(rec, verdict):
    m, _, v, _ = _claim("fig8_slow")(_impact_set(rec))
    assert v == verdict
    assert 0.0 <= m.values["impact_recovery_s@180"] - rec[180.0] < 1.01e-3
    assert m.values["pre_impact_error_deg@180"] == 0.0


def test_impact_on_a_loop_that_has_not_settled_is_not_measured():
    import fjr_mj.reproduce as rp

    rs = RunSet("x", Path("."), tuple(
        _response_run(PROPOSAL, tg, tau=0.5, impacts=_IMPACT, pre_error_deg=err)
        for tg, err in ((60.0, 0.0), (90.0, 1.7))
    ))  # fmt: skip
    with pytest.raises(rp._Missing, match="had not settled"):
        _claim("fig8_fast")(rs)


def test_robustness_verdict_holds_and_partly():
    ok = {"settling_time_s": 2.0, "steady_state_error_deg": 0.1, "overshoot_pct": 1.0,
          "settled": True, "residual_max_deg": 0.05, "residual_rate_deg_s": 0.01}
    # outside the band at the end: one whose error no longer moves (a steady error), one whose
    # error still moves at 1.5 deg/s (still converging: never called a steady error)
    steady = {"settling_time_s": None, "steady_state_error_deg": 3.0, "overshoot_pct": 0.0,
              "settled": False, "residual_max_deg": 3.0, "residual_rate_deg_s": 0.01}
    moving = {"settling_time_s": None, "steady_state_error_deg": 2.0, "overshoot_pct": 0.0,
              "settled": False, "residual_max_deg": 2.5, "residual_rate_deg_s": 1.5}
    m, _, v, _ = _claim("fig10_mass")(RunSet("x", Path("."), (
        _run(PROPOSAL, 90.0, ok), _run(PROPOSAL, 160.0, ok),
    )))  # fmt: skip
    assert v == HOLDS and m.values["settled"] == 2.0 and m.values["worst_settling_s"] == 2.0
    m, text, v, reason = _claim("fig10_mass")(RunSet("x", Path("."), (
        _run(PROPOSAL, 90.0, ok), _run(PROPOSAL, 160.0, steady), _run(PROPOSAL, 120.0, moving),
    )))  # fmt: skip
    assert v == PARTLY and m.values["bounded"] == 3.0 and m.values["settled"] == 1.0
    assert m.values["steady_error"] == 1.0 and m.values["still_moving"] == 1.0
    assert m.values["worst_steady_error_deg"] == 3.0
    assert m.values["worst_residual_rate_deg_s"] == 1.5 and "worst_settling_s" in m.lower
    assert "1 still moving at the end" in text and "1 hold a steady error, up to 3°" in text
    # 1 of 3 settled: the exact binomial interval is 0.84 % to 90.6 % (beta quantiles)
    assert "1/3 (95 % CI 1–91 %)" in text
    assert "1 run(s) still converge" in reason and "1 keep a steady error" in reason


# Fig. 9: gains of (s + 6)^4 and its response, written out here (independent of report.py).
_GAINS = [1296.0, 864.0, 216.0, 24.0]
_FREQS = [0.1, 0.3, 0.5, 1.0]


def _chain(f):
    s = 2j * np.pi * np.asarray(f, dtype=float)
    return 6.0**4 / (s + 6.0) ** 4


def _multisine_run(label: str, gain_db: float) -> RunData:
    """q_ref a multisine, q_link its image through the 4-pole chain times 10^(gain_db/20)."""
    t = np.arange(0.0, 22.0, 0.01)  # window [2 s, 22 s): two whole periods of 0.1 Hz
    h = _chain(_FREQS) * 10 ** (gain_db / 20)
    ph = np.array([0.1, 0.7, 2.0, 1.3])
    w = 2 * np.pi * np.outer(t, _FREQS)
    u = 0.01 * np.sin(w + ph).sum(axis=1)
    y = 0.01 * (np.abs(h) * np.sin(w + ph + np.angle(h))).sum(axis=1)
    arrays = {"t": t, "q_link": (1.0 + y)[:, None], "q_ref": (1.0 + u)[:, None],
              "voltage": np.zeros((t.size, 1))}  # fmt: skip
    return RunData(
        id=f"{label}-ms", controller=label, controller_type="fl", settings={},
        reference={"type": "multisine", "frequencies_hz": _FREQS}, overrides={},
        status="completed", reason=None, metrics={}, mc_sample=None, arrays=arrays,
        meta={"controller": {"gains": _GAINS}},
    )  # fmt: skip


_DESIGNED = [-6.0 + 0j] * 4


@pytest.mark.parametrize(
    ("mode", "gain_db", "poles", "zeros", "verdict"),
    [
        ("exact", 0.0, _DESIGNED, [], HOLDS),
        ("exact", 2.0, _DESIGNED, [-3.33 / 1.2 + 0j], PARTLY),
        ("exact", 0.0, [*_DESIGNED, -2.0 + 0j], [], FAILS),
        ("paper", 2.0, [*_DESIGNED, -2.0 + 0j], [], HOLDS),
        # poles in the band, but none of the designed four kept (the paper loop as measured)
        (
            "paper",
            2.0,
            [-1.7 + 0j, -0.87 + 1.82j, -0.87 - 1.82j, -189.0 + 0j],
            [-3.33 / 1.2 + 0j],
            PARTLY,
        ),
        ("paper", 2.0, _DESIGNED, [], PARTLY),
        ("paper", 0.0, _DESIGNED, [-3.33 / 1.2 + 0j], PARTLY),
        ("paper", 0.0, _DESIGNED, [], FAILS),
    ],
)
def test_frequency_response_verdict(monkeypatch, mode, gain_db, poles, zeros, verdict):
    """Fig. 9's rules with the linearised loop's poles/zeros given (monkeypatched): a pole at
    −2 rad/s is 0.32 Hz, inside the 0.2–0.6 Hz band; the designed −6 rad/s (0.95 Hz) is not."""
    import fjr_mj.reproduce as rp

    monkeypatch.setattr(rp, "linear_model_response", lambda run, f: _chain(f))
    monkeypatch.setattr(rp, "poles_zeros_hz", lambda run: {"poles": poles, "zeros": zeros})
    label = FRF_LABELS[mode]
    m, _, v, _ = _claim(f"fig9_{mode}")(RunSet("x", Path("."), (_multisine_run(label, gain_db),)))
    assert v == verdict
    # Least squares over whole periods recovers the gain to round-off.
    np.testing.assert_allclose(m.values[f"{mode}_max_dev_from_theory_dB"], gain_db, atol=1e-6)
    np.testing.assert_allclose(m.values[f"{mode}_measured_vs_model_dB"], gain_db, atol=1e-6)
    n_extra = sum(1 for p in poles if abs(p + 6.0) > 1e-9 and 0.2 <= abs(p) / (2 * np.pi) <= 0.6)
    assert m.values[f"{mode}_model_extra_poles_in_band"] == n_extra
    kept = sum(1 for p in poles if abs(p + 6.0) <= 0.02 * 6.0)
    assert m.values[f"{mode}_model_designed_poles_kept"] == kept


@pytest.mark.slow
def test_full_horizon_steps_and_frequency_response(tmp_path):
    # The full-length Fig. 5-7 and Fig. 9 scenarios (17 runs, ~25 s on 2 cores): the verdicts
    # measured when this test was written (fjr-mj reproduce, paper_sec6, hinf.py defaults).
    rep = reproduce(
        tmp_path / "full",
        scenarios=["paper/fig05_07_steps", "paper/fig09_frequency_response"],
        workers=2,
        progress=False,
    )
    rows = {c.key: c for c in rep.claims}
    assert rows["fig5_settling"].verdict == HOLDS
    # the paper loop has the poles near 0.3 Hz and the zero at K/D, but none of the designed four
    assert rows["fig9_paper"].verdict == PARTLY
    assert rows["fig9_paper"].measured["paper_model_designed_poles_kept"] == 0.0
    assert rows["fig9_exact"].verdict == PARTLY
    # Fig. 9: fitted from 8 s, the measurement agrees with the python-control linearisation of
    # the same loop (the multisine is 0.5° per component, so nonlinearity stays small) to 0.1 dB
    # for both loops; fitted from 2 s the paper loop's slow poles are still ringing.
    assert rows["fig9_exact"].measured["exact_measured_vs_model_dB"] < 0.1
    assert rows["fig9_paper"].measured["paper_measured_vs_model_dB"] < 0.1
    assert rows["fig9_paper"].measured["paper_measured_vs_model_dB_fit_from_2s"] > 0.5


def test_robustness_table_counts_diverged_and_unsettled_runs():
    from fjr_mj.reproduce import _robust_table

    ok = {"settling_time_s": 2.0, "steady_state_error_deg": 0.1, "overshoot_pct": 1.5}
    rs = RunSet("x", Path("."), (
        _run(PROPOSAL, 90.0, ok),
        _run(PROPOSAL, 160.0, {"settling_time_s": None, "steady_state_error_deg": None,
                               "overshoot_pct": None}, status="diverged"),
        _run(COMPARATOR, 90.0, ok),
    ))  # fmt: skip
    lines = _robust_table(rs)
    # 1 of 2 bounded and settled; the worst settling is then a lower bound, the run's 8 s.
    assert f"| {PROPOSAL} | 1/2 | 1/2 | > 8 | 0.1 | 1.5 |" in lines
    assert f"| {COMPARATOR} | 1/1 | 1/1 | 2 | 0.1 | 1.5 |" in lines

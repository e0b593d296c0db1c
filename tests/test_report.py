"""fjr-mj report: PNG figures from a run folder, diverged/failed runs, bad folders; and the
analyses behind the figures against references derived by hand."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fjr_mj.cli import main
from fjr_mj.report import (
    PNG_MAGIC,
    ReportError,
    RunData,
    chain_theory,
    figure,
    figure_kinds,
    frequency_response,
    impact_recovery,
    load_runs,
    time_to_fraction,
    write_report,
)

STEPS = """\
name: tiny_steps
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: pd, kp: 80, kd: 15}
  - {type: pd, label: soft, kp: 40, kd: 10}
reference: {type: step, target_deg: [30, 60]}
duration_s: 0.3
"""

SWEEP = """\
name: tiny_sweep
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: 30}
duration_s: 0.2
sweep: {scale: {link.mass: [0.5, 1.5]}}
"""

MULTISINE = """\
name: tiny_multisine
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl, linearization: exact, feedforward: false}
initial: {q_link_deg: 90}
reference: {type: multisine, offset_deg: 90, amplitude_deg: 0.5, frequencies_hz: [1, 2, 4]}
duration_s: 1.0
"""

IMPACT = """\
name: tiny_impact
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: 30}
disturbances:
  - {type: impact, link: 1, at_s: 0.1, torque_Nm: 3.0, duration_s: 0.02}
duration_s: 0.3
"""


def _run_folder(tmp_path: Path, text: str, name: str) -> Path:
    scn = tmp_path / f"{name}.yaml"
    scn.write_text(text)
    out = tmp_path / name
    assert main(["run", str(scn), "--out", str(out), "--workers", "1", "--no-recording",
                 "--quiet"]) == 0  # fmt: skip
    return out


def _assert_png(path: Path) -> None:
    assert path.is_file(), path
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, f"{path}: not a PNG"
    assert len(data) > 2000, f"{path}: suspiciously small ({len(data)} bytes)"


@pytest.fixture(scope="module")
def steps_dir(tmp_path_factory) -> Path:
    return _run_folder(tmp_path_factory.mktemp("report"), STEPS, "tiny_steps")


def test_report_writes_the_step_figures(steps_dir, tmp_path, capsys):
    figs = tmp_path / "figs"
    assert main(["report", str(steps_dir), "--out", str(figs)]) == 0
    printed = capsys.readouterr().out.split()
    names = sorted(p.name for p in figs.iterdir())
    assert names == [
        "tiny_steps_link_angle.png",
        "tiny_steps_tracking_error.png",
        "tiny_steps_voltage.png",
    ]
    for n in names:
        _assert_png(figs / n)
        assert str(figs / n) in printed


def test_report_default_folder_is_dir_figures(steps_dir):
    paths = write_report(steps_dir)
    assert paths and all(p.parent == steps_dir / "figures" for p in paths)


def test_report_on_a_folder_without_summary_exits_2(tmp_path, capsys):
    (tmp_path / "stray.npz").write_bytes(b"")
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no summary.json" in err and str(tmp_path) in err
    assert "Traceback" not in err
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "no such folder" in capsys.readouterr().err


def test_report_on_a_broken_summary_exits_2(tmp_path, capsys):
    (tmp_path / "summary.json").write_text("{not json")
    assert main(["report", str(tmp_path)]) == 2
    assert "summary.json" in capsys.readouterr().err


def test_report_handles_diverged_truncated_and_failed_runs(steps_dir, tmp_path, capsys):
    # Copy the folder; make run 0 'diverged' (arrays truncated, NaN tail), run 1 'failed' (no npz).
    work = tmp_path / "broken"
    work.mkdir()
    summary = json.loads((steps_dir / "summary.json").read_text())
    ids = [r["id"] for r in summary["runs"]]
    for rid in ids[2:]:
        (work / f"{rid}.npz").write_bytes((steps_dir / f"{rid}.npz").read_bytes())
    with np.load(steps_dir / f"{ids[0]}.npz") as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    keep = 120
    for k in arrays:
        if k != "meta":
            arrays[k] = arrays[k][:keep].astype(float)
    arrays["q_link"][-5:] = np.nan
    np.savez(work / f"{ids[0]}.npz", **arrays)
    summary["runs"][0].update(status="diverged", reason="state out of bounds")
    summary["runs"][1].update(status="failed", reason="RuntimeError: boom", metrics=None)
    (work / "summary.json").write_text(json.dumps(summary))

    rs = load_runs(work)
    assert rs.runs[0].series("q_link").size == keep - 5  # drawn up to the first NaN
    assert rs.runs[1].arrays is None
    assert main(["report", str(work)]) == 0
    err = capsys.readouterr().err
    assert f"{ids[0]}: diverged" in err and f"{ids[1]}: no npz (failed" in err
    for p in (work / "figures").iterdir():
        _assert_png(p)


def test_report_sweep_impact_and_bode_kinds(tmp_path):
    sweep = _run_folder(tmp_path, SWEEP, "tiny_sweep")
    impact = _run_folder(tmp_path, IMPACT, "tiny_impact")
    multi = _run_folder(tmp_path, MULTISINE, "tiny_multisine")
    assert figure_kinds(load_runs(sweep)) == ["sweep"]
    assert figure_kinds(load_runs(impact)) == ["impacts", "voltage"]
    assert figure_kinds(load_runs(multi)) == ["bode"]
    for d in (sweep, impact, multi):
        paths = write_report(d, tmp_path / "figs")
        assert paths
        for p in paths:
            _assert_png(p)
    rs = load_runs(sweep)
    assert [rs.sweep_label(r) for r in rs.runs] == ["link.mass x0.5", "link.mass x1.5"]


# --------------------------------------------------------------------------------------------
# Analyses against hand-derived references
# --------------------------------------------------------------------------------------------


def _synthetic(t, q, ref, reference, *, impacts=(), status="completed") -> RunData:
    col = lambda a: np.asarray(a, dtype=float).reshape(-1, 1)  # noqa: E731
    arrays = {"t": np.asarray(t, float), "q_link": col(q), "q_ref": col(ref),
              "voltage": col(np.zeros_like(t))}  # fmt: skip
    return RunData(
        id="synthetic", controller="x", controller_type="x", settings={}, reference=reference,
        overrides={}, status=status, reason=None, metrics={}, mc_sample=None, arrays=arrays,
        meta={"disturbances": [dict(d) for d in impacts]},
    )  # fmt: skip


def test_frequency_response_recovers_a_known_complex_gain():
    # y = Σ |H_k| a sin(ω_k t + φ_k + ∠H_k): the fit must return H_k (exact up to round-off on
    # whole periods: 1e-9).
    f = np.array([0.5, 1.0, 2.5])
    h = np.array([0.9 * np.exp(-0.3j), 0.5 * np.exp(-1.2j), 0.1 * np.exp(-2.8j)])
    t = np.arange(0, 6.0, 1e-3)
    u = 0.01 * np.sum(np.sin(2 * np.pi * np.outer(t, f) + [0.1, 0.7, 2.0]), axis=1)
    y = 0.01 * np.sum(
        np.abs(h) * np.sin(2 * np.pi * np.outer(t, f) + [0.1, 0.7, 2.0] + np.angle(h)), axis=1
    )
    run = _synthetic(t, 1.0 + y, 1.0 + u, {"type": "multisine", "frequencies_hz": f.tolist()})
    fr = frequency_response(run, settle_s=2.0)
    np.testing.assert_allclose(fr["response"], h, rtol=1e-9, atol=1e-9)


def test_chain_theory_is_four_repeated_poles():
    # gains of (s + 6)^4: k0..k3 = 1296, 864, 216, 24 -> T(j·6) = 1/(1 + j)^4 = −1/4.
    f = np.array([6 / (2 * np.pi)])
    t = chain_theory([1296.0, 864.0, 216.0, 24.0], f)
    np.testing.assert_allclose(t, [-0.25 + 0j], atol=1e-12)


def test_impact_recovery_and_time_to_fraction_on_a_known_signal():
    # q = target − 5° e^{−(t − 1)} after an impact at 1 s: leaves 1° until t = 1 + ln 5.
    t = np.arange(0, 6.0, 1e-3)
    tgt = math.radians(30)
    q = np.where(t < 1.0, tgt, tgt - math.radians(5) * np.exp(-(t - 1.0)))
    run = _synthetic(t, q, np.full_like(t, tgt), {"type": "step", "target_deg": [30.0]},
                     impacts=[{"type": "impact", "link": 1, "at_s": 1.0, "torque_Nm": 1.0,
                               "duration_s": 0.05}])  # fmt: skip
    rec = impact_recovery(run, band_deg=1.0)
    assert rec["recovered"]
    # Recovery ends at the first sample back inside the band: the 1 ms grid point at or after
    # ln 5 (on this grid t is exact to round-off).
    t_back = t[np.flatnonzero((t >= 1.0) & (np.exp(-(t - 1.0)) * 5.0 <= 1.0))[0]]
    assert 0.0 <= t_back - (1.0 + math.log(5)) < 1e-3
    np.testing.assert_allclose(rec["recovery_s"], t_back - 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec["peak_deviation_deg"], 5.0, rtol=1e-9)
    # A ramp 0 -> 30° over 2.05 s, sampled every 0.1 s, reaches 90 % at 1.845 s, between two
    # samples (linear interpolation is exact on a ramp; the next sample would say 1.9 s).
    tc = np.arange(0, 4.0, 0.1)
    ramp = _synthetic(tc, np.minimum(tc / 2.05, 1) * tgt, np.full_like(tc, tgt),
                      {"type": "step", "target_deg": [30.0]})  # fmt: skip
    np.testing.assert_allclose(time_to_fraction(ramp, 0.9), 0.9 * 2.05, rtol=0, atol=1e-12)
    # The first 90 % crossing counts, not a later one (an overshoot that dips back).
    dip = np.where(tc < 3.0, np.minimum(tc / 2.05, 1) * tgt, 0.5 * tgt)
    run = _synthetic(tc, dip, np.full_like(tc, tgt), {"type": "step", "target_deg": [30.0]})
    np.testing.assert_allclose(time_to_fraction(run, 0.9), 0.9 * 2.05, rtol=0, atol=1e-12)
    assert time_to_fraction(run, 1.5) is None  # never reached


def test_impact_recovery_without_impact_raises():
    t = np.arange(0, 1.0, 1e-3)
    run = _synthetic(t, t, t, {"type": "step", "target_deg": [30.0]})
    with pytest.raises(ReportError, match="no impact"):
        impact_recovery(run)


def test_impact_recovery_that_never_ends_or_never_starts():
    t = np.arange(0, 3.0, 1e-3)
    tgt = math.radians(30)
    imp = [{"type": "impact", "link": 1, "at_s": 1.0, "torque_Nm": 1.0, "duration_s": 0.05}]
    step = {"type": "step", "target_deg": [30.0]}
    # Drifts away after the impact: never back in the band; the recovery time is the data's
    # end minus the impact (a lower bound), the peak the last sample's 2°/s · 2 s − 1 ms.
    away = np.where(t < 1.0, tgt, tgt + math.radians(2.0) * (t - 1.0))
    rec = impact_recovery(_synthetic(t, away, np.full_like(t, tgt), step, impacts=imp))
    assert not rec["recovered"]
    np.testing.assert_allclose(rec["recovery_s"], t[-1] - 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec["peak_deviation_deg"], 2.0 * (t[-1] - 1.0), rtol=1e-9)
    # A 0.5° bump inside the 1° band: recovered at once.
    bump = np.where((t >= 1.0) & (t < 1.2), tgt + math.radians(0.5), tgt)
    rec = impact_recovery(_synthetic(t, bump, np.full_like(t, tgt), step, impacts=imp))
    assert rec["recovered"] and rec["recovery_s"] == 0.0
    np.testing.assert_allclose(rec["peak_deviation_deg"], 0.5, rtol=1e-9)


# --------------------------------------------------------------------------------------------
# n-link runs and a diverged run, from synthetic run folders
# --------------------------------------------------------------------------------------------

T_END, T_DIV = 1.0, 0.6  # s: completed runs' horizon; the diverged run's last finite sample


def _write_folder(root: Path, name: str, runs: list[dict]) -> Path:
    """A run folder as fjr_mj.sweep writes it: summary.json and <id>.npz (arrays + JSON meta)."""
    root.mkdir(parents=True)
    entries = []
    for r in runs:
        t = np.arange(0.0, (T_DIV if r["diverged"] else T_END) + 5e-4, 1e-3)
        tgt = np.radians(r["target_deg"])
        # first-order step response, time constant tau; the diverged run blows up after 0.3 s
        q = np.outer(1 - np.exp(-t / r["tau"]), tgt)
        if r["diverged"]:
            q = q + np.outer(np.expm1(np.maximum(t - 0.3, 0) * 30.0), [1.0, 0.5])
        volt = np.clip(np.radians(r["target_deg"]) - q, -1, 1) * 10.0 * r.get("vscale", 1.0)
        if r["diverged"]:
            volt = 10.0 * (np.radians(r["target_deg"]) - q)  # unsaturated: huge
        arrays = {
            "t": t, "q_link": q, "dq_link": np.gradient(q, t, axis=0), "q_motor": q + 0.01,
            "dq_motor": np.gradient(q, t, axis=0), "voltage": volt, "voltage_command": volt,
            "q_ref": np.broadcast_to(tgt, q.shape).copy(),
        }  # fmt: skip
        status = "diverged" if r["diverged"] else "completed"
        meta = {"id": r["id"], "params": {"link": [{"length": 0.5}, {"length": 0.3}]},
                "disturbances": r.get("impacts", []), "status": status}  # fmt: skip
        np.savez(root / f"{r['id']}.npz", **arrays, meta=np.array(json.dumps(meta)))
        entries.append({
            "id": r["id"],
            "controller": {"type": "pd", "kp": 40.0, "kd": 10.0, **r.get("label", {})},
            "reference": {"type": "step", "target_deg": list(r["target_deg"])},
            "overrides": {"set": {}, "scale": r.get("scale", {})},
            "status": "diverged" if r["diverged"] else "completed",
            "reason": "state out of bounds" if r["diverged"] else None,
            "metrics": {"bounded": not r["diverged"]},
        })  # fmt: skip
    (root / "summary.json").write_text(json.dumps({"scenario": name, "runs": entries}))
    return root


@pytest.fixture(scope="module")
def two_link_steps(tmp_path_factory) -> Path:
    soft = {"label": {"label": "soft"}}
    runs = [
        {"id": "000-pd-30_10deg", "target_deg": (30.0, 10.0), "tau": 0.1, "diverged": False},
        {"id": "001-pd-60_20deg", "target_deg": (60.0, 20.0), "tau": 0.1, "diverged": False},
        {"id": "002-soft-30_10deg", "target_deg": (30.0, 10.0), "tau": 0.2, "diverged": False,
         **soft},
        {"id": "003-soft-60_20deg", "target_deg": (60.0, 20.0), "tau": 0.2, "diverged": True,
         **soft},
    ]  # fmt: skip
    return _write_folder(tmp_path_factory.mktemp("nlink") / "two_link", "two_link", runs)


def _data_axes(fig) -> list:
    return [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]


def _diverged_line(ax):
    (line,) = [ln for ln in ax.lines if "diverged at t = 0.6 s" in str(ln.get_label())]
    return line


def _padded(lo: float, hi: float) -> tuple[float, float]:
    # The completed runs' range plus 10 % of its span on each side (report._Panel.PAD).
    return lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo)


def test_steps_draw_every_link_and_clip_the_diverged_run(two_link_steps):
    import matplotlib.pyplot as plt

    rs = load_runs(two_link_steps)
    assert rs.n_links() == 2
    assert rs.target_keys() == [(30.0, 10.0), (60.0, 20.0)]
    fig = figure(rs, "link_angle")
    axes = _data_axes(fig)
    assert len(axes) == 2  # one per link
    assert axes[0].get_title(loc="left") == "link 1: targets 30°, 60°"
    assert axes[1].get_title(loc="left") == "link 2: targets 10°, 20°"
    for k, ax in enumerate(axes):
        # 4 runs + one reference per target + one end marker for the diverged run
        assert len(ax.lines) == 4 + 2 + 1
        # The completed runs and references span 0 .. the largest target of the link.
        top = (60.0, 20.0)[k]
        np.testing.assert_allclose(ax.get_ylim(), _padded(0.0, top), rtol=0, atol=1e-9)
        bad = _diverged_line(ax)
        assert np.max(bad.get_ydata()) > 10 * top  # it would have flattened the others
        (mark,) = [ln for ln in ax.lines if ln.get_marker() == "x"]
        assert mark.get_xdata()[0] == pytest.approx(T_DIV, abs=1e-9)
        assert ax.get_ylim()[0] <= mark.get_ydata()[0] <= ax.get_ylim()[1]
    texts = [t.get_text() for t in axes[0].texts]
    assert "diverged at t = 0.6 s (off scale)" in texts
    labels = [str(ln.get_label()) for ln in axes[0].lines]
    assert "soft 60°/20° (diverged at t = 0.6 s)" in labels
    assert "pd 30°/10°" in labels
    plt.close(fig)


def test_tracking_error_and_voltage_per_link(two_link_steps):
    import matplotlib.pyplot as plt

    rs = load_runs(two_link_steps)
    fig = figure(rs, "tracking_error")
    for k, ax in enumerate(_data_axes(fig)):
        assert len(ax.lines) == 4 + 1 + 1  # runs, the zero line, the diverged run's marker
        # Completed runs' error target·e^(-t/tau): from the largest target at t = 0 down to
        # the smallest value at T_END (pd 30°/10°, tau 0.1 s).
        lo = (30.0, 10.0)[k] * math.exp(-T_END / 0.1)
        np.testing.assert_allclose(ax.get_ylim(), _padded(lo, (60.0, 20.0)[k]), atol=1e-9)
    plt.close(fig)

    fig = figure(rs, "voltage")
    axes = np.array(_data_axes(fig)).reshape(2, 2)  # controllers x links
    assert [ax.get_title(loc="left") for ax in axes.flat] == [
        "pd, link 1: targets 30°, 60°",
        "pd, link 2: targets 10°, 20°",
        "soft, link 1: targets 30°, 60°",
        "soft, link 2: targets 10°, 20°",
    ]
    for k in range(2):
        assert len(axes[0, k].lines) == 2  # pd: two completed runs
        assert len(axes[1, k].lines) == 2 + 1  # soft: one completed, one diverged + marker
        # soft's completed run: 10 V/rad of error, 10·rad(target)·e^(-t/0.2) (below the 10 V
        # clip), so from t = 0 to T_END
        hi = 10.0 * math.radians((30.0, 10.0)[k])
        lo = hi * math.exp(-T_END / 0.2)
        np.testing.assert_allclose(axes[1, k].get_ylim(), _padded(lo, hi), atol=1e-9)
        assert np.max(np.abs(_diverged_line(axes[1, k]).get_ydata())) > 10 * hi
    plt.close(fig)


def test_sweep_of_two_links_with_a_diverged_point(tmp_path):
    import matplotlib.pyplot as plt

    runs = [
        {"id": f"00{i}-pd-30_10deg", "target_deg": (30.0, 10.0), "tau": 0.1 * (i + 1),
         "diverged": i == 2, "scale": {"link.mass": m}}
        for i, m in enumerate((0.5, 1.0, 1.5))
    ]  # fmt: skip
    folder = _write_folder(tmp_path / "sw", "two_link_sweep", runs)
    rs = load_runs(folder)
    assert figure_kinds(rs) == ["sweep"]
    fig = figure(rs, "sweep")
    axes = _data_axes(fig)
    assert len(axes) == 2  # one controller x two links, one target
    assert axes[0].get_title(loc="left") == "link 1: target 30°"
    assert axes[1].get_title(loc="left") == "link 2: target 10°"
    for k, ax in enumerate(axes):
        assert len(ax.lines) == 3 + 1 + 1  # sweep points, reference, marker
        np.testing.assert_allclose(ax.get_ylim(), _padded(0.0, (30.0, 10.0)[k]), atol=1e-9)
        assert "link.mass x1.5 (diverged at t = 0.6 s)" in [str(ln.get_label()) for ln in ax.lines]
    plt.close(fig)
    for p in write_report(folder, tmp_path / "figs"):
        _assert_png(p)


def test_impacts_of_two_links(tmp_path):
    import matplotlib.patches
    import matplotlib.pyplot as plt

    imp = [{"type": "impact", "link": 2, "at_s": 0.2, "torque_Nm": 1.0, "duration_s": 0.05}]
    runs = [
        {"id": "000-pd-30_10deg", "target_deg": (30.0, 10.0), "tau": 0.1, "diverged": False,
         "impacts": imp},
        {"id": "001-pd-60_20deg", "target_deg": (60.0, 20.0), "tau": 0.1, "diverged": True,
         "impacts": imp},
    ]  # fmt: skip
    rs = load_runs(_write_folder(tmp_path / "imp", "two_link_impacts", runs))
    assert figure_kinds(rs) == ["impacts", "voltage"]
    fig = figure(rs, "impacts")
    axes = np.array(_data_axes(fig)).reshape(4, 2)  # (angle, error) x 2 links; 2 targets
    assert axes[0, 0].get_title() == "link 1: target 30°"
    assert axes[2, 1].get_title() == "link 2: target 20°"
    for j in range(2):
        shaded = [any(isinstance(p, matplotlib.patches.Polygon) or
                      isinstance(p, matplotlib.patches.Rectangle) for p in ax.patches)
                  for ax in axes[:, j]]  # fmt: skip
        assert shaded == [False, False, True, True]  # the impact hit link 2 only
    # target 60°/20° holds only the diverged run: no completed range, drawn as it is, marked
    assert [ln.get_marker() for ln in axes[0, 1].lines].count("x") == 1
    (legend,) = fig.legends  # both runs, though each appears in one column only
    assert [t.get_text() for t in legend.get_texts()] == ["pd", "pd (diverged at t = 0.6 s)"]
    plt.close(fig)


MONTE_CARLO = """\
name: tiny_mc
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: 30}
duration_s: 0.2
monte_carlo: {samples: 6, seed: 2}
"""


def test_arrays_are_read_when_used_and_the_cache_is_bounded(tmp_path, monkeypatch):
    """load_runs reads each npz's meta only; the arrays come from the file on first use
    (equal to np.load's, read-only) and the cache keeps the runs read last within its bytes."""
    from fjr_mj import report

    folder = _run_folder(tmp_path, MONTE_CARLO, "tiny_mc")
    report._ARRAY_CACHE.clear()
    report._ARRAY_CACHE_SIZE[0] = 0
    rs = load_runs(folder)
    assert not report._ARRAY_CACHE  # nothing read yet
    per_run = 8 * 200 * 8  # 8 arrays of 200 samples
    monkeypatch.setattr(report, "ARRAY_CACHE_BYTES", 2 * per_run)
    for r in rs.runs:
        with np.load(folder / f"{r.id}.npz") as z:
            assert sorted(r.arrays) == sorted(k for k in z.files if k != "meta")
            np.testing.assert_array_equal(r.arrays["q_link"], z["q_link"])
        assert not r.arrays["q_link"].flags.writeable
        assert len(report._ARRAY_CACHE) <= 2
        assert report._ARRAY_CACHE_SIZE[0] <= 2 * per_run
    assert list(report._ARRAY_CACHE) == [folder / f"{r.id}.npz" for r in rs.runs[-2:]]
    with pytest.raises(KeyError):
        rs.runs[0].arrays["nope"]


def _by_label(ax, label: str):
    return next(a for a in ax.lines + ax.collections if a.get_label() == label)


def test_a_monte_carlo_figure_is_bands_of_angle_error_and_voltage(tmp_path):
    """Every panel shows the completed samples' median, 5-95 % and min-max over time, checked
    against the samples themselves (numpy over the runs' own arrays); rows: angle, error,
    voltage; one legend; full size."""
    import matplotlib.pyplot as plt

    folder = _run_folder(tmp_path, MONTE_CARLO, "tiny_mc")
    rs = load_runs(folder)
    fig = figure(rs, "monte_carlo")
    w, h = fig.get_size_inches() * 110  # save_figure's dpi
    assert w >= 1000 and h >= 700  # not the 594x339 of old
    axes = _data_axes(fig)
    assert [ax.get_ylabel() for ax in axes] == ["angle (deg)", "tracking error (deg)",
                                                "voltage (V)"]  # fmt: skip
    q = np.array([np.degrees(r.arrays["q_link"][:, 0]) for r in rs.runs])
    ref = np.array([np.degrees(r.arrays["q_ref"][:, 0]) for r in rs.runs])
    v = np.array([r.arrays["voltage"][:, 0] for r in rs.runs])
    for ax, ys in zip(axes, (q, ref - q, v), strict=True):
        median = _by_label(ax, "pd: median of 6 completed")
        # 200 samples < BAND_POINTS: every instant, so the values are the samples' own
        np.testing.assert_allclose(median.get_ydata(), np.median(ys, axis=0), rtol=0,
                                   atol=1e-12)  # fmt: skip
        for label, lo, hi in (("pd: min–max", ys.min(), ys.max()),
                              ("pd: 5–95 %", np.percentile(ys, 5, axis=0).min(),
                               np.percentile(ys, 95, axis=0).max())):  # fmt: skip
            verts = _by_label(ax, label).get_paths()[0].vertices[:, 1]
            assert verts.min() == pytest.approx(lo) and verts.max() == pytest.approx(hi)
    (legend,) = fig.legends
    texts = [t.get_text() for t in legend.get_texts()]
    assert texts == ["pd: min–max", "pd: 5–95 %", "pd: median of 6 completed",
                     "reference (first sample)"]  # fmt: skip
    plt.close(fig)


def test_monte_carlo_samples_that_stopped_early_are_traces(tmp_path, monkeypatch):
    """The diverged samples stay visible (each its own trace, clipped to the band's range and
    marked), out of the bands, at most MAX_TRACES of them, and the legend counts the rest."""
    import matplotlib.pyplot as plt

    from fjr_mj import report_mc

    runs = [
        {"id": f"00{i}-pd-30_10deg-mc00{i}", "target_deg": (30.0, 10.0), "tau": 0.1 + 0.02 * i,
         "diverged": i in (1, 4)}
        for i in range(6)
    ]  # fmt: skip
    folder = _write_folder(tmp_path / "mc", "mc_div", runs)
    summary = json.loads((folder / "summary.json").read_text())
    for i, e in enumerate(summary["runs"]):
        e["mc_sample"] = i
    (folder / "summary.json").write_text(json.dumps(summary))
    rs = load_runs(folder)
    fig = figure(rs, "monte_carlo")
    axes = _data_axes(fig)
    assert len(axes) == 6  # angle, error, voltage for each of 2 links
    ax = axes[0]  # link 1 angle
    labels = [str(a.get_label()) for a in ax.lines + ax.collections]
    assert "pd: median of 4 completed" in labels and "pd: 2 stopped early" in labels
    ok = [r for r in rs.runs if r.status == "completed"]
    med = np.median([np.degrees(r.arrays["q_link"][:, 0]) for r in ok], axis=0)
    line = _by_label(ax, "pd: median of 4 completed")
    # 1001 samples thinned to BAND_POINTS instants, each one of the runs' own
    pick = np.searchsorted(ok[0].arrays["t"], line.get_xdata())
    np.testing.assert_array_equal(ok[0].arrays["t"][pick], line.get_xdata())
    np.testing.assert_allclose(line.get_ydata(), med[pick], rtol=0, atol=1e-12)
    traces = [ln for ln in ax.lines if len(ln.get_xdata()) > 1 and ln.get_label().startswith("_")]
    assert len(traces) == 2 + 1  # the two diverged samples and the reference
    marks = [ln.get_marker() for ln in ax.lines if len(ln.get_xdata())]  # not the legend's
    assert marks.count("x") == 2  # where each stopped
    hi = max(np.degrees(r.arrays["q_link"][:, 0]).max() for r in ok)
    assert ax.get_ylim()[1] < hi + 0.2 * 30.0  # clipped near the completed range
    plt.close(fig)
    monkeypatch.setattr(report_mc, "MAX_TRACES", 1)
    fig = figure(rs, "monte_carlo")
    labels = [str(ln.get_label()) for ln in _data_axes(fig)[0].lines]
    assert "pd: 2 stopped early; 1 more not drawn" in labels
    plt.close(fig)

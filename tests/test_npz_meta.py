"""The npz meta a run writes: every value, derived from the scenario file, not from the code."""

from __future__ import annotations

import json
import math

import numpy as np

from fjr_mj.cli import main

SCENARIO = """\
name: meta_check
model: {links: 1, preset: paper_sec6}
overrides: {friction.coulomb: 0.2, motor.voltage_limit: 30}
controllers:
  - {type: pd, kp: 42, kd: 7}
reference: {type: step, target_deg: 60}
initial: {q_link_deg: [10]}
disturbances:
  - {type: impact, link: 1, at_s: 0.05, torque_Nm: 1.5, duration_s: 0.01}
duration_s: 0.1
timestep_s: 0.00025
control_dt_s: 0.001
integrator: RK4
monte_carlo: {samples: 2, seed: 11}
"""


def test_every_meta_value_follows_the_scenario(tmp_path, capsys) -> None:
    path = tmp_path / "meta.yaml"
    path.write_text(SCENARIO)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--no-recording", "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    manifest = json.loads((out / ".fjr_mj" / "manifest.json").read_text())
    assert [r["id"] for r in summary["runs"]] == ["000-pd-60deg-mc000", "001-pd-60deg-mc001"]
    factors = []
    for k, entry in enumerate(summary["runs"]):
        with np.load(out / f"{entry['id']}.npz") as z:
            meta = json.loads(str(z["meta"]))
            n_samples = len(z["t"])
        assert meta["id"] == entry["id"] and meta["scenario"] == "meta_check"
        assert meta["mc_sample"] == k and meta["seed"] == 11
        assert meta["status"] == "completed" and meta["reason"] is None
        assert meta["timestep"] == 0.00025 and meta["control_dt"] == 0.001
        assert meta["integrator"] == "RK4"
        assert n_samples == 100  # 0.1 s at 1 ms
        assert meta["initial_q_rad"] == [math.radians(10)]
        assert meta["reference"] == {"type": "step", "target_deg": [60.0]}
        assert meta["disturbances"] == [
            {"type": "impact", "link": 1, "at_s": 0.05, "torque_Nm": 1.5, "duration_s": 0.01}
        ]
        assert meta["controller"]["type"] == "pd"
        assert meta["controller"]["kp"] == 42 and meta["controller"]["kd"] == 7
        # the nominal model: paper_sec6 (m = 0.7 kg, lc = 0.275 m) with the overrides
        nom = meta["nominal_params"]
        assert nom["link"][0]["mass"] == 0.7 and nom["link"][0]["com"] == 0.275
        assert nom["friction"][0]["coulomb"] == 0.2
        assert nom["motor"][0]["voltage_limit"] == 30
        # the plant: the nominal one times this sample's tolerance factors, within Table I's
        # tolerances (mass 9 %, J 3 %, g 1 %), overrides kept
        plant = meta["params"]
        f_mass = plant["link"][0]["mass"] / 0.7
        f_j = plant["motor"][0]["inertia"] / nom["motor"][0]["inertia"]
        f_g = plant["gravity"] / nom["gravity"]
        assert abs(f_mass - 1) <= 0.09 and abs(f_j - 1) <= 0.03 and abs(f_g - 1) <= 0.01
        assert plant["friction"][0]["coulomb"] == 0.2  # no tolerance: not sampled
        assert plant["motor"][0]["voltage_limit"] == 30
        factors.append((f_mass, f_j, f_g))
        assert {"id": entry["id"], "hash": meta["run_hash"]} in manifest["runs"]
    assert factors[0] != factors[1]  # two samples, two plants

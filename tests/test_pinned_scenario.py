"""Scenario behaviours no other test pinned (issue 20, item 6), each against an expectation
derived outside the code path under test: the paper's §6 values, a hand-computed sine, the
product of the two scale factors, distinctness of ids, the refusal contract."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fjr_mj.errors import ParameterError, ScenarioError
from fjr_mj.params import preset
from fjr_mj.scenario import expand, load_scenario
from fjr_mj.simulator import steps_per_control
from fjr_mj.sweep import run_one

ONE = """\
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: pd, kp: 20, kd: 5}
reference: {type: step, target_deg: 90}
duration_s: 1
"""
TWO = ONE.replace("links: 1", "links: 2")


def _specs(tmp_path: Path, text: str) -> list:
    p = tmp_path / "scn.yaml"
    p.write_text(text)
    return expand(load_scenario(p))


def _refused(tmp_path: Path, text: str) -> str:
    with pytest.raises(ScenarioError) as info:
        _specs(tmp_path, text)
    return str(info.value)


# -- refusals ------------------------------------------------------------------------------------


def test_impact_on_link_zero_is_refused_at_its_key(tmp_path):
    # Links are numbered from 1: link 0 would index link[-1] (the last link) in Python.
    msg = _refused(
        tmp_path, TWO + "disturbances: [{type: impact, link: 0, at_s: 0.5, torque_Nm: 1}]\n"
    )
    assert "disturbances[0].link" in msg and "got 0" in msg, msg


@pytest.mark.parametrize(
    "extra, key",
    [
        ("overrides: {link.com: -0.1}\n", 'overrides["link.com"]'),
        ('overrides:\n  "link[2].com": -0.01\n', 'overrides["link[2].com"]'),
        ("sweep: {set: {link.com: [0.1, -0.1]}}\n", "sweep"),
    ],
)
def test_negative_link_com_is_refused(tmp_path, extra, key):
    # A centre of mass behind the joint axis is not a parameter of this model (lc ≥ 0).
    msg = _refused(tmp_path, TWO + extra)
    assert key in msg and "com" in msg and ">= 0" in msg, msg


@pytest.mark.parametrize("freqs", ["[1, 1, 2]", "[0.5, 2, 0.5]", "[1, 1.0]"])
def test_repeated_multisine_frequencies_are_refused(tmp_path, freqs):
    # Two tones at one frequency are one tone whose amplitude depends on the phases: refused.
    text = ONE.replace(
        "{type: step, target_deg: 90}",
        f"{{type: multisine, offset_deg: 90, amplitude_deg: 1, frequencies_hz: {freqs}}}",
    )
    msg = _refused(tmp_path, text)
    assert "reference.frequencies_hz" in msg and "distinct" in msg, msg


# -- defaults and composition ------------------------------------------------------------------


def test_the_default_preset_is_the_paper_sec6_arm(tmp_path):
    # README: "the built-in default scenario (single link, paper §6 arm)". The §6 values, written
    # out by hand (m 0.7 kg, lc 0.275 m, I 0.083 kg m², K 3.33 N m/rad, Jm 2.15 kg m²), so that a
    # changed default preset cannot pass by comparing a preset with itself.
    text = ONE.replace("{links: 1, preset: paper_sec6}", "{links: 1}")
    (s,) = _specs(tmp_path, text)
    p = s.nominal_params()
    assert p == preset("paper_sec6", 1) and s.plant_params() == p
    assert (p.links[0].mass, p.links[0].com, p.links[0].inertia) == (0.7, 0.275, 0.083)
    assert (p.joints[0].stiffness, p.motors[0].inertia) == (3.33, 2.15)
    assert p != preset("paper_table", 1)


@pytest.mark.parametrize("key", ["motor[1].inertia", "motor.inertia"])
def test_a_sweep_and_a_monte_carlo_scaling_the_same_parameter_multiply(tmp_path, key):
    # The plant's value is nominal × sweep factor × Monte Carlo factor: neither replaces the
    # other. rtol 1e-14: the code multiplies the factors in another order (a few ulp).
    text = ONE + f'sweep: {{scale: {{"{key}": [0.5, 2.0]}}}}\n'
    text += "monte_carlo: {samples: 2, seed: 3}\n"
    specs = _specs(tmp_path, text)
    assert len(specs) == 4
    j0 = preset("paper_sec6", 1).motors[0].inertia
    mc_seen = set()
    for s, sweep_factor in zip(specs, (0.5, 0.5, 2.0, 2.0), strict=True):
        mc = dict(s.mc_scale)["motor[1].inertia"]
        mc_seen.add(mc)
        assert mc != 1.0
        got = s.plant_params().motors[0].inertia
        np.testing.assert_allclose(got, j0 * sweep_factor * mc, rtol=1e-14)
        assert s.nominal_params().motors[0].inertia == j0  # the controller's model stays nominal
        scale = s.applied()["scale"]
        total = math.prod(v for k, v in scale.items() if k.replace("[1]", "") == "motor.inertia")
        np.testing.assert_allclose(total, sweep_factor * mc, rtol=1e-14)
    assert len(mc_seen) == 2  # the two samples differ, each paired with both sweep points


@pytest.mark.parametrize(
    "labels",
    [["a", "a"], ["a", "a", "a"], ["a3", "a", "a"], ["a", "a2", "a"], ["pd", "pd2", "pd"]],
    ids=lambda x: "-".join(x),
)
def test_duplicate_labels_give_distinct_labels_and_ids(tmp_path, labels):
    # Two controllers with one label would share table rows and recording paths: every
    # controller must end with its own label (the renaming rule itself is the code's business;
    # the expectation here is only distinctness, and that unique labels are kept as given).
    entries = "\n".join(f"  - {{type: pd, kp: {10 + i}, kd: 5, label: {x}}}" for i, x in
                        enumerate(labels))  # fmt: skip
    text = ONE.replace("  - {type: pd, kp: 20, kd: 5}", entries)
    specs = _specs(tmp_path, text)
    got = [s.controller_label for s in specs]
    assert len(set(got)) == len(labels), got
    assert len({s.id for s in specs}) == len(specs)
    assert got[0] == labels[0]
    # each controller's settings stay with it (kp 10, 11, ... in order)
    assert [s.controller_settings.kp for s in specs] == [10 + i for i in range(len(labels))]


# -- references and timing -----------------------------------------------------------------------


def test_sine_with_a_phase_starts_where_the_formula_says(tmp_path):
    # q_ref(t) = offset + A sin(2π f t + φ) with φ given in degrees: at t = 0 it is
    # 90° + 10° sin 30° = 95°, and q_ref'(0) = A 2π f cos 30°. Checked on the spec's reference
    # and on the logged q_ref of a short run (the simulator's grid path). atol 1e-12 rad:
    # round-off of sin/cos of O(1) arguments.
    text = ONE.replace(
        "{type: step, target_deg: 90}",
        "{type: sine, offset_deg: 90, amplitude_deg: 10, frequency_hz: 0.5, phase_deg: 30}",
    ).replace("duration_s: 1", "duration_s: 0.05")
    (s,) = _specs(tmp_path, text)
    amp, w = math.radians(10), 2 * math.pi * 0.5
    s0 = s.reference.sample(0.0)
    np.testing.assert_allclose(s0.q, [math.radians(95)], rtol=0, atol=1e-12)
    np.testing.assert_allclose(s0.derivative(1), [amp * w * math.cos(math.radians(30))], atol=1e-12)
    assert s.reference.to_meta()["phase_deg"] == pytest.approx(30.0, abs=1e-9)
    out = run_one(s)
    assert out.status == "completed", out.reason
    t = out.result.t
    want = math.radians(90) + amp * np.sin(w * t + math.radians(30))
    np.testing.assert_allclose(out.result.q_ref[:, 0], want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("rel", [1e-12, -1e-12, 1e-10, -1e-10])
def test_a_step_ratio_within_round_off_of_an_integer_is_that_integer(rel):
    # control_dt / timestep = 2 (1 ± rel): the ratio is 2 to round-off, so 2 physics steps per
    # control step (a floor would give 1 for 1.999...). rel ≤ 1e-10 is inside the documented
    # 1e-9 relative tolerance.
    assert steps_per_control(5e-4, 1e-3 * (1 + rel)) == 2
    assert steps_per_control(1e-3 * (1 + rel) / 3, 1e-3) == 3


@pytest.mark.parametrize("rel", [1e-6, -1e-6, 0.01])
def test_a_step_ratio_clearly_off_an_integer_is_refused(rel, tmp_path):
    with pytest.raises(ParameterError, match="whole multiple"):
        steps_per_control(5e-4, 1e-3 * (1 + rel))
    msg = _refused(tmp_path, ONE + f"timestep_s: 0.0005\ncontrol_dt_s: {1e-3 * (1 + rel)!r}\n")
    assert "control_dt_s" in msg and "whole multiple" in msg, msg
    # the refusal shows a ratio that is visibly not a whole number (2 (1 + rel), 12 digits)
    assert f"(ratio {2 * (1 + rel):.12g})" in msg and "(ratio 2)" not in msg, msg


def test_a_run_with_a_ratio_just_off_an_integer_steps_twice_per_control_step(tmp_path):
    # The scenario accepts control_dt = 2 timesteps (1 - 1e-12); the run's log is on the control
    # grid t_k = k control_dt (atol 1e-15 s: the grid's round-off), with N = duration/control_dt.
    dt = 1e-3 * (1 - 1e-12)
    text = ONE.replace("duration_s: 1", "duration_s: 0.02") + (
        f"timestep_s: 0.0005\ncontrol_dt_s: {dt!r}\n"
    )
    (s,) = _specs(tmp_path, text)
    out = run_one(s)
    assert out.status == "completed", out.reason
    t = out.result.t
    assert len(t) == 20
    np.testing.assert_allclose(np.diff(t), dt, rtol=0, atol=1e-15)
    assert out.result.meta["timestep"] == 0.0005

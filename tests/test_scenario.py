"""Scenario schema: bad input with pinned messages (file, key path, expectation), expansion."""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from fjr_mj.controllers.registry import CONTROLLERS
from fjr_mj.errors import ScenarioError
from fjr_mj.params import TOLERANCES, preset
from fjr_mj.reference import SmoothStepReference, StepReference
from fjr_mj.scenario import (
    INTEGRATORS,
    MAX_CONTROL_SAMPLES,
    MAX_FILE_BYTES,
    MAX_PHYSICS_STEPS,
    MAX_RUNS,
    builtin_scenarios,
    expand,
    load_scenario,
    parse_scenario,
    read_yaml,
    validate_out_path,
    with_duration,
)
from fjr_mj.sweep import run_one

BASE = """\
model: {links: 2, preset: paper_sec6}
controllers:
  - {type: pd, kp: 20, kd: 5}
reference: {type: step, target_deg: 90}
duration_s: 1
"""


ONE_LINK = BASE.replace("links: 2", "links: 1")


def _write(tmp_path: Path, text: str, name: str = "scn.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _error(tmp_path: Path, text: str) -> tuple[str, str]:
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        expand(load_scenario(path))
    return str(info.value), str(path)


# (case id, YAML text, the message after "<file>:": line:col, key path, what was expected --
# pinned verbatim or by its start)
BAD = [
    (
        "unknown top-level key",
        BASE + "colour: red\n",
        "6:1: colour: unknown key; valid keys: name, description, model, overrides, controllers,",
    ),
    (
        "unknown controller type",
        BASE.replace("type: pd", "type: mpc"),
        "3:6: controllers[0].type: unknown controller type 'mpc'; valid types: pd",
    ),
    (
        "unknown controller setting",
        BASE.replace("kd: 5", "kd: 5, ki: 1"),
        "3:31: controllers[0].ki: unknown setting of controller 'pd'; valid settings: kp, kd, "
        "gravity_compensation",
    ),
    (
        "string for a number",
        BASE.replace("kp: 20", "kp: twenty"),
        "3:16: controllers[0].kp: expected a valid number, got 'twenty'",
    ),
    (
        "bool for a number",
        BASE.replace("kp: 20", "kp: true"),
        "3:16: controllers[0].kp: expected a valid number, got True",
    ),
    (
        "bad setting value",
        BASE.replace("kp: 20", "kp: -20"),
        "3:16: controllers[0].kp: expected a positive gain in V/rad, got -20.0",
    ),
    (
        "negative duration",
        BASE.replace("duration_s: 1", "duration_s: -1"),
        "5:1: duration_s: expected a value greater than 0, got -1",
    ),
    (
        "control_dt not a multiple",
        BASE + "timestep_s: 0.0004\ncontrol_dt_s: 0.001\n",
        "7:1: control_dt_s: expected a whole multiple of timestep_s = 0.0004 s, got 0.001 s "
        "(ratio 2.5)",
    ),
    (
        "unknown parameter name",
        BASE + "overrides: {link.weight: 1}\n",
        "6:13: overrides[\"link.weight\"]: unknown field 'weight' of 'link'; valid fields: mass, "
        "com, length, inertia, viscous",
    ),
    (
        "index out of range",
        BASE + 'overrides: {"link[3].mass": 1}\n',
        '6:13: overrides["link[3].mass"]: index 3 out of range; links are numbered 1..2',
    ),
    (
        "I < m lc² from an override",
        BASE + "overrides: {link.inertia: 0.01}\n",
        '6:13: overrides["link.inertia"]: link[1].inertia: I = 0.01 kg m² is below m·lc² = '
        "0.0529375 kg m²",
    ),
    (
        "I < m lc² from a sweep point",
        BASE + "sweep: {set: {link.mass: [0.7, 2.0]}}\n",
        "6:1: sweep: point {link.mass=2} gives invalid plant parameters: link[1].inertia: "
        "I = 0.083 kg m² is below m·lc² = 0.15125 kg m²",
    ),
    (
        "impact link out of range",
        BASE + "disturbances: [{type: impact, link: 3, at_s: 0.5, torque_Nm: 1}]\n",
        "6:31: disturbances[0].link: expected a link number from 1 to 2 (model.links = 2), got 3",
    ),
    (
        "impact beyond duration",
        BASE + "disturbances: [{type: impact, link: 1, at_s: 2.0, torque_Nm: 1}]\n",
        "6:40: disturbances[0].at_s: expected a time within the run, 0 <= at_s < duration_s = "
        "1 s, got 2",
    ),
    (
        "unknown preset",
        BASE.replace("paper_sec6", "paper_sec7"),
        "1:19: model.preset: expected one of paper_table, paper_sec6, got 'paper_sec7'",
    ),
    (
        "links = 9",
        BASE.replace("links: 2", "links: 9"),
        "1:9: model.links: expected a value less than or equal to 7, got 9",
    ),
    (
        "wrong target shape",
        BASE.replace("target_deg: 90", "target_deg: [[90, 0, 0]]"),
        "4:38: reference.target_deg[0]: expected a list of 2 numbers (one angle per link, "
        "model.links = 2), got [90.0, 0.0, 0.0]",
    ),
    (
        "unknown reference type",
        BASE.replace("type: step", "type: ramp"),
        "4:13: reference.type: unknown type 'ramp'; expected one of 'step', 'smooth_step', 'sine', "
        "'multisine'",
    ),
    (
        "missing controllers",
        "model: {links: 1}\nreference: {type: step, target_deg: 90}\n",
        "1:1: controllers: required key is missing",
    ),
    (
        "initial angles shape",
        BASE + "initial: {q_link_deg: [1, 2, 3]}\n",
        "6:11: initial.q_link_deg: expected a number or a list of 2 numbers (one per link), "
        "got [1.0, 2.0, 3.0]",
    ),
    (
        "indexed tolerance",
        BASE + 'monte_carlo: {samples: 2, tolerances: {"link[1].mass": 0.1}}\n',
        '6:40: monte_carlo.tolerances["link[1].mass"]: expected an unindexed name',
    ),
    (
        "unknown integrator",
        BASE + "integrator: RK45\n",
        "6:1: integrator: expected one of RK4, Euler, implicit, implicitfast, got 'RK45'",
    ),
    (
        "empty controller list",
        BASE.replace("controllers:\n  - {type: pd, kp: 20, kd: 5}", "controllers: []"),
        "2:1: controllers: expected at least 1 entry, got 0",
    ),
    (
        "null for a required parameter",
        BASE + "overrides: {world.gravity: null}\n",
        '6:13: overrides["world.gravity"]: expected a number, got None (null only for optional '
        "parameters such as motor.voltage_limit)",
    ),
    (
        "negative seed",
        BASE + "seed: -1\n",
        "6:1: seed: expected a value greater than or equal to 0",
    ),
    ("top level not a mapping", "- 1\n- 2\n", "1:1: expected a mapping of scenario keys"),
    # Non-finite numbers anywhere, controller gains and nested lists included.
    (
        "NaN gain",
        BASE.replace("kp: 20", "kp: .nan"),
        "3:16: controllers[0].kp: expected a finite number, got .nan",
    ),
    (
        "infinity inside a setting's list",
        BASE.replace("{type: pd, kp: 20, kd: 5}", "{type: lqr, q: [100, 1, -.inf, 1]}"),
        "3:29: controllers[0].q[2]: expected a finite number, got -.inf",
    ),
    (
        "infinite duration",
        BASE.replace("duration_s: 1", "duration_s: .inf"),
        "5:1: duration_s: expected a finite number, got .inf",
    ),
    (
        "integer beyond the float range",
        BASE.replace("kp: 20", "kp: 1" + "0" * 400),
        "3:16: controllers[0].kp: expected a number within the float range (|x| < 1.8e308)",
    ),
    (
        "timestep not a fraction of the default control period",
        BASE + "timestep_s: 0.0004\n",
        "6:1: timestep_s: expected a whole fraction of control_dt_s = 0.001 s, got 0.0004 s "
        "(ratio 2.5)",
    ),
    (
        "control period longer than the run",
        BASE.replace("duration_s: 1", "duration_s: 0.1") + "control_dt_s: 0.5\n",
        "6:1: control_dt_s: expected control_dt_s <= duration_s, got 0.5 s > 0.1 s",
    ),
    # Bounds on the work a scenario asks for.
    (
        "too many physics steps",
        BASE.replace("duration_s: 1", "duration_s: 10\ntimestep_s: 1e-9\ncontrol_dt_s: 1e-3"),
        "6:1: timestep_s: expected at most 10000000 physics steps per run, got duration_s / "
        "timestep_s = 10 s / 1e-09 s = 1e+10 steps",
    ),
    (
        "too many control samples",
        BASE.replace("duration_s: 1", "duration_s: 2000\ntimestep_s: 1e-3\ncontrol_dt_s: 1e-3"),
        "7:1: control_dt_s: expected at most 1000000 control samples per run, got duration_s / "
        "control_dt_s = 2000 s / 0.001 s = 2e+06 samples",
    ),
    (
        "too many runs",
        BASE + "monte_carlo: {samples: 1000000000000}\n",
        "6:15: monte_carlo.samples: expected at most 20000 runs per scenario, got 1 controller(s) "
        "x 1 target(s) x 1 sweep point(s) x 1000000000000 sample(s) = 1000000000000 runs",
    ),
    (
        "too many runs from a sweep grid",
        BASE + "sweep: {scale: {link.mass: [" + ", ".join(["1"] * 200) + "], "
        "link.com: [" + ", ".join(["1"] * 200) + "]}}\n",
        "6:1: sweep: expected at most 20000 runs per scenario, got 1 controller(s) x 1 target(s) "
        "x 40000 sweep point(s) x 1 sample(s) = 40000 runs",
    ),
    # No silent misreading of per-link targets.
    (
        "ambiguous target list",
        BASE.replace("target_deg: 90", "target_deg: [90, 45]"),
        "4:25: reference.target_deg: a list of numbers is ambiguous on a 2-link model; write "
        "[[90, 45]] for one run with one angle per link, or [[90, 90], [45, 45]] for 2 runs with "
        "every link at the same angle",
    ),
    (
        "ambiguous target list of another length",
        BASE.replace("target_deg: 90", "target_deg: [90, 45, 30]"),
        "4:25: reference.target_deg: a list of numbers is ambiguous on a 2-link model; write one "
        "inner list of 2 angles per run (one angle per link), or [[90, 90], [45, 45], [30, 30]] "
        "for 3 runs with every link at the same angle",
    ),
    (
        "empty target list",
        BASE.replace("target_deg: 90", "target_deg: []"),
        "4:25: reference.target_deg: expected at least one target, got []",
    ),
    # Designs that cannot be made are found when the scenario is checked.
    (
        "H-infinity gamma infeasible",
        ONE_LINK.replace("{type: pd, kp: 20, kd: 5}", "{type: fl_hinf, gamma: 0.05}"),
        "3:21: controllers[0].gamma: no feasible design at the set-point 90 deg: gamma=0.05 for "
        "fields ['a1N',",
    ),
    (
        "H-infinity outer loop infeasible",
        ONE_LINK.replace(
            "{type: pd, kp: 20, kd: 5}", "{type: fl, outer: {type: hinf, gamma: 0.01}}"
        ),
        "3:16: controllers[0].outer: no feasible design: outer (hinf, gamma=0.01): no stabilising "
        "H-infinity Riccati solution for gamma=0.01",
    ),
    # YAML that cannot mean a scenario.
    (
        "bracketed key in a flow mapping",
        BASE + "overrides: {link[2].mass: 0.2}\n",
        "6:17: invalid YAML: while parsing a flow mapping, expected ',' or '}', but got '['; in a "
        'flow mapping {...} quote a key with brackets, {"link[2].mass": ...}, or write the '
        "mapping in block style, one 'link[2].mass: ...' per line",
    ),
    (
        "complex key",
        BASE + "overrides:\n  ? [link.mass, link.com]\n  : 1\n",
        "7:5: overrides: a list or mapping used as a key (a complex key); keys are names such as "
        "kp or link[2].mass",
    ),
    ("a key that is not a name", BASE + "1: 2\n", '6:1: ["1"]: expected a name as key, got 1'),
    (
        "two documents",
        BASE + "---\n" + BASE,
        "6:1: expected one YAML document, found a second one",
    ),
    (
        "YAML 1.1 directive",
        "%YAML 1.1\n---\n" + BASE,
        "2:1: a %YAML directive other than 1.2; scenario files are YAML 1.2",
    ),
    (
        "a YAML 1.1 boolean is a string in YAML 1.2",
        BASE.replace("kd: 5", "kd: 5, gravity_compensation: yes"),
        "3:31: controllers[0].gravity_compensation: expected a valid boolean, got 'yes'",
    ),
    (
        "alias bomb",
        "a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n"
        + "".join(
            f"{b}: &{b} [{', '.join(['*' + a] * 10)}]\n"
            for a, b in zip("abcde", "bcdef", strict=True)
        )
        + BASE,
        "5:36: e[7]: more than 100000 values (aliases expanded); too large",
    ),
    (
        "nested too deeply",
        BASE + "description: " + "[" * 40 + "]" * 40 + "\n",
        "6:45: description" + "[0]" * 31 + ": nested deeper than 32 levels",
    ),
]


@pytest.mark.parametrize("text, expected", [(t, e) for _, t, e in BAD], ids=[i for i, _, _ in BAD])
def test_bad_input_names_file_key_and_expectation(tmp_path, text, expected):
    msg, path = _error(tmp_path, text)
    assert msg.startswith(f"{path}:{expected}"), msg


def test_malformed_yaml_names_file_and_line(tmp_path):
    msg, path = _error(tmp_path, BASE + "sweep: {scale: [1, 2\n")
    assert msg == (
        f"{path}:7:1: invalid YAML: while parsing a flow sequence, expected ',' or "
        "']', but got '<stream end>'"
    )


def test_duplicate_key_is_an_error(tmp_path):
    msg, path = _error(tmp_path, BASE + "duration_s: 2\n")
    assert msg == f"{path}:6:1: duration_s: duplicate key (first at line 5)"


def test_all_problems_reported_together(tmp_path):
    msg, path = _error(tmp_path, BASE.replace("duration_s: 1", "duration_s: -1") + "colour: 1\n")
    lines = msg.splitlines()
    assert lines[0] == f"{path}: 2 problems:"
    assert lines[1] == f"  {path}:5:1: duration_s: expected a value greater than 0, got -1"
    assert lines[2].startswith(f"  {path}:6:1: colour: unknown key; valid keys:")


def test_messages_are_not_a_raw_validation_dump(tmp_path):
    msg, _ = _error(tmp_path, BASE.replace("duration_s: 1", "duration_s: x") + "colour: 1\n")
    for raw in ("errors.pydantic.dev", "validation error", "[type=", "input_value"):
        assert raw not in msg


def test_missing_file_lists_builtins(tmp_path):
    with pytest.raises(ScenarioError, match=r"no such scenario file.*examples/step_pd"):
        load_scenario(tmp_path / "nope.yaml")


# ---------------------------------------------------------------------------- expansion


SWEEP = """\
name: grid
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: pd, kp: 40, kd: 10}
  - {type: pd, label: soft, kp: 10, kd: 2}
reference: {type: step, target_deg: [90, 180]}
duration_s: 1
sweep:
  scale: {link.mass: [0.5, 1.0, 1.5]}
  set: {joint.stiffness: [3.0, 4.0]}
"""


def test_expansion_counts_ids_and_order(tmp_path):
    specs = expand(load_scenario(_write(tmp_path, SWEEP)))
    assert len(specs) == 2 * 2 * 3 * 2
    ids = [s.id for s in specs]
    assert len(set(ids)) == len(ids)
    assert ids[:3] == [
        "000-pd-90deg-link.mass=x0.5-joint.stiffness=3",
        "001-pd-90deg-link.mass=x0.5-joint.stiffness=4",
        "002-pd-90deg-link.mass=x1-joint.stiffness=3",
    ]
    assert ids[-1] == "023-soft-180deg-link.mass=x1.5-joint.stiffness=4"
    assert all(s.scenario == "grid" for s in specs)
    # Stable: expanding again gives the same ids; picklable for process pools.
    assert [s.id for s in expand(load_scenario(_write(tmp_path, SWEEP)))] == ids
    assert pickle.loads(pickle.dumps(specs[5])) == specs[5]


def test_controller_uses_nominal_params_under_a_sweep(tmp_path, monkeypatch):
    specs = expand(load_scenario(_write(tmp_path, SWEEP)))
    nominal = preset("paper_sec6", 1)
    s = specs[0]  # mass x0.5, stiffness set to 3
    assert s.nominal_params() == nominal
    plant = s.plant_params()
    assert plant.links[0].mass == pytest.approx(0.35)
    assert plant.joints[0].stiffness == 3.0
    assert s.applied() == {"set": {"joint.stiffness": 3.0}, "scale": {"link.mass": 0.5}}

    # And the controller run_one builds sees the nominal mass (gravity compensation).
    seen = []
    ctype = CONTROLLERS["pd"]

    def spy(p, settings, dt):
        seen.append(p)
        return ctype.build(p, settings, dt)

    monkeypatch.setitem(CONTROLLERS, "pd", dataclasses.replace(ctype, build=spy))
    out = run_one(dataclasses.replace(s, duration_s=0.05))
    assert out.status == "completed", out.reason
    assert seen == [nominal]
    assert out.result.meta["params"]["link"][0]["mass"] == pytest.approx(0.35)


def test_overrides_reach_both_plant_and_controller(tmp_path):
    text = BASE + 'overrides:\n  "link[2].mass": 0.5\n  motor.voltage_limit: 24\n'
    s = expand(load_scenario(_write(tmp_path, text)))[0]
    for p in (s.nominal_params(), s.plant_params()):
        assert [x.mass for x in p.links] == [0.7, 0.5]
        assert [m.voltage_limit for m in p.motors] == [24, 24]


MC = """\
model: {links: 1, preset: paper_sec6}
controllers: [{type: pd}]
reference: {type: step, target_deg: 90}
duration_s: 1
monte_carlo: {samples: 5, seed: 7}
"""


def test_monte_carlo_is_deterministic_and_within_tolerances(tmp_path):
    a = expand(load_scenario(_write(tmp_path, MC)))
    b = expand(load_scenario(_write(tmp_path, MC)))
    assert len(a) == 5
    assert [s.mc_scale for s in a] == [s.mc_scale for s in b]
    assert a[0].mc_scale != a[1].mc_scale
    assert a[0].id == "000-pd-90deg-mc000"
    nominal = preset("paper_sec6", 1)
    for s in a:
        assert s.nominal_params() == nominal
        for name, factor in s.mc_scale:
            base = name.replace("[1]", "")
            assert abs(factor - 1) <= TOLERANCES[base], name
        p = s.plant_params()
        assert abs(p.links[0].mass / nominal.links[0].mass - 1) <= TOLERANCES["link.mass"]
        # The plant carries exactly the sampled factors (not the nominal values).
        factors = dict(s.mc_scale)
        assert factors["link[1].mass"] != 1.0
        for name, got in [
            ("link[1].mass", p.links[0].mass / nominal.links[0].mass),
            ("motor[1].inertia", p.motors[0].inertia / nominal.motors[0].inertia),
            ("world.gravity", p.world.gravity / nominal.world.gravity),
        ]:
            assert got == pytest.approx(factors[name], rel=1e-15), name  # one multiplication
    other = expand(load_scenario(_write(tmp_path, MC.replace("seed: 7", "seed: 8"))))
    assert other[0].mc_scale != a[0].mc_scale


def test_monte_carlo_tolerances_override(tmp_path):
    text = MC.replace("seed: 7}", "seed: 7, tolerances: {link.mass: 0.5}}")
    specs = expand(load_scenario(_write(tmp_path, text)))
    assert all([k for k, _ in s.mc_scale] == ["link[1].mass"] for s in specs)
    assert any(abs(v - 1) > 0.09 for s in specs for _, v in s.mc_scale)


def test_target_forms(tmp_path):
    one = expand(load_scenario(_write(tmp_path, BASE)))
    assert [s.reference for s in one] == [StepReference((np.pi / 2, np.pi / 2))]
    text = BASE.replace("target_deg: 90", "target_deg: [[90, 0], 45]")
    refs = [s.reference for s in expand(load_scenario(_write(tmp_path, text)))]
    assert refs == [StepReference((np.pi / 2, 0.0)), StepReference((np.pi / 4, np.pi / 4))]


def test_smooth_step_starts_at_initial_angles(tmp_path):
    text = (
        BASE.replace("type: step, target_deg: 90", "type: smooth_step, target_deg: 90, ramp_s: 0.5")
        + "initial: {q_link_deg: [10, 20]}\n"
    )
    ref = expand(load_scenario(_write(tmp_path, text)))[0].reference
    assert isinstance(ref, SmoothStepReference)
    np.testing.assert_allclose(ref.sample(0).q, np.radians([10, 20]))
    assert ref.ramp_s == 0.5


def test_defaults_and_name_from_file_stem(tmp_path):
    scn = load_scenario(_write(tmp_path, BASE, name="my_case.yaml"))
    assert scn.resolved().name == "my_case"
    assert scn.timestep_s == 0.0005 and scn.control_dt_s == 0.001 and scn.integrator == "RK4"
    assert scn.seed == 0 and scn.sweep is None and scn.disturbances == []


def test_schema_is_frozen(tmp_path):
    scn = load_scenario(_write(tmp_path, BASE))
    with pytest.raises(ValidationError, match="frozen"):
        scn.scenario.duration_s = 3  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        scn.duration_s = 3  # type: ignore[misc]


def test_loading_returns_the_schema_its_resolution_and_positions(tmp_path):
    from fjr_mj.scenario import Loaded, Scenario
    from fjr_mj.scenario.resolve import Resolved, resolve

    path = _write(tmp_path, BASE)
    scn = load_scenario(path)
    assert isinstance(scn, Loaded) and isinstance(scn.scenario, Scenario)
    assert isinstance(scn.resolution, Resolved) and scn.source == str(path)
    assert scn.positions[("duration_s",)][1] == 1  # (line, column) of the key
    assert scn.duration_s == scn.scenario.duration_s  # the keys read through
    # the schema object holds only the file's keys: no private (resolved) state on it
    assert not scn.scenario.__pydantic_private__
    assert not hasattr(scn.scenario, "resolved") and not hasattr(scn.scenario, "positions")
    # resolving the bare schema again gives the same resolution
    assert resolve(scn.scenario, scn.source, scn.positions) == scn.resolution
    assert pickle.loads(pickle.dumps(scn)).resolution == scn.resolution


def test_builtin_names_resolve():
    names = builtin_scenarios()
    assert "examples/step_pd" in names
    a = load_scenario("examples/step_pd")
    b = load_scenario("examples/step_pd.yaml")
    assert a.resolved().name == b.resolved().name == "step_pd"


def test_with_duration_drops_late_impacts():
    scn = load_scenario("examples/impact_pd")
    short = with_duration(scn, 1.0)
    assert short.duration_s == 1.0 and short.disturbances == []
    assert short.resolved().name == "impact_pd"
    assert [s.id for s in expand(short)] == [s.id for s in expand(scn)]


def test_parse_scenario_from_a_mapping():
    scn = parse_scenario(
        {
            "controllers": [{"type": "pd"}],
            "reference": {"type": "sine", "amplitude_deg": 5, "frequency_hz": 0.5},
        },
        source="<test>",
        default_name="x",
    )
    (spec,) = expand(scn)
    assert spec.id == "000-pd-sine0.5Hz"
    assert spec.step_target_rad is None


def test_integrators_match_the_model_builder():
    from fjr_mj.model import INTEGRATORS as MODEL_INTEGRATORS

    assert set(INTEGRATORS) == set(MODEL_INTEGRATORS)


# ---------------------------------------------------------------------------- reading YAML


def test_numbers_read_as_yaml_1_2(tmp_path):
    # PyYAML (YAML 1.1) read 5e-4, 1e-3 and 1e7 as strings; YAML 1.2 reads them as numbers.
    text = (
        "model: {links: 1}\n"
        "controllers:\n  - {type: pd, kp: 1e7, kd: 5}\n  - {type: fl_hinf, r: 1e-3}\n"
        "reference: {type: step, target_deg: 9e1}\n"
        "duration_s: 1\ntimestep_s: 5e-4\ncontrol_dt_s: 1e-3\n"
    )
    scn = load_scenario(_write(tmp_path, text))
    assert scn.timestep_s == 5e-4 and scn.control_dt_s == 1e-3
    specs = expand(scn)
    assert specs[0].controller_settings.kp == 1e7
    assert specs[1].controller_settings.r == 1e-3
    assert specs[0].reference == StepReference((np.pi / 2,))


def test_problems_carry_key_path_and_position_as_data(tmp_path):
    text = BASE.replace("kp: 20", "kp: -20") + "disturbances: [{link: 3, at_s: 0, torque_Nm: 1}]\n"
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    e = info.value
    assert e.source == str(path)
    assert [(p.path, p.line, p.column) for p in e.problems] == [
        (("controllers", 0, "kp"), 3, 16),
        (("disturbances", 0, "link"), 6, 17),
    ]
    assert e.problems[0].message == "expected a positive gain in V/rad, got -20.0"


@pytest.mark.parametrize(
    "overrides",
    ['{"link[2].mass": 0.2}', "{'link[2].mass': 0.2}", "\n  link[2].mass: 0.2"],
    ids=["double-quoted", "single-quoted", "block style"],
)
def test_bracketed_keys_as_the_flow_key_message_says(tmp_path, overrides):
    s = expand(load_scenario(_write(tmp_path, BASE + f"overrides: {overrides}\n")))[0]
    assert [x.mass for x in s.plant.links] == [0.7, 0.2]


def test_ambiguity_rule_both_spellings(tmp_path):
    one = expand(load_scenario(_write(tmp_path, BASE.replace("90", "[[90, 45]]"))))
    assert [s.reference for s in one] == [StepReference((np.pi / 2, np.pi / 4))]
    two = expand(load_scenario(_write(tmp_path, BASE.replace("90", "[[90, 90], [45, 45]]"))))
    assert [s.reference.final_rad for s in two] == [(np.pi / 2,) * 2, (np.pi / 4,) * 2]
    # One link: a list of numbers is one run per number (nothing to confuse it with).
    text = ONE_LINK.replace("target_deg: 90", "target_deg: [90, 45]")
    assert [s.id for s in expand(load_scenario(_write(tmp_path, text)))] == [
        "000-pd-90deg",
        "001-pd-45deg",
    ]


def test_run_bounds_are_inclusive(tmp_path):
    # Exactly MAX_PHYSICS_STEPS steps and MAX_CONTROL_SAMPLES samples: accepted.
    at = "duration_s: 1000\ntimestep_s: 1e-4\ncontrol_dt_s: 1e-3\n"
    scn = load_scenario(_write(tmp_path, BASE.replace("duration_s: 1\n", at)))
    assert scn.duration_s / scn.timestep_s == pytest.approx(MAX_PHYSICS_STEPS)
    assert scn.duration_s / scn.control_dt_s == pytest.approx(MAX_CONTROL_SAMPLES)
    # Exactly MAX_RUNS runs (5 targets x 4 samples... checked before any sample is drawn).
    runs = BASE + f"monte_carlo: {{samples: {MAX_RUNS}}}\n"
    assert load_scenario(_write(tmp_path, runs)).resolved().n_runs == MAX_RUNS
    with pytest.raises(ScenarioError, match=f"at most {MAX_RUNS} runs"):
        load_scenario(_write(tmp_path, runs.replace(str(MAX_RUNS), str(MAX_RUNS + 1))))


def test_infeasible_design_is_found_at_check_time_not_in_a_run(tmp_path, monkeypatch):
    from fjr_mj.simulator import BatchSimulator

    def no_run(*a, **k):
        raise AssertionError("simulated")

    monkeypatch.setattr(BatchSimulator, "run", no_run)
    text = ONE_LINK.replace("{type: pd, kp: 20, kd: 5}", "{type: nl_hinf, gamma: 0.05}")
    with pytest.raises(ScenarioError) as info:
        load_scenario(_write(tmp_path, text))
    (p,) = info.value.problems
    assert p.path == ("controllers", 0, "gamma")
    assert p.message.startswith("no feasible design at the set-point 90 deg: gamma=0.05")
    # A feasible gamma passes.
    load_scenario(_write(tmp_path, text.replace("0.05", "20")))


def test_non_finite_numbers_from_python_data():
    data = {
        "controllers": [{"type": "pd", "kp": float("nan")}],
        "reference": {"type": "step", "target_deg": [float("inf")]},
    }
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, source="<test>")
    assert str(info.value) == (
        "<test>: 2 problems:\n"
        "  <test>: controllers[0].kp: expected a finite number, got .nan\n"
        "  <test>: reference.target_deg[0]: expected a finite number, got .inf"
    )


@pytest.mark.parametrize(
    "raw, expected",
    [
        (
            BASE.encode() + "description: caf\xe9\n".encode("latin-1"),
            ":6:17: not UTF-8 text (byte 0xe9)",
        ),
        (BASE.encode() + b"\x00\x01\x02", ":6:1: a binary file (NUL byte), not YAML text"),
        (("\ufeff" + BASE).encode("utf-16"), ": UTF-16 text; save the file as UTF-8"),
        (
            BASE.encode() + b"#" * MAX_FILE_BYTES,
            ": larger than 64 KiB, the limit for a scenario file",
        ),
        (b"", ": the file is empty; expected a mapping of scenario keys"),
    ],
    ids=["latin-1", "binary", "utf-16", "too large", "empty"],
)
def test_files_that_are_not_scenario_text(tmp_path, raw, expected):
    path = tmp_path / "scn.yaml"
    path.write_bytes(raw)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}{expected}"), str(info.value)


def test_utf8_byte_order_mark_is_fine(tmp_path):
    path = tmp_path / "scn.yaml"
    path.write_bytes(b"\xef\xbb\xbf" + BASE.encode())
    assert len(expand(load_scenario(path))) == 1


def test_deep_flow_nesting_is_refused_without_parsing_it_all(tmp_path):
    # ruamel's scanner is quadratic in flow depth: the depth limit stops it early.
    text = BASE + "description: " + "[" * 20_000 + "]" * 20_000 + "\n"
    with pytest.raises(ScenarioError, match="nested deeper than 32 levels"):
        load_scenario(_write(tmp_path, text))


@pytest.mark.parametrize(
    "name, expected",
    [
        ("", "scenario: expected a path, got an empty one ('')"),
        ("a\x00b", "scenario: 'a\\x00b' is not a valid path (it holds a NUL character)"),
        (
            "examples",
            "examples: is a folder of built-in scenarios; pick one: examples/front_pd_lqr,",
        ),
    ],
)
def test_odd_scenario_names(name, expected):
    with pytest.raises(ScenarioError) as info:
        load_scenario(name)
    assert str(info.value).startswith(expected)


def test_a_folder_or_device_is_not_a_scenario(tmp_path):
    with pytest.raises(ScenarioError, match=f"^{tmp_path}: is a folder; expected a scenario YAML"):
        load_scenario(tmp_path)
    if Path("/dev/null").exists():
        with pytest.raises(ScenarioError, match="^/dev/null: not a regular file"):
            load_scenario("/dev/null")


def test_validate_out_path(tmp_path):
    (tmp_path / "file").write_text("x")
    assert validate_out_path(tmp_path / "new" / "sub") == tmp_path / "new" / "sub"
    assert validate_out_path(str(tmp_path)) == tmp_path
    for bad, expected in [
        ("", "--out: expected a path, got an empty one ('')"),
        (tmp_path / "file", f"--out {tmp_path / 'file'}: exists and is not a folder"),
        (
            tmp_path / "file" / "sub",
            f"--out {tmp_path / 'file' / 'sub'}: {tmp_path / 'file'} is a file, so the folder "
            "cannot be created there",
        ),
    ]:
        with pytest.raises(ScenarioError) as info:
            validate_out_path(bad)
        assert str(info.value).startswith(expected)
    assert not (tmp_path / "new").exists()  # nothing is created


# ---------------------------------------------------------------------------- run specs


def test_run_specs_hold_resolved_parameters_and_are_deterministic(tmp_path):
    from fjr_mj.simulator import Impact

    text = (
        SWEEP
        + "disturbances: [{link: 1, at_s: 0.5, torque_Nm: 1}]\n"
        + "monte_carlo: {samples: 2, tolerances: {link.mass: 0.01, motor.inertia: 0.03}}\n"
    )
    a = expand(load_scenario(_write(tmp_path, text)))
    b = expand(load_scenario(_write(tmp_path, text)))
    assert a == b  # every field, the plants included
    s = a[3]
    assert pickle.loads(pickle.dumps(s)) == s
    assert s.plant_params() is s.plant and s.nominal_params() is s.nominal
    assert s.nominal == preset("paper_sec6", 1)
    assert s.id == "003-pd-90deg-link.mass=x0.5-joint.stiffness=4-mc001"
    assert s.applied() == {
        "set": {"joint.stiffness": 4.0},
        "scale": {"link.mass": 0.5, **dict(s.mc_scale)},
    }
    expected = (
        preset("paper_sec6", 1)
        .with_values({"joint.stiffness": 4.0})
        .scaled({"link.mass": 0.5})
        .scaled(dict(s.mc_scale))
    )
    assert s.plant == expected
    assert s.disturbances == (Impact(link=1, at_s=0.5, torque_Nm=1.0, duration_s=0.05),)
    assert s.disturbances[0].to_meta() == {
        "type": "impact",
        "link": 1,
        "at_s": 0.5,
        "torque_Nm": 1.0,
        "duration_s": 0.05,
    }


def test_readme_yaml_tour_loads_as_written():
    readme = Path(__file__).resolve().parents[1] / "README.md"
    text = readme.read_text(encoding="utf-8")
    tour = text[text.index("## A tour of the scenario YAML") :]
    block = tour.split("```yaml\n", 1)[1].split("```", 1)[0]
    data, positions = read_yaml(block, "README.md")
    specs = expand(parse_scenario(data, source="README.md", positions=positions))
    assert len(specs) == 2 * 2 * 3 * 100
    assert specs[0].timestep_s == 5e-4 and specs[0].control_dt_s == 1e-3


def test_long_problem_lists_are_cut_in_the_message_not_in_the_data(tmp_path):
    text = BASE + "".join(f"extra{i}: 1\n" for i in range(12))
    with pytest.raises(ScenarioError) as info:
        load_scenario(_write(tmp_path, text))
    lines = str(info.value).splitlines()
    assert lines[0].endswith(": 12 problems:") and lines[-1] == "  ... and 2 more"
    assert len(lines) == 12 and len(info.value.problems) == 12

"""Scenario validation: the last bad inputs that passed validation and failed later.

Each is refused by the validator, before anything runs, with the key path and the file's
line:column, as a :class:`ScenarioError` (exit 2 on the command line).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from fjr_mj.errors import ScenarioError
from fjr_mj.scenario import expand, load_scenario, parse_scenario

BASE = """\
model: {links: 2, preset: paper_sec6}
controllers:
  - {type: pd, kp: 20, kd: 5}
reference: {type: step, target_deg: 90}
duration_s: 1
"""

DOC = {
    "model": {"links": 2},
    "controllers": [{"type": "pd", "kp": 20.0, "kd": 5.0}],
    "reference": {"type": "step", "target_deg": 90.0},
    "duration_s": 1.0,
}


def _error(tmp_path: Path, text: str) -> str:
    path = tmp_path / "scn.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        expand(load_scenario(path))
    return str(info.value).replace(str(path), "F")


def _doc_error(**keys: object) -> str:
    with pytest.raises(ScenarioError) as info:
        expand(parse_scenario({**DOC, **keys}))
    return str(info.value)


# ---- 1. did you mean ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            BASE.replace("target_deg", "target_dg"),
            "F:4:25: reference.target_dg: unknown key; did you mean target_deg; valid keys:",
        ),
        (BASE + "duraton_s: 2\n", "duraton_s: unknown key; did you mean duration_s;"),
        (
            BASE.replace("preset:", "presett:"),
            "F:1:19: model.presett: unknown key; did you mean preset;",
        ),
        (
            BASE.replace("kd: 5", "kdd: 5"),
            "controllers[0].kdd: unknown setting of controller 'pd'; did you mean kd;",
        ),
    ],
)
def test_unknown_keys_get_the_closest_valid_name(tmp_path, text, expected):
    assert expected in _error(tmp_path, text)


def test_no_suggestion_when_nothing_is_close(tmp_path):
    msg = _error(tmp_path, BASE + "zzzzzz: 1\n")
    assert "zzzzzz: unknown key; valid keys:" in msg
    assert "did you mean" not in msg


# ---- 2. one parameter given two ways ------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            BASE + "overrides:\n  link.mass: 1.0\n  link[1].mass: 2.0\n",
            'F:8:3: overrides["link[1].mass"]: conflicts with overrides["link.mass"]: both '
            "give link[1].mass; give each parameter one way only",
        ),
        (
            BASE + "overrides:\n  link[2].mass: 1.0\n  link[02].mass: 2.0\n",
            'F:8:3: overrides["link[02].mass"]: conflicts with overrides["link[2].mass"]: '
            "both give link[2].mass",
        ),
        (
            BASE + "sweep:\n  scale: {link.mass: [0.5, 2]}\n  set: {link.mass: [1, 2]}\n",
            'F:8:9: sweep.set["link.mass"]: conflicts with sweep.scale["link.mass"]: both give '
            "link.mass",
        ),
        (
            BASE + "sweep:\n  scale:\n    link.mass: [0.5, 2]\n    link[2].mass: [1, 3]\n",
            'F:9:5: sweep.scale["link[2].mass"]: conflicts with sweep.scale["link.mass"]: both '
            "give link[2].mass",
        ),
    ],
)
def test_one_parameter_given_two_ways_is_a_conflict(tmp_path, text, expected):
    assert expected in _error(tmp_path, text)


def test_distinct_joints_and_fields_are_no_conflict(tmp_path):
    text = BASE + "overrides:\n  link[1].mass: 1.0\n  link[2].mass: 0.9\n  motor.inertia: 0.01\n"
    path = tmp_path / "ok.yaml"
    path.write_text(text)
    nominal = load_scenario(path).resolution.nominal
    assert [lk.mass for lk in nominal.links] == [1.0, 0.9]


# ---- 3. labels and names fit the file system and are valid Unicode ------------------------


def test_a_label_too_long_for_the_npz_file_name_is_refused(tmp_path):
    # The id is "000-<label>-90deg": 4 + 251 + 6 = 261 characters, over the 251 that
    # '<id>.npz' (4 more bytes) must keep to fit in 255.
    text = BASE.replace("kd: 5}", "kd: 5, label: " + "a" * 251 + "}")
    msg = _error(tmp_path, text)
    assert msg.startswith("F:3:31: controllers[0].label: makes a run id of 261 characters")
    assert "must fit a file name of 255 bytes" in msg


def test_the_longest_id_that_fits_is_accepted(tmp_path):
    # "000-" + label + "-90deg": 4 + L + 6 = 251 at L = 241.
    path = tmp_path / "ok.yaml"
    path.write_text(BASE.replace("kd: 5}", "kd: 5, label: " + "a" * 241 + "}"))
    (spec,) = expand(load_scenario(path))
    assert len(f"{spec.id}.npz".encode()) == 255


def test_a_lone_surrogate_in_the_name_is_refused_with_its_key_path(tmp_path):
    msg = _error(tmp_path, BASE + 'name: "ab\\ud800"\n')
    assert msg == (
        "F:6:1: name: expected valid Unicode text, got a lone surrogate '\\ud800' at character 3"
    )
    assert "lone surrogate" in _doc_error(description="x\udfff")
    msg.encode("utf-8")  # the message itself can be printed


def test_a_surrogate_in_a_key_is_printed_escaped():
    msg = _doc_error(overrides={"link.\ud800": 1.0})
    msg.encode("utf-8")
    assert 'overrides["link.\\ud800"]' in msg


def test_a_name_over_255_bytes_is_refused():
    assert "name: expected at most 255 bytes of UTF-8, got 256" in _doc_error(name="é" * 128)
    expand(parse_scenario({**DOC, "name": "é" * 127 + "a"}))  # 255 bytes: fine


# ---- 4. integers bounded by size ----------------------------------------------------------

HUGE = "1" * 5000  # Python refuses to convert a decimal string of more than 4300 digits


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (BASE + f"seed: {HUGE}\n", "F:6:1: seed: an integer of 5000 digits; expected at most 1000"),
        (
            BASE.replace("duration_s: 1", f"duration_s: {HUGE}"),
            "F:5:1: duration_s: an integer of 5000 digits",
        ),
        (
            BASE.replace("links: 2", f"links: {HUGE}"),
            "F:1:9: model.links: an integer of 5000 digits",
        ),
        (
            BASE + f"monte_carlo: {{samples: {HUGE}}}\n",
            "F:6:15: monte_carlo.samples: an integer of 5000 digits",
        ),
        (
            BASE + "overrides: {" + "1" * 1001 + ": 1}\n",
            "F:6:13: overrides: a key that is an integer of 1001 digits",
        ),
        (BASE + "seed: 9223372036854775808\n", "F:6:1: seed: expected a value less than or equal"),
    ],
)
def test_huge_integers_are_clean_errors(tmp_path, text, expected):
    assert expected in _error(tmp_path, text)


def test_huge_integers_from_python_data_are_clean_errors():
    for key in ("seed", "duration_s"):
        msg = _doc_error(**{key: 10**5000})
        assert f"{key}: expected a number within the float range" in msg
    assert "model.links: expected a value less than or equal to 7" in _doc_error(
        model={"links": 10**100}
    )


def test_the_largest_seed_is_accepted(tmp_path):
    path = tmp_path / "ok.yaml"
    path.write_text(BASE + "seed: 9223372036854775807\n")
    assert load_scenario(path).scenario.seed == 2**63 - 1


# ---- 5. physical values MuJoCo accepts ----------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            BASE + "overrides: {link.mass: 1.0e-300}\n",
            'F:6:13: overrides["link.mass"]: link[1].mass: expected at least 1e-06',
        ),
        (
            BASE + 'overrides: {"link[2].length": 1.0e-9}\n',
            'overrides["link[2].length"]: link[2].length: expected at least 1e-05',
        ),
        (BASE + "sweep:\n  set: {link.mass: [1, 1.0e-300]}\n", "F:6:1: sweep: point"),
    ],
)
def test_values_below_what_mujoco_compiles_are_refused(tmp_path, text, expected):
    msg = _error(tmp_path, text)
    assert expected in msg
    assert "expected at least" in msg


def test_the_bounds_themselves_compile_in_mujoco():
    # The bounds are MuJoCo's own floors times a margin: a model at the bounds compiles.
    from fjr_mj.model import build_model
    from fjr_mj.params import MIN_LINK_LENGTH_M, MIN_LINK_MASS_KG, preset

    p = preset("paper_sec6", 2).with_values(
        {"link.mass": MIN_LINK_MASS_KG, "link.com": 0.0, "link.length": MIN_LINK_LENGTH_M}
    )
    assert build_model(p).nbody > 0


@pytest.mark.parametrize(
    "extra",
    [
        'name: "a\\udfffb"\n',
        f"seed: {HUGE}\n",
        "overrides:\n  link.mass: 1.0e-300\n",
        "overrides:\n  link.mass: 1.0\n  link[1].mass: 2.0\n",
        "duraton_s: 2\n",
    ],
)
def test_the_command_line_exits_2_with_file_line_and_column(tmp_path, capsys, extra):
    from fjr_mj.cli import main

    path = tmp_path / "scn.yaml"
    path.write_text(BASE + extra, encoding="utf-8")
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert re.search(rf"{re.escape(str(path))}:[678]:\d+: ", err), err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == [path]  # nothing written


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (BASE.replace("type: pd", "type: pdd"), "unknown controller type 'pdd'; did you mean pd;"),
        (BASE.replace("type: step", "type: stpe"), "unknown type 'stpe'; did you mean step;"),
        (
            BASE + "overrides: {link.mas: 1.0}\n",
            "unknown field 'mas' of 'link'; did you mean mass; valid fields:",
        ),
        (
            BASE + "overrides: {lnk.mass: 1.0}\n",
            "unknown group 'lnk'; did you mean link; valid groups:",
        ),
    ],
)
def test_unknown_types_and_parameter_names_get_the_closest_name(tmp_path, text, expected):
    assert expected in _error(tmp_path, text)

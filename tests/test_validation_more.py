"""Scenario validation: the last bad inputs that passed validation and failed later.

Each is refused by the validator, before anything runs, with the key path and the file's
line:column, as a :class:`ScenarioError` (exit 2 on the command line).
"""

from __future__ import annotations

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

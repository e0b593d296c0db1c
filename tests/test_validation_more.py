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

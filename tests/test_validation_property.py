"""Property tests of the scenario validator (hypothesis): any generated document or YAML text
either validates or is refused as a :class:`ScenarioError` whose problems carry key paths and
whose message can be printed; never another exception.
"""

from __future__ import annotations

import pytest

from fjr_mj.errors import ScenarioError
from fjr_mj.scenario import expand, load_scenario, parse_scenario

hypothesis = pytest.importorskip("hypothesis")
st = hypothesis.strategies

BASE = """\
model: {links: 2, preset: paper_sec6}
controllers:
  - {type: pd, kp: 20, kd: 5}
reference: {type: step, target_deg: 90}
duration_s: 0.01
"""


#: Keys the validator knows, by section, and a few near-misses.
KEYS = {
    "": ["name", "description", "model", "overrides", "controllers", "reference", "initial",
         "disturbances", "duration_s", "timestep_s", "control_dt_s", "integrator", "sweep",
         "monte_carlo", "metrics", "seed", "target_dg"],
    "model": ["links", "preset", "lnks"],
    "reference": ["type", "target_deg", "ramp_s", "start_s", "amplitude_deg", "frequency_hz",
                  "offset_deg", "phase_deg", "frequencies_hz", "phases_deg"],
    "controllers": ["type", "kp", "kd", "ki", "label", "kpp"],
    "monte_carlo": ["samples", "seed", "tolerances"],
    "sweep": ["scale", "set"],
    "overrides": ["link.mass", "link[1].mass", "link[2].length", "motor.voltage_limit",
                  "joint.stiffness", "link[9].mass", "world.gravity"],
}  # fmt: skip

_text = st.text(st.characters(codec=None, exclude_categories=()), max_size=8)  # surrogates too
_number = st.one_of(
    st.integers(-(10**6), 10**6),
    st.integers(min_value=10**300, max_value=10**4000),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, 1e-300, -1.0, 0.5, 90.0, 2.0**63]),
)
_scalar = st.one_of(_number, _text, st.none(), st.booleans(), st.sampled_from(["pd", "step"]))
_value = st.recursive(
    _scalar,
    lambda inner: st.one_of(
        st.lists(inner, max_size=3), st.dictionaries(st.one_of(_text, st.sampled_from(
            KEYS["overrides"] + KEYS["reference"])), inner, max_size=3)
    ),
    max_leaves=6,
)  # fmt: skip

#: Values a known key often takes, so that some documents validate.
_plausible = st.sampled_from(
    [1, 2, 0.5, 0.002, 90.0, 30.0, [0.5, 2.0], [1.0, 1.1], "paper_sec6", "pd", "RK4", None]
)


@st.composite
def _document(draw: object) -> dict:
    doc = {
        "model": {"links": 2},
        "controllers": [{"type": "pd", "kp": 20.0, "kd": 5.0}],
        "reference": {"type": "step", "target_deg": 90.0},
        "duration_s": 0.01,
    }
    for _ in range(draw(st.integers(0, 3))):  # type: ignore[operator]
        section = draw(st.sampled_from(sorted(KEYS)))  # type: ignore[operator]
        known = st.sampled_from(KEYS[section])
        key = draw(st.one_of(known, known, known, _text))  # type: ignore[operator]
        value = draw(st.one_of(_plausible, _plausible, _value))  # type: ignore[operator]
        if section == "":
            doc[key] = value
        elif section == "controllers":
            old = doc["controllers"]
            first = old[0] if isinstance(old, list) and old and isinstance(old[0], dict) else {}
            doc["controllers"] = [{**first, key: value}]
        else:
            old = doc.get(section)
            doc[section] = {**(old if isinstance(old, dict) else {}), key: value}
    return doc


@hypothesis.settings(max_examples=100, deadline=None, database=None)
@hypothesis.given(_document())
def test_any_document_validates_or_is_refused_with_a_key_path(doc):
    try:
        expand(parse_scenario(doc))
    except ScenarioError as e:
        assert e.problems, str(e)
        for p in e.problems:
            assert isinstance(p.path, tuple) and p.message
        str(e).encode("utf-8")  # printable: no lone surrogate in the message


#: YAML fragments appended to a valid file: syntax, tags, anchors, odd numbers and characters.
_TOKENS = st.sampled_from(
    ["seed", "name", "duration_s", "links", "model", "overrides", "link.mass", ":", " ", "\n",
     "  ", "\t", "{", "}", "[", "]", ",", "-", "?", "|", ">", "#", "'", '"', "1", "1e-300",
     "0x1F", "0o7", "1_000", "+1", "-0", ".inf", ".nan", "~", "null", "true", "2001-12-14",
     "!!int", "!!binary", "!!python/object", "&a", "*a", "<<", "%YAML 1.1", "---", "...",
     "\\ud800", "\\x00", "é", "\u2028", "\ufeff", "1" * 1200]
)  # fmt: skip


@hypothesis.settings(
    max_examples=100,
    deadline=None,
    database=None,
    suppress_health_check=[hypothesis.HealthCheck.function_scoped_fixture],
)
@hypothesis.given(st.lists(_TOKENS, max_size=15))
def test_any_yaml_text_validates_or_is_refused_as_a_scenario_error(tmp_path, tokens):
    path = tmp_path / "scn.yaml"
    path.write_text(BASE + "".join(tokens) + "\n")
    try:
        expand(load_scenario(path))
    except ScenarioError as e:
        str(e).encode("utf-8")
        assert str(e).startswith(str(path))

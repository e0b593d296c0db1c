"""Scenario files: read (YAML 1.2), validated once, resolved, and expanded into runs.

A scenario file parses into the frozen, typed :class:`Scenario` (:mod:`.schema`: pydantic,
unknown keys refused, defaults and bounds in the schema), is resolved against the physics
(:mod:`.resolve`); loading returns the three together with the file's positions as a
:class:`Loaded`, which expands (:mod:`.expand`, no simulation) into one :class:`RunSpec` per
controller × reference target × sweep point × Monte Carlo sample. Errors are
:class:`~fjr_mj.errors.ScenarioError`: every problem found, each with file, line, column, key
path and what was expected (:class:`Problem`). The keys and the rules: docs/design.md, section
'Scenario files', and the README's tour of the scenario YAML.
"""

from __future__ import annotations

from fjr_mj.model import INTEGRATORS
from fjr_mj.scenario.expand import RunSpec, expand, jsonable
from fjr_mj.scenario.load import (
    MAX_DEPTH,
    MAX_FILE_BYTES,
    MAX_NODES,
    load_scenario,
    parse_scenario,
    read_yaml,
    with_duration,
)
from fjr_mj.scenario.loaded import Loaded
from fjr_mj.scenario.paths import (
    builtin_scenarios,
    locate_scenario,
    resolve_scenario_path,
    validate_out_path,
)
from fjr_mj.scenario.problems import Problem
from fjr_mj.scenario.schema import MAX_CONTROL_SAMPLES, MAX_PHYSICS_STEPS, MAX_RUNS, Scenario

__all__ = [
    "Scenario",
    "Loaded",
    "RunSpec",
    "Problem",
    "INTEGRATORS",
    "MAX_FILE_BYTES",
    "MAX_DEPTH",
    "MAX_NODES",
    "MAX_PHYSICS_STEPS",
    "MAX_CONTROL_SAMPLES",
    "MAX_RUNS",
    "load_scenario",
    "parse_scenario",
    "read_yaml",
    "expand",
    "with_duration",
    "jsonable",
    "builtin_scenarios",
    "locate_scenario",
    "resolve_scenario_path",
    "validate_out_path",
]

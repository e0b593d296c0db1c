"""Scenario files: read (YAML 1.2), validated once, resolved, and expanded into runs.

A scenario file parses into the frozen, typed :class:`Scenario` (:mod:`.schema`: pydantic,
unknown keys refused, defaults and bounds in the schema), is resolved against the physics
(:mod:`.resolve`: parameter names, RobotParams consistency, controller settings and designs,
list shapes), and expands (:mod:`.expand`) into one :class:`RunSpec` per controller ×
reference target × sweep point × Monte Carlo sample::

    name: step_pd                       # optional, defaults to the file stem
    description: ...                    # optional, free text
    model: {links: 1, preset: paper_sec6}
    overrides: {friction.coulomb: 0.1, motor.voltage_limit: 24, "link[2].mass": 0.5}
    controllers:
      - {type: pd, kp: 20, kd: 5}       # `type` picks the law, the rest are its settings
      - {type: pd, label: soft, kp: 5}  # optional `label` names it in run ids and tables
    reference: {type: step, target_deg: [90, 180]}
    initial: {q_link_deg: [0]}         # or {at_reference: true}: at rest at each run's set-point
    disturbances:
      - {type: impact, link: 1, at_s: 4.0, torque_Nm: 3.0, duration_s: 0.05}
    duration_s: 10
    timestep_s: 5e-4
    control_dt_s: 1e-3
    integrator: RK4
    sweep: {scale: {link.mass: [0.5, 1.0, 1.5]}, set: {joint.stiffness: [3, 4]}}
    monte_carlo: {samples: 20, seed: 1, tolerances: {link.mass: 0.09}}
    calibrate: {metric: peak_voltage_V, target: 60, on: {target_deg: 180}}  # fjr_mj.calibration
    seed: 0

Reference targets (``target_deg`` of ``step`` and ``smooth_step``):

- a number: one run, every link commanded to it;
- a list: one run per entry; an entry is a number (every link at that angle) or a list of
  one angle per link. On a model of two or more links a list of numbers only is refused as
  ambiguous: ``[[90, 45]]`` is one run with per-link targets, ``[[90, 90], [45, 45]]`` two.

Errors are :class:`~fjr_mj.errors.ScenarioError`: every problem found, each with the file,
line and column, key path (``controllers[0].kp``, ``overrides["link[3].mass"]``) and what was
expected; ``ScenarioError.problems`` holds them as :class:`Problem` data.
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

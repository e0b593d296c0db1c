"""Shared fixtures: parameter presets, a step reference and a controller that raises."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from fjr_mj.controllers.base import ReferenceSample
from fjr_mj.controllers.pd import PDSettings
from fjr_mj.controllers.registry import CONTROLLERS, ControllerType
from fjr_mj.params import RobotParams, preset


class StepReference:
    """q_ref(t) = target for t ≥ at_s, else initial (all derivatives zero)."""

    def __init__(
        self, target: Sequence[float] | float, *, at_s: float = 0.0, initial: float = 0.0
    ) -> None:
        self.target = np.atleast_1d(np.asarray(target, dtype=float))
        self.at_s = at_s
        n = self.target.shape[0]
        self._after = ReferenceSample(q=self.target, derivatives=np.zeros((0, n)))
        self._before = ReferenceSample(q=np.full(n, float(initial)), derivatives=np.zeros((0, n)))

    def sample(self, t: float) -> ReferenceSample:
        return self._after if t >= self.at_s else self._before


@pytest.fixture
def paper_table() -> RobotParams:
    """paper_table preset, one link (friction on: DEFAULT_FRICTION)."""
    return preset("paper_table")


@pytest.fixture
def paper_table_frictionless() -> RobotParams:
    """paper_table preset, one link, Feeny–Moon friction off."""
    return preset("paper_table").with_values({"friction.coulomb": 0.0})


@pytest.fixture
def step_reference() -> type[StepReference]:
    """The StepReference class: ``step_reference([np.pi / 2])``."""
    return StepReference


# The longest cases of the default run, kept to `pytest -m slow` (CI's second step runs them)
# so that the README's `pytest` stays near 90 s on 2 cores: each entry is a test id prefix.
@pytest.fixture
def register_raising_controller(monkeypatch: pytest.MonkeyPatch) -> object:
    """``register(after_s)``: registers controller type ``raises`` for this test, which
    commands 0 V and raises ``RuntimeError("controller exploded")`` once t > after_s."""

    def register(after_s: float) -> None:
        class Raises:
            def __init__(self, nominal: object, settings: object, control_dt: float) -> None:
                pass

            def reset(self) -> None:
                pass

            def __call__(self, meas: object, ref: object) -> np.ndarray:
                if meas.t > after_s:  # type: ignore[attr-defined]
                    raise RuntimeError("controller exploded")
                return np.zeros(1)

            def info(self) -> dict[str, str]:
                return {"type": "raises"}

        monkeypatch.setitem(CONTROLLERS, "raises", ControllerType("raises", PDSettings, Raises, ""))

    return register


SLOW_IN_DEFAULT_RUN = (
    "tests/test_scenario_files.py::test_scenario_file[paper/fig05_07_matched.yaml]",
    "tests/test_integral.py::test_constant_mismatch_is_removed_from_a_start_outside_any_band",
    "tests/test_hinf_controllers.py::test_nl_hinf_degrades_far_from_expansion_point",
    "tests/test_fl.py::test_paper_mode_with_coupling_damping_tracks_poorly",
    "tests/test_fl.py::test_exact_loop_stable_under_20_percent_errors_sec6",
    "tests/test_fl.py::test_hinf_and_lqr_outer_loops",
    "tests/test_sweep_robust.py::test_sigint_to_the_group_then_resume_equals_an_uninterrupted_run",
    "tests/test_calibration.py::test_every_controller_hits_the_target_within_the_tolerance",
    "tests/test_simulator.py::test_single_link_matches_independent_ode[friction_on_impact_1ms]",
    "tests/test_linear.py::test_measured_frequency_response",
    # the baselines' longest closed loops (12 s, 8 s); their loop poles, load balances and
    # batch rows stay in the default run
    "tests/test_pid.py::test_removes_mismatch_and_load_without_overshoot_kick",
    "tests/test_lqr_integral.py::test_n_link_model_integral_removes_mismatch",
    # the quick reproduction fixture (~10 s); test_reproduction_committed.py renders and
    # re-judges the committed report in the default run
    "tests/test_reproduce.py::test_output_layout",
    "tests/test_reproduce.py::test_every_claim_row_is_measured_with_finite_numbers",
    "tests/test_reproduce.py::test_a_row_regenerated_from_summary_matches_what_reproduce_wrote",
    "tests/test_reproduce.py::test_markdown_tables_are_read_from_the_runs",
)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.nodeid.startswith(SLOW_IN_DEFAULT_RUN):
            item.add_marker(pytest.mark.slow)

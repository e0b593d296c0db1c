"""Batched stepping: a batch of runs against the same runs one at a time.

A run in a batch must give the trajectory it gives alone: the physics is the same (a
``mujoco.batch.Batch`` is bit-identical to one MjData per simulation) and so is every
controller's arithmetic per row, except where a controller contracts rows with BLAS (then to
round-off). Divergence is per simulation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_mj.controllers.base import Measurement, ReferenceSample
from fjr_mj.controllers.registry import build_controller
from fjr_mj.errors import ParameterError
from fjr_mj.params import preset
from fjr_mj.reference import SmoothStepReference, StepReference
from fjr_mj.scenario import expand, parse_scenario
from fjr_mj.simulator import BatchSimulator, Impact, RunStatus, Simulator
from fjr_mj.sweep import run_all, run_one

ARRAYS = ("t", "q_link", "dq_link", "q_motor", "dq_motor", "voltage", "voltage_command", "q_ref")


def _assert_same(a, b, atol: float = 0.0) -> None:
    assert a.status == b.status and a.reason == b.reason
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        if atol == 0.0:
            np.testing.assert_array_equal(x, y, err_msg=name)
        else:
            np.testing.assert_allclose(x, y, rtol=0, atol=atol, err_msg=name)
    assert a.meta == b.meta


def _four_runs():
    base = preset("paper_sec6")
    plants = [
        base,
        base.scaled({"link.mass": 1.3}),
        base.with_values({"friction.coulomb": 0.3, "motor.voltage_limit": 12.0}),
        base.scaled({"joint.stiffness": 0.8}),
    ]
    refs = [
        StepReference((math.radians(90),)),
        StepReference((math.radians(60),)),
        SmoothStepReference((0.0,), (math.radians(120),), ramp_s=0.4),
        StepReference((math.radians(90),)),
    ]
    initial = [None, np.array([0.2]), None, np.array([-0.3])]
    impacts = [(), (Impact(link=1, at_s=0.2, torque_Nm=2.0, duration_s=0.05),), (),
               (Impact(link=1, at_s=0.1005, torque_Nm=-1.0, duration_s=0.0125),)]  # fmt: skip
    return base, plants, refs, initial, impacts


def test_a_batch_gives_each_run_its_single_run_trajectory_bit_for_bit() -> None:
    # Different plants (so different compiled models, friction included), references, initial
    # states and impacts in one batch; one pd object drives all four.
    base, plants, refs, initial, impacts = _four_runs()
    ctrl = build_controller("pd", base, 0.001, {"kp": 40.0, "kd": 20.0})
    sim = BatchSimulator(plants, nthread=2)
    # the plants' differences are per-simulation fields of one model, friction text included
    # (the plugin must notice the change of configuration under the same model)
    assert {"body_mass", "plugin_attr", "actuator_ctrlrange"} <= set(sim.per_sim_fields)
    batch = sim.run([ctrl] * 4, refs, duration_s=0.5, initial_q=initial, disturbances=impacts)
    for i, res in enumerate(batch):
        alone = Simulator(plants[i]).run(
            build_controller("pd", base, 0.001, {"kp": 40.0, "kd": 20.0}),
            refs[i],
            duration_s=0.5,
            initial_q=initial[i],
            disturbances=impacts[i],
        )
        _assert_same(res, alone)
    # the runs really differ (a batch that gave every row row 0's answer would fail above too)
    assert len({float(r.q_link[-1, 0]) for r in batch}) == 4
    assert batch[2].voltage.max() <= 12.0 < batch[2].voltage_command.max()


def test_thread_count_does_not_change_results() -> None:
    base, plants, refs, initial, impacts = _four_runs()

    def run(nthread: int):
        ctrl = build_controller("pd", base, 0.001, {})
        return BatchSimulator(plants, nthread=nthread).run(
            [ctrl] * 4, refs, duration_s=0.3, initial_q=initial, disturbances=impacts
        )

    for a, b in zip(run(1), run(2), strict=True):
        _assert_same(a, b)


class _NaNAfter:
    """A plain (scalar) controller: zero volts, then NaN from t_bad on."""

    def __init__(self, t_bad: float) -> None:
        self.t_bad = t_bad

    def __call__(self, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
        return np.array([math.nan if meas.t >= self.t_bad else 0.0])


def test_divergence_stops_only_the_simulation_that_diverged() -> None:
    base = preset("paper_sec6")
    ctrls = [_NaNAfter(1.0), _NaNAfter(0.1005), _NaNAfter(1.0)]
    out = BatchSimulator([base] * 3).run(ctrls, [StepReference((0.0,))] * 3, duration_s=0.3)
    assert [r.status for r in out] == [RunStatus.COMPLETED, RunStatus.DIVERGED,
                                       RunStatus.COMPLETED]  # fmt: skip
    assert "NaN or inf in controller output at t=0.101 s" in out[1].reason
    assert len(out[1].t) == 101 and len(out[0].t) == 300
    alone = Simulator(base).run(_NaNAfter(1.0), StepReference((0.0,)), duration_s=0.3)
    _assert_same(out[0], alone)
    _assert_same(out[2], alone)


class _Push:
    """A plain controller with positive speed feedback V = gain θ' (unstable for gain > Kb)."""

    def __init__(self, gain: float) -> None:
        self.gain = gain

    def __call__(self, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
        return self.gain * meas.dtheta + 1.0


def test_a_run_that_leaves_the_state_bounds_stops_alone() -> None:
    # Row 1 feeds its motor speed back positively (gain 1e3 V s/rad against Kb = 5.62): its
    # speeds pass the 1e4 rad/s bound within a second, while row 0 goes on.
    base = preset("paper_sec6")
    ref = StepReference((0.0,))
    out = BatchSimulator([base, base]).run([_Push(0.0), _Push(1e3)], [ref, ref], duration_s=1.0)
    assert out[0].status is RunStatus.COMPLETED and len(out[0].t) == 1000
    assert out[1].status is RunStatus.DIVERGED and "speeds beyond the bound" in out[1].reason
    assert 0 < len(out[1].t) < 1000
    assert np.all(np.isfinite(out[1].dq_motor))
    _assert_same(out[0], Simulator(base).run(_Push(0.0), ref, duration_s=1.0))


def test_a_batch_steps_one_structure() -> None:
    with pytest.raises(ParameterError, match=r"link counts \[1, 2\]"):
        BatchSimulator([preset("paper_sec6", 1), preset("paper_sec6", 2)])
    sim = BatchSimulator([preset("paper_sec6")] * 2)
    ctrl = build_controller("pd", preset("paper_sec6"), 0.001, {})
    with pytest.raises(ParameterError, match=r"references: expected one entry per simulation"):
        sim.run([ctrl, ctrl], [StepReference((0.0,))], duration_s=0.1)


CONTROLLERS = [
    ("pd", 1, {}),
    ("pd", 1, {"gravity_compensation": False}),
    ("lqr", 1, {}),
    ("lqr", 2, {}),
    ("fl", 1, {"linearization": "paper"}),
    ("fl", 1, {"linearization": "exact"}),
    ("fl", 1, {"linearization": "exact", "outer": {"type": "poles", "integral": True}}),
    ("fl", 2, {"linearization": "exact"}),
    ("fl_hinf", 1, {}),
    ("fl_hinf", 1, {"linearization": "exact"}),
    ("fl_hinf", 2, {}),
    ("nl_hinf", 1, {}),
    ("nl_hinf", 1, {"cancel_friction": True}),
]


@pytest.mark.parametrize(("law", "links", "settings"), CONTROLLERS)
def test_batched_sweep_equals_each_run_alone_for_every_controller(law, links, settings) -> None:
    # A Monte Carlo plus two set-points through fjr_mj.sweep: run_all steps them as one batch
    # (one controller object on (nsim, n) arrays), run_one as batches of one. Elementwise laws
    # give the same bits; a law that contracts rows with BLAS may differ by round-off, far
    # below 1e-12 rad after 0.3 s (the loops are contracting and the trajectories smooth).
    target = [[60.0, 30.0], [90.0, 45.0]] if links == 2 else [60.0, 120.0]
    data = {
        "name": "batch_vs_single",
        "model": {"links": links, "preset": "paper_sec6"},
        "controllers": [{"type": law, **settings}],
        "reference": {"type": "step", "target_deg": target},
        "duration_s": 0.3,
        "monte_carlo": {"samples": 3, "seed": 4},
    }
    specs = expand(parse_scenario(data, source="<test>"))
    assert len(specs) == 6
    batched = run_all(specs, progress=False)
    for spec, b in zip(specs, batched, strict=True):
        alone = run_one(spec)
        assert b.status == alone.status == "completed", (b.reason, alone.reason)
        _assert_same(b.result, alone.result, atol=1e-12)


def test_a_bare_function_is_a_controller() -> None:
    # (measurement, reference) -> volts, no reset or info: a PD written inline
    p = preset("paper_sec6")
    res = Simulator(p).run(
        lambda m, r: 30.0 * (r.q - m.theta) - 10.0 * m.dtheta + 3.0,
        StepReference((0.5,)),
        duration_s=0.2,
    )
    assert res.status is RunStatus.COMPLETED
    np.testing.assert_allclose(res.voltage_command[0], 30.0 * 0.5 + 3.0, rtol=1e-15)


def test_mismatched_link_counts_are_a_clear_error() -> None:
    p2 = preset("paper_sec6", 2)
    with pytest.raises(ParameterError, match="reference: expected 2 commanded link angles"):
        Simulator(p2).run(lambda m, r: np.zeros(2), StepReference((0.5,)), duration_s=0.1)
    with pytest.raises(ParameterError, match="controller output: expected 2 voltages"):
        Simulator(p2).run(lambda m, r: np.zeros(1), StepReference((0.5, 0.1)), duration_s=0.1)

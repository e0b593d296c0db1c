"""The ``load`` disturbance: a constant external link torque over an interval.

Its physics is checked by static equilibrium: under the motor-side PD of
:mod:`fjr_mj.controllers.pd` (no integral), a constant load τ_L moves the rest point by
Δq = τ_L / k_loop, with the loop's static stiffness k_loop derived here from the plant's
equations at rest (no code of the controller or the simulator involved).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fjr_mj.controllers.pd import PDController, PDSettings
from fjr_mj.errors import ParameterError, ScenarioError
from fjr_mj.params import preset
from fjr_mj.reference import StepReference
from fjr_mj.runhash import run_hash
from fjr_mj.scenario import expand, parse_scenario, with_duration
from fjr_mj.simulator import BatchSimulator, Impact, Load, simulate
from fjr_mj.sweep import run_meta, run_one

KP, KD = 80.0, 15.0
TAU_L = 0.05  # N m: small, so that the linearisation's neglected terms stay small
FROM_S, T_END = 2.0, 12.0
CONTROL_DT = 0.001


def _loop_stiffness(p, q_d: float) -> tuple[float, float]:
    """k_loop (N m/rad) at the set-point q_d, and m g lc (N m), from the equations at rest.

    At rest (all speeds zero) back-EMF, viscous and Feeny–Moon friction (f2(0) = 0) vanish, so
    the motor's torque c V (c = Km / R, the link-side gain of the geared DC motor) equals the
    spring's K (θ − q), and the link's gravity m g lc sin q equals the spring torque plus the
    load. The PD law gives V = kp (θ_d − θ) + g(q_d)/c with θ_d = q_d + g(q_d)/K. Writing
    q = q_d + Δq, θ = θ_d + Δθ: the motor balance gives K (Δθ − Δq) = −c kp Δθ, so
    Δθ = K Δq / (K + c kp) and the spring torque is g(q_d) − k_s Δq with
    k_s = K c kp / (K + c kp) (the spring in series with the servo's stiffness c kp). The
    link balance m g lc sin(q_d + Δq) = g(q_d) − k_s Δq + τ_L, linearised, gives
    τ_L = (m g lc cos q_d + k_s) Δq.
    """
    link, joint, motor = p.links[0], p.joints[0], p.motors[0]
    c = motor.torque_constant / motor.resistance
    K = joint.stiffness
    k_s = K * c * KP / (K + c * KP)
    mglc = link.mass * p.world.gravity * link.com
    return mglc * math.cos(q_d) + k_s, mglc


def _exact_offset(p, q_d: float, tau: float) -> float:
    """The same rest point without linearising: m g lc (sin(q_d + Δq) − sin q_d) + k_s Δq = τ_L,
    solved by Newton's method (monotone in Δq here, k_loop > 0)."""
    k_loop, mglc = _loop_stiffness(p, q_d)
    k_s = k_loop - mglc * math.cos(q_d)
    dq = tau / k_loop
    for _ in range(50):
        f = mglc * (math.sin(q_d + dq) - math.sin(q_d)) + k_s * dq - tau
        dq -= f / (mglc * math.cos(q_d + dq) + k_s)
    return dq


@pytest.fixture(scope="module")
def batch():
    """One batch: loads at the hanging and the 60° set-points, a released load, no load, and
    the impact of the same torque and interval as the released load."""
    p = preset("paper_sec6", 1)
    ctrl = PDController(p, PDSettings(kp=KP, kd=KD), CONTROL_DT)
    cases = [
        (0.0, (Load(link=1, torque_Nm=TAU_L, from_s=FROM_S),)),
        (math.radians(60), (Load(link=1, torque_Nm=TAU_L, from_s=FROM_S),)),
        (math.radians(60), (Load(link=1, torque_Nm=-0.6, from_s=FROM_S, until_s=6.0),)),
        (math.radians(60), ()),
        (math.radians(60), (Impact(link=1, at_s=FROM_S, torque_Nm=-0.6, duration_s=4.0),)),
    ]
    sim = BatchSimulator([p] * len(cases), control_dt_s=CONTROL_DT)
    res = sim.run(
        [ctrl] * len(cases),
        [StepReference((q,)) for q, _ in cases],
        duration_s=T_END,
        initial_q=[[q] for q, _ in cases],
        disturbances=[d for _, d in cases],
    )
    return p, ctrl, cases, res


@pytest.mark.parametrize("case", [0, 1])
def test_steady_offset_is_the_load_over_the_loop_stiffness(batch, case):
    p, _, cases, res = batch
    q_d = cases[case][0]
    r = res[case]
    assert r.status.value == "completed"
    k_loop, mglc = _loop_stiffness(p, q_d)
    dq_lin = TAU_L / k_loop
    dq = float(r.q_link[-1, 0] - q_d)
    # Before the load the loop rests at q_d exactly (it starts there, gravity compensated).
    before = r.t < FROM_S
    assert np.max(np.abs(r.q_link[before, 0] - q_d)) < 1e-9
    # (1) Against the exact rest point: what is left is the transient, which decays with the
    # loop's slowest pole (fjr_mj.linear.closed_loop_statespace at these gains: -2.01 s^-1
    # hanging, -1.60 s^-1 at 60°): by e^{-1.6 · 10 s} ≈ 1e-7 of Δq over the 10 s under load;
    # RK4's fixed point is the ODE's, so the time step adds no error at rest. rtol 1e-6.
    assert dq == pytest.approx(_exact_offset(p, q_d, TAU_L), rel=1e-6)
    # (2) Against τ_L / k_loop: the linearisation drops m g lc (sin q_d Δq²/2 + cos q_d Δq³/6)
    # of the torque balance, i.e. a relative error of that over k_loop Δq (2.5e-3 at 60°,
    # 7e-6 hanging); the tolerance is twice that bound.
    bound = mglc * (abs(math.sin(q_d)) * dq_lin / 2 + dq_lin**2 / 6) / k_loop
    assert dq == pytest.approx(dq_lin, rel=2 * bound)
    assert dq > 0  # a positive torque pushes along +q


def test_a_released_load_lets_the_loop_return_and_equals_the_same_impact(batch):
    _, _, cases, res = batch
    q_d = cases[2][0]
    released, none, impact = res[2], res[3], res[4]
    during = (released.t > 5.0) & (released.t < 6.0)
    assert np.all(released.q_link[during, 0] < q_d - 0.05)  # pushed back by 0.6 N m
    # 6 s after the release the transient has decayed with the slowest pole, -1.60 s^-1 at
    # 60° (see above), from the ~0.15 rad offset: 0.15 e^{-9.6} ≈ 1.0e-5 rad; 3e-5 allows for
    # the mode's share of the offset.
    assert abs(released.q_link[-1, 0] - q_d) < 3e-5
    assert np.max(np.abs(none.q_link[:, 0] - q_d)) < 1e-9  # no load: at rest throughout
    # A load over [2, 6) s is the torque of an impact at 2 s lasting 4 s, step for step.
    np.testing.assert_array_equal(released.q_link, impact.q_link)
    np.testing.assert_array_equal(released.voltage, impact.voltage)
    assert released.meta["disturbances"] == [
        {"type": "load", "link": 1, "torque_Nm": -0.6, "from_s": 2.0, "until_s": 6.0}
    ]


def test_the_single_run_path_equals_the_batch(batch):
    p, _, cases, res = batch
    for i in (1, 2):
        q_d, dists = cases[i]
        one = simulate(
            p,
            PDController(p, PDSettings(kp=KP, kd=KD), CONTROL_DT),
            StepReference((q_d,)),
            duration_s=T_END,
            control_dt_s=CONTROL_DT,
            initial_q=[q_d],
            disturbances=dists,
        )
        np.testing.assert_array_equal(one.q_link, res[i].q_link)
        np.testing.assert_array_equal(one.voltage, res[i].voltage)


def test_load_rejects_bad_values():
    with pytest.raises(ParameterError, match="load.until_s"):
        Load(link=1, torque_Nm=1.0, from_s=2.0, until_s=2.0)
    with pytest.raises(ParameterError, match="load.from_s"):
        Load(link=1, torque_Nm=1.0, from_s=-1.0)
    with pytest.raises(ParameterError, match="load.link"):
        Load(link=0, torque_Nm=1.0)
    with pytest.raises(ParameterError, match="load.torque_Nm"):
        Load(link=1, torque_Nm=math.inf)
    p = preset("paper_sec6", 1)
    with pytest.raises(ParameterError, match="load.link: link 2 out of range"):
        simulate(p, PDController(p, PDSettings(), CONTROL_DT), StepReference((0.0,)),
                 duration_s=0.01, disturbances=[Load(link=2, torque_Nm=1.0)])  # fmt: skip


# --------------------------------------------------------------------------------------------
# The scenario key
# --------------------------------------------------------------------------------------------

SCENARIO = {
    "name": "load_test",
    "model": {"links": 2, "preset": "paper_sec6"},
    "controllers": [{"type": "pd", "kp": 40, "kd": 10}],
    "reference": {"type": "step", "target_deg": [[30, 20]]},
    "disturbances": [
        {"type": "load", "link": 2, "torque_Nm": 0.3, "from_s": 0.1, "until_s": 0.2},
        {"type": "load", "link": 1, "torque_Nm": -0.2, "from_s": 0.15},
        {"type": "impact", "link": 1, "at_s": 0.25, "torque_Nm": 1.0},
    ],
    "duration_s": 0.4,
}


def _scenario(**changes):
    data = {**SCENARIO, **changes}
    return parse_scenario(data, source="<test>")


def test_a_scenario_load_runs_into_the_meta_and_the_hash():
    (spec,) = expand(_scenario())
    assert spec.disturbances[0] == Load(link=2, torque_Nm=0.3, from_s=0.1, until_s=0.2)
    assert spec.disturbances[1] == Load(link=1, torque_Nm=-0.2, from_s=0.15, until_s=None)
    out = run_one(spec)
    assert out.status == "completed"
    meta = run_meta(out)
    assert meta["disturbances"][:2] == [
        {"type": "load", "link": 2, "torque_Nm": 0.3, "from_s": 0.1, "until_s": 0.2},
        {"type": "load", "link": 1, "torque_Nm": -0.2, "from_s": 0.15, "until_s": None},
    ]
    assert meta["metrics"] == {"residual_window_s": 1.0, "impact_band_deg": 1.0}
    # The run equals the simulator's run with the same disturbances (the scenario path adds
    # nothing), and differs from the run without the loads.
    again = simulate(
        spec.plant, PDController(spec.nominal, spec.controller_settings, spec.control_dt_s),
        spec.reference, duration_s=spec.duration_s, initial_q=spec.initial_q_rad,
        disturbances=spec.disturbances,
    )  # fmt: skip
    np.testing.assert_array_equal(out.result.q_link, again.q_link)
    bare = run_one(dataclasses.replace(spec, disturbances=spec.disturbances[2:]))
    assert not np.array_equal(bare.result.q_link, out.result.q_link)
    # Every value of a load is in the run hash.
    h = run_hash(spec)
    for change in ({"torque_Nm": 0.31}, {"from_s": 0.11}, {"until_s": 0.3}, {"link": 1}):
        d = [dict(SCENARIO["disturbances"][0], **change)] + SCENARIO["disturbances"][1:]
        (other,) = expand(_scenario(disturbances=d))
        assert run_hash(other) != h, change
    (win,) = expand(_scenario(metrics={"residual_window_s": 0.5}))
    assert run_hash(win) != h  # the metric window too (resumed metrics match their window)


def test_with_duration_drops_loads_that_would_start_after_the_end():
    scn = with_duration(_scenario(), 0.12)
    assert [d.type for d in scn.disturbances] == ["load"]


@pytest.mark.parametrize(
    ("disturbance", "path", "words"),
    [
        ({"type": "load", "torque_Nm": 1.0, "from_s": 0.2, "until_s": 0.1}, "until_s",
         "expected a time after from_s = 0.2 s"),
        ({"type": "load", "torque_Nm": 1.0, "from_s": 0.2, "until_s": 0.2}, "until_s",
         "expected a time after from_s"),
        ({"type": "load", "torque_Nm": 1.0, "from_s": -0.1}, "from_s", "greater than or equal"),
        ({"type": "load", "link": 3, "torque_Nm": 1.0}, "link", "from 1 to 2"),
        ({"type": "load", "torque_Nm": 1.0, "from_s": 0.5}, "from_s", "within the run"),
        ({"type": "load", "from_s": 0.1}, "torque_Nm", "required key is missing"),
        ({"type": "load", "torque_Nm": 1.0, "at_s": 0.1}, "at_s", "valid keys: type, link"),
        ({"type": "lod", "torque_Nm": 1.0}, "type", "expected one of 'impact', 'load'"),
    ],
)  # fmt: skip
def test_bad_loads_are_refused_at_their_key_before_anything_runs(disturbance, path, words):
    with pytest.raises(ScenarioError) as err:
        _scenario(disturbances=[SCENARIO["disturbances"][2], disturbance])
    problems = err.value.problems
    assert [pr.path for pr in problems] == [("disturbances", 1, path)], problems
    assert words in problems[0].message

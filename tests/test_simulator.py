"""The simulator: MuJoCo plant vs independent dynamics, logging, divergence, determinism."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
import pytest
from conftest import StepReference
from scipy.integrate import solve_ivp

from fjr_mj.controllers.base import Measurement, ReferenceSample
from fjr_mj.controllers.chain import gravity_torque
from fjr_mj.controllers.pd import PDController, PDSettings
from fjr_mj.errors import ParameterError
from fjr_mj.friction import feeny_moon
from fjr_mj.model import ROTOR_INERTIA, ROTOR_MASS, ModelIndex, build_model
from fjr_mj.params import RobotParams, preset
from fjr_mj.simulator import Impact, RunStatus, SimResult, Simulator, simulate

# ---------------------------------------------------------------------------------------------
# Single link: MuJoCo vs scipy on the plant's equations (docs/design.md, section 'Physics') with
# the same zero-order-held voltages.


def _single_link_rhs(p: RobotParams, volts: float, tau_link: float):
    link, joint, motor, fr = p.links[0], p.joints[0], p.motors[0], p.frictions[0]
    m, lc, inertia, fv = link.mass, link.com, link.inertia, link.viscous
    k, k3, damp = joint.stiffness, joint.stiffness_cubic, joint.damping
    # The rotor body's own inertia is part of the motor dof in MuJoCo (1e-12 kg m²).
    jm = motor.inertia + ROTOR_INERTIA
    bm = motor.viscous + motor.torque_constant * motor.backemf_constant / motor.resistance
    gain, g = motor.torque_constant / motor.resistance, p.world.gravity

    def rhs(_t: float, x: np.ndarray) -> list[float]:
        q, dq, th, dth = x
        uc = k * (th - q) + k3 * (th - q) ** 3 + damp * (dth - dq)
        f2 = float(feeny_moon(dth, coulomb=fr.coulomb, mu_k=fr.mu_k, alpha=fr.alpha, beta=fr.beta))
        ddq = (uc - m * g * lc * math.sin(q) - fv * dq + tau_link) / inertia
        ddth = (gain * volts - bm * dth - f2 - uc) / jm
        return [dq, ddq, dth, ddth]

    return rhs


def _replay_ode(p: RobotParams, res: SimResult, impacts: list[Impact]) -> np.ndarray:
    """Integrate the ODE interval by interval with the run's applied voltages; link angle (N,)."""
    dt = res.meta["control_dt"]
    x = np.array([res.q_link[0, 0], res.dq_link[0, 0], res.q_motor[0, 0], res.dq_motor[0, 0]])
    out = np.empty(len(res.t))
    out[0] = x[0]
    for k in range(len(res.t) - 1):
        t0, t1 = res.t[k], res.t[k] + dt
        # Split the interval at impact edges (aligned with the control grid in these tests).
        cuts = sorted({t0, t1, *[c for i in impacts for c in (i.at_s, i.at_s + i.duration_s)]})
        cuts = [c for c in cuts if t0 <= c <= t1]
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            mid = 0.5 * (a + b)
            tau = sum(i.torque_Nm for i in impacts if i.at_s <= mid < i.at_s + i.duration_s)
            sol = solve_ivp(
                _single_link_rhs(p, float(res.voltage[k, 0]), tau),
                (a, b),
                x,
                method="DOP853",
                rtol=1e-10,
                atol=1e-12,
            )
            x = sol.y[:, -1]
        out[k + 1] = x[0]
    return out


_IMPACT = Impact(link=1, at_s=4.0, torque_Nm=3.0, duration_s=0.05)


@pytest.mark.parametrize(
    "friction_coulomb, impacts, control_dt",
    [
        (0.0, [], 0.005),
        (0.1, [], 0.005),
        (0.1, [_IMPACT], 0.005),
        # The default 1 ms control period: 10000 solve_ivp calls, ~5 s.
        (0.1, [_IMPACT], 0.001),
    ],
    ids=["friction_off", "friction_on", "friction_on_impact", "friction_on_impact_1ms"],
)
def test_single_link_matches_independent_ode(
    friction_coulomb: float, impacts: list[Impact], control_dt: float
) -> None:
    p = preset("paper_table").with_values(
        {"friction.coulomb": friction_coulomb, "joint.stiffness_cubic": 0.5}
    )
    # 5 ms control keeps most replays at 2000 solve_ivp calls (the ZOH logic is the same).
    res = simulate(
        p,
        PDController(p, PDSettings(kp=20.0, kd=5.0), control_dt),
        StepReference([math.pi / 2], at_s=0.5),
        duration_s=10.0,
        control_dt_s=control_dt,
        disturbances=impacts,
    )
    assert res.status is RunStatus.COMPLETED
    assert np.ptp(res.q_link) > 1.0  # a real swing, not a trivial agreement at rest
    q_ode = _replay_ode(p, res, impacts)
    err = np.max(np.abs(res.q_link[:, 0] - q_ode))
    # Required: 1e-3 rad over 10 s. Achieved (mujoco 4.0.1): 5e-13 rad friction off, 4e-11 rad
    # friction on (with or without the impact): RK4 at 0.5 ms has |hλ| ≈ 0.016 for the fastest
    # link mode, scipy runs at rtol 1e-10. 1e-8 leaves two decades of margin.
    assert err < 1e-8, f"MuJoCo vs ODE: max |Δq| = {err:.3g} rad"


# ---------------------------------------------------------------------------------------------
# n links: M(q), C(q, q')q' and g(q) from our own kinematics (not from MuJoCo).


def _chain_bodies(p: RobotParams):
    """Rigid bodies of the chain in MuJoCo's dof order x = [θ1, q1, θ2, q2, ...].

    Each body: (mass, inertia about its COM (y), position(x) -> COM (x, z), angular-rate row).
    Positions use numpy functions only, so they accept complex x (complex-step Jacobians).
    """
    n = p.n_links
    bodies = []

    def unit(phi: Any) -> np.ndarray:
        # Link direction: it hangs along -z at φ = 0 and turns about +y.
        return np.array([-np.sin(phi), -np.cos(phi)])

    def joint_pos(x: np.ndarray, i: int) -> np.ndarray:
        # Axis of joint i (0-based) in the x-z plane.
        phi = np.cumsum(x[1::2])
        pos = np.zeros(2, dtype=x.dtype)
        for k in range(i):
            pos = pos + p.links[k].length * unit(phi[k])
        return pos

    for i in range(n):
        # Rotor i: a body at joint i's axis, carried by link i-1; spins with φ_{i-1} + θ_i.
        w_rotor = np.zeros(2 * n)
        w_rotor[1 : 2 * i : 2] = 1.0
        w_rotor[2 * i] = 1.0
        bodies.append((ROTOR_MASS, ROTOR_INERTIA, lambda x, i=i: joint_pos(x, i), w_rotor))
        # Link i: COM at lc_i along it; spins with φ_i.
        w_link = np.zeros(2 * n)
        w_link[1 : 2 * i + 2 : 2] = 1.0
        lk = p.links[i]

        def com(x: np.ndarray, i: int = i, lc: float = lk.com) -> np.ndarray:
            return joint_pos(x, i) + lc * unit(np.sum(x[1 : 2 * i + 2 : 2]))

        bodies.append((lk.mass, lk.inertia_com, com, w_link))
    return bodies


def _mass_matrix(p: RobotParams, x: np.ndarray) -> np.ndarray:
    """M(x) = Σ m Jvᵀ Jv + I_c wᵀ w + diag(J): T = ½ ẋᵀ M ẋ of our own kinematics.

    Jv by complex-step differentiation of the COM positions: exact to round-off.
    """
    n2 = 2 * p.n_links
    out = np.zeros((n2, n2))
    h = 1e-30
    for mass, inertia, pos, w in _chain_bodies(p):
        jac = np.zeros((2, n2))
        for j in range(n2):
            xc = x.astype(complex)
            xc[j] += 1j * h
            jac[:, j] = pos(xc).imag / h
        out += mass * jac.T @ jac + inertia * np.outer(w, w)
    for i, motor in enumerate(p.motors):
        out[2 * i, 2 * i] += motor.inertia
    return out


def _potential_gravity(p: RobotParams, x: np.ndarray) -> float:
    return float(sum(mass * p.world.gravity * pos(x)[1] for mass, _, pos, _ in _chain_bodies(p)))


def _bias(p: RobotParams, x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """C(x, v) v + ∂U/∂x from Christoffel symbols of our M (central differences)."""
    n2 = x.size
    h = 1e-5
    dm = np.zeros((n2, n2, n2))  # dm[k] = ∂M/∂x_k
    du = np.zeros(n2)
    for k in range(n2):
        e = np.zeros(n2)
        e[k] = h
        dm[k] = (_mass_matrix(p, x + e) - _mass_matrix(p, x - e)) / (2 * h)
        du[k] = (_potential_gravity(p, x + e) - _potential_gravity(p, x - e)) / (2 * h)
    # c_i = Σ_jk (∂M_ij/∂x_k - ½ ∂M_jk/∂x_i) v_j v_k
    c = np.einsum("kij,j,k->i", dm, v, v) - 0.5 * np.einsum("ijk,j,k->i", dm, v, v)
    return c + du


@pytest.mark.parametrize("n_links", [2, 3])
def test_chain_dynamics_match_independent_lagrangian(n_links: int) -> None:
    # Every link its own length (presets repeat one link, so a joint placed at the wrong
    # link's length would pass with them), its own mass and centre of mass.
    values = {"link[2].mass": 0.4, "link[2].com": 0.2, "link[1].length": 0.41}
    values |= {f"link[{i}].length": 0.67 - 0.15 * (i - 2) for i in range(2, n_links + 1)}
    p = preset("paper_sec6", n_links).with_values(values)
    assert len({lk.length for lk in p.links}) == n_links
    model = build_model(p)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(n_links)
    for _ in range(3):
        x = rng.uniform(-np.pi, np.pi, 2 * n_links)
        v = rng.uniform(-3.0, 3.0, 2 * n_links)
        data.qpos[:], data.qvel[:] = x, v
        mujoco.mj_forward(model, data)
        full_m = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full_m)
        links = slice(1, None, 2)
        # Complex-step Jacobians: our M is exact to round-off (entries 0.05..5 kg m²).
        m_ours = _mass_matrix(p, x)
        np.testing.assert_allclose(full_m[links, links], m_ours[links, links], rtol=0, atol=1e-13)
        np.testing.assert_allclose(full_m, m_ours, rtol=0, atol=1e-13)
        # Bias: central differences of M and U with h = 1e-5: truncation ~h² |d³M| v² ≈ 1e-9,
        # round-off ~1e-16 / h ≈ 1e-11, on terms up to ~20 N m.
        np.testing.assert_allclose(data.qfrc_bias, _bias(p, x, v), rtol=0, atol=1e-8)
        # And the gravity part alone (v = 0) against the package's closed form g(q).
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        rotor_g = np.zeros(n_links)  # rotor i+1 (1e-9 kg) rides at link i's tip
        phi = np.cumsum(x[1::2])
        for i in range(n_links):
            for j in range(i + 1, n_links):
                lever = sum(p.links[k].length * math.sin(phi[k]) for k in range(i, j))
                rotor_g[i] += ROTOR_MASS * p.world.gravity * lever
        np.testing.assert_allclose(
            data.qfrc_bias[links], gravity_torque(p, x[1::2]) + rotor_g, rtol=1e-12, atol=1e-12
        )


# ---------------------------------------------------------------------------------------------
# Energy: no dissipation (back-EMF, damping, friction off, V = 0) → RK4 drift of order h⁴.


def _energy_drift(p: RobotParams, timestep: float, duration: float) -> float:
    model = build_model(p, timestep_s=timestep)
    model.actuator_biasprm[:] = 0.0  # back-EMF off (Kb must be positive in MotorParams)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    data.qpos[idx.link_qpos] = [2.5, -1.0]
    data.qpos[idx.motor_qpos] = [2.0, -0.5]
    data.qvel[idx.motor_dof] = [1.0, 0.0]
    k = np.array([j.stiffness for j in p.joints])

    def energy() -> float:
        mujoco.mj_forward(model, data)  # after an RK4 step, qM belongs to the last stage
        full_m = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full_m)
        x = data.qpos.copy()
        spring = 0.5 * np.sum(k * (x[idx.motor_qpos] - x[idx.link_qpos]) ** 2)
        return 0.5 * data.qvel @ full_m @ data.qvel + _potential_gravity(p, x) + spring

    mujoco.mj_forward(model, data)
    e0 = energy()
    drift = 0.0
    for _ in range(round(duration / timestep)):
        mujoco.mj_step(model, data)
        drift = max(drift, abs(energy() - e0))
    return drift


def test_energy_is_conserved_to_fourth_order() -> None:
    p = preset("paper_sec6", 2).with_values(
        {
            "link.viscous": 0.0,
            "joint.damping": 0.0,
            "motor.viscous": 0.0,
            "friction.coulomb": 0.0,
        }
    )
    d1 = _energy_drift(p, 0.004, 2.0)
    d2 = _energy_drift(p, 0.002, 2.0)
    assert d1 < 1e-5  # measured 4.7e-7 J, against a total energy of a few J
    # RK4: global error ∝ h⁴, so halving h divides the drift by ~16 (measured 16.9; 12..20
    # allows for the higher-order terms at these step sizes).
    assert 12.0 < d1 / d2 < 20.0, (d1, d2, d1 / d2)


# ---------------------------------------------------------------------------------------------
# Logging convention, impacts at step resolution, saturation, determinism, divergence.


class _Recorder:
    """PD with gravity compensation that also records what it was called with."""

    def __init__(self, p: RobotParams, dt: float) -> None:
        self.pd = PDController(p, PDSettings(kp=20.0, kd=5.0), dt)
        self.calls: list[float] = []
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1
        self.calls.clear()

    def __call__(self, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
        self.calls.append(meas.t)
        return self.pd(meas, ref)

    def info(self) -> dict[str, Any]:
        return {"type": "recorder"}


def test_logging_convention_and_initial_equilibrium(paper_table: RobotParams) -> None:
    ctl = _Recorder(paper_table, 0.002)
    q0 = 0.7
    res = simulate(
        paper_table,
        ctl,
        StepReference([q0]),
        duration_s=0.5,
        control_dt_s=0.002,
        initial_q=[q0],
    )
    assert ctl.resets == 1
    np.testing.assert_allclose(res.t, np.arange(250) * 0.002, rtol=0, atol=0)
    assert ctl.calls == list(res.t)
    for name in ("q_link", "dq_link", "q_motor", "dq_motor", "voltage", "voltage_command"):
        assert getattr(res, name).shape == (250, 1), name
    # The motor starts at its static equilibrium θ0 = q0 + m g lc sin(q0) / K; with the PD's
    # holding voltage at q_ref = q0 the arm stays there (only round-off moves it).
    theta0 = q0 + 0.12 * 9.8 * 0.53 * math.sin(q0) / 3.33
    np.testing.assert_allclose(res.q_motor[0], [theta0], rtol=1e-14)
    np.testing.assert_allclose(res.q_link, q0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.dq_motor, 0.0, rtol=0, atol=1e-12)
    assert res.meta["timestep"] == 0.0005
    assert res.meta["control_dt"] == 0.002
    assert res.meta["integrator"] == "RK4"
    assert res.meta["params"] == paper_table.to_meta()
    assert res.status is RunStatus.COMPLETED and res.reason is None


@pytest.mark.parametrize("n_links", [1, 2])
def test_static_equilibrium_with_a_cubic_spring_is_at_rest_in_mujoco(n_links: int) -> None:
    # Independent check of θ0 = q0 + δ with K δ + K3 δ³ = g(q0): at that state (speeds 0)
    # MuJoCo's own link-side forces must balance. A hardening spring makes δ differ from the
    # linear g/K by ~K3 δ³/K (> 1e-3 rad here).
    p = preset("paper_sec6", n_links).with_values(
        {"joint.stiffness_cubic": 5.0, "friction.coulomb": 0.0}
    )
    q0 = np.array([1.2, -0.6][:n_links])
    sim = Simulator(p)
    sim.reset(q0)
    idx = sim.index
    theta0 = sim.data.qpos[idx.motor_qpos]
    delta = theta0 - q0
    k = np.array([j.stiffness for j in p.joints])
    # The spring carries g(q0) (one Newton-solved cubic per joint: round-off only).
    np.testing.assert_allclose(
        k * delta + 5.0 * delta**3, gravity_torque(p, q0), rtol=1e-12, atol=1e-14
    )
    assert np.all(np.abs(delta - gravity_torque(p, q0) / k) > 1e-3)  # the cubic term matters
    # Link-side balance in MuJoCo: spring torque (passive) against gravity (bias). g(q) leaves
    # out the 1e-9 kg rotors riding on the links: ROTOR_MASS g l ≈ 5e-9 N m, hence 1e-8 N m
    # (a wrong δ of 1e-3 rad would leave K·1e-3 ≈ 3e-3 N m).
    d = sim.data
    balance = d.qfrc_passive[idx.link_dof] - d.qfrc_bias[idx.link_dof]
    np.testing.assert_allclose(balance, 0.0, rtol=0, atol=1e-8)


def test_impact_acts_on_exactly_the_physics_steps_in_its_window(paper_table: RobotParams) -> None:
    # 0.5 ms physics, 2 ms control: the pulse starts and ends inside control intervals.
    impact = Impact(link=1, at_s=0.1005, torque_Nm=2.0, duration_s=0.0025)
    res = simulate(
        paper_table,
        _Recorder(paper_table, 0.002),
        StepReference([0.3]),
        duration_s=0.3,
        control_dt_s=0.002,
        disturbances=[impact],
    )
    assert res.meta["disturbances"] == [
        {"type": "impact", "link": 1, "at_s": 0.1005, "torque_Nm": 2.0, "duration_s": 0.0025}
    ]
    # Independent replay: step by step, qfrc_applied on steps j with j h in [0.1005, 0.103).
    model = build_model(paper_table)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    data.qpos[idx.motor_qpos] = res.q_motor[0]
    sim = Simulator(paper_table, control_dt_s=0.002)
    mujoco.mj_forward(model, data)
    q = [float(data.qpos[idx.link_qpos[0]])]
    with_pulse = []
    # the model carries its friction (plugin): a plain MjData replays it
    for k in range(len(res.t) - 1):
        data.ctrl[:] = res.voltage[k]
        for s in range(4):
            j = 4 * k + s
            on = 201 <= j < 206
            data.qfrc_applied[idx.link_dof[0]] = 2.0 if on else 0.0
            if on:
                with_pulse.append(j)
            mujoco.mj_step(model, data)
        q.append(float(data.qpos[idx.link_qpos[0]]))
    assert with_pulse == [201, 202, 203, 204, 205]
    assert sim.steps_per_control == 4
    # Same model, same steps, same forces: identical to the last bit.
    np.testing.assert_array_equal(res.q_link[:, 0], q)


def test_impact_reaches_the_link_it_names() -> None:
    # Two links, a pulse on link 2 over [0.1, 0.15) s: what MuJoCo holds in qfrc_applied while
    # the run goes on (seen by a controller that peeks at the simulator's batch) is 3 N m on
    # link 2's dof and nothing on link 1's or on the motors'.
    p = preset("paper_sec6", 2)
    sim = Simulator(p)
    seen: list[np.ndarray] = []

    class _Peek(_Recorder):
        def __call__(self, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
            seen.append(sim.batch.bind("qfrc_applied")[0].copy())
            return self.pd(meas, ref)

    impact = Impact(link=2, at_s=0.1, torque_Nm=3.0, duration_s=0.05)
    res = sim.run(_Peek(p, 0.001), StepReference([0.3, 0.2]), duration_s=0.3, disturbances=[impact])
    assert res.status is RunStatus.COMPLETED
    applied = np.array(seen)
    on = np.flatnonzero(np.any(applied != 0.0, axis=1))
    # Set inside the interval starting at 0.1 s (steps 200..299): the calls at 0.101..0.150 s
    # find it held.
    np.testing.assert_array_equal(on, np.arange(101, 151))
    expected = np.zeros(sim.model.nv)
    expected[sim.index.link_dof[1]] = 3.0
    np.testing.assert_array_equal(applied[on], np.broadcast_to(expected, (on.size, sim.model.nv)))


def test_saturation_clips_voltage_not_command() -> None:
    p = preset("paper_table").with_values({"motor.voltage_limit": 5.0})
    for sign in (1.0, -1.0):  # both ends of the range
        ref = StepReference([sign * math.pi / 2])
        res = simulate(p, _Recorder(p, 0.001), ref, duration_s=1.0)
        assert np.max(sign * res.voltage_command) > 20.0  # kp · 90° alone is ~31 V
        np.testing.assert_array_equal(res.voltage, np.clip(res.voltage_command, -5.0, 5.0))
        assert np.max(sign * res.voltage) == 5.0


def test_same_inputs_give_identical_arrays(paper_table: RobotParams) -> None:
    kw: dict[str, Any] = {
        "duration_s": 1.0,
        "disturbances": [Impact(link=1, at_s=0.3, torque_Nm=1.0, duration_s=0.01)],
    }
    a = simulate(paper_table, _Recorder(paper_table, 0.001), StepReference([1.0]), **kw)
    sim = Simulator(paper_table)
    b = sim.run(_Recorder(paper_table, 0.001), StepReference([1.0]), **kw)
    c = sim.run(_Recorder(paper_table, 0.001), StepReference([1.0]), **kw)  # reused MjData
    for name in ("t", "q_link", "dq_link", "q_motor", "dq_motor", "voltage", "q_ref"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        np.testing.assert_array_equal(getattr(a, name), getattr(c, name), err_msg=name)


class _Unstable:
    def __init__(self, kind: str) -> None:
        self.kind = kind

    def reset(self) -> None:
        pass

    def __call__(self, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
        if self.kind == "positive_feedback":  # V = +1000 (θ + 0.1): θ runs away exponentially
            return 1e3 * (meas.theta + 0.1)
        bad = {"nan": np.nan, "huge": 1e300}[self.kind]
        return np.full(1, bad) if meas.t >= 0.5 else np.zeros(1)

    def info(self) -> dict[str, Any]:
        return {}


@pytest.mark.parametrize(
    "kind, reason, samples",
    [
        ("positive_feedback", "speeds beyond the bound", None),
        ("nan", "NaN or inf in controller output at t=0.5 s", 500),
        ("huge", "MuJoCo warning mjWARN_BADCTRL", 501),
    ],
)
def test_divergence_is_a_result(
    kind: str,
    reason: str,
    samples: int | None,
    paper_table: RobotParams,
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Any,
    capfd: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo's default handler would write MUJOCO_LOG.TXT here
    res = simulate(paper_table, _Unstable(kind), StepReference([0.0]), duration_s=10.0)
    assert res.status is RunStatus.DIVERGED
    assert res.reason is not None and reason in res.reason
    # MuJoCo's own noise stays out of the user's folder and terminal: the reason carries it
    assert list(tmp_path.iterdir()) == []
    out, err = capfd.readouterr()
    assert "WARNING" not in out + err
    if kind == "huge":
        assert "Nan, Inf or huge value in CTRL" in res.reason
    n = len(res.t)
    assert 0 < n < 10_000
    if samples is not None:
        assert n == samples
    for name in ("q_link", "dq_link", "q_motor", "dq_motor", "voltage", "voltage_command"):
        arr = getattr(res, name)
        assert arr.shape == (n, 1)
        assert np.all(np.isfinite(arr)), name
    assert mujoco.get_mjcb_passive() is None


def test_control_dt_must_be_a_whole_number_of_steps(paper_table: RobotParams) -> None:
    with pytest.raises(
        ParameterError,
        match=r"control_dt_s: expected a whole multiple of "
        r"timestep_s = 0\.0005 s, got control_dt_s = 0\.0012 s",
    ):
        Simulator(paper_table, timestep_s=0.0005, control_dt_s=0.0012)
    Simulator(paper_table, timestep_s=0.0001, control_dt_s=0.0007)  # 7 steps: float-safe


def test_bad_run_arguments(paper_table: RobotParams) -> None:
    sim = Simulator(paper_table)
    ctl, ref = _Recorder(paper_table, 0.001), StepReference([0.0])
    with pytest.raises(ParameterError, match=r"impact\.link: link 2 out of range"):
        sim.run(ctl, ref, duration_s=0.1, disturbances=[Impact(2, 0.0, 1.0, 0.01)])
    with pytest.raises(ParameterError, match="initial_q: expected 1 finite link angles"):
        sim.run(ctl, ref, duration_s=0.1, initial_q=[0.0, 1.0])
    with pytest.raises(ParameterError, match="duration_s: expected a positive number"):
        sim.run(ctl, ref, duration_s=0.0)
    with pytest.raises(ParameterError, match=r"impact\.duration_s: expected a positive number"):
        Impact(1, 0.0, 1.0, 0.0)
    with pytest.raises(ParameterError, match="reference: expected 1 commanded link angles"):
        sim.run(ctl, StepReference([0.0, 1.0]), duration_s=0.1)
    with pytest.raises(ParameterError, match="controller output: expected 1 voltages"):

        class _Wrong(_Recorder):
            def __call__(self, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
                return np.zeros(3)

        sim.run(_Wrong(paper_table, 0.001), ref, duration_s=0.1)


@pytest.mark.parametrize("n_links", [1, 4, 7])
def test_n_link_closed_loop_runs_cleanly(n_links: int) -> None:
    p = preset("paper_sec6", n_links)
    target = np.full(n_links, 0.3)
    res = simulate(p, PDController(p, PDSettings(), 0.001), StepReference(target), duration_s=0.5)
    assert res.status is RunStatus.COMPLETED, res.reason
    assert res.q_link.shape == (500, n_links)
    assert np.all(np.isfinite(res.q_link)) and np.all(np.isfinite(res.voltage))
    np.testing.assert_array_equal(res.q_ref, np.broadcast_to(target, res.q_ref.shape))


def test_impact_at_the_end_of_the_run(paper_table: RobotParams) -> None:
    # Step j covers [j h, (j+1) h): a pulse starting at duration_s covers no step of the run,
    # one starting a step earlier covers exactly the last step. The log ends with the state
    # before the last control interval, so the final state (the batch's, after the run) shows
    # what the last steps did.
    h, duration = 0.0005, 0.2
    ref = StepReference([0.5])

    def run(impacts: list[Impact]) -> tuple[SimResult, np.ndarray]:
        sim = Simulator(paper_table)
        res = sim.run(PDController(paper_table, PDSettings(), 0.001), ref, duration_s=duration,
                      disturbances=impacts)  # fmt: skip
        return res, sim.batch.bind("qvel")[0].copy()

    plain, v_plain = run([])
    at_end, v_end = run([Impact(link=1, at_s=duration, torque_Nm=5.0, duration_s=0.1)])
    last, v_last = run([Impact(link=1, at_s=duration - h, torque_Nm=5.0, duration_s=0.1)])
    for name in ("q_link", "dq_link", "q_motor", "voltage"):
        np.testing.assert_array_equal(getattr(at_end, name), getattr(plain, name), err_msg=name)
        np.testing.assert_array_equal(getattr(last, name), getattr(plain, name), err_msg=name)
    np.testing.assert_array_equal(v_end, v_plain)
    # one 0.5 ms step of 5 N m on the link (I = 0.083 kg m²) changes q' by about 5 h / I
    assert abs((v_last - v_plain)[1] - 5.0 * h / 0.083) < 0.1 * 5.0 * h / 0.083

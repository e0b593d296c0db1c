"""The MJCF model: packaged XML, MjSpec builder for n links, and what MuJoCo does natively."""

from __future__ import annotations

from operator import attrgetter
from pathlib import Path

import mujoco
import numpy as np
import pytest

from fjr_mj.errors import ParameterError
from fjr_mj.model import (
    LINK_INERTIA_MIN,
    ROTOR_INERTIA,
    ROTOR_MASS,
    ModelIndex,
    actuator_id,
    build_model,
    build_spec,
    joint_id,
    single_link_xml_path,
    tendon_id,
)
from fjr_mj.params import RobotParams, preset

REPO_XML = Path(__file__).resolve().parents[1] / "models" / "single_link.xml"


def test_packaged_xml_is_the_repository_file_and_loads() -> None:
    path = single_link_xml_path()
    assert path.is_file()
    assert path.read_bytes() == REPO_XML.read_bytes()
    model = mujoco.MjModel.from_xml_path(str(path))
    assert (model.nq, model.nv, model.nu, model.ntendon) == (2, 2, 1, 1)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    # Every element is named.
    for obj, count in [
        (mujoco.mjtObj.mjOBJ_BODY, model.nbody),
        (mujoco.mjtObj.mjOBJ_JOINT, model.njnt),
        (mujoco.mjtObj.mjOBJ_GEOM, model.ngeom),
        (mujoco.mjtObj.mjOBJ_TENDON, model.ntendon),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu),
    ]:
        start = 1 if obj == mujoco.mjtObj.mjOBJ_BODY else 0  # the world body
        for i in range(start, count):
            assert mujoco.mj_id2name(model, obj, i), (obj, i)


def _random_states(model: mujoco.MjModel, count: int, seed: int) -> list[tuple[np.ndarray, ...]]:
    rng = np.random.default_rng(seed)
    return [
        (
            rng.uniform(-np.pi, np.pi, model.nq),
            rng.uniform(-3.0, 3.0, model.nv),
            rng.uniform(-20.0, 20.0, model.nu),
        )
        for _ in range(count)
    ]


def _dynamics(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray):
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:], data.ctrl[:] = qpos, qvel, ctrl
    mujoco.mj_forward(model, data)
    full_m = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full_m)
    return {
        "M": full_m,
        "bias": data.qfrc_bias.copy(),
        "passive": data.qfrc_passive.copy(),
        "actuator": data.qfrc_actuator.copy(),
        "qacc": data.qacc.copy(),
        "ten_length": data.ten_length.copy(),
    }


def test_xml_and_builder_give_the_same_dynamics(paper_table: RobotParams) -> None:
    xml = mujoco.MjModel.from_xml_path(str(REPO_XML))
    built = build_model(paper_table)
    for attr in [
        "body_mass",
        "body_inertia",
        "body_ipos",
        "body_pos",
        "dof_armature",
        "dof_damping",
        "tendon_stiffness",
        "tendon_damping",
        "tendon_lengthspring",
        "actuator_gainprm",
        "actuator_biasprm",
        "actuator_ctrllimited",
        "opt.gravity",
        "opt.timestep",
    ]:
        a, b = np.asarray(attrgetter(attr)(xml)), np.asarray(attrgetter(attr)(built))
        # The XML spells Km/R and Km Kb/R with 15 significant digits.
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15, err_msg=attr)
    for qpos, qvel, ctrl in _random_states(xml, 5, seed=0):
        dx, db = _dynamics(xml, qpos, qvel, ctrl), _dynamics(built, qpos, qvel, ctrl)
        for key in dx:
            # Same as above: 15-digit constants in the XML, then a few flops.
            np.testing.assert_allclose(dx[key], db[key], rtol=1e-13, atol=1e-13, err_msg=key)


@pytest.mark.parametrize("n_links", range(1, 8))
def test_n_links_compile_are_named_and_step_cleanly(n_links: int) -> None:
    params = preset("paper_sec6", n_links)
    model = build_model(params)
    assert (model.nq, model.nu, model.ntendon) == (2 * n_links, n_links, n_links)
    idx = ModelIndex.from_model(model)
    assert idx.n_links == n_links
    for i in range(1, n_links + 1):
        for name in (f"link{i}", f"motor{i}"):
            joint_id(model, name)
        tendon_id(model, f"spring{i}")
        actuator_id(model, f"motor{i}")
        assert model.body(f"rotor{i}").mass[0] == ROTOR_MASS
        np.testing.assert_array_equal(model.body(f"link{i}").mass, params.links[i - 1].mass)
    # The chain: link i+1's bodies hang at l_i below link i's axis.
    for i in range(2, n_links + 1):
        assert model.body(f"link{i}").parentid[0] == model.body(f"link{i - 1}").id
        assert model.body(f"rotor{i}").parentid[0] == model.body(f"link{i - 1}").id
        np.testing.assert_allclose(model.body(f"link{i}").pos, [0, 0, -0.55], rtol=0, atol=0)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(n_links)
    data.qpos[:] = rng.uniform(-1, 1, model.nq)
    for _ in range(20):
        data.ctrl[:] = rng.uniform(-10, 10, model.nu)
        mujoco.mj_step(model, data, nstep=50)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert [w.number for w in data.warning] == [0] * len(data.warning)


def test_spring_rest_length_is_zero_and_cubic_term(paper_table: RobotParams) -> None:
    params = paper_table.with_values({"joint.stiffness_cubic": 2.0, "link.viscous": 0.0})
    model = build_model(params)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    th, q = idx.motor_qpos[0], idx.link_qpos[0]
    # θ = q (anywhere): zero spring torque (springlength 0, not MuJoCo's default "from qpos0").
    data.qpos[th] = data.qpos[q] = 1.234
    mujoco.mj_forward(model, data)
    np.testing.assert_array_equal(data.qfrc_passive, 0.0)
    # θ - q = x: motor feels -(K x + K3 x³), link +(K x + K3 x³) (tendon length θ - q).
    for x in (0.3, -0.7):
        data.qpos[th], data.qpos[q] = 0.2 + x, 0.2
        mujoco.mj_forward(model, data)
        tau = 3.33 * x + 2.0 * x**3
        np.testing.assert_allclose(data.ten_length, [x], rtol=1e-15, atol=1e-15)
        # Round-off of a cubic polynomial evaluation.
        np.testing.assert_allclose(data.qfrc_passive[[th, q]], [-tau, tau], rtol=1e-14, atol=0)


def test_spring_rest_length_does_not_come_from_the_spring_reference(
    paper_table: RobotParams,
) -> None:
    # MuJoCo's default springlength -1 takes the rest length from the joints' spring reference
    # (qpos_spring); the builder's qpos_spring is 0, so that default would go unnoticed above.
    # With a nonzero springref the rest length must stay 0 (springlength -1 would take it from
    # qpos_spring).
    spec = build_spec(paper_table)
    spec.joint("motor1").springref = 0.4
    model = spec.compile()
    np.testing.assert_array_equal(model.tendon_lengthspring, [[0.0, 0.0]])


def test_damping_terms(paper_table_frictionless: RobotParams) -> None:
    # friction off: the plugin's -f2(θ') would add to the motor's passive force
    params = paper_table_frictionless.with_values({"motor.viscous": 0.4})
    model = build_model(params)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    th, q = idx.motor_dof[0], idx.link_dof[0]
    data.qvel[th], data.qvel[q] = 0.9, -0.5
    mujoco.mj_forward(model, data)
    # Motor: -B θ' - D (θ' - q'); link: -fv q' + D (θ' - q') (docs/design.md, section 'Physics').
    expected = [-0.4 * 0.9 - 1.2 * 1.4, 1.53 * 0.5 + 1.2 * 1.4]
    np.testing.assert_allclose(data.qfrc_passive[[th, q]], expected, rtol=1e-14, atol=0)


def test_actuator_is_the_dc_motor_of_eq_10(paper_table: RobotParams) -> None:
    model = build_model(paper_table)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    rng = np.random.default_rng(7)
    for _ in range(5):
        volts, speed = rng.uniform(-30, 30), rng.uniform(-5, 5)
        data.ctrl[0] = volts
        data.qvel[idx.motor_dof[0]] = speed
        mujoco.mj_forward(model, data)
        expected = (3.3 / 9.0) * (volts - 5.62 * speed)
        # Gain and bias are stored separately: (Km/R) V - (Km Kb/R) θ', a few ulps apart.
        np.testing.assert_allclose(data.actuator_force, [expected], rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(
            data.qfrc_actuator[idx.motor_dof], [expected], rtol=1e-14, atol=1e-14
        )
        assert data.qfrc_actuator[idx.link_dof[0]] == 0.0


def test_voltage_limit_sets_ctrlrange(paper_table: RobotParams) -> None:
    free = build_model(paper_table)
    assert free.actuator_ctrllimited[0] == 0
    limited = build_model(paper_table.with_values({"motor.voltage_limit": 24.0}))
    assert limited.actuator_ctrllimited[0] == 1
    np.testing.assert_array_equal(limited.actuator_ctrlrange[0], [-24.0, 24.0])


def test_link_inertia_and_com(paper_table: RobotParams) -> None:
    model = build_model(paper_table)
    body = model.body("link1")
    np.testing.assert_allclose(body.ipos, [0, 0, -0.53], rtol=0, atol=0)
    np.testing.assert_allclose(body.inertia[1], 0.083 - 0.12 * 0.53**2, rtol=1e-15)
    # Inertia about the hinge = armature-free link diagonal of M at any q (rotor 1 on the axis).
    data = mujoco.MjData(model)
    data.qpos[:] = [0.3, 1.1]
    mujoco.mj_forward(model, data)
    full_m = np.zeros((2, 2))
    mujoco.mj_fullM(model, data, full_m)
    np.testing.assert_allclose(full_m, np.diag([2.15 + ROTOR_INERTIA, 0.083]), rtol=1e-14, atol=0)


def test_inertia_below_parallel_axis_bound_is_rejected(paper_table: RobotParams) -> None:
    with pytest.raises(ParameterError, match=r"link\[1\]\.inertia.*below m·lc²"):
        paper_table.with_values({"link.inertia": 0.01})


def test_bad_options_are_rejected(paper_table: RobotParams) -> None:
    with pytest.raises(ParameterError, match="timestep_s: expected a positive number"):
        build_spec(paper_table, timestep_s=0.0)
    with pytest.raises(ParameterError, match="unknown integrator 'RK5'.*valid integrators: RK4"):
        build_spec(paper_table, integrator="RK5")
    with pytest.raises(ParameterError, match="no joint named 'link9'"):
        joint_id(build_model(paper_table), "link9")


def test_builder_options_reach_the_model(paper_table: RobotParams) -> None:
    model = build_model(
        paper_table.with_values({"world.gravity": 9.81}), timestep_s=0.001, integrator="Euler"
    )
    assert model.opt.timestep == 0.001
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    np.testing.assert_array_equal(model.opt.gravity, [0, 0, -9.81])


def test_point_mass_link_compiles(paper_table: RobotParams) -> None:
    # I = m lc² is valid in RobotParams (inertia_com 0); MuJoCo needs a positive inertia, so the
    # builder floors it at LINK_INERTIA_MIN, which is all it adds to M.
    p = paper_table.with_values({"link.inertia": 0.12 * 0.53**2})
    model = build_model(p)
    data = mujoco.MjData(model)
    data.qpos[:] = [0.5, 0.2]
    mujoco.mj_forward(model, data)
    full_m = np.zeros((2, 2))
    mujoco.mj_fullM(model, data, full_m)
    np.testing.assert_allclose(full_m[1, 1], 0.12 * 0.53**2, rtol=0, atol=2 * LINK_INERTIA_MIN)

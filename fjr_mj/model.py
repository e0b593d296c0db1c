"""MJCF models of n-link flexible-joint robots, built by editing an ``MjSpec`` in code.

The building blocks live in ``models/single_link.xml`` (shipped as ``fjr_mj.models``):
:func:`build_spec` loads that file, writes the parameters of joint 1 into it and repeats the
blocks for joints 2..n, so the XML and the code cannot drift apart; :func:`build_model`
compiles the ``MjModel``. Joint i has a rotor body and hinge ``motor{i}``, a link body and
hinge ``link{i}``, the tendon ``spring{i}``, the actuator ``motor{i}`` and the friction plugin
instance ``friction{i}``. The elements and their parameters: docs/design.md, section 'The MJCF
model'.
"""

from __future__ import annotations

import importlib.resources
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from fjr_mj.errors import ParameterError
from fjr_mj.friction import plugin_config
from fjr_mj.numbers import is_finite
from fjr_mj.params import RobotParams
from fjr_mj.plugin import PLUGIN_NAME

__all__ = [
    "ROTOR_MASS",
    "ROTOR_INERTIA",
    "LINK_INERTIA_MIN",
    "INTEGRATORS",
    "single_link_xml_path",
    "build_spec",
    "build_model",
    "ModelIndex",
    "joint_id",
    "tendon_id",
    "actuator_id",
]

#: Mass of each rotor body, kg, at its axis. Rotor 1 sits on the world axis (no effect on M(q));
#: rotor i+1 rides on link i at l_i, adding ROTOR_MASS l_i² ≈ 3e-10 kg m² to M(q) (1e-8 relative
#: for the paper's link) and ROTOR_MASS g l_i to g(q).
ROTOR_MASS = 1e-9
#: Principal inertia of each rotor body about its COM, kg m² (adds to the rotor's armature J).
ROTOR_INERTIA = 1e-12

#: Floor of a link's principal inertias about its COM, kg m²: MuJoCo rejects values below mjMINVAL,
#: and I = m lc² (a point mass) is valid in RobotParams. Adds at most 1e-12 kg m² to M(q).
LINK_INERTIA_MIN = 1e-12

#: Integrator names accepted by :func:`build_spec`.
INTEGRATORS: dict[str, int] = {
    "RK4": int(mujoco.mjtIntegrator.mjINT_RK4),
    "Euler": int(mujoco.mjtIntegrator.mjINT_EULER),
    "implicit": int(mujoco.mjtIntegrator.mjINT_IMPLICIT),
    "implicitfast": int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST),
}


def single_link_xml_path() -> Path:
    """Path of the packaged ``models/single_link.xml`` (the paper_table single link)."""
    return Path(str(importlib.resources.files("fjr_mj.models").joinpath("single_link.xml")))


def _check_options(timestep_s: float, integrator: str) -> None:
    if not (is_finite(timestep_s) and timestep_s > 0):
        raise ParameterError(
            f"timestep_s: expected a positive number of seconds, got {timestep_s!r}"
        )
    if integrator not in INTEGRATORS:
        raise ParameterError(
            f"integrator: unknown integrator {integrator!r}; valid integrators: "
            f"{', '.join(INTEGRATORS)}"
        )


def _set_joint_values(spec: mujoco.MjSpec, params: RobotParams, i: int) -> None:
    """Write joint i's (0-based) parameters into its already existing elements."""
    k = i + 1
    link, joint, motor = params.links[i], params.joints[i], params.motors[i]

    rotor = spec.body(f"rotor{k}")
    rotor.mass = ROTOR_MASS
    rotor.ipos = [0.0, 0.0, 0.0]
    rotor.inertia = [ROTOR_INERTIA] * 3
    rotor.explicitinertial = True
    mj = spec.joint(f"motor{k}")
    mj.armature = motor.inertia
    mj.damping = [motor.viscous, 0.0, 0.0]

    body = spec.body(f"link{k}")
    body.mass = link.mass
    body.ipos = [0.0, 0.0, -link.com]
    # Planar motion: only the y (hinge) inertia matters. MuJoCo rejects principal inertias below
    # mjMINVAL, so a point mass (I = m lc², inertia_com 0) gets LINK_INERTIA_MIN; x = y = z keeps
    # the triangle inequality.
    ic = max(link.inertia_com, LINK_INERTIA_MIN)
    body.inertia = [ic, ic, ic]
    body.explicitinertial = True
    lj = spec.joint(f"link{k}")
    lj.damping = [link.viscous, 0.0, 0.0]
    geom = spec.geom(f"link{k}")
    geom.fromto = [0.0, 0.0, 0.0, 0.0, 0.0, -link.length]

    tendon = spec.tendon(f"spring{k}")
    tendon.springlength = [0.0, 0.0]
    tendon.stiffness = [joint.stiffness, 0.0, joint.stiffness_cubic]
    tendon.damping = [joint.damping, 0.0, 0.0]

    act = spec.actuator(f"motor{k}")
    gain = np.zeros(10)
    gain[0] = motor.gain
    act.gainprm = gain
    bias = np.zeros(10)
    bias[2] = -motor.torque_constant * motor.backemf_constant / motor.resistance
    act.biasprm = bias
    if motor.voltage_limit is None:
        act.ctrllimited = int(mujoco.mjtLimited.mjLIMITED_FALSE)
        act.ctrlrange = [0.0, 0.0]
    else:
        act.ctrllimited = int(mujoco.mjtLimited.mjLIMITED_TRUE)
        act.ctrlrange = [-motor.voltage_limit, motor.voltage_limit]

    friction = _friction_instance(spec, k)
    friction.config = plugin_config(params.frictions[i], f"motor{k}")


def _friction_instance(spec: mujoco.MjSpec, k: int) -> mujoco.MjsPlugin:
    """Plugin instance ``friction{k}`` of ``fjr.feeny_moon``, added when the spec lacks it."""
    name = f"friction{k}"
    for p in spec.plugins:
        if p.name == name:
            return p
    return spec.add_plugin(name=name, plugin_name=PLUGIN_NAME, active=True)


def _add_joint_blocks(spec: mujoco.MjSpec, parent: mujoco.MjsBody, k: int, at: float) -> None:
    """Add rotor{k}, link{k}, spring{k} and motor{k} (1-based) as children of ``parent``."""
    d_rotor = spec.find_default("rotor")
    d_link = spec.find_default("link")
    d_spring = spec.find_default("spring")
    d_motor = spec.find_default("motor")
    pos = [0.0, 0.0, -at]

    rotor = parent.add_body(name=f"rotor{k}", childclass="rotor", pos=pos)
    rotor.add_joint(d_rotor, name=f"motor{k}")
    rotor.add_geom(d_rotor, name=f"rotor{k}")

    body = parent.add_body(name=f"link{k}", childclass="link", pos=pos)
    body.add_joint(d_link, name=f"link{k}")
    body.add_geom(d_link, name=f"link{k}")

    tendon = spec.add_tendon(d_spring, name=f"spring{k}")
    tendon.wrap_joint(f"motor{k}", 1.0)
    tendon.wrap_joint(f"link{k}", -1.0)

    act = spec.add_actuator(d_motor, name=f"motor{k}")
    act.trntype = mujoco.mjtTrn.mjTRN_JOINT
    act.target = f"motor{k}"


def build_spec(
    params: RobotParams, *, timestep_s: float = 0.0005, integrator: str = "RK4"
) -> mujoco.MjSpec:
    """The MjSpec of the n-link FJR described by ``params`` (n = 1..7).

    Args:
        params: the plant's parameters (one entry per joint).
        timestep_s: physics timestep, s.
        integrator: one of :data:`INTEGRATORS` ("RK4" by default; see
            :class:`fjr_mj.simulator.Simulator` for why).

    Returns:
        A fresh spec (the caller may edit it further), model name ``fjr_{n}link``.

    Raises:
        ParameterError: bad timestep or integrator (parameter ranges are checked by
            :class:`~fjr_mj.params.RobotParams` itself, e.g. I < m lc²).
    """
    if not isinstance(params, RobotParams):
        raise ParameterError(f"params: expected RobotParams, got {type(params).__name__}")
    _check_options(timestep_s, integrator)
    spec = mujoco.MjSpec.from_file(str(single_link_xml_path()))
    spec.modelname = f"fjr_{params.n_links}link"
    spec.option.timestep = float(timestep_s)
    spec.option.integrator = INTEGRATORS[integrator]
    spec.option.gravity = [0.0, 0.0, -params.world.gravity]
    parent = spec.body("link1")
    for i in range(1, params.n_links):
        _add_joint_blocks(spec, parent, i + 1, params.links[i - 1].length)
        parent = spec.body(f"link{i + 1}")
    for i in range(params.n_links):
        _set_joint_values(spec, params, i)
    return spec


def build_model(
    params: RobotParams, *, timestep_s: float = 0.0005, integrator: str = "RK4"
) -> mujoco.MjModel:
    """Compile :func:`build_spec` (same arguments) into an MjModel."""
    return build_spec(params, timestep_s=timestep_s, integrator=integrator).compile()


def _named_id(model: mujoco.MjModel, obj: int, name: str, what: str) -> int:
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        raise ParameterError(f"model has no {what} named {name!r}")
    return int(i)


def joint_id(model: mujoco.MjModel, name: str) -> int:
    """Id of joint ``name`` (e.g. "link2", "motor1"); ParameterError when absent."""
    return _named_id(model, mujoco.mjtObj.mjOBJ_JOINT, name, "joint")


def tendon_id(model: mujoco.MjModel, name: str) -> int:
    """Id of tendon ``name`` (e.g. "spring1"); ParameterError when absent."""
    return _named_id(model, mujoco.mjtObj.mjOBJ_TENDON, name, "tendon")


def actuator_id(model: mujoco.MjModel, name: str) -> int:
    """Id of actuator ``name`` (e.g. "motor1"); ParameterError when absent."""
    return _named_id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name, "actuator")


@dataclass(frozen=True)
class ModelIndex:
    """Addresses of the named elements of an n-link FJR model, looked up once.

    Attributes (integer arrays of shape (n,), joint i at index i-1):
        n_links: n.
        link_qpos, link_dof: qpos / dof addresses of joints ``link{i}``.
        motor_qpos, motor_dof: qpos / dof addresses of joints ``motor{i}``.
        spring: tendon ids of ``spring{i}``.
        actuator: actuator ids of ``motor{i}``.
    """

    n_links: int
    link_qpos: np.ndarray
    link_dof: np.ndarray
    motor_qpos: np.ndarray
    motor_dof: np.ndarray
    spring: np.ndarray
    actuator: np.ndarray

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> ModelIndex:
        """Look the elements up by name; n is the number of ``motor{i}`` actuators.

        Raises:
            ParameterError: a named element is missing.
        """
        n = int(model.nu)
        if n < 1:
            raise ParameterError("model has no actuators: expected motor1..motorN")
        lj = [joint_id(model, f"link{i}") for i in range(1, n + 1)]
        mj = [joint_id(model, f"motor{i}") for i in range(1, n + 1)]

        def arr(x: list[int]) -> np.ndarray:
            a = np.array(x, dtype=np.intp)
            a.setflags(write=False)
            return a

        return cls(
            n_links=n,
            link_qpos=arr([int(model.jnt_qposadr[j]) for j in lj]),
            link_dof=arr([int(model.jnt_dofadr[j]) for j in lj]),
            motor_qpos=arr([int(model.jnt_qposadr[j]) for j in mj]),
            motor_dof=arr([int(model.jnt_dofadr[j]) for j in mj]),
            spring=arr([tendon_id(model, f"spring{i}") for i in range(1, n + 1)]),
            actuator=arr([actuator_id(model, f"motor{i}") for i in range(1, n + 1)]),
        )

"""Closed-loop simulation of an FJR in MuJoCo: a thin runner that owns MjModel/MjData.

The plant (DESIGN §2; paper eq. 9–11, 40) for joint i::

    M(q) q'' + C(q, q') + g(q) + fv q' = K (θ - q) + K3 (θ - q)³ + D (θ' - q') + τ_impact
    J θ'' + (B + Km Kb / R) θ' + f2(θ') + K (θ - q) + K3 (θ - q)³ + D (θ' - q') = (Km / R) V

The controller is called every ``control_dt_s`` with the measured state and the reference; its
voltage, saturated at ``motor.voltage_limit``, is held (zero-order) over the next control
interval, which is a whole number of physics steps.

Integrator: RK4 by default. The Feeny–Moon friction enters through ``mjcb_passive`` and is
explicit in every MuJoCo integrator, and spring tendon 1 spans two kinematic trees (rotor1 and
link1 are both children of the world), for which ``implicitfast`` does not treat the tendon
damping implicitly either; so an implicit scheme buys little stability here, while a 4th-order
explicit one buys accuracy: the plant matches an independent ODE solution to ~1e-11 rad over
10 s at 0.5 ms (tests/test_simulator.py). The paper's plants are not stiff: the fastest
linearized mode is the link-side one, λ ≈ -(fv + D)/I ≈ -32 s⁻¹ (paper_table and paper_sec6,
hanging or upright), and the friction's slope adds α fc / J ≈ 2.3 s⁻¹, so h |λ| ≈ 0.016 at
0.5 ms, far inside RK4's stability limit (h |λ| ≲ 2.8). RK4 calls the friction hook 4x per step.

Divergence: a run stops, with status DIVERGED and a readable reason, when the state or the
controller's output is NaN/inf, when a MuJoCo warning counter increases (MuJoCo then resets the
state itself), or when the Euclidean norm of all angles (q, θ) exceeds :data:`ANGLE_BOUND_RAD`
(1e3 rad, ~160 turns) or that of all speeds (q', θ') exceeds :data:`SPEED_BOUND_RAD_S`
(1e4 rad/s); the state is checked at every control sample. The arrays then hold every sample
whose state and command were valid (for a MuJoCo warning, up to the interval in which it
fired). A diverged run is a result, not an exception.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import mujoco
import numpy as np

from fjr_mj.controllers.base import Controller, Measurement, ReferenceSample
from fjr_mj.controllers.chain import gravity_torque, spring_deflection_for_torque
from fjr_mj.errors import ParameterError
from fjr_mj.friction import friction_callback
from fjr_mj.model import ModelIndex, build_model
from fjr_mj.params import RobotParams

__all__ = [
    "ANGLE_BOUND_RAD",
    "SPEED_BOUND_RAD_S",
    "RunStatus",
    "Impact",
    "SimResult",
    "Reference",
    "Simulator",
    "simulate",
    "static_equilibrium",
]

#: |q|, |θ| above this (rad) count as divergence.
ANGLE_BOUND_RAD = 1e3
#: |q'|, |θ'| above this (rad/s) count as divergence.
SPEED_BOUND_RAD_S = 1e4


class RunStatus(str, enum.Enum):
    """How a run ended."""

    COMPLETED = "completed"
    DIVERGED = "diverged"


def _finite_number(name: str, value: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ParameterError(f"{name}: expected a finite number, got {value!r}")
    if positive and not value > 0:
        raise ParameterError(f"{name}: expected a positive number, got {value!r}")
    if nonneg and not value >= 0:
        raise ParameterError(f"{name}: expected a number >= 0, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Impact:
    """A torque pulse on link joint ``link`` (its dof's ``qfrc_applied``).

    Attributes:
        link: 1-based link number.
        at_s: start of the pulse, s.
        torque_Nm: torque, N m (positive along +q).
        duration_s: the pulse acts on the physics steps starting in [at_s, at_s + duration_s).
    """

    link: int
    at_s: float
    torque_Nm: float
    duration_s: float

    def __post_init__(self) -> None:
        if not isinstance(self.link, int) or isinstance(self.link, bool) or self.link < 1:
            raise ParameterError(f"impact.link: expected a link number >= 1, got {self.link!r}")
        _finite_number("impact.at_s", self.at_s, nonneg=True)
        _finite_number("impact.torque_Nm", self.torque_Nm)
        _finite_number("impact.duration_s", self.duration_s, positive=True)


@dataclass(frozen=True)
class SimResult:
    """A run logged at the control rate.

    Attributes:
        t: (N,) sample times k control_dt, s.
        q_link, dq_link: (N, n) link angles (rad) and rates (rad/s) at t[k].
        q_motor, dq_motor: (N, n) motor angles and rates at t[k].
        voltage: (N, n) applied voltage (saturated) held on [t[k], t[k+1]), V.
        voltage_command: (N, n) the controller's raw output at t[k], V.
        q_ref: (N, n) commanded link angles at t[k], rad.
        status: COMPLETED, or DIVERGED (arrays truncated to the samples before it).
        reason: why it diverged (None when completed).
        meta: ``timestep``, ``control_dt``, ``integrator``, ``disturbances``, ``params``.
    """

    t: np.ndarray
    q_link: np.ndarray
    dq_link: np.ndarray
    q_motor: np.ndarray
    dq_motor: np.ndarray
    voltage: np.ndarray
    voltage_command: np.ndarray
    q_ref: np.ndarray
    status: RunStatus
    reason: str | None
    meta: dict[str, Any] = field(default_factory=dict)


class Reference(Protocol):
    """Anything with ``sample(t) -> ReferenceSample``."""

    def sample(self, t: float) -> ReferenceSample: ...


def static_equilibrium(plant: RobotParams, q: np.ndarray) -> np.ndarray:
    """Motor angles θ0 = q + δ(g(q)) that hold the links at rest at q, rad, shape (n,)."""
    q = np.asarray(q, dtype=float)
    return q + spring_deflection_for_torque(plant, gravity_torque(plant, q))


def _pulse_profile(
    impacts: Sequence[Impact], n_links: int, timestep: float, n_steps: int
) -> list[tuple[int, np.ndarray]]:
    """Piecewise-constant link torques as (first physics step, torque (n,)) change points."""
    edges: set[int] = set()
    spans: list[tuple[int, int, int, float]] = []
    for imp in impacts:
        if imp.link > n_links:
            raise ParameterError(
                f"impact.link: link {imp.link} out of range; links are numbered 1..{n_links}"
            )
        # Step j covers [j h, (j+1) h); it is inside the pulse when j h ∈ [at, at + duration).
        j0 = math.ceil(imp.at_s / timestep - 1e-9)
        j1 = math.ceil((imp.at_s + imp.duration_s) / timestep - 1e-9)
        j0, j1 = min(j0, n_steps), min(j1, n_steps)
        if j1 > j0:
            spans.append((j0, j1, imp.link - 1, imp.torque_Nm))
            edges.update((j0, j1))
    out: list[tuple[int, np.ndarray]] = []
    for e in sorted(edges):
        tau = np.zeros(n_links)
        for j0, j1, i, torque in spans:
            if j0 <= e < j1:
                tau[i] += torque
        out.append((e, tau))
    return out


class Simulator:
    """Owns the MjModel/MjData of one plant and runs closed loops on it.

    Args:
        plant: the (possibly perturbed) plant parameters.
        timestep_s: physics timestep, s.
        control_dt_s: control period, s; a whole multiple of timestep_s.
        integrator: MuJoCo integrator name (RK4 recommended, see the module docstring).

    Raises:
        ParameterError: control_dt_s not a positive whole multiple of timestep_s, a bad
            timestep or integrator.
    """

    def __init__(
        self,
        plant: RobotParams,
        *,
        timestep_s: float = 0.0005,
        control_dt_s: float = 0.001,
        integrator: str = "RK4",
    ) -> None:
        timestep_s = _finite_number("timestep_s", timestep_s, positive=True)
        control_dt_s = _finite_number("control_dt_s", control_dt_s, positive=True)
        ratio = control_dt_s / timestep_s
        k = round(ratio)
        if k < 1 or abs(ratio - k) > 1e-9 * max(1.0, ratio):
            raise ParameterError(
                f"control_dt_s: expected a whole multiple of timestep_s = {timestep_s:g} s, "
                f"got control_dt_s = {control_dt_s:g} s ({ratio:.6g} steps)"
            )
        self.plant = plant
        self.timestep_s = timestep_s
        self.control_dt_s = control_dt_s
        self.integrator = integrator
        self.steps_per_control = int(k)
        self.model = build_model(plant, timestep_s=timestep_s, integrator=integrator)
        self.data = mujoco.MjData(self.model)
        self.index = ModelIndex.from_model(self.model)
        lim = [m.voltage_limit for m in plant.motors]
        self._v_hi = np.array([np.inf if v is None else v for v in lim], dtype=float)
        self._v_lo = -self._v_hi

    def reset(self, initial_q: Sequence[float] | np.ndarray | None = None) -> None:
        """Reset MjData: links at initial_q (zeros by default), motors at static equilibrium."""
        n = self.index.n_links
        q0 = np.zeros(n) if initial_q is None else np.asarray(initial_q, dtype=float).reshape(-1)
        if q0.shape != (n,) or not np.all(np.isfinite(q0)):
            raise ParameterError(
                f"initial_q: expected {n} finite link angles in rad, got {initial_q!r}"
            )
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.index.link_qpos] = q0
        d.qpos[self.index.motor_qpos] = static_equilibrium(self.plant, q0)
        mujoco.mj_forward(m, d)

    def run(
        self,
        controller: Controller,
        reference: Reference,
        *,
        duration_s: float,
        initial_q: Sequence[float] | np.ndarray | None = None,
        disturbances: Sequence[Impact] = (),
    ) -> SimResult:
        """Run the closed loop for ``duration_s`` and log it at the control rate.

        Args:
            controller: follows :class:`fjr_mj.controllers.base.Controller`; reset at the start,
                then called every control_dt with a Measurement and ``reference.sample(t)``.
                The Measurement's arrays are views of the log's rows: read them, do not write.
            reference: anything with ``sample(t) -> ReferenceSample``.
            duration_s: run length, s; N = round(duration_s / control_dt_s) samples.
            initial_q: initial link angles, rad (n,); zeros (hanging down) by default. Motors
                start at their static equilibrium, all speeds zero.
            disturbances: :class:`Impact` torque pulses.

        Returns:
            A :class:`SimResult`; DIVERGED (with truncated arrays) instead of an exception when
            the run blows up.

        Raises:
            ParameterError: bad duration, initial_q, impact link, or a controller output of the
                wrong shape.
        """
        duration_s = _finite_number("duration_s", duration_s, positive=True)
        for dist in disturbances:
            if not isinstance(dist, Impact):
                raise ParameterError(f"disturbances: expected Impact items, got {dist!r}")
        m, d, idx = self.model, self.data, self.index
        n, K, dt = idx.n_links, self.steps_per_control, self.control_dt_s
        N = max(1, round(duration_s / dt))
        profile = _pulse_profile(disturbances, n, self.timestep_s, N * K)

        t_log = np.arange(N) * dt
        # Angles and rates logged as [links..., motors...] per row: one take() each per sample;
        # the Measurement handed to the controller holds views of these rows (read-only use).
        pos_log = np.empty((N, 2 * n))
        vel_log = np.empty((N, 2 * n))
        volt = np.empty((N, n))
        vcmd = np.empty((N, n))
        q_ref = np.empty((N, n))

        self.reset(initial_q)
        controller.reset()
        # Hot loop: everything it touches is looked up once here (live views into MjData). Each
        # numpy call on these tiny arrays costs ~0.5-1 µs, as much as the arithmetic of a whole
        # controller, so the loop does as few as it can: the applied (saturated) voltage goes
        # straight into d.ctrl and its log is rebuilt from the commands after the loop.
        qpos, qvel, ctrl, applied = d.qpos, d.qvel, d.ctrl, d.qfrc_applied
        # Live view of mjData.warning[:].number (zeroed by the reset); any() over a memoryview
        # of it is ~10x cheaper than ndarray.any().
        warn = d.warning.number
        warn_any = memoryview(warn)
        pos_idx = np.concatenate([idx.link_qpos, idx.motor_qpos])
        vel_idx = np.concatenate([idx.link_dof, idx.motor_dof])
        lv = idx.link_dof
        ctrl_all = bool(np.array_equal(idx.actuator, np.arange(m.nu)))
        act = idx.actuator
        v_lo, v_hi = self._v_lo, self._v_hi
        saturate = bool(np.isfinite(v_hi).any())
        sat = np.empty(n)  # the saturated voltage when ctrl is not addressed as a whole
        maximum, minimum, step = np.maximum, np.minimum, mujoco.mj_step
        # 0 * x is 0 for every finite x and NaN for NaN or ±inf: one dot product with zeros
        # checks all n commands at once (and, unlike a sum, cannot overflow on finite values).
        zeros_n = np.zeros(n)
        # Bounds on the Euclidean norms of all angles and of all speeds: math.hypot over a
        # memoryview (Python floats, no numpy call) gives the norm, NaN for a NaN and inf for an
        # inf, so one comparison per vector checks NaN, inf and the bound at once.
        hypot, qpos_f, qvel_f = math.hypot, memoryview(qpos), memoryview(qvel)
        angle_max, speed_max = ANGLE_BOUND_RAD, SPEED_BOUND_RAD_S
        sample = reference.sample
        # Per-sample rows and the controller's views of them, made by iterating the arrays (in
        # C) rather than by indexing and slicing in the loop.
        rows = zip(
            t_log.tolist(),
            pos_log,
            vel_log,
            pos_log[:, :n],
            vel_log[:, :n],
            pos_log[:, n:],
            vel_log[:, n:],
            vcmd,
            q_ref,
            strict=True,
        )

        next_event = 0
        n_events = len(profile)
        reason: str | None = None
        taken = N
        with friction_callback(m, self.plant.frictions, idx.motor_dof, data=d):
            for k, (t, pk, vk_, ql, dql, qm, dqm, uk, qr) in enumerate(rows):
                a_norm, v_norm = hypot(*qpos_f), hypot(*qvel_f)
                if not (a_norm <= angle_max and v_norm <= speed_max):
                    reason = self._state_reason(t, a_norm, v_norm)
                    taken = k
                    break
                qpos.take(pos_idx, out=pk)
                qvel.take(vel_idx, out=vk_)
                ref = sample(t)
                try:
                    qr[:] = ref.q
                except (ValueError, TypeError):
                    raise ParameterError(
                        f"reference: expected {n} commanded link angles, got {ref.q!r}"
                    ) from None
                # Measurement(t, q, dq, theta, dtheta): positional is cheaper than keywords.
                u = controller(Measurement(t, ql, dql, qm, dqm), ref)
                try:
                    uk[:] = u
                except (ValueError, TypeError):
                    raise ParameterError(
                        f"controller output: expected {n} voltages, got {u!r}"
                    ) from None
                if uk.dot(zeros_n) != 0.0:
                    reason = f"NaN or inf in controller output at t={t:.6g} s: {uk.tolist()}"
                    taken = k
                    break
                if not saturate:
                    if ctrl_all:
                        ctrl[:] = uk
                    else:
                        ctrl[act] = uk
                elif ctrl_all:
                    minimum(maximum(uk, v_lo, out=ctrl), v_hi, out=ctrl)
                else:
                    ctrl[act] = minimum(maximum(uk, v_lo, out=sat), v_hi, out=sat)
                # Physics steps of this interval, split where an impact pulse starts or ends.
                j, j_end = k * K, (k + 1) * K
                while next_event < n_events and profile[next_event][0] < j_end:
                    e, tau = profile[next_event]
                    if e > j:
                        step(m, d, e - j)
                        j = e
                    applied[lv] = tau
                    next_event += 1
                if j_end > j:
                    step(m, d, j_end - j)
                if any(warn_any):
                    reason = self._warning_reason(warn, t)
                    taken = k + 1
                    break
        applied[:] = 0.0
        # The applied voltages: the same elementwise max/min as in the loop, on every sample.
        if saturate:
            minimum(maximum(vcmd[:taken], v_lo, out=volt[:taken]), v_hi, out=volt[:taken])
        else:
            volt[:taken] = vcmd[:taken]

        status = RunStatus.COMPLETED if reason is None else RunStatus.DIVERGED
        q_link, q_motor = pos_log[:taken, :n].copy(), pos_log[:taken, n:].copy()
        dq_link, dq_motor = vel_log[:taken, :n].copy(), vel_log[:taken, n:].copy()
        if taken < N:
            t_log, volt, vcmd, q_ref = (a[:taken].copy() for a in (t_log, volt, vcmd, q_ref))
        meta = {
            "timestep": self.timestep_s,
            "control_dt": self.control_dt_s,
            "integrator": self.integrator,
            "disturbances": [asdict(x) for x in disturbances],
            "params": self.plant.to_meta(),
        }
        return SimResult(
            t=t_log,
            q_link=q_link,
            dq_link=dq_link,
            q_motor=q_motor,
            dq_motor=dq_motor,
            voltage=volt,
            voltage_command=vcmd,
            q_ref=q_ref,
            status=status,
            reason=reason,
            meta=meta,
        )

    def _state_reason(self, t: float, a_norm: float, v_norm: float) -> str:
        d = self.data
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            return f"NaN or inf in state at t={t:.6g} s"
        if not a_norm <= ANGLE_BOUND_RAD:
            return (
                f"angles beyond the bound: |(q, θ)| = {a_norm:.4g} rad > "
                f"{ANGLE_BOUND_RAD:g} rad at t={t:.6g} s"
            )
        return (
            f"speeds beyond the bound: |(q', θ')| = {v_norm:.4g} rad/s > "
            f"{SPEED_BOUND_RAD_S:g} rad/s at t={t:.6g} s"
        )

    def _warning_reason(self, warn: np.ndarray, t: float) -> str:
        names = [mujoco.mjtWarning(i).name for i in np.flatnonzero(warn)]
        t1 = t + self.control_dt_s
        return f"MuJoCo warning {', '.join(names)} during t=[{t:.6g}, {t1:.6g}) s"


def simulate(
    plant: RobotParams,
    controller: Controller,
    reference: Reference,
    *,
    duration_s: float,
    timestep_s: float = 0.0005,
    control_dt_s: float = 0.001,
    integrator: str = "RK4",
    initial_q: Sequence[float] | np.ndarray | None = None,
    disturbances: Sequence[Impact] = (),
) -> SimResult:
    """One closed-loop run: ``Simulator(plant, ...).run(controller, reference, ...)``.

    See :class:`Simulator` and :meth:`Simulator.run` for the arguments, the plant's equations,
    the logging convention and divergence.
    """
    sim = Simulator(plant, timestep_s=timestep_s, control_dt_s=control_dt_s, integrator=integrator)
    return sim.run(
        controller, reference, duration_s=duration_s, initial_q=initial_q, disturbances=disturbances
    )

"""Closed-loop simulation of FJRs in MuJoCo: many runs of one model structure stepped as one batch.

:class:`BatchSimulator` steps nsim closed loops in a ``mujoco.batch.Batch``, each simulation
with its own plant (its compiled model, friction configuration included), initial state,
reference and impacts; each distinct controller object is evaluated once per control step on
the (nsim, n) arrays of the simulations it drives, and its voltage, saturated at
``motor.voltage_limit``, is held over the control interval. :class:`Simulator` is the batch of
one. A simulation that diverges stops with status DIVERGED and a reason; the others go on.
The plant, the integrator (RK4) and the divergence rules: docs/design.md, sections 'Physics'
and 'Batched stepping'.
"""

from __future__ import annotations

import contextlib
import copy
import enum
import math
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import mujoco
import mujoco.batch
import numpy as np

from fjr_mj.controllers.base import (
    BatchMeasurement,
    BatchReference,
    Controller,
    ReferenceSample,
    as_batch_controller,
)
from fjr_mj.controllers.chain import gravity_torque, spring_deflection_for_torque
from fjr_mj.disturbances import Disturbance, Impact, Load, merged_events
from fjr_mj.errors import ParameterError
from fjr_mj.model import ModelIndex, build_model
from fjr_mj.numbers import finite
from fjr_mj.params import RobotParams
from fjr_mj.pool import usable_cpus

__all__ = [
    "ANGLE_BOUND_RAD",
    "SPEED_BOUND_RAD_S",
    "RunStatus",
    "Impact",
    "Load",
    "SimResult",
    "Reference",
    "BatchSimulator",
    "Simulator",
    "simulate",
    "static_equilibrium",
    "steps_per_control",
]

#: |q|, |θ| above this (rad) count as divergence.
ANGLE_BOUND_RAD = 1e3
#: |q'|, |θ'| above this (rad/s) count as divergence.
SPEED_BOUND_RAD_S = 1e4


class RunStatus(str, enum.Enum):
    """How a run ended."""

    COMPLETED = "completed"
    DIVERGED = "diverged"


_finite_number = finite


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


_QUIET_LOCK = threading.Lock()
_QUIET_DEPTH = 0
_QUIET_SAVED: Any = None


@contextlib.contextmanager
def quiet_mujoco() -> Iterator[None]:
    """Keep MuJoCo's default log handler off the console and out of ``MUJOCO_LOG.TXT``.

    Inside, a MuJoCo warning (a NaN state, an unstable simulation) reaches the run only through
    the warning counters that :class:`BatchSimulator` turns into the run's reason. Re-entrant
    and thread-safe (a count of open contexts); the previous configuration comes back when
    the last one closes.
    """
    global _QUIET_DEPTH, _QUIET_SAVED
    with _QUIET_LOCK:
        if _QUIET_DEPTH == 0:
            _QUIET_SAVED = mujoco.MjLogConfig.get()
            quiet = copy.copy(_QUIET_SAVED)
            quiet.logto_console = False
            quiet.logto_file = False
            quiet.set()
        _QUIET_DEPTH += 1
    try:
        yield
    finally:
        with _QUIET_LOCK:
            _QUIET_DEPTH -= 1
            if _QUIET_DEPTH == 0 and _QUIET_SAVED is not None:
                _QUIET_SAVED.set()
                _QUIET_SAVED = None


def steps_per_control(timestep_s: float, control_dt_s: float) -> int:
    """Physics steps per control interval: control_dt_s / timestep_s, a whole number ≥ 1.

    Raises:
        ParameterError: a non-positive or non-finite time, or control_dt_s not a whole multiple
            of timestep_s (to 1e-9 relative).
    """
    timestep_s = _finite_number("timestep_s", timestep_s, positive=True)
    control_dt_s = _finite_number("control_dt_s", control_dt_s, positive=True)
    ratio = control_dt_s / timestep_s
    k = round(ratio)
    if k < 1 or abs(ratio - k) > 1e-9 * max(1.0, ratio):
        raise ParameterError(
            f"control_dt_s: expected a whole multiple of timestep_s = {timestep_s:g} s, "
            f"got control_dt_s = {control_dt_s:g} s ({ratio:.12g} steps)"
        )
    return int(k)


def _default_threads(nsim: int) -> int:
    return max(1, min(nsim, usable_cpus()))


class _ReferenceGrid:
    """The references of a batch sampled once on the control grid.

    Distinct reference objects (by identity, or by equality for hashable ones such as the
    frozen dataclasses of :mod:`fjr_mj.reference`) are sampled at every t[k]; simulation i reads
    row ``index[i]``. When every reference is constant in time (steps), one
    :class:`BatchReference` serves every sample.
    """

    def __init__(self, references: Sequence[Any], t: np.ndarray, n: int) -> None:
        uniq: list[Any] = []
        where: dict[Any, int] = {}
        index = []
        for ref in references:
            try:
                key: Any = ("eq", ref)
                hash(key)
            except TypeError:
                key = ("id", id(ref))
            if key not in where:
                where[key] = len(uniq)
                uniq.append(ref)
            index.append(where[key])
        self.index = np.array(index, dtype=np.intp)
        grids = [self._grid(r, t, n) for r in uniq]
        order = max((d.shape[1] for _, d in grids), default=0)
        N, U = len(t), len(uniq)
        self.q = np.empty((N, U, n))  # [k, u] = reference u at t[k]
        self.d = np.zeros((N, U, order, n))
        for u, (q, d) in enumerate(grids):
            self.q[:, u] = q
            self.d[:, u, : d.shape[1]] = d
        self.nsim = len(references)
        self.constant = bool(np.all(self.q == self.q[:1]) and np.all(self.d == self.d[:1]))
        self._fixed = self._at(0) if self.constant else None

    @classmethod
    def _grid(cls, ref: Any, t: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(q (N, n), derivatives (N, k, n)) of one reference: its ``grid`` when it has one,
        else ``sample`` at every t."""
        if hasattr(ref, "grid"):
            q, d = (np.asarray(x, dtype=float) for x in ref.grid(t))
            if q.shape != (len(t), n):
                raise ParameterError(
                    f"reference: expected {n} commanded link angles, got shape {q.shape[1:]}"
                )
            if d.ndim != 3 or d.shape[0] != len(t) or d.shape[2] != n:
                raise ParameterError(
                    f"reference: expected derivatives of shape (k, {n}), got {d.shape[1:]}"
                )
            return q, d
        rows = [cls._sample(ref, float(tk), n) for tk in t.tolist()]
        order = max(s.derivatives.shape[0] for s in rows)
        q = np.array([s.q for s in rows])
        d = np.zeros((len(t), order, n))
        for k, s in enumerate(rows):
            d[k, : s.derivatives.shape[0]] = s.derivatives
        return q, d

    @staticmethod
    def _sample(ref: Any, t: float, n: int) -> ReferenceSample:
        s = ref.sample(t)
        q = np.asarray(s.q, dtype=float).reshape(-1)
        d = np.asarray(s.derivatives, dtype=float)
        if q.shape != (n,):
            raise ParameterError(f"reference: expected {n} commanded link angles, got {s.q!r}")
        if d.size == 0:
            d = np.zeros((0, n))
        if d.ndim != 2 or d.shape[1] != n:
            raise ParameterError(
                f"reference: expected derivatives of shape (k, {n}), got shape {d.shape}"
            )
        return ReferenceSample(q=q, derivatives=d)

    def _at(self, k: int) -> BatchReference:
        if len(self.q[k]) == 1:  # one reference for all: broadcast views, no copies
            q = np.broadcast_to(self.q[k, 0], (self.nsim, self.q.shape[2]))
            d = np.broadcast_to(self.d[k, 0], (self.nsim, *self.d.shape[2:]))
        else:
            q = self.q[k].take(self.index, axis=0)
            d = self.d[k].take(self.index, axis=0)
            q.setflags(write=False)
            d.setflags(write=False)
        return BatchReference(q=q, derivatives=d)

    def at(self, k: int) -> BatchReference:
        """The batch's reference at sample k (read-only arrays)."""
        return self._fixed if self._fixed is not None else self._at(k)

    def q_log(self, i: int, taken: int) -> np.ndarray:
        """(taken, n) commanded angles of simulation i."""
        return self.q[:taken, self.index[i]].copy()


class BatchSimulator:
    """Steps nsim closed loops of one model structure in a ``mujoco.batch.Batch``.

    Args:
        plants: one (possibly perturbed) plant per simulation, all with the same number of
            links. Equal plants share one compiled model; distinct ones get their own
            (``Batch.set_models``), friction plugin configuration included.
        timestep_s: physics timestep, s.
        control_dt_s: control period, s; a whole multiple of timestep_s.
        integrator: MuJoCo integrator name (RK4 recommended, see the module docstring).
        nthread: the batch's threads (default: one per CPU this process may use, at most nsim).
            Results do not depend on it.

    Raises:
        ParameterError: no plants, plants of different link counts, control_dt_s not a positive
            whole multiple of timestep_s, a bad timestep or integrator.
    """

    def __init__(
        self,
        plants: Sequence[RobotParams],
        *,
        timestep_s: float = 0.0005,
        control_dt_s: float = 0.001,
        integrator: str = "RK4",
        nthread: int | None = None,
    ) -> None:
        plants = tuple(plants)
        if not plants:
            raise ParameterError("plants: expected at least one plant")
        for p in plants:
            if not isinstance(p, RobotParams):
                raise ParameterError(f"plants: expected RobotParams, got {type(p).__name__}")
        n = plants[0].n_links
        if any(p.n_links != n for p in plants):
            counts = sorted({p.n_links for p in plants})
            raise ParameterError(
                f"plants: a batch steps one model structure; got link counts {counts} "
                "(run them as separate batches)"
            )
        self.steps_per_control = steps_per_control(timestep_s, control_dt_s)
        self.timestep_s = float(timestep_s)
        self.control_dt_s = float(control_dt_s)
        self.integrator = integrator
        self.plants = plants
        self.nsim = len(plants)
        compiled: dict[RobotParams, mujoco.MjModel] = {}
        self.models = []
        for p in plants:
            if p not in compiled:
                compiled[p] = build_model(p, timestep_s=timestep_s, integrator=integrator)
            self.models.append(compiled[p])
        self.model = self.models[0]
        self.index = ModelIndex.from_model(self.model)
        self.nthread = _default_threads(self.nsim) if nthread is None else int(nthread)
        # Distinct plants: the fields in which their compiled models differ become
        # per-simulation fields of the first model (Batch.expand), each simulation's values
        # copied from its own compiled model, so every simulation runs exactly the model it
        # would run alone. Models whose sizes differ (not one structure after all) fall back to
        # one model per simulation (set_models), on a persistent MjData each.
        fields = _differing_fields(list(compiled.values())) if len(compiled) > 1 else {}
        # persistent: one MjData per simulation, no state copies in and out of a shared one
        # per call; measured cheaper for a single run, more memory traffic for many
        persistent = fields is None or self.nsim == 1
        self.batch = mujoco.batch.Batch(self.model, self.nsim, self.nthread, persistent=persistent)
        if fields is None:
            self.batch.set_models(self.models)
        else:
            for name in fields:
                per_sim = self.batch.expand(name)
                for i, m in enumerate(self.models):
                    per_sim[i] = _model_field(m, name)
        #: model fields that differ between the simulations (empty: all run one model)
        self.per_sim_fields: tuple[str, ...] = tuple(fields or ())
        lim = [
            [np.inf if m.voltage_limit is None else m.voltage_limit for m in p.motors]
            for p in plants
        ]
        self._v_hi = np.array(lim, dtype=float)
        self._v_lo = -self._v_hi

    def reset(self, initial_q: Sequence[Any] | None = None) -> None:
        """Reset every simulation: links at initial_q[i] (zeros by default), motors at their
        static equilibrium, speeds zero; then mj_forward."""
        n, idx, b = self.index.n_links, self.index, self.batch
        q0s = self._initial(initial_q)
        b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        qpos = b.bind("qpos")
        for i, (p, q0) in enumerate(zip(self.plants, q0s, strict=True)):
            qpos[i, idx.link_qpos] = q0
            qpos[i, idx.motor_qpos] = static_equilibrium(p, q0)
        assert qpos.shape[1] == 2 * n
        b.forward()

    def _initial(self, initial_q: Sequence[Any] | None) -> list[np.ndarray]:
        n = self.index.n_links
        if initial_q is None:
            return [np.zeros(n)] * self.nsim
        if len(initial_q) != self.nsim:
            raise ParameterError(
                f"initial_q: expected one entry per simulation ({self.nsim}), got {len(initial_q)}"
            )
        out = []
        for q in initial_q:
            q0 = np.zeros(n) if q is None else np.asarray(q, dtype=float).reshape(-1)
            if q0.shape != (n,) or not np.all(np.isfinite(q0)):
                raise ParameterError(
                    f"initial_q: expected {n} finite link angles in rad, got {q!r}"
                )
            out.append(q0)
        return out

    def run(
        self,
        controllers: Sequence[Any],
        references: Sequence[Any],
        *,
        duration_s: float,
        initial_q: Sequence[Any] | None = None,
        disturbances: Sequence[Sequence[Disturbance]] | None = None,
    ) -> list[SimResult]:
        """Run every closed loop for ``duration_s``, logged at the control rate.

        Args:
            controllers: one per simulation. The same object given for several simulations is
                evaluated once per control step on all of them (its ``batch`` method; a plain
                ``(Measurement, ReferenceSample) -> volts`` controller is wrapped by
                :func:`~fjr_mj.controllers.base.as_batch_controller`, one copy per simulation).
                Each distinct object is reset (``reset_batch``) at the start.
            references: one per simulation, anything with ``sample(t) -> ReferenceSample``;
                sampled once on the control grid before the loop.
            duration_s: run length, s; N = round(duration_s / control_dt_s) samples.
            initial_q: per simulation, link angles at t = 0 (rad, (n,); None: hanging down).
            disturbances: per simulation, a sequence of :class:`Impact` torque pulses and
                :class:`Load` constant torques.

        Returns:
            One :class:`SimResult` per simulation; DIVERGED (arrays truncated) instead of an
            exception when a simulation blows up.

        Raises:
            ParameterError: bad duration, initial_q, impacts, a reference or controller output
                of the wrong shape, or lists not of length nsim.
            Exception: whatever a controller raises (the batch is then abandoned: callers that
                must not lose the other runs rerun its simulations one by one).
        """
        nsim = self.nsim
        duration_s = _finite_number("duration_s", duration_s, positive=True)
        controllers, references = list(controllers), list(references)
        dists = [()] * nsim if disturbances is None else [tuple(d) for d in disturbances]
        for name, seq in (
            ("controllers", controllers),
            ("references", references),
            ("disturbances", dists),
        ):
            if len(seq) != nsim:
                raise ParameterError(
                    f"{name}: expected one entry per simulation ({nsim}), got {len(seq)}"
                )
        for ds in dists:
            for dist in ds:
                if not isinstance(dist, (Impact, Load)):
                    raise ParameterError(
                        f"disturbances: expected Impact or Load items, got {dist!r}"
                    )
        b, idx = self.batch, self.index
        n, K, dt = idx.n_links, self.steps_per_control, self.control_dt_s
        N = max(1, round(duration_s / dt))
        t_log = np.arange(N) * dt
        events = merged_events(dists, n, self.timestep_s, N * K)
        refs = _ReferenceGrid(references, t_log, n)
        groups = _controller_groups(controllers)

        # Logs as [k, sim, ...]: row k of every simulation is written at once, contiguously.
        pos_log = np.empty((N, nsim, 2 * n))
        vel_log = np.empty((N, nsim, 2 * n))
        vcmd = np.empty((N, nsim, n))

        self.reset(initial_q)
        for ctrl, ids in groups:
            ctrl.reset_batch(nsim if ids is None else len(ids))
        qpos, qvel, ctrl_in = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        applied = b.bind("qfrc_applied")
        warn = b.warning  # (nsim, warnings, [lastinfo, number]), zeroed by the reset
        warn_flat = warn.reshape(-1)
        pos_idx = np.concatenate([idx.link_qpos, idx.motor_qpos])
        vel_idx = np.concatenate([idx.link_dof, idx.motor_dof])
        # the logs' order is the model's (the single link: [link, motor]): a plain copy, a
        # third of take's cost
        in_order = bool(
            np.array_equal(pos_idx, np.arange(qpos.shape[1]))
            and np.array_equal(vel_idx, np.arange(qvel.shape[1]))
        )
        lv = idx.link_dof
        act = idx.actuator
        ctrl_all = bool(np.array_equal(act, np.arange(self.model.nu)))
        v_lo, v_hi = self._v_lo, self._v_hi
        saturate = bool(np.isfinite(v_hi).any())
        a2_max, v2_max = ANGLE_BOUND_RAD**2, SPEED_BOUND_RAD_S**2
        if warn_flat.size <= 64:  # any() over a memoryview: ~10x cheaper than ndarray.any()
            warn_mv = memoryview(warn_flat)

            def any_warning() -> bool:
                return any(warn_mv)
        else:
            any_warning = warn_flat.any
        step = b.step
        alive = np.ones(nsim, dtype=bool)
        ids_alive: np.ndarray | None = None  # None: every simulation
        dead: np.ndarray | None = None  # the diverged simulations (None: none)
        taken = np.full(nsim, N, dtype=np.intp)
        reasons: list[str | None] = [None] * nsim
        ev_steps = [e for e, _ in events]
        n_events, next_event = len(events), 0

        def kill(sims: Any, k_taken: int, why: Any) -> None:
            nonlocal ids_alive, dead
            for i in np.atleast_1d(sims).tolist():
                if alive[i]:
                    alive[i] = False
                    taken[i] = k_taken
                    reasons[i] = why(i) if callable(why) else why
            ids_alive = np.flatnonzero(alive).astype(np.int32)
            dead = np.flatnonzero(~alive)

        # The binding's own call, skipping the wrapper's id validation (ids_alive is built
        # here: sorted, unique, int32) — a few µs per control step, as much as a small
        # controller costs; the wrapper's failure report is kept.
        raw = getattr(getattr(b, "_b", None), "step", None)
        stage_none = int(mujoco.mjtStage.mjSTAGE_NONE)

        def advance(nstep: int) -> None:
            try:
                if raw is None:  # pragma: no cover - another binding layout
                    step(ids_alive, nstep)
                else:
                    nfail = raw(ids_alive, nstep, stage_none)
                    if nfail:
                        b._check(ids_alive, nfail)
            except mujoco.batch.SimulationError as e:
                t0, t1 = k * dt, (k + 1) * dt
                kill(
                    e.ids,
                    k + 1,
                    lambda i: f"MuJoCo error during t=[{t0:.6g}, {t1:.6g}) s: {b.error(i)}",
                )

        rows = zip(
            t_log.tolist(),
            pos_log,
            vel_log,
            pos_log[:, :, :n],
            vel_log[:, :, :n],
            pos_log[:, :, n:],
            vel_log[:, :, n:],
            vcmd,
            pos_log.reshape(N, -1),  # the same rows, flat (views: the logs are contiguous)
            vel_log.reshape(N, -1),
            vcmd.reshape(N, -1),
            strict=True,
        )
        zeros_u = np.zeros(nsim * n)
        uk_shape = (nsim, n)
        # dead rows may hold inf (outputs are checked below); MuJoCo's warnings become reasons
        with np.errstate(all="ignore"), quiet_mujoco():
            for k, (t, pk, vk, ql, dql, qm, dqm, uk, pf, vf, uf) in enumerate(rows):
                if in_order:
                    pk[...] = qpos
                    vk[...] = qvel
                else:
                    qpos.take(pos_idx, axis=1, out=pk)
                    qvel.take(vel_idx, axis=1, out=vk)
                # Diverged simulations read as zeros, out of every check and of the controller.
                if dead is not None:
                    pk[dead] = vk[dead] = 0.0
                # The sum of squares over every simulation bounds each one's: one dot product
                # per array passes the whole batch (NaN fails the comparison, inf exceeds it);
                # only when it does not are the simulations checked one by one.
                if not (pf.dot(pf) <= a2_max and vf.dot(vf) <= v2_max):
                    new = [i for i in _out_of_bounds(pk, vk, a2_max, v2_max) if alive[i]]
                    if new:
                        kill(new, k, lambda i, t=t: self._state_reason(i, t))
                        pk[dead] = vk[dead] = 0.0  # the ones just found too
                    if not alive.any():
                        break
                meas = BatchMeasurement(t, ql, dql, qm, dqm)
                ref = refs.at(k)
                for ctrl, ids in groups:
                    if ids is None:
                        u = ctrl.batch(meas, ref)
                        # exactly (nsim, n): no broadcasting of a wrong-sized output
                        if getattr(u, "shape", None) != uk_shape:
                            u = np.asarray(u, dtype=float)
                            if u.shape != uk_shape:
                                raise _output_error(n, nsim, u)
                        uk[:] = u
                    else:
                        sub_m = BatchMeasurement(t, ql[ids], dql[ids], qm[ids], dqm[ids])
                        sub_r = BatchReference(ref.q[ids], ref.derivatives[ids])
                        u = np.asarray(ctrl.batch(sub_m, sub_r), dtype=float)
                        if u.shape != (len(ids), n):
                            raise _output_error(n, len(ids), u)
                        uk[ids] = u
                # 0 * x is 0 for every finite x and NaN for NaN or ±inf: one dot product of two
                # vectors checks every command at once (unlike a sum, it cannot overflow on
                # finite values; and not a matrix-vector product, which BLAS may shortcut on
                # zeros and so lose a NaN).
                if uf.dot(zeros_u) != 0.0:
                    new_bad = ~np.isfinite(uk).all(axis=1) & alive
                    if new_bad.any():
                        kill(
                            np.flatnonzero(new_bad),
                            k,
                            lambda i, t=t, uk=uk: (
                                f"NaN or inf in controller output at t={t:.6g} s: {uk[i].tolist()}"
                            ),
                        )
                        if not alive.any():
                            break
                if not saturate:
                    if ctrl_all:
                        ctrl_in[...] = uk
                    else:
                        ctrl_in[:, act] = uk
                elif ctrl_all:
                    np.minimum(np.maximum(uk, v_lo), v_hi, out=ctrl_in)
                else:
                    ctrl_in[:, act] = np.minimum(np.maximum(uk, v_lo), v_hi)
                # Physics steps of this interval, split where an impact pulse starts or ends.
                j, j_end = k * K, (k + 1) * K
                while next_event < n_events and ev_steps[next_event] < j_end:
                    e, changes = events[next_event]
                    if e > j:
                        advance(e - j)
                        j = e
                    for i, tau in changes:
                        applied[i, lv] = tau
                    next_event += 1
                if j_end > j:
                    advance(j_end - j)
                if any_warning():
                    number = warn[:, :, 1]
                    fired = np.flatnonzero(number.any(axis=1) & alive)
                    if len(fired):
                        kill(fired, k + 1, lambda i, t=t: self._warning_reason(i, t))
                if ids_alive is not None and len(ids_alive) == 0:
                    break
        applied[...] = 0.0
        return [
            self._result(
                i, t_log, pos_log, vel_log, vcmd, refs, int(taken[i]), reasons[i], dists[i]
            )
            for i in range(nsim)
        ]

    def _result(
        self,
        i: int,
        t_log: np.ndarray,
        pos_log: np.ndarray,
        vel_log: np.ndarray,
        vcmd: np.ndarray,
        refs: _ReferenceGrid,
        taken: int,
        reason: str | None,
        dists: Sequence[Disturbance],
    ) -> SimResult:
        n = self.index.n_links
        cmd = vcmd[:taken, i].copy()
        # The applied voltages: the same elementwise max/min as in the loop.
        volt = np.minimum(np.maximum(cmd, self._v_lo[i]), self._v_hi[i])
        return SimResult(
            t=t_log[:taken].copy(),
            q_link=pos_log[:taken, i, :n].copy(),
            dq_link=vel_log[:taken, i, :n].copy(),
            q_motor=pos_log[:taken, i, n:].copy(),
            dq_motor=vel_log[:taken, i, n:].copy(),
            voltage=volt,
            voltage_command=cmd,
            q_ref=refs.q_log(i, taken),
            status=RunStatus.COMPLETED if reason is None else RunStatus.DIVERGED,
            reason=reason,
            meta={
                "timestep": self.timestep_s,
                "control_dt": self.control_dt_s,
                "integrator": self.integrator,
                "disturbances": [x.to_meta() for x in dists],
                "params": self.plants[i].to_meta(),
            },
        )

    def _state_reason(self, i: int, t: float) -> str:
        qpos, qvel = self.batch.bind("qpos")[i], self.batch.bind("qvel")[i]
        if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel))):
            return f"NaN or inf in state at t={t:.6g} s"
        a_norm, v_norm = math.hypot(*qpos.tolist()), math.hypot(*qvel.tolist())
        if not a_norm <= ANGLE_BOUND_RAD:
            return (
                f"angles beyond the bound: |(q, θ)| = {a_norm:.4g} rad > "
                f"{ANGLE_BOUND_RAD:g} rad at t={t:.6g} s"
            )
        return (
            f"speeds beyond the bound: |(q', θ')| = {v_norm:.4g} rad/s > "
            f"{SPEED_BOUND_RAD_S:g} rad/s at t={t:.6g} s"
        )

    def _warning_reason(self, i: int, t: float) -> str:
        """Simulation i's MuJoCo warnings, in MuJoCo's own words (mju_warningText)."""
        warn = self.batch.warning[i]  # (warnings, [lastinfo, number])
        texts = []
        for j in np.flatnonzero(warn[:, 1]):
            try:
                text = mujoco.mju_warningText(int(j), int(warn[j, 0]))
            except Exception:  # pragma: no cover - binding without it
                text = ""
            texts.append(f"{mujoco.mjtWarning(j).name}" + (f" ({text})" if text else ""))
        t1 = t + self.control_dt_s
        return f"MuJoCo warning {', '.join(texts)} during t=[{t:.6g}, {t1:.6g}) s"


def _model_field(model: mujoco.MjModel, name: str) -> np.ndarray:
    if name.startswith("opt."):
        return np.asarray(getattr(model.opt, name[4:]))
    return np.asarray(getattr(model, name))


def _differing_fields(models: Sequence[mujoco.MjModel]) -> list[str] | None:
    """The model fields (``mujoco.batch.MODEL_FIELDS``) whose values differ among ``models``;
    None when a field's shape differs (the models are not of one size)."""
    base, others = models[0], models[1:]
    names = sorted(mujoco.batch.MODEL_FIELDS)
    ref = [_model_field(base, name) for name in names]
    shapes = [a.shape for a in ref]
    raw = [a.tobytes() for a in ref]
    differ = [False] * len(names)
    for m in others:
        for j, name in enumerate(names):
            v = _model_field(m, name)
            if v.shape != shapes[j]:
                return None
            if not differ[j] and v.tobytes() != raw[j]:  # bytes: -0.0 and NaN count as changes
                differ[j] = True
    return [name for name, d in zip(names, differ, strict=True) if d]


def _output_error(n: int, rows: int, u: Any) -> ParameterError:
    each = f" for each of {rows} simulations" if rows > 1 else ""
    return ParameterError(f"controller output: expected {n} voltages{each}, got {u!r}")


def _out_of_bounds(pos: np.ndarray, vel: np.ndarray, a2_max: float, v2_max: float) -> list[int]:
    """The rows (simulations) of ``pos``, ``vel`` (nsim, 2n) whose squared norm exceeds the
    bound or is not finite (NaN fails every comparison)."""
    a2 = np.einsum("ij,ij->i", pos, pos)
    v2 = np.einsum("ij,ij->i", vel, vel)
    return np.flatnonzero(~((a2 <= a2_max) & (v2 <= v2_max))).tolist()


def _controller_groups(controllers: Sequence[Any]) -> list[tuple[Any, np.ndarray | None]]:
    """(batch controller, its simulations or None for all) per distinct controller object."""
    order: dict[int, list[int]] = {}
    objs: dict[int, Any] = {}
    for i, c in enumerate(controllers):
        order.setdefault(id(c), []).append(i)
        objs[id(c)] = c
    if len(order) == 1:
        (key,) = order
        return [(as_batch_controller(objs[key]), None)]
    return [
        (as_batch_controller(objs[key]), np.array(ids, dtype=np.intp)) for key, ids in order.items()
    ]


class Simulator:
    """One plant's closed loop: the :class:`BatchSimulator` of one simulation.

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
        self._batch = BatchSimulator(
            [plant],
            timestep_s=timestep_s,
            control_dt_s=control_dt_s,
            integrator=integrator,
            nthread=1,
        )
        self.plant = plant
        self.timestep_s = self._batch.timestep_s
        self.control_dt_s = self._batch.control_dt_s
        self.integrator = integrator
        self.steps_per_control = self._batch.steps_per_control
        self.model = self._batch.model
        self.index = self._batch.index
        #: the ``mujoco.batch.Batch`` of one that runs (its bound arrays are the live state)
        self.batch = self._batch.batch
        self.data: mujoco.MjData | None = None

    def reset(self, initial_q: Sequence[float] | np.ndarray | None = None) -> mujoco.MjData:
        """The initial state of a run (links at initial_q, motors at static equilibrium, speeds
        zero) with every mj_forward quantity, as ``self.data`` (a copy, for inspection)."""
        self._batch.reset([initial_q])
        data = self._batch.batch.get_data(0)
        mujoco.mj_forward(self.model, data)
        self.data = data
        return data

    def run(
        self,
        controller: Controller | Any,
        reference: Reference,
        *,
        duration_s: float,
        initial_q: Sequence[float] | np.ndarray | None = None,
        disturbances: Sequence[Disturbance] = (),
    ) -> SimResult:
        """Run the closed loop for ``duration_s`` and log it at the control rate.

        Args:
            controller: follows :class:`fjr_mj.controllers.base.Controller` (or any callable
                ``(Measurement, ReferenceSample) -> volts``); reset at the start, then called
                every control_dt.
            reference: anything with ``sample(t) -> ReferenceSample``.
            duration_s: run length, s; N = round(duration_s / control_dt_s) samples.
            initial_q: initial link angles, rad (n,); zeros (hanging down) by default. Motors
                start at their static equilibrium, all speeds zero.
            disturbances: :class:`Impact` torque pulses and :class:`Load` constant torques.

        Returns:
            A :class:`SimResult`; DIVERGED (with truncated arrays) instead of an exception when
            the run blows up.

        Raises:
            ParameterError: bad duration, initial_q, impact link, or a controller output of the
                wrong shape.
        """
        (res,) = self._batch.run(
            [controller],
            [reference],
            duration_s=duration_s,
            initial_q=[initial_q],
            disturbances=[tuple(disturbances)],
        )
        return res


def simulate(
    plant: RobotParams,
    controller: Controller | Any,
    reference: Reference,
    *,
    duration_s: float,
    timestep_s: float = 0.0005,
    control_dt_s: float = 0.001,
    integrator: str = "RK4",
    initial_q: Sequence[float] | np.ndarray | None = None,
    disturbances: Sequence[Disturbance] = (),
) -> SimResult:
    """One closed-loop run: ``Simulator(plant, ...).run(controller, reference, ...)``.

    See :class:`Simulator` and :meth:`Simulator.run` for the arguments, the plant's equations,
    the logging convention and divergence.
    """
    sim = Simulator(plant, timestep_s=timestep_s, control_dt_s=control_dt_s, integrator=integrator)
    return sim.run(
        controller, reference, duration_s=duration_s, initial_q=initial_q, disturbances=disturbances
    )

"""The linear view of a closed loop: a state-space model about a set-point, and its measurement.

:func:`closed_loop_statespace` linearises plant + controller numerically (any controller of
the protocol) into a python-control ``StateSpace`` from δq_d to δq, for Bode plots, margins
and poles; :func:`measure_frequency_response` measures the same transfer in the MuJoCo
simulator with a multisine reference (paper Fig. 9). How: docs/design.md, section 'The linear
view of a closed loop'.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import control
import mujoco
import numpy as np
import scipy.optimize as so

from fjr_mj.controllers.base import Controller, Measurement, ReferenceSample
from fjr_mj.errors import FjrError, ParameterError
from fjr_mj.model import ModelIndex, build_model
from fjr_mj.params import RobotParams

__all__ = [
    "PlantODE",
    "closed_loop_statespace",
    "FrequencyResponse",
    "measure_frequency_response",
]


class PlantODE:
    """x' = f(x, V) of the MuJoCo plant, x = [q, q', θ, θ'] (blocks of n), friction included.

    The model carries the Feeny–Moon friction itself (its ``fjr.feeny_moon`` plugin instances,
    evaluated by mj_forward); the voltage limit is ignored (linearisation about an interior
    operating point).
    """

    def __init__(self, plant: RobotParams) -> None:
        self.params = plant
        self.n = plant.n_links
        self.model = build_model(plant)
        self.model.actuator_ctrllimited[:] = 0
        self.data = mujoco.MjData(self.model)
        idx = ModelIndex.from_model(self.model)
        self._lq, self._lv = np.asarray(idx.link_qpos), np.asarray(idx.link_dof)
        self._mq, self._mv = np.asarray(idx.motor_qpos), np.asarray(idx.motor_dof)
        self._act = np.asarray(idx.actuator)

    def __call__(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        n, d = self.n, self.data
        q, dq, th, dth = x[:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n :]
        d.qpos[self._lq], d.qvel[self._lv] = q, dq
        d.qpos[self._mq], d.qvel[self._mv] = th, dth
        d.ctrl[self._act] = v
        mujoco.mj_forward(self.model, d)
        return np.concatenate([dq, d.qacc[self._lv], dth, d.qacc[self._mv]])


def _voltage(controller: Controller, x: np.ndarray, r: np.ndarray, n: int) -> np.ndarray:
    controller.reset()
    meas = Measurement(t=0.0, q=x[:n], dq=x[n : 2 * n], theta=x[2 * n : 3 * n], dtheta=x[3 * n :])
    ref = ReferenceSample(q=np.asarray(r, dtype=float), derivatives=np.zeros((0, n)))
    return np.asarray(controller(meas, ref), dtype=float).reshape(n)


def _jacobian(f: Any, x0: np.ndarray, rel: float) -> np.ndarray:
    f0 = f(x0)
    out = np.empty((f0.size, x0.size))
    for i in range(x0.size):
        h = rel * (1.0 + abs(x0[i]))
        xp, xm = x0.copy(), x0.copy()
        xp[i] += h
        xm[i] -= h
        out[:, i] = (f(xp) - f(xm)) / (2 * h)
    return out


def closed_loop_statespace(
    plant_params: RobotParams,
    controller: Controller,
    setpoint_q: Sequence[float] | np.ndarray,
    *,
    step: float = 1e-6,
    find_equilibrium: bool = True,
) -> control.StateSpace:
    """Linearise plant + controller about the closed loop's rest point near ``setpoint_q``.

    Args:
        plant_params: the plant (may differ from the controller's nominal model).
        controller: any protocol controller; it is ``reset()`` and called with t = 0 and a
            set-point sample (no derivatives) at every evaluation, so it must act as a static
            map of (state, reference) — integral action and other internal state are not
            linearised (an ``fl`` with ``outer.integral`` raises).
        setpoint_q: the set-point q_d, rad, (n,).
        step: relative central-difference step (1e-6: truncation ~1e-12, round-off ~1e-10).
        find_equilibrium: solve for the rest point (q, θ) of the closed loop (it differs from
            q_d when the controller leaves a steady error); False: use q_d and its static θ.

    Returns:
        ``control.StateSpace`` with states [q, q', θ, θ'] (4n), inputs δq_d (n), outputs q (n).
        Its ``equilibrium`` attribute holds the rest state and voltage.

    Raises:
        ParameterError: wrong set-point length, a controller with internal state.
        FjrError: no rest point found.
    """
    n = plant_params.n_links
    r0 = np.asarray(setpoint_q, dtype=float).reshape(-1)
    if r0.shape != (n,):
        raise ParameterError(f"setpoint_q: expected {n} link angles in rad, got {setpoint_q!r}")
    outer = getattr(getattr(controller, "settings", None), "outer", None)
    if getattr(outer, "integral", False):
        raise ParameterError(
            "controller: outer.integral keeps an internal integrator state; the linear view "
            "treats the controller as a static map (use integral: false)"
        )
    f = PlantODE(plant_params)
    from fjr_mj.simulator import static_equilibrium

    x0 = np.concatenate([r0, np.zeros(n), static_equilibrium(plant_params, r0), np.zeros(n)])

    def closed(x: np.ndarray, r: np.ndarray = r0) -> np.ndarray:
        return f(x, _voltage(controller, x, r, n))

    if find_equilibrium:

        def rest(z: np.ndarray) -> np.ndarray:
            x = np.concatenate([z[:n], np.zeros(n), z[n:], np.zeros(n)])
            acc = closed(x)
            return np.concatenate([acc[n : 2 * n], acc[3 * n :]])

        sol = so.root(rest, np.concatenate([x0[:n], x0[2 * n : 3 * n]]), tol=1e-13)
        # the residual decides: hybr may stop on "not making good progress" at round-off
        # (~1e-14) short of its 1e-13 step tolerance, with the rest point found
        if not np.max(np.abs(rest(sol.x))) <= 1e-8:
            raise FjrError(
                f"closed_loop_statespace: no rest point of the closed loop near the set-point "
                f"{np.degrees(r0).tolist()} deg ({sol.message})"
            )
        x0 = np.concatenate([sol.x[:n], np.zeros(n), sol.x[n:], np.zeros(n)])
    v0 = _voltage(controller, x0, r0, n)
    fx = _jacobian(lambda x: f(x, v0), x0, step)
    fv = _jacobian(lambda v: f(x0, v), v0, step)
    cx = _jacobian(lambda x: _voltage(controller, x, r0, n), x0, step)
    cr = _jacobian(lambda r: _voltage(controller, x0, r, n), r0, step)
    a = fx + fv @ cx
    b = fv @ cr
    c = np.hstack([np.eye(n), np.zeros((n, 3 * n))])
    names = [f"{s}{i + 1}" for s in ("q", "dq", "theta", "dtheta") for i in range(n)]
    sys = control.ss(
        a,
        b,
        c,
        np.zeros((n, n)),
        states=names,
        inputs=[f"q_ref{i + 1}" for i in range(n)],
        outputs=[f"q{i + 1}" for i in range(n)],
    )
    sys.equilibrium = {"x": x0, "voltage": v0}  # type: ignore[attr-defined]
    return sys


@dataclass(frozen=True)
class FrequencyResponse:
    """A measured frequency response δq_j / δq_d,j.

    Attributes:
        frequencies_hz: (k,) the excited frequencies.
        response: (k,) complex ratio of the output's and the input's Fourier coefficients.
        magnitude: (k,) |response|. phase_deg: (k,) angle, degrees (unwrapped).
        residual_rms: RMS of the fit's residual over the window, rad (nonlinearity, transients).
        window_s: (start, end) of the fitted window, s.
    """

    frequencies_hz: np.ndarray
    response: np.ndarray
    magnitude: np.ndarray
    phase_deg: np.ndarray
    residual_rms: float
    window_s: tuple[float, float]


@dataclass(frozen=True)
class _JointMultisine:
    offset: np.ndarray
    joint: int
    amps: np.ndarray
    omegas: np.ndarray
    phases: np.ndarray
    derivatives: int

    def sample(self, t: float) -> ReferenceSample:
        n = self.offset.size
        arg = self.omegas * t + self.phases
        q = self.offset.copy()
        q[self.joint] += float(np.sum(self.amps * np.sin(arg)))
        der = np.zeros((self.derivatives, n))
        for k in range(1, self.derivatives + 1):
            # d^k/dt^k sin(arg) = ω^k sin(arg + kπ/2)
            der[k - 1, self.joint] = float(
                np.sum(self.amps * self.omegas**k * np.sin(arg + k * np.pi / 2))
            )
        return ReferenceSample(q=q, derivatives=der)


def measure_frequency_response(
    plant: RobotParams,
    controller: Controller,
    *,
    setpoint: Sequence[float] | np.ndarray,
    frequencies_hz: Sequence[float],
    amplitude_deg: float,
    joint: int = 1,
    resolution_hz: float | None = None,
    settle_periods: int = 1,
    measure_periods: int = 1,
    control_dt_s: float = 0.001,
    timestep_s: float = 0.0005,
    reference_derivatives: int = 0,
) -> FrequencyResponse:
    """Measure δq_j/δq_d,j by a multisine reference through the MuJoCo simulator.

    Args:
        plant: the simulated plant.
        controller: any protocol controller.
        setpoint: q_d about which the reference oscillates, rad, (n,); the run starts at rest
            there (motors at static equilibrium).
        frequencies_hz: excited frequencies; each a whole multiple of ``resolution_hz``.
        amplitude_deg: amplitude of every sine component, degrees.
        joint: the excited and measured joint (1-based).
        resolution_hz: f0, the base frequency (default: the smallest frequency); the fit
            window is ``measure_periods`` whole periods 1/f0 after ``settle_periods``.
        reference_derivatives: how many derivatives the reference sample carries (0: a moving
            set-point, which is what :func:`closed_loop_statespace` linearises).

    Returns:
        :class:`FrequencyResponse`.

    Raises:
        ParameterError: a frequency off the grid, bad joint or set-point; FjrError when the
            run diverges.
    """
    from fjr_mj.simulator import simulate

    n = plant.n_links
    q0 = np.asarray(setpoint, dtype=float).reshape(-1)
    if q0.shape != (n,):
        raise ParameterError(f"setpoint: expected {n} link angles in rad, got {setpoint!r}")
    if not 1 <= joint <= n:
        raise ParameterError(f"joint: expected 1..{n}, got {joint!r}")
    freqs = np.asarray(frequencies_hz, dtype=float)
    if freqs.size == 0 or np.any(freqs <= 0):
        raise ParameterError(
            f"frequencies_hz: expected positive frequencies, got {frequencies_hz!r}"
        )
    f0 = float(freqs.min()) if resolution_hz is None else float(resolution_hz)
    mult = freqs / f0
    if np.any(np.abs(mult - np.round(mult)) > 1e-6) or len(set(np.round(mult))) != freqs.size:
        raise ParameterError(
            f"frequencies_hz: expected distinct whole multiples of resolution_hz = {f0:g} Hz, "
            f"got {freqs.tolist()}"
        )
    k = freqs.size
    phases = -np.pi * np.arange(1, k + 1) * np.arange(k) / k  # Schroeder: low crest factor
    amp = np.radians(amplitude_deg)
    ref = _JointMultisine(
        offset=q0,
        joint=joint - 1,
        amps=np.full(k, amp),
        omegas=2 * np.pi * freqs,
        phases=phases,
        derivatives=int(reference_derivatives),
    )
    period = 1.0 / f0
    t0 = settle_periods * period
    t1 = t0 + measure_periods * period
    res = simulate(
        plant,
        controller,
        ref,
        duration_s=t1 + control_dt_s,
        timestep_s=timestep_s,
        control_dt_s=control_dt_s,
        initial_q=q0,
    )
    if res.status.value != "completed":
        raise FjrError(f"measure_frequency_response: the run diverged: {res.reason}")
    sel = (res.t >= t0 - 1e-9) & (res.t < t1 - 1e-9)
    t = res.t[sel]
    y = res.q_link[sel, joint - 1]
    u = res.q_ref[sel, joint - 1]
    w = 2 * np.pi * freqs
    basis = np.column_stack([np.ones_like(t), np.cos(np.outer(t, w)), np.sin(np.outer(t, w))])
    cy, *_ = np.linalg.lstsq(basis, y, rcond=None)
    cu, *_ = np.linalg.lstsq(basis, u, rcond=None)
    # a cos + b sin = Re[(a - i b) e^{iωt}]
    yk = cy[1 : 1 + k] - 1j * cy[1 + k :]
    uk = cu[1 : 1 + k] - 1j * cu[1 + k :]
    h = yk / uk
    resid = float(np.sqrt(np.mean((y - basis @ cy) ** 2)))
    return FrequencyResponse(
        frequencies_hz=freqs,
        response=h,
        magnitude=np.abs(h),
        phase_deg=np.degrees(np.unwrap(np.angle(h))),
        residual_rms=resid,
        window_s=(float(t[0]), float(t[-1])),
    )

"""``fjr-mj bench``: the cost of the closed loop over bare MuJoCo stepping, and sweep speed-up.

Measured in one process run, best of a few repetitions (wall clock, ``time.perf_counter``):

1. Closed loop: the single-link paper_sec6 plant (friction on), pd controller, 90° step,
   10 s at timestep 0.5 ms / control 1 ms (RK4): ``Simulator.run`` (model built beforehand).
2. Bare stepping: ``mujoco.mj_step`` on the same MjModel for the same number of physics steps,
   (a) without the friction callback (pure MuJoCo) and (b) with it installed (same physics as
   the closed loop, no controller, no logging).
3. Sweep: 8 runs (4 s each) of :func:`fjr_mj.sweep.run_all` with workers=2 against workers=1;
   the speed-up includes starting the process pool.

Targets: closed loop ≤ 2× bare stepping (a); sweep speed-up ≥ 1.7 on 2 cores.
"""

from __future__ import annotations

import os
import time
from typing import Any

__all__ = ["measure", "main"]

_PD = {"type": "pd", "kp": 40.0, "kd": 20.0}


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _sweep_specs(n_runs: int, duration_s: float):
    from fjr_mj.scenario import expand, parse_scenario

    data = {
        "name": "bench_sweep",
        "model": {"links": 1, "preset": "paper_sec6"},
        "controllers": [dict(_PD)],
        "reference": {"type": "step", "target_deg": [90.0]},
        "duration_s": duration_s,
        "sweep": {"scale": {"link.mass": [0.6 + 0.1 * i for i in range(n_runs)]}},
    }
    return expand(parse_scenario(data, source="<bench>"))


def measure(
    *, duration_s: float = 10.0, sweep_runs: int = 8, sweep_duration_s: float = 4.0, repeat: int = 5
) -> dict[str, Any]:
    """Run the three measurements; returns the figures (seconds and ratios)."""
    import mujoco
    import numpy as np

    from fjr_mj.controllers.registry import build_controller
    from fjr_mj.friction import active_hook, friction_callback
    from fjr_mj.params import preset
    from fjr_mj.reference import StepReference
    from fjr_mj.simulator import Simulator
    from fjr_mj.sweep import run_all

    plant = preset("paper_sec6", 1)
    sim = Simulator(plant, timestep_s=0.0005, control_dt_s=0.001, integrator="RK4")
    ctrl = build_controller("pd", plant, 0.001, {k: v for k, v in _PD.items() if k != "type"})
    ref = StepReference((np.radians(90.0),))
    n_steps = round(duration_s / sim.control_dt_s) * sim.steps_per_control

    model = sim.model
    data = mujoco.MjData(model)

    def bare() -> None:
        mujoco.mj_resetData(model, data)
        mujoco.mj_step(model, data, nstep=n_steps)

    hooks: set[str | None] = set()

    def bare_friction() -> None:
        mujoco.mj_resetData(model, data)
        with friction_callback(model, plant.frictions, sim.index.motor_dof, data=data):
            hooks.add(active_hook())  # "native" (C extension) or "python"
            mujoco.mj_step(model, data, nstep=n_steps)

    # Interleaved repetitions, best of each: a slow spell of the shared machine then hits all
    # three alike instead of skewing the ratios.
    closed = t_bare = t_bare_f = float("inf")
    for _ in range(repeat):
        closed = min(closed, _best(lambda: sim.run(ctrl, ref, duration_s=duration_s), 1))
        t_bare = min(t_bare, _best(bare, 1))
        t_bare_f = min(t_bare_f, _best(bare_friction, 1))

    specs = _sweep_specs(sweep_runs, sweep_duration_s)
    t_serial = t_par = float("inf")
    for _ in range(2):  # interleaved, best of each (as above)
        t_serial = min(t_serial, _best(lambda: run_all(specs, workers=1, progress=False), 1))
        t_par = min(t_par, _best(lambda: run_all(specs, workers=2, progress=False), 1))
    return {
        "duration_s": duration_s,
        "physics_steps": n_steps,
        "closed_loop_s": closed,
        "bare_step_s": t_bare,
        "bare_step_friction_s": t_bare_f,
        "ratio_vs_bare": closed / t_bare,
        "ratio_vs_bare_friction": closed / t_bare_f,
        "friction_hook": "/".join(sorted(str(h) for h in hooks)),
        "sweep_runs": sweep_runs,
        "sweep_serial_s": t_serial,
        "sweep_parallel_s": t_par,
        "sweep_speedup": t_serial / t_par,
        "cpu_count": os.cpu_count(),
    }


def main(quick: bool = False) -> int:
    """Print the figures of :func:`measure` (``quick``: 2 s runs, rough figures)."""
    if quick:
        r = measure(duration_s=2.0, sweep_runs=4, sweep_duration_s=1.0, repeat=1)
    else:
        r = measure()
    print(
        f"closed loop, single link, pd, friction on, {r['duration_s']:g} s "
        f"({r['physics_steps']} RK4 steps), {r['friction_hook']} friction hook:"
    )
    print(f"  closed loop (Simulator.run)          {r['closed_loop_s'] * 1e3:8.1f} ms")
    print(
        f"  bare mj_step, no callback            {r['bare_step_s'] * 1e3:8.1f} ms   "
        f"ratio {r['ratio_vs_bare']:.2f}x (target <= 2x)"
    )
    print(
        f"  bare mj_step, friction callback      {r['bare_step_friction_s'] * 1e3:8.1f} ms   "
        f"ratio {r['ratio_vs_bare_friction']:.2f}x"
    )
    print(f"sweep of {r['sweep_runs']} runs ({r['cpu_count']} CPUs):")
    print(f"  workers=1                            {r['sweep_serial_s']:8.2f} s")
    print(
        f"  workers=2                            {r['sweep_parallel_s']:8.2f} s   "
        f"speed-up {r['sweep_speedup']:.2f} (target >= 1.7)"
    )
    return 0

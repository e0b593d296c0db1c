"""``fjr-mj bench`` and ``fjr-mj bench sweep``: what the closed loop costs over bare MuJoCo.

Every figure is a ratio of two timings taken in the same process run, best of a few
interleaved repetitions, so that a slow spell of a shared machine hits both sides alike;
nothing here asserts a time, the targets are printed beside the figures. :func:`measure`: one
closed loop against bare ``mj_step``; :func:`measure_sweep`: batched Monte Carlo sweeps
against serial and batched bare stepping; :func:`measure_memory` (each size in a fresh
process, :func:`memory_probe`) and :func:`measure_executors`. What each case runs:
docs/design.md, section 'Benchmarks'.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Any

from fjr_mj.pool import usable_cpus

__all__ = [
    "measure",
    "measure_sweep",
    "measure_memory",
    "memory_probe",
    "measure_executors",
    "main",
    "main_sweep",
]

_PD = {"type": "pd", "kp": 40.0, "kd": 20.0}

#: Targets printed beside the figures (ratios to one bare serial mj_step per physics step).
SINGLE_TARGET = 1.5
SWEEP_TARGETS = {"pd": 0.65, "fl_hinf": 0.9}


def _best(fn: Any, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def measure(*, duration_s: float = 10.0, repeat: int = 5) -> dict[str, Any]:
    """The single-run figures: closed loop against bare stepping (seconds and the ratio)."""
    import mujoco
    import numpy as np

    from fjr_mj.controllers.registry import build_controller
    from fjr_mj.params import preset
    from fjr_mj.reference import StepReference
    from fjr_mj.simulator import Simulator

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

    closed = t_bare = float("inf")
    for _ in range(repeat):  # interleaved, best of each
        closed = min(closed, _best(lambda: sim.run(ctrl, ref, duration_s=duration_s), 1))
        t_bare = min(t_bare, _best(bare, 1))
    return {
        "duration_s": duration_s,
        "physics_steps": n_steps,
        "friction_instances": int(model.nplugin),
        "closed_loop_s": closed,
        "bare_step_s": t_bare,
        "ratio_vs_bare": closed / t_bare,
        "cpu_count": usable_cpus(),
    }


def _monte_carlo(controller: dict[str, Any], samples: int, duration_s: float) -> Any:
    from fjr_mj.scenario import parse_scenario

    data = {
        "name": f"bench_mc_{controller['type']}",
        "model": {"links": 1, "preset": "paper_sec6"},
        "controllers": [dict(controller)],
        "reference": {"type": "step", "target_deg": [90.0]},
        "duration_s": duration_s,
        "monte_carlo": {"samples": samples, "seed": 1},
    }
    return parse_scenario(data, source="<bench>")


def measure_sweep(
    *, samples: int = 1000, duration_s: float = 4.0, repeat: int = 1, threads: int = 2
) -> dict[str, Any]:
    """The batched-sweep figures (docs/design.md, section 'Benchmarks'): seconds, runs/s and
    ratios."""
    import mujoco
    import mujoco.batch

    from fjr_mj.model import build_model
    from fjr_mj.params import preset
    from fjr_mj.simulator import steps_per_control
    from fjr_mj.workflow import prepare, run_scenario

    control_dt, timestep = 0.001, 0.0005
    steps_per_run = round(duration_s / control_dt) * steps_per_control(timestep, control_dt)
    total_steps = samples * steps_per_run
    model = build_model(preset("paper_sec6", 1), timestep_s=timestep)

    def bare_serial(runs: int = samples) -> None:
        data = mujoco.MjData(model)
        for _ in range(runs):
            mujoco.mj_resetData(model, data)
            mujoco.mj_step(model, data, nstep=steps_per_run)

    # A shared machine's speed drifts over the minutes a Monte Carlo takes: each one's ratio is
    # also taken against bare serial stepping timed just before and just after it (an eighth
    # of the steps each time), the mean of the two.
    probe_runs = max(1, samples // 8)

    def bare_probe() -> float:
        return _best(lambda: bare_serial(probe_runs), 1) / (probe_runs * steps_per_run)

    def bare_batch() -> None:
        b = mujoco.batch.Batch(model, samples, nthread=threads)
        b.step(nstep=steps_per_run)

    laws = {"pd": dict(_PD), "fl_hinf": {"type": "fl_hinf"}}
    scenarios = {k: _monte_carlo(v, samples, duration_s) for k, v in laws.items()}
    for scn in scenarios.values():
        assert len(prepare(scn)) == samples

    timings = {"bare_serial": float("inf"), "bare_batch": float("inf")}
    timings |= {k: float("inf") for k in laws}
    adjacent: dict[str, float] = {}  # law -> bare serial s/step around its best run
    with tempfile.TemporaryDirectory(prefix="fjr_mj_bench_") as tmp:
        for _ in range(repeat):  # interleaved, best of each
            timings["bare_serial"] = min(timings["bare_serial"], _best(bare_serial, 1))
            timings["bare_batch"] = min(timings["bare_batch"], _best(bare_batch, 1))
            for k, scn in scenarios.items():
                out = os.path.join(tmp, k)

                def run(scn: Any = scn, out: str = out) -> None:
                    run_scenario(scn, out_dir=out, progress=False)

                before = bare_probe()
                t = _best(run, 1)
                after = bare_probe()
                if t < timings[k]:
                    timings[k], adjacent[k] = t, 0.5 * (before + after)
    per_step = {k: v / total_steps for k, v in timings.items()}
    serial = per_step["bare_serial"]
    return {
        "samples": samples,
        "duration_s": duration_s,
        "physics_steps": total_steps,
        "threads": threads,
        "cpu_count": usable_cpus(),
        "seconds": timings,
        "runs_per_s": {k: samples / timings[k] for k in laws},
        "per_step_us": {k: v * 1e6 for k, v in per_step.items()},
        "ratio_vs_bare_serial": {k: v / serial for k, v in per_step.items()},
        "bare_serial_adjacent_us": {k: v * 1e6 for k, v in adjacent.items()},
        "ratio_vs_adjacent_bare": {k: per_step[k] / v for k, v in adjacent.items()},
    }


def _status_mb(key: str) -> float | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    return None


def _reset_peak() -> float:
    """Start a new peak-RSS window; returns the RSS now, MB.

    On Linux the high-water mark (``VmHWM``) is reset through ``/proc/self/clear_refs``.
    ``ru_maxrss`` would not do: it starts at the RSS of the process that forked this one."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass
    now = _status_mb("VmRSS")
    if now is not None:
        return now
    import resource  # pragma: no cover - not Linux: the lifetime peak

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _peak_mb() -> float:
    peak = _status_mb("VmHWM")
    if peak is not None:
        return peak
    import resource  # pragma: no cover - not Linux

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def memory_probe(samples: int, duration_s: float, mode: str) -> dict[str, Any]:
    """In a fresh process: peak RSS growth over one pd Monte Carlo of ``samples`` runs, and
    the largest peak RSS of a worker process it started (0 when it ran in this one)."""
    import resource

    from fjr_mj.sweep import run_all, run_sweep
    from fjr_mj.workflow import prepare

    with tempfile.TemporaryDirectory(prefix="fjr_mj_bench_mem_") as tmp:
        warm = prepare(_monte_carlo(_PD, 2, 0.05))  # imports, plugin, first batch
        run_sweep("warm", warm, os.path.join(tmp, "warm"), recording=False, progress=False)
        specs = prepare(_monte_carlo(_PD, samples, duration_s))
        before = _reset_peak()
        if mode == "streamed":
            res = run_sweep(
                "bench", specs, os.path.join(tmp, "out"), recording=False, progress=False,
                signals=False,
            )  # fmt: skip
            n = len(res.records)
        else:
            n = len(run_all(specs, progress=False))
        worker = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0  # kB on Linux
        return {
            "samples": n,
            "mode": mode,
            "peak_growth_MB": _peak_mb() - before,
            "worker_peak_MB": worker,
        }


def measure_memory(
    sizes: tuple[int, ...] = (200, 1000), *, duration_s: float = 4.0
) -> dict[str, dict[int, float]]:
    """Parent peak RSS growth (MB) per sweep size, streamed and held, and the largest worker
    process's peak RSS (``worker_streamed``, ``worker_held``): one subprocess each."""
    out: dict[str, dict[int, float]] = {"streamed": {}, "held": {}}
    workers: dict[str, dict[int, float]] = {"worker_streamed": {}, "worker_held": {}}
    for mode in ("streamed", "held"):
        for n in sizes:
            code = (
                "import json, sys\nfrom fjr_mj.bench import memory_probe\n"
                f"print(json.dumps(memory_probe({n}, {duration_s!r}, {mode!r})))"
            )
            proc = subprocess.run(
                [sys.executable, "-c", code], capture_output=True, text=True, check=True
            )
            got = json.loads(proc.stdout.strip().splitlines()[-1])
            out[mode][n] = got["peak_growth_MB"]
            workers[f"worker_{mode}"][n] = got["worker_peak_MB"]
    return out | workers


def measure_executors(
    *, samples: int = 400, duration_s: float = 4.0, workers: int = 2, repeat: int = 1
) -> dict[str, float]:
    """Runs/s of the pd Monte Carlo written to a folder: in this process, a local pool, and a
    Dask LocalCluster (omitted when Dask is not installed)."""
    from fjr_mj.sweep import run_sweep
    from fjr_mj.workflow import prepare

    specs = prepare(_monte_carlo(_PD, samples, duration_s))
    rates: dict[str, float] = {}

    def timed(label: str, **kw: Any) -> None:
        best = float("inf")
        for _ in range(repeat):
            with tempfile.TemporaryDirectory(prefix="fjr_mj_bench_ex_") as tmp:
                t0 = time.perf_counter()
                run_sweep("bench", specs, tmp, recording=False, progress=False, **kw)
                best = min(best, time.perf_counter() - t0)
        rates[label] = samples / best

    timed("local, 1 process", workers=1)
    timed(f"local pool, {workers} processes", workers=workers)
    try:
        from fjr_mj.executors import DaskExecutor, open_executor

        with open_executor(DaskExecutor(local_workers=workers)) as (ex, n, threads):
            timed(
                f"Dask LocalCluster, {workers} processes", executor=ex, workers=n, nthread=threads
            )
    except ImportError:  # pragma: no cover - without the [dask] extra
        pass
    return rates


def main(quick: bool = False) -> int:
    """Print the figures of :func:`measure` (``quick``: 2 s runs; a smoke check, not a target)."""
    r = measure(duration_s=2.0, repeat=1) if quick else measure()
    if quick:
        print("bench --quick: a smoke check of the benchmark; the figures are not the targets'")
    print(
        f"closed loop, single link, pd, friction plugin on ({r['friction_instances']} instance), "
        f"{r['duration_s']:g} s ({r['physics_steps']} RK4 steps):"
    )
    print(f"  closed loop (Simulator.run)          {r['closed_loop_s'] * 1e3:8.1f} ms")
    print(
        f"  bare mj_step, same model             {r['bare_step_s'] * 1e3:8.1f} ms   "
        f"ratio {r['ratio_vs_bare']:.2f}x (target <= {SINGLE_TARGET}x)"
    )
    return 0


def main_sweep(quick: bool = False) -> int:
    """Print the figures of :func:`measure_sweep` (``quick``: 50 runs of 1 s; a smoke check)."""
    r = measure_sweep(samples=50, duration_s=1.0) if quick else measure_sweep()
    if quick:
        print("bench sweep --quick: a smoke check of the benchmark; the figures are not targets")
    print(
        f"Monte Carlo of the single link, {r['samples']} runs x {r['duration_s']:g} s "
        f"({r['physics_steps']} physics steps), {r['cpu_count']} CPUs, through fjr-mj run's "
        "code path with every output written:"
    )
    ratio, sec, us = r["ratio_vs_bare_serial"], r["seconds"], r["per_step_us"]
    print(f"  {'':28s}{'s':>9s}{'us/step':>10s}{'runs/s':>9s}{'vs bare':>9s}")
    rows = [
        ("bare mj_step, serial", "bare_serial", None),
        (f"bare Batch, {r['threads']} threads", "bare_batch", None),
        ("pd Monte Carlo", "pd", SWEEP_TARGETS["pd"]),
        ("fl_hinf Monte Carlo", "fl_hinf", SWEEP_TARGETS["fl_hinf"]),
    ]
    for label, key, target in rows:
        rate = f"{r['runs_per_s'][key]:9.1f}" if key in r["runs_per_s"] else f"{'':9s}"
        line = f"  {label:28s}{sec[key]:9.2f}{us[key]:10.2f}{rate}{ratio[key]:8.2f}x"
        if target is not None:
            line += f"  (target <= {target}x)"
        print(line)
    print("  against bare serial stepping timed just before and after each Monte Carlo:")
    for key, bare_us in r["bare_serial_adjacent_us"].items():
        target = SWEEP_TARGETS[key]
        print(
            f"  {key + ' Monte Carlo':28s}{'':9s}{bare_us:10.2f}{'':9s}"
            f"{r['ratio_vs_adjacent_bare'][key]:8.2f}x  (target <= {target}x)"
        )
    sizes, dur = ((20, 100), 1.0) if quick else ((200, 1000), r["duration_s"])
    mem = measure_memory(sizes, duration_s=dur)
    print(
        f"parent peak memory growth over a pd Monte Carlo of {dur:g} s runs (MB, peak RSS, "
        "one fresh process per figure):"
    )
    print(f"  {'runs':>28s}" + "".join(f"{n:>9d}" for n in sizes))
    labels = {"streamed": "streamed (fjr-mj run)", "held": "held in memory (run_all)"}
    for mode, label in labels.items():
        print(f"  {label:28s}" + "".join(f"{mem[mode][n]:9.1f}" for n in sizes))
    print("largest worker process's peak RSS (MB; 0: the runs stepped in the parent):")
    for mode, label in labels.items():
        print(f"  {label:28s}" + "".join(f"{mem['worker_' + mode][n]:9.1f}" for n in sizes))
    n_ex, d_ex = (50, 1.0) if quick else (400, r["duration_s"])
    rates = measure_executors(samples=n_ex, duration_s=d_ex)
    print(f"pd Monte Carlo, {n_ex} runs x {d_ex:g} s, npz and summary written, runs/s:")
    for label, rate in rates.items():
        print(f"  {label:36s}{rate:9.1f}")
    return 0

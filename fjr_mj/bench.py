"""``fjr-mj bench`` (``sweep``, ``nlink``): what the closed loop costs over bare MuJoCo.

Every figure is a ratio of two timings taken in the same process run, best of a few
interleaved repetitions, so that a slow spell of a shared machine hits both sides alike;
nothing here asserts a time, the targets are printed beside the figures. :func:`measure`: one
closed loop against bare ``mj_step``; :func:`measure_sweep`: batched Monte Carlo sweeps
against serial and batched bare stepping; :func:`measure_memory` (each size in a fresh
process, :func:`memory_probe`) and :func:`measure_executors`; :func:`measure_nlink`: the n-link
``fl`` and ``fl_hinf`` laws, single runs and Monte Carlos. What each case runs:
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
    "measure_nlink",
    "main_nlink",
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


# ----------------------------------------------------------------------------------------------
# fjr-mj bench nlink: the n-link feedback-linearizing laws

#: Targets printed beside the n-link figures (ratio to bare serial mj_step per physics step),
#: keyed by (law, links, "single" or "monte_carlo"); the pairs without one are printed bare.
NLINK_TARGETS = {
    ("fl_hinf", 2, "monte_carlo"): 2.0,
    ("fl", 7, "monte_carlo"): 3.0,
    ("fl_hinf", 2, "single"): 10.0,
}
#: Step targets of the n-link cases, degrees for links 1..7 (each link half the one before).
_NLINK_TARGET_DEG = (60.0, 30.0, 15.0, 10.0, 10.0, 5.0, 5.0)


def _nlink_scenario(law: str, links: int, samples: int, duration_s: float) -> Any:
    from fjr_mj.scenario import parse_scenario

    data: dict[str, Any] = {
        "name": f"bench_nlink_{law}_{links}",
        "model": {"links": links, "preset": "paper_sec6"},
        "controllers": [{"type": law}],
        "reference": {"type": "step", "target_deg": [list(_NLINK_TARGET_DEG[:links])]},
        "duration_s": duration_s,
    }
    if samples > 1:
        data["monte_carlo"] = {"samples": samples, "seed": 1}
    return parse_scenario(data, source="<bench nlink>")


def _bare_serial_per_step(links: int, runs: int, steps: int) -> float:
    """Seconds per physics step of bare serial mj_step over ``runs`` runs of ``steps`` steps of
    the nominal ``links``-link model (RK4, 0.5 ms)."""
    import mujoco

    from fjr_mj.model import build_model
    from fjr_mj.params import preset

    model = build_model(preset("paper_sec6", links), timestep_s=0.0005)
    data = mujoco.MjData(model)

    def go() -> None:
        for _ in range(runs):
            mujoco.mj_resetData(model, data)
            mujoco.mj_step(model, data, nstep=steps)

    return _best(go, 1) / (runs * steps)


def _nlink_single(law: str, links: int, duration_s: float, repeat: int) -> dict[str, float]:
    """One closed loop (Simulator.run) against bare stepping of the same model, interleaved,
    best of ``repeat`` each; the controller's design is built before the timing."""
    import numpy as np

    from fjr_mj.controllers.registry import build_controller
    from fjr_mj.params import preset
    from fjr_mj.reference import StepReference
    from fjr_mj.simulator import Simulator

    plant = preset("paper_sec6", links)
    sim = Simulator(plant, timestep_s=0.0005, control_dt_s=0.001, integrator="RK4")
    ctrl = build_controller(law, plant, 0.001, {})
    ref = StepReference(tuple(np.radians(_NLINK_TARGET_DEG[:links])))
    sim.run(ctrl, ref, duration_s=0.01)  # designs, caches, first calls
    steps = round(duration_s / sim.control_dt_s) * sim.steps_per_control
    closed = bare = float("inf")
    for _ in range(repeat):
        closed = min(closed, _best(lambda: sim.run(ctrl, ref, duration_s=duration_s), 1))
        bare = min(bare, _bare_serial_per_step(links, 1, steps) * steps)
    return {"closed_s": closed, "bare_s": bare, "steps": steps, "ratio": closed / bare}


def _nlink_monte_carlo(law: str, links: int, samples: int, duration_s: float) -> dict[str, Any]:
    """A ``samples``-run Monte Carlo through fjr-mj run's code path (run_scenario, outcomes
    held in memory, the default workers), per physics step: the time of a short and of a full
    run, their difference over the difference of their physics steps (start-up subtracted:
    processes, imports, the controller's design; a run that diverges counts the steps it
    took), against bare serial stepping of the same model timed just before and after (an
    eighth of the runs each, the mean)."""
    from fjr_mj.simulator import steps_per_control
    from fjr_mj.workflow import run_scenario

    k = steps_per_control(0.0005, 0.001)
    short_s = min(0.05, duration_s / 4)
    scn = _nlink_scenario(law, links, samples, duration_s)

    def run(d: float) -> tuple[float, int, int]:
        """(seconds, physics steps taken, runs not completed)."""
        box: list[Any] = []
        t = _best(lambda: box.append(run_scenario(scn, duration_s=d, recording=False,
                                                  progress=False)), 1)  # fmt: skip
        outs = box[-1]
        steps = sum(k * len(o.result.t) for o in outs if o.result is not None)
        return t, steps, sum(o.status != "completed" for o in outs)

    run(short_s)  # warm: worker imports, caches
    probe_runs = max(1, samples // 8)
    full_steps = round(duration_s / 0.001) * k
    before = _bare_serial_per_step(links, probe_runs, full_steps)
    (t_short, n_short, _), (t_full, n_full, failed) = run(short_s), run(duration_s)
    after = _bare_serial_per_step(links, probe_runs, full_steps)
    per_step = (t_full - t_short) / max(n_full - n_short, 1)
    bare = 0.5 * (before + after)
    return {
        "full_s": t_full,
        "short_s": t_short,
        "failed": failed,
        "per_step_us": per_step * 1e6,
        "bare_us": bare * 1e6,
        "ratio": per_step / bare,
    }


def measure_nlink(
    *,
    samples: int = 256,
    duration_s: float = 1.0,
    single_duration_s: float = 2.0,
    repeat: int = 3,
    cases: tuple[tuple[str, int], ...] = (("fl", 2), ("fl_hinf", 2), ("fl", 7), ("fl_hinf", 7)),
) -> dict[str, Any]:
    """The n-link figures: per (law, links) one closed loop and one Monte Carlo against bare
    serial mj_step of the same model, per physics step (docs/design.md, section
    'Benchmarks')."""
    rows = []
    for law, links in cases:
        single = _nlink_single(law, links, single_duration_s, repeat)
        mc = _nlink_monte_carlo(law, links, samples, duration_s)
        rows.append({"law": law, "links": links, "single": single, "monte_carlo": mc})
    return {
        "samples": samples,
        "duration_s": duration_s,
        "single_duration_s": single_duration_s,
        "cpu_count": usable_cpus(),
        "rows": rows,
    }


def _target_text(law: str, links: int, kind: str) -> str:
    target = NLINK_TARGETS.get((law, links, kind))
    return "" if target is None else f"  (target <= {target:g}x)"


def main_nlink(quick: bool = False) -> int:
    """Print the figures of :func:`measure_nlink` (``quick``: 16 runs of 0.2 s, single runs of
    0.5 s, one repetition; a smoke check, not the targets')."""
    if quick:
        r = measure_nlink(samples=16, duration_s=0.2, single_duration_s=0.5, repeat=1)
        print("bench nlink --quick: a smoke check of the benchmark; the figures are not targets")
    else:
        r = measure_nlink()
    print(
        f"n-link feedback linearization (paper_sec6 on every joint, step to "
        f"{_NLINK_TARGET_DEG[0]:g}/{_NLINK_TARGET_DEG[1]:g}/... deg), {r['cpu_count']} CPUs, "
        "per physics step (RK4, 0.5 ms; control 1 ms) against bare serial mj_step of the same "
        "model:"
    )
    print(
        f"  single run of {r['single_duration_s']:g} s (Simulator.run, best of the repeats, "
        "bare stepping interleaved):"
    )
    print(f"  {'law':10s}{'links':>6s}{'closed s':>10s}{'bare s':>9s}{'vs bare':>9s}")
    for row in r["rows"]:
        s = row["single"]
        print(
            f"  {row['law']:10s}{row['links']:6d}{s['closed_s']:10.3f}{s['bare_s']:9.4f}"
            f"{s['ratio']:8.2f}x" + _target_text(row["law"], row["links"], "single")
        )
    print(
        f"  Monte Carlo of {r['samples']} runs x {r['duration_s']:g} s (run_scenario, default "
        "workers; start-up subtracted: a short run's time taken off; bare serial timed just "
        "before and after):"
    )
    print(
        f"  {'law':10s}{'links':>6s}{'total s':>10s}{'us/step':>9s}{'bare us':>9s}{'vs bare':>9s}"
    )
    for row in r["rows"]:
        m = row["monte_carlo"]
        print(
            f"  {row['law']:10s}{row['links']:6d}{m['full_s']:10.2f}{m['per_step_us']:9.2f}"
            f"{m['bare_us']:9.2f}{m['ratio']:8.2f}x"
            + _target_text(row["law"], row["links"], "monte_carlo")
            + (f"  ({m['failed']} of {r['samples']} runs diverged)" if m["failed"] else "")
        )
    return 0

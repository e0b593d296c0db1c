"""Benchmark of the Taylor-series HJI solver (`fjr-mj bench hji`): time and peak memory.

Random cases: one dense random stable game per ``(n, degree)`` (``gamma = 2 gamma*``,
``gamma*`` from :func:`gamma_min` outside the timing; cubic drift, so every degree has a full
right-hand side). The design case: the game the coupled 7-link ``fl_hinf`` design builds
(28 states, 7 inputs, 14 disturbance channels with fields to degree 4), captured from
:func:`~fjr_mj.controllers.hinf_game.design_game` at the set-point (60, 30, 20, 10, 0, -10,
-20) deg and solved at degree 6. Time is the median wall time of ``repeats`` calls of
:func:`solve_hji` (the solver builds its index tables in every call), memory the
``tracemalloc`` peak of one further call (NumPy buffers; LAPACK's workspace not counted),
shown beside ``8 n**d`` bytes (one degree-d Kronecker coefficient vector, the storage before
symmetric storage) and ``8 C(n+d-1, d)`` (the distinct monomials). The cases in full:
docs/design.md, section 'Benchmarks'.
"""

from __future__ import annotations

import math
import os
import statistics
import time
import tracemalloc
from collections.abc import Sequence

import numpy as np

from fjr_mj.controllers.hji import PolynomialGame, solve_hji
from fjr_mj.controllers.riccati import gamma_min

__all__ = ["run_hji_benchmark", "coupled_design_game", "main"]

#: (n, degree) of the random cases printed by ``fjr-mj bench hji``.
CASES = ((4, 8), (8, 6), (8, 8), (16, 4), (28, 4), (32, 4), (48, 4), (64, 4), (16, 6))
#: Set-point of the coupled 7-link design case, deg.
COUPLED_TARGET_DEG = (60.0, 30.0, 20.0, 10.0, 0.0, -10.0, -20.0)


def _case(n: int, seed: int) -> PolynomialGame:
    rng = np.random.default_rng(seed + 1000 * n)
    m = 1 if n <= 4 else 2
    a = rng.standard_normal((n, n)) / np.sqrt(n) - 1.5 * np.eye(n)
    b = rng.standard_normal((n, m))
    bw = rng.standard_normal((n, 1))
    f2 = rng.standard_normal((n, n**2)) / n
    f3 = rng.standard_normal((n, n**3)) / n**1.5
    c = np.eye(n)
    gstar = gamma_min(a, b, c, bw, tol=1e-3).gamma
    return PolynomialGame(f=[a, f2, f3], g=[b], gw=[bw], h=[c], gamma=2.0 * gstar)


class _Captured(Exception):
    def __init__(self, game: PolynomialGame) -> None:
        super().__init__("captured")
        self.game = game


def coupled_design_game(n_links: int = 7, degree: int = 6) -> tuple[PolynomialGame, float]:
    """The game of the coupled ``fl_hinf`` design on ``n_links`` links (paper_sec6 preset) and
    the seconds spent building it (fields and drift series; the solve not included)."""
    import fjr_mj.controllers.hinf_game as hinf_game
    from fjr_mj.controllers.fl_hinf import FLHinfController
    from fjr_mj.params import preset

    params = preset("paper_sec6", n_links=n_links)
    ctrl = FLHinfController(params, {"coupled": True, "degree": degree}, 0.001)
    original = hinf_game.solve_hji

    def capture(game: PolynomialGame, *, degree: int) -> None:
        raise _Captured(game)

    hinf_game.solve_hji = capture  # type: ignore[assignment]
    start = time.perf_counter()
    try:
        ctrl.design_for(np.radians(COUPLED_TARGET_DEG[:n_links]))
    except _Captured as got:
        return got.game, time.perf_counter() - start
    finally:
        hinf_game.solve_hji = original  # type: ignore[assignment]
    raise RuntimeError("the coupled design did not reach solve_hji")  # pragma: no cover


def _measure(name: str, game: PolynomialGame, degree: int, repeats: int) -> dict:
    n = game.n
    solve_hji(game, degree=degree)  # imports and first-touch outside the timing
    times, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        sol = solve_hji(game, degree=degree)
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    tracemalloc.start()
    tracemalloc.reset_peak()
    base, _ = tracemalloc.get_traced_memory()
    solve_hji(game, degree=degree)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {
        "case": name,
        "n": n,
        "degree": degree,
        "m": game.m,
        "time_s": statistics.median(times),
        "time_min_s": min(times),
        "cpu_s": statistics.median(cpu),
        "peak_mib": (peak - base) / 2**20,
        "kron_mib": 8.0 * n**degree / 2**20,
        "mono_mib": 8.0 * math.comb(n + degree - 1, degree) / 2**20,
        "residual": float(sol.residual(np.full(n, 0.01))),
    }


def run_hji_benchmark(
    cases: Sequence[tuple[int, int]] = CASES,
    seed: int = 0,
    *,
    repeats: int = 3,
    coupled: tuple[int, int] | None = None,
) -> list[dict]:
    """Time and peak memory of :func:`solve_hji` per case.

    Args:
        cases: ``(n, degree)`` pairs of random games.
        seed: random seed of the systems.
        repeats: timed calls per case (the median is reported).
        coupled: ``(n_links, degree)`` of a coupled ``fl_hinf`` design case, or None.

    Returns:
        One dict per case: ``case``, ``n``, ``degree``, ``m``, ``time_s`` (median),
        ``time_min_s``, ``cpu_s`` (median CPU time of this process, ``time.process_time``:
        what a busy machine's other processes do not add), ``peak_mib`` (tracemalloc peak),
        ``kron_mib`` (``8 n**degree`` bytes), ``mono_mib`` (``8 C(n+d-1, d)``), ``residual``
        (HJI residual at ``x = 0.01 * ones``); the design case also ``build_s`` (game building).
    """
    rows = [_measure("random", _case(n, seed), d, repeats) for n, d in cases]
    if coupled is not None:
        game, build_s = coupled_design_game(*coupled)
        # one timed solve (minutes on a shared machine); warm-up and traced call as above
        row = _measure(f"fl_hinf coupled {coupled[0]} links", game, coupled[1], 1)
        row["build_s"] = build_s
        rows.append(row)
    return rows


def main() -> None:
    """Print the benchmark table (median time; tracemalloc peak memory)."""
    rows = run_hji_benchmark(coupled=(7, 6), repeats=3)
    print("HJI Taylor solver (solve_hji), symmetric (monomial) storage; time = median of 3")
    print("(one solve for the coupled design),")
    print("memory = tracemalloc peak of one call (NumPy buffers; LAPACK workspace excluded);")
    print("cpu = this process's CPU time (a busy machine inflates the wall time, much less this)")
    threads = {v: os.environ.get(v, "unset") for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    print(
        f"BLAS threads: {threads} (the solver issues many small BLAS calls; on a busy machine "
        "run with OPENBLAS_NUM_THREADS=1)"
    )
    header = (
        f"{'case':<24} {'n':>3} {'deg':>3} {'m':>2} {'time [s]':>9} {'cpu [s]':>8} "
        f"{'peak [MiB]':>10} {'8n^d [MiB]':>10} {'8C(n+d-1,d)':>11} {'residual':>9}"
    )
    print(header)
    for r in rows:
        print(
            f"{r['case']:<24} {r['n']:>3} {r['degree']:>3} {r['m']:>2} {r['time_s']:>9.3f} "
            f"{r['cpu_s']:>8.3f} "
            f"{r['peak_mib']:>10.1f} {r['kron_mib']:>10.1f} {r['mono_mib']:>11.2f} "
            f"{r['residual']:>9.1e}"
        )
    for r in rows:
        if "build_s" in r:
            print(
                f"{r['case']}: building its game (fields, drift series) took {r['build_s']:.1f} s"
            )
    print("targets: n = 64 degree 4 <= 1 s and <= 100 MiB; n = 8 degree 8 <= 1 s;")
    print("         coupled 7-link design (28 states) degree 6 <= 30 s and <= 2048 MiB")


if __name__ == "__main__":
    main()

"""Benchmark of the Taylor-series HJI solver (`fjr-mj bench hji`): time and peak memory.

Each case is one dense random stable game (``gamma = 2 gamma*``, ``gamma*`` from
:func:`gamma_min` outside the timing); time is the median wall time of ``repeats`` calls of
:func:`solve_hji`, memory the ``tracemalloc`` peak of one further call (LAPACK's workspace not
counted), shown beside the size of the top-degree coefficient vector ``8 n**d`` bytes. The
cases in full: docs/design.md, section 'Benchmarks'.
"""

from __future__ import annotations

import os
import statistics
import time
import tracemalloc
from collections.abc import Sequence

import numpy as np

from fjr_mj.controllers.hji import PolynomialGame, solve_hji
from fjr_mj.controllers.riccati import gamma_min

__all__ = ["run_hji_benchmark", "main"]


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


def run_hji_benchmark(
    cases: Sequence[tuple[int, int]] = ((4, 8), (8, 6), (16, 4), (28, 4), (32, 4)),
    seed: int = 0,
    *,
    repeats: int = 3,
) -> list[dict]:
    """Time and peak memory of :func:`solve_hji` on one dense random game per ``(n, degree)``.

    Args:
        cases: ``(n, degree)`` pairs.
        seed: random seed of the systems.
        repeats: timed calls per case (the median is reported).

    Returns:
        One dict per case: ``n``, ``degree``, ``m``, ``time_s`` (median), ``time_min_s``,
        ``peak_mib`` (tracemalloc peak), ``coef_mib`` (``8 n**degree`` bytes), ``peak_over_coef``,
        ``residual`` (HJI residual at ``x = 0.01 * ones``).
    """
    rows = []
    for n, degree in cases:
        game = _case(n, seed)
        solve_hji(game, degree=degree)  # warm caches / imports outside the timing
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            sol = solve_hji(game, degree=degree)
            times.append(time.perf_counter() - start)
        tracemalloc.start()
        tracemalloc.reset_peak()
        base, _ = tracemalloc.get_traced_memory()
        solve_hji(game, degree=degree)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        coef = 8.0 * n**degree
        rows.append(
            {
                "n": n,
                "degree": degree,
                "m": game.m,
                "time_s": statistics.median(times),
                "time_min_s": min(times),
                "peak_mib": (peak - base) / 2**20,
                "coef_mib": coef / 2**20,
                "peak_over_coef": (peak - base) / coef,
                "residual": float(sol.residual(np.full(n, 0.01))),
            }
        )
    return rows


def main() -> None:
    """Print the benchmark table (median time; tracemalloc peak memory)."""
    rows = run_hji_benchmark()
    print("HJI Taylor solver (solve_hji), one dense random game per case; time = median of 3,")
    print("memory = tracemalloc peak of one call (NumPy buffers; LAPACK workspace excluded)")
    threads = {v: os.environ.get(v, "unset") for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    print(
        f"BLAS threads: {threads} (the solver issues many small BLAS calls; on a busy machine "
        "run with OPENBLAS_NUM_THREADS=1)"
    )
    header = (
        f"{'n':>4} {'deg':>4} {'m':>2} {'time [s]':>10} {'peak [MiB]':>11} "
        f"{'8n^d [MiB]':>11} {'peak/8n^d':>10} {'residual':>10}"
    )
    print(header)
    for r in rows:
        print(
            f"{r['n']:>4} {r['degree']:>4} {r['m']:>2} {r['time_s']:>10.3f} {r['peak_mib']:>11.1f} "
            f"{r['coef_mib']:>11.2f} {r['peak_over_coef']:>10.1f} {r['residual']:>10.1e}"
        )


if __name__ == "__main__":
    main()

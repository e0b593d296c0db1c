"""Monte Carlo seeding: the seed decides the samples, and different seeds give different streams."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_mj.params import TOLERANCES
from fjr_mj.scenario import expand, parse_scenario


def _samples(
    seed: int | None = None, mc_seed: int | None = None, n: int = 12, names: list | None = None
) -> np.ndarray:
    data = {
        "name": "seeding",
        "model": {"links": 1, "preset": "paper_sec6"},
        "controllers": [{"type": "pd"}],
        "reference": {"type": "step", "target_deg": 90},
        "duration_s": 0.1,
        "monte_carlo": {"samples": n, **({} if mc_seed is None else {"seed": mc_seed})},
    }
    if seed is not None:
        data["seed"] = seed
    specs = expand(parse_scenario(data, source="<test>"))
    keys = sorted({k for s in specs for k, _ in s.mc_scale})
    if names is not None:
        names.extend(keys)
    return np.array([[dict(s.mc_scale)[k] for k in keys] for s in specs])


def test_the_scenario_seed_changes_the_samples() -> None:
    a, b = _samples(seed=7), _samples(seed=8)
    assert a.shape == b.shape == (12, a.shape[1]) and a.shape[1] >= 5
    assert not np.array_equal(a, b)
    np.testing.assert_array_equal(a, _samples(seed=7))  # and the same seed, the same samples


def test_streams_of_neighbouring_seeds_do_not_coincide() -> None:
    # Not equal at any pair of sample positions (a stream shifted by one sample, as from
    # seeding sample k with seed + k, would match seed 8's sample k to seed 7's sample k + 1).
    a, b = _samples(seed=7), _samples(seed=8)
    for i in range(len(a)):
        for j in range(len(b)):
            assert not np.array_equal(a[i], b[j]), (i, j)
    # and within one stream every sample is its own
    assert len({tuple(r) for r in a}) == len(a)


def test_monte_carlo_seed_overrides_the_scenario_seed() -> None:
    np.testing.assert_array_equal(_samples(seed=1, mc_seed=7), _samples(seed=7))
    assert not np.array_equal(_samples(seed=1, mc_seed=7), _samples(seed=1))


@pytest.mark.parametrize("seed", [0, 7])
def test_samples_are_uniform_within_the_tolerances(seed: int) -> None:
    # Factors 1 ± tolerance: every factor inside, and over 400 samples the spread fills the
    # band: no sample in the outer 5 % of the band's width at one end has probability
    # 0.95^400 ≈ 1e-9 for a uniform draw.
    names: list[str] = []
    data = _samples(seed=seed, n=400, names=names)
    for j, name in enumerate(names):
        group, field = name.split(".")
        tol = TOLERANCES[f"{group.split('[')[0]}.{field}"]
        assert np.all(np.abs(data[:, j] - 1.0) <= tol * (1 + 1e-12)), name
        assert data[:, j].min() < 1 - 0.9 * tol and data[:, j].max() > 1 + 0.9 * tol, name

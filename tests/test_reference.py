"""References: exact derivatives against finite differences, boundary conditions, labels."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from fjr_mj.reference import (
    DERIVATIVE_ORDER,
    MultisineReference,
    Reference,
    SineReference,
    SmoothStepReference,
    StepReference,
    schroeder_phases,
)

REFS = [
    SmoothStepReference((0.1, -0.2), (1.5, 0.7), ramp_s=2.0, start_s=0.3),
    SineReference((0.5,), (0.2,), frequency_hz=0.7, phase_rad=0.4),
    MultisineReference((1.0, 0.5), (0.05, 0.03, 0.02), (0.1, 0.35, 0.9)),
]


def _fd(ref, t: float, order: int, h: float = 1e-4) -> np.ndarray:
    """Central difference of derivative order-1 (exact from the reference) at t."""
    lo, hi = ref.sample(t - h).derivative(order - 1), ref.sample(t + h).derivative(order - 1)
    return (hi - lo) / (2 * h)


@pytest.mark.parametrize("ref", REFS, ids=lambda r: type(r).__name__)
@pytest.mark.parametrize("t", [0.45, 1.1, 2.0])
def test_derivatives_match_finite_differences(ref, t):
    for order in range(1, DERIVATIVE_ORDER + 1):
        exact = ref.sample(t).derivative(order)
        # Central differences err by h²/6 f^(k+1) ≈ 1e-7 relative here (h = 1e-4 s).
        scale = max(1.0, float(np.max(np.abs(exact))))
        np.testing.assert_allclose(_fd(ref, t, order), exact, rtol=0, atol=1e-5 * scale)


def test_smooth_step_boundary_conditions():
    ref = SmoothStepReference((0.2,), (1.7,), ramp_s=2.0, start_s=0.5)
    for t in (0.0, 0.5):
        s = ref.sample(t)
        np.testing.assert_allclose(s.q, [0.2], atol=1e-15)
        np.testing.assert_allclose(s.derivatives, 0.0, atol=1e-12)
    for t in (2.5, 9.0):
        s = ref.sample(t)
        np.testing.assert_allclose(s.q, [1.7], atol=1e-12)
        np.testing.assert_allclose(s.derivatives, 0.0, atol=1e-12)
    # Just inside the ramp the derivatives tend to 0 (continuity up to order 4): the 4th
    # derivative grows like 15120 Δ τ / T⁴, ≈ 1.4e-4 rad/s⁴ at τ = 5e-8.
    eps = 1e-7
    for t in (0.5 + eps, 2.5 - eps):
        np.testing.assert_allclose(ref.sample(t).derivatives, 0.0, atol=1e-3)
    # Symmetric ramp: half way at the midpoint, peak speed 315/128 · Δ/T (degree-9 blend).
    mid = ref.sample(1.5)
    np.testing.assert_allclose(mid.q, [0.95], atol=1e-12)
    np.testing.assert_allclose(mid.derivative(1), [315 / 128 * 1.5 / 2.0], rtol=1e-12)


def test_step_is_constant_with_zero_derivatives():
    ref = StepReference((math.pi / 2, 0.3))
    s = ref.sample(3.0)
    np.testing.assert_array_equal(s.q, [math.pi / 2, 0.3])
    assert s.derivatives.shape == (DERIVATIVE_ORDER, 2)
    assert not s.derivatives.any()
    assert ref.label == "90_17.1887deg"
    assert StepReference((math.pi,)).label == "180deg"
    assert ref.to_meta() == {"type": "step", "target_deg": [90.0, 17.188733854]}


def test_sine_values():
    ref = SineReference((0.5,), (0.2,), frequency_hz=0.25)
    np.testing.assert_allclose(ref.sample(1.0).q, [0.7], atol=1e-15)  # quarter period
    np.testing.assert_allclose(ref.sample(0.0).derivative(1), [0.2 * 2 * math.pi * 0.25])


def test_multisine_is_the_sum_of_its_sines():
    freqs, amps = (0.1, 0.3), (0.05, 0.02)
    ms = MultisineReference((1.0,), amps, freqs, phases_rad=(0.1, 0.2))
    parts = [
        SineReference((0.0,), (a,), f, ph) for a, f, ph in zip(amps, freqs, (0.1, 0.2), strict=True)
    ]
    for t in (0.0, 0.7, 3.3):
        want = 1.0 + sum(p.sample(t).q for p in parts)
        np.testing.assert_allclose(ms.sample(t).q, want, atol=1e-15)
    assert MultisineReference((0.0,), (0.1,), (0.1, 0.2, 0.4)).phases_rad == schroeder_phases(3)


def test_references_follow_the_protocol_and_pickle():
    for ref in REFS + [StepReference((1.0,))]:
        assert isinstance(ref, Reference)
        assert pickle.loads(pickle.dumps(ref)) == ref
        assert ref.to_meta()["type"]


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: SmoothStepReference((0.0,), (1.0,), ramp_s=0.0), "ramp_s"),
        (lambda: SmoothStepReference((0.0,), (1.0, 2.0), ramp_s=1.0), "one per link"),
        (lambda: SineReference((0.0,), (1.0,), frequency_hz=-1.0), "frequency_hz"),
        (lambda: MultisineReference((0.0,), (1.0, 2.0), (0.1, 0.2, 0.3)), "one amplitude"),
        (lambda: MultisineReference((0.0,), (1.0,), (0.1, 0.1)), "distinct"),
    ],
)
def test_bad_references(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize(
    "ref",
    [
        StepReference((1.0, 0.5)),
        SmoothStepReference((0.1, 0.2), (1.0, 0.5), ramp_s=1.5, start_s=0.3),
        SineReference((0.1,), (0.3,), frequency_hz=0.7, phase_rad=0.2),
        MultisineReference((0.1, -0.2), (0.01, 0.02, 0.005), (0.1, 0.5, 1.3)),
    ],
)
def test_grid_is_sample_at_every_time(ref) -> None:
    # The simulator samples references once on the control grid (grid); it must be sample()
    # at each t. Same formulas elementwise; a multisine sums its tones by a matrix product in
    # another order (round-off: a few ulp of the largest term, |a ω⁴| ≲ 0.3 here).
    t = np.arange(0.0, 3.0, 1e-3)
    q, d = ref.grid(t)
    assert q.shape == (len(t), ref.n_links) and d.shape == (len(t), 4, ref.n_links)
    qs = np.array([ref.sample(x).q for x in t])
    ds = np.array([ref.sample(x).derivatives for x in t])
    np.testing.assert_allclose(q, qs, rtol=0, atol=1e-15)
    np.testing.assert_allclose(d, ds, rtol=0, atol=1e-13)

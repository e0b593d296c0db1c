"""The integral state of fl_hinf and nl_hinf (issue 11): offsets removed from any start, the
nominal transient left alone, anti-windup on the state's bound and on saturation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from fjr_mj.controllers.base import BatchMeasurement
from fjr_mj.controllers.feedback_linearization import SingleLinkFJR
from fjr_mj.controllers.integral import ChainLoop, IntegralState, NominalLoop
from fjr_mj.controllers.registry import build_controller
from fjr_mj.errors import ParameterError
from fjr_mj.params import preset
from fjr_mj.reference import StepReference
from fjr_mj.simulator import BatchSimulator, RunStatus


@pytest.fixture(scope="module")
def sec6():
    return preset("paper_sec6")


def test_constant_mismatch_is_removed_from_a_start_outside_any_band(sec6):
    """link.mass ×1.5, step 0 → 160°: the proportional law alone rests 26.7° short (fl_hinf),
    a transient that never comes within 10° of the target. The default integral removes the
    offset: |error| < 0.5° by 30 s, for both laws. The former band (mode ``band``, 10°) keeps
    the offset (> 10°): the check can fail."""
    plant = sec6.scaled({"link.mass": 1.5})
    target = math.radians(160)
    ref = StepReference((target,))
    laws = [build_controller(kind, sec6, 1e-3, {}) for kind in ("fl_hinf", "nl_hinf")]
    res = BatchSimulator([plant] * 2).run(laws, [ref] * 2, duration_s=30.0)
    assert all(r.status is RunStatus.COMPLETED for r in res)
    err = [math.degrees(abs(r.q_link[-1, 0] - target)) for r in res]
    assert max(err) < 0.5, err
    band = build_controller("fl_hinf", sec6, 1e-3, {"integral": "band"})
    (old,) = BatchSimulator([plant]).run([band], [ref], duration_s=8.0)
    assert math.degrees(abs(old.q_link[-1, 0] - target)) > 10.0


def test_nominal_transient_winds_nothing_up(sec6):
    """On the nominal plant the default integrand q − q̂ stays at the nominal loop's round-off,
    so the step response is the law's own without integral action (mode ``band`` with a band
    of 1e-9°: e_I ≡ 0): to 1e-5 rad, against a 1.57 rad step."""
    laws = [
        build_controller("fl_hinf", sec6, 1e-3, {}),
        build_controller("fl_hinf", sec6, 1e-3, {"integral": "band", "integral_band_deg": 1e-9}),
        build_controller("nl_hinf", sec6, 1e-3, {}),
        build_controller("nl_hinf", sec6, 1e-3, {"integral": "band", "integral_band_deg": 1e-9}),
    ]
    ref = StepReference((math.radians(90),))
    res = BatchSimulator([sec6] * 4).run(laws, [ref] * 4, duration_s=3.0)
    for a, b in ((0, 1), (2, 3)):
        assert np.max(np.abs(res[a].q_link - res[b].q_link)) < 1e-5
    # ...and the integral state itself is tiny (measured ~1e-9 rad s).
    assert np.max(np.abs(laws[0]._integ.value)) < 1e-6


def test_integral_bound_and_conditional_integration():
    """|e_I| ≤ limit; with a voltage limit, e_I holds only where the last command saturated
    and integrating would push it further (v · ∂V/∂e_I · integrand > 0)."""
    st = IntegralState(1, 0.5, np.array([10.0]))
    st.reset_batch(4)
    st.update(0.0, np.zeros((4, 1)))
    st.record(np.array([[12.0], [12.0], [-12.0], [5.0]]))
    dv = np.ones((4, 1))
    x = np.array([[1.0], [-1.0], [1.0], [1.0]])
    out = st.update(0.1, x, dv)
    # Row 0: saturated high and pushing higher: held. Row 1: saturated, integrating back: on.
    # Row 2: saturated low, a positive step pulls it back: on. Row 3: not saturated: on.
    np.testing.assert_allclose(out[:, 0], [0.0, -0.1, 0.1, 0.1])
    for k in range(2, 20):
        out = st.update(0.1 * k, np.full((4, 1), 10.0), None)
    np.testing.assert_array_equal(out, 0.5)
    # Without a voltage limit nothing is held.
    free = IntegralState(1, 1.0, np.array([math.inf]))
    free.reset_batch(1)
    free.update(0.0, np.ones((1, 1)))
    free.record(np.array([[1e6]]))
    assert free.update(0.5, np.ones((1, 1)), np.ones((1, 1)))[0, 0] == 0.5


def test_chain_loop_is_the_exact_chain_with_held_input():
    """e^(r) = u with u held: the update equals expm of the augmented chain."""
    r, h = 4, 1e-3
    loop = ChainLoop(r)
    loop.reset_batch(2)
    e0 = np.random.default_rng(0).normal(size=(2, r, 1))
    loop.advance(0.0, e0)
    u = np.array([[0.7], [-2.0]])
    loop.hold(u)
    got = loop.advance(h, e0 * 0.0)  # the measured error is only used at the first call
    aug = np.zeros((r + 1, r + 1))
    aug[np.arange(r), np.arange(1, r + 1)] = 1.0
    phi = expm(aug * h)
    for i in range(2):
        want = phi @ np.append(e0[i, :, 0], u[i, 0])
        np.testing.assert_allclose(got[i, :, 0], want[:r], rtol=1e-13, atol=1e-15)


def test_nominal_loop_holds_the_static_equilibrium(sec6):
    """At rest at q_d with the holding voltage the nominal loop stays there (friction f2(0) = 0)."""
    m = SingleLinkFJR.from_params(sec6)
    q_d = np.array([1.2])
    th = np.array([m.static_theta(1.2)])
    meas = BatchMeasurement(0.0, q_d[:, None], np.zeros((1, 1)), th[:, None], np.zeros((1, 1)))
    loop = NominalLoop(m)
    loop.advance(0.0, meas)
    loop.hold(np.array([m.holding_voltage(1.2)]))
    out = loop.advance(0.5, meas)
    np.testing.assert_allclose(out.q[0, 0], 1.2, atol=1e-12)
    np.testing.assert_allclose(out.theta[0, 0], th[0], atol=1e-12)


def test_bad_integral_mode(sec6):
    with pytest.raises(ParameterError, match="fl_hinf.integral: expected one of model, error"):
        build_controller("fl_hinf", sec6, 1e-3, {"integral": "always"})
    with pytest.raises(ParameterError, match="nl_hinf.integral_limit: expected a positive"):
        build_controller("nl_hinf", sec6, 1e-3, {"integral_limit": 0})


@pytest.mark.parametrize("looped", [False, True], ids=["stacked_laws", "looped_laws"])
def test_fl_hinf_nominal_loop_stacked_beside_the_rows_keeps_each_rows_bits(monkeypatch, looped):
    # fl_hinf evaluates the measured rows and its nominal loop's rows as one stack of 2m rows,
    # each nominal row under its own row's law: over a batch of distinct plants whose
    # set-points select three different designs (several laws: RowLaws' per-row coefficient
    # stack, or with ``looped`` its loop over the groups), every row must keep exactly the
    # bits of the same run alone, where the stack is its own 2 rows and one law.
    from fjr_mj.controllers.hinf_game import RowLaws
    from fjr_mj.simulator import Simulator

    if looped:
        monkeypatch.setattr(RowLaws, "MAX_STACK", 0)
    nominal = preset("paper_sec6", 1)
    rng = np.random.default_rng(3)
    plants = [nominal.scaled(nominal.sample_tolerances(rng)) for _ in range(5)]
    targets = [90.0, 30.0, 90.0, 60.0, 30.0]
    refs = [StepReference((math.radians(d),)) for d in targets]
    ctrl = build_controller("fl_hinf", nominal, 1e-3, {})
    batch = BatchSimulator(plants).run([ctrl] * len(plants), refs, duration_s=0.5)
    assert len(ctrl._row_laws[0].groups) == 3  # three design cells in one batch
    for plant, ref, a in zip(plants, refs, batch, strict=True):
        alone = build_controller("fl_hinf", nominal, 1e-3, {})
        b = Simulator(plant).run(alone, ref, duration_s=0.5)
        assert a.status == b.status == RunStatus.COMPLETED
        assert np.array_equal(a.q_link, b.q_link) and np.array_equal(a.voltage, b.voltage)

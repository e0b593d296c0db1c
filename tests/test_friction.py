"""Feeny–Moon friction (paper eq. 9) and its scoped, per-model passive-force callback."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from fjr_mj.errors import ParameterError
from fjr_mj.friction import (
    feeny_moon,
    feeny_moon_derivative,
    friction_callback,
    installed_models,
)
from fjr_mj.model import ModelIndex, build_model
from fjr_mj.params import FrictionParams, preset

FM = {"coulomb": 0.1, "mu_k": 0.6, "alpha": 50.0, "beta": 10.0}


def test_zero_at_rest_and_odd() -> None:
    v = np.linspace(-5.0, 5.0, 1001)
    assert feeny_moon(0.0, **FM) == 0.0
    # Oddness is exact in floating point: tanh and |.| are symmetric.
    np.testing.assert_array_equal(feeny_moon(-v, **FM), -feeny_moon(v, **FM))


def test_limits_kinetic_and_static_peak() -> None:
    # |v| → ∞: tanh → 1, sech → 0, so f2 → mu_k fc (sech(beta·1e3) underflows to 0 exactly).
    np.testing.assert_allclose(feeny_moon(1e3, **FM), 0.6 * 0.1, rtol=1e-15, atol=0)
    np.testing.assert_allclose(feeny_moon(-1e3, **FM), -0.6 * 0.1, rtol=1e-15, atol=0)
    # beta ≪ alpha: tanh saturates (|v| ~ 5/alpha) long before sech decays (|v| ~ 1/beta), so
    # the peak is fc (1 - O(beta/alpha)): within 2 % for beta/alpha = 1e-3.
    sharp = {"coulomb": 2.0, "mu_k": 0.3, "alpha": 1000.0, "beta": 1.0}
    v = np.linspace(0.0, 1.0, 200001)
    f = feeny_moon(v, **sharp)
    assert 0.98 * 2.0 < f.max() <= 2.0
    assert v[np.argmax(f)] < 0.02


def test_derivative_matches_finite_differences() -> None:
    v = np.concatenate([np.linspace(-2.0, 2.0, 401), [0.0, 1e-4, -3e-3]])
    h = 1e-6
    fd = (feeny_moon(v + h, **FM) - feeny_moon(v - h, **FM)) / (2 * h)
    # Central differences: truncation h² f'''/6 with |f'''| ≲ fc α³ = 1.25e4 → 2e-9, round-off
    # eps·fc/h ≈ 2e-11; atol 1e-8 N m s/rad covers both (f' itself is up to fc α = 5).
    np.testing.assert_allclose(feeny_moon_derivative(v, **FM), fd, rtol=0, atol=1e-8)
    # Smooth at rest: the slope there is fc α (what bounds an explicit integrator's step).
    np.testing.assert_allclose(feeny_moon_derivative(0.0, **FM), 0.1 * 50.0, rtol=1e-15)


def test_parameters_broadcast_per_joint() -> None:
    v = np.array([0.3, -0.2])
    out = feeny_moon(v, coulomb=[0.1, 0.2], mu_k=[0.5, 1.0], alpha=[10.0, 20.0], beta=[1.0, 0.0])
    expected = [
        0.1 * (0.5 + 0.5 / np.cosh(0.3)) * np.tanh(3.0),
        0.2 * np.tanh(-4.0),
    ]
    np.testing.assert_allclose(out, expected, rtol=1e-14, atol=0)  # round-off only


def _passive(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    mujoco.mj_forward(model, data)
    return data.qfrc_passive.copy()


def _random_state(model: mujoco.MjModel, data: mujoco.MjData, seed: int) -> None:
    rng = np.random.default_rng(seed)
    data.qpos[:] = rng.uniform(-np.pi, np.pi, model.nq)
    data.qvel[:] = rng.uniform(-0.5, 0.5, model.nv)


@pytest.mark.parametrize("n_links", [1, 3])
def test_callback_adds_exactly_minus_f2_on_motor_dofs(n_links: int) -> None:
    params = preset("paper_table", n_links).with_values({"friction[1].coulomb": 0.25})
    model = build_model(params)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    _random_state(model, data, seed=n_links)
    without = _passive(model, data)
    with friction_callback(model, params.frictions, idx.motor_dof, data=data) as active:
        assert active
        with_hook = _passive(model, data)
        other = mujoco.MjData(model)  # a second MjData takes the uncached path
        other.qpos[:], other.qvel[:] = data.qpos, data.qvel
        with_hook_other = _passive(model, other)
    fr = params.frictions
    f2 = feeny_moon(
        data.qvel[idx.motor_dof],
        coulomb=[f.coulomb for f in fr],
        mu_k=[f.mu_k for f in fr],
        alpha=[f.alpha for f in fr],
        beta=[f.beta for f in fr],
    )
    expected = np.zeros(model.nv)
    expected[idx.motor_dof] = -f2
    # Scalar math in the hook vs numpy here: a few ulps of |f2| ≤ 0.25 N m.
    np.testing.assert_allclose(with_hook - without, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(with_hook_other - without, expected, rtol=0, atol=1e-15)
    assert mujoco.get_mjcb_passive() is None


def test_two_models_in_one_process_get_their_own_friction() -> None:
    pa = preset("paper_table").with_values({"friction.coulomb": 0.1, "friction.mu_k": 1.0})
    pb = preset("paper_table", 2).with_values({"friction.coulomb": 0.7, "friction.alpha": 5.0})
    ma, mb = build_model(pa), build_model(pb)
    da, db = mujoco.MjData(ma), mujoco.MjData(mb)
    ia, ib = ModelIndex.from_model(ma), ModelIndex.from_model(mb)
    _random_state(ma, da, seed=1)
    _random_state(mb, db, seed=2)
    base_a, base_b = _passive(ma, da), _passive(mb, db)
    with friction_callback(ma, pa.frictions, ia.motor_dof, data=da):
        with friction_callback(mb, pb.frictions, ib.motor_dof, data=db):
            fa, fb = _passive(ma, da) - base_a, _passive(mb, db) - base_b
        # Inner context closed: model a keeps its friction, model b has none.
        fa_after, fb_after = _passive(ma, da) - base_a, _passive(mb, db) - base_b
        assert installed_models() == 1
    assert installed_models() == 0
    exp_a = -0.1 * np.tanh(50.0 * da.qvel[ia.motor_dof])  # mu_k = 1: no Stribeck term
    exp_b = -feeny_moon(db.qvel[ib.motor_dof], coulomb=0.7, mu_k=0.6, alpha=5.0, beta=10.0)
    np.testing.assert_allclose(fa[ia.motor_dof], exp_a, rtol=0, atol=1e-15)  # round-off
    np.testing.assert_allclose(fb[ib.motor_dof], exp_b, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(fa_after, fa)
    np.testing.assert_array_equal(fb_after, 0.0)


def test_reentrant_for_the_same_model_innermost_wins() -> None:
    p1 = preset("paper_table").with_values({"friction.coulomb": 0.1})
    p2 = preset("paper_table").with_values({"friction.coulomb": 0.3})
    model = build_model(p1)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    _random_state(model, data, seed=3)
    base = _passive(model, data)
    with friction_callback(model, p1.frictions, idx.motor_dof):
        f1 = _passive(model, data) - base
        with friction_callback(model, p2.frictions, idx.motor_dof):
            f2 = _passive(model, data) - base
        f1_again = _passive(model, data) - base
    np.testing.assert_allclose(f2, 3.0 * f1, rtol=1e-14, atol=1e-17)  # f2 is linear in fc
    np.testing.assert_array_equal(f1_again, f1)


def test_no_hook_after_context_even_after_an_exception() -> None:
    params = preset("paper_table")
    model = build_model(params)
    idx = ModelIndex.from_model(model)
    with pytest.raises(RuntimeError, match="boom"):
        with friction_callback(model, params.frictions, idx.motor_dof):
            assert mujoco.get_mjcb_passive() is not None
            raise RuntimeError("boom")
    assert mujoco.get_mjcb_passive() is None
    assert installed_models() == 0


def test_previous_hook_is_restored_and_serves_unknown_models() -> None:
    params = preset("paper_table")
    model, foreign = build_model(params), build_model(params)
    idx = ModelIndex.from_model(model)
    calls: list[int] = []

    def previous(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        calls.append(1)

    mujoco.set_mjcb_passive(previous)
    try:
        with friction_callback(model, params.frictions, idx.motor_dof):
            mujoco.mj_forward(model, mujoco.MjData(model))
            assert calls == []  # our model: dispatched to our friction only
            mujoco.mj_forward(foreign, mujoco.MjData(foreign))
            assert calls == [1]  # a model we do not know: the previous hook
        assert mujoco.get_mjcb_passive() is previous
    finally:
        mujoco.set_mjcb_passive(None)


def test_friction_off_installs_nothing() -> None:
    params = preset("paper_table").with_values({"friction.coulomb": 0.0})
    model = build_model(params)
    idx = ModelIndex.from_model(model)
    with friction_callback(model, params.frictions, idx.motor_dof) as active:
        assert active is False
        assert mujoco.get_mjcb_passive() is None


def test_bad_arguments_are_rejected() -> None:
    params = preset("paper_table")
    model = build_model(params)
    with pytest.raises(ParameterError, match="one FrictionParams per motor dof"):
        with friction_callback(model, (FrictionParams(),) * 2, [0]):
            pass
    with pytest.raises(ParameterError, match="dof address 5 out of range"):
        with friction_callback(model, params.frictions, [5]):
            pass


def test_building_a_model_inside_an_open_friction_context() -> None:
    # The binding cannot pass a model under compilation to a Python passive hook; build_model
    # suspends the hook while compiling, and the open context keeps working afterwards.
    p = preset("paper_sec6")
    m = build_model(p)
    d = mujoco.MjData(m)
    dof = [int(m.joint("motor1").dofadr[0])]
    d.qvel[dof[0]] = 0.3
    mujoco.mj_forward(m, d)
    without = float(d.qfrc_passive[dof[0]])
    with friction_callback(m, p.frictions, dof, data=d):
        hook = mujoco.get_mjcb_passive()
        other = build_model(preset("paper_table", 2))
        assert other.nu == 2
        assert mujoco.get_mjcb_passive() is hook
        mujoco.mj_forward(m, d)
        f = p.frictions[0]
        expected = -feeny_moon(0.3, coulomb=f.coulomb, mu_k=f.mu_k, alpha=f.alpha, beta=f.beta)
        # same operations in the same order up to the hook's scalar sech: round-off only
        np.testing.assert_allclose(d.qfrc_passive[dof[0]] - without, expected, rtol=1e-12)
    assert mujoco.get_mjcb_passive() is None

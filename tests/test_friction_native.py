"""The optional native (C) friction hook against the Python one: same physics, same scoping."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from fjr_mj import friction
from fjr_mj.controllers.registry import build_controller
from fjr_mj.friction import active_hook, friction_callback, hook_suspended, installed_models
from fjr_mj.model import ModelIndex, build_model
from fjr_mj.params import preset
from fjr_mj.reference import StepReference
from fjr_mj.simulator import Simulator

needs_native = pytest.mark.skipif(
    friction._native is None, reason="native friction extension not built (no compiler)"
)

_PD = {"kp": 20.0, "kd": 1.0}


@pytest.fixture
def native(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("FJR_MJ_PYTHON_FRICTION", raising=False)
    assert friction.native_available()


def _closed_loop(monkeypatch: pytest.MonkeyPatch, python: bool) -> tuple[object, list]:
    if python:
        monkeypatch.setenv("FJR_MJ_PYTHON_FRICTION", "1")
    else:
        monkeypatch.delenv("FJR_MJ_PYTHON_FRICTION", raising=False)
    plant = preset("paper_sec6", 1)
    sim = Simulator(plant, timestep_s=0.0005, control_dt_s=0.001, integrator="RK4")
    ctrl = build_controller("pd", plant, 0.001, _PD)
    seen: list = []
    inner = type(ctrl).__call__

    def call(self, *args, **kwargs):  # note which hook is in while the loop runs
        seen.append(active_hook())
        return inner(self, *args, **kwargs)

    monkeypatch.setattr(type(ctrl), "__call__", call)
    res = sim.run(ctrl, StepReference((np.radians(90.0),)), duration_s=1.0)
    return res, sorted(set(seen))


@needs_native
def test_closed_loop_native_and_python_hooks_agree_bit_for_bit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    nat, seen_nat = _closed_loop(monkeypatch, python=False)
    py, seen_py = _closed_loop(monkeypatch, python=True)
    assert seen_nat == ["native"] and seen_py == ["python"]
    # Same formula, same operation order, same libm exp/tanh: the trajectories are identical.
    for name in ("q_link", "dq_link", "q_motor", "dq_motor", "voltage"):
        np.testing.assert_array_equal(getattr(nat, name), getattr(py, name), err_msg=name)
    assert np.ptp(nat.dq_motor) > 1.0  # the motor moved: friction was exercised


def _passive(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    mujoco.mj_forward(model, data)
    return data.qfrc_passive.copy()


@needs_native
def test_two_models_get_their_own_friction_on_the_native_path(native: None) -> None:
    pa = preset("paper_table").with_values({"friction.coulomb": 0.1, "friction.mu_k": 1.0})
    pb = preset("paper_table", 2).with_values({"friction.coulomb": 0.7, "friction.alpha": 5.0})
    ma, mb = build_model(pa), build_model(pb)
    da, db = mujoco.MjData(ma), mujoco.MjData(mb)
    ia, ib = ModelIndex.from_model(ma), ModelIndex.from_model(mb)
    rng = np.random.default_rng(3)
    for m, d in ((ma, da), (mb, db)):
        d.qpos[:] = rng.uniform(-1, 1, m.nq)
        d.qvel[:] = rng.uniform(-2, 2, m.nv)
    base_a, base_b = _passive(ma, da), _passive(mb, db)
    with friction_callback(ma, pa.frictions, ia.motor_dof):  # no data: any MjData works
        with friction_callback(mb, pb.frictions, ib.motor_dof, data=db):
            assert active_hook() == "native"
            assert mujoco.get_mjcb_passive() is friction._NATIVE_HOOK
            assert friction._native.registered() == 2
            fa, fb = _passive(ma, da) - base_a, _passive(mb, db) - base_b
        fa_after, fb_after = _passive(ma, da) - base_a, _passive(mb, db) - base_b
        assert installed_models() == 1 and friction._native.registered() == 1
    assert installed_models() == 0 and friction._native.registered() == 0
    assert active_hook() is None
    exp_a = np.zeros(ma.nv)
    exp_a[ia.motor_dof] = -0.1 * np.tanh(50.0 * da.qvel[ia.motor_dof])
    exp_b = np.zeros(mb.nv)
    exp_b[ib.motor_dof] = -friction.feeny_moon(
        db.qvel[ib.motor_dof], coulomb=0.7, mu_k=0.6, alpha=5.0, beta=10.0
    )
    np.testing.assert_allclose(fa, exp_a, rtol=0, atol=1e-15)
    np.testing.assert_allclose(fb, exp_b, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(fa_after, fa)
    np.testing.assert_array_equal(fb_after, 0.0)


@needs_native
def test_native_reentrant_innermost_wins_and_outer_comes_back(native: None) -> None:
    p1 = preset("paper_table").with_values({"friction.coulomb": 0.1})
    p2 = preset("paper_table").with_values({"friction.coulomb": 0.5})
    model = build_model(p1)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    data.qvel[:] = 0.7
    base = _passive(model, data)
    with friction_callback(model, p1.frictions, idx.motor_dof):
        f1 = _passive(model, data) - base
        with friction_callback(model, p2.frictions, idx.motor_dof):
            f2 = _passive(model, data) - base
        f1_again = _passive(model, data) - base
    np.testing.assert_allclose(f2[idx.motor_dof], 5.0 * f1[idx.motor_dof], rtol=1e-14)
    np.testing.assert_array_equal(f1_again, f1)
    assert mujoco.get_mjcb_passive() is None


@needs_native
def test_native_hook_suspended_while_compiling_and_restored(native: None) -> None:
    p = preset("paper_table")
    model = build_model(p)
    idx = ModelIndex.from_model(model)
    with friction_callback(model, p.frictions, idx.motor_dof):
        with hook_suspended():
            assert mujoco.get_mjcb_passive() is None
        assert mujoco.get_mjcb_passive() is friction._NATIVE_HOOK
        build_model(preset("paper_table", 2))  # compiles inside hook_suspended
    assert mujoco.get_mjcb_passive() is None


def test_env_var_or_a_foreign_hook_selects_the_python_hook(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    p = preset("paper_table")
    model = build_model(p)
    idx = ModelIndex.from_model(model)
    monkeypatch.setenv("FJR_MJ_PYTHON_FRICTION", "1")
    assert not friction.native_available()
    with friction_callback(model, p.frictions, idx.motor_dof):
        assert active_hook() == "python"
    monkeypatch.delenv("FJR_MJ_PYTHON_FRICTION")

    def foreign(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        pass

    mujoco.set_mjcb_passive(foreign)
    try:
        with friction_callback(model, p.frictions, idx.motor_dof):
            assert active_hook() == "python"  # the dispatcher must serve the foreign hook too
        assert mujoco.get_mjcb_passive() is foreign
    finally:
        mujoco.set_mjcb_passive(None)


@needs_native
def test_a_full_native_table_falls_back_to_the_python_hook(
    native: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    p = preset("paper_table").with_values({"friction.coulomb": 0.3})
    model = build_model(p)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    data.qvel[:] = 0.4
    base = _passive(model, data)
    with friction_callback(model, p.frictions, idx.motor_dof):
        assert active_hook() == "native"
        f_native = _passive(model, data) - base
    monkeypatch.setattr(friction._native, "register", lambda address, rows: False)  # "full"
    with friction_callback(model, p.frictions, idx.motor_dof):
        assert active_hook() == "python"
        assert mujoco.get_mjcb_passive() is not friction._NATIVE_HOOK
        f_python = _passive(model, data) - base
    assert mujoco.get_mjcb_passive() is None and friction._native.registered() == 0
    np.testing.assert_array_equal(f_python, f_native)
    assert np.any(f_native != 0.0)


@needs_native
def test_a_build_against_other_headers_selects_the_python_hook(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The C hook reads mjData fields at the offsets of the headers it was compiled against; a
    # different running MuJoCo must not get it.
    monkeypatch.delenv("FJR_MJ_PYTHON_FRICTION", raising=False)
    assert friction.native_available()
    monkeypatch.setattr(friction._native, "HEADER_VERSION", mujoco.mj_version() + 1)
    assert not friction.native_available()
    plant = preset("paper_sec6", 1)
    m = build_model(plant)
    d = mujoco.MjData(m)
    with friction_callback(m, plant.frictions, ModelIndex.from_model(m).motor_dof, data=d):
        assert active_hook() == "python"
    assert mujoco.get_mjcb_passive() is None

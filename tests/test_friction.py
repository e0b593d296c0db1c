"""Feeny–Moon friction (paper eq. 9): the formula, and the ``fjr.feeny_moon`` engine plugin that
puts it into every model, checked against the formula as an independent oracle."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import mujoco
import mujoco.batch
import numpy as np
import pytest

import fjr_mj
from fjr_mj import plugin
from fjr_mj.friction import feeny_moon, feeny_moon_derivative, plugin_config
from fjr_mj.model import ModelIndex, build_model, single_link_xml_path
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


def _f2(v: np.ndarray, frictions: tuple[FrictionParams, ...]) -> np.ndarray:
    return np.array(
        [
            feeny_moon(x, coulomb=f.coulomb, mu_k=f.mu_k, alpha=f.alpha, beta=f.beta)
            for x, f in zip(v, frictions, strict=True)
        ]
    )


@pytest.mark.parametrize("n_links", [1, 3])
def test_plugin_adds_exactly_minus_f2_on_every_motor_dof(n_links: int) -> None:
    # Each joint its own friction (the instances are per joint), compared with the same model
    # with friction off: the difference is -f2(θ') on the motor dofs and nothing elsewhere.
    values = {"friction[1].coulomb": 0.25}
    if n_links == 3:
        values |= {"friction[2].mu_k": 0.2, "friction[3].alpha": 20.0, "friction[3].beta": 3.0}
    params = preset("paper_table", n_links).with_values(values)
    off = params.with_values({"friction.coulomb": 0.0})
    model, model_off = build_model(params), build_model(off)
    assert model.nplugin == n_links
    data, data_off = mujoco.MjData(model), mujoco.MjData(model_off)
    idx = ModelIndex.from_model(model)
    for seed in range(5):
        _random_state(model, data, seed)
        data_off.qpos[:], data_off.qvel[:] = data.qpos, data.qvel
        diff = _passive(model, data) - _passive(model_off, data_off)
        expected = np.zeros(model.nv)
        expected[idx.motor_dof] = -_f2(data.qvel[idx.motor_dof], params.frictions)
        # The plugin evaluates the formula in numpy's order of operations, but with libm's
        # exp/tanh (numpy's may differ by an ulp) and after the tendon and damper forces were
        # summed (the difference of two sums loses ~eps of their size, ≲ 1e-15 N m here).
        np.testing.assert_allclose(diff, expected, rtol=1e-13, atol=1e-15)
        assert np.all(diff[idx.link_dof] == 0.0)


def test_plugin_config_reads_back_the_same_doubles() -> None:
    f = FrictionParams(coulomb=0.1 / 3, mu_k=1 / 7, alpha=50.0 + 1e-12, beta=np.pi)
    cfg = plugin_config(f, "motor2")
    assert cfg["joint"] == "motor2"
    assert [float(cfg[k]) for k in ("coulomb", "mu_k", "alpha", "beta")] == [
        f.coulomb,
        f.mu_k,
        f.alpha,
        f.beta,
    ]


def test_packaged_xml_opened_by_plain_mujoco_has_the_same_physics() -> None:
    # What a user gets from mujoco.MjModel.from_xml_path after `import fjr_mj`: the same
    # trajectory, bit for bit, as fjr_mj's own model of the paper_table single link.
    assert plugin.loaded() is not None
    plain = mujoco.MjModel.from_xml_path(str(single_link_xml_path()))
    ours = build_model(preset("paper_table"))
    assert plain.nplugin == 1
    trajectories = []
    for m in (plain, ours):
        d = mujoco.MjData(m)
        d.qpos[:] = [0.4, 0.9]
        out = []
        for k in range(2000):
            d.ctrl[0] = 10.0 * np.sin(0.01 * k)
            mujoco.mj_step(m, d)
            out.append(np.concatenate([d.qpos, d.qvel]))
        trajectories.append(np.array(out))
    np.testing.assert_array_equal(trajectories[0], trajectories[1])
    # and friction is really on in it: without the plugin the motor would move otherwise
    off = build_model(preset("paper_table").with_values({"friction.coulomb": 0.0}))
    d = mujoco.MjData(off)
    d.qpos[:] = [0.4, 0.9]
    for k in range(2000):
        d.ctrl[0] = 10.0 * np.sin(0.01 * k)
        mujoco.mj_step(off, d)
    assert abs(d.qpos[0] - trajectories[0][-1, 0]) > 1e-6


@pytest.mark.parametrize("persistent", [False, True])
def test_batch_simulations_each_get_their_own_models_friction(persistent: bool) -> None:
    # Batch.set_models: one model per simulation with different friction. However the batch
    # shares MjData among simulations, each must feel its own model's friction: bit-identical to
    # stepping each model in its own MjData.
    coulombs = [0.0, 0.1, 0.5, 0.1]
    models = [
        build_model(preset("paper_sec6").with_values({"friction.coulomb": c})) for c in coulombs
    ]
    b = mujoco.batch.Batch(models[0], len(models), nthread=2, persistent=persistent)
    b.set_models(models)
    b.bind("qvel")[:] = [0.3, -0.2]
    b.step(nstep=50)
    for i, m in enumerate(models):
        d = mujoco.MjData(m)
        d.qvel[:] = [0.3, -0.2]
        mujoco.mj_step(m, d, 50)
        np.testing.assert_array_equal(b.bind("qvel")[i], d.qvel)
    assert not np.array_equal(b.bind("qvel")[1], b.bind("qvel")[2])


_EXT = """
  <extension>
    <plugin plugin="fjr.feeny_moon">
      <instance name="f1">{configs}</instance>
    </plugin>
  </extension>"""


def _with_config(**cfg: str) -> str:
    xml = single_link_xml_path().read_text()
    start, end = xml.index("  <extension>"), xml.index("</extension>") + len("</extension>")
    configs = "".join(f'<config key="{k}" value="{v}"/>' for k, v in cfg.items())
    return xml[:start] + _EXT.format(configs=configs).lstrip("\n") + xml[end:]


GOOD = {"joint": "motor1", "coulomb": "0.1", "mu_k": "0.6", "alpha": "50", "beta": "10"}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"joint": "nope"}, "config 'joint' = 'nope': no joint of that name"),
        ({"mu_k": "2"}, "config 'mu_k' = '2': expected a finite number in [0, 1]"),
        ({"coulomb": "-1"}, "config 'coulomb' = '-1'"),
        ({"alpha": "fast"}, "config 'alpha' = 'fast'"),
        ({"beta": "nan"}, "config 'beta' = 'nan'"),
    ],
)
def test_bad_plugin_config_in_a_hand_written_mjcf_names_the_key(
    change: dict[str, str], message: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo may write MUJOCO_LOG.TXT for the warning
    # MuJoCo makes an mjData while compiling, so the plugin's check fires at load already
    with pytest.raises(ValueError, match="plugin") as err:
        mujoco.MjData(mujoco.MjModel.from_xml_string(_with_config(**(GOOD | change))))
    assert message in str(err.value)


def test_missing_config_key_is_refused(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = dict(GOOD)
    del cfg["beta"]
    with pytest.raises(ValueError, match="config 'beta' is missing"):
        mujoco.MjData(mujoco.MjModel.from_xml_string(_with_config(**cfg)))


def test_load_is_idempotent_and_no_global_passive_callback_is_used() -> None:
    first = plugin.load()
    assert plugin.load() == first == plugin.loaded()
    assert mujoco.get_mjcb_passive() is None
    src = Path(fjr_mj.__file__).parent
    needle = "mjcb" + "_passive"
    files = [*src.rglob("*.py"), *src.rglob("*.c"), *(src.parent / "controllers").rglob("*.py")]
    for path in files:
        assert needle not in path.read_text(), path


def _import_fjr_mj(env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", "import fjr_mj"],
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_a_missing_plugin_is_a_clear_error_at_import(tmp_path: Path) -> None:
    res = _import_fjr_mj({"FJR_MJ_PLUGIN": str(tmp_path / "none.so")})
    assert res.returncode != 0
    assert "PluginError" in res.stderr and "FJR_MJ_PLUGIN" in res.stderr


@pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler to build a fake plugin")
def test_a_plugin_built_against_other_headers_is_refused(tmp_path: Path) -> None:
    # A library that answers another header version: must be refused, never used.
    src = tmp_path / "fake.c"
    src.write_text("int fjr_feeny_moon_header_version(void) { return 1; }\n")
    lib = tmp_path / "libfake.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-o", str(lib), str(src)], check=True)
    res = _import_fjr_mj({"FJR_MJ_PLUGIN": str(lib)})
    assert res.returncode != 0
    assert "built against MuJoCo headers 1" in res.stderr
    assert "pip install" in res.stderr  # names the fix


def test_a_library_that_does_not_load_names_the_fix(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.so"
    bogus.write_text("not a shared library")
    res = _import_fjr_mj({"FJR_MJ_PLUGIN": str(bogus)})
    assert res.returncode != 0
    assert "does not load" in res.stderr and "pip install" in res.stderr


def test_importing_the_control_maths_loads_the_plugin_without_the_mujoco_package() -> None:
    code = textwrap.dedent(
        """
        import sys
        import fjr_mj.controllers.hji
        import fjr_mj.plugin as p
        assert p.loaded() is not None
        print("mujoco" in sys.modules)
        """
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "False"


@pytest.mark.parametrize("damping", [1.2, 0.0])
def test_the_n_link_linearization_cancels_each_joints_own_friction(damping: float) -> None:
    # The controllers' n-link jets (ChainJet) subtract f2 per motor from θ'' at V = 0: the
    # friction's share of q^(r) = α + β V is M⁻¹ c (-f2_i(θ'_i) / J_i) per joint, with c = D
    # (relative degree 3) or K (degree 4). Three joints, each its own friction.
    from fjr_mj.controllers.feedback_linearization import ChainJet

    values = {"joint.damping": damping, "friction[1].coulomb": 0.3, "friction[2].mu_k": 0.2,
              "friction[3].alpha": 20.0, "friction[3].beta": 3.0}  # fmt: skip
    on = preset("paper_sec6", 3).with_values(values)
    off = on.with_values({"friction.coulomb": 0.0})
    q = np.array([0.4, -0.3, 0.2])
    dq = np.array([0.1, 0.2, -0.1])
    theta = q + np.array([0.05, -0.02, 0.01])
    dtheta = np.array([0.03, -0.2, 0.5])
    ev_on = ChainJet(on).evaluate(q, dq, theta, dtheta)
    ev_off = ChainJet(off).evaluate(q, dq, theta, dtheta)
    c = np.array([j.damping if damping > 0 else j.stiffness for j in on.joints])
    j_m = np.array([m.inertia for m in on.motors])
    f2 = _f2(dtheta, on.frictions)
    assert len(set(np.round(f2, 12))) == 3
    expected = np.linalg.solve(ev_on.mass_matrix, c * (-f2 / j_m))
    # the jets' finite differences are identical for both models (friction is not in T), so
    # the difference is round-off of the solve: ~1e-15 of |α| ≲ 1e2
    np.testing.assert_allclose(ev_on.alpha - ev_off.alpha, expected, rtol=1e-9, atol=1e-12)

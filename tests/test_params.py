"""Parameters: presets match the paper's tables, validation errors are clear, overrides address
every joint or one (1-based), tolerance sampling stays within the tables and is reproducible."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_mj.errors import FjrError, ParameterError
from fjr_mj.params import (
    TOLERANCES,
    FrictionParams,
    JointParams,
    LinkParams,
    MotorParams,
    RobotParams,
    WorldParams,
    canonical_names,
    parse_name,
    preset,
)


def test_paper_table_values() -> None:
    # Paper Tables I-II, typed from the paper.
    p = preset("paper_table")
    link, joint, motor = p.links[0], p.joints[0], p.motors[0]
    assert (link.mass, link.com, link.inertia, link.viscous) == (0.12, 0.53, 0.083, 1.53)
    assert (joint.stiffness, joint.damping) == (3.33, 1.2)
    assert (motor.inertia, motor.resistance) == (2.15, 9.0)
    assert (motor.torque_constant, motor.backemf_constant, motor.viscous) == (3.3, 5.62, 0.0)
    assert p.world.gravity == 9.8


def test_paper_sec6_is_consistent() -> None:
    # Sec. 6: m = 0.7 kg, L = 0.55 m; lc = L/2 so that I = 0.083 >= m lc² = 0.0529.
    link = preset("paper_sec6").links[0]
    assert (link.mass, link.length, link.com) == (0.7, 0.55, 0.275)
    assert link.inertia >= link.mass * link.com**2


def test_derived_motor_quantities() -> None:
    m = preset("paper_table").motors[0]
    np.testing.assert_allclose(m.gain, 3.3 / 9.0, rtol=1e-15)
    np.testing.assert_allclose(m.damping_total, 3.3 * 5.62 / 9.0, rtol=1e-15)
    # Bm = B + Km Kb / R (docs/design.md, section 'Physics'): the viscous part counts once B is
    # nonzero.
    mb = preset("paper_table").with_values({"motor.viscous": 0.4}).motors[0]
    np.testing.assert_allclose(mb.damping_total, 0.4 + 3.3 * 5.62 / 9.0, rtol=1e-15)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (
            lambda: LinkParams(mass=-1, com=0.1, length=0.2, inertia=0.1),
            "link.mass: expected a positive",
        ),
        (
            lambda: LinkParams(mass=1, com=0.5, length=0.5, inertia=0.1),
            "link.inertia: I = 0.1 kg m² is below m·lc² = 0.25",
        ),
        (
            lambda: LinkParams(mass=1, com=0.1, length=0.2, inertia=float("nan")),
            "link.inertia: expected a finite number",
        ),
        (lambda: JointParams(stiffness=0), "joint.stiffness: expected a positive"),
        (lambda: JointParams(stiffness=1, damping=-0.1), "joint.damping: expected a number >= 0"),
        (
            lambda: MotorParams(inertia=1, resistance=0, torque_constant=1, backemf_constant=1),
            "motor.resistance: expected a positive",
        ),
        (
            lambda: MotorParams(
                inertia=1, resistance=1, torque_constant=1, backemf_constant=1, voltage_limit=-5
            ),
            "motor.voltage_limit: expected a positive number of volts or null",
        ),
        (
            lambda: FrictionParams(coulomb=0.1, mu_k=1.5),
            "friction.mu_k: expected a number in [0, 1]",
        ),
        (lambda: WorldParams(gravity="9.8"), "world.gravity: expected a finite number, got '9.8'"),
        (lambda: preset("paper_table", 8), "model.links: expected an integer from 1 to 7, got 8"),
        (
            lambda: preset("nope"),
            "model.preset: unknown preset 'nope'; valid presets: paper_table, paper_sec6",
        ),
    ],
)
def test_validation_messages(make, message: str) -> None:
    with pytest.raises(ParameterError) as err:
        make()
    assert message in str(err.value)
    assert isinstance(err.value, FjrError) and isinstance(err.value, ValueError)


def test_parse_name() -> None:
    assert parse_name("link.mass") == ("link", None, "mass")
    assert parse_name("link[2].mass", 3) == ("link", 1, "mass")
    assert parse_name("world.gravity") == ("world", None, "gravity")
    with pytest.raises(
        ParameterError, match="unknown group 'lnk'; did you mean link; valid groups: link, joint"
    ):
        parse_name("lnk.mass")
    with pytest.raises(
        ParameterError, match="unknown field 'weight' of 'link'; valid fields: mass"
    ):
        parse_name("link.weight")
    with pytest.raises(ParameterError, match=r"index 3 out of range; links are numbered 1..2"):
        parse_name("link[3].mass", 2)
    with pytest.raises(ParameterError, match="'world' takes no index"):
        parse_name("world[1].gravity")
    with pytest.raises(ParameterError, match="expected 'group.field'"):
        parse_name("mass")


def test_every_canonical_name_parses() -> None:
    p = preset("paper_table", 2)
    for name in canonical_names():
        values = p.get(name)
        assert len(values) == (1 if name.startswith("world.") else 2)


def test_overrides_all_and_one() -> None:
    p = preset("paper_sec6", 3)
    q = p.with_values({"link.viscous": 0.5, "link[2].mass": 0.6, "motor.voltage_limit": 24})
    assert q.get("link.viscous") == [0.5, 0.5, 0.5]
    assert q.get("link.mass") == [0.7, 0.6, 0.7]
    assert q.get("motor.voltage_limit") == [24, 24, 24]
    s = p.scaled({"joint[3].stiffness": 1.2})
    np.testing.assert_allclose(s.get("joint.stiffness"), [3.33, 3.33, 3.33 * 1.2], rtol=1e-15)
    # the original is frozen and unchanged
    assert p.get("link.mass") == [0.7, 0.7, 0.7]


def test_override_that_breaks_consistency_names_the_joint() -> None:
    with pytest.raises(ParameterError, match=r"link\[2\]\.inertia: I = 0.083 kg m² is below"):
        preset("paper_sec6", 2).scaled({"link[2].mass": 2.0})


def test_meta_round_trip() -> None:
    p = preset("paper_table", 2).with_values({"joint[1].stiffness_cubic": 0.4})
    meta = p.to_meta()
    assert set(meta) == {"link", "joint", "motor", "friction", "gravity"}
    assert len(meta["link"]) == 2 and meta["joint"][0]["stiffness_cubic"] == 0.4
    assert RobotParams.from_meta(meta) == p


def test_tolerance_sampling_is_bounded_and_reproducible() -> None:
    p = preset("paper_table", 2)
    a = p.sample_tolerances(np.random.default_rng(7))
    b = p.sample_tolerances(np.random.default_rng(7))
    assert a == b
    # one factor per joint for per-joint groups, one for world
    assert len(a) == (len(TOLERANCES) - 1) * 2 + 1
    for key, factor in a.items():
        base = key.split("[")[0].split(".")[0] + "." + key.split(".")[-1]
        assert abs(factor - 1) <= TOLERANCES[base]
    p.scaled(a)  # all samples stay physically consistent for the presets


def test_tolerance_sampling_fills_the_whole_band() -> None:
    # Uniform on [1 - tol, 1 + tol]: over 400 draws per factor the extremes come within 5 % of
    # tol of both edges (a true uniform misses an edge by more with probability 0.975^400 ≈
    # 4e-5; the seed is fixed, so the test is deterministic) and the standard deviation is
    # tol/√3 (its sampling error over 400 draws: ~4 %, 10 % allowed). A band half as wide fails
    # both.
    p = preset("paper_table")
    rng = np.random.default_rng(11)
    draws = [p.sample_tolerances(rng) for _ in range(400)]
    for key in draws[0]:
        base = key.split("[")[0].split(".")[0] + "." + key.split(".")[-1]
        tol = TOLERANCES[base]
        x = np.array([d[key] for d in draws]) - 1.0
        assert x.max() > 0.95 * tol and x.min() < -0.95 * tol, key
        np.testing.assert_allclose(x.std(), tol / np.sqrt(3), rtol=0.1, err_msg=key)

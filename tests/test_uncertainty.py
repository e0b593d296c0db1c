"""Uncertain models and disturbance fields (paper eq. 28–31, Tables III–IV)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_mj.controllers.feedback_linearization import SingleLinkFJR
from fjr_mj.controllers.uncertainty import (
    PAPER_UNCERTAIN,
    TABLE_III,
    chain_fields,
    parse_uncertain,
    perturb_params,
    plant_fields,
)
from fjr_mj.errors import ParameterError
from fjr_mj.params import TOLERANCES, preset


@pytest.fixture
def sec6():
    return preset("paper_sec6")


def _table_iv(params, x):
    """Table IV written out by hand from the physical parameters (independent of the code).

    b1N = K mgl/(JI), b3N = mgl/I, c1 = D/I, and (general fv form, docs/design.md, section
    'Feedback linearization')
    a1N = Bm/J + (fv + D)/I, a2N = (K(J + I) + Bm(fv + D))/(JI), a3N = K(Bm + fv)/(JI),
    b2N = mgl Bm/(JI), c2 = D Bm/(JI).
    """
    lk, jt, mo = params.links[0], params.joints[0], params.motors[0]
    i, j, k, d, fv = lk.inertia, mo.inertia, jt.stiffness, jt.damping, lk.viscous
    mgl = lk.mass * params.world.gravity * lk.com
    bm = mo.viscous + mo.torque_constant * mo.backemf_constant / mo.resistance
    a1 = bm / j + (fv + d) / i
    a2 = (k * (j + i) + bm * (fv + d)) / (j * i)
    a3 = k * (bm + fv) / (j * i)
    b1, b2, b3 = k * mgl / (j * i), mgl * bm / (j * i), mgl / i
    c1, c2 = d / i, d * bm / (j * i)
    x1, x2, x3, x4 = x.T
    return {
        "a1N": -a1 * 0.12 * x4,
        "a2N": -a2 * 0.1 * x3,
        "a3N": -a3 * 0.2 * x2,
        "b1N": -b1 * 0.12 * np.sin(x1),
        "b2N": -b2 * 0.1 * x2 * np.cos(x1),
        "b3N": -b3 * 0.2 * (-(x2**2) * np.sin(x1) + x3 * np.cos(x1)),
        "w7": c1 * 0.23 + 0 * x1,
        "w8": c2 * 0.43 + 0 * x1,
    }


@pytest.mark.parametrize("q_d", [0.0, np.pi / 2, 2 * np.pi / 3, np.pi])
def test_default_fields_are_table_iv(sec6, q_d):
    model = SingleLinkFJR.from_params(sec6)
    fields = chain_fields(model, parse_uncertain(None, allowed="chain"), q_d=q_d, degree=9)
    assert [f.param.name for f in fields] == list(PAPER_UNCERTAIN)
    rng = np.random.default_rng(3)
    e = rng.uniform(-0.1, 0.1, size=(20, 4))
    x = e + np.array([q_d, 0, 0, 0])
    want = _table_iv(sec6, x)
    for f in fields:
        got = f.column(e)
        # Only the last row carries the field (eq. 31).
        np.testing.assert_array_equal(got[:, :3], 0.0)
        # Degree 9 at |e1| <= 0.1: the sin/cos truncation error is below 0.1^10/10! ~ 3e-17;
        # coefficients are O(40): 1e-12 absolute leaves room for round-off only.
        np.testing.assert_allclose(got[:, 3], want[f.param.name], rtol=0, atol=1e-12)


def test_alpha_defaults_and_overrides():
    us = parse_uncertain(
        ["a1N", {"name": "b1N", "alpha": 0.3}, "link.mass", "link.inertia", "w8"], allowed="chain"
    )
    assert [u.alpha for u in us] == [TABLE_III["a1N"], 0.3, TOLERANCES["link.mass"], 0.04, 0.43]
    assert [u.form for u in us] == ["multiply", "multiply", "multiply", "divide", "bound"]


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        (["joint.stiffness"], r"uncertain\[0\]: 'joint.stiffness' has no tolerance.*alpha"),
        (["a9N"], r"uncertain\[0\]: parameter name 'a9N'"),
        (["a1N", "a1N"], r"uncertain\[1\]: 'a1N' is listed twice"),
        (
            [{"name": "a1N", "alpha": 1.5}],
            r"uncertain\[0\].alpha: expected a relative deviation in \(0, 1\), got 1.5",
        ),
        (
            [{"name": "link.mass", "form": "add"}],
            r"uncertain\[0\].form: expected one of multiply, divide",
        ),
        ("a1N", r"uncertain: expected a list"),
        (["friction.coulomb"], r"Feeny–Moon friction is not part of the polynomial model"),
    ],
)
def test_bad_uncertain_settings(spec, match):
    with pytest.raises(ParameterError, match=match):
        parse_uncertain(spec, allowed="chain")


@pytest.mark.parametrize("bad", [True, "0.1", math.nan, math.inf, 0, 1, -0.2])
def test_bad_alpha_names_the_entry_and_the_range(bad):
    with pytest.raises(
        ParameterError, match=r"^uncertain\[1\].alpha: expected a (finite )?relative deviation in"
    ):
        parse_uncertain(["a1N", {"name": "link.mass", "alpha": bad}], allowed="chain")


@pytest.mark.parametrize("bad", [True, "0.1", math.nan, math.inf, 0, -0.2])
def test_bad_signal_bound_names_the_entry(bad):
    with pytest.raises(ParameterError, match=r"^uncertain\[0\].alpha: expected a (finite )?"):
        parse_uncertain([{"name": "w7", "alpha": bad}], allowed="chain")


def test_plant_rejects_chain_coefficients():
    with pytest.raises(ParameterError, match="coefficient of the paper's linearized chain"):
        parse_uncertain(["a1N"], allowed="plant")


def test_eq28_forms(sec6):
    (m,) = parse_uncertain(["link.mass"], allowed="plant")
    (i,) = parse_uncertain(["link.inertia"], allowed="plant")
    assert perturb_params(sec6, m, 1.0).links[0].mass == pytest.approx(0.7 * 1.09, rel=1e-15)
    # divide form: 1/I = (1/I0)(1 + α w).
    assert 1 / perturb_params(sec6, i, -1.0).links[0].inertia == pytest.approx(
        (1 / 0.083) * 0.96, rel=1e-14
    )


def test_physical_field_is_the_chain_difference(sec6):
    """A physical field equals F(x; P0(1+α)) − F(x; P0) of the chain, with Δg V0 (eq. 31)."""
    (u,) = parse_uncertain(["link.mass"], allowed="chain")
    model = SingleLinkFJR.from_params(sec6)
    q_d = 2.0
    (fld,) = chain_fields(model, [u], q_d=q_d, degree=9, params=sec6)
    pert = SingleLinkFJR.from_params(sec6.scaled({"link.mass": 1.09}))
    e = np.random.default_rng(0).uniform(-0.1, 0.1, (10, 4))
    x = e + np.array([q_d, 0, 0, 0])
    c0, c1 = model.paper_coefficients(), pert.paper_coefficients()

    def rhs(c):
        x1, x2, x3, x4 = x.T
        return (
            -c.a1N * x4
            - c.a2N * x3
            - c.a3N * x2
            - c.b1N * np.sin(x1)
            - c.b2N * x2 * np.cos(x1)
            - c.b3N * (x3 * np.cos(x1) - x2**2 * np.sin(x1))
        )

    v0 = -rhs(c0) / c0.g  # the default voltage at u = 0
    want = rhs(c1) - rhs(c0) + (c1.g - c0.g) * v0
    # Mass enters b1N, b2N, b3N only: the a-terms cancel in the difference.
    np.testing.assert_allclose(fld.column(e)[:, 3], want, rtol=0, atol=1e-12)


def test_plant_fields_difference(sec6):
    """nl_hinf fields: f(s; P_j) − f(s; P0) at V_hold, rows q'' and θ''."""
    us = parse_uncertain(["link.mass", "motor.inertia"], allowed="plant")
    q_d = np.pi / 2
    fm, fj = plant_fields(sec6, us, q_d=q_d, degree=9)
    model = SingleLinkFJR.from_params(sec6)
    e = np.array([0.05, -0.02, 0.03, 0.04])
    q = q_d + e[0]
    # Δ(mgl sin q)/I with m -> 1.09 m:
    np.testing.assert_allclose(
        fm.column(e), [0, -0.09 * model.mgl * np.sin(q) / model.inertia, 0, 0], atol=1e-13
    )
    th = model.static_theta(q_d) + e[2]
    uc = model.stiffness * (th - q) + model.damping * (e[3] - e[1])
    ddth = model.gain * model.holding_voltage(q_d) - model.bm * e[3] - uc
    # J -> J/(1+0.03): θ'' scales by 1.03.
    np.testing.assert_allclose(
        fj.column(e), [0, 0, 0, 0.03 * ddth / model.motor_inertia], atol=1e-13
    )


def test_field_meta_is_compact_json(sec6):
    import json

    model = SingleLinkFJR.from_params(sec6)
    fields = chain_fields(model, parse_uncertain(None, allowed="chain"), q_d=np.pi, degree=4)
    meta = [f.to_meta() for f in fields]
    text = json.dumps(meta)
    assert len(text) < 2000
    # d4 = -b1N β1 sin(e1 + π) = +b1N β1 e1 + ...: linear coefficient on e1.
    b1 = model.paper_coefficients().b1N
    assert meta[3]["monomials"]["3"]["1000"] == pytest.approx(b1 * 0.12, rel=1e-12)


# ----------------------------------------------------------------------------------------------
# The exact (flat-output) chain of one link


def test_flat_output_jet_is_the_closed_form(sec6):
    """The float/TaylorPoly closed forms equal SingleLinkFJR's (friction off: it is left out)."""
    from fjr_mj.controllers.uncertainty import flat_output_jet

    p = sec6.with_values({"friction.coulomb": 0.0})
    model = SingleLinkFJR.from_params(p)
    for s in [(1.1, 0.3, 1.3, -0.2), (2.9, -1.0, 3.2, 0.5)]:
        jet, alpha, beta = flat_output_jet(model, *s)
        want_a, want_b = model.flat_alpha_beta(*s)
        # Same formulas in another order: round-off only.
        np.testing.assert_allclose(jet, model.flat_jet(*s), rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose([alpha, beta], [want_a, want_b], rtol=1e-12, atol=1e-10)


def test_invert_series_of_a_known_map():
    """Φ(x) = (sin x0, x1 + x0²): Φ⁻¹(z) = (asin z0, z1 − asin(z0)²), to the truncation order."""
    from fjr_mj.controllers.polynomial import stack
    from fjr_mj.controllers.uncertainty import invert_series

    def phi(a, b):
        return stack([a.sin(), b + a * a])

    sig = invert_series(phi, 2, n_vars=2, degree=7)
    for r in (0.1, 0.05):
        z = np.array([r, -0.7 * r])
        want = [np.arcsin(z[0]), z[1] - np.arcsin(z[0]) ** 2]
        # Degree 7: the error is the degree-8 term of asin(z0)², about 0.16 |z0|^8.
        np.testing.assert_allclose(sig(z), want, rtol=0, atol=0.2 * r**8 + 1e-15)


def _flat_reference(p, u, q_d, z, c):
    """Eq. 31 on the flat chain by direct numerics: s_P solves Φ_P(s) = z_dP + z (fsolve on
    SingleLinkFJR.flat_jet), then α_P + β_P V0 − α0 − β0 V0 with V0 = (f_L(z) − α0)/β0."""
    from scipy.optimize import fsolve

    out = []
    for m in (SingleLinkFJR.from_params(p), SingleLinkFJR.from_params(perturb_params(p, u, 1.0))):
        sd = np.array([q_d, 0.0, m.static_theta(q_d), 0.0])
        zd = m.flat_jet(*sd)
        s = fsolve(lambda x, m=m, zd=zd: m.flat_jet(*x) - zd - z, sd, xtol=1e-13)
        out.append(m.flat_alpha_beta(*s))
    (a0, b0), (a1, b1) = out
    v = -c.a1N * z[3] - c.a2N * z[2] - c.a3N * z[1]
    v0 = (v - a0) / b0
    return a1 + b1 * v0 - a0 - b0 * v0


@pytest.mark.parametrize("degree", [3, 4])
def test_flat_fields_match_direct_numerics_at_the_truncation_order(sec6, degree):
    """Exact flat-chain fields (D = 1.2 > 0) against fsolve + closed forms along a ray.

    The error must fall like |z|^(degree + 1): the slope of log error against log radius.
    """
    from fjr_mj.controllers.polynomial import variables
    from fjr_mj.controllers.uncertainty import flat_chain_fields

    p = sec6.with_values({"friction.coulomb": 0.0})
    model = SingleLinkFJR.from_params(p)
    c = model.paper_coefficients()
    q_d = 1.2
    us = parse_uncertain(["link.mass", "link.inertia", "motor.resistance"], allowed="chain")
    e = variables(5, degree)
    f_l = -c.a1N * e[3] - c.a2N * e[2] - c.a3N * e[1]
    fields = flat_chain_fields(
        model, us, q_d=q_d, n_state=5, degree=degree, kept_drift=f_l, params=p
    )
    ray = np.array([1.0, -3.0, 10.0, 15.0])  # rad, rad/s, rad/s², rad/s³ per unit radius
    radii = 0.16 * 2.0 ** -np.arange(4)
    for f in fields:
        np.testing.assert_array_equal(f.column(np.full(5, 0.03))[:3], 0.0)
        errs, size = [], []
        for r in radii:
            z = r * ray
            got = f.column(np.append(z, 0.0))[3]
            want = _flat_reference(p, f.param, q_d, z, c)
            errs.append(abs(got - want))
            size.append(abs(want))
        slope = np.polyfit(np.log(radii), np.log(errs), 1)[0]
        # Measured, degree 3 / 4 (mass, inertia, resistance): slopes 4.01, 3.99, 3.91 /
        # 4.98, 5.05, 5.02; errors at r = 0.16 1.4e-3, 9.7e-5, 9.8e-6 / 1.8e-5, 1.6e-6, 2.2e-6
        # against fields of 2.1, 6.4, 0.28 (fsolve to 1e-13 sets the floor far below).
        assert slope == pytest.approx(degree + 1, abs=0.4), (f.param.name, errs)
        assert errs[0] < 2e-3 * max(size)


def test_flat_fields_reduce_to_the_paper_chain_fields_for_d0(sec6):
    """With D = 0 the flat output is q and the exact fields are :func:`chain_fields`."""
    from fjr_mj.controllers.polynomial import variables
    from fjr_mj.controllers.uncertainty import chain_rhs, flat_chain_fields

    p = sec6.with_values({"joint.damping": 0.0})
    model = SingleLinkFJR.from_params(p)
    c = model.paper_coefficients()
    us = parse_uncertain(["link.mass", "motor.inertia", "link.com", "a1N", "w7"], allowed="chain")
    q_d = 2.0
    e = variables(5, 5)
    f_l = -c.a1N * e[3] - c.a2N * e[2] - c.a3N * e[1]
    x = [e[0] + q_d, e[1], e[2], e[3]]
    v0 = (-1.0 / c.g) * chain_rhs(c, x, linear=False)  # fl_hinf's voltage at u = 0 (drift f_L)
    kw = {"q_d": q_d, "n_state": 5, "degree": 5, "params": p, "voltage": v0}
    got = flat_chain_fields(model, us, kept_drift=f_l, **kw)
    want = chain_fields(model, us, **kw)
    pts = np.random.default_rng(1).uniform(-0.2, 0.2, (10, 5))
    for g, w in zip(got, want, strict=True):
        # Same polynomial built two ways (degree 5, coefficients O(100)): round-off only.
        np.testing.assert_allclose(g.column.coef, w.column.coef, rtol=0, atol=1e-9)
        np.testing.assert_allclose(g.column(pts), w.column(pts), rtol=0, atol=1e-10)

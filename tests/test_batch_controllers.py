"""Batch evaluation of the controllers: row i of ``batch`` is the scalar controller on row i.

Every controller type and form is driven for 50 control steps with 5 simulations whose
states and set-points differ (two rows share a set-point, one shares only its design-grid
cell, one drifts across cells, one switches set-point half-way), once as a batch and once as
5 separate controllers called with the scalar protocol on each row's data. The comparison is
bit for bit: the batch path does the same arithmetic per row as the batch of one (elementwise
operations; matrix products as stacks of one-row products on C-ordered arrays, whose sums
run in the same order for any number of rows; one LAPACK solve per row; MuJoCo per row).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from fjr_mj.controllers.base import (
    BatchMeasurement,
    BatchReference,
    Measurement,
    ReferenceSample,
    RowGroups,
    ScalarControllerAdapter,
    as_batch_controller,
)
from fjr_mj.controllers.pd import PDController, PDSettings
from fjr_mj.controllers.registry import build_controller
from fjr_mj.errors import ParameterError
from fjr_mj.params import preset

DT = 1e-3
NSTEP = 50
NSIM = 5

# (type, links, settings[, nominal overrides]): every type and form.
CASES: dict[str, tuple[Any, ...]] = {
    "pd": ("pd", 1, {}),
    "pd_no_gravity_compensation": ("pd", 1, {"gravity_compensation": False}),
    "pd_2_links": ("pd", 2, {}),
    "lqr": ("lqr", 1, {}),
    "lqr_2_links": ("lqr", 2, {}),
    "fl_paper": ("fl", 1, {"linearization": "paper"}),
    "fl_paper_integral": ("fl", 1, {"linearization": "paper", "outer": {"integral": True}}),
    "fl_paper_held_jerk": ("fl", 1, {"linearization": "paper", "paper_jerk": "held"}),
    "fl_exact_flat": ("fl", 1, {"exact_form": "flat"}),
    "fl_exact_flat_integral": ("fl", 1, {"exact_form": "flat", "outer": {"integral": True}}),
    "fl_exact_jet_1_link": ("fl", 1, {"exact_form": "jet"}),
    "fl_exact_jet_1_link_integral": (
        "fl",
        1,
        {"exact_form": "jet", "outer": {"integral": True}},
    ),
    "fl_exact_jet_2_links": ("fl", 2, {"exact_form": "jet"}),
    "fl_exact_jet_2_links_integral": (
        "fl",
        2,
        {"exact_form": "jet", "outer": {"integral": True}},
    ),
    "fl_hinf": ("fl_hinf", 1, {}),
    "fl_hinf_exact": ("fl_hinf", 1, {"linearization": "exact"}),
    "fl_hinf_2_links": ("fl_hinf", 2, {}),
    "fl_hinf_2_links_coupled": ("fl_hinf", 2, {"coupled": True}),
    "nl_hinf": ("nl_hinf", 1, {}),
    "nl_hinf_no_friction_cancel": ("nl_hinf", 1, {"cancel_friction": False}),
    # The integral modes, and conditional integration under a nominal voltage limit (4th item:
    # overrides of the nominal parameters).
    "fl_hinf_band": ("fl_hinf", 1, {"integral": "band"}),
    "fl_hinf_2_links_error": ("fl_hinf", 2, {"integral": "error"}),
    "fl_hinf_voltage_limit": ("fl_hinf", 1, {}, {"motor.voltage_limit": 20.0}),
    "fl_hinf_error_voltage_limit": (
        "fl_hinf",
        1,
        {"integral": "error"},
        {"motor.voltage_limit": 20.0},
    ),
    "nl_hinf_voltage_limit": ("nl_hinf", 1, {}, {"motor.voltage_limit": 20.0}),
}

# Set-points (deg) of the rows at link 1 (link 2: half of it): rows 0 and 1 share one; row 2
# is 0.1 deg off row 0 (the same 0.5 deg design cell of fl_hinf / nl_hinf); rows 3, 4 differ.
SETPOINTS_DEG = np.array([60.0, 60.0, 60.1, 90.0, -30.0])


def _steps(n: int, k_derivs: int, seed: int = 0) -> list[tuple[Any, ...]]:
    """Per step (t, q, dq, θ, θ', q_d, q_d derivatives (nsim, k, n)), seeded.

    States near the set-points (a few degrees to ~10 deg off, so that the 10 deg band of
    ``integral: band`` is entered and left), motor angles a spring deflection of order g/K
    ahead, rates of order 1 rad/s, each a random walk; from step 25 row 4 switches to 120 deg
    and row 3 drifts by 0.1 deg per step (across design cells). Step 10 comes twice.
    """
    rng = np.random.default_rng(seed)
    scale = np.linspace(1.0, 0.5, n)
    base = np.radians(SETPOINTS_DEG)[:, None] * scale[None, :]
    q = base + rng.normal(0.0, 0.08, (NSIM, n))
    dq = rng.normal(0.0, 0.5, (NSIM, n))
    th = q + 0.1 * np.sin(q) + rng.normal(0.0, 0.02, (NSIM, n))
    dth = dq + rng.normal(0.0, 0.2, (NSIM, n))
    out = []
    for k in range(NSTEP):
        q_d = base.copy()
        if k >= 25:
            q_d[4] = math.radians(120.0) * scale
            q_d[3] += math.radians(0.1) * (k - 25)
        derivs = rng.normal(0.0, 0.05, (NSIM, k_derivs, n))
        q = q + DT * dq + rng.normal(0.0, 0.003, (NSIM, n))
        dq = dq + rng.normal(0.0, 0.02, (NSIM, n))
        th = th + DT * dth + rng.normal(0.0, 0.003, (NSIM, n))
        dth = dth + rng.normal(0.0, 0.02, (NSIM, n))
        out.append((k * DT, q.copy(), dq.copy(), th.copy(), dth.copy(), q_d, derivs))
    out.insert(11, out[10])  # one step repeated: the same time and values twice in a row
    return out


def _build(name: str) -> Any:
    kind, n, settings, *overrides = CASES[name]
    nominal = preset("paper_sec6", n_links=n).with_values(overrides[0] if overrides else {})
    return build_controller(kind, nominal, DT, settings)


def _run_batch(ctrl: Any, steps: list, *, scribble: bool = True) -> np.ndarray:
    """Drive ``ctrl.batch`` through the steps, reusing one set of input arrays (overwritten
    in place each step, as the simulator does) and scribbling over each returned array after
    recording it (the controller must not hand out its own state)."""
    t0, q0, *_ = steps[0]
    nsim, n = q0.shape
    k = steps[0][6].shape[1]
    q, dq, th, dth, q_d = (np.empty((nsim, n)) for _ in range(5))
    derivs = np.empty((nsim, k, n))
    out = []
    for t, *rows in steps:
        for buf, row in zip((q, dq, th, dth, q_d, derivs), rows, strict=True):
            buf[...] = row
        u = ctrl.batch(BatchMeasurement(t, q, dq, th, dth), BatchReference(q_d, derivs))
        assert u.shape == (nsim, n)
        out.append(u.copy())
        if scribble:
            u[...] = np.nan
    return np.array(out)


def _run_scalar(ctrls: list[Any], steps: list) -> np.ndarray:
    """Drive one scalar controller per row with fresh copies of its row's data."""
    for c in ctrls:
        c.reset()
    out = []
    for t, q, dq, th, dth, q_d, derivs in steps:
        out.append(
            [
                c(
                    Measurement(t, q[i].copy(), dq[i].copy(), th[i].copy(), dth[i].copy()),
                    ReferenceSample(q_d[i].copy(), derivs[i].copy()),
                )
                for i, c in enumerate(ctrls)
            ]
        )
    return np.array(out)


def _assert_rows_match(batch_out: np.ndarray, scalar_out: np.ndarray) -> None:
    # Bit for bit (see the module docstring); NaN/inf compare equal to themselves.
    np.testing.assert_array_equal(batch_out, scalar_out)


@pytest.mark.parametrize("k_derivs", [0, 4], ids=["setpoint", "with_derivatives"])
@pytest.mark.parametrize("name", list(CASES))
def test_batch_rows_equal_the_scalar_controller(name: str, k_derivs: int) -> None:
    n = CASES[name][1]
    steps = _steps(n, k_derivs)
    ctrl = _build(name)
    ctrl.reset_batch(NSIM)
    got = _run_batch(ctrl, steps)
    want = _run_scalar([_build(name) for _ in range(NSIM)], steps)
    assert np.isfinite(want).any()
    _assert_rows_match(got, want)
    # The rows are really different simulations (not one broadcast).
    assert not np.array_equal(want[:, 0], want[:, 3])


@pytest.mark.parametrize(
    "name",
    [
        "fl_paper_integral",
        "fl_paper_held_jerk",
        "fl_exact_flat",
        "fl_exact_flat_integral",
        "fl_exact_jet_2_links_integral",
        "fl_hinf",
        "fl_hinf_2_links_coupled",
        "fl_hinf_voltage_limit",
        "nl_hinf",
    ],
)
def test_reset_batch_forgets_every_rows_state(name: str) -> None:
    """After reset_batch the same sequence gives the same voltages (integrators, zero
    dynamics, held voltages and last-time stamps all per row and all reset), also after a
    run with another number of simulations."""
    n = CASES[name][1]
    steps = _steps(n, 4)
    ctrl = _build(name)
    ctrl.reset_batch(NSIM)
    first = _run_batch(ctrl, steps)
    ctrl.reset_batch(2)
    _run_batch(ctrl, [(t, *(x[:2] for x in rows)) for t, *rows in steps[:10]])
    ctrl.reset_batch(NSIM)
    np.testing.assert_array_equal(_run_batch(ctrl, steps), first)
    # Without the reset the state carries over and the voltages differ.
    assert not np.array_equal(_run_batch(ctrl, steps), first)


def test_the_comparison_catches_a_batch_that_mixes_rows() -> None:
    """A PD whose batch uses row 0's set-point for every row must fail the comparison."""

    class RowZeroPD(PDController):
        def _batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
            q_d = np.broadcast_to(ref.q[:1], ref.q.shape)
            return super()._batch(meas, BatchReference(np.ascontiguousarray(q_d), ref.derivatives))

    p = preset("paper_sec6")
    steps = _steps(1, 0)
    bad = RowZeroPD(p, PDSettings(), DT)
    bad.reset_batch(NSIM)
    want = _run_scalar([PDController(p, PDSettings(), DT) for _ in range(NSIM)], steps)
    with pytest.raises(AssertionError):
        _assert_rows_match(_run_batch(bad, steps), want)


def test_a_batch_of_one_is_the_scalar_call() -> None:
    steps = _steps(2, 4)
    ctrl = _build("fl_hinf_2_links")
    ctrl.reset_batch(1)
    got = _run_batch(ctrl, [(t, *(x[3:4] for x in rows)) for t, *rows in steps])
    want = _run_scalar(
        [_build("fl_hinf_2_links")], [(t, *(x[3:4] for x in rows)) for t, *rows in steps]
    )
    np.testing.assert_array_equal(got, want)


# ------------------------------------------------------------------------------------------
# Shapes and sizes


def test_wrong_shapes_and_sizes_raise_parameter_errors() -> None:
    ctrl = _build("pd_2_links")
    ctrl.reset_batch(3)
    z = np.zeros((3, 2))
    ok_ref = BatchReference(z, np.zeros((3, 0, 2)))
    ctrl.batch(BatchMeasurement(0.0, z, z, z, z), ok_ref)
    one_link = np.zeros((3, 1))
    with pytest.raises(ParameterError, match=r"\(nsim, n\) = \(3, 2\).*q \(3, 1\)"):
        ctrl.batch(BatchMeasurement(0.0, one_link, z, z, z), ok_ref)
    with pytest.raises(ParameterError, match="ref.derivatives"):
        ctrl.batch(BatchMeasurement(0.0, z, z, z, z), BatchReference(z, np.zeros((0, 2))))
    four = np.zeros((4, 2))
    with pytest.raises(ParameterError, match="3 simulation"):
        ctrl.batch(
            BatchMeasurement(0.0, four, four, four, four), BatchReference(four, four[:, None])
        )
    # The scalar protocol needs the batch of one.
    meas = Measurement(0.0, np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(ParameterError, match="call reset\\(\\)"):
        ctrl(meas, ReferenceSample(np.zeros(2), np.zeros((0, 2))))
    ctrl.reset()
    assert ctrl(meas, ReferenceSample(np.zeros(2), np.zeros((0, 2)))).shape == (2,)
    short = Measurement(0.0, np.zeros(1), np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(ParameterError, match=r"\(n,\) = \(2,\).*got q \(1,\)"):
        ctrl(short, ReferenceSample(np.zeros(2), np.zeros((0, 2))))
    with pytest.raises(ParameterError, match="number of simulations"):
        ctrl.reset_batch(0)


def test_batch_containers_rows_and_derivatives() -> None:
    q = np.arange(6.0).reshape(3, 2)
    d = np.arange(12.0).reshape(3, 2, 2)
    meas = BatchMeasurement(0.5, q, q + 1, q + 2, q + 3)
    row = meas.row(1)
    assert row.t == 0.5 and row.q.tolist() == [2.0, 3.0] and row.dtheta.tolist() == [5.0, 6.0]
    ref = BatchReference(q, d)
    np.testing.assert_array_equal(ref.derivative(0), q)
    np.testing.assert_array_equal(ref.derivative(2), d[:, 1])
    np.testing.assert_array_equal(ref.derivative(3), np.zeros((3, 2)))
    r = ref.row(2)
    np.testing.assert_array_equal(r.derivative(1), d[2, 0])


# ------------------------------------------------------------------------------------------
# The adapter for plain scalar controllers


class _IntegratingController:
    """A stateful plain controller: V = -2 (q - q_d) - ∫(q - q_d) dt - θ' (rectangle rule)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.integral: np.ndarray | None = None
        self.t: float | None = None
        self.seen: list[np.ndarray] = []

    def __call__(self, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
        e = meas.q - ref.q
        if self.integral is None:
            self.integral = np.zeros_like(e)
        else:
            self.integral = self.integral + (meas.t - self.t) * e
        self.t = meas.t
        self.seen.append(meas.q)  # keeps a reference to its input
        return -2.0 * e - self.integral - meas.dtheta

    def info(self) -> dict[str, Any]:
        return {"type": "integrating"}


def test_as_batch_controller_keeps_one_state_per_simulation() -> None:
    steps = _steps(2, 0)
    proto = _IntegratingController()
    adapter = as_batch_controller(proto)
    assert isinstance(adapter, ScalarControllerAdapter)
    assert adapter.info() == {"type": "integrating"}
    adapter.reset_batch(NSIM)
    first = _run_batch(adapter, steps)
    want = _run_scalar([_IntegratingController() for _ in range(NSIM)], steps)
    np.testing.assert_array_equal(first, want)
    # The copies kept the values they were given, although the caller overwrote its arrays.
    np.testing.assert_array_equal(adapter.copies[2].seen[0], steps[0][1][2])
    assert proto.integral is None  # the prototype itself is never run
    # reset_batch starts every simulation afresh.
    adapter.reset_batch(NSIM)
    np.testing.assert_array_equal(_run_batch(adapter, steps), first)
    assert not np.array_equal(_run_batch(adapter, steps), first)


def test_as_batch_controller_takes_a_bare_function_and_passes_batch_controllers() -> None:
    def law(meas: Measurement, ref: ReferenceSample) -> np.ndarray:
        return 3.0 * (ref.q - meas.q)

    adapter = as_batch_controller(law)
    adapter.reset_batch(2)
    q = np.array([[0.1], [0.2]])
    u = adapter.batch(BatchMeasurement(0.0, q, q, q, q), BatchReference(q * 0, np.zeros((2, 0, 1))))
    np.testing.assert_array_equal(u, -3.0 * q)
    assert adapter.info() == {"type": "law"}
    pd = _build("pd")
    assert as_batch_controller(pd) is pd
    with pytest.raises(ParameterError, match="expected a controller"):
        as_batch_controller(42)


# ------------------------------------------------------------------------------------------
# The pieces


def test_row_groups_group_by_key_and_keep_first_rows() -> None:
    g = RowGroups(lambda q: np.rint(q / 0.5))
    q = np.array([[1.0], [1.0], [1.1], [3.0], [0.9]])
    assert g.update(q) and g.q_changed
    assert [(row, rows.tolist()) for row, rows in g.groups] == [(0, [0, 1, 2, 4]), (3, [3])]
    assert not g.update(q.copy()) and not g.q_changed  # same values: nothing to do
    q[2] = 1.05  # same key
    assert not g.update(q) and g.q_changed
    q[:] = 2.0
    assert g.update(q) and g.groups == [(0, slice(None))]


def test_polynomial_law_has_the_same_bits_for_any_number_of_points() -> None:
    """Few points gather each monomial's factors, many build the basis degree by degree."""
    for n_links, settings in ((1, {}), (2, {"coupled": True}), (1, {"degree": 6})):
        ctrl = build_controller("fl_hinf", preset("paper_sec6", n_links=n_links), DT, settings)
        law = ctrl.design_for(np.full(n_links, 1.0))[0].law
        pts = np.random.default_rng(1).normal(0.0, 0.3, (300, law.exps.shape[1]))
        one = np.array([law(p) for p in pts])
        for count in (2, law.BLOCK_MIN_POINTS - 1, law.BLOCK_MIN_POINTS, 300):
            np.testing.assert_array_equal(law(pts[:count]), one[:count])
        np.testing.assert_array_equal(law(np.asfortranarray(pts)), one)
        # And it is the polynomial: Σ c_α e^α by powers, to round-off.
        e = pts[7]
        mono = np.prod(e[None, :] ** law.exps, axis=1)
        np.testing.assert_allclose(one[7], law.coef @ mono, rtol=1e-13, atol=1e-13)


def test_row_laws_give_each_row_its_groups_law(monkeypatch: pytest.MonkeyPatch) -> None:
    """Per-row coefficient stack and the loop over groups agree with each law on its rows."""
    from fjr_mj.controllers.hinf import RowLaws

    ctrl = build_controller("nl_hinf", preset("paper_sec6"), DT, {})
    laws = [ctrl.design_for(math.radians(a)).law for a in (30.0, 60.0, 61.0)]
    rng = np.random.default_rng(2)
    pts = rng.normal(0.0, 0.2, (40, laws[0].exps.shape[1]))
    which = rng.integers(0, 3, 40)
    groups = [(np.flatnonzero(which == j), law) for j, law in enumerate(laws)]
    want = np.array([laws[j](p) for j, p in zip(which, pts, strict=True)])
    stacked = RowLaws(groups, 40)
    assert stacked._coef is not None
    np.testing.assert_array_equal(stacked(pts), want)
    monkeypatch.setattr(RowLaws, "MAX_STACK", 0)
    looped = RowLaws(groups, 40)
    assert looped._coef is None
    np.testing.assert_array_equal(looped(pts), want)
    np.testing.assert_array_equal(RowLaws([(slice(None), laws[1])], 40)(pts), laws[1](pts))

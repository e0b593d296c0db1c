"""fjr_mj.studies: the γ study's linear law, and the defaults against issue 11's targets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_mj.controllers.feedback_linearization import SingleLinkFJR
from fjr_mj.controllers.riccati import hinf_care
from fjr_mj.params import preset
from fjr_mj.studies import TARGETS, gamma_study, integrator_tradeoff


def test_gamma_study_degree2_law_is_hinf_care():
    """The γ study's degree-2 law equals hinf_care's gain, γ from near γ_min to 20.

    Independent of the design code: A from the paper's f_L (eq. 46) and the integrator
    e_I' = e1, B = e4, C = diag weights [q1 e1, q2 e2, q6 e_I], Bw the constant parts of the
    paper's Table IV fields at q_d = 90° (d4 = −b1N β1 sin q_d, d7 = c1 β4, d8 = c2 β5; the
    other five vanish at the set-point), R = r.
    """
    gammas = (0.3, 1.0, 20.0)
    rows = gamma_study(gammas, degrees=(2,), duration_s=0.05, region=False)
    sec6 = preset("paper_sec6")
    c = SingleLinkFJR.from_params(sec6)
    c = c.paper_coefficients()
    q1, q2, q6, r = 5.0, 1.0, 5.0, 1e-3  # fl_hinf's defaults
    q_d = math.radians(90)
    A = np.zeros((5, 5))
    A[0, 1] = A[1, 2] = A[2, 3] = 1.0
    A[3, 1:4] = [-c.a3N, -c.a2N, -c.a1N]
    A[4, 0] = 1.0
    B = np.eye(5)[:, [3]]
    C = np.zeros((3, 5))
    C[0, 0], C[1, 1], C[2, 4] = q1, q2, q6
    bw = np.zeros((5, 8))
    bw[3, 3] = -c.b1N * 0.12 * math.sin(q_d)
    bw[3, 6] = c.c1 * 0.23
    bw[3, 7] = c.c2 * 0.43
    assert [row["gamma"] for row in rows] == list(gammas)
    for row in rows:
        assert row["feasible"] and row["degree"] == 2 and row["design_q_deg"] == 90.0
        assert row["gamma_min_linear"] == pytest.approx(0.254, abs=0.002)
        ref = hinf_care(A, B, C, gamma=row["gamma"], r=np.array([[r]]), bw=bw)
        got = np.array(row["linear_gain"])
        # Same Riccati problem, two solvers: round-off of a 5x5 Hamiltonian, worse near γ_min
        # (conditioning; measured 1e-10 relative at γ = 0.3).
        np.testing.assert_allclose(got, -ref.gain, rtol=1e-7, atol=1e-8 * np.abs(ref.gain).max())


def test_gamma_study_reports_an_infeasible_gamma_as_a_row():
    rows = gamma_study((0.1,), degrees=(2,), duration_s=0.05, region=False)
    assert rows[0]["feasible"] is False and rows[0]["worst_settling_s"] is None


@pytest.mark.slow
@pytest.mark.parametrize("law", ["fl_hinf", "nl_hinf"])
def test_defaults_meet_the_targets_of_issue_11(law):
    """The defaults on paper_sec6: nominal 90/120/180° settle (2 %) within 5 s and overshoot
    at most 10 %. Under m ×0.5/×1.5 and K ×0.8/×1.2 at 90° and 160° the residual is read over
    the last 5 s of the 30 s runs: nl_hinf's is below 0.5°; fl_hinf's is not (2.9° at
    m ×1.5, 160°: its model-referenced integral still rings there, which the last sample alone,
    0.26°, hid; docs/design.md, section 'γ: what the H∞ layer adds'), and the window never reads
    less than the last sample. The perturbed steps' own overshoot is the documented trade-off
    (section 'Integral action'): cut by the integral from 24 % to 16 % (fl_hinf, m ×0.5 at
    90°); below 10 % it needs q6 ≥ 10 (413 V peak at 180° instead of 213 V)."""
    (row,) = integrator_tradeoff(law, [{}])
    assert row["meets"]["settling"], row["settling_s"]
    assert row["meets"]["overshoot_nominal"], row["overshoot_pct"]
    assert row["worst_residual_deg"] >= row["worst_residual_end_deg"]
    if law == "nl_hinf":
        assert row["meets"]["residual"], row["residual_deg"]
        assert row["worst_residual_deg"] < TARGETS["residual_deg"]
    else:
        assert not row["meets"]["residual"], row["residual_deg"]
        assert row["worst_residual_rate_deg_s"] > 0.1  # still moving: ringing, not an offset
    assert row["worst_overshoot_pct"] < 17.0, row["robust_overshoot_pct"]

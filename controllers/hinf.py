"""Nonlinear H∞ controllers by the Taylor series of the HJI: ``fl_hinf`` and ``nl_hinf``.

``fl_hinf`` — the paper's proposal (§4–5): feedback linearization, then per link the game

    e' = A e + B u + Σ_j g_j(e) w_j,      z = [h(e); l u],  lᵀl = R,            (eq. 27, 46)
    h(e) = [q1 e1, q2 e2, q6 e_I]                                                  (eq. 32)

solved by the Taylor series of the HJI (eq. 35–39) to ``degree`` (4 default; 2 = the linear H∞
law), u = −R⁻¹ Bᵀ V_xᵀ, and the voltage of eq. 45, V = g⁻¹(u + … − f_NL). Choices made here:

* **A** (setting ``drift``): ``f_L`` (default, eq. 46) keeps the paper's linear drift
  f_L = −a1N x4 − a2N x3 − a3N x2 in A (A = chain + e4 [0, −a3N, −a2N, −a1N]) and cancels only
  f_NL; ``chain`` cancels both (eq. 24–26, A a chain of integrators).
* **Fields** g_j from :mod:`fjr_mj.controllers.uncertainty` (eq. 28–31, exact Taylor
  arithmetic about the set-point; the paper's Table IV by default). They depend on q_d through
  sin(e1 + q_d): a design is made per set-point (quantised to ``design_grid_deg``) and cached.
* **Integral state**: with ``q6 > 0`` (default 5) the game gets e_I' = e1 as its last state
  with penalty q6 e_I (eq. 32's "tracking accuracy" term), and the law feeds back the
  integral too. Conditional integration (only while |e1| < ``integral_band_deg``) keeps a
  step's transient from winding it up; without it the integral's slow pole (≈ −q6/q1) gave
  10–30 % overshoot. It removes the steady error of a perturbed plant (Tables I–II extremes).
* **Linearization** ``paper`` (default: the 4-chain of eq. 41–43, q''' without its D θ''
  term to break the algebraic loop, the D-terms as the disturbances w7, w8) or ``exact`` (the
  flat output y = q + a q' + b θ of one link). With ``exact`` the field of a *physical*
  uncertain parameter is exact for any D: the flat chain's own series (Φ, its inverse series,
  α and β of the perturbed and nominal models composed;
  :func:`~fjr_mj.controllers.uncertainty.flat_chain_fields`). The paper's chain coefficients
  and w7/w8 (the default set) describe the q'''' chain and keep the paper's fields on the flat
  output's error jet: exact for D = 0, an approximation for D > 0. The paper's own
  linearization MEETS the settling claim (steps to 90/120/180° on
  paper_sec6 settle by 5 s) under this H∞ layer — but only with eq. 46's A (``drift: f_L``):
  cancelling f_L as well (``drift: chain``, which is what plain pole placement on the chain
  does) leaves 49–106° steady errors. Keeping f_L, the low-frequency law never feeds x4 (which
  misses D θ''/I) through a1N ≈ 34 s⁻¹. ``exact`` under the same layer settles too but with
  ~10 % overshoot at these weights. The paper's chain does NOT track a moving reference well
  (a 3 s ramp to 180°: 25° lag; ``exact``: 0.03°): choose ``exact`` for trajectories.
  Measured numbers: :data:`EVIDENCE` (its default rows are re-measured by
  tests/test_hinf_controllers.py::test_evidence_default_rows_reproduce).
* **γ** default 20: about 80× the smallest feasible γ of the linear part (``gamma_min_linear``
  in each design's meta, ≈ 0.25 here). Smaller γ is feasible down to that value, but the
  degree-4 terms of the law then grow with the fields' nonlinearity (b3N x2² sin x1, …) and,
  evaluated at the large errors of a 180° step, command kilovolts (γ = 2, q6 = 0: 4.6 kV).

The law is a polynomial in the error state; its monomial coefficients are precomputed once
per design (:class:`PolynomialLaw`), so a control step costs a few array operations, for one
simulation or a batch of them.

``nl_hinf`` — the paper's comparator (§6.1, "NL-H∞ with nonlinear dynamics"): the same Taylor
series solved on the nonlinear plant itself, state s = [q − q_d, q', θ − θ_d, θ'] (θ_d the
static motor angle of q_d), input u = V − V_hold(q_d) (the holding voltage as feed-forward),
f from the nominal model with sin q expanded about q_d, fields from uncertain physical
parameters by the same eq. 31 construction, penalty [q1 e1, q2 q', q6 e_I]. No linearization.
The Feeny–Moon friction is not in the polynomial model (tanh(α v) has radius of convergence
π/(2α)); with ``cancel_friction: true`` (default) the measured θ' gives f2(θ') and the voltage
f2/G is added as feed-forward.

For n links (``fl_hinf``, ``linearization: exact`` via the MjModel jets: relative degree 4
per joint for D = 0, 3 for D > 0 — the chain length adapts), each link gets its own game
(decoupled, the paper's recommendation) or, with ``coupled: true``, one game on all stacked
states. The per-link fields are exact polynomials of the design degree in the output jet
(:func:`~fjr_mj.controllers.uncertainty.chain_n_fields`: M(q), Coriolis and gravity of the
planar chain as exact series, M⁻¹ as a power series; decoupled: the link's own jet, the others
at 0; coupled: all, built to degree − 2, the most the HJI of that degree uses). They replace
the former affine finite-difference fields, whose model
(ChainJets of perturbed nominal models) is kept as ``_chain_fields_n`` for the tests: the
series' constant and linear terms agree with it to ~1e-6.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fjr_mj.controllers.base import (
    BatchControllerBase,
    BatchMeasurement,
    BatchReference,
    RowGroups,
)
from fjr_mj.controllers.feedback_linearization import SingleLinkFJR, _solve, f2_friction
from fjr_mj.controllers.hji import HJISolution, PolynomialGame, solve_hji
from fjr_mj.controllers.polynomial import TaylorPoly, stack, variables
from fjr_mj.controllers.riccati import gamma_min
from fjr_mj.controllers.uncertainty import (
    DisturbanceField,
    UncertainParameter,
    chain_fields,
    chain_n_fields,
    chain_rhs,
    flat_chain_fields,
    parse_uncertain,
    perturb_params,
    plant_fields,
    plant_rhs,
)
from fjr_mj.errors import InfeasibleError, ParameterError
from fjr_mj.params import RobotParams

__all__ = [
    "EVIDENCE",
    "PolynomialLaw",
    "RowLaws",
    "GameDesign",
    "design_game",
    "chain_drift",
    "FLHinfSettings",
    "FLHinfController",
    "NLHinfSettings",
    "NLHinfController",
]

#: Measured on preset paper_sec6, nominal plant, no disturbance, steps from 0 to 90/120/180°,
#: 8 s, RK4 at 0.5 ms, control at 1 ms, no voltage limit: per target (settling time 2 % s,
#: overshoot %, peak |V| V, voltage total variation V), "diverged" where the run diverged.
#: Settings are the defaults except as named. Produced with fjr_mj.simulator.simulate and
#: fjr_mj.metrics: ``simulate(preset("paper_sec6"), FLHinfController(p, {...}, 1e-3),
#: StepReference(...), duration_s=8)``; the default rows are re-measured by
#: tests/test_hinf_controllers.py::test_evidence_default_rows_reproduce.
EVIDENCE: dict[str, Any] = {
    "columns": "settling_s, overshoot_pct, peak_V, voltage_tv_V",
    # Tracking a smooth rest-to-rest ramp 0 -> 180 deg in 3 s (SmoothStepReference, derivatives
    # fed forward), 6 s: max |q - q_ref| deg. The paper's chain misses D θ''/I in its x4 and
    # lags; the exact linearization tracks.
    "smooth ramp 180 deg max error": {
        "fl_hinf paper (default)": 25.5,
        "fl_hinf exact": 0.03,
        "fl paper + poles -4": 26.6,
        "nl_hinf (regulator, no feed-forward)": 105.6,
    },
    "fl_hinf paper (default)": {
        "90": (2.35, 1.9, 90, 101),
        "120": (2.34, 1.7, 124, 144),
        "180": (2.25, 1.9, 213, 273),
    },
    "fl_hinf exact": {
        "90": (4.29, 10.2, 114, 140),
        "120": (4.39, 9.2, 179, 220),
        "180": (4.51, 10.0, 342, 417),
    },
    "fl_hinf paper, drift chain": {
        "90": (None, 81.3, 64, 107),
        "120": (None, 89.8, 85, 160),
        "180": (None, 78.6, 129, 231),
    },
    "fl_hinf paper, degree 2": {
        "90": (2.36, 1.9, 86, 93),
        "120": (2.35, 1.7, 114, 124),
        "180": (2.29, 1.9, 171, 189),
    },
    "fl_hinf paper q6=0": {
        "90": (3.77, 0.0, 41, 41),
        "120": (3.66, 0.1, 55, 58),
        "180": (3.48, 0.6, 85, 97),
    },
    "nl_hinf (default)": {
        "90": (3.30, 4.2, 54, 59),
        "120": (3.29, 3.7, 60, 68),
        "180": (3.70, 3.2, 41, 80),
    },
    "nl_hinf degree 2": {
        "90": (3.17, 5.1, 68, 75),
        "120": (4.76, 5.2, 103, 117),
        "180": (4.72, 4.9, 165, 195),
    },
    "nl_hinf q6=0": {
        "90": (2.99, 1.4, 26, 23),
        "120": (3.35, 0.9, 22, 20),
        "180": "diverged",
    },
    # Defaults on perturbed plants (tol+1: every Tables I-II parameter at w = +1; t3-1: m by
    # -12 %, J by 1/(1-0.12)): (settling_s, overshoot_pct, error at 8 s deg); None: not settled.
    "robustness (default)": {
        "nom 90": (2.35, 1.9, 0.03),
        "nom 120": (2.34, 1.7, 0.11),
        "nom 180": (2.25, 1.9, 0.28),
        "tol+1 90": (2.53, 0.0, 0.15),
        "tol+1 150": (5.06, 0.2, -0.36),
        "t3-1 90": (5.41, 4.7, 0.44),
        "t3-1 150": (4.39, 5.1, -0.08),
        "m*1.5 90": (6.44, 0.0, 1.08),
        "m*1.5 150": (None, 0.0, 25.99),
        "m*0.5 90": (None, 23.9, -21.53),
        "m*0.5 150": (None, 11.5, -13.84),
    },
}


# ----------------------------------------------------------------------------------------------
# The polynomial law and the game design (pure maths)


_SCRATCH = threading.local()


def _scratch(name: str, rows: int, cols: int) -> np.ndarray:
    """A (rows, cols) float array kept for reuse by this thread (contents undefined)."""
    pool = getattr(_SCRATCH, "arrays", None)
    if pool is None:
        pool = _SCRATCH.arrays = {}
    key = (name, rows, cols)
    buf = pool.get(key)
    if buf is None:
        if len(pool) >= 16:
            pool.clear()
        buf = pool[key] = np.empty((rows, cols))
    return buf


@dataclass(frozen=True)
class PolynomialLaw:
    """u(e) = Σ_α c_α e^α per input, precomputed from an HJI solution.

    Attributes:
        exps: (M, n) exponents; coef: (m, M) coefficients; degree: max total degree.

    Evaluation at N points at once: a monomial e_i0 e_i1 ... (i0 ≤ i1 ≤ ...) is the product
    e_i0 (e_i1 (...)) in that order for any N. A dense law (at least half of all monomials up
    to its degree present) runs over the full graded basis: for few points one gather per
    degree of the monomials' factors, for many points each degree built as e_i times the
    block of monomials one degree lower whose first variable is ≥ i (contiguous, no
    gathers); the same products either way (IEEE multiplication commutes). A sparse law
    gathers the factors of its own monomials. The sum over monomials is a stack of one-row
    products on a C-ordered array, so a point's u has the same bits for any N.
    """

    exps: np.ndarray
    coef: np.ndarray
    degree: int

    #: From this many points on, dense laws build the basis by blocks.
    BLOCK_MIN_POINTS = 24

    def __post_init__(self) -> None:
        exps = np.asarray(self.exps, dtype=np.int64).reshape(-1, np.shape(self.exps)[-1])
        coef = np.asarray(self.coef, dtype=float).reshape(-1, exps.shape[0])
        n_vars, deg = exps.shape[1], int(self.degree)
        full = [
            c
            for d in range(deg + 1)
            for c in itertools.combinations_with_replacement(range(n_vars), d)
        ]
        dense = len(full) <= 2 * max(exps.shape[0], 1)
        if dense:
            position = {_exponent(c, n_vars): j for j, c in enumerate(full)}
            basis = full
            coef_b = np.zeros((len(full), coef.shape[0]))
            for j, a in enumerate(exps.tolist()):
                coef_b[position[tuple(a)]] += coef[:, j]
        else:
            basis = [tuple(i for i in range(n_vars) for _ in range(a[i])) for a in exps.tolist()]
            coef_b = coef.T.copy()
        # Gather plan: per monomial its factors as row indices into [1; e] (points as
        # columns), the largest variable first: a left fold over them is e_i0 (e_i1 (...));
        # padded in front with the constant 1.
        width = max(deg, 1)
        factors = np.zeros((len(basis), width), dtype=np.intp)
        for j, c in enumerate(basis):
            if c:
                factors[j, width - len(c) :] = [i + 1 for i in reversed(c)]
        # Block plan (dense): rows of the basis in graded combinations_with_replacement order
        # (row 0 the constant); per degree d ≥ 2 and variable i: (i, first, end, dst) with
        # rows dst.. = e_i * rows first..end (degree d - 1 monomials starting at variable ≥ i).
        blocks: list[tuple[int, int, int, int]] = []
        if dense:
            start = [0]
            for d in range(deg + 1):
                start.append(start[-1] + math.comb(n_vars + d - 1, d))
            for d in range(2, deg + 1):
                prev = full[start[d - 1] : start[d]]
                dst = start[d]
                for i in range(n_vars):
                    first = next(k for k, c in enumerate(prev) if c[0] >= i)
                    blocks.append((i, start[d - 1] + first, start[d], dst))
                    dst += len(prev) - first
        object.__setattr__(self, "_n_vars", n_vars)
        object.__setattr__(self, "_factors", [np.ascontiguousarray(f) for f in factors.T])
        object.__setattr__(self, "_blocks", tuple(blocks) if dense else None)
        object.__setattr__(self, "_coef_b", coef_b)  # (basis size, m)

    @classmethod
    def from_solution(cls, sol: HJISolution, tol: float = 0.0) -> PolynomialLaw:
        laws = sol.monomials()["control"]
        keys = sorted({k for law in laws for k, v in law.items() if abs(v) > tol})
        n = sol.game.n
        exps = np.array(keys, dtype=np.int64).reshape(-1, n)
        coef = np.array([[law.get(k, 0.0) for k in keys] for law in laws]).reshape(len(laws), -1)
        return cls(exps, coef, int(exps.sum(axis=1).max()) if len(keys) else 0)

    def _basis(self, e: np.ndarray) -> np.ndarray:
        """The basis monomials at the points e (N, n): (N, basis size), C order (for many
        points a thread-local scratch array, valid until the next call)."""
        n_pts, n_vars = e.shape
        size = self._coef_b.shape[0]  # type: ignore[attr-defined]
        blocks = self._blocks  # type: ignore[attr-defined]
        if blocks is None or n_pts < self.BLOCK_MIN_POINTS:
            p = np.empty((n_vars + 1, n_pts))
            p[0] = 1.0
            p[1:] = e.T
            f = self._factors  # type: ignore[attr-defined]
            out = p[f[0]]
            for fk in f[1:]:
                out *= p[fk]
            return np.ascontiguousarray(out.T)
        # Points as columns, so that every block is a run of contiguous rows. The arrays are
        # reused: fresh ones this large cost page faults on every call.
        full = _scratch("law.basis", size, n_pts)
        full[0] = 1.0
        full[1 : 1 + n_vars] = e.T
        et = full[1 : 1 + n_vars]
        for i, lo, hi, dst in blocks:
            np.multiply(et[i], full[lo:hi], out=full[dst : dst + hi - lo])
        out = _scratch("law.points", n_pts, size)
        out[...] = full.T
        return out

    def __call__(self, e: np.ndarray) -> np.ndarray:
        """u at the point e (n,) -> (m,), or at the points e (N, n) -> (N, m).

        Raises:
            ParameterError: e with the wrong number of variables.
        """
        e = np.asarray(e, dtype=float)
        single = e.ndim == 1
        pts = e[None, :] if single else e
        if pts.ndim != 2 or pts.shape[1] != self._n_vars:  # type: ignore[attr-defined]
            raise ParameterError(
                f"polynomial law: expected points of {self._n_vars} variables, "  # type: ignore[attr-defined]
                f"shape (n,) or (N, n), got {e.shape}"
            )
        # A stack of one-row products: on a C-ordered array each point's sum runs in the same
        # order for any N (a single (N, M) @ (M, m) product does not: BLAS blocks by N).
        out = (self._basis(pts)[:, None, :] @ self._coef_b)[:, 0]  # type: ignore[attr-defined]
        return out[0] if single else out

    def shares_basis(self, other: PolynomialLaw) -> bool:
        """Whether both laws run over the same (full, dense) monomial basis, so that one
        basis evaluation serves both (see :class:`RowLaws`)."""
        return (
            self._blocks is not None  # type: ignore[attr-defined]
            and other._blocks is not None  # type: ignore[attr-defined]
            and self._coef_b.shape == other._coef_b.shape  # type: ignore[attr-defined]
            and self._n_vars == other._n_vars  # type: ignore[attr-defined]
        )


class RowLaws:
    """One polynomial law per row of a batch, from the laws of groups of rows.

    Args:
        groups: ``(rows, law)`` pairs covering the nsim rows (``rows`` an index array or
            ``slice(None)``).
        nsim: the number of rows.

    Called with the rows' points (nsim, n) it returns u (nsim, m): one law alone is applied
    to all rows; several laws over one dense basis share one basis evaluation and a per-row
    coefficient stack (one product for the whole batch, however many groups); otherwise each
    group's law runs on its rows. Row i's u has the same bits either way.
    """

    #: Largest per-row coefficient stack (floats) built; beyond it the groups are looped.
    MAX_STACK = 1 << 21

    def __init__(self, groups: Sequence[tuple[Any, PolynomialLaw]], nsim: int) -> None:
        self.groups = list(groups)
        self._coef: np.ndarray | None = None
        first = self.groups[0][1]
        if len(self.groups) > 1 and all(first.shares_basis(law) for _, law in self.groups):
            shape = (nsim,) + first._coef_b.shape  # type: ignore[attr-defined]
            if math.prod(shape) <= self.MAX_STACK:
                coef = np.empty(shape)
                for rows, law in self.groups:
                    coef[rows] = law._coef_b  # type: ignore[attr-defined]
                self._coef = coef

    def __call__(self, e: np.ndarray) -> np.ndarray:
        if len(self.groups) == 1:
            return self.groups[0][1](e)
        if self._coef is not None:
            law = self.groups[0][1]
            e = np.asarray(e, dtype=float)
            return (law._basis(e)[:, None, :] @ self._coef)[:, 0]  # type: ignore[attr-defined]
        out: np.ndarray | None = None
        for rows, law in self.groups:
            u = law(e[rows])
            if out is None:
                out = np.empty((e.shape[0], u.shape[1]))
            out[rows] = u
        assert out is not None
        return out


def _exponent(factors: tuple[int, ...], n_vars: int) -> tuple[int, ...]:
    a = [0] * n_vars
    for i in factors:
        a[i] += 1
    return tuple(a)


@dataclass(frozen=True, eq=False)
class GameDesign:
    """One solved game and its law.

    Attributes:
        solution: the HJI solution; law: its compiled control law; fields: the disturbance
        fields; design_time_s: wall time of the solve (game building included).
    """

    solution: HJISolution
    law: PolynomialLaw
    fields: tuple[DisturbanceField, ...]
    design_time_s: float
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def gain(self) -> np.ndarray:
        """Linear gain K1 (m, n) of u = K1 e + ... (the degree-1 part)."""
        return self.solution.control_coefs[0]

    def gamma_min_linear(self) -> float | None:
        """Smallest common scale s of γ_j = s γ_j / max γ for the degree-2 (linear) game.

        How much robustness margin the chosen γ leaves (None without fields). Computed on
        demand (a bisection of Riccati solves), not at design time.
        """
        game = self.solution.game
        if not game.q:
            return None
        gam = game.gammas
        try:
            gm = gamma_min(
                game.f[0],
                game.g[0],
                game.h[0],
                game.gw[0],  # type: ignore[index]
                r=game.r,
                weights=gam / gam.max(),
                tol=1e-3,
            )
        except InfeasibleError:  # pragma: no cover - feasible at the chosen gamma already
            return None
        return float(gm.gamma)

    def to_meta(self) -> dict[str, Any]:
        sol = self.solution
        return {
            **self.info,
            "gamma_min_linear": self.gamma_min_linear(),
            "degree": sol.degree,
            "gammas": sol.game.gammas.tolist(),
            "P": np.round(sol.P, 10).tolist(),
            "linear_gain": np.round(self.gain, 10).tolist(),
            "closed_loop_poles": [
                [float(z.real), float(z.imag)] for z in sol.closed_loop_eigenvalues
            ],
            "riccati_residual": float(sol.riccati.residual),
            "n_monomials": int(self.law.exps.shape[0]),
            "fields": [f.to_meta() for f in self.fields],
            "design_time_s": round(self.design_time_s, 4),
        }


def _with_integral(f: TaylorPoly, n_core: int) -> TaylorPoly:
    """Append the integrator row e_I' = e1 to a drift of ``n_core`` rows (``n_core + 1`` vars)."""
    e = variables(f.n_vars, f.degree)
    return stack([f[i] for i in range(n_core)] + [e[0]])


def design_game(
    f: TaylorPoly,
    g: Sequence[TaylorPoly],
    fields: Sequence[DisturbanceField],
    h: TaylorPoly,
    *,
    r: float | np.ndarray,
    gamma: float | Sequence[float] | np.ndarray,
    degree: int,
    info: Mapping[str, Any] | None = None,
) -> GameDesign:
    """Solve the HJI game (eq. 35) by the Taylor series and compile the law.

    Args:
        f: drift polynomial (n outputs, f(0) = 0); g: control columns; fields: disturbance
        fields (their ``column``); h: penalty output; r: control weight (scalar or (m, m));
        gamma: scalar or per-channel γ_j; degree: value-function degree (≥ 2).

    Raises:
        InfeasibleError: no stabilising solution for these γ_j (names them).
    """
    t0 = time.perf_counter()
    m = len(g)
    rr = np.atleast_2d(np.asarray(r, dtype=float))
    if rr.shape == (1, 1) and m > 1:
        rr = rr[0, 0] * np.eye(m)
    game = PolynomialGame.from_taylor(
        f=f,
        g=list(g),
        h=h,
        gw=[fl.column for fl in fields] if fields else None,
        r=rr,
        gamma=gamma if fields else None,
    )
    try:
        sol = solve_hji(game, degree=degree)
    except InfeasibleError as e:
        raise InfeasibleError(
            f"gamma={np.asarray(gamma).tolist()} for fields "
            f"{[fl.param.name for fl in fields]}: {e}; raise gamma (or the weight r)"
        ) from None
    law = PolynomialLaw.from_solution(sol)
    meta = dict(info or {})
    return GameDesign(sol, law, tuple(fields), time.perf_counter() - t0, meta)


def chain_drift(e: TaylorPoly, order: int, last_row: TaylorPoly | None) -> TaylorPoly:
    """Integrator chain of length ``order`` in the first variables of ``e``; the last row is
    ``last_row`` (or 0)."""
    rows: list[TaylorPoly | float] = [e[i + 1] for i in range(order - 1)]
    rows.append(last_row if last_row is not None else 0.0 * e[0])
    return stack(rows)


def _unit_column(n: int, row: int, degree: int) -> TaylorPoly:
    v = np.zeros(n)
    v[row] = 1.0
    return TaylorPoly.constant(v, n, degree)


def _penalty(
    e: TaylorPoly, q1: float, q2: float, q6: float, integral_index: int | None
) -> TaylorPoly:
    rows = [q1 * e[0], q2 * e[1]]
    if integral_index is not None:
        rows.append(q6 * e[integral_index])
    return stack(rows)


# ----------------------------------------------------------------------------------------------
# Settings


_LINEARIZATIONS = ("auto", "exact", "paper")
#: The coupled n-link design builds its fields to degree − this (see FLHinfController._design).
_COUPLED_FIELD_DROP = 2
_DRIFTS = ("f_L", "chain")


def _positive(setting: str, value: Any, *, allow_zero: bool = False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or not (value >= 0 if allow_zero else value > 0):
        want = "a number >= 0" if allow_zero else "a positive number"
        raise ParameterError(f"{setting}: expected {want}, got {value!r}")
    return float(value)


def _gamma(setting: str, value: Any) -> float | tuple[float, ...]:
    if isinstance(value, (list, tuple)):
        if not value:
            raise ParameterError(f"{setting}: expected a positive number or a list of them, got []")
        return tuple(_positive(f"{setting}[{i}]", v) for i, v in enumerate(value))
    return _positive(setting, value)


def _degree(setting: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 2 <= value <= 8:
        raise ParameterError(f"{setting}: expected an integer from 2 to 8, got {value!r}")
    return value


@dataclass(frozen=True)
class FLHinfSettings:
    """Settings of ``fl_hinf`` (defaults: see the module docstring and :data:`EVIDENCE`).

    Attributes:
        linearization: ``auto`` (default: ``paper`` for one link, ``exact`` for n links),
            ``paper`` (single link only) or ``exact``; see EVIDENCE.
        degree: degree of the value function (2: linear H∞ law; the law has degree − 1).
        gamma: attenuation γ, one for all channels or one per uncertain parameter.
        q1, q2: penalty weights on e and e' (h = [q1 e1, q2 e2, q6 e_I], eq. 32).
        q6: weight of the integral of e (0: no integral state).
        r: weight R on u (rad/s⁴ for the 4-chain).
        uncertain: list of uncertain parameters (names or {name, alpha, form}); None: the
            paper's a1N, a2N, a3N, b1N, b2N, b3N, w7, w8 (Table III α, Table IV fields).
        drift: ``f_L`` (keep f_L in A, eq. 46) or ``chain`` (cancel it: A a chain). One link
            only; with ``exact`` the flat chain's whole α(s) is cancelled and f_L(e) (the
            paper's coefficients) put back, so that A is the same as for ``paper``. For n links
            A is always the chain.
        coupled: (n > 1) one game on all links' stacked states instead of one per link.
        design_grid_deg: set-points are quantised to this grid for the design cache, deg.
        design_targets_deg: set-points to design for at construction (so that info() holds
            them); per link for n > 1 (a list of lists) or one list for n = 1.
        integral_limit: |e_I| clamp, rad s (anti-windup).
        integral_band_deg: e1 is integrated only while |e1| is below this, deg (anti-windup).
    """

    linearization: str = "auto"
    degree: int = 4
    gamma: Any = 20.0
    q1: float = 5.0
    q2: float = 1.0
    q6: float = 5.0
    r: float = 1e-3
    uncertain: Any = None
    drift: str = "f_L"
    coupled: bool = False
    design_grid_deg: float = 0.5
    design_targets_deg: Any = None
    integral_limit: float = 1.0
    integral_band_deg: float = 10.0

    def __post_init__(self) -> None:
        if self.linearization not in _LINEARIZATIONS:
            raise ParameterError(
                f"fl_hinf.linearization: expected one of {', '.join(_LINEARIZATIONS)}, got "
                f"{self.linearization!r}"
            )
        if self.drift not in _DRIFTS:
            raise ParameterError(
                f"fl_hinf.drift: expected one of {', '.join(_DRIFTS)}, got {self.drift!r}"
            )
        _degree("fl_hinf.degree", self.degree)
        object.__setattr__(self, "gamma", _gamma("fl_hinf.gamma", self.gamma))
        for name in ("q1", "q2", "q6"):
            _positive(f"fl_hinf.{name}", getattr(self, name), allow_zero=True)
        if self.q1 == 0 and self.q2 == 0 and self.q6 == 0:
            raise ParameterError(
                "fl_hinf.q1, q2, q6: expected at least one positive weight, got all 0"
            )
        _positive("fl_hinf.r", self.r)
        _positive("fl_hinf.design_grid_deg", self.design_grid_deg)
        _positive("fl_hinf.integral_limit", self.integral_limit)
        _positive("fl_hinf.integral_band_deg", self.integral_band_deg)
        if not isinstance(self.coupled, bool):
            raise ParameterError(f"fl_hinf.coupled: expected true or false, got {self.coupled!r}")
        if self.uncertain is not None:
            parse_uncertain(self.uncertain, allowed="chain", setting="fl_hinf.uncertain", n_links=7)
            object.__setattr__(self, "uncertain", tuple(self.uncertain))


@dataclass(frozen=True)
class NLHinfSettings:
    """Settings of ``nl_hinf`` (the comparator; same meaning as :class:`FLHinfSettings`).

    Attributes:
        degree, gamma, q1, q2, q6, r: as for ``fl_hinf`` (r weighs volts²).
        uncertain: physical parameters (names or {name, alpha, form}); None: every parameter
            with a Tables I–II tolerance (link.mass, link.com, link.inertia, motor.*, gravity).
        cancel_friction: add f2(θ')/G (measured θ') as feed-forward.
        design_grid_deg, design_targets_deg, integral_limit, integral_band_deg: as for
            ``fl_hinf``.
    """

    degree: int = 4
    gamma: Any = 20.0
    q1: float = 5.0
    q2: float = 1.0
    q6: float = 5.0
    r: float = 0.1
    uncertain: Any = None
    cancel_friction: bool = True
    design_grid_deg: float = 0.5
    design_targets_deg: Any = None
    integral_limit: float = 1.0
    integral_band_deg: float = 10.0

    def __post_init__(self) -> None:
        _degree("nl_hinf.degree", self.degree)
        object.__setattr__(self, "gamma", _gamma("nl_hinf.gamma", self.gamma))
        for name in ("q1", "q2", "q6"):
            _positive(f"nl_hinf.{name}", getattr(self, name), allow_zero=True)
        if self.q1 == 0 and self.q2 == 0 and self.q6 == 0:
            raise ParameterError(
                "nl_hinf.q1, q2, q6: expected at least one positive weight, got all 0"
            )
        _positive("nl_hinf.r", self.r)
        _positive("nl_hinf.design_grid_deg", self.design_grid_deg)
        _positive("nl_hinf.integral_limit", self.integral_limit)
        _positive("nl_hinf.integral_band_deg", self.integral_band_deg)
        if not isinstance(self.cancel_friction, bool):
            raise ParameterError(
                f"nl_hinf.cancel_friction: expected true or false, got {self.cancel_friction!r}"
            )
        if self.uncertain is not None:
            parse_uncertain(self.uncertain, allowed="plant", setting="nl_hinf.uncertain", n_links=1)
            object.__setattr__(self, "uncertain", tuple(self.uncertain))


def _settings(cls: type, settings: Any) -> Any:
    if isinstance(settings, cls):
        return settings
    return cls(**dict(settings))


def _targets(value: Any, n: int, setting: str) -> list[np.ndarray]:
    if value is None:
        return []
    out = []
    for t in value:
        arr = np.atleast_1d(np.asarray(t, dtype=float))
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise ParameterError(f"{setting}: expected {n} angle(s) (deg) per target, got {t!r}")
        out.append(np.radians(arr))
    return out


def _check_gamma_length(
    setting: str, gamma: float | tuple[float, ...], uncertain: Sequence[UncertainParameter]
) -> None:
    if isinstance(gamma, tuple) and len(gamma) != len(uncertain):
        raise ParameterError(
            f"{setting}: expected one number or one per uncertain parameter "
            f"({len(uncertain)}: {', '.join(u.name for u in uncertain)}), got {len(gamma)} values"
        )


class _Integrator:
    """e_I = ∫ e1 dt (rectangle rule at the control rate), clamped to ±limit, per row.

    Conditional integration (anti-windup): e1 is integrated only while |e1| < band, so that the
    large errors of a step's transient do not wind the state up.
    """

    def __init__(self, n: int, dt: float, limit: float, band: float = math.inf) -> None:
        self.n, self.dt, self.limit, self.band = n, dt, limit, band
        self.reset_batch(1)

    def reset_batch(self, nsim: int) -> None:
        self.value = np.zeros((nsim, self.n))
        self._t: float | None = None

    def update(self, t: float, e1: np.ndarray) -> np.ndarray:
        """Advance to time t with the rows' errors e1 (nsim, n); the integrals (nsim, n)."""
        if self._t is not None:
            dt = t - self._t if t > self._t else 0.0
            inside = np.abs(e1) < self.band
            # np.clip's values, without its Python-level overhead.
            self.value = np.minimum(
                np.maximum(self.value + dt * e1 * inside, -self.limit), self.limit
            )
        self._t = t
        return self.value


def _link_keys(grid: float) -> Any:
    """Design keys of set-points q_d (nsim, n): their indices on a grid of ``grid`` rad."""

    def keys(q_d: np.ndarray) -> np.ndarray:
        return np.rint(q_d / grid)

    return keys


def _stacked(rows: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Σ_j rows[:, j] v[j] per row, (m,), summed in the same order for any number of rows
    (a stack of one-row products on a C-ordered array)."""
    return (np.ascontiguousarray(rows)[:, None, :] @ v)[:, 0]


# ----------------------------------------------------------------------------------------------
# fl_hinf


class FLHinfController(BatchControllerBase):
    """Feedback linearization + Taylor-series nonlinear H∞ (the paper's proposal).

    Args:
        nominal: the controller's model parameters.
        settings: :class:`FLHinfSettings` or a mapping of its fields.
        control_dt: control period, s (the integral state's step).

    Raises:
        ParameterError: bad settings (``paper`` with n > 1, a chain coefficient for n > 1, ...).
        InfeasibleError: (when designing) no stabilising solution for the γ given.

    Batch evaluation: the linearization and the integral state are per row; rows are grouped
    by the design cell of their set-point, and the cells' laws run on all rows at once
    (:class:`RowLaws`).
    """

    def __init__(self, nominal: RobotParams, settings: Any, control_dt: float) -> None:
        from fjr_mj.controllers.fl import FLController

        s = _settings(FLHinfSettings, settings)
        self.settings = s
        self.params = nominal
        self.control_dt = float(control_dt)
        self.n = nominal.n_links
        self.linearization = s.linearization
        if self.linearization == "auto":
            self.linearization = "paper" if self.n == 1 else "exact"
        if self.linearization == "paper" and self.n != 1:
            raise ParameterError(
                f"fl_hinf.linearization 'paper': the paper's 4-chain is derived for one link, got "
                f"{self.n} links; use 'exact'"
            )
        self.uncertain = parse_uncertain(
            s.uncertain
            if s.uncertain is not None or self.n == 1
            else ("link.mass", "motor.inertia"),
            allowed="chain",
            setting="fl_hinf.uncertain",
            n_links=self.n,
        )
        if self.n > 1:
            bad = [u.name for u in self.uncertain if u.kind != "physical"]
            if bad:
                raise ParameterError(
                    f"fl_hinf.uncertain: {bad} are coefficients of the single-link chain; for "
                    f"{self.n} links give physical names such as 'link.mass'"
                )
        _check_gamma_length("fl_hinf.gamma", s.gamma, self.uncertain)
        # The linearization itself is the fl controller's (composition).
        self._fl = FLController(nominal, {"linearization": self.linearization}, control_dt)
        self.order = self._fl.order
        self.integral = s.q6 > 0
        self.n_state = self.order + (1 if self.integral else 0)
        self._single = SingleLinkFJR.from_params(nominal) if self.n == 1 else None
        self._drift = s.drift if self.n == 1 else "chain"
        self._fL: np.ndarray | None = None
        if self._drift == "f_L" and self._single is not None:
            c = self._single.paper_coefficients()
            self._fL = np.array([-c.a3N, -c.a2N, -c.a1N])  # f_L = -a3N x2 - a2N x3 - a1N x4
        self._designs: dict[tuple[int, ...], list[GameDesign]] = {}
        self._integ = _Integrator(
            self.n, self.control_dt, s.integral_limit, math.radians(s.integral_band_deg)
        )
        for tgt in _targets(s.design_targets_deg, self.n, "fl_hinf.design_targets_deg"):
            self.design_for(tgt)
        self.reset()

    # -- design -------------------------------------------------------------------------------
    def _key(self, q_d: np.ndarray) -> tuple[int, ...]:
        grid = math.radians(self.settings.design_grid_deg)
        return tuple(int(round(float(v) / grid)) for v in q_d)

    def design_for(self, q_d: np.ndarray) -> list[GameDesign]:
        """The design(s) for set-point q_d (rad, (n,)): one per link, or one coupled; cached."""
        key = self._key(np.atleast_1d(q_d))
        if key not in self._designs:
            grid = math.radians(self.settings.design_grid_deg)
            qk = np.array(key, dtype=float) * grid
            self._designs[key] = self._design(qk)
        return self._designs[key]

    def _single_design(self, q_d: float) -> GameDesign:
        s = self.settings
        m = self._single
        assert m is not None
        deg = s.degree
        n = self.n_state
        e = variables(n, deg)
        c = m.paper_coefficients()
        x = [e[0] + q_d, e[1], e[2], e[3]]
        keep = self._drift == "f_L"
        last = -c.a1N * e[3] - c.a2N * e[2] - c.a3N * e[1] if keep else None
        f = chain_drift(e, 4, last)
        if self.integral:
            f = _with_integral(f, 4)
        # Voltage applied at u = 0 (for the Δg V term of g / physical uncertainties).
        v0 = (-1.0 / c.g) * chain_rhs(c, x, linear=not keep)
        if self._fl.form == "flat":
            # Exact chain: physical fields from the flat output's own series (eq. 31 at the
            # same chain state z); chain coefficients / w7, w8 keep the paper's fields.
            fields = flat_chain_fields(
                m, self.uncertain, q_d=q_d, n_state=n, degree=deg, kept_drift=last,
                params=self.params, voltage=v0,
            )  # fmt: skip
        else:
            fields = chain_fields(
                m, self.uncertain, q_d=q_d, n_state=n, degree=deg, voltage=v0, params=self.params
            )
        h = _penalty(e, s.q1, s.q2, s.q6, 4 if self.integral else None)
        info = {
            "q_d_deg": math.degrees(q_d),
            "drift": self._drift,
            "fields_model": self._fields_model(),
        }
        return design_game(
            f, [_unit_column(n, 3, deg)], fields, h, r=s.r, gamma=s.gamma, degree=deg, info=info
        )

    def _fields_model(self) -> str:
        """How the disturbance fields are built (for info())."""
        if self.n > 1:
            return "exact series of the n-link chain in the output jet (M⁻¹ as a power series)"
        if self._fl.form != "flat":
            return "paper chain eq. 43 (exact Taylor series about q_d)"
        phys = any(u.kind == "physical" for u in self.uncertain)
        other = any(u.kind != "physical" for u in self.uncertain)
        exact = "physical names: exact series of the flat chain (Φ⁻¹ composed)"
        paper = "chain coefficients/w7/w8: paper chain fields on the flat error jet" + (
            " (exact, D = 0)" if self._single is not None and self._single.damping == 0.0
            else " (approximate, D > 0)"
        )  # fmt: skip
        return "; ".join(([exact] if phys else []) + ([paper] if other else []))

    def _chain_fields_n(
        self, q_d: np.ndarray
    ) -> list[list[tuple[UncertainParameter, float, np.ndarray]]]:
        """n links: per link i and parameter (u, d0, dd), d_j(e) ≈ d0 + Σ_kl dd[k, l] e[k, link l].

        The decoupled design keeps only the link's own column dd[:, i]; the coupled one all.

        d(y) = α_P(s_P(y)) + β_P(s_P(y)) V0(y) − α0(s0(y)) − β0(s0(y)) V0(y) (eq. 31 on the chain:
        the same true jet y; s_P(y) the state with that jet under the perturbed model; V0 the
        nominal voltage at v = 0) at the set-point, and its derivative along the link's own jet
        coordinates, by central differences on the ChainJets of the perturbed nominal models.
        Affine only, and no longer used by the designs (they take the exact series of
        :func:`~fjr_mj.controllers.uncertainty.chain_n_fields`): kept as the independent
        MuJoCo-based reference the tests check the series against.
        """
        d_of = self._chain_field_values(q_d)
        r = self.order
        n = self.n
        y0 = np.zeros((r, n))
        y0[0] = q_d
        d0 = d_of(y0)
        hstep = 1e-4
        # grads[j, i, k, l] = d d_{j, link i} / d y[k, link l] (central differences).
        grads = np.zeros((len(self.uncertain), n, r, n))
        for l_ in range(n):
            for k in range(r):
                yp, ym = y0.copy(), y0.copy()
                yp[k, l_] += hstep
                ym[k, l_] -= hstep
                grads[:, :, k, l_] = (d_of(yp) - d_of(ym)) / (2 * hstep)
        return [
            [(u, float(d0[j, i]), grads[j, i]) for j, u in enumerate(self.uncertain)]
            for i in range(n)
        ]

    def _chain_field_values(self, q_d: np.ndarray) -> Any:
        """n links: y ↦ d (p, n), eq. 31 on the chain evaluated numerically at the jet y (r, n).

        The reference for the exact series (the finite-difference model of
        :meth:`_chain_fields_n`): ChainJets of the perturbed nominal models, Newton for the state.
        """
        from fjr_mj.controllers.feedback_linearization import ChainJet
        from fjr_mj.simulator import static_equilibrium

        jets = [self._fl.chain_jet] + [
            ChainJet(perturb_params(self.params, u, 1.0)) for u in self.uncertain
        ]
        r = self.order
        n = self.n
        th_d = static_equilibrium(self.params, q_d)

        def state_of(y: np.ndarray, jet: Any) -> tuple[np.ndarray, ...]:
            # The physical state whose jet under ``jet``'s model is y (rows q, q', q'', q'''):
            # Newton on (θ, θ') with q, q' given; for r = 3, θ' = 0 (the zero dynamics' state).
            q, dq = y[0], y[1]

            def resid(th: np.ndarray, dth: np.ndarray) -> np.ndarray:
                ev = jet.evaluate(q, dq, th, dth)
                second = ev.jet[3] - y[3] if r == 4 else dth
                return np.concatenate([ev.jet[2] - y[2], second])

            th, dth = th_d.copy(), np.zeros(n)
            for _ in range(30):
                res = resid(th, dth)
                if np.max(np.abs(res)) < 1e-11:
                    break
                jac = np.zeros((2 * n, 2 * n))
                hstep = 1e-6
                for k in range(2 * n):
                    th2, dth2 = th.copy(), dth.copy()
                    (th2 if k < n else dth2)[k % n] += hstep
                    jac[:, k] = (resid(th2, dth2) - res) / hstep
                step = np.linalg.solve(jac, res)
                th, dth = th - step[:n], dth - step[n:]
            return q, dq, th, dth

        def d_of(y: np.ndarray) -> np.ndarray:
            # Eq. 31 on the chain: the last row with P_j minus the nominal one at the same chain
            # state y (the true jet), with the nominal voltage at u = 0, V0 = -β0⁻¹ α0.
            ev0 = jets[0].evaluate(*state_of(y, jets[0]))
            v0 = np.linalg.solve(ev0.beta, -ev0.alpha)
            out = []
            for jt in jets[1:]:
                ev = jt.evaluate(*state_of(y, jt))
                out.append(ev.alpha + ev.beta @ v0 - ev0.alpha - ev0.beta @ v0)
            return np.array(out)  # (p, n)

        return d_of

    def _design(self, q_d: np.ndarray) -> list[GameDesign]:
        if self.n == 1:
            return [self._single_design(float(q_d[0]))]
        s = self.settings
        deg = s.degree
        r, ns = self.order, self.n_state
        if not s.coupled:
            out = []
            for i in range(self.n):
                e = variables(ns, deg)
                f = chain_drift(e, r, None)
                if self.integral:
                    f = _with_integral(f, r)
                # Exact series of the chain in link i's own jet (the other links held at 0).
                index = [[k if l_ == i else None for l_ in range(self.n)] for k in range(r)]
                polys = chain_n_fields(
                    self.params, self.uncertain, q_d=q_d, order=r, index=index, n_vars=ns,
                    degree=deg,
                )  # fmt: skip
                fields = []
                for u, d in zip(self.uncertain, polys, strict=True):
                    rows: list[TaylorPoly | float] = [0.0] * ns
                    rows[r - 1] = d[i]
                    fields.append(DisturbanceField(u, stack(rows), r - 1))
                h = _penalty(e, s.q1, s.q2, s.q6, r if self.integral else None)
                info = {
                    "link": i + 1,
                    "q_d_deg": math.degrees(float(q_d[i])),
                    "fields_model": self._fields_model(),
                }
                out.append(
                    design_game(
                        f,
                        [_unit_column(ns, r - 1, deg)],
                        fields,
                        h,
                        r=s.r,
                        gamma=s.gamma,
                        degree=deg,
                        info=info,
                    )
                )
            return out
        # coupled: stacked states [link1 (ns) | link2 (ns) | ...]
        N = ns * self.n
        e = variables(N, deg)
        rows_f: list[TaylorPoly | float] = []
        for i in range(self.n):
            o = i * ns
            rows_f += [e[o + k + 1] for k in range(r - 1)] + [0.0 * e[0]]
            if self.integral:
                rows_f.append(e[o])
        f = stack(rows_f)
        index = [[l_ * ns + k for l_ in range(self.n)] for k in range(r)]
        # The HJI to degree d sees a field only to degree d − 2 (in V_x g gᵀ V_xᵀ both V_x have
        # degree ≥ 1): building the series no higher keeps 28 states fast (7 links: 16 s at
        # degree 4 against 0.15 s at 2) and changes no coefficient of V or of the law.
        polys = chain_n_fields(
            self.params, self.uncertain, q_d=q_d, order=r, index=index, n_vars=N,
            degree=max(deg - _COUPLED_FIELD_DROP, 1),
        )  # fmt: skip
        fields = []
        for i in range(self.n):
            o = i * ns
            for u, dj in zip(self.uncertain, polys, strict=True):
                d = dj[i]
                rows2: list[TaylorPoly | float] = [0.0] * N
                rows2[o + r - 1] = d
                name = UncertainParameter(f"{u.name}@link{i + 1}", u.alpha, u.form)
                fields.append(DisturbanceField(name, stack(rows2), o + r - 1))
        hrows = []
        for i in range(self.n):
            o = i * ns
            hrows += [s.q1 * e[o], s.q2 * e[o + 1]]
            if self.integral:
                hrows.append(s.q6 * e[o + r])
        g = [_unit_column(N, i * ns + r - 1, deg) for i in range(self.n)]
        gam = s.gamma
        if isinstance(gam, tuple):
            gam = tuple(gam) * self.n
        info = {
            "coupled": True,
            "q_d_deg": np.degrees(q_d).tolist(),
            "fields_model": self._fields_model(),
        }
        return [design_game(f, g, fields, stack(hrows), r=s.r, gamma=gam, degree=deg, info=info)]

    # -- protocol -----------------------------------------------------------------------------
    def _reset_rows(self) -> None:
        self._fl.reset_batch(self.nsim)
        self._integ.reset_batch(self.nsim)
        self._groups = RowGroups(_link_keys(math.radians(self.settings.design_grid_deg)))
        # Per law (one per link, or the coupled one) the rows' laws, refreshed on new cells.
        self._row_laws: list[RowLaws] = []

    def info(self) -> dict[str, Any]:
        s = self.settings
        return {
            "type": "fl_hinf",
            "linearization": self.linearization,
            "form": self._fl.form,
            "relative_degree": self.order,
            "degree": s.degree,
            "gamma": list(s.gamma) if isinstance(s.gamma, tuple) else s.gamma,
            "weights": {"q1": s.q1, "q2": s.q2, "q6": s.q6, "r": s.r},
            "integral_state": self.integral,
            "drift": self._drift,
            "coupled": s.coupled and self.n > 1,
            "uncertain": [u.to_meta() for u in self.uncertain],
            "fields_model": self._fields_model(),
            "default_note": (
                "one link: 'paper' linearization with f_L kept in A (eq. 46) meets the 5 s claim "
                "on paper_sec6; cancelling f_L too (drift 'chain') does not (see evidence)"
            ),
            "designs": [d.to_meta() for ds in list(self._designs.values())[:6] for d in ds],
        }

    def _batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        fl = self._fl
        jet, alpha, beta = fl.linearize_batch(meas)  # (m, r, n), (m, n), (m, n, n)
        yd = fl.desired_jet_batch(ref, meas.t)  # (m, r + 1, n)
        r = self.order
        err = jet - yd[:, :r]  # (m, r, n)
        if self._groups.update(ref.q):
            groups = [(rows, self.design_for(ref.q[row])) for row, rows in self._groups.groups]
            self._row_laws = [
                RowLaws([(rows, designs[j].law) for rows, designs in groups], self.nsim)
                for j in range(len(groups[0][1]))
            ]
        # Per link the game's state [e, e', ..., e^(r-1) (, e_I)]: (m, n_state, n).
        if self.integral:
            e_int = self._integ.update(meas.t, err[:, 0])
            states = np.concatenate((err, e_int[:, None, :]), axis=1)
        else:
            states = err
        laws = self._row_laws
        if self.n > 1 and self.settings.coupled:
            # One game on the stacked states [link 1 | link 2 | ...].
            u = laws[0](states.transpose(0, 2, 1).reshape(states.shape[0], -1))
        elif self.n == 1:
            u = laws[0](states[:, :, 0])
        else:
            u = np.concatenate([law(states[:, :, i]) for i, law in enumerate(laws)], axis=1)
        v = u + yd[:, r]
        if self.n == 1:
            if self._fL is not None:  # f_L(e) stays in the loop (eq. 46)
                v += _stacked(states[:, 1:4, 0], self._fL)[:, None]
            return (v - alpha) / beta[:, 0]
        return _solve(beta, v - alpha)


# ----------------------------------------------------------------------------------------------
# nl_hinf


class NLHinfController(BatchControllerBase):
    """Taylor-series nonlinear H∞ on the nonlinear single-link plant (the paper's comparator).

    Args:
        nominal: the controller's model parameters (one link).
        settings: :class:`NLHinfSettings` or a mapping of its fields.
        control_dt: control period, s.

    Raises:
        ParameterError: n ≠ 1 or bad settings. InfeasibleError: no stabilising design.

    Batch evaluation: per row the error state, integral and the set-point's equilibrium
    (θ_d, V_hold); rows are grouped by design cell, the cells' laws run on all rows at once
    (:class:`RowLaws`).
    """

    def __init__(self, nominal: RobotParams, settings: Any, control_dt: float) -> None:
        s = _settings(NLHinfSettings, settings)
        if nominal.n_links != 1:
            raise ParameterError(
                f"nl_hinf: the comparator is built for one link (paper §6.1), got {nominal.n_links}"
            )
        self.settings = s
        self.params = nominal
        self.control_dt = float(control_dt)
        self.n = 1
        self.model = SingleLinkFJR.from_params(nominal)
        self.uncertain = parse_uncertain(s.uncertain, allowed="plant", setting="nl_hinf.uncertain")
        _check_gamma_length("nl_hinf.gamma", s.gamma, self.uncertain)
        self.integral = s.q6 > 0
        self.n_state = 4 + (1 if self.integral else 0)
        self._designs: dict[int, GameDesign] = {}
        self._integ = _Integrator(
            1, self.control_dt, s.integral_limit, math.radians(s.integral_band_deg)
        )
        for tgt in _targets(s.design_targets_deg, 1, "nl_hinf.design_targets_deg"):
            self.design_for(float(tgt[0]))
        self.reset()

    def _key(self, q_d: float) -> int:
        return int(round(q_d / math.radians(self.settings.design_grid_deg)))

    def design_for(self, q_d: float) -> GameDesign:
        """The design for set-point q_d (rad), cached on the grid."""
        key = self._key(q_d)
        if key not in self._designs:
            qk = key * math.radians(self.settings.design_grid_deg)
            self._designs[key] = self._design(qk)
        return self._designs[key]

    def _design(self, q_d: float) -> GameDesign:
        s, m = self.settings, self.model
        deg, n = s.degree, self.n_state
        e = variables(n, deg)
        th_d, v_hold = m.static_theta(q_d), m.holding_voltage(q_d)
        f = plant_rhs(m, e, q_d=q_d, theta_d=th_d, v=v_hold)
        if self.integral:
            f = _with_integral(f, 4)
        # f(0) = 0 up to round-off of sin(q_d): zero the constant term exactly.
        f.coef[:, 0] = 0.0
        gcol = _unit_column(n, 3, deg) * (m.gain / m.motor_inertia)
        fields = plant_fields(self.params, self.uncertain, q_d=q_d, n_state=n, degree=deg)
        h = _penalty(e, s.q1, s.q2, s.q6, 4 if self.integral else None)
        info = {"q_d_deg": math.degrees(q_d), "theta_d": th_d, "v_hold": v_hold}
        return design_game(f, [gcol], fields, h, r=s.r, gamma=s.gamma, degree=deg, info=info)

    def _reset_rows(self) -> None:
        self._integ.reset_batch(self.nsim)
        self._groups = RowGroups(_link_keys(math.radians(self.settings.design_grid_deg)))
        self._row_laws: RowLaws | None = None
        self._theta_d = np.zeros(self.nsim)
        self._v_hold = np.zeros(self.nsim)

    def info(self) -> dict[str, Any]:
        s = self.settings
        return {
            "type": "nl_hinf",
            "degree": s.degree,
            "gamma": list(s.gamma) if isinstance(s.gamma, tuple) else s.gamma,
            "weights": {"q1": s.q1, "q2": s.q2, "q6": s.q6, "r": s.r},
            "integral_state": self.integral,
            "cancel_friction": s.cancel_friction,
            "uncertain": [u.to_meta() for u in self.uncertain],
            "designs": [d.to_meta() for d in list(self._designs.values())[:6]],
        }

    def _batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        m = self.model
        q_d = ref.q[:, 0]
        if self._groups.update(ref.q):
            self._row_laws = RowLaws(
                [(rows, self.design_for(float(q_d[row])).law) for row, rows in self._groups.groups],
                self.nsim,
            )
        if self._groups.q_changed:
            # The design is expanded about the grid point; the equilibrium (θ_d, V_hold) and
            # the error are the actual set-point's, so the loop settles on q_d itself.
            self._theta_d = m.static_theta(q_d)
            self._v_hold = m.holding_voltage(q_d)
        e = np.empty((q_d.shape[0], self.n_state))
        e[:, 0] = meas.q[:, 0] - q_d
        e[:, 1] = meas.dq[:, 0]
        e[:, 2] = meas.theta[:, 0] - self._theta_d
        e[:, 3] = meas.dtheta[:, 0]
        if self.integral:
            e[:, 4] = self._integ.update(meas.t, e[:, :1])[:, 0]
        assert self._row_laws is not None
        v = self._v_hold + self._row_laws(e)[:, 0]
        if self.settings.cancel_friction:
            v += f2_friction(meas.dtheta[:, 0], *m.friction) / m.gain
        return v[:, None]

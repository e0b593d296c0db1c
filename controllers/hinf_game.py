"""The Taylor-series H∞ games shared by ``fl_hinf`` and ``nl_hinf``: design and compiled laws.

A game (eq. 27–35) is a polynomial drift f, control columns g, disturbance fields g_j
(:mod:`fjr_mj.controllers.uncertainty`), a penalty h = [q1 e1, q2 e2, q6 e_I] (eq. 32) and the
weights R, γ_j. :func:`design_game` solves its HJI by the Taylor series
(:func:`~fjr_mj.controllers.hji.solve_hji`) and compiles the control law into a
:class:`PolynomialLaw` (monomial coefficients, evaluated at many points at once).
:class:`GameSettings` holds the settings both laws share. Maths: docs/design.md, section
'H∞ and the Taylor-series HJI'.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from fjr_mj.controllers.hji import HJISolution, PolynomialGame, solve_hji
from fjr_mj.controllers.integral import INTEGRAL_MODES
from fjr_mj.controllers.polynomial import TaylorPoly, stack, variables
from fjr_mj.controllers.riccati import gamma_min
from fjr_mj.controllers.uncertainty import DisturbanceField, UncertainParameter
from fjr_mj.errors import InfeasibleError, ParameterError
from fjr_mj.numbers import finite, finite_tuple

__all__ = [
    "PolynomialLaw",
    "RowLaws",
    "GameDesign",
    "GameSettings",
    "design_game",
    "chain_drift",
    "as_settings",
    "check_gamma_length",
    "design_targets_rad",
    "game_penalty",
    "rowwise_dot",
    "set_point_keys",
    "unit_column",
    "with_integral_row",
]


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


def with_integral_row(f: TaylorPoly, n_core: int) -> TaylorPoly:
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


def unit_column(n: int, row: int, degree: int) -> TaylorPoly:
    """The constant column e_row of an ``n``-variable game (a control or disturbance input).

    Held at truncation degree 0 whatever ``degree``: a constant has no higher terms, and a
    degree-``degree`` copy would cost ``n C(n+degree, degree)`` zeros (300 MB at 28 states,
    degree 6)."""
    v = np.zeros(n)
    v[row] = 1.0
    return TaylorPoly.constant(v, n, 0)


def game_penalty(
    e: TaylorPoly, q1: float, q2: float, q6: float, integral_index: int | None
) -> TaylorPoly:
    """The penalty output h = [q1 e1, q2 e2, q6 e_I] (eq. 32; no e_I row without integral)."""
    rows = [q1 * e[0], q2 * e[1]]
    if integral_index is not None:
        rows.append(q6 * e[integral_index])
    return stack(rows)


# ----------------------------------------------------------------------------------------------
# Helpers


def _gamma(setting: str, value: Any) -> float | tuple[float, ...]:
    if isinstance(value, (list, tuple)):
        return finite_tuple(setting, value, positive=True)
    return finite(setting, value, positive=True)


def _degree(setting: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 2 <= value <= 8:
        raise ParameterError(f"{setting}: expected an integer from 2 to 8, got {value!r}")
    return value


def as_settings(cls: type, settings: Any) -> Any:
    """``settings`` if it is a ``cls`` already, else ``cls(**settings)`` (validated)."""
    if isinstance(settings, cls):
        return settings
    return cls(**dict(settings))


def design_targets_rad(value: Any, n: int, setting: str) -> list[np.ndarray]:
    """The ``design_targets_deg`` setting as set-points in rad, ``n`` angles each ([] for None)."""
    if value is None:
        return []
    out = []
    for t in value:
        arr = np.atleast_1d(np.asarray(t, dtype=float))
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise ParameterError(f"{setting}: expected {n} angle(s) (deg) per target, got {t!r}")
        out.append(np.radians(arr))
    return out


def check_gamma_length(
    setting: str, gamma: float | tuple[float, ...], uncertain: Sequence[UncertainParameter]
) -> None:
    """ParameterError unless γ is one number or one per uncertain parameter."""
    if isinstance(gamma, tuple) and len(gamma) != len(uncertain):
        raise ParameterError(
            f"{setting}: expected one number or one per uncertain parameter "
            f"({len(uncertain)}: {', '.join(u.name for u in uncertain)}), got {len(gamma)} values"
        )


def set_point_keys(grid: float) -> Any:
    """Design keys of set-points q_d (nsim, n): their indices on a grid of ``grid`` rad."""

    def keys(q_d: np.ndarray) -> np.ndarray:
        return np.rint(q_d / grid)

    return keys


def rowwise_dot(rows: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Σ_j rows[:, j] v[j] per row, (m,), summed in the same order for any number of rows
    (a stack of one-row products on a C-ordered array)."""
    return (np.ascontiguousarray(rows)[:, None, :] @ v)[:, 0]


# ----------------------------------------------------------------------------------------------


# ----------------------------------------------------------------------------------------------
# Settings shared by the laws


@dataclass(frozen=True)
class GameSettings:
    """Settings shared by ``fl_hinf`` and ``nl_hinf`` (each adds its own).

    Attributes:
        degree: degree of the value function (2: the linear H∞ law; the law has degree − 1).
        gamma: attenuation γ, one for all channels or one per uncertain parameter. Default 20, from
            the γ study (docs/design.md, section 'γ: what the H∞ layer adds'): for ``fl_hinf`` the
            largest γ at which the degree-4 law still brings every mass and stiffness case of the
            study within 0.5° by 30 s (γ = 30: 0.84°), at the least voltage of those that do (213 V
            at 180°; γ = 10: 609 V; below 5 the degree-4 terms command kilovolts). Its linear part
            is then LQR's to 1e-4, but the degree-4 terms still change a 180° step by 4.3° (they
            vanish as 1/γ²: 0.16° at γ = 100). For ``nl_hinf`` γ = 5–20 are equivalent.
        q1, q2: penalty weights on e and e' (h = [q1 e1, q2 e2, q6 e_I], eq. 32).
        q6: weight of the integral state e_I (0: no integral state). Default 5: with ``integral:
            model`` it meets the settling, residual and nominal overshoot targets at the effort of
            the paper's weights; q6 = 20 is needed for ≤ 10 % overshoot on the perturbed steps too,
            at 1335 V (the trade-off in docs/design.md, section 'Integral action').
        r: weight R on the input.
        uncertain: the uncertain parameters (names or {name, alpha, form}); None: the law's
            default set.
        design_grid_deg: set-points are quantised to this grid for the design cache, deg.
        design_targets_deg: set-points to design for at construction (so that info() holds
            them).
        integral: what e_I integrates: ``model`` (the link error the nominal closed loop does
            not predict), ``error`` (the link error) or ``band`` (the link error while it is
            below ``integral_band_deg``); see :mod:`fjr_mj.controllers.integral`.
        integral_limit: |e_I| bound, rad s (anti-windup; with the defaults the mass and
            stiffness cases of the integrator study need at most 0.67).
        integral_band_deg: (``integral: band`` only) the band, deg.
    """

    degree: int = 4
    gamma: Any = 20.0
    q1: float = 5.0
    q2: float = 1.0
    q6: float = 5.0
    r: float = 1e-3
    uncertain: Any = None
    design_grid_deg: float = 0.5
    design_targets_deg: Any = None
    integral: str = "model"
    integral_limit: float = 1.0
    integral_band_deg: float = 10.0

    #: The law's name in error messages.
    law: ClassVar[str] = "game"

    def __post_init__(self) -> None:
        name = self.law
        _degree(f"{name}.degree", self.degree)
        object.__setattr__(self, "gamma", _gamma(f"{name}.gamma", self.gamma))
        for key in ("q1", "q2", "q6"):
            finite(f"{name}.{key}", getattr(self, key), nonneg=True)
        if self.q1 == 0 and self.q2 == 0 and self.q6 == 0:
            raise ParameterError(
                f"{name}.q1, q2, q6: expected at least one positive weight, got all 0"
            )
        finite(f"{name}.r", self.r, positive=True)
        finite(f"{name}.design_grid_deg", self.design_grid_deg, positive=True)
        if self.integral not in INTEGRAL_MODES:
            raise ParameterError(
                f"{name}.integral: expected one of {', '.join(INTEGRAL_MODES)}, got "
                f"{self.integral!r}"
            )
        finite(f"{name}.integral_limit", self.integral_limit, positive=True)
        finite(f"{name}.integral_band_deg", self.integral_band_deg, positive=True)

    def weights_meta(self) -> dict[str, Any]:
        """The game's weights and integral settings, JSON-ready (for info())."""
        return {
            "gamma": list(self.gamma) if isinstance(self.gamma, tuple) else self.gamma,
            "weights": {"q1": self.q1, "q2": self.q2, "q6": self.q6, "r": self.r},
            "integral": {
                "mode": self.integral if self.q6 > 0 else None,
                "limit": self.integral_limit,
                **({"band_deg": self.integral_band_deg} if self.integral == "band" else {}),
            },
        }

"""Taylor-series solution of the nonlinear H-infinity HJI equation (Al'brekht / Huang-Lin).

:class:`PolynomialGame` is an input-affine polynomial game x' = f(x) + g(x) u + gw(x) w,
z = [h(x); l u]; :func:`solve_hji` expands its value function V = 1/2 x^T P x + sum_k V_k(x)
degree by degree (the game Riccati equation of :mod:`.riccati` for degree 2, then one linear
Kronecker-sum equation per degree, :func:`kron_sum_solve`, by N-way Bartels-Stewart in one
complex Schur basis, never forming an ``n**k x n**k`` matrix) and returns an
:class:`HJISolution` (value, control, worst disturbance, residual, monomials). The equations
and the recursion: docs/design.md, section 'The Taylor-series solver'.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import scipy.linalg as sla
from scipy.linalg.lapack import ztrsyl

from fjr_mj.controllers.polynomial import (
    TaylorPoly,
    kron_eval,
    kron_to_monomials,
    monomial_exponents,
    symmetrize,
)
from fjr_mj.controllers.riccati import HinfCareResult, gamma_vector, hinf_care
from fjr_mj.errors import FjrError

__all__ = [
    "PolynomialGame",
    "HJISolution",
    "solve_hji",
    "kron_sum_solve",
    "kron_sum_matrix",
]


# --------------------------------------------------------------------------------------
# The game
# --------------------------------------------------------------------------------------


def _input_width(x: object, name: str, n: int) -> int:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1 and n == 1:
        return a.size
    if a.ndim == 1 and a.size == n:
        return 1
    if a.ndim != 2 or a.shape[0] != n or a.shape[1] < 1:
        raise FjrError(f"{name} must have shape ({n}, inputs), got {a.shape}")
    return a.shape[1]


def _arr(x: object, name: str, shape: tuple[int, int]) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1 and a.size == shape[0] * shape[1]:
        a = a.reshape(shape)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise FjrError(f"{name} must be a finite array of shape {shape}, got {np.shape(x)}")
    return a


@dataclass(frozen=True, eq=False)
class PolynomialGame:
    """A polynomial input-affine H-infinity game (or, with ``gw=None``, an optimal-control problem).

    Conventions (Kronecker powers ``x^[k]``, first factor slowest; the input is the
    fastest index of ``x^[k] (x) u``):

    * ``f = [A, F2, F3, ...]``: ``f(x) = A x + F2 x^[2] + ...``, ``F_k`` of shape ``(n, n**k)``.
    * ``g = [B, G1, G2, ...]``: ``g(x) u = B u + G1 (x (x) u) + ...``,
      ``G_k`` of shape ``(n, n**k m)``.
    * ``gw = [Bw, Gw1, ...]``: disturbance input, same convention, ``q`` channels (or ``None``).
    * ``h = [C, H2, ...]``: ``h(x) = C x + H2 x^[2] + ...``, ``H_k`` of shape ``(p, n**k)``.
    * ``r``: ``(m, m)`` control weight; ``gamma``: float or ``(q,)`` per-channel levels.

    Lists may stop early (missing terms are zero).

    Raises:
        FjrError: on inconsistent shapes, non-positive gamma or a non-positive-definite ``r``.
    """

    f: Sequence[np.ndarray]
    g: Sequence[np.ndarray]
    h: Sequence[np.ndarray]
    gw: Sequence[np.ndarray] | None = None
    r: np.ndarray | None = None
    gamma: float | np.ndarray | None = None
    n: int = field(init=False)
    m: int = field(init=False)
    q: int = field(init=False)
    p: int = field(init=False)
    gammas: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        if len(self.f) < 1 or len(self.g) < 1 or len(self.h) < 1:
            raise FjrError("f, g and h need at least their linear terms A, B and C")
        A = np.atleast_2d(np.asarray(self.f[0], dtype=float))
        n = A.shape[0]
        f = tuple(_arr(F, f"f[{k}]", (n, n ** (k + 1))) for k, F in enumerate(self.f))
        m = _input_width(self.g[0], "g[0]", n)
        g = tuple(_arr(G, f"g[{k}]", (n, n**k * m)) for k, G in enumerate(self.g))
        C = np.atleast_2d(np.asarray(self.h[0], dtype=float))
        p = C.shape[0]
        h = tuple(_arr(H, f"h[{k}]", (p, n ** (k + 1))) for k, H in enumerate(self.h))
        if self.gw is None:
            gw: tuple[np.ndarray, ...] = ()
            q = 0
            gam = np.zeros(0)
        else:
            q = _input_width(self.gw[0], "gw[0]", n)
            gw = tuple(_arr(G, f"gw[{k}]", (n, n**k * q)) for k, G in enumerate(self.gw))
            gam = gamma_vector(self.gamma, q)
        if self.r is None:
            R = np.eye(m)
        else:
            R = np.atleast_2d(np.asarray(self.r, dtype=float))
            if R.shape != (m, m):
                raise FjrError(f"r must have shape ({m}, {m}), got {R.shape}")
            if not np.allclose(R, R.T) or np.any(np.linalg.eigvalsh((R + R.T) / 2) <= 0):
                raise FjrError("r must be symmetric positive definite")
            R = (R + R.T) / 2
        for name, value in (
            ("f", f),
            ("g", g),
            ("h", h),
            ("gw", gw if self.gw is not None else None),
            ("r", R),
            ("n", n),
            ("m", m),
            ("q", q),
            ("p", p),
            ("gammas", gam),
        ):
            object.__setattr__(self, name, value)

    # ---- construction from truncated polynomials ------------------------------------
    @classmethod
    def from_taylor(
        cls,
        *,
        f: TaylorPoly,
        g: Sequence[TaylorPoly],
        h: TaylorPoly,
        gw: Sequence[TaylorPoly] | None = None,
        r: np.ndarray | None = None,
        gamma: float | np.ndarray | None = None,
    ) -> PolynomialGame:
        """Build the game from :class:`TaylorPoly` expansions (exact Kronecker coefficients).

        Args:
            f: drift, ``n`` outputs, ``f(0) = 0``; degrees ``1..f.degree`` are used.
            g: the ``m`` control input columns, each with ``n`` outputs.
            h: penalty output, ``p`` outputs, ``h(0) = 0``.
            gw: the ``q`` disturbance input columns (or ``None``).
            r, gamma: as in the constructor.

        Raises:
            FjrError: ``f(0) != 0`` or ``h(0) != 0``, or mismatched shapes.
        """
        n = f.n_vars
        if f.n_out != n:
            raise FjrError(f"f must have {n} outputs, got {f.n_out}")
        for name, poly in (("f", f), ("h", h)):
            if np.any(np.abs(poly.coef[:, 0]) > 0):
                raise FjrError(
                    f"{name}(0) must be 0 (expand about an equilibrium), got {poly.coef[:, 0]}"
                )

        def columns(cols: Sequence[TaylorPoly]) -> list[np.ndarray]:
            deg = min(c.degree for c in cols)
            out = []
            for k in range(deg + 1):
                blocks = [c.to_kron(k) for c in cols]  # each (n, n^k)
                out.append(np.stack(blocks, axis=2).reshape(n, -1))  # input fastest
            return out

        return cls(
            f=[f.to_kron(k) for k in range(1, f.degree + 1)],
            g=columns(g),
            h=[h.to_kron(k) for k in range(1, h.degree + 1)],
            gw=None if gw is None else columns(gw),
            r=r,
            gamma=gamma,
        )

    # ---- evaluation of the true polynomials ------------------------------------------
    def f_eval(self, x: np.ndarray) -> np.ndarray:
        """``f(x)`` for ``x`` of shape ``(N, n)`` -> ``(N, n)``."""
        return sum(kron_eval(F, x, k + 1) for k, F in enumerate(self.f))

    def h_eval(self, x: np.ndarray) -> np.ndarray:
        """``h(x)`` for ``x`` of shape ``(N, n)`` -> ``(N, p)``."""
        return sum(kron_eval(H, x, k + 1) for k, H in enumerate(self.h))

    def _input_eval(self, terms: Sequence[np.ndarray], cols: int, x: np.ndarray) -> np.ndarray:
        n = self.n
        out = np.zeros((x.shape[0], n, cols))
        for k, G in enumerate(terms):
            coef = G.reshape(n, n**k, cols).transpose(0, 2, 1).reshape(n * cols, n**k)
            out += kron_eval(coef, x, k).reshape(-1, n, cols)
        return out

    def g_eval(self, x: np.ndarray) -> np.ndarray:
        """Control input matrix ``g(x)`` for ``x`` ``(N, n)`` -> ``(N, n, m)``."""
        return self._input_eval(self.g, self.m, x)

    def gw_eval(self, x: np.ndarray) -> np.ndarray:
        """Disturbance input matrix ``gw(x)`` -> ``(N, n, q)`` (``q = 0`` without disturbance)."""
        return self._input_eval(self.gw or (), self.q, x)


# --------------------------------------------------------------------------------------
# Kronecker-sum linear equations
# --------------------------------------------------------------------------------------


def kron_sum_matrix(a: np.ndarray, k: int) -> np.ndarray:
    """Dense ``k``-fold Kronecker sum ``sum_m I (x) .. (x) a (x) .. (x) I`` (``n**k`` square).

    Only for tests and tiny problems: the matrix has ``n**(2k)`` entries.
    """
    n = a.shape[0]
    out = np.zeros((n**k, n**k), dtype=np.result_type(a, float))
    for mode in range(k):
        out += np.kron(np.kron(np.eye(n**mode), a), np.eye(n ** (k - 1 - mode)))
    return out


def _all_modes(x: np.ndarray, mat: np.ndarray, k: int) -> np.ndarray:
    """Apply ``mat`` along every one of the ``k`` modes of the flat tensor ``x`` (``n**k``)."""
    n = mat.shape[0]
    y = x
    mt = mat.T
    for _ in range(k):
        y = y.reshape(n, -1).T @ mt  # (rest, n): modes rotate, the new index is last
    return y.reshape(-1)


def _triangular_kron_solve(
    t: np.ndarray, t_conj: np.ndarray, rhs: np.ndarray, shift: complex
) -> np.ndarray:
    """Solve ``sum_m t x_m X + shift X = rhs`` for upper-triangular ``t`` (``rhs`` a k-way tensor).

    Back-substitution over the leading mode: for ``i = n-1 .. 0``,
    ``(sum_{m>=2} t x_m + (shift + t_ii)) X[i] = rhs[i] - sum_{j>i} t_ij X[j]``, recursively;
    2-way problems ``(t + shift I) X + X t^T = rhs`` go to LAPACK ``ztrsyl``.
    """
    k = rhs.ndim
    n = t.shape[0]
    if k == 1:
        a = t.copy()
        a.flat[:: n + 1] += shift
        return sla.solve_triangular(a, rhs, lower=False, check_finite=False)
    if k == 2:
        # (t + shift I) X + X t^T = rhs; t^T = conj(t)^H and ztrsyl's op(B) = B^H.
        a = t.copy()
        a.flat[:: n + 1] += shift
        x, scale, info = ztrsyl(a, t_conj, rhs, trana="N", tranb="C")
        if info < 0:
            raise FjrError(f"ztrsyl failed (info={info})")
        return x / scale if scale != 1.0 else x
    out = np.empty_like(rhs)
    rest = rhs[0].size
    flat_out = out.reshape(n, rest)
    for i in range(n - 1, -1, -1):
        b = rhs[i]
        if i < n - 1:
            b = b - (t[i, i + 1 :] @ flat_out[i + 1 :]).reshape(b.shape)
        out[i] = _triangular_kron_solve(t, t_conj, b, shift + t[i, i])
    return out


def _fill_symmetric(x: np.ndarray) -> np.ndarray:
    """Complete, in place, a tensor known on ``{i_0 >= i_m for all m}`` to the symmetric tensor.

    The slices ``x[i]`` are symmetric on ``[0, i]^(k-1)``; ``X[idx] = x[idx with modes 0 and m
    swapped]`` where mode ``m`` holds a maximal index (only entries outside the known set are
    written, and only known entries are read).
    """
    k = x.ndim
    s = x.shape[0]
    if k <= 1:
        return x
    ar = [np.arange(s).reshape((1,) * m + (s,) + (1,) * (k - 1 - m)) for m in range(k)]
    for m in range(1, k):
        cond = ar[m] > ar[0]
        for j in range(1, k):
            if j != m:
                cond = cond & (ar[m] >= ar[j])
        np.copyto(x, np.swapaxes(x, 0, m), where=cond)
    return x


def _triangular_kron_solve_sym(
    t: np.ndarray, t_conj: np.ndarray, rhs: np.ndarray, shift: complex
) -> np.ndarray:
    """Symmetric version of :func:`_triangular_kron_solve` (``rhs`` and solution symmetric).

    Slice ``X[i]`` is only solved on ``[0, i]^(k-1)``: its entries with an index ``l > i``
    equal ``X[l, i, ...]`` (symmetry) and are already known, so they move to the right-hand
    side and the sub-problem has the leading ``(i+1) x (i+1)`` block of ``t`` in every mode.
    About ``1/(k-1)!`` of the work of the general recursion.
    """
    k = rhs.ndim
    s = rhs.shape[0]
    if k <= 2:
        return _triangular_kron_solve(t, t_conj, rhs, shift)
    out = np.zeros_like(rhs)
    for i in range(s - 1, -1, -1):
        sub = (slice(0, i + 1),) * (k - 1)
        b = rhs[(i,) + sub]
        if i < s - 1:
            hi = slice(i + 1, s)
            # mode 1, j > i:  sum_j t[i, j] X[j, y]
            blk = out[(hi,) + sub].reshape(s - i - 1, -1)
            b = b - (t[i, hi] @ blk).reshape(b.shape)
            # modes m >= 2, l > i:  sum_l t[y_m, l] X[i, .., l, ..] = sum_l t[y_m, l] X[l, i, rest]
            w = out[(hi, i) + sub[1:]].reshape(s - i - 1, -1)
            z = (t[: i + 1, hi] @ w).reshape((i + 1,) * (k - 1))
            zsum = z.copy()
            for m in range(1, k - 1):
                zsum += np.swapaxes(z, 0, m)
            b = b - zsum
        out[(i,) + sub] = _triangular_kron_solve_sym(
            t[: i + 1, : i + 1], t_conj[: i + 1, : i + 1], b, shift + t[i, i]
        )
    return _fill_symmetric(out)


@dataclass(frozen=True)
class _Schur:
    t: np.ndarray  # upper triangular (complex)
    u: np.ndarray  # unitary, a = u t u^H
    t_conj: np.ndarray


def _schur(a: np.ndarray) -> _Schur:
    t, u = sla.schur(np.asarray(a, dtype=complex), output="complex")
    return _Schur(t, u, np.conj(t))


def kron_sum_solve(
    a: np.ndarray, rhs: np.ndarray, k: int, *, symmetric: bool = False, schur: _Schur | None = None
) -> np.ndarray:
    """Solve the ``k``-way Kronecker-sum equation ``(a (+) a (+) ... (+) a) x = rhs``.

    Equivalently ``sum_{m=1..k} a x_m X = RHS`` for the tensor ``X`` of shape
    ``(n,)*k`` (``x_m``: matrix applied along mode ``m``).  N-way Bartels-Stewart:
    with ``a = U T U^H`` (complex Schur), ``RHS`` is transformed by ``U^H`` along every
    mode, the triangular system is solved by back-substitution over the leading mode
    (recursively, down to 2-way triangular Sylvester equations solved by LAPACK
    ``ztrsyl``), and the solution is transformed back by ``U``.  Cost
    ``O(k n**(k+1))``; memory a few ``n**k`` complex arrays.

    Args:
        a: ``(n, n)`` matrix; the sums ``lambda_i1 + ... + lambda_ik`` of its eigenvalues
            must be nonzero.
        rhs: ``(n**k,)`` right-hand side (or ``(n,)*k``).
        k: number of modes (``k >= 1``).
        symmetric: ``rhs`` is a symmetric tensor (invariant under mode permutations); then so is
            the solution and only the slices ``X[i, :i+1, ..., :i+1]`` are solved (about
            ``1/(k-1)!`` of the triangular work), the rest filled in by symmetry.
        schur: optional precomputed Schur factorisation of ``a`` (reused across degrees).

    Returns:
        ``(n**k,)`` solution (real when ``a`` and ``rhs`` are real).
    """
    a = np.asarray(a)
    n = a.shape[0]
    b = np.asarray(rhs).reshape(-1)
    if b.size != n**k:
        raise FjrError(f"rhs must have {n**k} entries, got {b.size}")
    s = _schur(a) if schur is None else schur
    bt = _all_modes(b.astype(complex), s.u.conj().T, k).reshape((n,) * k)
    solver = _triangular_kron_solve_sym if symmetric else _triangular_kron_solve
    xt = solver(s.t, s.t_conj, bt, 0.0)
    del bt
    x = _all_modes(xt.reshape(-1), s.u, k)
    if np.isrealobj(a) and np.isrealobj(rhs):
        return x.real.copy()
    return x


# --------------------------------------------------------------------------------------
# The solution
# --------------------------------------------------------------------------------------


@lru_cache(maxsize=64)
def _monomial_keys(n: int, k: int) -> tuple[tuple[int, ...], ...]:
    return tuple(map(tuple, monomial_exponents(n, k).tolist()))


def _monomial_dict(coef: np.ndarray, n: int, k: int) -> dict[tuple[int, ...], float]:
    mono = kron_to_monomials(coef, n, k)
    return dict(zip(_monomial_keys(n, k), mono.tolist(), strict=True))


@dataclass(frozen=True, eq=False)
class HJISolution:
    """Truncated Taylor solution of the HJI (or HJB) equation of a :class:`PolynomialGame`.

    Attributes:
        game: the game solved.
        degree: the degree ``d`` of the value function ``V = sum_{k=2..d} v_k^T x^[k]``.
        riccati: the degree-2 (Riccati) result.
        P: ``(n, n)`` with ``V_2 = 1/2 x^T P x``.
        value_coefs: ``(v_2, ..., v_d)``, symmetric Kronecker coefficients (``n**k``,).
        control_coefs: ``(K_1, ..., K_{d-1})``, ``K_j`` of shape ``(m, n**j)``:
            ``u*(x) = sum_j K_j x^[j]``.
        disturbance_coefs: ``(W_1, ..., W_{d-1})``, ``(q, n**j)``: ``w*(x) = sum_j W_j x^[j]``.
        closed_loop: ``A_cl = A - (B R^-1 B^T - Bw Gamma^-2 Bw^T) P``.
        closed_loop_eigenvalues: eigenvalues of ``closed_loop``.
    """

    game: PolynomialGame
    degree: int
    riccati: HinfCareResult
    P: np.ndarray
    value_coefs: tuple[np.ndarray, ...]
    control_coefs: tuple[np.ndarray, ...]
    disturbance_coefs: tuple[np.ndarray, ...]
    closed_loop: np.ndarray
    closed_loop_eigenvalues: np.ndarray

    def _points(self, x: np.ndarray) -> tuple[np.ndarray, bool]:
        arr = np.asarray(x, dtype=float)
        single = arr.ndim == 1
        pts = np.atleast_2d(arr)
        if pts.ndim != 2 or pts.shape[1] != self.game.n:
            raise FjrError(
                f"x must have shape ({self.game.n},) or (N, {self.game.n}), got {arr.shape}"
            )
        return pts, single

    def value(self, x: np.ndarray) -> np.ndarray | float:
        """``V(x) = sum_k v_k^T x^[k]``; a float for ``x`` ``(n,)``, ``(N,)`` for ``(N, n)``."""
        pts, single = self._points(x)
        out = np.zeros(pts.shape[0])
        for k, v in enumerate(self.value_coefs, start=2):
            out += kron_eval(v[None, :], pts, k)[:, 0]
        return float(out[0]) if single else out

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """``V_x(x)^T = sum_k k reshape(v_k, (n, n**(k-1))) x^[k-1]``: ``(n,)`` or ``(N, n)``."""
        pts, single = self._points(x)
        n = self.game.n
        out = np.zeros_like(pts)
        for k, v in enumerate(self.value_coefs, start=2):
            out += k * kron_eval(v.reshape(n, n ** (k - 1)), pts, k - 1)
        return out[0] if single else out

    def _series(self, coefs: tuple[np.ndarray, ...], rows: int, x: np.ndarray) -> np.ndarray:
        pts, single = self._points(x)
        out = np.zeros((pts.shape[0], rows))
        for j, c in enumerate(coefs, start=1):
            out += kron_eval(c, pts, j)
        return out[0] if single else out

    def control(self, x: np.ndarray) -> np.ndarray:
        """Truncated control law ``u*(x) = sum_{j=1}^{d-1} K_j x^[j]`` (the degree-``d-1`` part of
        ``-R^-1 g(x)^T V_x^T``): ``(m,)`` or ``(N, m)``."""
        return self._series(self.control_coefs, self.game.m, x)

    def disturbance(self, x: np.ndarray) -> np.ndarray:
        """Truncated worst disturbance ``w*(x) = sum_j W_j x^[j]`` (degree ``d-1`` part of
        ``Gamma^-2 gw(x)^T V_x^T``): ``(q,)`` or ``(N, q)``."""
        return self._series(self.disturbance_coefs, self.game.q, x)

    def residual(self, x: np.ndarray) -> np.ndarray | float:
        """HJI residual with the TRUE polynomial ``f, g, gw, h`` and the truncated ``V``.

        ``V_x f + 1/2 |h|^2 + 1/2 V_x (gw Gamma^-2 gw^T - g R^-1 g^T) V_x^T``; it is
        ``O(|x|^(d+1))`` for the degree-``d`` solution.
        """
        pts, single = self._points(x)
        gm = self.game
        grad = np.atleast_2d(self.gradient(pts))
        res = np.einsum("Ni,Ni->N", grad, gm.f_eval(pts)) + 0.5 * np.sum(
            gm.h_eval(pts) ** 2, axis=1
        )
        pu = np.einsum("Nim,Ni->Nm", gm.g_eval(pts), grad)
        res -= 0.5 * np.einsum("Nm,Nm->N", pu, np.linalg.solve(gm.r, pu.T).T)
        if gm.q:
            pw = np.einsum("Niq,Ni->Nq", gm.gw_eval(pts), grad)
            res += 0.5 * np.sum(pw**2 / gm.gammas**2, axis=1)
        return float(res[0]) if single else res

    def monomials(self) -> dict[str, object]:
        """Convention-free monomial export.

        Returns:
            ``{"value": {(a1..an): c}, "control": [{(a1..an): c} per input],
            "disturbance": [{...} per disturbance channel]}`` with ``V(x) = sum c x^alpha``
            (the true value, no extra 1/2) and ``u*_i(x) = sum c x^alpha``.
        """
        n = self.game.n
        value: dict[tuple[int, ...], float] = {}
        for k, v in enumerate(self.value_coefs, start=2):
            value.update(_monomial_dict(v, n, k))

        def law(coefs: tuple[np.ndarray, ...], rows: int) -> list[dict[tuple[int, ...], float]]:
            out: list[dict[tuple[int, ...], float]] = [{} for _ in range(rows)]
            for j, c in enumerate(coefs, start=1):
                for i in range(rows):
                    out[i].update(_monomial_dict(c[i], n, j))
            return out

        return {
            "value": value,
            "control": law(self.control_coefs, self.game.m),
            "disturbance": law(self.disturbance_coefs, self.game.q),
        }


# --------------------------------------------------------------------------------------
# The solver
# --------------------------------------------------------------------------------------


def _input_tensors(game: PolynomialGame, degree: int) -> list[np.ndarray | None]:
    """Combined input terms ``E_a`` (``(n, n**a, m+q)``, ``a = 0..degree``; ``None``: zero)."""
    n, m, q = game.n, game.m, game.q
    gw_terms = game.gw or ()
    out: list[np.ndarray | None] = []
    for a in range(degree + 1):
        has_g, has_w = a < len(game.g), a < len(gw_terms)
        if not (has_g or has_w):
            out.append(None)
            continue
        g = game.g[a].reshape(n, n**a, m) if has_g else np.zeros((n, n**a, m))
        w = gw_terms[a].reshape(n, n**a, q) if has_w else np.zeros((n, n**a, q))
        e = np.concatenate([g, w], axis=2)
        out.append(e if np.any(e) else None)
    return out


def solve_hji(game: PolynomialGame, *, degree: int) -> HJISolution:
    """Taylor-series solution of the HJI equation to degree ``degree`` (Al'brekht's method).

    Solves ``V_x f + 1/2 h^T h + 1/2 V_x (sum_j gw_j gw_j^T/gamma_j^2 - g R^-1 g^T) V_x^T = 0``
    degree by degree: the Riccati equation for ``V_2``, then for ``k = 3..degree`` the
    linear Kronecker-sum equation ``(A_cl (+) ... (+) A_cl)^T v_k = -sym(r_k)`` (docs/design.md,
    section 'The Taylor-series solver'), with one Schur factorisation of ``A_cl^T`` shared by
    all degrees.

    Args:
        game: the polynomial game (``gw=None``: the HJB / optimal-control case).
        degree: degree ``d >= 2`` of the value function; ``d = 2`` is the linear
            H-infinity (LQR) law; the control law has degree ``d - 1``.

    Returns:
        :class:`HJISolution`.

    Raises:
        InfeasibleError: no stabilising Riccati solution for the game's gamma.
        FjrError: ``degree < 2``.
    """
    if int(degree) != degree or degree < 2:
        raise FjrError(f"degree must be an integer >= 2, got {degree}")
    d = int(degree)
    n, m, q = game.n, game.m, game.q
    ric = hinf_care(
        game.f[0],
        game.g[0],
        game.h[0],
        gamma=game.gammas if q else None,
        r=game.r,
        bw=game.gw[0] if q else None,
    )
    P = ric.P
    r_inv = np.linalg.inv(game.r)
    S = sla.block_diag(-r_inv, np.diag(1.0 / game.gammas**2)) if q else -r_inv
    S = np.atleast_2d(S)
    E = _input_tensors(game, d - 2)
    A_cl = ric.closed_loop

    # p[j] (m+q, n**j): degree-j part of E(x)^T V_x^T from the V_k found so far.
    p: dict[int, np.ndarray] = {j: np.zeros((m + q, n**j)) for j in range(1, d)}

    def add_gradient_terms(v: np.ndarray, k: int) -> None:
        vmat = k * v.reshape(n, n ** (k - 1))  # grad V_k = vmat x^[k-1]
        for a in range(0, d - k + 1):  # contributes to p[a + k - 1], needed up to d - 1
            ea = E[a]
            if ea is None:
                continue
            z = ea.reshape(n, -1).T @ vmat  # (n^a (m+q), n^{k-1})
            z = z.reshape(n**a, m + q, n ** (k - 1)).transpose(1, 0, 2).reshape(m + q, -1)
            p[a + k - 1] += z

    v2 = 0.5 * P.reshape(-1)
    values = [v2]
    add_gradient_terms(v2, 2)

    schur = _schur(A_cl.T) if d >= 3 else None
    for k in range(3, d + 1):
        rhs = np.zeros(n**k)
        # grad V_i . f_{k-i+1}
        for i in range(2, k):
            deg_f = k - i + 1
            if deg_f - 1 < len(game.f):
                vmat = i * values[i - 2].reshape(n, n ** (i - 1))
                rhs += (vmat.T @ game.f[deg_f - 1]).reshape(-1)
        # 1/2 sum_{a+b=k} h_a^T h_b
        for a_ in range(1, k):
            b_ = k - a_
            if a_ > b_ or a_ > len(game.h) or b_ > len(game.h):
                continue
            fac = 0.5 if a_ == b_ else 1.0
            rhs += fac * (game.h[a_ - 1].T @ game.h[b_ - 1]).reshape(-1)
        # 1/2 sum_{j+l=k} p_j^T S p_l (p_{k-1} holds no V_k term yet)
        for j in range(1, k):
            l_ = k - j
            if j > l_:
                continue
            fac = 0.5 if j == l_ else 1.0
            rhs += fac * ((S @ p[j]).T @ p[l_]).reshape(-1)
        rhs = symmetrize(rhs, n, k)
        rhs *= -1.0
        v = kron_sum_solve(A_cl.T, rhs, k, symmetric=True, schur=schur)
        del rhs
        v = symmetrize(v, n, k)
        values.append(v)
        add_gradient_terms(v, k)

    control = tuple(-r_inv @ p[j][:m] for j in range(1, d))
    dist = (
        tuple(p[j][m:] / (game.gammas[:, None] ** 2) for j in range(1, d))
        if q
        else tuple(np.zeros((0, n**j)) for j in range(1, d))
    )
    return HJISolution(
        game=game,
        degree=d,
        riccati=ric,
        P=P,
        value_coefs=tuple(values),
        control_coefs=control,
        disturbance_coefs=dist,
        closed_loop=A_cl,
        closed_loop_eigenvalues=ric.closed_loop_eigenvalues,
    )

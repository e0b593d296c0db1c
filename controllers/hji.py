"""Taylor-series solution of the nonlinear H-infinity HJI equation (Al'brekht / Huang-Lin).

:class:`PolynomialGame` is an input-affine polynomial game x' = f(x) + g(x) u + gw(x) w,
z = [h(x); l u]; :func:`solve_hji` expands its value function V = 1/2 x^T P x + sum_k V_k(x)
degree by degree (the game Riccati equation of :mod:`.riccati` for degree 2, then one linear
equation L(V_k) = -r_k per degree, L the Lie derivative along the closed loop A_cl x) and
returns an :class:`HJISolution` (value, control, worst disturbance, residual, monomials).
Every degree is stored over its C(n+k-1, k) distinct monomials (:mod:`.symmetric`): the
right-hand sides are monomial products, and L(V_k) = -r_k is solved in the complex Schur basis
of A_cl by a triangular recursion over the monomials. The game's Kronecker-form inputs
(``F_k`` with ``n**k`` columns) are converted at the boundary; :meth:`PolynomialGame.from_taylor`
never forms them. :func:`kron_sum_solve` (N-way Bartels-Stewart on ``n**k`` tensors) stays for
Kronecker-form users. The equations and the recursion: docs/design.md, sections 'The
Taylor-series solver' and 'Symmetric storage of the HJI solver'.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import scipy.linalg as sla
from scipy.linalg.lapack import ztrsyl

from fjr_mj.controllers.polynomial import (
    TaylorPoly,
    kron_to_monomials,
    monomial_exponents,
    monomials_to_kron,
)
from fjr_mj.controllers.riccati import HinfCareResult, gamma_vector, hinf_care
from fjr_mj.controllers.symmetric import (
    MonomialTables,
    basis_values,
    gradient,
    lie_solve,
    mul_sum,
    n_monomials,
    schur_pairs,
    substitute,
)
from fjr_mj.errors import FjrError

__all__ = [
    "PolynomialGame",
    "HJISolution",
    "solve_hji",
    "kron_sum_solve",
    "kron_sum_matrix",
]

#: Largest (points x monomials) block built when evaluating at many points at once.
_EVAL_CHUNK = 1 << 22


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


Block = np.ndarray | None  # one degree's monomial coefficients; None: identically zero


class _KronTerms(Sequence):
    """Kronecker-form terms ``[T_0, T_1, ...]`` materialised on demand from monomial blocks.

    ``blocks[j]`` holds degree ``j + first`` as ``(rows, N)`` (a polynomial: ``T_j`` is
    ``(rows, n**deg)``) or ``(n, cols, N)`` (an input field: ``T_j`` is ``(n, n**deg cols)``,
    the input fastest). Indexing costs ``O(n**deg)``; the solver never indexes beyond degree 1.
    """

    def __init__(self, blocks: Sequence[Block], n: int, first: int, shape: tuple[int, ...]):
        self.blocks = tuple(blocks)
        self.n, self.first, self.shape = n, first, shape

    def __len__(self) -> int:
        return len(self.blocks)

    def __getitem__(self, j):  # type: ignore[override]
        if isinstance(j, slice):
            return [self[i] for i in range(*j.indices(len(self)))]
        if j < 0:
            j += len(self)
        if not 0 <= j < len(self):
            raise IndexError(j)
        deg, blk = j + self.first, self.blocks[j]
        nk = self.n**deg
        if len(self.shape) == 1:
            return (
                np.zeros((self.shape[0], nk))
                if blk is None
                else monomials_to_kron(blk, self.n, deg)
            )
        rows, cols = self.shape
        if blk is None:
            return np.zeros((rows, nk * cols))
        return monomials_to_kron(blk, self.n, deg).transpose(0, 2, 1).reshape(rows, nk * cols)

    def __iter__(self) -> Iterator[np.ndarray]:
        return (self[j] for j in range(len(self)))


def _nonzero(b: np.ndarray) -> Block:
    return b if np.any(b) else None


def _trim(blocks: list[Block]) -> list[Block]:
    while len(blocks) > 1 and blocks[-1] is None:
        blocks.pop()
    return blocks


def _poly_blocks(terms: Sequence[np.ndarray], n: int, first: int) -> tuple[Block, ...]:
    return tuple(_nonzero(kron_to_monomials(t, n, k + first)) for k, t in enumerate(terms))


def _input_blocks(terms: Sequence[np.ndarray], n: int, cols: int) -> tuple[Block, ...]:
    out = []
    for a, t in enumerate(terms):
        flat = t.reshape(n, n**a, cols).transpose(0, 2, 1).reshape(n * cols, n**a)
        out.append(_nonzero(kron_to_monomials(flat, n, a).reshape(n, cols, -1)))
    return tuple(out)


def _taylor_blocks(poly: TaylorPoly, first: int) -> list[Block]:
    """Monomial blocks of degrees ``first..poly.degree`` (zero blocks as None, no copy of them)."""
    out: list[Block] = []
    for k in range(first, poly.degree + 1):
        view = poly.homogeneous_view(k)
        out.append(view.copy() if np.any(view) else None)
    return _trim(out)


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

    Lists may stop early (missing terms are zero). The terms are converted once to monomial
    form (``kron_to_monomials``), which the solver uses; a game built by :meth:`from_taylor`
    holds only monomial blocks and materialises ``f[k]`` etc. on indexing.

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
    mono: dict[str, tuple[Block, ...]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if len(self.f) < 1 or len(self.g) < 1 or len(self.h) < 1:
            raise FjrError("f, g and h need at least their linear terms A, B and C")
        if isinstance(self.f, _KronTerms):
            self._init_monomial()
        else:
            self._init_kron()
        R = self._weight()
        object.__setattr__(self, "r", R)

    def _init_kron(self) -> None:
        A = np.atleast_2d(np.asarray(self.f[0], dtype=float))
        n = A.shape[0]
        f = tuple(_arr(F, f"f[{k}]", (n, n ** (k + 1))) for k, F in enumerate(self.f))
        m = _input_width(self.g[0], "g[0]", n)
        g = tuple(_arr(G, f"g[{k}]", (n, n**k * m)) for k, G in enumerate(self.g))
        C = np.atleast_2d(np.asarray(self.h[0], dtype=float))
        p = C.shape[0]
        h = tuple(_arr(H, f"h[{k}]", (p, n ** (k + 1))) for k, H in enumerate(self.h))
        if self.gw is None:
            gw, q = None, 0
        else:
            q = _input_width(self.gw[0], "gw[0]", n)
            gw = tuple(_arr(G, f"gw[{k}]", (n, n**k * q)) for k, G in enumerate(self.gw))
        mono = {
            "f": _poly_blocks(f, n, 1),
            "h": _poly_blocks(h, n, 1),
            "g": _input_blocks(g, n, m),
            "gw": _input_blocks(gw, n, q) if gw is not None else (),
        }
        self._set(f=f, g=g, h=h, gw=gw, n=n, m=m, q=q, p=p, mono=mono)

    def _init_monomial(self) -> None:
        f, g, h, gw = self.f, self.g, self.h, self.gw
        n, m, p = f.n, g.shape[1], h.shape[0]
        q = gw.shape[1] if gw is not None else 0
        a = f.blocks[0]
        if a is None or a.shape != (n, n) or not np.all(np.isfinite(a)):
            raise FjrError(f"f needs a finite linear term of shape ({n}, {n})")
        mono = {"f": f.blocks, "h": h.blocks, "g": g.blocks, "gw": gw.blocks if gw else ()}
        for name, blocks in mono.items():
            for blk in blocks:
                if blk is not None and not np.all(np.isfinite(blk)):
                    raise FjrError(f"{name}: coefficients must be finite")
        self._set(n=n, m=m, q=q, p=p, mono=mono)

    def _set(self, **values: object) -> None:
        for name, value in values.items():
            object.__setattr__(self, name, value)

    def _weight(self) -> np.ndarray:
        m = self.m
        gam = gamma_vector(self.gamma, self.q) if self.gw is not None else np.zeros(0)
        object.__setattr__(self, "gammas", gam)
        if self.r is None:
            return np.eye(m)
        R = np.atleast_2d(np.asarray(self.r, dtype=float))
        if R.shape != (m, m):
            raise FjrError(f"r must have shape ({m}, {m}), got {R.shape}")
        if not np.allclose(R, R.T) or np.any(np.linalg.eigvalsh((R + R.T) / 2) <= 0):
            raise FjrError("r must be symmetric positive definite")
        return (R + R.T) / 2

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
        """Build the game from :class:`TaylorPoly` expansions (their monomial blocks, as is).

        No Kronecker array is formed (``game.f[k]`` etc. build one on indexing); identically
        zero degrees are dropped, so a constant input column costs one block.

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

        def columns(cols: Sequence[TaylorPoly], name: str) -> _KronTerms:
            for c in cols:
                if c.n_vars != n or c.n_out != n:
                    raise FjrError(f"{name}: columns need {n} variables and {n} outputs")
            per = [_taylor_blocks(c, 0) for c in cols]
            out: list[Block] = []
            for a in range(max(len(b) for b in per)):
                parts = [b[a] if a < len(b) else None for b in per]
                if all(x is None for x in parts):
                    out.append(None)
                    continue
                size = n_monomials(n, a)
                out.append(np.stack([np.zeros((n, size)) if x is None else x for x in parts], 1))
            return _KronTerms(_trim(out), n, 0, (n, len(cols)))

        fb = _taylor_blocks(f, 1)
        if fb[0] is None:
            fb[0] = np.zeros((n, n))
        hb = _taylor_blocks(h, 1)
        return cls(
            f=_KronTerms(fb, n, 1, (n,)),
            g=columns(g, "g"),
            h=_KronTerms(hb, n, 1, (h.n_out,)),
            gw=None if gw is None else columns(gw, "gw"),
            r=r,
            gamma=gamma,
        )

    # ---- evaluation of the true polynomials ------------------------------------------
    def _poly_eval(self, blocks: Sequence[Block], rows: int, x: np.ndarray) -> np.ndarray:
        out = np.zeros((x.shape[0], rows))
        for k, blk in enumerate(blocks, start=1):
            if blk is not None:
                out += basis_values(x, k) @ blk.T
        return out

    def f_eval(self, x: np.ndarray) -> np.ndarray:
        """``f(x)`` for ``x`` of shape ``(N, n)`` -> ``(N, n)``."""
        return self._poly_eval(self.mono["f"], self.n, x)

    def h_eval(self, x: np.ndarray) -> np.ndarray:
        """``h(x)`` for ``x`` of shape ``(N, n)`` -> ``(N, p)``."""
        return self._poly_eval(self.mono["h"], self.p, x)

    def _input_eval(self, blocks: Sequence[Block], cols: int, x: np.ndarray) -> np.ndarray:
        out = np.zeros((x.shape[0], self.n, cols))
        for a, blk in enumerate(blocks):
            if blk is not None:
                out += np.einsum("Nb,icb->Nic", basis_values(x, a), blk)
        return out

    def g_eval(self, x: np.ndarray) -> np.ndarray:
        """Control input matrix ``g(x)`` for ``x`` ``(N, n)`` -> ``(N, n, m)``."""
        return self._input_eval(self.mono["g"], self.m, x)

    def gw_eval(self, x: np.ndarray) -> np.ndarray:
        """Disturbance input matrix ``gw(x)`` -> ``(N, n, q)`` (``q = 0`` without disturbance)."""
        return self._input_eval(self.mono["gw"], self.q, x)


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


def _monomial_dict(mono: np.ndarray, n: int, k: int) -> dict[tuple[int, ...], float]:
    return dict(zip(_monomial_keys(n, k), mono.tolist(), strict=True))


@dataclass(frozen=True, eq=False)
class HJISolution:
    """Truncated Taylor solution of the HJI (or HJB) equation of a :class:`PolynomialGame`.

    Stored over the distinct monomials of each degree (order of
    :func:`~fjr_mj.controllers.polynomial.monomial_exponents`); the Kronecker forms are built on
    request (``O(n**k)`` memory each).

    Attributes:
        game: the game solved.
        degree: the degree ``d`` of the value function ``V = sum_{k=2..d} V_k``.
        riccati: the degree-2 (Riccati) result.
        P: ``(n, n)`` with ``V_2 = 1/2 x^T P x``.
        value_monomials: ``(c_2, ..., c_d)``, ``c_k`` ``(N_k,)``: ``V_k(x) = sum c_alpha x^alpha``.
        control_monomials: ``(K_1, ..., K_{d-1})``, ``(m, N_j)``: ``u*(x) = sum_j K_j x^alpha``.
        disturbance_monomials: ``(W_1, ..., W_{d-1})``, ``(q, N_j)``.
        gradient_monomials: ``(G_2, ..., G_d)``, ``(n, N_{k-1})``: ``dV_k/dx_i``.
        closed_loop: ``A_cl = A - (B R^-1 B^T - Bw Gamma^-2 Bw^T) P``.
        closed_loop_eigenvalues: eigenvalues of ``closed_loop``.
    """

    game: PolynomialGame
    degree: int
    riccati: HinfCareResult
    P: np.ndarray
    value_monomials: tuple[np.ndarray, ...]
    control_monomials: tuple[np.ndarray, ...]
    disturbance_monomials: tuple[np.ndarray, ...]
    gradient_monomials: tuple[np.ndarray, ...]
    closed_loop: np.ndarray
    closed_loop_eigenvalues: np.ndarray

    # ---- Kronecker views (built on request) --------------------------------------------
    @property
    def value_coefs(self) -> tuple[np.ndarray, ...]:
        """``(v_2, ..., v_d)``, symmetric Kronecker coefficients: ``V_k = v_k x^[k]``."""
        n = self.game.n
        return tuple(monomials_to_kron(c, n, k) for k, c in enumerate(self.value_monomials, 2))

    @property
    def control_coefs(self) -> tuple[np.ndarray, ...]:
        """``(K_1, ..., K_{d-1})``, ``(m, n**j)``: ``u*(x) = sum_j K_j x^[j]`` (symmetric)."""
        n = self.game.n
        return tuple(monomials_to_kron(c, n, j) for j, c in enumerate(self.control_monomials, 1))

    @property
    def disturbance_coefs(self) -> tuple[np.ndarray, ...]:
        """``(W_1, ..., W_{d-1})``, ``(q, n**j)``: ``w*(x) = sum_j W_j x^[j]`` (symmetric)."""
        n = self.game.n
        return tuple(
            monomials_to_kron(c, n, j) for j, c in enumerate(self.disturbance_monomials, 1)
        )

    # ---- evaluation ----------------------------------------------------------------------
    def _points(self, x: np.ndarray) -> tuple[np.ndarray, bool]:
        arr = np.asarray(x, dtype=float)
        single = arr.ndim == 1
        pts = np.atleast_2d(arr)
        if pts.ndim != 2 or pts.shape[1] != self.game.n:
            raise FjrError(
                f"x must have shape ({self.game.n},) or (N, {self.game.n}), got {arr.shape}"
            )
        return pts, single

    def _eval(
        self, x: np.ndarray, terms: Sequence[tuple[int, np.ndarray]], rows: int
    ) -> tuple[np.ndarray, bool]:
        """``sum basis_k(x) @ c_k.T`` over ``terms = [(k, c_k (rows, N_k))]``, points chunked."""
        pts, single = self._points(x)
        out = np.zeros((pts.shape[0], rows))
        top = max((k for k, _ in terms), default=0)
        step = max(1, _EVAL_CHUNK // max(n_monomials(self.game.n, top), 1))
        for lo in range(0, pts.shape[0], step):
            chunk = pts[lo : lo + step]
            basis = np.ones((chunk.shape[0], 1))
            by_degree = {k: c for k, c in terms}
            acc = out[lo : lo + step]
            for k in range(top + 1):
                if k:
                    basis = _next_basis(chunk, basis, k)
                if k in by_degree:
                    acc += basis @ by_degree[k].T
        return out, single

    def value(self, x: np.ndarray) -> np.ndarray | float:
        """``V(x) = sum_k V_k(x)``; a float for ``x`` ``(n,)``, ``(N,)`` for ``(N, n)``."""
        terms = [(k, c[None, :]) for k, c in enumerate(self.value_monomials, 2)]
        out, single = self._eval(x, terms, 1)
        return float(out[0, 0]) if single else out[:, 0]

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """``V_x(x)^T = sum_k grad V_k(x)``: ``(n,)`` or ``(N, n)``."""
        terms = [(k - 1, g) for k, g in enumerate(self.gradient_monomials, 2)]
        out, single = self._eval(x, terms, self.game.n)
        return out[0] if single else out

    def control(self, x: np.ndarray) -> np.ndarray:
        """Truncated control law ``u*(x) = sum_{j=1}^{d-1} K_j(x)`` (the degree-``d-1`` part of
        ``-R^-1 g(x)^T V_x^T``): ``(m,)`` or ``(N, m)``."""
        terms = list(enumerate(self.control_monomials, 1))
        out, single = self._eval(x, terms, self.game.m)
        return out[0] if single else out

    def disturbance(self, x: np.ndarray) -> np.ndarray:
        """Truncated worst disturbance ``w*(x) = sum_j W_j(x)`` (degree ``d-1`` part of
        ``Gamma^-2 gw(x)^T V_x^T``): ``(q,)`` or ``(N, q)``."""
        terms = list(enumerate(self.disturbance_monomials, 1))
        out, single = self._eval(x, terms, self.game.q)
        return out[0] if single else out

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
        for k, c in enumerate(self.value_monomials, start=2):
            value.update(_monomial_dict(c, n, k))

        def law(coefs: tuple[np.ndarray, ...], rows: int) -> list[dict[tuple[int, ...], float]]:
            out: list[dict[tuple[int, ...], float]] = [{} for _ in range(rows)]
            for j, c in enumerate(coefs, start=1):
                for i in range(rows):
                    out[i].update(_monomial_dict(c[i], n, j))
            return out

        return {
            "value": value,
            "control": law(self.control_monomials, self.game.m),
            "disturbance": law(self.disturbance_monomials, self.game.q),
        }


def _next_basis(x: np.ndarray, prev: np.ndarray, k: int) -> np.ndarray:
    """Degree-``k`` monomials at ``x`` from the degree-``k-1`` ones (see :func:`basis_values`)."""
    n = x.shape[1]
    st = [n_monomials(n, k - 1) - n_monomials(n - i, k - 1) for i in range(n)]
    return np.concatenate([x[:, i : i + 1] * prev[:, st[i] :] for i in range(n)], axis=1)


# --------------------------------------------------------------------------------------
# The solver
# --------------------------------------------------------------------------------------


@dataclass
class _Recursion:
    """State of the degree-by-degree solve (all polynomials as monomial coefficients)."""

    game: PolynomialGame
    d: int
    tab: MonomialTables
    S: np.ndarray  # (m+q, m+q): blockdiag(-R^-1, Gamma^-2)
    E: list[list[tuple[int, np.ndarray, np.ndarray]]]  # per degree a: (channel, rows, coefs)
    p: dict[int, np.ndarray]  # p[j] (m+q, N_j): degree-j part of E(x)^T V_x^T so far
    grads: dict[int, np.ndarray] = field(default_factory=dict)  # k -> (n, N_{k-1})

    def add_gradient_terms(self, grad: np.ndarray, k: int) -> None:
        """``p[a+k-1] += E_a(x)^T grad V_k(x)`` for every input degree ``a`` still needed."""
        self.grads[k] = grad
        for a in range(0, self.d - k + 1):
            if a >= len(self.E):
                break
            for c, rows, coef in self.E[a]:
                if a == 0:
                    self.p[k - 1][c] += coef[:, 0] @ grad[rows]
                else:
                    self.p[a + k - 1][c] += mul_sum(self.tab, coef, grad[rows], a, k - 1)

    def rhs(self, k: int) -> np.ndarray:
        """The degree-``k`` part of the HJI without its ``V_k`` terms (docs/design.md)."""
        gm, tab = self.game, self.tab
        out = np.zeros(tab.size(k))
        fb, hb = gm.mono["f"], gm.mono["h"]
        for i in range(2, k):  # grad V_i . f_{k-i+1}
            deg_f = k - i + 1
            if deg_f - 1 < len(fb) and fb[deg_f - 1] is not None:
                out += mul_sum(tab, self.grads[i], fb[deg_f - 1], i - 1, deg_f)
        for a_ in range(1, k):  # 1/2 sum_{a+b=k} h_a . h_b
            b_ = k - a_
            if a_ > b_ or b_ > len(hb) or hb[a_ - 1] is None or hb[b_ - 1] is None:
                continue
            out += (0.5 if a_ == b_ else 1.0) * mul_sum(tab, hb[a_ - 1], hb[b_ - 1], a_, b_)
        for j in range(1, k):  # 1/2 sum_{j+l=k} p_j^T S p_l
            l_ = k - j
            if j > l_:
                continue
            out += (0.5 if j == l_ else 1.0) * mul_sum(tab, self.S @ self.p[j], self.p[l_], j, l_)
        return out


def _input_terms(game: PolynomialGame, upto: int) -> list[list[tuple[int, np.ndarray, np.ndarray]]]:
    """Per input degree ``a <= upto``: ``(channel, nonzero rows, coefs (rows, N_a))`` of the
    combined inputs ``[g | gw]`` (controls first)."""
    out = []
    for a in range(upto + 1):
        terms = []
        for offset, blocks in ((0, game.mono["g"]), (game.m, game.mono["gw"])):
            blk = blocks[a] if a < len(blocks) else None
            if blk is None:
                continue
            for c in range(blk.shape[1]):
                rows = np.nonzero(np.any(blk[:, c, :] != 0.0, axis=1))[0]
                if rows.size:
                    terms.append((offset + c, rows, blk[rows, c, :]))
        out.append(terms)
    return out


def solve_hji(game: PolynomialGame, *, degree: int) -> HJISolution:
    """Taylor-series solution of the HJI equation to degree ``degree`` (Al'brekht's method).

    Solves ``V_x f + 1/2 h^T h + 1/2 V_x (sum_j gw_j gw_j^T/gamma_j^2 - g R^-1 g^T) V_x^T = 0``
    degree by degree: the Riccati equation for ``V_2``, then for ``k = 3..degree`` the linear
    equation ``grad V_k . (A_cl x) = -r_k`` (docs/design.md, section 'The Taylor-series
    solver'), over the ``C(n+k-1, k)`` monomials of degree ``k``: ``r_k`` is transformed to the
    Schur basis of ``A_cl = U T U^H`` (``y = U^H x``), solved by :func:`.symmetric.lie_solve`
    and transformed back (section 'Symmetric storage of the HJI solver').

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
        game.f[0], game.g[0], game.h[0], gamma=game.gammas if q else None, r=game.r,
        bw=game.gw[0] if q else None,
    )  # fmt: skip
    P = ric.P
    r_inv = np.linalg.inv(game.r)
    S = np.atleast_2d(sla.block_diag(-r_inv, np.diag(1.0 / game.gammas**2)) if q else -r_inv)
    tab = MonomialTables.build(n, d)
    rec = _Recursion(
        game,
        d,
        tab,
        S,
        _input_terms(game, d - 2),
        {j: np.zeros((m + q, tab.size(j))) for j in range(1, d)},
    )
    iu = np.triu_indices(n)
    v2 = np.where(iu[0] == iu[1], 0.5, 1.0) * P[iu]  # V_2 = 1/2 x'Px: P_ii/2, P_ij (i < j)
    values = [v2]
    rec.add_gradient_terms(P.copy(), 2)
    if d >= 3:
        t, q_real, z, z_h = schur_pairs(ric.closed_loop)  # A_cl = U T U^H, U = Q Z
    for k in range(3, d + 1):
        rhs = rec.rhs(k)
        rhs *= -1.0
        w = lie_solve(tab, t, substitute(tab, substitute(tab, rhs, q_real, k), z, k), k)
        del rhs
        w = substitute(tab, w, z_h, k).real  # W(Z^H .) = V(Q .): real coefficients
        v = substitute(tab, w, q_real.T.copy(), k)
        del w
        values.append(v)
        rec.add_gradient_terms(gradient(tab, v, k), k)
    control = tuple(-r_inv @ rec.p[j][:m] for j in range(1, d))
    dist = tuple(rec.p[j][m:] / (game.gammas[:, None] ** 2) for j in range(1, d))
    return HJISolution(
        game=game,
        degree=d,
        riccati=ric,
        P=P,
        value_monomials=tuple(values),
        control_monomials=control,
        disturbance_monomials=dist,
        gradient_monomials=tuple(rec.grads[k] for k in range(2, d + 1)),
        closed_loop=ric.closed_loop,
        closed_loop_eigenvalues=ric.closed_loop_eigenvalues,
    )

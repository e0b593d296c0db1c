"""Polynomial algebra for Taylor-series control design, in Kronecker and monomial form.

Kronecker form: ``p(x) = c @ x^[k]`` with ``x^[k]`` the k-fold ``np.kron`` power (first
factor slowest), ``c`` symmetric when invariant under permutations of the k tensor modes;
monomial form: ``{(a1, ..., an): c}``. :class:`TaylorPoly` is a truncated multivariate
vector polynomial with exact truncated-series arithmetic (``+ - * /``, powers, linear maps,
derivatives, ``sin``/``cos``/``exp``/``sqrt``/``1/p``), so FJR dynamics expand to any degree
without finite differences; ``.to_kron(k)`` hands the degree-k part to the solvers. More:
docs/design.md, section 'Polynomial algebra'.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from itertools import combinations_with_replacement

import numpy as np
import scipy.sparse as sp

from fjr_mj.errors import FjrError

__all__ = [
    "TaylorPoly",
    "variables",
    "stack",
    "kron_power",
    "kron_eval",
    "kron_jacobian",
    "kron_product",
    "symmetrize",
    "monomial_exponents",
    "kron_to_monomials",
    "monomials_to_kron",
]


# --------------------------------------------------------------------------------------
# Kronecker form
# --------------------------------------------------------------------------------------


def _as_points(x: np.ndarray) -> tuple[np.ndarray, bool]:
    """Return ``x`` as an ``(N, n)`` float array and whether the input was one point."""
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 1:
        return arr[None, :], True
    if arr.ndim == 2:
        return arr, False
    raise FjrError(f"x must have shape (n,) or (N, n), got {arr.shape}")


def kron_power(x: np.ndarray, k: int) -> np.ndarray:
    """Kronecker power ``x^[k] = kron(x, ..., x)`` (``k`` factors, first factor slowest).

    Args:
        x: point of shape ``(n,)`` or batch of shape ``(N, n)``.
        k: non-negative power.

    Returns:
        Array of shape ``(n**k,)`` (or ``(N, n**k)``); ``x^[0] = [1]``.
    """
    pts, single = _as_points(x)
    out = np.ones((pts.shape[0], 1))
    for _ in range(k):
        out = (out[:, :, None] * pts[:, None, :]).reshape(pts.shape[0], -1)
    return out[0] if single else out


def kron_eval(coef: np.ndarray, x: np.ndarray, k: int) -> np.ndarray:
    """Evaluate the homogeneous polynomial ``p(x) = coef @ x^[k]`` without forming ``x^[k]``.

    The contraction runs mode by mode (successive reshapes and matrix products), so
    the cost is ``O(n_out n**k)`` per point and no ``n**k`` vector per point is built.

    Args:
        coef: coefficient matrix of shape ``(n_out, n**k)`` (any, not necessarily symmetric).
        x: point ``(n,)`` or batch ``(N, n)``.
        k: the degree.

    Returns:
        ``(n_out,)`` for one point, ``(N, n_out)`` for a batch.

    Raises:
        FjrError: on inconsistent shapes.
    """
    pts, single = _as_points(x)
    n_pts, n = pts.shape
    c = np.asarray(coef)
    if c.ndim == 1:
        c = c[None, :]
    n_out = c.shape[0]
    if c.shape[1] != n**k:
        raise FjrError(
            f"coefficient of degree {k} in {n} variables needs {n**k} columns, got {c.shape}"
        )
    if k == 0:
        out = np.broadcast_to(c[:, 0], (n_pts, n_out)).copy()
    else:
        xt = pts.T  # (n, N)
        y = c.reshape(n_out * n ** (k - 1), n) @ xt  # (n_out n^{k-1}, N)
        for _ in range(k - 1):
            y = y.reshape(-1, n, n_pts)
            y = np.einsum("rjN,jN->rN", y, xt)
        out = y.T
    return out[0] if single else out


def symmetrize(coef: np.ndarray, n: int, k: int) -> np.ndarray:
    """Symmetrise Kronecker coefficients over the ``k`` tensor modes (same polynomial).

    Uses the factorisation of the symmetriser of the group algebra
    ``sum_{s in S_k} s = prod_{j=2..k} (e + sum_{i<j} (i j))`` so that only
    ``k(k-1)/2`` mode transpositions are applied instead of ``k!`` permutations.

    Args:
        coef: array of shape ``(..., n**k)``.
        n: number of variables.
        k: degree.

    Returns:
        The symmetric coefficient array, same shape as ``coef``.
    """
    c = np.asarray(coef, dtype=float)
    if k <= 1:
        return c.copy()
    lead = c.shape[:-1]
    off = len(lead)
    y = c.reshape(lead + (n,) * k)
    for j in range(1, k):
        acc = y.copy()
        for i in range(j):
            acc += np.swapaxes(y, off + i, off + j)
        y = acc
    return (y / math.factorial(k)).reshape(c.shape)


def kron_jacobian(coef: np.ndarray, x: np.ndarray, k: int) -> np.ndarray:
    """Jacobian of ``p(x) = coef @ x^[k]``.

    For symmetric ``S = sym(coef)``, row ``r``:
    ``d p_r / dx = k * reshape(S_r, (n, n**(k-1))) x^[k-1]``.

    Args:
        coef: ``(n_out, n**k)``.
        x: ``(n,)`` or ``(N, n)``.
        k: degree (``k >= 0``).

    Returns:
        ``(n_out, n)`` or ``(N, n_out, n)``.
    """
    pts, single = _as_points(x)
    n = pts.shape[1]
    c = np.atleast_2d(np.asarray(coef, dtype=float))
    n_out = c.shape[0]
    if k == 0:
        jac = np.zeros((pts.shape[0], n_out, n))
    else:
        s = symmetrize(c, n, k)
        jac = k * kron_eval(s.reshape(n_out * n, n ** (k - 1)), pts, k - 1).reshape(-1, n_out, n)
    return jac[0] if single else jac


def kron_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise product of homogeneous polynomials: ``(a_r x^[i]) (b_r x^[j])``.

    Args:
        a: ``(n_out, n**i)`` (or ``(1, n**i)``, broadcast over rows).
        b: ``(n_out, n**j)`` (or ``(1, n**j)``).

    Returns:
        ``(n_out, n**(i+j))`` Kronecker coefficients (not symmetrised).
    """
    a2 = np.atleast_2d(np.asarray(a, dtype=float))
    b2 = np.atleast_2d(np.asarray(b, dtype=float))
    rows = max(a2.shape[0], b2.shape[0])
    return (a2[:, :, None] * b2[:, None, :]).reshape(rows, -1)


@lru_cache(maxsize=128)
def _combos(n: int, k: int) -> np.ndarray:
    """Sorted index tuples ``i1 <= ... <= ik`` (``combinations_with_replacement`` order)."""
    if k == 0:
        return np.zeros((1, 0), dtype=np.int64)
    return np.array(list(combinations_with_replacement(range(n), k)), dtype=np.int64).reshape(-1, k)


@lru_cache(maxsize=128)
def _exponents(n: int, k: int) -> np.ndarray:
    """Exponent vectors (rows) of the degree-``k`` monomials in canonical order."""
    combos = _combos(n, k)
    exps = np.zeros((combos.shape[0], n), dtype=np.int64)
    rows = np.arange(combos.shape[0])
    for m in range(k):
        np.add.at(exps, (rows, combos[:, m]), 1)
    exps.setflags(write=False)
    return exps


def monomial_exponents(n: int, k: int) -> np.ndarray:
    """Exponents ``(N_k, n)`` of all degree-``k`` monomials in ``n`` variables (canonical order).

    The order is that of ``itertools.combinations_with_replacement(range(n), k)``
    (so ``x1^k`` first); ``N_k = C(n+k-1, k)``.
    """
    return _exponents(n, k).copy()


@lru_cache(maxsize=32)
def _kron_index(n: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Map each Kronecker position to its monomial and give the multinomial counts.

    Returns:
        ``(idx, mult)``: ``idx`` (``n**k``,) the canonical monomial index of each
        position; ``mult`` (``N_k``,) the number of positions of each monomial,
        ``k! / prod(alpha_i!)``.
    """
    combos = _combos(n, k)
    n_mon = combos.shape[0]
    if k == 0:
        return np.zeros(1, dtype=np.int64), np.ones(1)
    dtype = np.int8 if n < 127 else (np.int16 if n < 32000 else np.int32)
    pos = np.indices((n,) * k, dtype=dtype).reshape(k, -1).T  # (n^k, k)
    pos.sort(axis=1)
    weights = n ** np.arange(k - 1, -1, -1, dtype=np.int64)
    codes = pos.astype(np.int64) @ weights
    del pos
    lookup = np.full(n**k, -1, dtype=np.int64)
    lookup[combos @ weights] = np.arange(n_mon)
    idx = lookup[codes]
    exps = _exponents(n, k)
    fact = np.array([math.factorial(i) for i in range(k + 1)], dtype=float)
    mult = math.factorial(k) / np.prod(fact[exps], axis=1)
    idx.setflags(write=False)
    mult.setflags(write=False)
    return idx, mult


def kron_to_monomials(coef: np.ndarray, n: int, k: int) -> np.ndarray:
    """Monomial coefficients of ``coef @ x^[k]`` (any coefficient, symmetric or not).

    Args:
        coef: ``(n_out, n**k)`` or ``(n**k,)``.
        n: number of variables.
        k: degree.

    Returns:
        ``(n_out, N_k)`` (or ``(N_k,)``) coefficients in the order of :func:`monomial_exponents`.
    """
    c = np.asarray(coef, dtype=float)
    single = c.ndim == 1
    c2 = np.atleast_2d(c)
    idx, mult = _kron_index(n, k)
    out = np.stack([np.bincount(idx, weights=row, minlength=mult.size) for row in c2])
    return out[0] if single else out


def monomials_to_kron(mono: np.ndarray, n: int, k: int) -> np.ndarray:
    """Symmetric Kronecker coefficients of a degree-``k`` polynomial given by monomials.

    Args:
        mono: ``(n_out, N_k)`` (or ``(N_k,)``) in the order of :func:`monomial_exponents`.
        n: number of variables.
        k: degree.

    Returns:
        ``(n_out, n**k)`` (or ``(n**k,)``) symmetric coefficients:
        each monomial coefficient spread evenly over its ``k!/prod(alpha!)`` positions.
    """
    m = np.asarray(mono, dtype=float)
    idx, mult = _kron_index(n, k)
    if m.shape[-1] != mult.size:
        raise FjrError(
            f"degree-{k} monomials in {n} variables: expected {mult.size}, got {m.shape[-1]}"
        )
    return (m / mult)[..., idx]


# --------------------------------------------------------------------------------------
# Truncated multivariate polynomials
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Basis:
    """Graded monomial basis of all monomials of degree ``<= degree`` in ``n`` variables."""

    n: int
    degree: int
    exps: np.ndarray  # (M, n)
    start: tuple[int, ...]  # start[d] = index of the first degree-d monomial; start[D+1] = M


@lru_cache(maxsize=64)
def _basis(n: int, degree: int) -> _Basis:
    blocks = [_exponents(n, d) for d in range(degree + 1)]
    start = [0]
    for b in blocks:
        start.append(start[-1] + b.shape[0])
    exps = np.concatenate(blocks, axis=0)
    exps.setflags(write=False)
    return _Basis(n, degree, exps, tuple(start))


def _void_keys(exps: np.ndarray) -> np.ndarray:
    arr = np.ascontiguousarray(exps.astype(np.uint8))
    return arr.view(np.dtype((np.void, arr.shape[1]))).ravel()


def _lookup(basis: _Basis, degree: int, exps: np.ndarray) -> np.ndarray:
    """Indices (in ``basis``) of the degree-``degree`` monomials with exponents ``exps``."""
    lo, hi = basis.start[degree], basis.start[degree + 1]
    block = _void_keys(basis.exps[lo:hi])
    order = np.argsort(block)
    pos = np.searchsorted(block[order], _void_keys(exps))
    return lo + order[pos]


@lru_cache(maxsize=32)
def _product_matrix(n: int, degree: int) -> tuple[np.ndarray, np.ndarray, sp.csr_matrix]:
    """Pairs ``(ia, ib)`` with ``deg a + deg b <= degree``; sparse map pairs -> product monomial."""
    basis = _basis(n, degree)
    ia_all, ib_all, ic_all = [], [], []
    for da in range(degree + 1):
        ra = np.arange(basis.start[da], basis.start[da + 1])
        for db in range(degree + 1 - da):
            rb = np.arange(basis.start[db], basis.start[db + 1])
            ia, ib = (g.ravel() for g in np.meshgrid(ra, rb, indexing="ij"))
            ic = _lookup(basis, da + db, basis.exps[ia] + basis.exps[ib])
            ia_all.append(ia)
            ib_all.append(ib)
            ic_all.append(ic)
    ia = np.concatenate(ia_all)
    ib = np.concatenate(ib_all)
    ic = np.concatenate(ic_all)
    n_mon = basis.exps.shape[0]
    mat = sp.csr_matrix((np.ones(ia.size), (ic, np.arange(ia.size))), shape=(n_mon, ia.size))
    return ia, ib, mat


@lru_cache(maxsize=64)
def _derivative_map(n: int, degree: int, var: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For d/dx_var: source indices, target indices (in the degree-1 lower basis) and factors."""
    basis = _basis(n, degree)
    src = np.nonzero(basis.exps[:, var] > 0)[0]
    factors = basis.exps[src, var].astype(float)
    new = basis.exps[src].copy()
    new[:, var] -= 1
    lower = _basis(n, max(degree - 1, 0))
    tgt = np.empty(src.size, dtype=np.int64)
    degs = new.sum(axis=1)
    for d in np.unique(degs):
        sel = degs == d
        tgt[sel] = _lookup(lower, int(d), new[sel])
    return src, tgt, factors


class TaylorPoly:
    """Truncated multivariate vector polynomial ``p: R^n -> R^n_out`` of total degree ``<= degree``.

    All operations are those of truncated power series (exact up to floating-point
    rounding of the coefficient arithmetic; no finite differences, no FFTs):
    terms of degree above ``degree`` are dropped.  Binary operations between
    polynomials of different truncation degree truncate to the smaller one; a
    1-output polynomial broadcasts against an ``n_out``-output one.

    Coefficients are stored densely as ``coef`` of shape ``(n_out, M)`` over the
    graded monomial basis (degree 0, 1, ..., ``degree``; each degree in
    :func:`monomial_exponents` order), ``M = C(n + degree, degree)``.

    Example:
        >>> x = variables(2, 5)            # x[0], x[1] truncated at degree 5
        >>> p = x[1] ** 2 * (x[0] + 0.3).sin()
        >>> p.to_kron(3).shape
        (1, 8)
    """

    __array_ufunc__ = None  # let ndarray @ / + / * defer to the reflected methods here

    def __init__(self, coef: np.ndarray, n_vars: int, degree: int) -> None:
        """Wrap coefficients ``coef`` (``(n_out, M)`` or ``(M,)``) over the graded basis."""
        c = np.asarray(coef, dtype=float)
        if c.ndim == 1:
            c = c[None, :]
        basis = _basis(int(n_vars), int(degree))
        if c.ndim != 2 or c.shape[1] != basis.exps.shape[0]:
            raise FjrError(
                f"TaylorPoly in {n_vars} variables of degree {degree} needs {basis.exps.shape[0]} "
                f"coefficients per output, got shape {c.shape}"
            )
        self.coef = c
        self.n_vars = int(n_vars)
        self.degree = int(degree)

    # ---- construction -------------------------------------------------------------
    @classmethod
    def constant(cls, value: float | np.ndarray, n_vars: int, degree: int) -> TaylorPoly:
        """Constant polynomial(s) with value ``value`` (scalar or ``(n_out,)``)."""
        v = np.atleast_1d(np.asarray(value, dtype=float))
        coef = np.zeros((v.size, _basis(n_vars, degree).exps.shape[0]))
        coef[:, 0] = v
        return cls(coef, n_vars, degree)

    @classmethod
    def from_kron(cls, coefs: Mapping[int, np.ndarray], n_vars: int, degree: int) -> TaylorPoly:
        """Polynomial from Kronecker coefficients ``{k: (n_out, n**k)}``; higher k dropped."""
        basis = _basis(n_vars, degree)
        rows = None
        for c in coefs.values():
            c2 = np.atleast_2d(np.asarray(c, dtype=float))
            rows = c2.shape[0] if rows is None else rows
        out = np.zeros((rows or 1, basis.exps.shape[0]))
        for k, c in coefs.items():
            if k <= degree:
                c2 = np.atleast_2d(np.asarray(c, dtype=float))
                out[:, basis.start[k] : basis.start[k + 1]] += kron_to_monomials(c2, n_vars, k)
        return cls(out, n_vars, degree)

    @classmethod
    def from_monomials(
        cls, terms: Sequence[Mapping[tuple[int, ...], float]], n_vars: int, degree: int
    ) -> TaylorPoly:
        """Polynomial from one ``{(a1..an): c}`` dict per output (higher terms dropped)."""
        basis = _basis(n_vars, degree)
        out = np.zeros((len(terms), basis.exps.shape[0]))
        for r, row in enumerate(terms):
            for alpha, c in row.items():
                a = np.asarray(alpha, dtype=np.int64).reshape(1, -1)
                if a.shape[1] != n_vars or np.any(a < 0):
                    raise FjrError(f"bad exponent {alpha} for {n_vars} variables")
                d = int(a.sum())
                if d <= degree:
                    out[r, _lookup(basis, d, a)[0]] += float(c)
        return cls(out, n_vars, degree)

    # ---- basic properties ---------------------------------------------------------
    @property
    def n_out(self) -> int:
        """Number of outputs."""
        return self.coef.shape[0]

    def __len__(self) -> int:
        return self.n_out

    def __repr__(self) -> str:
        return f"TaylorPoly(n_vars={self.n_vars}, degree={self.degree}, n_out={self.n_out})"

    def __getitem__(self, item: int | slice | Sequence[int]) -> TaylorPoly:
        rows = self.coef[item]
        return TaylorPoly(np.atleast_2d(rows), self.n_vars, self.degree)

    def truncate(self, degree: int) -> TaylorPoly:
        """The same polynomial truncated to a lower degree."""
        if degree >= self.degree:
            return self
        m = _basis(self.n_vars, degree).exps.shape[0]
        return TaylorPoly(self.coef[:, :m].copy(), self.n_vars, degree)

    def homogeneous(self, k: int) -> np.ndarray:
        """Monomial coefficients ``(n_out, N_k)`` of the degree-``k`` part."""
        b = _basis(self.n_vars, self.degree)
        if k > self.degree:
            raise FjrError(f"degree {k} exceeds the truncation degree {self.degree}")
        return self.coef[:, b.start[k] : b.start[k + 1]].copy()

    def homogeneous_view(self, k: int) -> np.ndarray:
        """Read-only view ``(n_out, N_k)`` of the degree-``k`` monomial coefficients (no copy)."""
        b = _basis(self.n_vars, self.degree)
        if k > self.degree:
            raise FjrError(f"degree {k} exceeds the truncation degree {self.degree}")
        view = self.coef[:, b.start[k] : b.start[k + 1]]
        view.flags.writeable = False
        return view

    def to_kron(self, k: int) -> np.ndarray:
        """Symmetric Kronecker coefficient matrix ``(n_out, n**k)`` of the degree-``k`` part."""
        return monomials_to_kron(self.homogeneous(k), self.n_vars, k)

    def to_monomials(self) -> list[dict[tuple[int, ...], float]]:
        """One ``{(a1..an): c}`` dict per output with the nonzero coefficients."""
        exps = _basis(self.n_vars, self.degree).exps
        return [
            {tuple(int(a) for a in exps[i]): float(row[i]) for i in np.nonzero(row)[0]}
            for row in self.coef
        ]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Evaluate at ``x`` (``(n,)`` -> ``(n_out,)``; ``(N, n)`` -> ``(N, n_out)``)."""
        pts, single = _as_points(x)
        if pts.shape[1] != self.n_vars:
            raise FjrError(f"x has {pts.shape[1]} entries, polynomial has {self.n_vars} variables")
        exps = _basis(self.n_vars, self.degree).exps
        mono = np.prod(pts[:, None, :] ** exps[None, :, :], axis=2)  # (N, M)
        out = mono @ self.coef.T
        return out[0] if single else out

    # ---- arithmetic ---------------------------------------------------------------
    def _coerce(self, other: object) -> TaylorPoly | None:
        if isinstance(other, TaylorPoly):
            if other.n_vars != self.n_vars:
                raise FjrError("polynomials in different numbers of variables")
            return other
        if np.isscalar(other) or isinstance(other, np.ndarray | list | tuple):
            return TaylorPoly.constant(np.asarray(other, dtype=float), self.n_vars, self.degree)
        return None

    @staticmethod
    def _align(a: TaylorPoly, b: TaylorPoly) -> tuple[np.ndarray, np.ndarray, int]:
        d = min(a.degree, b.degree)
        return a.truncate(d).coef, b.truncate(d).coef, d

    def __add__(self, other: object) -> TaylorPoly:
        o = self._coerce(other)
        if o is None:
            return NotImplemented
        a, b, d = self._align(self, o)
        return TaylorPoly(a + b, self.n_vars, d)

    __radd__ = __add__

    def __neg__(self) -> TaylorPoly:
        return TaylorPoly(-self.coef, self.n_vars, self.degree)

    def __sub__(self, other: object) -> TaylorPoly:
        o = self._coerce(other)
        if o is None:
            return NotImplemented
        return self + (-o)

    def __rsub__(self, other: object) -> TaylorPoly:
        o = self._coerce(other)
        if o is None:
            return NotImplemented
        return o + (-self)

    def __mul__(self, other: object) -> TaylorPoly:
        if np.isscalar(other):
            return TaylorPoly(self.coef * float(other), self.n_vars, self.degree)  # type: ignore[arg-type]
        o = self._coerce(other)
        if o is None:
            return NotImplemented
        a, b, d = self._align(self, o)
        ia, ib, mat = _product_matrix(self.n_vars, d)
        vals = a[:, ia] * b[:, ib]  # (rows, pairs)
        return TaylorPoly(np.asarray((mat @ vals.T).T), self.n_vars, d)

    __rmul__ = __mul__

    def __truediv__(self, other: object) -> TaylorPoly:
        if np.isscalar(other):
            return TaylorPoly(self.coef / float(other), self.n_vars, self.degree)  # type: ignore[arg-type]
        o = self._coerce(other)
        if o is None:
            return NotImplemented
        return self * o.reciprocal()

    def __rtruediv__(self, other: object) -> TaylorPoly:
        o = self._coerce(other)
        if o is None:
            return NotImplemented
        return o * self.reciprocal()

    def __pow__(self, power: int) -> TaylorPoly:
        if not isinstance(power, int | np.integer) or power < 0:
            raise FjrError("TaylorPoly ** needs a non-negative integer power")
        out = TaylorPoly.constant(np.ones(self.n_out), self.n_vars, self.degree)
        base = self
        p = int(power)
        while p:
            if p & 1:
                out = out * base
            p >>= 1
            if p:
                base = base * base
        return out

    def __matmul__(self, other: object) -> TaylorPoly:
        return NotImplemented

    def __rmatmul__(self, matrix: object) -> TaylorPoly:
        """Output map: ``(M @ p)(x) = M p(x)``, ``M``: ``(k, n_out)``/``(n_out,)``."""
        m = np.asarray(matrix, dtype=float)
        if m.ndim == 1:
            m = m[None, :]
        if m.shape[-1] != self.n_out:
            raise FjrError(f"matrix of shape {m.shape} cannot map {self.n_out} outputs")
        return TaylorPoly(m @ self.coef, self.n_vars, self.degree)

    def dot(self, c: np.ndarray) -> TaylorPoly:
        """Scalar polynomial ``c^T p(x)``."""
        return np.asarray(c, dtype=float).reshape(1, -1) @ self

    def sum(self) -> TaylorPoly:
        """Sum of the outputs (1-output polynomial)."""
        return TaylorPoly(self.coef.sum(axis=0, keepdims=True), self.n_vars, self.degree)

    # ---- calculus -----------------------------------------------------------------
    def diff(self, var: int) -> TaylorPoly:
        """Partial derivative w.r.t. ``x_var``, exact to degree ``degree - 1`` (its degree)."""
        if not 0 <= var < self.n_vars:
            raise FjrError(f"variable index {var} out of range for {self.n_vars} variables")
        d_new = max(self.degree - 1, 0)
        src, tgt, factors = _derivative_map(self.n_vars, self.degree, var)
        out = np.zeros((self.n_out, _basis(self.n_vars, d_new).exps.shape[0]))
        np.add.at(out, (slice(None), tgt), self.coef[:, src] * factors)
        return TaylorPoly(out, self.n_vars, d_new)

    def jacobian(self) -> list[TaylorPoly]:
        """``[d p / d x_i for i in range(n)]`` (each with ``n_out`` outputs)."""
        return [self.diff(i) for i in range(self.n_vars)]

    # ---- series composition ---------------------------------------------------------
    def compose_series(self, series: Callable[[np.ndarray, int], np.ndarray]) -> TaylorPoly:
        """``phi(p(x))`` for an analytic scalar ``phi`` applied to every output.

        ``series(c, D)`` must return the Taylor coefficients ``phi^(j)(c)/j!`` for
        ``j = 0..D`` as an array of shape ``(n_out, D+1)`` at the constant terms ``c``
        (``(n_out,)``).  With ``q = p - p(0)`` (no constant term, so ``q**j`` has no
        terms below degree ``j``): ``phi(p) = sum_{j<=D} a_j q**j`` exactly to degree ``D``.
        """
        d = self.degree
        c0 = self.coef[:, 0].copy()
        q = TaylorPoly(self.coef.copy(), self.n_vars, d)
        q.coef[:, 0] = 0.0
        a = np.asarray(series(c0, d), dtype=float).reshape(self.n_out, d + 1)
        out = np.zeros_like(self.coef)
        out[:, 0] = a[:, 0]
        power = None
        for j in range(1, d + 1):
            power = q if power is None else power * q
            out += a[:, j : j + 1] * power.coef
        return TaylorPoly(out, self.n_vars, d)

    def sin(self) -> TaylorPoly:
        """``sin`` of every output (exact truncated series)."""
        return self.compose_series(_trig_series(0))

    def cos(self) -> TaylorPoly:
        """``cos`` of every output (exact truncated series)."""
        return self.compose_series(_trig_series(1))

    def reciprocal(self) -> TaylorPoly:
        """``1 / p`` of every output (exact truncated series; needs ``p(0) != 0``).

        Raises:
            FjrError: if some output has a zero constant term.
        """
        if np.any(self.coef[:, 0] == 0):
            raise FjrError(
                "reciprocal of a polynomial with zero constant term is not a power series"
            )

        def series(c: np.ndarray, d: int) -> np.ndarray:
            j = np.arange(d + 1)
            return (-1.0) ** j[None, :] / c[:, None] ** (j[None, :] + 1)

        return self.compose_series(series)

    def sqrt(self) -> TaylorPoly:
        """``sqrt(p)`` of every output (exact truncated series; needs ``p(0) > 0``).

        Raises:
            FjrError: if some output has a non-positive constant term.
        """
        if np.any(self.coef[:, 0] <= 0):
            raise FjrError("sqrt needs a positive constant term")

        def series(c: np.ndarray, d: int) -> np.ndarray:
            binom = np.ones(d + 1)  # binom(1/2, j)
            for j in range(1, d + 1):
                binom[j] = binom[j - 1] * (0.5 - (j - 1)) / j
            j = np.arange(d + 1)
            return binom[None, :] * c[:, None] ** (0.5 - j[None, :])

        return self.compose_series(series)

    def exp(self) -> TaylorPoly:
        """``exp`` of every output (exact truncated series)."""

        def series(c: np.ndarray, d: int) -> np.ndarray:
            fact = np.array([math.factorial(j) for j in range(d + 1)], dtype=float)
            return np.exp(c)[:, None] / fact[None, :]

        return self.compose_series(series)


def _trig_series(shift: int) -> Callable[[np.ndarray, int], np.ndarray]:
    """Taylor coefficients of sin (shift 0) or cos (shift 1) at ``c``: ``sin^(j+shift)(c)/j!``."""

    def series(c: np.ndarray, d: int) -> np.ndarray:
        s, co = np.sin(c), np.cos(c)
        cycle = [s, co, -s, -co]  # derivatives of sin: sin, cos, -sin, -cos
        fact = np.array([math.factorial(j) for j in range(d + 1)], dtype=float)
        return np.stack([cycle[(j + shift) % 4] / fact[j] for j in range(d + 1)], axis=1)

    return series


def variables(n: int, degree: int) -> TaylorPoly:
    """The identity map ``x -> x`` as an ``n``-output polynomial (``variables(n, D)[i]``: x_i)."""
    if n < 1 or degree < 1:
        raise FjrError("variables needs n >= 1 and degree >= 1")
    basis = _basis(n, degree)
    coef = np.zeros((n, basis.exps.shape[0]))
    coef[np.arange(n), basis.start[1] + np.arange(n)] = 1.0  # degree-1 block is x1..xn in order
    return TaylorPoly(coef, n, degree)


def stack(polys: Iterable[TaylorPoly | float]) -> TaylorPoly:
    """Stack polynomials (and scalar constants) into one multi-output polynomial."""
    items = list(polys)
    ref = next((p for p in items if isinstance(p, TaylorPoly)), None)
    if ref is None:
        raise FjrError("stack needs at least one TaylorPoly")
    deg = min(p.degree for p in items if isinstance(p, TaylorPoly))
    rows = []
    for p in items:
        tp = p if isinstance(p, TaylorPoly) else TaylorPoly.constant(float(p), ref.n_vars, deg)
        if tp.n_vars != ref.n_vars:
            raise FjrError("stack: polynomials in different numbers of variables")
        rows.append(tp.truncate(deg).coef)
    return TaylorPoly(np.concatenate(rows, axis=0), ref.n_vars, deg)

"""Homogeneous polynomials over their distinct monomials: the storage of the Taylor HJI solver.

A degree-``k`` form in ``n`` variables is stored as its ``N_k = C(n+k-1, k)`` monomial
coefficients ``c_alpha`` (``p(x) = sum c_alpha x^alpha``), in the order of the sorted index
tuples ``i_1 <= ... <= i_k`` (``itertools.combinations_with_replacement``; the order of
:func:`~fjr_mj.controllers.polynomial.monomial_exponents` and of :class:`TaylorPoly`'s degree
blocks). Two facts of that order carry the whole module:

* the monomials in the variables ``i..n-1`` only are the contiguous tail of the list, and
* the monomials ``x_i^p * (tail over i+1..)`` form contiguous blocks, ``p = k`` first.

:class:`MonomialTables` holds the index maps of one ``(n, degree)`` (multiplication by
``x_j``, removal of a factor, multinomial counts); :func:`mul_sum` multiplies polynomials,
:func:`substitute` applies a linear change of variables ``p(M y)`` and :func:`lie_solve`
solves ``(L_T + s) w = r`` for the Lie derivative ``L_T w = grad w . (T y)`` along an upper
triangular ``T`` (a Schur factor) by recursion over the leading variable. The maths:
docs/design.md, section 'Symmetric storage of the HJI solver'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.linalg.lapack import ztrsyl, ztrtrs

from fjr_mj.errors import FjrError

__all__ = [
    "n_monomials",
    "MonomialTables",
    "PairMatrix",
    "mul_sum",
    "substitute",
    "schur_pairs",
    "lie_solve",
    "basis_values",
]

#: Entries (complex) of the largest temporary block the chunked kernels build.
CHUNK = 1 << 17


def n_monomials(n: int, k: int) -> int:
    """Number ``C(n+k-1, k)`` of degree-``k`` monomials in ``n`` variables (1 for ``k = 0``)."""
    return math.comb(n + k - 1, k) if n > 0 else int(k == 0)


def _tail_start(n: int, k: int) -> np.ndarray:
    """``start[i]`` (``i = 0..n``): index of the first degree-``k`` monomial in ``x_i..x_{n-1}``."""
    return np.array([n_monomials(n, k) - n_monomials(n - i, k) for i in range(n + 1)], np.int64)


@dataclass
class MonomialTables:
    """Index maps of the monomial bases of degrees ``0..degree`` in ``n`` variables.

    Attributes:
        tup[D]: ``(N_D, D)`` sorted variable indices of each monomial.
        start[D]: ``(n+1,)`` tail offsets (:func:`_tail_start`).
        up[m]: ``(n, N_m)``: index in degree ``m+1`` of ``x_j * (monomial beta)``, ``m < degree``.
        count[m]: ``(n, N_m)`` exponent of ``x_j`` in each degree-``m`` monomial.
        dn: (while building) ``(N_D, D)``: index in degree ``D-1`` of the monomial with the
            factor at sorted position ``s`` removed.
        mult[D]: ``(N_D,)`` multinomial counts ``D! / prod(alpha!)``.
        fvar[D], fdn[D], fstart[D]: the distinct factors of every degree-``D`` monomial, flat
            (monomial by monomial): variable, removal index, and where each monomial's run
            starts (``N_D + 1`` offsets).
    """

    n: int
    degree: int
    tup: list[np.ndarray] = field(default_factory=list)
    start: list[np.ndarray] = field(default_factory=list)
    up: list[np.ndarray] = field(default_factory=list)
    count: list[np.ndarray] = field(default_factory=list)
    dn: list[np.ndarray] = field(default_factory=list)
    mult: list[np.ndarray] = field(default_factory=list)
    fvar: list[np.ndarray] = field(default_factory=list)
    fdn: list[np.ndarray] = field(default_factory=list)
    fstart: list[np.ndarray] = field(default_factory=list)

    @classmethod
    def build(cls, n: int, degree: int) -> MonomialTables:
        """All the maps for degrees ``0..degree`` (memory about ``(n + 2 degree)`` int64 per
        monomial of degree ``degree - 1`` plus ``2 degree`` per monomial of ``degree``)."""
        if n < 1 or degree < 0:
            raise FjrError(f"monomial tables need n >= 1 and degree >= 0, got {n}, {degree}")
        t = cls(n, degree)
        dt = np.int16 if n < 32000 else np.int32
        t.tup.append(np.zeros((1, 0), dtype=dt))
        t.dn.append(np.zeros((1, 0), dtype=np.int32))
        for d in range(degree + 1):
            t.start.append(_tail_start(n, d))
        for d in range(1, degree + 1):
            t._add_degree(d, dt)
        for d in range(degree + 1):
            tup = t.tup[d]
            run = np.ones(tup.shape[0], dtype=np.float64)
            denom = np.ones(tup.shape[0], dtype=np.float64)
            for s in range(1, d):
                same = tup[:, s] == tup[:, s - 1]
                run = np.where(same, run + 1.0, 1.0)
                denom *= run
            t.mult.append(math.factorial(d) / denom)
        t.dn = []  # only needed to build fdn
        for m in range(degree):
            t.up.append(t._up_table(m))
            cnt = np.zeros((n, t.tup[m].shape[0]), dtype=np.int8)
            for s in range(m):
                np.add.at(cnt, (t.tup[m][:, s].astype(np.int64), np.arange(cnt.shape[1])), 1)
            t.count.append(cnt)
        for d in range(degree // 2 + 1, degree + 1):
            t.tup[d] = None  # type: ignore[call-overload]  # products use the smaller factor
        return t

    def _add_degree(self, d: int, dt: type) -> None:
        """Degree ``d`` as the blocks ``(i, tail of degree d-1 over i..)``; the removal map from
        the same blocks: dropping the leading ``i`` gives the tail monomial, dropping a later
        factor gives ``(i, tail with that factor dropped)``."""
        n = self.n
        prev, st = self.tup[d - 1], self.start[d - 1]
        counts = [prev.shape[0] - int(st[i]) for i in range(n)]
        lead = np.repeat(np.arange(n, dtype=dt), counts)
        src = np.concatenate([np.arange(st[i], prev.shape[0], dtype=np.int32) for i in range(n)])
        tup = np.empty((src.size, d), dtype=dt)
        tup[:, 0] = lead
        tup[:, 1:] = prev[src]
        self.tup.append(tup)
        dn = np.empty((src.size, d), dtype=np.int32)
        dn[:, 0] = src
        if d > 1:
            shift = (st - self.start[d - 2]).astype(np.int32)[lead]  # block start, old and new
            for s in range(1, d):
                dn[:, s] = self.dn[d - 1][src, s - 1]
                dn[:, s] += shift
            del shift
        mask = np.ones(tup.shape, dtype=bool)
        mask[:, 1:] = tup[:, 1:] != tup[:, :-1]
        self.dn[d - 1] = None  # type: ignore[call-overload]  # only the last degree is needed
        self.dn.append(dn)
        if not self.fvar:
            self.fvar.append(np.zeros(0, np.int16))
            self.fdn.append(np.zeros(0, np.int32))
            self.fstart.append(np.zeros(2, np.int32))
        self.fvar.append(tup[mask])
        self.fdn.append(dn[mask].astype(np.int32))
        self.fstart.append(np.concatenate([[0], np.cumsum(mask.sum(axis=1))]).astype(np.int32))

    def _up_table(self, m: int) -> np.ndarray:
        """``up[j, beta] = rank(beta + e_j)``: with ``R_j`` the number of factors ``> j``,
        ``rank(alpha) = sum_j C(R_j - 1 + n-j-1, n-j-1) [R_j >= 1]`` and ``x_j`` raises
        ``R_l`` by one for every ``l < j``."""
        n, tup = self.n, self.tup[m]
        nm = tup.shape[0]
        out = np.empty((n, nm), dtype=np.int32 if self.n * nm < 2**31 else np.int64)
        acc = np.arange(nm, dtype=np.int64)
        out[0] = acc
        for j in range(1, n):
            l_ = j - 1
            r = (tup > l_).sum(axis=1) if m else np.zeros(nm, dtype=np.int64)
            tab = np.array(
                [0] + [math.comb(rr - 1 + n - l_ - 1, n - l_ - 1) for rr in range(1, m + 2)],
                dtype=np.int64,
            )
            acc = acc + tab[r + 1] - tab[r]
            out[j] = acc
        return out

    def size(self, k: int, first: int = 0) -> int:
        """Number of degree-``k`` monomials in the variables ``first..n-1``."""
        return self.sizes[k][first]

    @property
    def sizes(self) -> list[list[int]]:
        """``sizes[k][first]``: :meth:`size` as a table (``k <= degree``, ``first <= n``)."""
        got = self.__dict__.get("_sizes")
        if got is None:
            got = [[n_monomials(self.n - i, k) for i in range(self.n + 1)] for k in
                   range(self.degree + 1)]  # fmt: skip
            self.__dict__["_sizes"] = got
        return got


# --------------------------------------------------------------------------------------
# Products, gradients, evaluation
# --------------------------------------------------------------------------------------


def product_index(tab: MonomialTables, a: int, b: int, rows: slice) -> np.ndarray:
    """``(rows, N_b)``: index in degree ``a+b`` of (monomial alpha of degree a) * (beta of b)."""
    tup = tab.tup[a][rows]
    idx = np.broadcast_to(np.arange(tab.size(b), dtype=np.int64), (tup.shape[0], tab.size(b)))
    for t in range(a):
        idx = tab.up[b + t][tup[:, t].astype(np.int64)[:, None], idx]
    return np.ascontiguousarray(idx)


def mul_sum(tab: MonomialTables, p: np.ndarray, q: np.ndarray, a: int, b: int) -> np.ndarray:
    """Monomial coefficients of ``sum_r p_r(x) q_r(x)`` (``p`` ``(R, N_a)``, ``q`` ``(R, N_b)``).

    The outer products ``p^T q`` (one BLAS call per chunk of alpha) are added into the product
    monomials with ``bincount``; real inputs only.
    """
    if a > b:
        p, q, a, b = q, p, b, a
    nb = tab.size(b)
    out = np.zeros(tab.size(a + b))
    if p.shape[0] == 0:
        return out
    if a == 0:
        out += p[:, 0] @ q
        return out
    na = tab.size(a)
    step = max(1, CHUNK // max(nb, 1))
    for lo in range(0, na, step):
        sl = slice(lo, min(na, lo + step))
        prod = p[:, sl].T @ q  # (rows, N_b)
        idx = product_index(tab, a, b, sl)
        out += np.bincount(idx.ravel(), weights=prod.ravel(), minlength=out.size)
    return out


def gradient(tab: MonomialTables, c: np.ndarray, k: int) -> np.ndarray:
    """``(n, N_{k-1})``: monomial coefficients of ``d p / d x_j`` for ``p`` of degree ``k``:
    ``(beta_j + 1) c[beta + e_j]``."""
    out = c[tab.up[k - 1]]
    out *= tab.count[k - 1] + np.int8(1)
    return out


def basis_values(x: np.ndarray, k: int, start: list[np.ndarray] | None = None) -> np.ndarray:
    """All degree-``k`` monomials at the points ``x`` ``(N, n)`` -> ``(N, N_k)`` (canonical order).

    Degree ``k`` is the concatenation over ``i`` of ``x_i`` times the degree-``k-1`` monomials in
    ``x_i..x_{n-1}`` (a tail block), so each degree costs ``n`` products of contiguous blocks.
    """
    npts, n = x.shape
    out = np.ones((npts, 1))
    for d in range(1, k + 1):
        st = _tail_start(n, d - 1) if start is None else start[d - 1]
        out = np.concatenate([x[:, i : i + 1] * out[:, st[i] :] for i in range(n)], axis=1)
    return out


# --------------------------------------------------------------------------------------
# Linear change of variables p(M y)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PairMatrix:
    """An ``(n, n)`` matrix with nonzeros only at ``(a, a)`` and ``(partner[a], a)`` (a block
    diagonal of 1x1 and 2x2 blocks, e.g. the rotation from a real to a complex Schur form)."""

    diag: np.ndarray  # (n,) M[a, a]
    off: np.ndarray  # (n,) M[partner[a], a] (0 without a partner)
    partner: np.ndarray  # (n,) partner index (a itself without one)

    @classmethod
    def from_dense(cls, mat: np.ndarray, partner: np.ndarray) -> PairMatrix:
        idx = np.arange(mat.shape[0])
        off = np.where(partner != idx, mat[partner, idx], 0.0)
        return cls(mat[idx, idx].copy(), off, partner.copy())

    def dense(self) -> np.ndarray:
        n = self.diag.size
        out = np.zeros((n, n), dtype=np.result_type(self.diag, self.off))
        idx = np.arange(n)
        out[self.partner, idx] += self.off
        out[idx, idx] = self.diag
        return out


def substitute(
    tab: MonomialTables, c: np.ndarray, mat: np.ndarray | PairMatrix, k: int
) -> np.ndarray:
    """Monomial coefficients of ``p(M y)`` for ``p`` of degree ``k`` (coefficients ``c``).

    With the symmetric tensor ``S = c / mult`` the result is ``S`` contracted with ``M`` along
    every mode. The modes are contracted one at a time; the partial results are symmetric in
    the contracted and in the remaining modes, stored as rows (sorted prefixes of new indices,
    the last one ``l``) of tensors over the remaining modes (sorted), and only new indices
    ``>= l`` are formed. The rows are processed depth-first in chunks (memory: a few
    :data:`CHUNK` blocks per mode), each prefix knowing where its completions sit in the
    output. Cost about ``sum_m N_(k-m) N_(m-1) n^2 / (k-m+1)`` multiply-adds for a dense ``M``
    (one BLAS product per chunk), two gathers per formed entry for a :class:`PairMatrix`.
    """
    n = tab.n
    mdt = np.result_type(mat.diag, mat.off) if isinstance(mat, PairMatrix) else mat.dtype
    out = np.zeros(tab.size(k), dtype=np.result_type(c, mdt, np.float64))
    h = (np.asarray(c) / tab.mult[k])[None, :]
    cums = {}
    for m in range(1, k + 1):
        cnt = np.array([n_monomials(n - a, m - 1) for a in range(n)], dtype=np.int64)
        cums[m] = np.concatenate([[0], np.cumsum(cnt)])
    _subst_level(tab, h, np.zeros(1, np.int64), np.zeros(1, np.int64), k, mat, cums, out)
    out *= tab.mult[k]
    return out


def _child_block(
    tab: MonomialTables, hc: np.ndarray, m: int, a_lo: int, a_hi: int, mat, dtype
) -> np.ndarray:
    """``(rows, a_hi - a_lo, N_{m-1})``: ``sum_j hc[r, up(j, b)] M[j, a]`` for ``a`` in range."""
    n, rows = tab.n, hc.shape[0]
    up = tab.up[m - 1]
    if isinstance(mat, PairMatrix):
        a = slice(a_lo, a_hi)
        blk = hc[:, up[a]] * mat.diag[a][None, :, None]
        blk += hc[:, up[mat.partner[a]]] * mat.off[a][None, :, None]
        return blk
    up_t = up.T
    nb = up_t.shape[0]
    mcol = mat[:, a_lo:a_hi]
    child = np.empty((rows, nb, a_hi - a_lo), dtype=dtype)
    b_step = max(1, CHUNK // (rows * n))
    for b_lo in range(0, nb, b_step):
        b_hi = min(nb, b_lo + b_step)
        g = hc[:, up_t[b_lo:b_hi]].reshape(-1, n)
        if not np.iscomplexobj(g) and np.iscomplexobj(mcol):
            blk = (g @ mcol.real) + 1j * (g @ mcol.imag)
        else:
            blk = g @ mcol
        child[:, b_lo:b_hi, :] = blk.reshape(rows, b_hi - b_lo, a_hi - a_lo)
    return child.transpose(0, 2, 1)


def _subst_level(
    tab: MonomialTables,
    h: np.ndarray,
    lb: np.ndarray,
    pos: np.ndarray,
    m: int,
    mat: np.ndarray | PairMatrix,
    cums: dict[int, np.ndarray],
    out: np.ndarray,
) -> None:
    """Contract one more mode of the rows ``h`` (``(r, N_m)``, lower bounds ``lb``, output
    offsets ``pos``) and recurse; at ``m = 0`` the rows are output entries."""
    if m == 0:
        out[pos] = h[:, 0]
        return
    n = tab.n
    order = np.argsort(lb, kind="stable")
    h, lb, pos = h[order], lb[order], pos[order]
    nb = tab.size(m - 1)
    cum = cums[m]
    step = max(1, CHUNK // (n * nb))
    for lo in range(0, h.shape[0], step):
        hi = min(h.shape[0], lo + step)
        hc, lbc, posc = h[lo:hi], lb[lo:hi], pos[lo:hi]
        l0 = int(lbc[0])
        a_step = max(1, CHUNK // ((hi - lo) * nb))
        for a_lo in range(l0, n, a_step):
            a_hi = min(n, a_lo + a_step)
            child = _child_block(tab, hc, m, a_lo, a_hi, mat, out.dtype)
            a = np.arange(a_lo, a_hi)
            keep = a[None, :] >= lbc[:, None]
            ch = child[keep]
            ch_lb = np.broadcast_to(a, keep.shape)[keep]
            ch_pos = (posc[:, None] + cum[a][None, :] - cum[lbc][:, None])[keep]
            del child
            if ch.shape[0]:
                _subst_level(tab, ch, ch_lb, ch_pos, m - 1, mat, cums, out)


def schur_pairs(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, PairMatrix, PairMatrix]:
    """Complex Schur form ``a = U T U^H`` with ``U = Q Z``: ``Q`` the real Schur vectors and
    ``Z`` the 2x2 rotations that triangularise the real form's 2x2 blocks.

    Returns ``(T, Q, Z, Z^H)`` (``Z`` as :class:`PairMatrix`), so that a change of variables
    by ``U`` is a real dense one by ``Q`` followed by a cheap pairwise one by ``Z``.
    """
    tr, q = sla.schur(np.asarray(a, dtype=float), output="real")
    t, u = sla.rsf2csf(tr, q)
    n = tr.shape[0]
    partner = np.arange(n)
    for j in range(n - 1):
        if tr[j + 1, j] != 0.0:
            partner[j], partner[j + 1] = j + 1, j
    z = q.T @ u
    zp = PairMatrix.from_dense(z, partner)
    zh = PairMatrix.from_dense(z.conj().T, partner)
    return t, q, zp, zh


# --------------------------------------------------------------------------------------
# (L_T + s) w = r for upper-triangular T
# --------------------------------------------------------------------------------------


@dataclass
class _LieContext:
    tab: MonomialTables
    t: np.ndarray  # (n, n) upper triangular, complex
    t_conj: np.ndarray
    triu: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)

    def quad_index(self, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if size not in self.triu:
            iu = np.triu_indices(size)
            self.triu[size] = (iu[0], iu[1], iu[0] == iu[1])
        return self.triu[size]


def lie_solve(tab: MonomialTables, t: np.ndarray, r: np.ndarray, k: int) -> np.ndarray:
    """Solve ``L_T w = r`` on degree-``k`` forms, ``L_T w = sum_{i<=j} T_ij y_j dw/dy_i``.

    ``T`` ``(n, n)`` upper triangular (complex Schur factor); the sums of ``k`` of its diagonal
    entries must be nonzero. Recursion over the leading variable (docs/design.md, section
    'Symmetric storage of the HJI solver'): with ``w = sum_p y_0^p Q_p(y_1..)``,
    ``(L_T' + p T_00 + s) Q_p = r_p - (p+1) (T_0,1: . y) Q_(p+1)`` for ``p = k..0``; degree-2
    blocks are triangular Sylvester equations (LAPACK ``ztrsyl``), degree 1 a triangular solve.
    Every block is solved in place in one copy of ``r``.
    """
    ctx = _LieContext(tab, np.asarray(t, dtype=complex), np.conj(np.asarray(t, dtype=complex)))
    w = np.array(r, dtype=complex)
    _lie_node(ctx, w, 0, k, 0.0)
    return w


def _lie_node(ctx: _LieContext, r: np.ndarray, i: int, k: int, s: complex) -> None:
    """Overwrite ``r`` with the solution of ``(L_{T[i:, i:]} + s) w = r`` (degree ``k``,
    variables ``i..n-1``)."""
    n = ctx.tab.n
    t = ctx.t
    if k == 0:
        r /= s
    elif i == n - 1:
        r /= k * t[i, i] + s
    elif k == 1:
        a = t[i:, i:].copy()
        a.flat[:: n - i + 1] += s
        x, info = ztrtrs(a, r, lower=0, trans=1)
        if info != 0:
            raise FjrError(f"ztrtrs failed (info={info})")
        r[:] = x
    elif k == 2:
        r[:] = _lie_quadratic(ctx, r, i, s)
    else:
        sizes = ctx.tab.sizes
        off = 0
        prev = None
        tii = t[i, i]
        for p in range(k, -1, -1):
            deg = k - p
            size = sizes[deg][i + 1]
            rp = r[off : off + size]
            if prev is not None:
                rp -= (p + 1) * _times_linear(ctx, prev, t[i], deg, i + 1)
            if deg == 0:
                rp /= s + p * tii
            else:
                _lie_node(ctx, rp, i + 1, deg, s + p * tii)
            off += size
            prev = rp


def _times_linear(
    ctx: _LieContext, q: np.ndarray, row: np.ndarray, deg: int, first: int
) -> np.ndarray:
    """``(sum_{j >= first} row_j y_j) * q`` for ``q`` of degree ``deg - 1`` in ``y_first..``:
    coefficient at gamma is ``sum_{j in gamma, distinct} row_j q[gamma - e_j]``."""
    tab = ctx.tab
    s0, s1 = int(tab.start[deg][first]), tab.sizes[deg][0]
    off = int(tab.start[deg - 1][first])
    fstart, fdn = tab.fstart[deg], tab.fdn[deg]
    if s1 - s0 < 2048:  # small: numpy
        f0 = int(fstart[s0])
        data = row[tab.fvar[deg][f0:]] * q[fdn[f0:] - off]
        return np.add.reduceat(data, fstart[s0:-1] - np.int32(f0))
    qg = np.zeros(tab.sizes[deg - 1][0], dtype=q.dtype)  # q in the global degree-(deg-1) order
    qg[off:] = q
    out = np.empty(s1 - s0, dtype=q.dtype)
    step = 1 << 16  # monomials per compiled sparse product (bounded temporaries)
    for lo in range(s0, s1, step):
        hi = min(s1, lo + step)
        f0, f1 = int(fstart[lo]), int(fstart[hi])
        indptr = fstart[lo : hi + 1] - np.int32(f0)
        mat = sp.csr_matrix((row[tab.fvar[deg][f0:f1]], fdn[f0:f1], indptr), (hi - lo, qg.size))
        out[lo - s0 : hi - s0] = mat @ qg
    return out


def _lie_quadratic(ctx: _LieContext, r: np.ndarray, i: int, s: complex) -> np.ndarray:
    """Degree 2: ``w = y^T X y`` and ``(T^T + s) X + X T = R`` (``R`` symmetric from ``r``)."""
    n = ctx.tab.n
    size = n - i
    iu0, iu1, diag = ctx.quad_index(size)
    rm = np.zeros((size, size), dtype=complex)
    rm[iu0, iu1] = r
    rm = 0.5 * (rm + rm.T)
    a = ctx.t_conj[i:, i:].copy()
    a.flat[:: size + 1] += np.conj(s)
    x, scale, info = ztrsyl(a, ctx.t[i:, i:], rm, trana="C", tranb="N")
    if info < 0:
        raise FjrError(f"ztrsyl failed (info={info})")
    if scale != 1.0:
        x = x / scale
    w = 2.0 * x[iu0, iu1]
    w[diag] *= 0.5
    return w

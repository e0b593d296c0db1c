"""Analytic link-side dynamics of the planar n-link chain on batches of states (pure numpy).

The chain of :mod:`fjr_mj.model` moves in the vertical x-z plane, hinges along y, gravity along
-z, angles relative (joint i turns link i against link i-1) and measured from hanging down, so
link a's absolute angle is φ_a = q_1 + ... + q_a (φ = S q, S the lower-triangular ones). Every
body of the MJCF that the links carry enters, as MuJoCo sees it with the motor speeds held at 0:

- link j: mass m_j at lc_j along the link, inertia about its COM max(I_j − m_j lc_j², 1e-12)
  (:data:`LINK_INERTIA_MIN`);
- rotor j+1 (j < n): a point mass of 1e-9 kg (:data:`ROTOR_MASS`) at joint j+1, that is l_j
  along link j, with 1e-12 kg m² (:data:`ROTOR_INERTIA`) turning with link j. Rotor 1 sits on
  the world axis and leaves the links alone.

With r_ba the lever of body b on φ_a (l_a for a below b's link, its COM or joint distance on
its own link, 0 beyond), the kinetic energy is ½ Σ_ab C_ab cos(φ_a − φ_b) φ_a' φ_b',
C = Σ_b m_b r_b r_bᵀ + diag(rotational inertias), and the potential's gradient
∂U/∂φ_a = G_a sin φ_a, G = g Σ_b m_b r_b. Lagrange's equations in φ (eq. C1):

    h_a = Σ_b C_ab [cos(φ_a − φ_b) φ_b'' + sin(φ_a − φ_b) φ_b'²] + G_a sin φ_a,

and on the joints T = Sᵀ h + fv q' = M(q) q'' + c(q, q') + g(q) + fv q' (eq. C2), the torque
the spring must deliver (:meth:`ChainJet.link_torque` of the controllers);
M = Sᵀ (C ∘ cos(φ_a − φ_b)) S (eq. C3).

Derivatives of T along the state's jet are exact Taylor coefficients (:class:`JetSeries`): the
jet q(t) = Σ_k q^(k) t^k / k! is a polynomial, sin and cos of the angle differences expand by
the recurrences k s_k = Σ_j j x_j c_(k−j), k c_k = −Σ_j j x_j s_(k−j) (eq. C4), and T's
products are Cauchy products. Every array carries a leading batch index m: a fixed number of
numpy operations per call, whatever m is, and each row's arithmetic is its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fjr_mj.params import RobotParams

__all__ = [
    "ROTOR_MASS",
    "ROTOR_INERTIA",
    "LINK_INERTIA_MIN",
    "ChainDynamics",
    "JetSeries",
    "ChainPoint",
    "rev_cumsum",
]

#: The MJCF's rotor mass, kg, and rotor inertia about its axis, kg m², and the floor of a link's
#: inertia about its COM, kg m² (the values of :mod:`fjr_mj.model`, which imports MuJoCo; a test
#: keeps them equal).
ROTOR_MASS = 1e-9
ROTOR_INERTIA = 1e-12
LINK_INERTIA_MIN = 1e-12


def rev_cumsum(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """y_i = Σ_{k≥i} x_k along ``axis`` (the product with Sᵀ, S the lower-triangular ones)."""
    return np.flip(np.cumsum(np.flip(x, axis), axis=axis), axis)


@dataclass(frozen=True)
class ChainDynamics:
    """The chain's constants C (n, n), G (n,) and fv (n,) (module docstring, eq. C1-C3).

    Build with :meth:`from_params`; the ``rotor_mass``, ``rotor_inertia`` and
    ``inertia_floor`` arguments default to the MJCF's bodies (0, 0, 0: the links alone).
    """

    n: int
    inertia: np.ndarray
    gravity: np.ndarray
    viscous: np.ndarray

    @classmethod
    def from_params(
        cls,
        params: RobotParams,
        *,
        rotor_mass: float = ROTOR_MASS,
        rotor_inertia: float = ROTOR_INERTIA,
        inertia_floor: float = LINK_INERTIA_MIN,
    ) -> ChainDynamics:
        n = params.n_links
        links = params.links
        levers, masses, spin = [], [], np.zeros(n)
        for j, lk in enumerate(links):
            r = np.zeros(n)
            r[:j] = [links[a].length for a in range(j)]
            r[j] = lk.com
            levers.append(r)
            masses.append(lk.mass)
            spin[j] += max(lk.inertia - lk.mass * lk.com**2, inertia_floor)
            if j + 1 < n:  # rotor j+2 (1-based) at joint j+2, carried by link j+1
                r = np.zeros(n)
                r[: j + 1] = [links[a].length for a in range(j + 1)]
                levers.append(r)
                masses.append(rotor_mass)
                spin[j] += rotor_inertia
        r_all, m_all = np.array(levers), np.array(masses)
        c = (r_all.T * m_all) @ r_all + np.diag(spin)
        g = params.world.gravity * (m_all @ r_all)
        fv = np.array([lk.viscous for lk in links])
        for a in (c, g, fv):
            a.setflags(write=False)
        return cls(n=n, inertia=c, gravity=g, viscous=fv)

    def at(self, q: np.ndarray, dq: np.ndarray) -> ChainPoint:
        """:class:`ChainPoint` at the states (q, q') ((m, n) arrays)."""
        return ChainPoint(self, q, dq)

    def series(self, jet: list[np.ndarray]) -> JetSeries:
        """:class:`JetSeries` of the polynomial jet [q, q', ...] ((m, n) arrays, at least 2)."""
        return JetSeries(self, jet)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q), kg m², (m, n, n) for q (m, n) (eq. C3)."""
        q = np.asarray(q, dtype=float)
        return self.series([q, np.zeros_like(q)]).mass_matrix()

    def torque(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """T(q, q', q'') = M q'' + c + g + fv q', N m, (m, n) (eq. C2)."""
        return self.series([np.asarray(x, dtype=float) for x in (q, dq, ddq)]).torque(0)


class JetSeries:
    """Taylor coefficients of T(t) = T(q(t), q'(t), q''(t)) along q(t) = Σ_k q^(k) t^k / k!.

    Args:
        dyn: the chain's constants.
        jet: [q, q', ...] as (m, n) arrays (derivatives beyond the last are 0); :meth:`append`
            adds the next one (coefficients already taken do not depend on it only if they
            are of degree below len(jet) − 2).

    :meth:`torque` (k) is T^(k)(0) / k!; the sin/cos series of the angles are extended on
    demand and kept (they depend on q, ..., q^(k) only).
    """

    def __init__(self, dyn: ChainDynamics, jet: list[np.ndarray]) -> None:
        self.dyn = dyn
        self._fact = [1.0]
        self._p: list[np.ndarray] = []  # φ coefficients p_k = S q^(k) / k!
        self._jet: list[np.ndarray] = []
        for x in jet:
            self.append(x)
        p0 = self._p[0]
        sp, cp = np.sin(p0), np.cos(p0)
        self._sp, self._cp = [sp], [cp]  # sin φ, cos φ series (m, n)
        # cos and sin of φ_a − φ_b, (m, n, n), from the angles' own (eq. C4 at degree 0)
        sa, ca, sb, cb = sp[:, :, None], cp[:, :, None], sp[:, None, :], cp[:, None, :]
        self._c = [ca * cb + sa * sb]
        self._s = [sa * cb - ca * sb]

    def append(self, x: np.ndarray) -> None:
        """Add the next derivative q^(k) (m, n) to the jet."""
        k = len(self._jet)
        if k >= len(self._fact):
            self._fact.append(self._fact[-1] * k)
        self._jet.append(x)
        self._p.append(np.cumsum(x, axis=-1) / self._fact[k] if k > 1 else np.cumsum(x, axis=-1))

    def _phi(self, k: int) -> np.ndarray | None:
        return self._p[k] if k < len(self._p) else None

    def _extend(self, k: int) -> None:
        """Sin/cos series of φ and of φ_a − φ_b up to degree k (eq. C4)."""
        while len(self._c) <= k:
            top = len(self._c)
            sc: Any = 0.0
            cc: Any = 0.0
            ss: Any = 0.0
            cs: Any = 0.0
            for j in range(1, top + 1):
                pj = self._phi(j)
                if pj is None:
                    continue
                jp = j * pj if j > 1 else pj
                dj = jp[:, :, None] - jp[:, None, :]
                sc = sc + dj * self._c[top - j]
                cc = cc - dj * self._s[top - j]
                ss = ss + jp * self._cp[top - j]
                cs = cs - jp * self._sp[top - j]
            if np.isscalar(sc):  # no derivative this high in the jet: the series stops
                zm, zv = np.zeros_like(self._c[0]), np.zeros_like(self._sp[0])
                self._s.append(zm)
                self._c.append(zm)
                self._sp.append(zv)
                self._cp.append(zv)
                continue
            inv = 1.0 / top
            self._s.append(sc * inv)
            self._c.append(cc * inv)
            self._sp.append(ss * inv)
            self._cp.append(cs * inv)

    def mass_matrix(self) -> np.ndarray:
        """M(q) at t = 0, (m, n, n) (eq. C3)."""
        h = self.dyn.inertia * self._c[0]
        return rev_cumsum(rev_cumsum(h, -1), -2)

    def _rate(self, d: int, k: int) -> np.ndarray | None:
        """Degree-k coefficient of φ^(d)(t): (k+1)...(k+d) p_(k+d), None when 0."""
        p = self._phi(k + d)
        if p is None:
            return None
        f = 1.0
        for i in range(1, d + 1):
            f *= k + i
        return p * f if f != 1.0 else p

    def torque(self, k: int) -> np.ndarray:
        """T^(k)(0) / k!, N m / s^k, (m, n) (eq. C1-C2 expanded along the jet)."""
        self._extend(k)
        dyn = self.dyn
        om = [self._rate(1, i) for i in range(k + 1)]
        acc: Any = 0.0  # Σ_b over [cos ∘ φ'' + sin ∘ φ'²]_ab of degree k, (m, n, n)
        for i in range(k + 1):
            a = self._rate(2, k - i)
            if a is not None:
                acc = acc + self._c[i] * a[:, None, :]
            w2: Any = 0.0  # degree k − i of φ'²
            for j in range(k - i + 1):
                oj, ol = om[j], om[k - i - j]
                if oj is not None and ol is not None:
                    w2 = w2 + oj * ol
            if not np.isscalar(w2):
                acc = acc + self._s[i] * w2[:, None, :]
        h = dyn.gravity * self._sp[k]
        if not np.isscalar(acc):
            h = h + (dyn.inertia * acc).sum(axis=-1)
        t = rev_cumsum(h, -1)
        if k + 1 < len(self._jet):  # fv q'(t), degree k: q^(k+1) / k!
            t = t + dyn.viscous * self._jet[k + 1] / self._fact[k]
        return t


class ChainPoint:
    """The chain at m states (q, q'), with the first two derivatives of T along the jet in
    closed form: the degree-1 and degree-2 terms of eq. C1-C4 written out, fewer operations
    than :class:`JetSeries` (which the tests hold them to).

    Attributes (built once per state):
        mass_matrix: M(q), (m, n, n). bias: T(q, q', 0) = c + g + fv q', (m, n).
    """

    def __init__(self, dyn: ChainDynamics, q: np.ndarray, dq: np.ndarray) -> None:
        self.dyn = dyn
        self.dq = dq
        phi = q.cumsum(-1)
        sp, cp = np.sin(phi), np.cos(phi)
        self._sp, self._cp = sp, cp
        # cos and sin of φ_a − φ_b from those of the angles (products: a few ns per entry,
        # against ~20 ns for a sine)
        sa, ca, sb, cb = sp[:, :, None], cp[:, :, None], sp[:, None, :], cp[:, None, :]
        cc = dyn.inertia * (ca * cb + sa * sb)  # C ∘ cos(φ_a − φ_b)
        cs = dyn.inertia * (sa * cb - ca * sb)  # C ∘ sin(φ_a − φ_b)
        self._cc, self._cs = cc, cs
        om = dq.cumsum(-1)  # φ'
        self._om = om
        self._om2 = om * om
        # Sᵀ H S: sums over a ≥ i and b ≥ k
        self.mass_matrix = _rcs_rows(_rcs_last(cc))
        h0 = _sum_last(cs * self._om2[:, None, :]) + dyn.gravity * sp
        self.bias = h0[:, ::-1].cumsum(-1)[:, ::-1] + dyn.viscous * dq

    def torque_rate(self, ddq: np.ndarray) -> np.ndarray:
        """dT/dt along the jet (q, q', q'') with q''' = 0, N m/s, (m, n).

        Degree 1 of eq. C1: with Δ = φ_a' − φ_b', cos and sin of the differences move by
        −Δ sin and Δ cos; h' = Σ_b [Δ (−C sin φ_b'' + C cos φ_b'²) + 2 C sin φ_b' φ_b''] +
        G cos φ φ'; T' = Sᵀ h' + fv q''.
        """
        om, al = self._om, ddq.cumsum(-1)
        self._al = al
        self._dlt = om[:, :, None] - om[:, None, :]
        inner = self._dlt * (self._cc * self._om2[:, None, :] - self._cs * al[:, None, :])
        inner += self._cs * (2.0 * om * al)[:, None, :]
        h1 = _sum_last(inner) + self.dyn.gravity * self._cp * om
        return _rcs(h1, -1) + self.dyn.viscous * ddq

    def torque_accel(self, ddq: np.ndarray, dddq: np.ndarray) -> np.ndarray:
        """d²T/dt² along the jet (q, q', q'', q''') with q'''' = 0, N m/s², (m, n): twice the
        degree-2 coefficient of eq. C1-C4 (call :meth:`torque_rate` with the same q'' first).

        With Δ1 = φ_a' − φ_b', Δ2 = (φ_a'' − φ_b'')/2, the degree-2 terms of cos and sin of
        the differences are −½ Δ1² cos − Δ2 sin and −½ Δ1² sin + Δ2 cos; of φ'²: φ' φ''' +
        φ''²; of sin φ: −½ sin φ φ'² + ½ cos φ φ''.
        """
        om, al, d1 = self._om, self._al, self._dlt
        je = dddq.cumsum(-1)  # φ'''
        cc, cs = self._cc, self._cs
        d2 = 0.5 * (al[:, :, None] - al[:, None, :])
        hd = 0.5 * d1 * d1
        c2 = -hd * cc - d2 * cs  # C ∘ (degree 2 of cos)
        s2 = d2 * cc - hd * cs  # C ∘ (degree 2 of sin)
        inner = c2 * al[:, None, :] + s2 * self._om2[:, None, :]
        inner -= (d1 * cs) * je[:, None, :]  # C ∘ (degree 1 of cos) φ'''
        inner += (d1 * cc) * (2.0 * om * al)[:, None, :]  # C ∘ (degree 1 of sin) (φ'²)_1
        inner += cs * (om * je + al * al)[:, None, :]
        sin2 = 0.5 * (self._cp * al - self._sp * self._om2)
        h2 = _sum_last(inner) + self.dyn.gravity * sin2
        return 2.0 * (_rcs(h2, -1) + 0.5 * self.dyn.viscous * dddq)


def _sum_last(x: np.ndarray) -> np.ndarray:
    """Σ_b x[..., b]: n − 1 elementwise additions over the batch, in the order b = 0, 1, ...
    (numpy's reduction along a short last axis costs ~40 ns per output)."""
    acc = x[..., 0]
    for b in range(1, x.shape[-1]):
        acc = acc + x[..., b]
    return acc


def _rcs_last(x: np.ndarray) -> np.ndarray:
    """y[..., i] = Σ_{k≥i} x[..., k] by n − 1 elementwise additions (see :func:`_sum_last`)."""
    out = np.empty_like(x)
    n = x.shape[-1]
    out[..., n - 1] = x[..., n - 1]
    for i in range(n - 2, -1, -1):
        np.add(out[..., i + 1], x[..., i], out=out[..., i])
    return out


def _rcs_rows(x: np.ndarray) -> np.ndarray:
    """y[..., i, :] = Σ_{k≥i} x[..., k, :] (:func:`_rcs_last` along the second last axis)."""
    out = np.empty_like(x)
    n = x.shape[-2]
    out[..., n - 1, :] = x[..., n - 1, :]
    for i in range(n - 2, -1, -1):
        np.add(out[..., i + 1, :], x[..., i, :], out=out[..., i, :])
    return out


def _rcs(x: np.ndarray, axis: int) -> np.ndarray:
    """:func:`rev_cumsum` by slicing (the hot path: no axis normalisation)."""
    if axis == -1:
        return x[..., ::-1].cumsum(-1)[..., ::-1]
    return x[..., ::-1, :].cumsum(-2)[..., ::-1, :]

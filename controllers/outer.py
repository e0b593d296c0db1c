"""Outer loops on the linear chain left by feedback linearization (pure numpy/scipy).

Each joint's output obeys y^(r) = v after linearization; the outer loop is the state feedback
v = y_d^(r) − Σ_{i<r} k_i e^(i) on the error jet. :class:`OuterLoopSettings` holds its design
(``poles``: pole placement; ``lqr``: LQR on the chain; ``hinf``: linear H∞ from
:func:`fjr_mj.controllers.riccati.hinf_care`), :func:`chain_gains` computes the gain row k and
:func:`closed_chain` the closed error chain. The designs: docs/design.md, section 'Outer
loops'.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla

from fjr_mj.errors import InfeasibleError, ParameterError
from fjr_mj.numbers import finite, finite_tuple

__all__ = [
    "OuterLoopSettings",
    "chain_matrices",
    "chain_gains",
    "closed_chain",
    "plain_outer",
    "DEFAULT_POLE",
]

#: Default repeated real pole of the error chain, rad/s. -6 rather than a gentler -4: with the
#: paper's soft spring and heavy rotor the exact loop at -4 loses stability for a 20 % error in
#: K, D or fv (measured: tests/test_fl.py); -6 keeps every single ±20 % error stable.
DEFAULT_POLE = -6.0

_TYPES = ("poles", "lqr", "hinf")
_KEYS = {
    "poles": ("type", "poles", "integral"),
    "lqr": ("type", "q", "r", "integral"),
    "hinf": ("type", "gamma", "q", "r", "bw", "integral"),
}


@dataclass(frozen=True)
class OuterLoopSettings:
    """The outer loop's design (validated; build it from YAML with :meth:`from_mapping`).

    Attributes:
        type: ``poles``, ``lqr`` or ``hinf``.
        poles: (poles) closed-loop poles of the error chain, rad/s; complex ones as
            ``"a+bj"``-parsable strings or Python complex numbers, in conjugate pairs. None: r
            repeated poles at :data:`DEFAULT_POLE`. Its length must equal the relative degree.
        q: (lqr, hinf) state weights on [e, e', ..., e^(r-1)]: a scalar (all) or r numbers;
            for hinf the penalty output is C = diag(sqrt(q)).
        r: (lqr, hinf) weight on v (> 0).
        gamma: (hinf) attenuation level γ (> 0).
        bw: (hinf) disturbance input matrix entries, r numbers (default e_r: disturbance on
            the last integrator).
        integral: add integral action: the chain is augmented with ∫e (order r + 1, the
            gains' first entry multiplies ∫e, the poles list then has r + 1 entries). It
            removes the steady error that model mismatch leaves (the plain law has none).
    """

    type: str = "poles"
    poles: tuple[complex, ...] | None = None
    q: tuple[float, ...] = (1.0,)
    r: float = 1e-3
    gamma: float | None = None
    bw: tuple[float, ...] | None = None
    integral: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.integral, bool):
            raise ParameterError(f"outer.integral: expected true or false, got {self.integral!r}")
        if self.type not in _TYPES:
            raise ParameterError(
                f"outer.type: unknown outer loop {self.type!r}; valid types: {', '.join(_TYPES)}"
            )
        if self.poles is not None:
            try:
                poles = tuple(complex(p) for p in self.poles)  # type: ignore[union-attr]
            except (TypeError, ValueError):
                raise ParameterError(
                    f"outer.poles: expected a list of numbers, got {self.poles!r}"
                ) from None
            if not poles:
                raise ParameterError("outer.poles: expected at least one pole, got an empty list")
            if any(not np.isfinite(p) or not p.real < 0 for p in poles):
                raise ParameterError(
                    f"outer.poles: expected poles with negative real part (rad/s), got "
                    f"{list(self.poles)}"  # type: ignore[arg-type]
                )
            coeffs = np.poly(poles)
            if np.max(np.abs(coeffs.imag)) > 1e-9 * np.max(np.abs(coeffs)):
                raise ParameterError(
                    f"outer.poles: complex poles must come in conjugate pairs, got {list(poles)}"
                )
            object.__setattr__(self, "poles", poles)
        q = finite_tuple("outer.q", self.q)
        if any(not v >= 0 for v in q) or not any(v > 0 for v in q):
            raise ParameterError(f"outer.q: expected weights >= 0, not all zero, got {self.q!r}")
        object.__setattr__(self, "q", q)
        finite("outer.r", self.r, positive=True, what="weight")
        if self.type == "hinf":
            if self.gamma is None:
                raise ParameterError(
                    "outer.gamma: expected a positive attenuation level for type 'hinf', got None"
                )
            finite("outer.gamma", self.gamma, positive=True, what="attenuation level")
        if self.bw is not None:
            object.__setattr__(self, "bw", finite_tuple("outer.bw", self.bw))

    @classmethod
    def from_mapping(cls, value: Mapping[str, Any] | OuterLoopSettings | None) -> OuterLoopSettings:
        """Validate a YAML/dict ``outer`` block (unknown keys are errors)."""
        if value is None:
            return cls()
        if isinstance(value, OuterLoopSettings):
            return value
        if not isinstance(value, Mapping):
            raise ParameterError(
                f"outer: expected a mapping such as {{type: poles, poles: [-4, -4, -4, -4]}}, "
                f"got {value!r}"
            )
        kind = value.get("type", "poles")
        if kind not in _TYPES:
            raise ParameterError(
                f"outer.type: unknown outer loop {kind!r}; valid types: {', '.join(_TYPES)}"
            )
        unknown = [k for k in value if k not in _KEYS[kind]]
        if unknown:
            raise ParameterError(
                f"outer: unknown key(s) {', '.join(map(repr, unknown))} for type {kind!r}; "
                f"valid keys: {', '.join(_KEYS[kind])}"
            )
        kw = dict(value)
        poles = kw.get("poles")
        if poles is not None:
            # one pole (a number or an "a+bj" string) or a list of them
            many = isinstance(poles, Iterable) and not isinstance(poles, (str, bytes))
            kw["poles"] = tuple(poles) if many else (poles,)
        return cls(**kw)

    def to_meta(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.type, "integral": self.integral}
        if self.type == "poles":
            out["poles"] = (
                None
                if self.poles is None
                else [p.real if p.imag == 0 else str(p) for p in self.poles]
            )
        else:
            out["q"] = list(self.q)
            out["r"] = self.r
        if self.type == "hinf":
            out["gamma"] = self.gamma
            out["bw"] = None if self.bw is None else list(self.bw)
        return out


def chain_matrices(order: int) -> tuple[np.ndarray, np.ndarray]:
    """The integrator chain y^(r) = v: A (r, r) with ones above the diagonal, B = e_r (r, 1)."""
    a = np.eye(order, k=1)
    b = np.zeros((order, 1))
    b[-1, 0] = 1.0
    return a, b


def _weights(settings: OuterLoopSettings, order: int) -> np.ndarray:
    q = settings.q
    if len(q) == 1:
        return np.full(order, q[0])
    if len(q) != order:
        raise ParameterError(
            f"outer.q: expected 1 or {order} weights (one per derivative of the error chain of "
            f"relative degree {order}), got {len(q)}"
        )
    return np.asarray(q)


def chain_gains(settings: OuterLoopSettings, order: int) -> np.ndarray:
    """Gain row k (order,) of v = y_d^(r) - Σ k_i e^(i) for the chosen design.

    With ``integral`` pass order = r + 1 (the state is [∫e, e, ..., e^(r-1)]).

    Raises:
        ParameterError: poles of the wrong count, weights of the wrong length.
        InfeasibleError: hinf with no stabilising Riccati solution at this γ.
    """
    a, b = chain_matrices(order)
    s = settings
    if s.type == "poles":
        poles = (complex(DEFAULT_POLE),) * order if s.poles is None else s.poles
        if len(poles) != order:
            raise ParameterError(
                f"outer.poles: expected {order} poles (the relative degree of the linearized "
                f"output, plus one with integral action), got {len(poles)}: {list(poles)}"
            )
        # Π(s - p) = s^r + c_1 s^{r-1} + ... + c_r;  k_i multiplies e^(i): k_i = c_{r-i}.
        c = np.real(np.poly(poles))
        return c[1:][::-1].copy()
    qd = _weights(s, order)
    if s.type == "lqr":
        p = sla.solve_continuous_are(a, b, np.diag(qd), np.array([[s.r]]))
        return (b.T @ p / s.r).ravel()
    try:
        from fjr_mj.controllers.riccati import hinf_care
    except ImportError as e:  # pragma: no cover - the Riccati module ships with the package
        raise ParameterError(
            f"outer.type 'hinf': the H-infinity Riccati solver is not available ({e})"
        ) from None
    bw = b if s.bw is None else np.asarray(s.bw, dtype=float).reshape(order, -1)
    if bw.shape[0] != order:
        raise ParameterError(f"outer.bw: expected {order} entries, got {len(s.bw or ())}")
    c = np.diag(np.sqrt(qd))
    try:
        res = hinf_care(a, b, c, gamma=s.gamma, r=np.array([[s.r]]), bw=bw)
    except InfeasibleError as e:
        raise InfeasibleError(f"outer (hinf, gamma={s.gamma:g}): {e}") from None
    return np.asarray(res.gain, dtype=float).ravel()


def closed_chain(gains: np.ndarray) -> np.ndarray:
    """Companion matrix of the closed error chain e' = A_cl e, e = [e, e', ..., e^(r-1)]."""
    k = np.asarray(gains, dtype=float)
    a, b = chain_matrices(k.size)
    return a - b @ k[None, :]


def plain_outer(settings: OuterLoopSettings) -> OuterLoopSettings:
    """The design without the integral entry: the loop a model-referenced integral refers to.

    With integral action the lists (``poles``, ``q``, ``bw``) carry r + 1 entries, the first
    for ∫e (as the gain row does); the plain design takes the other r (a scalar ``q`` and the
    default poles stay as they are)."""
    s = settings
    poles = None if s.poles is None else s.poles[1:]
    q = s.q if len(s.q) == 1 else s.q[1:]
    bw = None if s.bw is None else s.bw[1:]
    return OuterLoopSettings(
        type=s.type, poles=poles, q=q, r=s.r, gamma=s.gamma, bw=bw, integral=False
    )

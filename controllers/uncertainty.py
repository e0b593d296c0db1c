"""Uncertain models of the FJR and the disturbance fields of the H∞ games (paper eq. 28–31).

:func:`parse_uncertain` validates the ``uncertain`` setting (:class:`UncertainParameter`:
P = P0 (1 + α w) or P0 (1 + α w)⁻¹, |w| ≤ 1). Each w_j's field g_j (eq. 31) is the change of
the model's right-hand side with that parameter at its extreme, built by exact
:class:`~fjr_mj.controllers.polynomial.TaylorPoly` arithmetic about the set-point:
:func:`chain_fields` (the paper's 4-chain, Table IV by default), :func:`flat_chain_fields`
(the exact flat output of one link), :func:`chain_n_fields` (n links) and :func:`plant_fields`
(the nonlinear plant, for ``nl_hinf``). Derivations: docs/design.md, section 'Disturbance
fields'.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fjr_mj.controllers.chain import link_torque_poly, mass_matrix_poly, solve_series
from fjr_mj.controllers.feedback_linearization import (
    PaperCoefficients,
    SingleLinkFJR,
    flat_output_jet,
    paper_chain_rhs,
)
from fjr_mj.controllers.polynomial import TaylorPoly, stack, variables
from fjr_mj.errors import ParameterError
from fjr_mj.numbers import finite
from fjr_mj.params import TOLERANCES, RobotParams, parse_name

__all__ = [
    "TABLE_III",
    "PAPER_UNCERTAIN",
    "CHAIN_COEFFICIENTS",
    "DIVIDING_PARAMETERS",
    "UncertainParameter",
    "DisturbanceField",
    "parse_uncertain",
    "perturb_params",
    "perturb_coefficients",
    "chain_rhs",
    "chain_fields",
    "flat_output_jet",
    "invert_series",
    "flat_chain_coordinates",
    "flat_chain_fields",
    "ChainPolynomials",
    "chain_polynomials",
    "chain_n_fields",
    "plant_rhs",
    "plant_fields",
]

#: Table III of the paper: α1..3 on a1N..a3N, β1..3 on b1N..b3N; β4 = max|θ'''| (rad/s³) and
#: β5 = max|θ''| (rad/s²) bound the dropped D-terms w7 (c1 θ''') and w8 (c2 θ'').
TABLE_III: dict[str, float] = {
    "a1N": 0.12,
    "a2N": 0.1,
    "a3N": 0.2,
    "b1N": 0.12,
    "b2N": 0.1,
    "b3N": 0.2,
    "w7": 0.23,
    "w8": 0.43,
}

#: The paper's uncertain set (eq. 43, Table IV), in its order w1..w8.
PAPER_UNCERTAIN: tuple[str, ...] = ("a1N", "a2N", "a3N", "b1N", "b2N", "b3N", "w7", "w8")

#: Chain coefficients that may be declared uncertain (``g``: the input gain, no Table III α).
CHAIN_COEFFICIENTS: tuple[str, ...] = ("a1N", "a2N", "a3N", "b1N", "b2N", "b3N", "g")

#: Bounded dropped signals of the paper's chain (eq. 43–44): name -> (coefficient, signal).
_SIGNALS = {"w7": ("c1", "θ'''"), "w8": ("c2", "θ''")}

#: Physical parameters that divide in the models (1/I, 1/J, Km/R): eq. 28's second form.
DIVIDING_PARAMETERS: tuple[str, ...] = ("link.inertia", "motor.inertia", "motor.resistance")

_FORMS = ("multiply", "divide")


@dataclass(frozen=True)
class UncertainParameter:
    """One uncertain parameter (eq. 28).

    Attributes:
        name: a chain coefficient (``a1N`` … ``b3N``, ``g``), a dropped signal (``w7``, ``w8``)
            or a canonical physical name (``link.mass``, ``link[1].mass``, ``joint.stiffness``).
        alpha: α > 0: the relative deviation, or for ``w7``/``w8`` the bound β4/β5 of the signal.
        form: ``multiply`` (P0 (1 + α w)), ``divide`` (P0 (1 + α w)⁻¹) or ``bound`` (w7, w8).
    """

    name: str
    alpha: float
    form: str = "multiply"

    @property
    def kind(self) -> str:
        """``coefficient``, ``signal`` or ``physical``."""
        if self.name in _SIGNALS:
            return "signal"
        if self.name in CHAIN_COEFFICIENTS:
            return "coefficient"
        return "physical"

    def value(self, p0: float, w: float) -> float:
        """The parameter at disturbance w: P0 (1 + α w) or P0 / (1 + α w)."""
        s = 1.0 + self.alpha * w
        return p0 * s if self.form == "multiply" else p0 / s

    def to_meta(self) -> dict[str, Any]:
        return {"name": self.name, "alpha": self.alpha, "form": self.form}


def parse_uncertain(
    spec: Sequence[Any] | None,
    *,
    allowed: str,
    setting: str = "uncertain",
    n_links: int = 1,
) -> tuple[UncertainParameter, ...]:
    """Validate the ``uncertain`` setting: a list of names or ``{name, alpha, form}`` mappings.

    Args:
        spec: e.g. ``["a1N", "w7", "link.mass", {"name": "joint.stiffness", "alpha": 0.2}]``;
            None: the paper's set :data:`PAPER_UNCERTAIN` (``allowed="chain"``) or every
            toleranced physical parameter of :data:`TOLERANCES` (``allowed="plant"``).
        allowed: ``chain`` (chain coefficients, w7/w8 and physical names) or ``plant``
            (physical names only: the nonlinear plant has no chain coefficients).
        setting: the setting's name, for messages.
        n_links: for checking indexed physical names.

    Returns:
        The parameters; α from the entry, else Table III, else the Tables I–II tolerance.

    Raises:
        ParameterError: unknown name, missing α (a parameter without a tolerance), α ≤ 0 (or
            α ≥ 1 for ``divide``/``multiply`` forms, which would flip the parameter's sign),
            unknown form, duplicates. The message names the setting, the expectation and what came.
    """
    if spec is None:
        names: Sequence[Any] = PAPER_UNCERTAIN if allowed == "chain" else tuple(TOLERANCES)
    elif isinstance(spec, (str, Mapping)) or not isinstance(spec, Sequence):
        raise ParameterError(
            f"{setting}: expected a list of parameter names or {{name, alpha, form}} mappings, "
            f"got {spec!r}"
        )
    else:
        names = spec
    out: list[UncertainParameter] = []
    for i, entry in enumerate(names):
        where = f"{setting}[{i}]"
        alpha: float | None = None
        form: str | None = None
        if isinstance(entry, str):
            name = entry
        elif isinstance(entry, Mapping):
            unknown = [k for k in entry if k not in ("name", "alpha", "form")]
            if unknown or "name" not in entry:
                raise ParameterError(
                    f"{where}: expected a mapping with keys name, alpha (optional), form "
                    f"(optional), got {dict(entry)!r}"
                )
            name = entry["name"]
            if not isinstance(name, str):
                raise ParameterError(f"{where}.name: expected a parameter name, got {name!r}")
            alpha = entry.get("alpha")  # checked below, with the bounds of its form
            form = entry.get("form")
        else:
            raise ParameterError(
                f"{where}: expected a parameter name or a {{name, alpha, form}} mapping, "
                f"got {entry!r}"
            )
        name = name.strip()
        if name in _SIGNALS or name in CHAIN_COEFFICIENTS:
            if allowed != "chain":
                raise ParameterError(
                    f"{where}: {name!r} is a coefficient of the paper's linearized chain; the "
                    f"nonlinear plant takes physical names such as 'link.mass' "
                    f"(toleranced: {', '.join(TOLERANCES)})"
                )
            default_form = "bound" if name in _SIGNALS else "multiply"
            alpha = TABLE_III.get(name) if alpha is None else alpha
        else:
            try:
                group, _idx, fld = parse_name(name, n_links)
            except ParameterError as e:
                valid = ", ".join(PAPER_UNCERTAIN + ("g",)) if allowed == "chain" else ""
                extra = f"; or a chain name: {valid}" if valid else ""
                raise ParameterError(f"{where}: {e}{extra}") from None
            base = f"{group}.{fld}"
            if group == "friction":
                raise ParameterError(
                    f"{where}: {name!r}: the Feeny–Moon friction is not part of the polynomial "
                    "model (its tanh has a tiny radius of convergence); choose another parameter"
                )
            default_form = "divide" if base in DIVIDING_PARAMETERS else "multiply"
            alpha = TOLERANCES.get(base) if alpha is None else alpha
        if alpha is None:
            raise ParameterError(
                f"{where}: {name!r} has no tolerance in Tables I–III; give its alpha, e.g. "
                f"{{name: {name}, alpha: 0.2}}"
            )
        form = default_form if form is None else form
        if default_form == "bound":
            if form != "bound":
                raise ParameterError(
                    f"{where}.form: {name!r} is a bounded signal (form 'bound'), got {form!r}"
                )
            alpha = finite(f"{where}.alpha", alpha, positive=True, what="bound")
        else:
            if form not in _FORMS:
                raise ParameterError(
                    f"{where}.form: expected one of {', '.join(_FORMS)}, got {form!r}"
                )
            alpha = finite(
                f"{where}.alpha", alpha, positive=True, below=1, what="relative deviation"
            )
        if any(u.name == name for u in out):
            raise ParameterError(f"{where}: {name!r} is listed twice")
        out.append(UncertainParameter(name=name, alpha=alpha, form=form))
    return tuple(out)


def perturb_params(params: RobotParams, u: UncertainParameter, w: float) -> RobotParams:
    """The physical parameters with ``u`` at disturbance ``w`` (eq. 28), every other nominal.

    Raises:
        ParameterError: ``u`` is not a physical name, or the perturbed set is invalid.
    """
    if u.kind != "physical":
        raise ParameterError(f"{u.name!r} is not a physical parameter name")
    group, idx, fld = parse_name(u.name, params.n_links)
    if group == "world":
        return params.with_values({u.name: u.value(float(params.get(u.name)[0]), w)})
    sel = range(params.n_links) if idx is None else [idx]
    vals = params.get(f"{group}.{fld}")
    return params.with_values(
        {f"{group}[{i + 1}].{fld}": u.value(float(vals[i]), w) for i in sel}  # type: ignore[arg-type]
    )


def perturb_coefficients(
    c: PaperCoefficients, u: UncertainParameter, w: float
) -> PaperCoefficients:
    """Chain coefficients with coefficient ``u`` at disturbance ``w`` (eq. 28)."""
    return replace(c, **{u.name: u.value(getattr(c, u.name), w)})


# ----------------------------------------------------------------------------------------------
# The paper's chain


def _chain_x(e: TaylorPoly, q_d: float) -> list[TaylorPoly]:
    """Chain state x = [e1 + q_d, e2, e3, e4] from the error variables e (first 4 used)."""
    return [e[0] + q_d, e[1], e[2], e[3]]


def chain_rhs(c: PaperCoefficients, x: Sequence[TaylorPoly], *, linear: bool = True) -> TaylorPoly:
    """f_L + f_NL of eq. 43 (``linear=False``: f_NL only), a 1-output polynomial
    (:func:`~fjr_mj.controllers.feedback_linearization.paper_chain_rhs` on polynomials)."""
    return paper_chain_rhs(c, x, linear=linear)


@dataclass(frozen=True)
class DisturbanceField:
    """One disturbance channel: g_j(x) (``column``, ``n_state`` outputs) and its parameter.

    Attributes:
        param: the uncertain parameter.
        column: g_j as a polynomial in the error state, ``n_state`` outputs.
        row: the state row the field acts on (3 for the chain; the plant's fields act on rows
            1 and 3).
    """

    param: UncertainParameter
    column: TaylorPoly
    row: int

    def to_meta(self, *, upto: int = 2, tol: float = 1e-12) -> dict[str, Any]:
        """JSON-ready: the parameter and the field's monomials up to degree ``upto`` per row."""
        terms = self.column.truncate(min(upto, self.column.degree)).to_monomials()
        rows = {
            str(i): {"".join(map(str, k)): v for k, v in t.items() if abs(v) > tol}
            for i, t in enumerate(terms)
            if any(abs(v) > tol for v in t.values())
        }
        return {**self.param.to_meta(), "monomials": rows}


def _column(n_state: int, row: int, d: TaylorPoly, degree: int, rows: int = 1) -> TaylorPoly:
    items: list[TaylorPoly | float] = [0.0] * n_state
    for k in range(rows):
        items[row + k] = d[k]
    return (
        stack(items)
        if any(isinstance(v, TaylorPoly) for v in items)
        else TaylorPoly.constant(np.zeros(n_state), n_state, degree)
    )


def chain_fields(
    model: SingleLinkFJR,
    uncertain: Sequence[UncertainParameter],
    *,
    q_d: float,
    n_state: int = 4,
    degree: int = 4,
    voltage: TaylorPoly | None = None,
    params: RobotParams | None = None,
) -> list[DisturbanceField]:
    """Fields g_j(e) = [0, 0, 0, d_j(e), 0...] of the paper's chain about set-point q_d (eq. 31).

    Args:
        model: the nominal single link (its chain coefficients, eq. 43 in the fv form).
        uncertain: the parameters (:func:`parse_uncertain`).
        q_d: set-point link angle, rad (x1 = e1 + q_d).
        n_state: number of state variables (4, or 5 with the integral of e1 last).
        degree: truncation degree of the polynomials.
        voltage: the voltage (V) the linearization applies at u = 0 as a polynomial in e, for
            the Δg V term of a ``g`` or physical uncertainty; None: V0 = −(f_L + f_NL)/g.
        params: the nominal physical parameters (needed for physical names).

    Returns:
        One :class:`DisturbanceField` per parameter, in order.

    Raises:
        ParameterError: a physical name without ``params``.
    """
    e = variables(n_state, degree)
    x = _chain_x(e, q_d)
    c0 = model.paper_coefficients()
    f0 = chain_rhs(c0, x)
    v0 = voltage if voltage is not None else (-1.0 / c0.g) * f0
    out = []
    for u in uncertain:
        if u.kind == "signal":
            coef, _sig = _SIGNALS[u.name]
            d = TaylorPoly.constant(getattr(c0, coef) * u.alpha, n_state, degree)
        else:
            if u.kind == "coefficient":
                c1 = perturb_coefficients(c0, u, 1.0)
            else:
                if params is None:
                    raise ParameterError(f"uncertain: {u.name!r} needs the physical parameters")
                c1 = SingleLinkFJR.from_params(perturb_params(params, u, 1.0)).paper_coefficients()
            d = chain_rhs(c1, x) - f0 + (c1.g - c0.g) * v0
        out.append(DisturbanceField(u, _column(n_state, 3, d, degree), 3))
    return out


# ----------------------------------------------------------------------------------------------
# The exact (flat-output) chain of one link


def invert_series(
    phi: Callable[..., TaylorPoly], n_inputs: int, *, n_vars: int, degree: int, tol: float = 1e-9
) -> TaylorPoly:
    """The power series σ(z) = Φ⁻¹(z) of a map Φ with Φ(0) = 0 and invertible Jacobian L.

    Fixed-point iteration in truncated arithmetic, σ ← L⁻¹(z − N(σ)) with Φ(σ) = L σ + N(σ),
    from σ = L⁻¹ z: N has no terms below degree 2, so each pass fixes one more degree and
    ``degree`` passes give σ exactly to ``degree`` (the composition Φ(σ(z)) is taken by
    calling ``phi`` on polynomials, so sin/cos stay exact).

    Args:
        phi: callable taking ``n_inputs`` TaylorPolys (σ components) and returning a TaylorPoly
            with ``n_inputs`` outputs (its constant term is ignored: Φ(0) = 0 up to round-off).
        n_inputs: dimension of σ and z; z is the first ``n_inputs`` of ``n_vars`` variables.
        n_vars, degree: the variables and truncation degree of the result.
        tol: on |Φ(0)| relative to the linear part, as a check of the expansion point.

    Returns:
        σ(z), ``n_inputs`` outputs over ``n_vars`` variables.

    Raises:
        ParameterError: Φ(0) ≠ 0 or a singular Jacobian (not a local diffeomorphism).
    """
    x1 = variables(n_inputs, 1)
    lin = phi(*[x1[i] for i in range(n_inputs)])
    jac = lin.homogeneous(1)
    scale = float(np.max(np.abs(jac)))
    if np.max(np.abs(lin.coef[:, 0])) > tol * max(scale, 1.0):
        raise ParameterError(
            f"invert_series: Φ(0) must be 0 (expand about the equilibrium), got {lin.coef[:, 0]}"
        )
    if np.linalg.cond(jac) > 1e12:
        raise ParameterError("invert_series: the Jacobian of Φ at 0 is singular")
    linv = np.linalg.inv(jac)
    e = variables(n_vars, degree)
    z = stack([e[i] for i in range(n_inputs)])
    sigma = linv @ z
    for _ in range(degree):
        nl = phi(*[sigma[i] for i in range(n_inputs)]) - jac @ sigma
        nl.coef[:, 0] = 0.0
        sigma = linv @ (z - nl)
    return sigma


def flat_chain_coordinates(
    model: SingleLinkFJR, q_d: float, *, n_vars: int, degree: int
) -> tuple[np.ndarray, TaylorPoly, TaylorPoly, TaylorPoly]:
    """The flat chain z = Φ(s) − z_d of one link about its equilibrium at q_d, inverted.

    s_d = (q_d, 0, θ_d, 0) with θ_d the static motor angle of ``model``, z_d = Φ(s_d) =
    (q_d + b θ_d, 0, 0, 0).

    Returns:
        (s_d (4,), σ(z) = s − s_d as a series in z (4 outputs; z the first 4 of ``n_vars``
        variables), α(s_d + σ(z)), β(s_d + σ(z))), all to ``degree``.
    """
    th_d = model.static_theta(q_d)
    s_d = np.array([q_d, 0.0, th_d, 0.0])
    z_d = np.array(flat_output_jet(model, *s_d)[0], dtype=float)

    def phi(*sig: TaylorPoly) -> TaylorPoly:
        jet, _, _ = flat_output_jet(model, *(s_d[i] + sig[i] for i in range(4)))
        return stack(jet) - z_d

    sigma = invert_series(phi, 4, n_vars=n_vars, degree=degree)
    _, alpha, beta = flat_output_jet(model, *(s_d[i] + sigma[i] for i in range(4)))
    return s_d, sigma, alpha, beta


def flat_chain_fields(
    model: SingleLinkFJR,
    uncertain: Sequence[UncertainParameter],
    *,
    q_d: float,
    n_state: int = 4,
    degree: int = 4,
    kept_drift: TaylorPoly | None = None,
    params: RobotParams | None = None,
    voltage: TaylorPoly | None = None,
) -> list[DisturbanceField]:
    """Fields of the exact (flat-output) chain of one link about q_d (eq. 31, any D ≥ 0).

    The chain state is z = Φ_P(s) − z_dP (y the flat output of the model P, z_dP its set-point
    jet), the same z for every model (eq. 31: the chain's last equation with P_j at its extreme
    minus with P0 *at the same chain state*), and

        d_j(z) = α_j(s_j(z)) + β_j(s_j(z)) V0(z) − α0(s0(z)) − β0(s0(z)) V0(z),
        V0(z) = (v0(z) − α0(s0(z))) / β0(s0(z)),   s_P(z) = s_dP + Φ_P⁻¹(z),

    V0 the nominal law's voltage at u = 0 (v0 = f_L(z) with the paper's drift kept, eq. 46,
    else 0), so that the nominal terms sum to v0. Every piece is an exact truncated series
    (:func:`flat_chain_coordinates`): Φ_P with sin q, its inverse by fixed-point iteration, the
    composition by substitution. With D = 0 (y = q) this is :func:`chain_fields` exactly. The
    motor friction is out (matched; it cancels when s_j = s0).

    Physical names only get these fields. Chain coefficients (``a1N`` … ``g``) and the dropped
    D-terms ``w7``, ``w8`` perturb the paper's q'''' chain and have no model of y'''' for D > 0:
    they keep :func:`chain_fields` on z (with ``voltage``), i.e. the paper's fields on the flat
    output's error jet (x1 ≈ q): an approximation for D > 0, exact for D = 0.

    Args:
        model: the nominal single link. uncertain: the parameters. q_d: set-point, rad.
        n_state: variables (4, or 5 with the integral state last). degree: truncation degree.
        kept_drift: v0(z), the linear drift the law keeps (f_L(e) of eq. 46), or None (0).
        params: the nominal physical parameters (needed for physical names).
        voltage: passed to :func:`chain_fields` for the coefficient and signal fields.

    Raises:
        ParameterError: a physical name without ``params``; a perturbed model without a flat
            output (D² + D fv = I K).
    """
    out: list[DisturbanceField] = []
    nominal: tuple[TaylorPoly, TaylorPoly, TaylorPoly] | None = None
    for u in uncertain:
        if u.kind != "physical":
            out += chain_fields(
                model, [u], q_d=q_d, n_state=n_state, degree=degree, voltage=voltage,
                params=params,
            )  # fmt: skip
            continue
        if params is None:
            raise ParameterError(f"uncertain: {u.name!r} needs the physical parameters")
        if nominal is None:
            _, _, a0, b0 = flat_chain_coordinates(model, q_d, n_vars=n_state, degree=degree)
            v_out = kept_drift if kept_drift is not None else 0.0 * a0
            nominal = (a0, b0, (v_out - a0) / b0)
        a0, b0, v0 = nominal
        m1 = SingleLinkFJR.from_params(perturb_params(params, u, 1.0))
        _, _, a1, b1 = flat_chain_coordinates(m1, q_d, n_vars=n_state, degree=degree)
        d = a1 + b1 * v0 - a0 - b0 * v0
        out.append(DisturbanceField(u, _column(n_state, 3, d, degree), 3))
    return out


# ----------------------------------------------------------------------------------------------
# The exact chain of n links (output q)


def _pad(p: TaylorPoly, degree: int) -> TaylorPoly:
    """``p`` re-expressed at a higher truncation degree (the missing terms zero)."""
    if p.degree >= degree:
        return p
    coef = np.zeros((p.n_out, TaylorPoly.constant(0.0, p.n_vars, degree).coef.shape[1]))
    coef[:, : p.coef.shape[1]] = p.coef
    return TaylorPoly(coef, p.n_vars, degree)


def _shift_derivative(
    p: TaylorPoly, z: Sequence[Sequence[TaylorPoly]], index: Sequence[Sequence[int | None]]
) -> TaylorPoly:
    """d/dt of a polynomial in the output jet z along the chain, top derivative held at 0.

    Σ_{k < r-1, l} ∂p/∂z[k][l] · z[k+1][l]. Exact to p's degree: every rate z[k+1][l] has no
    constant term, so the degree-(d-1) gradient (padded to d) loses nothing.
    """
    out = 0.0 * p
    for k in range(len(z) - 1):
        for l_, var in enumerate(index[k]):
            if var is not None:
                out = out + _pad(p.diff(var), p.degree) * z[k + 1][l_]
    return out


@dataclass(frozen=True)
class ChainPolynomials:
    """The n-link chain in its output jet z (rows q − q_d, q', ... q^(r-1)), exact series.

    Attributes:
        order: r (4 for D = 0, 3 for D > 0).
        theta, dtheta: the motor state s(z) whose jet is z (for r = 3, θ' = 0: the zero
            dynamics' state fixed as in the finite-difference model), (n,) lists.
        w, gain: q^(r) = M(q)⁻¹ (w(z) + diag(gain) V), w: (n,) list, gain (n,).
        mass: M(q), nested (n, n) lists.
    """

    order: int
    theta: list[TaylorPoly]
    dtheta: list[TaylorPoly]
    w: list[TaylorPoly]
    gain: np.ndarray
    mass: list[list[TaylorPoly]]

    def alpha(self) -> list[TaylorPoly]:
        """α(z) of q^(r) = α + β V (the M⁻¹ power series)."""
        return solve_series(self.mass, self.w)


def chain_polynomials(
    params: RobotParams,
    q_d: np.ndarray,
    z: Sequence[Sequence[TaylorPoly]],
    index: Sequence[Sequence[int | None]],
) -> ChainPolynomials:
    """The chain's jets as exact series in the output jet z about the set-point q_d.

    With T(q, q', q'') = M q'' + c + g + fv q' (:func:`~fjr_mj.controllers.chain.link_torque_poly`)
    and T = Uc = K(θ − q) + D(θ' − q') (linear springs; motor friction left out):

    * D > 0 (r = 3): θ = q + K⁻¹(T + D q') at θ' = 0, M q''' = K(θ' − q') + D(θ''|_V=0 − q'')
      − T'|_{q'''=0} + D G/J V;
    * D = 0 (r = 4): θ = q + T/K, θ' = q' + T'/K, M q'''' = K(θ''|_V=0 − q'') − T''|_{q''''=0}
      + K G/J V;

    T', T'' are time derivatives along the jet (:func:`_shift_derivative`), exact; the same
    relations :class:`~fjr_mj.controllers.feedback_linearization.ChainJet` evaluates by
    finite differences of ``mj_inverse``.

    Args:
        params: the model (nominal or perturbed; one D = 0 or every D > 0).
        q_d: set-point, rad, (n,).
        z: r rows of n TaylorPolys (z[0][l] = q_l − q_d,l, z[k][l] = q_l^(k)).
        index: the variable index of each z entry, or None where it is the constant 0.
    """
    n = params.n_links
    r = len(z)
    k = np.array([j.stiffness for j in params.joints])
    d = np.array([j.damping for j in params.joints])
    jm = np.array([m.inertia for m in params.motors])
    bm = np.array([m.damping_total for m in params.motors])
    gv = np.array([m.gain for m in params.motors])
    q = [z[0][i] + float(q_d[i]) for i in range(n)]
    dq, ddq = list(z[1]), list(z[2])
    t0 = link_torque_poly(params, q, dq, ddq)
    t1 = [_shift_derivative(t, z, index) for t in t0]
    if r == 3:
        theta = [q[i] + (t0[i] + d[i] * dq[i]) / k[i] for i in range(n)]
        dtheta = [0.0 * q[i] for i in range(n)]
        w = [-k[i] * dq[i] + d[i] * (-t0[i] / jm[i] - ddq[i]) - t1[i] for i in range(n)]
        gain = d * gv / jm
    else:
        theta = [q[i] + t0[i] / k[i] for i in range(n)]
        dtheta = [dq[i] + t1[i] / k[i] for i in range(n)]
        t2 = [_shift_derivative(t, z, index) for t in t1]
        th2 = [(-bm[i] * dtheta[i] - t0[i]) / jm[i] for i in range(n)]
        w = [k[i] * (th2[i] - ddq[i]) - t2[i] for i in range(n)]
        gain = k * gv / jm
    return ChainPolynomials(r, theta, dtheta, w, gain, mass_matrix_poly(params, q))


def chain_n_fields(
    params: RobotParams,
    uncertain: Sequence[UncertainParameter],
    *,
    q_d: np.ndarray,
    order: int,
    index: Sequence[Sequence[int | None]],
    n_vars: int,
    degree: int,
) -> list[list[TaylorPoly]]:
    """Exact eq. 31 fields of the n-link chain: d[j][i](z), parameter j on link i's q^(r) row.

    d_j(z) = α_j(z) + β_j(z) V0(z) − α0(z) − β0(z) V0(z) at the same output jet z (the chain
    state), V0 = −β0⁻¹ α0 the nominal law's voltage at u = 0 (A a chain of integrators), i.e.
    d_j = M_j⁻¹ (w_j + diag(gain_j) V0) with V0 = −diag(gain0)⁻¹ w0 (β0⁻¹ is polynomial:
    diag(gain0)⁻¹ M0). Every term is an exact series (:func:`chain_polynomials`); the same
    convention as the finite-difference affine fields of ``fl_hinf`` (θ' = 0 for D > 0).

    Args:
        params: the nominal parameters. uncertain: physical parameters only.
        q_d: set-point, rad, (n,). order: r. index: (r, n) variable indices of the jet entries
            (None: held at 0, e.g. the other links in a decoupled design).
        n_vars, degree: the polynomials' variables and truncation degree.
    """
    e = variables(n_vars, degree)
    zero = 0.0 * e[0]
    z = [[zero if v is None else e[v] for v in row] for row in index]
    nom = chain_polynomials(params, q_d, z, index)
    v0 = [-nom.w[i] / nom.gain[i] for i in range(params.n_links)]
    out = []
    for u in uncertain:
        if u.kind != "physical":
            raise ParameterError(f"uncertain: {u.name!r} is not a physical parameter name")
        pj = chain_polynomials(perturb_params(params, u, 1.0), q_d, z, index)
        rhs = [pj.w[i] + pj.gain[i] * v0[i] for i in range(params.n_links)]
        out.append(solve_series(pj.mass, rhs))
    return out


# ----------------------------------------------------------------------------------------------
# The nonlinear plant (nl_hinf)


def plant_rhs(
    model: SingleLinkFJR, e: TaylorPoly, *, q_d: float, theta_d: float, v: float
) -> TaylorPoly:
    """Drift of eq. 40 (friction left out) in s = [q − q_d, q', θ − θ_d, θ'] at constant voltage v.

    Returns the 4-output polynomial [q', q'', θ', θ''] with
    q'' = (Uc − mgl sin q − fv q')/I and θ'' = (G v − Bm θ' − Uc)/J.
    """
    q = e[0] + q_d
    dq, th, dth = e[1], e[2] + theta_d, e[3]
    uc = model.stiffness * (th - q) + model.damping * (dth - dq)
    ddq = (uc - model.mgl * q.sin() - model.fv * dq) / model.inertia
    ddth = (model.gain * v - model.bm * dth - uc) / model.motor_inertia
    return stack([dq, ddq, dth, ddth])


def plant_fields(
    params: RobotParams,
    uncertain: Sequence[UncertainParameter],
    *,
    q_d: float,
    n_state: int = 4,
    degree: int = 4,
) -> list[DisturbanceField]:
    """Fields of the nonlinear single-link plant about (q_d, θ_d, V_hold) (eq. 31 on eq. 40).

    g_j(e) = f(e; P_j at w_j = 1, V_hold) − f(e; P0, V_hold): the nominal holding voltage and
    the nominal θ_d (the controller's feed-forward) on both sides; rows 1 (q'') and 3 (θ'').
    """
    model = SingleLinkFJR.from_params(params)
    theta_d = model.static_theta(q_d)
    v_hold = model.holding_voltage(q_d)
    e = variables(n_state, degree)
    f0 = plant_rhs(model, e, q_d=q_d, theta_d=theta_d, v=v_hold)
    out = []
    for u in uncertain:
        if u.kind != "physical":
            raise ParameterError(f"uncertain: {u.name!r} is not a physical parameter name")
        m1 = SingleLinkFJR.from_params(perturb_params(params, u, 1.0))
        d = plant_rhs(m1, e, q_d=q_d, theta_d=theta_d, v=v_hold) - f0
        items: list[TaylorPoly | float] = [d[k] for k in range(4)] + [0.0] * (n_state - 4)
        out.append(DisturbanceField(u, stack(items), 1))
    return out

"""Physical parameters of a flexible-joint robot: canonical names, presets, tolerances.

Canonical names are ``group.field`` with groups ``link``, ``joint``, ``motor``, ``friction``
(one entry per joint) and ``world``. In overrides ``link.mass`` addresses every link and
``link[2].mass`` link 2 only (1-based). SI units throughout. The names, the equations they
enter and the paper's values: docs/design.md, sections 'Conventions' and 'Physics'.
"""

from __future__ import annotations

import dataclasses
import difflib
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from fjr_mj.errors import ParameterError
from fjr_mj.numbers import finite

__all__ = [
    "LinkParams",
    "JointParams",
    "MotorParams",
    "FrictionParams",
    "WorldParams",
    "RobotParams",
    "PRESETS",
    "TOLERANCES",
    "GROUPS",
    "preset",
    "parse_name",
    "canonical_names",
]


def _check_finite(obj: Any, group: str) -> None:
    for f in fields(obj):
        v = getattr(obj, f.name)
        if v is None:
            continue
        finite(f"{group}.{f.name}", v)


def _check_positive(obj: Any, group: str, names: tuple[str, ...]) -> None:
    for name in names:
        v = getattr(obj, name)
        if not v > 0:
            raise ParameterError(f"{group}.{name}: expected a positive number, got {v!r}")


#: A link's mass at least, kg: MuJoCo refuses moving bodies below mjMINVAL = 1e-15 kg (it
#: compiles 1e-15 and refuses 9.9e-16); the bound keeps nine orders of margin (1 mg).
MIN_LINK_MASS_KG = 1e-6
#: A link's length at least, m: MuJoCo refuses a geom whose fromto points are closer than
#: mjEPS = 1e-6 m (it refuses 1e-7 m, compiles 1e-6 m); the bound is ten times that.
MIN_LINK_LENGTH_M = 1e-5


def _check_at_least(obj: Any, group: str, bounds: dict[str, float]) -> None:
    """Lower bounds the simulator (MuJoCo) needs, beyond positivity."""
    for name, low in bounds.items():
        v = getattr(obj, name)
        if not v >= low:
            raise ParameterError(
                f"{group}.{name}: expected at least {low:g} (the smallest value the simulator "
                f"accepts, with a margin), got {v!r}"
            )


def _check_nonnegative(obj: Any, group: str, names: tuple[str, ...]) -> None:
    for name in names:
        v = getattr(obj, name)
        if not v >= 0:
            raise ParameterError(f"{group}.{name}: expected a number >= 0, got {v!r}")


@dataclass(frozen=True)
class LinkParams:
    """One rigid link.

    Attributes:
        mass: m, kg.
        com: lc, distance from the joint axis to the centre of mass along the link, m.
        length: l, joint axis to the next joint axis, m (for the last link: drawing only).
        inertia: I, moment of inertia about the joint axis, kg m² (must be ≥ m lc²).
        viscous: fv, link-side viscous friction, N m s/rad.
    """

    mass: float
    com: float
    length: float
    inertia: float
    viscous: float = 0.0

    def __post_init__(self) -> None:
        _check_finite(self, "link")
        _check_positive(self, "link", ("mass", "inertia", "length"))
        _check_at_least(self, "link", {"mass": MIN_LINK_MASS_KG, "length": MIN_LINK_LENGTH_M})
        _check_nonnegative(self, "link", ("com", "viscous"))
        # Relative slack 1e-12 admits I = m lc² typed exactly (round-off in the product).
        if self.inertia < self.mass * self.com**2 * (1 - 1e-12):
            raise ParameterError(
                f"link.inertia: I = {self.inertia:g} kg m² is below m·lc² = "
                f"{self.mass * self.com**2:g} kg m² (mass {self.mass:g} kg, com {self.com:g} m); "
                "the inertia about the joint axis must be at least m·lc² (parallel-axis theorem)"
            )

    @property
    def inertia_com(self) -> float:
        """Inertia about the centre of mass, I - m lc², kg m²."""
        return max(self.inertia - self.mass * self.com**2, 0.0)


@dataclass(frozen=True)
class JointParams:
    """The elastic transmission between motor and link (a fixed tendon in MJCF).

    Attributes:
        stiffness: K, N m/rad (linear term).
        damping: D, N m s/rad.
        stiffness_cubic: K3, N m/rad³: the optional cubic term of a nonlinear (solenoid) spring,
            spring torque K (θ-q) + K3 (θ-q)³.
    """

    stiffness: float
    damping: float = 0.0
    stiffness_cubic: float = 0.0

    def __post_init__(self) -> None:
        _check_finite(self, "joint")
        _check_positive(self, "joint", ("stiffness",))
        _check_nonnegative(self, "joint", ("damping", "stiffness_cubic"))


@dataclass(frozen=True)
class MotorParams:
    """Geared DC motor, referred to the link side of the gearbox (paper eq. 10).

    Attributes:
        inertia: J, rotor inertia (MJCF armature), kg m².
        viscous: B, motor viscous friction, N m s/rad.
        resistance: R, armature resistance, Ω.
        torque_constant: Km, N m/A.
        backemf_constant: Kb, V s/rad.
        voltage_limit: |V| saturation, V; None for no saturation.
    """

    inertia: float
    resistance: float
    torque_constant: float
    backemf_constant: float
    viscous: float = 0.0
    voltage_limit: float | None = None

    def __post_init__(self) -> None:
        _check_finite(self, "motor")
        _check_positive(
            self, "motor", ("inertia", "resistance", "torque_constant", "backemf_constant")
        )
        _check_nonnegative(self, "motor", ("viscous",))
        if self.voltage_limit is not None and not self.voltage_limit > 0:
            raise ParameterError(
                f"motor.voltage_limit: expected a positive number of volts or null, "
                f"got {self.voltage_limit!r}"
            )

    @property
    def gain(self) -> float:
        """Torque per volt, Km / R, N m/V."""
        return self.torque_constant / self.resistance

    @property
    def damping_total(self) -> float:
        """Bm = B + Km Kb / R, N m s/rad (viscous plus back-EMF damping, paper eq. 16)."""
        return self.viscous + self.torque_constant * self.backemf_constant / self.resistance


@dataclass(frozen=True)
class FrictionParams:
    """Feeny–Moon motor-side friction (paper eq. 9, with sech for the paper's cosh⁻¹).

    f2(v) = coulomb (mu_k + (1 - mu_k) sech(beta v)) tanh(alpha v).

    Attributes:
        coulomb: fc, N m (0 switches friction off).
        mu_k: kinetic-to-static ratio, in [0, 1].
        alpha: tanh steepness, s/rad.
        beta: Stribeck decay rate, s/rad.
    """

    coulomb: float = 0.0
    mu_k: float = 1.0
    alpha: float = 1.0
    beta: float = 0.0

    def __post_init__(self) -> None:
        _check_finite(self, "friction")
        _check_nonnegative(self, "friction", ("coulomb", "beta"))
        _check_positive(self, "friction", ("alpha",))
        finite("friction.mu_k", self.mu_k, nonneg=True, at_most=1.0)


@dataclass(frozen=True)
class WorldParams:
    """Attributes: gravity: g, m/s² (acts along -z; the chain moves in the vertical x-z plane)."""

    gravity: float = 9.8

    def __post_init__(self) -> None:
        _check_finite(self, "world")
        _check_nonnegative(self, "world", ("gravity",))


GROUPS: dict[str, type] = {
    "link": LinkParams,
    "joint": JointParams,
    "motor": MotorParams,
    "friction": FrictionParams,
    "world": WorldParams,
}
_PER_JOINT = ("link", "joint", "motor", "friction")

# Tolerances of the paper's Tables I–II (relative, ±). Uniform Monte Carlo samples within them.
# The paper gives l (=lc, COM at the link end) 6 %; we apply it to link.com.
TOLERANCES: dict[str, float] = {
    "link.mass": 0.09,
    "link.com": 0.06,
    "link.inertia": 0.04,
    "motor.inertia": 0.03,
    "motor.resistance": 0.04,
    "motor.torque_constant": 0.03,
    "motor.backemf_constant": 0.03,
    "world.gravity": 0.01,
}


def canonical_names() -> list[str]:
    """All canonical ``group.field`` names."""
    return [f"{g}.{f.name}" for g, cls in GROUPS.items() for f in fields(cls)]


_NAME_RE = re.compile(r"^(?P<group>[a-z_]+)(\[(?P<index>-?\d+)\])?\.(?P<field>[a-z_0-9]+)$")


def _did_you_mean(word: str, names: Any) -> str:
    close = difflib.get_close_matches(word, list(names), n=1)
    return f"; did you mean {close[0]}" if close else ""


def parse_name(name: str, n_links: int | None = None) -> tuple[str, int | None, str]:
    """Split ``link[2].mass`` into ("link", 1, "mass") (0-based index; None = every joint).

    Raises:
        ParameterError: unknown group or field, an index on ``world``, or an index out of range.
    """
    m = _NAME_RE.match(name.strip()) if isinstance(name, str) else None
    if m is None:
        raise ParameterError(
            f"parameter name {name!r}: expected 'group.field' or 'group[i].field' "
            f"(groups: {', '.join(GROUPS)})"
        )
    group, index, fld = m["group"], m["index"], m["field"]
    if group not in GROUPS:
        raise ParameterError(
            f"parameter name {name!r}: unknown group {group!r}{_did_you_mean(group, GROUPS)}; "
            f"valid groups: {', '.join(GROUPS)}"
        )
    valid = [f.name for f in fields(GROUPS[group])]
    if fld not in valid:
        raise ParameterError(
            f"parameter name {name!r}: unknown field {fld!r} of {group!r}"
            f"{_did_you_mean(fld, valid)}; "
            f"valid fields: {', '.join(valid)}"
        )
    idx: int | None = None
    if index is not None:
        if group == "world":
            raise ParameterError(f"parameter name {name!r}: 'world' takes no index")
        i = int(index)
        if i < 1 or (n_links is not None and i > n_links):
            hi = n_links if n_links is not None else "n"
            raise ParameterError(
                f"parameter name {name!r}: index {i} out of range; links are numbered 1..{hi}"
            )
        idx = i - 1
    return group, idx, fld


@dataclass(frozen=True)
class RobotParams:
    """All parameters of an n-link FJR: one link, joint, motor and friction entry per joint.

    Attributes:
        links, joints, motors, frictions: tuples of length n_links (joint i couples motor i
            and link i).
        world: gravity.
    """

    links: tuple[LinkParams, ...]
    joints: tuple[JointParams, ...]
    motors: tuple[MotorParams, ...]
    frictions: tuple[FrictionParams, ...]
    world: WorldParams = field(default_factory=WorldParams)

    def __post_init__(self) -> None:
        n = len(self.links)
        if not 1 <= n <= 7:
            raise ParameterError(f"model.links: expected 1 to 7 links, got {n}")
        for name in ("joints", "motors", "frictions"):
            if len(getattr(self, name)) != n:
                raise ParameterError(
                    f"{name}: expected {n} entries (one per link), got {len(getattr(self, name))}"
                )
        for name in _PER_JOINT:
            for item in getattr(self, name + "s"):
                if not isinstance(item, GROUPS[name]):
                    raise ParameterError(f"{name}: expected {GROUPS[name].__name__}, got {item!r}")

    @property
    def n_links(self) -> int:
        return len(self.links)

    def _group(self, group: str) -> tuple[Any, ...]:
        return (self.world,) if group == "world" else getattr(self, group + "s")

    def get(self, name: str) -> list[float | None]:
        """Values of a canonical name, one per addressed joint (one entry for world.*)."""
        group, idx, fld = parse_name(name, self.n_links)
        items = self._group(group)
        sel = range(len(items)) if idx is None else [idx]
        return [getattr(items[i], fld) for i in sel]

    def with_values(self, values: Mapping[str, Any]) -> RobotParams:
        """A copy with canonical names set to values (``link.mass``: all, ``link[2].mass``: one).

        Raises:
            ParameterError: unknown name, index out of range, or an invalid resulting value.
        """
        return self._edit({k: (lambda _old, v=v: v) for k, v in values.items()})

    def scaled(self, factors: Mapping[str, float]) -> RobotParams:
        """A copy with canonical names multiplied by factors (e.g. ``{"link.mass": 1.5}``)."""
        for k, s in factors.items():
            finite(f"scale of {k}", s)

        def mul(s: float):
            def f(old: Any) -> Any:
                if old is None:
                    return None
                return old * s

            return f

        return self._edit({k: mul(s) for k, s in factors.items()})

    def _edit(self, edits: Mapping[str, Any]) -> RobotParams:
        groups: dict[str, list[Any]] = {g: list(self._group(g)) for g in GROUPS}
        pending: dict[tuple[str, int], dict[str, Any]] = {}
        for name, fn in edits.items():
            group, idx, fld = parse_name(name, self.n_links)
            items = groups[group]
            for i in range(len(items)) if idx is None else [idx]:
                slot = pending.setdefault((group, i), {})
                old = slot.get(fld, getattr(items[i], fld))
                slot[fld] = fn(old)
        for (group, i), changes in pending.items():
            try:
                groups[group][i] = replace(groups[group][i], **changes)
            except ParameterError as e:
                msg = str(e)
                if group != "world" and msg.startswith(group + "."):
                    msg = f"{group}[{i + 1}]." + msg[len(group) + 1 :]
                raise ParameterError(msg) from None
        return RobotParams(
            links=tuple(groups["link"]),
            joints=tuple(groups["joint"]),
            motors=tuple(groups["motor"]),
            frictions=tuple(groups["friction"]),
            world=groups["world"][0],
        )

    def sample_tolerances(
        self, rng: np.random.Generator, tolerances: Mapping[str, float] | None = None
    ) -> dict[str, float]:
        """Per-joint relative scale factors drawn uniformly in [1 - tol, 1 + tol].

        Returns a mapping of indexed canonical names (``link[1].mass``) to factors, suitable for
        :meth:`scaled`; the draw order is fixed (sorted names, then joints), so a seed reproduces.
        """
        tol = TOLERANCES if tolerances is None else tolerances
        out: dict[str, float] = {}
        for name in sorted(tol):
            group, idx, fld = parse_name(name, self.n_links)
            if idx is not None:
                raise ParameterError(f"tolerance {name!r}: expected an unindexed name")
            count = 1 if group == "world" else self.n_links
            draws = rng.uniform(1.0 - tol[name], 1.0 + tol[name], size=count)
            for i, s in enumerate(draws):
                key = f"{group}.{fld}" if group == "world" else f"{group}[{i + 1}].{fld}"
                out[key] = float(s)
        return out

    def to_meta(self) -> dict[str, Any]:
        """JSON-ready dict: ``link``, ``joint``, ``motor``, ``friction`` lists and ``gravity``."""
        meta: dict[str, Any] = {
            g: [dataclasses.asdict(x) for x in self._group(g)] for g in _PER_JOINT
        }
        meta["gravity"] = self.world.gravity
        return meta

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any]) -> RobotParams:
        """Inverse of :meth:`to_meta`."""
        return cls(
            links=tuple(LinkParams(**d) for d in meta["link"]),
            joints=tuple(JointParams(**d) for d in meta["joint"]),
            motors=tuple(MotorParams(**d) for d in meta["motor"]),
            frictions=tuple(FrictionParams(**d) for d in meta["friction"]),
            world=WorldParams(gravity=meta["gravity"]),
        )


# Friction is not given by the paper. Chosen so that the static peak (≈ fc at |v| ≈ 2/α) is a few
# percent of the holding torque of the sec. 6 arm (m g lc ≈ 1.9 N m), the kinetic level is 60 % of
# it, the Stribeck decay happens by |v| ≈ 0.3 rad/s, and α·fc = 5 N m s/rad keeps the friction's
# velocity slope far below what bounds an explicit integrator at the default timestep
# (J / (α fc) ≈ 0.4 s ≫ 0.5 ms).
DEFAULT_FRICTION = FrictionParams(coulomb=0.1, mu_k=0.6, alpha=50.0, beta=10.0)

_TABLE_MOTOR = MotorParams(
    inertia=2.15, viscous=0.0, resistance=9.0, torque_constant=3.3, backemf_constant=5.62
)
_TABLE_JOINT = JointParams(stiffness=3.33, damping=1.2)

PRESETS: dict[str, dict[str, Any]] = {
    # Paper Tables I–II; Table II's l = 0.53 m is the COM distance (COM at the link end).
    "paper_table": {
        "link": LinkParams(mass=0.12, com=0.53, length=0.53, inertia=0.083, viscous=1.53),
        "joint": _TABLE_JOINT,
        "motor": _TABLE_MOTOR,
        "friction": DEFAULT_FRICTION,
        "world": WorldParams(gravity=9.8),
        "doc": "Paper Tables I-II: m=0.12 kg, lc=l=0.53 m, I=0.083 kg m², K=3.33, D=1.2",
    },
    # Paper sec. 6: m = 0.7 kg, L = 0.55 m; lc = L/2 keeps I = 0.083 ≥ m lc² (0.0529).
    "paper_sec6": {
        "link": LinkParams(mass=0.7, com=0.275, length=0.55, inertia=0.083, viscous=1.53),
        "joint": _TABLE_JOINT,
        "motor": _TABLE_MOTOR,
        "friction": DEFAULT_FRICTION,
        "world": WorldParams(gravity=9.8),
        "doc": "Paper sec. 6: m=0.7 kg, L=0.55 m (lc=0.275 m), other values from Tables I-II",
    },
}


def preset(name: str = "paper_table", n_links: int = 1) -> RobotParams:
    """The named preset replicated on every joint of an n-link chain.

    Raises:
        ParameterError: unknown preset name or n_links outside 1..7.
    """
    if name not in PRESETS:
        raise ParameterError(
            f"model.preset: unknown preset {name!r}; valid presets: {', '.join(PRESETS)}"
        )
    if not isinstance(n_links, int) or isinstance(n_links, bool) or not 1 <= n_links <= 7:
        raise ParameterError(f"model.links: expected an integer from 1 to 7, got {n_links!r}")
    p = PRESETS[name]
    return RobotParams(
        links=(p["link"],) * n_links,
        joints=(p["joint"],) * n_links,
        motors=(p["motor"],) * n_links,
        frictions=(p["friction"],) * n_links,
        world=p["world"],
    )

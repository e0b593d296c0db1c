"""Studies of the H∞ laws' settings: the integrator trade-off and the γ study.

Each study runs every closed loop it needs as one :class:`~fjr_mj.simulator.BatchSimulator`
batch (deterministic) on preset ``paper_sec6``, one link: nominal steps to 90°, 120° and 180°,
and robustness cases (link.mass ×0.5/×1.5, joint.stiffness ×0.8/×1.2 at 90° and 160°).
:func:`integrator_tradeoff` varies the integral state, :func:`gamma_study` varies γ for degree
2 against degree 4 (with the region of validity); :func:`plot_integrator_tradeoff` and
:func:`plot_gamma_study` draw the rows. Definitions and the measured rows: docs/design.md,
sections 'Integral action' and 'γ: what the H∞ layer adds'.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fjr_mj.controllers.fl_hinf import FLHinfController
from fjr_mj.controllers.registry import build_controller
from fjr_mj.errors import InfeasibleError, ParameterError
from fjr_mj.metrics import compute_metrics
from fjr_mj.params import RobotParams, preset
from fjr_mj.reference import StepReference
from fjr_mj.simulator import BatchSimulator, RunStatus

__all__ = [
    "NOMINAL_TARGETS_DEG",
    "ROBUST_CASES",
    "ROBUST_TARGETS_DEG",
    "TARGETS",
    "INTEGRATOR_GRID",
    "GAMMAS",
    "integrator_tradeoff",
    "plot_integrator_tradeoff",
    "gamma_study",
    "plot_gamma_study",
]

#: Nominal step targets, deg.
NOMINAL_TARGETS_DEG: tuple[float, ...] = (90.0, 120.0, 180.0)
#: Plant perturbations of the robustness cases (parameter, scale).
ROBUST_CASES: tuple[tuple[str, float], ...] = (
    ("link.mass", 0.5),
    ("link.mass", 1.5),
    ("joint.stiffness", 0.8),
    ("joint.stiffness", 1.2),
)
#: Step targets of the robustness cases, deg.
ROBUST_TARGETS_DEG: tuple[float, ...] = (90.0, 160.0)
#: The targets the defaults are held to: settle (2 %) within this, s; residual below this at
#: the end, deg; overshoot at most this, %.
TARGETS: dict[str, float] = {"settling_s": 5.0, "residual_deg": 0.5, "overshoot_pct": 10.0}

#: The integral settings compared by default: the former band, the plain integral of the link
#: error at three weights and two tighter bounds, and the default model-referenced integral at
#: five weights.
INTEGRATOR_GRID: tuple[dict[str, Any], ...] = (
    {"integral": "band"},
    {"integral": "error", "q6": 1.0},
    {"integral": "error", "q6": 2.0},
    {"integral": "error"},
    {"integral": "error", "integral_limit": 0.7},
    {"integral": "error", "integral_limit": 0.3},
    {"integral": "model", "q6": 2.0},
    {"integral": "model"},
    {"integral": "model", "q6": 7.0},
    {"integral": "model", "q6": 10.0},
    {"integral": "model", "q6": 20.0},
)

#: γ values of the γ study (γ_min of the linear game ≈ 0.254 for fl_hinf, 0.341 for nl_hinf).
GAMMAS: tuple[float, ...] = (0.3, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0)


def _cases(nominal: RobotParams) -> list[tuple[str, RobotParams, float]]:
    """(name, plant, target deg) of the nominal and robustness cases."""
    out = [(f"nominal @{t:g}", nominal, t) for t in NOMINAL_TARGETS_DEG]
    for name, scale in ROBUST_CASES:
        plant = nominal.scaled({name: scale})
        out += [(f"{name} x{scale:g} @{t:g}", plant, t) for t in ROBUST_TARGETS_DEG]
    return out


def _label(settings: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in settings.items()) or "defaults"


def _none_max(values: Sequence[float | None]) -> float | None:
    """The largest value, None if any is None (an unsettled step, a diverged run)."""
    if any(v is None for v in values):
        return None
    return float(max(values))  # type: ignore[type-var]


#: Residuals are read over the runs' last RESIDUAL_WINDOW_S, never at one instant: the
#: model-referenced integral's slow pole (about −0.1 to −0.25 s⁻¹ under mismatch) rings with a
#: period of tens of seconds, so that one sample at the end can sit near a zero crossing.
RESIDUAL_WINDOW_S = 5.0


def _windowed_residual(t: np.ndarray, q: np.ndarray, target: float, done: bool) -> dict:
    """``residual_deg`` (max |e| over the last :data:`RESIDUAL_WINDOW_S`), ``residual_rate_deg_s``
    (max |ė| there) and ``residual_end_deg`` (|e| at the last sample, for comparison); None for
    a run that did not complete."""
    if not done or t.size < 2:
        return {"residual_deg": None, "residual_rate_deg_s": None, "residual_end_deg": None}
    e = np.degrees(q - target)
    w = t >= t[-1] - RESIDUAL_WINDOW_S + 1e-12
    return {
        "residual_deg": float(np.abs(e[w]).max()),
        "residual_rate_deg_s": float(np.abs(np.diff(e[w]) / np.diff(t[w])).max()),
        "residual_end_deg": float(abs(e[-1])),
    }


def _run_cases(
    laws: Sequence[Any], nominal: RobotParams, duration_s: float
) -> list[dict[str, dict[str, Any]]]:
    """Per law, per case: settling, overshoot, peak voltage and residual, in one batch."""
    cases = _cases(nominal)
    plants, ctrls, refs = [], [], []
    for law in laws:
        for _name, plant, target in cases:
            plants.append(plant)
            ctrls.append(law)
            refs.append(StepReference((math.radians(target),)))
    results = BatchSimulator(plants).run(ctrls, refs, duration_s=duration_s) if plants else []
    out: list[dict[str, dict[str, Any]]] = []
    k = 0
    for _law in laws:
        row: dict[str, dict[str, Any]] = {}
        for name, _plant, target in cases:
            res = results[k]
            k += 1
            tgt = math.radians(target)
            done = res.status is RunStatus.COMPLETED
            m = compute_metrics(
                res.t, res.q_link, res.q_motor, res.voltage, res.q_ref,
                step_target=[tgt], bounded=done,
            )  # fmt: skip
            row[name] = {
                "status": res.status.value,
                "settling_time_s": m["settling_time_s"],
                # A diverged run's overshoot (of its prefix) would read as a result: None.
                "overshoot_pct": m["overshoot_pct"] if done else None,
                "peak_voltage_V": m["peak_voltage_V"],
                **_windowed_residual(res.t, res.q_link[:, 0], tgt, done),
                "q_link": res.q_link[:, 0],
            }
        out.append(row)
    return out


def _summary(law: str, settings: Mapping[str, Any], cases: dict[str, dict[str, Any]]) -> dict:
    """One row: the nominal steps' numbers, the worst robustness residual, the targets met."""
    nom = {f"{t:g}": cases[f"nominal @{t:g}"] for t in NOMINAL_TARGETS_DEG}
    robust = {k: v for k, v in cases.items() if not k.startswith("nominal")}
    settle = {t: c["settling_time_s"] for t, c in nom.items()}
    over = {t: c["overshoot_pct"] for t, c in nom.items()}
    worst_settle = _none_max(list(settle.values()))
    worst_over_nom = _none_max(list(over.values()))
    worst_over_all = _none_max([c["overshoot_pct"] for c in cases.values()])
    worst_res = _none_max([c["residual_deg"] for c in robust.values()])
    peak = _none_max([c["peak_voltage_V"] for c in nom.values()])
    tg = TARGETS
    meets = {
        "settling": worst_settle is not None and worst_settle <= tg["settling_s"],
        "residual": worst_res is not None and worst_res < tg["residual_deg"],
        "overshoot_nominal": worst_over_nom is not None and worst_over_nom <= tg["overshoot_pct"],
        "overshoot_all": worst_over_all is not None and worst_over_all <= tg["overshoot_pct"],
    }
    return {
        "law": law,
        "settings": dict(settings),
        "label": _label(settings),
        "settling_s": settle,
        "overshoot_pct": over,
        "peak_voltage_V": peak,
        "worst_settling_s": worst_settle,
        "worst_nominal_overshoot_pct": worst_over_nom,
        "worst_overshoot_pct": worst_over_all,
        "residual_deg": {k: c["residual_deg"] for k, c in robust.items()},
        "worst_residual_deg": worst_res,
        "worst_residual_rate_deg_s": _none_max([c["residual_rate_deg_s"]
                                                for c in robust.values()]),
        "worst_residual_end_deg": _none_max([c["residual_end_deg"] for c in robust.values()]),
        "robust_overshoot_pct": {k: c["overshoot_pct"] for k, c in robust.items()},
        "status": {k: c["status"] for k, c in cases.items()},
        "meets": meets,
        "meets_all": all(meets.values()),
    }


_MEETS = ("settling", "residual", "overshoot_nominal", "overshoot_all")


def _empty_row(law: str, settings: Mapping[str, Any]) -> dict[str, Any]:
    """A row with the keys of :func:`_summary` and no measurements (an infeasible design)."""
    row: dict[str, Any] = {"law": law, "settings": dict(settings), "label": _label(settings)}
    for key in (
        "settling_s", "overshoot_pct", "peak_voltage_V", "worst_settling_s",
        "worst_nominal_overshoot_pct", "worst_overshoot_pct", "residual_deg",
        "worst_residual_deg", "worst_residual_rate_deg_s", "worst_residual_end_deg",
        "robust_overshoot_pct", "status",
    ):  # fmt: skip
        row[key] = None
    row["meets"] = dict.fromkeys(_MEETS, False)
    row["meets_all"] = False
    return row


def integrator_tradeoff(
    law: str = "fl_hinf",
    settings_grid: Sequence[Mapping[str, Any]] = INTEGRATOR_GRID,
    *,
    duration_s: float = 30.0,
    nominal: RobotParams | None = None,
    control_dt_s: float = 1e-3,
) -> list[dict[str, Any]]:
    """The integrator trade-off of ``law`` (``fl_hinf`` or ``nl_hinf``) over settings.

    Args:
        law: the controller type.
        settings_grid: one mapping of settings per row (the rest at their defaults).
        duration_s: run length, s (the residual is taken at its end).
        nominal: the controller's model and the unperturbed plant (default ``paper_sec6``).
        control_dt_s: control period, s.

    Returns:
        Per setting a dict: ``law``, ``settings``, ``label``; per nominal target (keys "90",
        "120", "180") ``settling_s`` and ``overshoot_pct``; ``peak_voltage_V`` (largest over
        the nominal steps); ``worst_settling_s``, ``worst_nominal_overshoot_pct``,
        ``worst_overshoot_pct`` (every step, perturbed ones included); ``residual_deg`` per
        robustness case and ``worst_residual_deg``; ``robust_overshoot_pct``; ``status`` per
        case; ``meets`` (``settling``, ``residual``, ``overshoot_nominal``,
        ``overshoot_all`` against :data:`TARGETS`) and ``meets_all``. None where a step never
        settled or a run diverged.

    Raises:
        ParameterError: an unknown law or setting.
    """
    if law not in ("fl_hinf", "nl_hinf"):
        raise ParameterError(f"law: expected fl_hinf or nl_hinf, got {law!r}")
    nominal = nominal or preset("paper_sec6")
    laws = [build_controller(law, nominal, control_dt_s, dict(s)) for s in settings_grid]
    cases = _run_cases(laws, nominal, duration_s)
    return [_summary(law, s, c) for s, c in zip(settings_grid, cases, strict=True)]


def _region(
    laws: Sequence[Any | None],
    nominal: RobotParams,
    *,
    q_d_deg: float,
    max_error_deg: float,
    iterations: int,
    duration_s: float,
    tol_deg: float,
) -> list[float | None]:
    """Per law the largest e0 (deg) in (0, max] such that from rest at q_d − e0 the loop
    completes and ends within tol of q_d; bisection, every law's midpoint in one batch."""
    live = [i for i, law in enumerate(laws) if law is not None]
    lo = {i: 0.0 for i in live}
    hi = {i: max_error_deg for i in live}
    q_d = math.radians(q_d_deg)

    def survives(idx: list[int], e0: dict[int, float]) -> dict[int, bool]:
        sims = BatchSimulator([nominal] * len(idx))
        res = sims.run(
            [laws[i] for i in idx],
            [StepReference((q_d,))] * len(idx),
            duration_s=duration_s,
            initial_q=[[q_d - math.radians(e0[i])] for i in idx],
        )
        out = {}
        for i, r in zip(idx, res, strict=True):
            ok = r.status is RunStatus.COMPLETED
            out[i] = ok and abs(math.degrees(r.q_link[-1, 0] - q_d)) < tol_deg
        return out

    full = survives(live, hi)
    todo = [i for i in live if not full[i]]
    for _ in range(iterations):
        if not todo:
            break
        mid = {i: 0.5 * (lo[i] + hi[i]) for i in todo}
        ok = survives(todo, mid)
        for i in todo:
            if ok[i]:
                lo[i] = mid[i]
            else:
                hi[i] = mid[i]
    return [
        None if law is None else (max_error_deg if full[i] else lo[i]) for i, law in enumerate(laws)
    ]


def _design(ctrl: Any, q_d: float) -> Any:
    """The (first) game design of a one-link fl_hinf or nl_hinf controller at q_d, rad."""
    if isinstance(ctrl, FLHinfController):
        return ctrl.design_for(np.array([q_d]))[0]
    return ctrl.design_for(q_d)


def gamma_study(
    gammas: Sequence[float] = GAMMAS,
    degrees: Sequence[int] = (2, 4),
    *,
    law: str = "fl_hinf",
    settings: Mapping[str, Any] | None = None,
    duration_s: float = 30.0,
    nominal: RobotParams | None = None,
    control_dt_s: float = 1e-3,
    design_q_deg: float = 90.0,
    region: bool = True,
    region_q_deg: float = 90.0,
    region_max_deg: float = 180.0,
    region_iterations: int = 6,
    region_duration_s: float = 6.0,
    region_tol_deg: float = 1.0,
) -> list[dict[str, Any]]:
    """What the H∞ layer adds: the law of ``law`` over γ, degree 2 against degree 4.

    Args:
        gammas: attenuation levels (one γ for every channel).
        degrees: value-function degrees (2: the linear H∞ law).
        law: ``fl_hinf`` or ``nl_hinf``.
        settings: further settings of every design (default: the law's defaults).
        duration_s: run length of the step and robustness cases, s.
        nominal: the controller's model and the unperturbed plant (default ``paper_sec6``).
        control_dt_s: control period, s.
        design_q_deg: the set-point whose design's linear part is reported, deg.
        region: measure the region of validity (a bisection of batches: the slow part).
        region_q_deg: set-point of the region test, deg; the start is at rest at q_d − e0.
        region_max_deg: the largest e0 tried, deg (a law that survives it gets this value).
        region_iterations: bisection steps (resolution region_max_deg / 2^iterations).
        region_duration_s: length of each region run, s; survival: completed, and within
            ``region_tol_deg`` of q_d at its end.

    Returns:
        Per (γ, degree), in that order, a dict: ``gamma``, ``degree``, ``feasible`` (False:
        no stabilising design, every metric None); ``gamma_min_linear`` (γ_min of the linear
        game at the design set-point); ``linear_gain`` (the degree-1 gain of u at the design
        set-point, (m, n_state) as lists), ``design_q_deg``; the fields of
        :func:`integrator_tradeoff` (nominal ``settling_s``, ``overshoot_pct``,
        ``peak_voltage_V``, robustness ``residual_deg``, ``worst_residual_deg``, targets
        met); ``region_deg`` (None without ``region``); for degree > min(degrees),
        ``max_trajectory_difference_deg``: the largest |q_d(t) − q_dmin(t)| over the nominal
        steps against the lowest degree at the same γ (how much the higher terms change the
        response; None if either diverged).

    Raises:
        ParameterError: an unknown law, a bad γ or degree.
    """
    if law not in ("fl_hinf", "nl_hinf"):
        raise ParameterError(f"law: expected fl_hinf or nl_hinf, got {law!r}")
    nominal = nominal or preset("paper_sec6")
    base = dict(settings or {})
    keys = [(float(g), int(d)) for g in gammas for d in degrees]
    q_d = math.radians(design_q_deg)
    laws: list[Any | None] = []
    info: list[dict[str, Any]] = []
    for g, d in keys:
        ctrl = build_controller(law, nominal, control_dt_s, {**base, "gamma": g, "degree": d})
        try:
            # Every set-point the cases need, designed now: an infeasible γ is a row, not an
            # exception inside the batch.
            for t in (design_q_deg, *NOMINAL_TARGETS_DEG, *ROBUST_TARGETS_DEG, region_q_deg):
                _design(ctrl, math.radians(t))
        except InfeasibleError:
            laws.append(None)
            info.append({"feasible": False, "gamma_min_linear": None, "linear_gain": None})
            continue
        design = _design(ctrl, q_d)
        laws.append(ctrl)
        info.append(
            {
                "feasible": True,
                "gamma_min_linear": design.gamma_min_linear(),
                "linear_gain": np.asarray(design.gain).tolist(),
            }
        )
    live = [law_ for law_ in laws if law_ is not None]
    ran = iter(_run_cases(live, nominal, duration_s))
    regions = (
        _region(
            laws,
            nominal,
            q_d_deg=region_q_deg,
            max_error_deg=region_max_deg,
            iterations=region_iterations,
            duration_s=region_duration_s,
            tol_deg=region_tol_deg,
        )
        if region
        else [None] * len(laws)
    )
    rows: list[dict[str, Any]] = []
    traj: dict[tuple[float, int], dict[str, dict[str, Any]]] = {}
    for (g, d), law_, extra, reg in zip(keys, laws, info, regions, strict=True):
        settings_row = {**base, "gamma": g, "degree": d}
        if law_ is None:
            row = _empty_row(law, settings_row)
        else:
            cases = next(ran)
            traj[(g, d)] = cases
            row = _summary(law, settings_row, cases)
        row.update({"gamma": g, "degree": d, "design_q_deg": design_q_deg, **extra})
        row["region_deg"] = reg
        rows.append(row)
    low = min(int(d) for d in degrees)
    for row in rows:
        g, d = row["gamma"], row["degree"]
        if d == low:
            continue
        a, b = traj.get((g, d)), traj.get((g, low))
        diff: float | None = None
        if a is not None and b is not None:
            vals = []
            for t in NOMINAL_TARGETS_DEG:
                name = f"nominal @{t:g}"
                qa, qb = a[name]["q_link"], b[name]["q_link"]
                if a[name]["status"] != "completed" or b[name]["status"] != "completed":
                    vals = []
                    break
                vals.append(float(np.max(np.abs(qa - qb))))
            diff = math.degrees(max(vals)) if vals else None
        row["max_trajectory_difference_deg"] = diff
        row["max_trajectory_difference_robust_deg"] = _traj_diff(a, b, robust=True)
    return rows


def _traj_diff(a: dict | None, b: dict | None, *, robust: bool) -> float | None:
    """The largest |q_a(t) − q_b(t)|, deg, over the nominal steps (``robust`` False: where the
    plant is the controller's model, so the linearisations coincide at rest) or over the
    perturbed plants (``robust`` True: where the chain's model-based states sit away from 0
    and the higher-degree terms act through the mismatch). None if any run diverged."""
    if a is None or b is None:
        return None
    vals = []
    for name in a:
        if name.startswith("nominal") == robust:
            continue
        if a[name]["status"] != "completed" or b[name]["status"] != "completed":
            return None
        vals.append(float(np.max(np.abs(a[name]["q_link"] - b[name]["q_link"]))))
    return math.degrees(max(vals)) if vals else None


# ----------------------------------------------------------------------------------------------
# Figures


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _wide(ax: Any) -> bool:
    """Whether the axes' finite positive data span more than a factor 20 (then: log scale)."""
    ys = [y for line in ax.get_lines() for y in np.asarray(line.get_ydata(), dtype=float)]
    ys = [y for y in ys if math.isfinite(y) and y > 0]
    return bool(ys) and max(ys) > 20 * min(ys)


def _val(x: float | None) -> float:
    return math.nan if x is None else float(x)


def plot_integrator_tradeoff(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """The integrator trade-off as a PNG: per setting (x axis) the nominal settling times, the
    overshoots (nominal and worst over every step), the worst residual at the end of the run
    and the peak voltage, with the targets as lines. Returns the path written."""
    plt = _pyplot()
    labels = [str(r["label"]) for r in rows]
    x = np.arange(len(rows))
    fig, axes = plt.subplots(4, 1, figsize=(max(7.0, 0.9 * len(rows) + 3), 10), sharex=True)
    ax = axes[0]
    for t, mk in zip(("90", "120", "180"), ("o", "s", "^"), strict=True):
        ys = [_val((r.get("settling_s") or {}).get(t)) for r in rows]
        ax.plot(x, ys, mk, label=f"{t}°")
    ax.axhline(TARGETS["settling_s"], color="k", lw=0.8, ls="--")
    ax.set_ylabel("nominal settling (2 %), s")
    ax.legend(fontsize=8, ncol=3)
    ax = axes[1]
    ax.plot(x, [_val(r.get("worst_nominal_overshoot_pct")) for r in rows], "o", label="nominal")
    ax.plot(x, [_val(r.get("worst_overshoot_pct")) for r in rows], "x", label="every step")
    ax.axhline(TARGETS["overshoot_pct"], color="k", lw=0.8, ls="--")
    ax.set_ylabel("worst overshoot, %")
    ax.legend(fontsize=8)
    ax = axes[2]
    res = [_val(r.get("worst_residual_deg")) for r in rows]
    ax.semilogy(x, [max(v, 1e-4) if math.isfinite(v) else math.nan for v in res], "o")
    ax.axhline(TARGETS["residual_deg"], color="k", lw=0.8, ls="--")
    ax.set_ylabel(f"worst max |error|, last {RESIDUAL_WINDOW_S:g} s, deg")
    ax = axes[3]
    ax.plot(x, [_val(r.get("peak_voltage_V")) for r in rows], "o")
    if _wide(ax):
        ax.set_yscale("log")
    ax.set_ylabel("peak |V| (nominal), V")
    ax.set_xticks(x)
    ax.set_xticklabels(labels, rotation=30, ha="right", fontsize=8)
    for i, r in enumerate(rows):
        if r.get("meets_all"):
            axes[0].annotate(
                "all targets met", (i, TARGETS["settling_s"]), xytext=(0, 4),
                textcoords="offset points", fontsize=7, color="green", ha="center",
            )  # fmt: skip
    law = rows[0]["law"] if rows else ""
    fig.suptitle(f"{law}: integral state trade-off (paper_sec6; dashed: the targets)")
    return _save(fig, path)


def _save(fig: Any, path: str | Path) -> Path:
    """Lay out, write (creating the folder) and close a figure of this module."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_gamma_study(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """The γ study as a PNG: against γ (log axis), one line per degree, the worst nominal
    settling time, the nominal peak voltage, the worst residual of the robustness cases, the
    region of validity and the degree-4 law's trajectory difference from degree 2."""
    plt = _pyplot()
    fig, axes = plt.subplots(5, 1, figsize=(7.5, 12), sharex=True)
    degrees = sorted({int(r["degree"]) for r in rows})
    panels = (
        ("worst_settling_s", "nominal settling (2 %), s", False, TARGETS["settling_s"]),
        ("peak_voltage_V", "peak |V| (nominal), V", True, None),
        ("worst_residual_deg", f"worst max |error| over the last {RESIDUAL_WINDOW_S:g} s, deg",
         True, TARGETS["residual_deg"]),
        ("region_deg", "region of validity e0, deg", False, None),
        ("max_trajectory_difference_deg", "max |q_deg − q_2|, deg", True, None),
    )
    for ax, (key, ylabel, log, target) in zip(axes, panels, strict=True):
        for d in degrees:
            variants = [(key, "", "-")]
            if key == "max_trajectory_difference_deg":
                # nominal plant (the linearisations coincide at rest) against the perturbed
                # plants (the higher terms act through the model mismatch)
                variants = [(key, ", nominal plant", "-"),
                            ("max_trajectory_difference_robust_deg", ", perturbed plants", "--")]
            for k, what, ls in variants:
                sel = [r for r in rows if int(r["degree"]) == d and k in r]
                if not sel:
                    continue
                g = [float(r["gamma"]) for r in sel]
                y = [_val(r.get(k)) for r in sel]
                if log:
                    y = [max(v, 1e-6) if math.isfinite(v) else math.nan for v in y]
                ax.plot(g, y, "o" + ls, color=f"C{degrees.index(d)}", label=f"degree {d}{what}")
        ax.set_xscale("log")
        if log and _wide(ax):
            ax.set_yscale("log")
        if target is not None:
            ax.axhline(target, color="k", lw=0.8, ls="--")
        ax.set_ylabel(ylabel, fontsize=8)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("γ")
    law = rows[0]["law"] if rows else ""
    fig.suptitle(f"{law}: γ study, degree 2 against degree 4 (paper_sec6)")
    return _save(fig, path)

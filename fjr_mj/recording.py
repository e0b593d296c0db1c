"""The rerun recording of a scenario run (``DIR/recording.rrd``), with a default blueprint.

Per run, under ``runs/<id>/`` (time line ``time``, seconds of simulated time; angles in degrees
for reading, the npz files keep SI radians):

- ``angle_deg/q{i}``, ``angle_deg/theta{i}``, ``angle_deg/ref{i}``: link angle q_i, motor
  angle θ_i and reference of joint i (1-based);
- ``voltage_V/applied{i}`` and ``voltage_V/command{i}``: applied (saturated) and commanded
  voltage;
- ``deflection_deg/joint{i}``: spring deflection θ_i - q_i;
- ``error_deg/link{i}``: tracking error q_ref,i - q_i;
- ``robot/links`` (LineStrips3D: base, joints, tip), ``robot/joints`` (Points3D),
  ``robot/motors`` (a short tick per joint along the motor angle), ``robot/reference`` (the
  commanded pose, faint): drawn from forward kinematics of the planar chain, downsampled to
  about 50 Hz.

Everything is sent by columns (``send_columns``), never row by row, into a
``rr.RecordingStream`` of its own (no global state); the blueprint has an overview tab with the
link angles of every run and one tab per run (angles, voltage, deflection and error, 3-D).
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "APPLICATION_ID",
    "forward_kinematics",
    "log_run",
    "default_blueprint",
    "write_recording",
]

APPLICATION_ID = "fjr_mj"
ROBOT_RATE_HZ = 50.0
MAX_RUN_TABS = 24

_LINK_COLOR = (230, 120, 30)
_MOTOR_COLOR = (60, 150, 230)
_REF_COLOR = (150, 150, 150, 110)


def forward_kinematics(q_link: np.ndarray, lengths: Sequence[float]) -> np.ndarray:
    """Joint positions of the planar chain, m, shape (N, n + 1, 3): base, joints 2..n, tip.

    Angles are relative (absolute φ_j = q_1 + ... + q_j) from hanging down, hinge axes along
    +y: joint j+1 sits at p_j + l_j (-sin φ_j, 0, -cos φ_j) (as MuJoCo places the bodies).
    """
    q = np.atleast_2d(np.asarray(q_link, dtype=float))
    phi = np.cumsum(q, axis=1)
    ell = np.asarray(lengths, dtype=float)
    steps = np.stack([-ell * np.sin(phi), np.zeros_like(phi), -ell * np.cos(phi)], axis=-1)
    out = np.zeros((q.shape[0], q.shape[1] + 1, 3))
    out[:, 1:] = np.cumsum(steps, axis=1)
    return out


def _lengths(result: Any, n: int) -> list[float]:
    try:
        return [float(link["length"]) for link in result.meta["params"]["link"]][:n]
    except (KeyError, TypeError, AttributeError):
        return [0.5] * n


def log_run(rec: Any, run_id: str, result: Any, *, lengths: Sequence[float] | None = None) -> None:
    """Send one run's time series and 3-D drawing to the recording ``rec`` by columns.

    Args:
        rec: an ``rr.RecordingStream``.
        run_id: the run's id (entity paths ``runs/<run_id>/...``).
        result: a SimResult (or anything with its arrays and ``meta["params"]``).
        lengths: link lengths, m (default: from ``result.meta``).
    """
    import rerun as rr

    t = np.asarray(result.t, dtype=float)
    if t.size == 0:
        return
    q = np.asarray(result.q_link, dtype=float)
    n = q.shape[1]
    base = f"runs/{run_id}"
    time = [rr.TimeColumn("time", duration=t)]
    deg = np.degrees
    series: list[tuple[str, np.ndarray, str]] = []
    for i in range(n):
        k = i + 1
        series += [
            (f"angle_deg/q{k}", deg(q[:, i]), f"link q{k}"),
            (f"angle_deg/theta{k}", deg(result.q_motor[:, i]), f"motor θ{k}"),
            (f"angle_deg/ref{k}", deg(result.q_ref[:, i]), f"reference {k}"),
            (f"voltage_V/applied{k}", np.asarray(result.voltage[:, i]), f"applied V{k}"),
            (f"voltage_V/command{k}", np.asarray(result.voltage_command[:, i]), f"command V{k}"),
            (f"deflection_deg/joint{k}", deg(result.q_motor[:, i] - q[:, i]), f"θ{k} - q{k}"),
            (f"error_deg/link{k}", deg(result.q_ref[:, i] - q[:, i]), f"q_ref{k} - q{k}"),
        ]
    for path, values, name in series:
        rec.log(f"{base}/{path}", rr.SeriesLines(names=name), static=True)
        rec.send_columns(
            f"{base}/{path}",
            indexes=time,
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)),
        )

    # The robot at about ROBOT_RATE_HZ.
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    stride = max(1, int(round(1.0 / (ROBOT_RATE_HZ * dt))))
    sel = np.arange(0, t.size, stride)
    ts = t[sel]
    ell = list(lengths) if lengths is not None else _lengths(result, n)
    pts = forward_kinematics(q[sel], ell)  # (M, n+1, 3)
    ref_pts = forward_kinematics(np.asarray(result.q_ref)[sel], ell)
    m = sel.size
    rtime = [rr.TimeColumn("time", duration=ts)]

    def send(path: str, style: Any, columns: Any) -> None:
        # static style once, then the per-sample geometry in one send_columns call
        rec.log(f"{base}/robot/{path}", style, static=True)
        rec.send_columns(f"{base}/robot/{path}", indexes=rtime, columns=columns)

    send(
        "links",
        rr.LineStrips3D.from_fields(colors=[_LINK_COLOR], radii=[0.012]),
        rr.LineStrips3D.columns(strips=list(pts)).partition([1] * m),
    )
    send(
        "reference",
        rr.LineStrips3D.from_fields(colors=[_REF_COLOR], radii=[0.006]),
        rr.LineStrips3D.columns(strips=list(ref_pts)).partition([1] * m),
    )
    send(
        "joints",
        rr.Points3D.from_fields(colors=[(40, 40, 40)], radii=[0.025]),
        rr.Points3D.columns(positions=pts[:, :n].reshape(-1, 3)).partition([n] * m),
    )
    # Motor ticks: from joint i along the motor's absolute angle φ_{i-1} + θ_i.
    theta = np.asarray(result.q_motor)[sel]
    phi_prev = np.concatenate([np.zeros((m, 1)), np.cumsum(q[sel], axis=1)[:, :-1]], axis=1)
    ang = phi_prev + theta
    tick = 0.35 * np.asarray(ell)
    ends = pts[:, :n] + np.stack(
        [-tick * np.sin(ang), np.zeros_like(ang), -tick * np.cos(ang)], axis=-1
    )
    ticks = np.stack([pts[:, :n], ends], axis=2).reshape(m * n, 2, 3)
    send(
        "motors",
        rr.LineStrips3D.from_fields(colors=[_MOTOR_COLOR], radii=[0.008]),
        rr.LineStrips3D.columns(strips=list(ticks)).partition([n] * m),
    )


def default_blueprint(run_ids: Sequence[str], n_links: int, *, max_tabs: int = MAX_RUN_TABS):
    """Overview tab (link angles of every run) plus one tab per run (the first ``max_tabs``)."""
    import rerun.blueprint as rrb

    overview = rrb.TimeSeriesView(
        origin="/runs",
        contents=[f"/runs/{rid}/angle_deg/q{k}" for rid in run_ids for k in range(1, n_links + 1)],
        name="link angles, all runs (deg)",
    )
    tabs: list[Any] = [overview]
    for rid in list(run_ids)[:max_tabs]:
        b = f"/runs/{rid}"
        tabs.append(
            rrb.Grid(
                rrb.TimeSeriesView(origin=f"{b}/angle_deg", name="angles (deg)"),
                rrb.TimeSeriesView(origin=f"{b}/voltage_V", name="voltage (V)"),
                rrb.Vertical(
                    rrb.TimeSeriesView(origin=f"{b}/error_deg", name="tracking error (deg)"),
                    rrb.TimeSeriesView(
                        origin=f"{b}/deflection_deg", name="spring deflection (deg)"
                    ),
                ),
                rrb.Spatial3DView(origin=f"{b}/robot", name="robot"),
                name=rid,
            )
        )
    return rrb.Blueprint(rrb.Tabs(*tabs), collapse_panels=False)


def write_recording(
    path: str | Path,
    runs: Sequence[tuple[str, Any]],
    *,
    scenario: str = "scenario",
    recording_id: str | None = None,
) -> Path:
    """Write one ``.rrd`` holding every run, with the default blueprint.

    Args:
        path: output file.
        runs: ``(run_id, SimResult)`` pairs (runs without a result are skipped).
        scenario: the scenario name (the recording's name in the viewer).
        recording_id: default: a UUID derived from the scenario name and run ids (stable).

    Returns:
        The path written.
    """
    import rerun as rr

    path = Path(path)
    runs = [(rid, res) for rid, res in runs if res is not None]
    rid = recording_id or str(
        uuid.uuid5(uuid.NAMESPACE_URL, "fjr_mj/" + scenario + "/" + "/".join(r for r, _ in runs))
    )
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=rid, send_properties=False)
    try:
        rec.send_recording_name(scenario)
    except AttributeError:  # pragma: no cover - older SDKs
        pass
    n = max((np.asarray(res.q_link).shape[1] for _, res in runs), default=1)
    rec.save(path, default_blueprint=default_blueprint([r for r, _ in runs], n))
    for run_id, res in runs:
        log_run(rec, run_id, res)
    rec.flush()
    rec.disconnect()
    return path

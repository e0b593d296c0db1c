"""The default blueprint of a recording (:func:`default_blueprint`): its tabs, views, 3-D
camera and ground grid. Re-exported by :mod:`fjr_mj.recording`, which writes it first into
every ``recording.rrd``."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["default_blueprint"]

#: rerun's default vertical field of view of a 3-D eye (re_view_spatial ``Eye::DEFAULT_FOV_Y``).
_EYE_FOV_Y_DEG = 55.0


def _eye(reach: float) -> Any:
    """An orbit eye on the base, far enough that the reach circle fits rerun's default view."""
    import rerun.blueprint as rrb

    # A sphere of radius R fills a cone of half-angle asin(R/d); keep 20 % margin around the
    # reach so that the arm fits at any angle, hanging or upright.
    d = 1.2 * reach / math.sin(math.radians(_EYE_FOV_Y_DEG / 2))
    u = np.array([0.35, -1.0, 0.3])
    u /= np.linalg.norm(u)
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=tuple(float(x) for x in d * u),
        look_target=(0.0, 0.0, 0.0),
        eye_up=(0.0, 0.0, 1.0),
    )


def _ground(reach: float) -> Any:
    """A grid in the plane z = -1.1 · reach (just below the hanging arm's tip)."""
    import rerun as rr
    import rerun.blueprint as rrb

    spacing = 10 ** math.floor(math.log10(max(reach, 1e-6) / 2))
    return rrb.LineGrid3D(
        visible=True,
        spacing=spacing,
        plane=rr.components.Plane3D((0.0, 0.0, 1.0), -1.1 * reach),
        color=(128, 128, 128, 90),
    )


def default_blueprint(
    run_ids: Sequence[str],
    n_links: int | Sequence[int],
    *,
    reach: float | Sequence[float] = 1.0,
    names: Mapping[str, str] | None = None,
    bands: Sequence[tuple[str, str]] = (),
):
    """Overview (link angles of every run), metrics table, the all-samples tab of each Monte
    Carlo group, then one tab per run of ``run_ids``.

    Args:
        run_ids: the runs with series.
        n_links: links per run (one number for all).
        reach: sum of link lengths per run, m (frames the 3-D camera; one number for all).
        names: tab names (default: the ids).
        bands: ``(entity base, tab name)`` of each group logged by
            :func:`fjr_mj.bands.log_bands`.
    """
    import rerun.blueprint as rrb

    from fjr_mj.bands import band_tab

    ids = list(run_ids)
    ns = [n_links] * len(ids) if isinstance(n_links, int) else list(n_links)
    reaches = [float(reach)] * len(ids) if isinstance(reach, (int, float)) else list(reach)
    overview = rrb.TimeSeriesView(
        origin="/runs",
        contents=[
            f"/runs/{r}/angle_deg/q{k}"
            for r, n in zip(ids, ns, strict=True)
            for k in range(1, n + 1)
        ],
        name="overview: link angles of every run (deg)",
    )
    metrics = rrb.Vertical(
        rrb.DataframeView(
            origin="/metrics/table",
            name="metrics of every run (one row per run; summary.json has the exact values)",
            query=rrb.archetypes.DataframeQuery(timeline="run"),
        ),
        rrb.TextDocumentView(origin="/about", name="about this recording"),
        row_shares=[3, 1],
        name="metrics",
    )
    tabs: list[Any] = [overview, metrics] + [band_tab(b, name) for b, name in bands]
    for rid, L in zip(ids, reaches, strict=True):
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
                rrb.Spatial3DView(
                    origin=f"{b}/robot",
                    name="robot",
                    eye_controls=_eye(L),
                    line_grid=_ground(L),
                ),
                name=(names or {}).get(rid, rid),
            )
        )
    return rrb.Blueprint(rrb.Tabs(*tabs), rrb.TimePanel(timeline="time"), collapse_panels=False)

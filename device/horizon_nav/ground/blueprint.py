"""The ground station's Rerun layout: the 3-D scene (terrain, fixes, tracks, cameras) on the
left; the camera images, the time series (sigma, stars matched, guidance, health) and the
state log on the right."""

from __future__ import annotations

from typing import Any


def ground_blueprint() -> Any:
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/", name="site"),
            rrb.Vertical(
                rrb.Spatial2DView(origin="/devices", name="camera"),
                rrb.TimeSeriesView(origin="/devices", name="time series"),
                rrb.TextLogView(origin="/", name="log"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )

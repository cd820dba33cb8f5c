"""The ground station's Rerun layout: the 3-D scene (terrain, fixes, tracks, cameras, the
planner's map) on the left; per device its horizon image (with the observed and predicted
horizon) and star image, then the time series (sigma, residuals, stars matched, guidance,
IMU, health) and the log on the right. A 2-D view of a camera image must sit at the
pinhole's entity, so the layout names the devices: the bridge sends it again whenever a
new device appears."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


def ground_blueprint(devices: Sequence[str] = (), *, timeline: str = "device_time") -> Any:
    import rerun.blueprint as rrb

    images: list[Any] = []
    for d in devices:
        images.append(rrb.Horizontal(
            rrb.Spatial2DView(origin=f"/devices/{d}/camera/image", name=f"{d}: horizon image"),
            rrb.Spatial2DView(origin=f"/star_images/{d}", name=f"{d}: star image"),
            column_shares=[3, 1],
        ))  # fmt: skip
    right = [*images, rrb.TimeSeriesView(origin="/devices", name="time series"),
             rrb.TextLogView(origin="/", name="log")]  # fmt: skip
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/", name="site", contents=["+ /**", "- /star_images/**"]),
            rrb.Vertical(*right),
            column_shares=[3, 2],
        ),
        # Follow the newest data (live, the bridge's own events are on "bridge_time").
        rrb.TimePanel(timeline=timeline, play_state="following"),
        collapse_panels=True,
    )

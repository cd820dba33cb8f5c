"""The ground station's Rerun layout, built for a flight-control room.

Left, as tabs: the map (top-down, metres east and north: `map_layer`), the 3-D site, and per
device its horizon image (with the observed and predicted horizon) beside its star image.
Right, top to bottom: the alarm panel (the status table per device and the alarm log:
`alarms`), the plots, one tab per quantity family so no axis mixes units, and the event
list (commands, state changes, alarms) beside the devices' logs.

Plots show a sliding window (``window_s`` before the time cursor, following live data).
A 2-D view of a camera image must sit at the pinhole's entity, and a plot names its series,
so the layout names the devices: the bridge sends it again whenever a new device appears.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

# (tab name, y range or None for automatic, series under devices/<id>/)
PLOTS: tuple[tuple[str, tuple[float, float] | None, tuple[str, ...]], ...] = (
    ("position (m)", None, ("sigma_horizontal_m", "hpl_m", "ekf_sigma_m",
                            "truth_error_horizontal_m")),
    ("fix age (s)", None, ("fix_age_s",)),
    ("plan (m, s)", None, ("traverse/path_deviation_m", "traverse/schedule_deviation_s")),
    ("residuals (px)", None, ("residual_rms_px", "fix_rms_px")),
    ("guidance (deg)", (-90.0, 90.0), ("guidance/delta_azimuth_deg",
                                       "guidance/delta_elevation_deg")),
    ("IMU (deg/s)", None, ("imu/gyro_dps",)),
    ("stars", None, ("stars_matched",)),
    ("battery (%)", (0.0, 100.0), ("health/battery_percent",)),
    ("disk (GB)", None, ("health/disk_free_gb",)),
    ("temperature (C)", (0.0, 100.0), ("health/cpu_temperature_c",)),
)  # fmt: skip


def _plots(devices: Sequence[str], timeline: str, window_s: float | None) -> Any:
    import rerun.blueprint as rrb
    import rerun.encodings as enc

    ranges = axis_x = None
    if window_s is not None:
        start = rrb.TimeRangeBoundary.cursor_relative(seconds=-window_s)
        end = rrb.TimeRangeBoundary.cursor_relative()
        ranges = rrb.VisibleTimeRange(timeline, start=start, end=end)
        # The x axis spans the whole window, not only the span of the data in it.
        axis_x = rrb.TimeAxis(view_range=enc.TimeRange(start=start, end=end))
    views = []
    for name, y_range, series in PLOTS:
        contents = [f"/devices/{d}/{s}" for d in devices for s in series] or ["/devices/**"]
        axis = None if y_range is None else rrb.ScalarAxis(range=y_range)
        views.append(rrb.TimeSeriesView(
            origin="/devices", contents=contents, name=name, axis_x=axis_x, axis_y=axis,
            time_ranges=ranges))  # fmt: skip
    return rrb.Tabs(*views, name="plots")


def _left(devices: Sequence[str], map_half_width_m: float) -> Any:
    import rerun.blueprint as rrb

    # Opens on the first few km round the origin (an EVA's span), the hillshade goes further.
    h = map_half_width_m
    bounds = rrb.VisualBounds2D(x_range=(-h, h), y_range=(-h, h))
    tabs: list[Any] = [
        rrb.Spatial2DView(origin="/map", name="map (east, north, m)", visual_bounds=bounds),
        rrb.Spatial3DView(origin="/", name="3-D site",
                          contents=["+ /**", "- /star_images/**", "- /map/**"]),
    ]  # fmt: skip
    for d in devices:
        tabs.append(rrb.Horizontal(
            rrb.Spatial2DView(origin=f"/devices/{d}/camera/image", name=f"{d}: horizon image"),
            rrb.Spatial2DView(origin=f"/star_images/{d}", name=f"{d}: star image"),
            column_shares=[3, 2], name=f"{d}: images",
        ))  # fmt: skip
    return rrb.Tabs(*tabs, active_tab=0)


def ground_blueprint(devices: Sequence[str] = (), *, timeline: str = "device_time",
                     window_s: float | None = 1800.0,
                     map_half_width_m: float = 3000.0) -> Any:  # fmt: skip
    """The layout (module doc); ``window_s`` None: the plots show all time (a review);
    ``map_half_width_m``: how much of the map the view opens on."""
    import rerun.blueprint as rrb

    alarms = rrb.Horizontal(
        rrb.TextDocumentView(origin="/alarms/status", name="alarms"),
        rrb.TextLogView(origin="/alarms/log", name="alarm log"),
        column_shares=[3, 2],
    )
    logs = rrb.Tabs(
        rrb.TextLogView(origin="/events", name="events"),
        rrb.TextDocumentView(origin="/commands", name="commands"),
        rrb.TextLogView(origin="/", name="all logs"),
    )
    right = rrb.Vertical(alarms, _plots(devices, timeline, window_s), logs,
                         row_shares=[2, 3, 2])  # fmt: skip
    return rrb.Blueprint(
        rrb.Horizontal(_left(devices, map_half_width_m), right, column_shares=[3, 2]),
        # Follow the newest data (live, the bridge's own events are on "bridge_time").
        rrb.TimePanel(timeline=timeline, play_state="following"),
        collapse_panels=True,
    )

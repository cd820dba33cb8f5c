"""What the ground station watches on every sample: named limits and their alarms
(`alarms`), the command history (`command_history`), the event list, and the EVA plan
(`traverse`) beside each device's fixes.

The bridge feeds it decoded messages' quantities and calls `Supervisor.tick_device` on its
poll (twice a second) for what grows with time alone: the age of the last fix and of the
link. Everything it logs goes through ``emit`` on the bridge's current time (the message's
device time and the ground's clock, both timelines), under:

- ``alarms/log`` (every alarm change, at its level) and ``alarms/status`` (the status table
  per device, markdown), re-logged on every change;
- ``events``: commands, state changes and alarm changes of every device, on one timeline;
- ``commands``: the command history table;
- ``devices/<id>/fix_age_s``, ``devices/<id>/traverse/*`` and the map's ``planned`` point.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from horizon_nav.ground.alarms import AlarmBoard, Limit, Transition, load_limits
from horizon_nav.ground.command_history import ENDING_STATES, CommandHistory, CommandRecord
from horizon_nav.ground.map_layer import age_text, log_fix_label, to_map
from horizon_nav.ground.scene import Origin
from horizon_nav.ground.traverse import PathGeometry, Traverse

Emit = Callable[[str, Any], None]
PLAN_GREY, PLANNED_CYAN = [180, 180, 255], [120, 220, 255]


class Supervisor:
    def __init__(self, emit: Emit, *, limits: list[Limit] | None = None,
                 traverse: Traverse | None = None, age_every_s: float = 10.0) -> None:  # fmt: skip
        self.board = AlarmBoard(load_limits() if limits is None else limits)
        self.commands = CommandHistory()
        self.traverse = traverse
        self._emit = emit
        self._age_every_s = age_every_s
        # device -> (its clock at the last message, the ground's clock then), UNIX s
        self.heard: dict[str, tuple[float, float]] = {}
        self.last_fix: dict[str, tuple[float, str]] = {}  # device -> (fix time, its name)
        self._state: dict[str, str] = {}
        self._paths: dict[str, PathGeometry | None] = {}
        self._age_logged: dict[str, float] = {}
        self._along: dict[str, float] = {}  # device -> along its route at the last fix, m

    # -- limits and alarms ---------------------------------------------------------------

    def quantity(self, device: str, name: str, value: float | str | None, t_s: float) -> None:
        self.log_transitions(self.board.evaluate(device, name, value, t_s))

    def log_transitions(self, transitions: list[Transition]) -> None:
        import rerun as rr

        if not transitions:
            return
        for tr in transitions:
            self._emit("alarms/log", rr.TextLog(tr.text, level=tr.level))
            self._emit("events", rr.TextLog(f"alarm: {tr.text}", level=tr.level))
        self._emit("alarms/status", rr.TextDocument(self.board.table_markdown(),
                                                    media_type="text/markdown"))  # fmt: skip

    def acknowledge(self, t_s: float, *, device: str | None = None, limit: str | None = None,
                    by: str = "operator") -> int:  # fmt: skip
        done = self.board.acknowledge(t_s, device=device, limit=limit, by=by)
        self.log_transitions(done)
        return len(done)

    # -- per message ---------------------------------------------------------------------

    def heard_from(self, device: str, device_t_s: float, wall_s: float) -> None:
        self.heard[device] = (device_t_s, wall_s)

    def state(self, device: str, name: str, text: str, request_id: str, t_s: float,
              wall_s: float) -> None:  # fmt: skip
        """A State (not a guidance repeat): an event when it changed, the capture limit, and
        the outcome of the Locate it ends."""
        import rerun as rr

        if self._state.get(device) != name:
            self._state[device] = name
            level = "WARN" if name == "failed" else "INFO"
            self._emit("events", rr.TextLog(f"{device}: {name}: {text}".rstrip(": "),
                                            level=level))  # fmt: skip
        self.quantity(device, "capture_state", name, t_s)
        if name in ENDING_STATES:
            self._answered(device, request_id, name, wall_s)

    def fix(self, device: str, *, ok: bool, request_id: str, bundle_id: str, t_s: float,
            wall_s: float, summary: str) -> None:  # fmt: skip
        """A Fix: the age clock restarts (ok fixes only) and it answers its Locate."""
        if ok:
            self.last_fix[device] = (t_s, bundle_id)
            self._age_logged.pop(device, None)
        self._answered(device, request_id, summary, wall_s)

    def command(self, device: str, command: str, msg: Any, wall_s: float) -> None:
        import rerun as rr

        detail = ""
        if command == "locate" and msg.HasField("azimuth_hint_deg"):
            detail = f"toward {msg.azimuth_hint_deg:.0f} deg"
        elif command == "set_prior":
            detail = f"{msg.lat_deg:.5f}, {msg.lon_deg:.5f} +- {msg.sigma_m:.0f} m"
        elif command == "calibrate":
            detail = f"{msg.images or 'default'} orientations"
        rec = CommandRecord(device, command, msg.request_id, msg.header.device_id, wall_s,
                            detail)  # fmt: skip
        self.commands.sent(rec)
        self._emit("events", rr.TextLog(rec.line()))
        self._table()

    def _answered(self, device: str, request_id: str, outcome: str, wall_s: float) -> None:
        import rerun as rr

        rec = self.commands.answered(device, request_id, outcome, wall_s)
        if rec is not None:
            self._emit("events", rr.TextLog(f"{device}: locate {request_id} -> {outcome} "
                                            f"({rec.latency_s:.1f} s)"))  # fmt: skip
            self._table()

    def _table(self) -> None:
        import rerun as rr

        self._emit("commands", rr.TextDocument(self.commands.table_markdown(),
                                               media_type="text/markdown"))  # fmt: skip

    def restate(self, origin: Origin) -> None:
        """The tables and the planned paths again (a new recording file)."""
        import rerun as rr

        self._emit("alarms/status", rr.TextDocument(self.board.table_markdown(),
                                                    media_type="text/markdown"))  # fmt: skip
        self._table()
        drawn = [d for d, g in self._paths.items() if g is not None]
        self._paths.clear()
        for device in drawn:
            self.path(device, origin)

    # -- the EVA plan ----------------------------------------------------------------------

    def path(self, device: str, origin: Origin) -> PathGeometry | None:
        """The device's planned path (drawn on the map the first time), or None."""
        if self.traverse is None:
            return None
        if device not in self._paths:
            wps = self.traverse.path_for(device)
            self._paths[device] = None
            if wps:
                geom = self._paths[device] = PathGeometry(wps, origin, self.traverse.body)
                own = self.traverse.paths.get(device) is not None
                self._draw_path(device if own else "all", geom, [w.name for w in wps],
                                [w.t_s for w in wps])  # fmt: skip
        return self._paths[device]

    def _draw_path(self, key: str, geom: PathGeometry, names: list[str],
                   times: list[float]) -> None:  # fmt: skip
        from datetime import UTC, datetime

        import rerun as rr

        pts = to_map(geom.enu_m)
        labels = [f"{n} {datetime.fromtimestamp(t, UTC):%H:%M}"
                  for n, t in zip(names, times, strict=True)]  # fmt: skip
        path = rr.LineStrips2D([pts], colors=[PLAN_GREY], radii=[-1.0], labels=[f"plan: {key}"])
        self._emit(f"map/traverse/{key}/path", path)
        self._emit(f"map/traverse/{key}/waypoints",
                   rr.Points2D(pts, radii=[-3.0], colors=[PLAN_GREY], labels=labels))  # fmt: skip

    def deviation(self, device: str, origin: Origin, p_enu: Any, t_s: float) -> None:
        """A fix against the plan: plots, the map's planned point, the two limits."""
        import rerun as rr

        geom = self.path(device, origin)
        if geom is None:
            return
        d = geom.deviation(p_enu, t_s, after_along_m=self._along.get(device))
        self._along[device] = d.along_track_m
        dev = f"devices/{device}"
        self._emit(f"{dev}/traverse/path_deviation_m", rr.Scalars(d.cross_track_m))
        self._emit(f"{dev}/traverse/schedule_deviation_s", rr.Scalars(d.schedule_s))
        planned = to_map(np.asarray(d.planned_enu_m)[None])
        self._emit(f"map/devices/{device}/planned",
                   rr.Points2D(planned, radii=[-4.0], colors=[PLANNED_CYAN]))  # fmt: skip
        self.quantity(device, "path_deviation_m", d.cross_track_m, t_s)
        self.quantity(device, "schedule_deviation_abs_s", abs(d.schedule_s), t_s)

    # -- on the poll ---------------------------------------------------------------------

    def device_clock(self, device: str, wall_now: float) -> float:
        """The device's clock now: its last message's time plus the ground's time since."""
        t, wall = self.heard[device]
        return t + (wall_now - wall)

    def tick_device(self, device: str, wall_now: float) -> None:
        """Link age and fix age against their limits; the fix's age on the map and in the
        plots every ``age_every_s``. The caller has set the timelines to this device's clock."""
        import rerun as rr

        t_dev = self.device_clock(device, wall_now)
        self.quantity(device, "link_age_s", wall_now - self.heard[device][1], t_dev)
        fix = self.last_fix.get(device)
        if fix is None:
            return
        age = t_dev - fix[0]
        self.quantity(device, "fix_age_s", age, t_dev)
        if wall_now - self._age_logged.get(device, -math.inf) >= self._age_every_s:
            self._age_logged[device] = wall_now
            self._emit(f"devices/{device}/fix_age_s", rr.Scalars(age))
            log_fix_label(self._emit, device, f"{device} {age_text(age)}")

"""``horizon-nav ground``: the ground station. Live (every device's Zenoh streams into Rerun)
or offline (capture bundles into a recording). The parser lives here too, to keep cli.py a
table of contents."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path
from typing import Any

DESCRIPTION = """\
Watch devices live, or review their captures, in Rerun.

Live (the default): subscribe to horizon_nav/*/** on --connect and show, per device:
- a map (top-down, metres east and north of the first fix; with --dem over the hillshade):
  the track, the last fix with its 1- and 2-sigma ellipses, the protection level as a
  circle, the camera's heading and the fix's age; the planner's layer (--plan) and the EVA
  plan (--traverse) with where each device should be now;
- the 3-D site (the terrain mesh, fixes with 3-sigma ellipsoids, the camera at its pose);
- the horizon image with the observed and predicted horizon, and the star image;
- plots, one per unit: position sigma and HPL (m), fix age (s), plan deviation (m, s),
  residuals (px), guidance (deg), IMU (deg/s), battery (%), disk (GB), temperature (C);
- alarms: named limits (--limits) checked on every sample (fix age, HPL, battery, disk,
  temperature, IMU / camera / link health, integrity, link loss, plan deviation, failed
  presses), as a status table and an alarm log; acknowledged alarms stay until they clear;
- events: every command (Locate, Cancel, SetPrior: from whom, its outcome) and every state
  change, on one timeline, and the command table.
A late start, or a link that drops and comes back, catches up from the devices' cached state.
Type in the terminal to acknowledge: "ack" (every alarm), "ack DEVICE", "ack DEVICE LIMIT";
"alarms" prints the table.

Offline (--from-bundles): the same scene from capture bundles on disk (a folder of a whole
day's captures is read one bundle at a time, with a progress bar) at the captures' times.

Sinks (any combination): --record FILE.rrd; --serve, the web viewer at the printed URL
(bound to 127.0.0.1 unless --bind); --spawn, the native viewer (needs a display). Live
without a sink: --spawn when there is a display, else an error naming the others.
"""

EPILOG = """\
examples:
  # terminal 1: a simulated press, published on tcp/127.0.0.1:7447
  horizon-nav demo
  # terminal 2 (start it first, or any time during the press): open the printed URL
  horizon-nav ground --connect tcp/127.0.0.1:7447 --serve
  # record a session for later (open with `rerun live.rrd`)
  horizon-nav ground --connect tcp/127.0.0.1:7447 --record live.rrd --duration-s 60
  # review captures on disk, over the terrain
  horizon-nav ground --from-bundles demo_out/captures --dem DEM.tif --record review.rrd
  # an EVA: the plan beside the tracks, stricter limits, a new file every 200 MB
  horizon-nav ground --serve --traverse eva.geojson --limits limits.toml --record eva.rrd \
      --rotate-mb 200

Limits: the shipped set is device/horizon_nav/ground/limits.toml; a --limits file replaces
limits by name ([limits.hpl] above = { warn = 50.0, alarm = 150.0 }) or switches one off
(enabled = false). The EVA plan is GeoJSON in the body's lat/lon: Point waypoints with a
"time" (ISO 8601 UTC) and optional "name" and "device", or one LineString per device with
"times"; "body": "moon" | "earth" at the top.

The viewers run with Rerun's usage analytics switched off (a private config directory
under $HORIZON_NAV_CACHE, default ~/.cache/horizon-nav/rerun).
"""


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser], formatter: Any) -> None:
    p = sub.add_parser(
        "ground",
        help="ground station: devices live, or capture bundles, in Rerun",
        formatter_class=formatter,
        description=DESCRIPTION,
        epilog=EPILOG,
    )
    p.add_argument("--from-bundles", nargs="+", type=Path, metavar="DIR",
                   help="offline: bundle directories, or folders holding them")  # fmt: skip
    p.add_argument("--dem", action="append", metavar="PATH",
                   help="DEM for the terrain mesh (repeat to stack, finest first)")  # fmt: skip
    p.add_argument(
        "--plan",
        type=Path,
        metavar="PLAN.json",
        help="the planner's map (`horizon-nav plan --json`) as a layer: sites "
        "coloured by the best predicted sigma, arrows along the best heading",
    )
    p.add_argument("--traverse", type=Path, metavar="PLAN.geojson",
                   help="the EVA plan: waypoints with planned times (see below); deviation "
                   "from the path and the timeline per device, with limits")  # fmt: skip
    p.add_argument("--limits", type=Path, metavar="FILE.toml",
                   help="alarm limits over the shipped ones (see below)")  # fmt: skip
    p.add_argument("--window-min", type=float, default=30.0, metavar="MIN",
                   help="live: the plots' sliding window, minutes")  # fmt: skip
    p.add_argument("--rotate-mb", type=float, default=50.0, metavar="MB",
                   help="live --record: start FILE-0001.rrd, -0002, ... whenever the current "
                   "file passes this size, each one opening on its own (Rerun's file sink "
                   "holds some memory per chunk until its file closes); 0: one file")  # fmt: skip
    p.add_argument("--connect", default="tcp/127.0.0.1:7447", metavar="ENDPOINT",
                   help="live: the Zenoh endpoint of a device or router")  # fmt: skip
    p.add_argument("--record", type=Path, metavar="FILE.rrd", help="write the recording here")
    p.add_argument("--serve", action="store_true",
                   help="serve the web viewer (prints its URL)")  # fmt: skip
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDR",
                   help="--serve: the address to listen on ('0.0.0.0' or '::': every "
                   "interface; mind that anyone who reaches it sees the data)")  # fmt: skip
    p.add_argument("--web-port", type=int, metavar="PORT", help="--serve: HTTP port (free one)")
    p.add_argument("--grpc-port", type=int, metavar="PORT",
                   help="--serve: the viewer's data port (a free one)")  # fmt: skip
    p.add_argument("--spawn", action="store_true", help="open the native viewer")
    p.add_argument("--duration-s", type=float, metavar="S",
                   help="live: stop after this long (default: until Ctrl-C)")  # fmt: skip
    p.add_argument(
        "--json",
        action="store_true",
        help='print {"recording", "url", "received", "malformed", ...} at the end',
    )


def run(args: argparse.Namespace) -> int:
    if not args.window_min > 0:
        raise ValueError(f"--window-min {args.window_min:g}: give the plots' window in minutes, "
                         "more than 0 (30 by default)")  # fmt: skip
    out = _offline(args) if args.from_bundles else _live(args)
    print(json.dumps(out) if args.json else _summary(out), flush=True)
    return 0


def _viewers(args: argparse.Namespace, files: tuple[Path, ...] = ()) -> list[Any]:
    """The viewers asked for (live without any sink: the native one)."""
    from horizon_nav.ground.sinks import start_native_viewer, start_web_viewer

    viewers = []
    if args.serve:
        viewers.append(start_web_viewer(bind=args.bind, grpc_port=args.grpc_port,
                                        web_port=args.web_port, files=files))  # fmt: skip
        print(f"web viewer: open {viewers[-1].web_url}", flush=True)
    if args.spawn or (not args.from_bundles and args.record is None and not args.serve):
        viewers.append(start_native_viewer(files=files))
    return viewers


def _stop_event(duration_s: float | None) -> tuple[threading.Event, threading.Timer | None]:
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    timer = threading.Timer(duration_s, stop.set) if duration_s is not None else None
    if timer is not None:
        timer.start()
    return stop, timer


def _summary(out: dict[str, Any]) -> str:
    parts = [f"{k} {out[k]}" for k in ("bundles", "received", "malformed") if k in out]
    if out.get("recording"):
        parts.append(f"recording {out['recording']}")
    return "ground: " + ", ".join(parts)


def _layers(args: argparse.Namespace, body: Any = None) -> dict[str, Any]:
    """The planner's map, the EVA plan and the limits the flags name (errors say which file
    and what to fix, before any viewer starts)."""
    from horizon_nav.ground.alarms import load_limits
    from horizon_nav.ground.plan_layer import read_plan
    from horizon_nav.ground.traverse import read_traverse

    return {
        "plan": None if args.plan is None else read_plan(args.plan),
        "traverse": None if args.traverse is None else read_traverse(args.traverse, body=body),
        "limits": load_limits(args.limits),
    }


def _offline(args: argparse.Namespace) -> dict[str, Any]:
    from tqdm import tqdm

    from horizon_nav.core.bodies import EARTH, MOON
    from horizon_nav.ground.recording import bundle_dirs, bundles_to_rrd

    if args.record is None:
        raise ValueError("--from-bundles needs --record FILE.rrd (then `rerun FILE.rrd`)")
    info = _first_info(bundle_dirs(list(args.from_bundles)))
    terrain = None
    if args.dem and info is not None:
        from horizon_nav.core.dem.site import load_site_terrain

        terrain = load_site_terrain([Path(x) for x in args.dem], lat_deg=info.prior.lat_deg,
                                    lon_deg=info.prior.lon_deg, radius_m=25_000.0)  # fmt: skip
    body = None if info is None else MOON if info.body == "moon" else EARTH
    bar = tqdm(total=0, unit="bundle", desc="bundles", disable=not sys.stderr.isatty())

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    with bar:
        out = bundles_to_rrd(list(args.from_bundles), args.record, terrain=terrain,
                             progress=progress, **_layers(args, body))  # fmt: skip
    for line in out["broken"]:
        print(f"skipped {line}", file=sys.stderr)
    result = {k: out[k] for k in ("recording", "bundles", "broken", "terrain_triangles",
                                  "plan_sites", "alarms_showing")}  # fmt: skip
    viewers = _viewers(args, files=(args.record,))
    web = [v for v in viewers if v.web_url]
    result["url"] = web[0].web_url if web else None
    if web:  # serve the file until Ctrl-C (or --duration-s)
        stop, timer = _stop_event(args.duration_s)
        print("serving; Ctrl-C to stop", flush=True)
        stop.wait()
        if timer is not None:
            timer.cancel()
        for v in web:
            v.close()
    return result


def _first_info(dirs: list[Path]) -> Any:
    """The first bundle.json that reads (its prior and body choose the terrain and the plan's
    body); None when none does (`bundles_to_rrd` then says which are broken)."""
    from horizon_nav.core.bundle import BundleError
    from horizon_nav.core.bundle.io import check_bundle_files

    for d in dirs:
        try:
            return check_bundle_files(d)
        except BundleError:
            continue
    return None


def _terrain_loader(dems: list[str] | None) -> Any:
    if not dems:
        return None
    from horizon_nav.core.dem.errors import DemOutsideCoverage
    from horizon_nav.core.dem.site import load_site_terrain

    def load(lat_deg: float, lon_deg: float) -> Any:
        try:
            return load_site_terrain([Path(x) for x in dems], lat_deg=lat_deg, lon_deg=lon_deg,
                                     radius_m=25_000.0)  # fmt: skip
        except DemOutsideCoverage:
            return None

    return load


def _live(args: argparse.Namespace) -> dict[str, Any]:
    import rerun as rr
    import zenoh

    from horizon_nav.appliance.config import ZenohSection
    from horizon_nav.appliance.telemetry import zenoh_config
    from horizon_nav.ground.blueprint import ground_blueprint
    from horizon_nav.ground.bridge import Bridge, run_bridge
    from horizon_nav.ground.sinks import Rotation, attach

    layers = _layers(args)
    window_s = args.window_min * 60.0
    viewers = _viewers(args)
    try:
        rec = rr.RecordingStream("horizon-nav-ground")
        blueprint = ground_blueprint(window_s=window_s)
        attach(rec, record=args.record, viewers=viewers, blueprint=blueprint)
        bridge = Bridge(rec, terrain_for=_terrain_loader(args.dem), window_s=window_s, **layers)
        rotation = None
        if args.rotate_mb and args.record is not None:
            rotation = Rotation(rec, args.record, args.rotate_mb * 1e6, viewers, blueprint)
        session = zenoh.open(zenoh_config(ZenohSection(listen=(), connect=(args.connect,))))
        stop, timer = _stop_event(args.duration_s)
        _start_console(bridge)
        try:
            run_bridge(session, rec, stop, bridge=bridge,
                       on_poll=None if rotation is None else rotation.poll)  # fmt: skip
        finally:
            if timer is not None:
                timer.cancel()
            session.close()  # type: ignore[no-untyped-call]
            rec.flush()
            rec.disconnect()  # finish the file (its footer)
    finally:
        for v in viewers:
            if v.web_url:  # the web viewer is our server; a native window stays open
                v.close()
    web = next((v.web_url for v in viewers if v.web_url), None)
    files = [str(args.record)] if args.record is not None else []
    if rotation is not None:
        files = [str(f) for f in rotation.files]
    return {"recording": files[-1] if files else None, "files": files, "url": web,
            "received": bridge.received, "malformed": bridge.malformed,
            "terrain_triangles": bridge.terrain_triangles,
            "alarms_showing": bridge.supervisor.board.active}  # fmt: skip


CONSOLE_HELP = ('type "ack" (every alarm), "ack DEVICE", "ack DEVICE LIMIT", "alarms" (the '
                'table), "help"')  # fmt: skip


def console_command(bridge: Any, line: str, *, by: str = "operator") -> str:
    """One line typed at the ground station's terminal -> the answer to print."""
    words = line.split()
    if not words:
        return ""
    if words[0] == "ack" and len(words) <= 3:
        n = bridge.acknowledge(device=words[1] if len(words) > 1 else None,
                               limit=words[2] if len(words) > 2 else None, by=by)  # fmt: skip
        return f"acknowledged {n} alarm{'s' if n != 1 else ''}"
    if words == ["alarms"]:
        return str(bridge.alarm_table())
    return f"unknown command {line.strip()!r}: {CONSOLE_HELP}"


def _start_console(bridge: Any) -> None:
    """Read acknowledgements from the terminal (only when there is one)."""
    import getpass

    if not sys.stdin or not sys.stdin.isatty():
        return
    by = getpass.getuser()
    print(f"ground console: {CONSOLE_HELP}", flush=True)

    def read() -> None:
        for line in sys.stdin:
            answer = console_command(bridge, line, by=by)
            if answer:
                print(answer, flush=True)

    threading.Thread(target=read, name="ground-console", daemon=True).start()

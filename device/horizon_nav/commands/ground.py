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

Live (the default): subscribe to horizon_nav/*/** on --connect and draw, per device
(devices/<id>/...), its fixes with 3-sigma ellipsoids, the EKF track, the truth when
simulated, the camera at the capture pose with the horizon image and the observed and
predicted horizon on it, the star image, and time series (sigma, residuals, stars matched,
IMU rates, guidance, health), with the state machine's states and log lines as text. With
--dem, the terrain around the first fix as a shaded mesh. A late start, or a link that drops
and comes back, catches up from the devices' cached state.

Offline (--from-bundles): the same scene from capture bundles on disk, one per capture on a
'capture' timeline.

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


def _offline(args: argparse.Namespace) -> dict[str, Any]:
    from horizon_nav.ground.plan_layer import read_plan
    from horizon_nav.ground.recording import bundles_to_rrd

    if args.record is None:
        raise ValueError("--from-bundles needs --record FILE.rrd (then `rerun FILE.rrd`)")
    terrain = None
    if args.dem:
        from horizon_nav.core.bundle import read_bundle
        from horizon_nav.core.dem.site import load_site_terrain

        first = next((d for p in args.from_bundles for d in _bundle_dirs(p)), None)
        if first is not None:
            b = read_bundle(first)
            pr = b.info.prior
            terrain = load_site_terrain([Path(x) for x in args.dem], lat_deg=pr.lat_deg,
                                        lon_deg=pr.lon_deg, radius_m=25_000.0)  # fmt: skip
    plan = None if args.plan is None else read_plan(args.plan)
    out = bundles_to_rrd(list(args.from_bundles), args.record, terrain=terrain, plan=plan)
    for line in out["broken"]:
        print(f"skipped {line}", file=sys.stderr)
    result = {k: out[k] for k in ("recording", "bundles", "broken", "terrain_triangles",
                                  "plan_sites")}  # fmt: skip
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


def _bundle_dirs(p: Path) -> list[Path]:
    if (p / "bundle.json").exists():
        return [p]
    return sorted(q.parent for q in p.glob("*/bundle.json"))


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
    from horizon_nav.ground.bridge import run_bridge
    from horizon_nav.ground.plan_layer import read_plan
    from horizon_nav.ground.sinks import attach

    plan = None if args.plan is None else read_plan(args.plan)
    viewers = _viewers(args)
    try:
        rec = rr.RecordingStream("horizon-nav-ground")
        attach(rec, record=args.record, viewers=viewers, blueprint=ground_blueprint())
        session = zenoh.open(zenoh_config(ZenohSection(listen=(), connect=(args.connect,))))
        stop, timer = _stop_event(args.duration_s)
        try:
            bridge = run_bridge(session, rec, stop, terrain_for=_terrain_loader(args.dem),
                                plan=plan)  # fmt: skip
        finally:
            if timer is not None:
                timer.cancel()
            session.close()
            rec.flush()
            rec.disconnect()  # finish the file (its footer)
    finally:
        for v in viewers:
            if v.web_url:  # the web viewer is our server; a native window stays open
                v.close()
    web = next((v.web_url for v in viewers if v.web_url), None)
    return {"recording": None if args.record is None else str(args.record), "url": web,
            "received": bridge.received, "malformed": bridge.malformed,
            "terrain_triangles": bridge.terrain_triangles}  # fmt: skip

"""A stand-in device for the GUI's Zenoh loopback test (gui/tests/loopback.rs).

Run from the repository root: ``uv run --frozen python gui/tests/publisher.py --listen
tcp/127.0.0.1:PORT --device loop-1``. It listens as a Zenoh peer on the loopback endpoint
and, like the device service:

- publishes a Fix and a Health once, before anyone connects, and answers ``get`` on
  ``horizon_nav/<id>/**`` with the latest State, Fix and Health (the GUI's catch-up);
- publishes State every 0.2 s, plus, once a second, a horizon Image whose thumbnail is the
  device's own JPEG (`horizon_nav.msgs.convert.thumbnail_from_array`, 200 x 120 px), and a payload that does not decode and one on
  a stream the GUI does not know (which it must count, not crash on);
- takes ``cmd/locate`` and ``cmd/cancel`` and checks them with `horizon_nav.msgs.encoding.decode`
  (which applies `horizon_nav.msgs.validate`, as the device does), printing
  ``LOCATE-OK <request_id> <sender>`` or ``LOCATE-BAD <reason>`` (same for CANCEL) on stdout;
  a good Locate moves its State to STAR_EXPOSURE with that request id.

It exits when its stdin closes (the test ended) or after ``--timeout`` seconds.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import zenoh

import numpy as np

from horizon_nav.msgs import convert, encoding, keys
from horizon_nav.msgs.errors import MalformedMessage
from horizon_nav.msgs.v1 import messages_pb2 as pb


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--listen", required=True, help="Zenoh endpoint, tcp/127.0.0.1:PORT")
    ap.add_argument("--device", default="loop-1")
    ap.add_argument("--lat", type=float, default=25.5, help="latitude of the published Fix")
    ap.add_argument("--timeout", type=float, default=120.0)
    args = ap.parse_args()
    if not args.listen.startswith("tcp/127.0.0.1:"):
        print("only loopback endpoints (tcp/127.0.0.1:PORT)", file=sys.stderr)
        return 2
    dev = keys.validate_device_id(args.device)

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("listen/endpoints", json.dumps([args.listen]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)

    lock = threading.Lock()
    latest: dict[str, tuple[bytes, str]] = {}
    seq = [0]
    state = {"state": pb.CAPTURE_STATE_IDLE, "request_id": "", "message": "ready: press to locate"}
    done = threading.Event()

    def header() -> pb.Header:
        seq[0] += 1
        return pb.Header(device_id=dev, seq=seq[0], t_ns=time.time_ns())

    def put(stream: keys.Stream, msg: object) -> None:
        payload, enc = encoding.encode(msg)  # type: ignore[arg-type]
        k = keys.key(dev, stream)
        session.put(k, payload, encoding=zenoh.Encoding(enc))
        with lock:
            latest[k] = (payload, enc)

    def on_query(query: zenoh.Query) -> None:
        with lock:
            items = list(latest.items())
        for k, (payload, enc) in items:
            if zenoh.KeyExpr(k).intersects(query.key_expr):
                query.reply(k, payload, encoding=zenoh.Encoding(enc))

    def on_command(sample: zenoh.Sample) -> None:
        k = str(sample.key_expr)
        _, stream = keys.parse_key(k)
        want = {keys.Stream.CMD_LOCATE: pb.Locate, keys.Stream.CMD_CANCEL: pb.Cancel}.get(stream)
        if want is None:
            return
        tag = "LOCATE" if want is pb.Locate else "CANCEL"
        try:
            msg = encoding.decode(sample.payload.to_bytes(), sample.encoding, want)
        except MalformedMessage as exc:
            print(f"{tag}-BAD {exc.reason}", flush=True)
            return
        print(f"{tag}-OK {msg.request_id or '-'} {msg.header.device_id}", flush=True)
        with lock:
            if want is pb.Locate:
                state.update(state=pb.CAPTURE_STATE_STAR_EXPOSURE, request_id=msg.request_id,
                             message="Hold still: exposing the stars")  # fmt: skip
            else:
                state.update(state=pb.CAPTURE_STATE_IDLE, request_id="", message="cancelled")

    queryable = session.declare_queryable(f"horizon_nav/{dev}/**", on_query)
    subscriber = session.declare_subscriber(f"horizon_nav/{dev}/cmd/**", on_command)

    fix = pb.Fix(header=header(), ok=True, t_ns=time.time_ns(), lat_deg=args.lat, lon_deg=30.5,
                 height_m=-12.0, position_body_m=[1.0, 2.0, 3.0],
                 covariance_enu_m2=[4.0, 0.0, 0.0, 0.0, 9.0, 0.0, 0.0, 0.0, 1.0],
                 method="tdlt", bundle_id=f"{dev}-bundle-1")  # fmt: skip
    put(keys.Stream.FIX, fix)
    health = pb.Health(header=header(), disk_free_bytes=10, disk_total_bytes=100, uptime_s=1.0)
    health.camera.status = pb.DEVICE_STATUS_OK
    health.camera.backend = "loopback"
    put(keys.Stream.HEALTH, health)

    rows, cols = np.mgrid[0:480, 0:800]
    scene = np.where(rows < 200 + 30 * np.sin(cols / 90.0), 500, 30000).astype(np.uint16)
    image = pb.Image(header=header(), kind=pb.IMAGE_KIND_HORIZON, encoding=pb.IMAGE_ENCODING_PNG16,
                     data=b"\x00", width_px=800, height_px=480, bit_depth=16, t_ns=time.time_ns(),
                     exposure_s=0.01, gain=1.0, bundle_id=f"{dev}-bundle-1")  # fmt: skip
    image.thumbnail.CopyFrom(convert.thumbnail_from_array(scene, max_px=200))

    def stdin_closed() -> None:
        sys.stdin.read()
        done.set()

    threading.Thread(target=stdin_closed, daemon=True).start()
    print("READY", flush=True)
    started = time.monotonic()
    tick = 0
    while not done.is_set() and time.monotonic() - started < args.timeout:
        with lock:
            st = dict(state)
        msg = pb.State(header=header(), state=st["state"], message=st["message"],
                       since_t_ns=time.time_ns(), request_id=st["request_id"],
                       attempt=1 if st["request_id"] else 0)  # fmt: skip
        put(keys.Stream.STATE, msg)
        if tick % 5 == 0:
            image.header.CopyFrom(header())
            put(keys.Stream.IMAGE_HORIZON, image)
            k = keys.key(dev, keys.Stream.STATE)
            session.put(k, b"\xff\x01garbage", encoding=zenoh.Encoding(encoding.encoding_for(pb.State)))
            session.put(f"horizon_nav/{dev}/future/stream", b"\x08\x01",
                        encoding=zenoh.Encoding(encoding.encoding_for(pb.State)))  # fmt: skip
        tick += 1
        done.wait(0.2)
    subscriber.undeclare()
    queryable.undeclare()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

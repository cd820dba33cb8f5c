"""The live bridge: every device's Zenoh streams into Rerun, as they arrive.

Subscribes to ``horizon_nav/*/**``; each sample is decoded by its key (`msgs.decode_sample`);
a malformed one is counted, logged as text and dropped, never fatal. On start (and again
whenever asked) it queries the devices' caches, so a bridge that starts late shows the
current state, fix and track at once. Entities: ``devices/<id>/...``; the local ENU frame is
anchored at the first fix seen (as in `recording`).
"""

from __future__ import annotations

import logging
import math
import threading
from typing import Any

import numpy as np

from horizon_nav.ground.recording import Origin, _ellipsoid
from horizon_nav.msgs import convert
from horizon_nav.msgs.encoding import decode_sample
from horizon_nav.msgs.errors import MalformedMessage
from horizon_nav.msgs.keys import Stream
from horizon_nav.msgs.v1 import messages_pb2 as pb

log = logging.getLogger(__name__)


class Bridge:
    """Logs decoded messages to ``rec`` (a `rerun.RecordingStream`)."""

    def __init__(self, rec: Any) -> None:
        self.rec = rec
        self.origin: Origin | None = None
        self.malformed = 0
        self.received = 0
        self._lock = threading.Lock()
        self._track: dict[str, list[Any]] = {}

    def on_sample(self, sample: Any) -> None:
        key = str(sample.key_expr)
        try:
            got = decode_sample(key, sample.payload.to_bytes(), sample.encoding)
        except MalformedMessage as exc:
            import rerun as rr

            with self._lock:
                self.malformed += 1
                rr.log(
                    "bridge/log",
                    rr.TextLog(f"dropped a malformed sample on {key}: {exc}", level="WARN"),
                    recording=self.rec,
                )
            return
        with self._lock:
            self.received += 1
            try:
                self.log(got.device_id, got.stream, got.message)
            except (MalformedMessage, ValueError) as exc:  # a message we cannot draw
                self.malformed += 1
                log.warning("bridge: %s on %s: %s", type(exc).__name__, key, exc)

    def log(self, device: str, stream: Stream, msg: Any) -> None:
        import rerun as rr

        dev = f"devices/{device}"
        self.rec.set_time("device_time", timestamp=msg.header.t_ns * 1e-9)
        if stream is Stream.STATE:
            name = pb.CaptureState.Name(msg.state).removeprefix("CAPTURE_STATE_").lower()
            rr.log(f"{dev}/state", rr.TextLog(f"{name}: {msg.message}"), recording=self.rec)
            if msg.HasField("guidance"):
                rr.log(
                    f"{dev}/guidance/delta_azimuth_deg",
                    rr.Scalars(msg.guidance.delta_azimuth_deg),
                    recording=self.rec,
                )
        elif stream is Stream.FIX and msg.ok:
            p_body = np.asarray(msg.position_body_m, dtype=np.float64)
            if self.origin is None:
                self.origin = Origin(p_body)
            p = self.origin.enu(p_body)
            rr.log(
                f"{dev}/fix",
                rr.Points3D([p], radii=[2.0], colors=[[40, 200, 80]], labels=[msg.bundle_id]),
                recording=self.rec,
            )
            if len(msg.covariance_enu_m2) == 9:
                half, q = _ellipsoid(np.asarray(msg.covariance_enu_m2).reshape(3, 3))
                rr.log(
                    f"{dev}/fix/ellipsoid",
                    rr.Ellipsoids3D(centers=[p], half_sizes=[half], quaternions=[q]),
                    recording=self.rec,
                )
        elif stream is Stream.FIX:
            rr.log(
                f"{dev}/state",
                rr.TextLog(f"no fix: {msg.reason}", level="WARN"),
                recording=self.rec,
            )
        elif stream is Stream.TRACK:
            state = convert.filter_state_from_track(msg)
            if self.origin is None:
                self.origin = Origin(state.position_body_m)
            p = self.origin.enu(state.position_body_m)
            pts = self._track.setdefault(device, [])
            pts.append(p)
            rr.log(f"{dev}/track", rr.LineStrips3D([np.asarray(pts)]), recording=self.rec)
            sigma = math.sqrt(max(float(np.trace(state.P[:2, :2])), 0.0))
            rr.log(f"{dev}/ekf_sigma_m", rr.Scalars(sigma), recording=self.rec)
        elif stream in (Stream.IMAGE_STAR, Stream.IMAGE_HORIZON):
            img = convert.array_from_image(msg)
            if img.dtype == np.uint16:
                scale = float(np.percentile(img, 99.5)) or 1.0
                img = (np.clip(img / scale, 0, 1) * 255).astype(np.uint8)
            rr.log(f"{dev}/{stream.value}", rr.Image(img), recording=self.rec)
        elif stream is Stream.HEALTH:
            rr.log(
                f"{dev}/health/disk_free_gb",
                rr.Scalars(msg.disk_free_bytes / 1e9),
                recording=self.rec,
            )
            rr.log(
                f"{dev}/health/malformed_received",
                rr.Scalars(float(msg.counters.malformed_received)),
                recording=self.rec,
            )


def run_bridge(session: Any, rec: Any, stop: threading.Event, *, catch_up: bool = True) -> Bridge:
    """Subscribe (and ask the devices' caches) until ``stop``; returns the bridge's counts."""
    bridge = Bridge(rec)
    sub = session.declare_subscriber("horizon_nav/*/**", bridge.on_sample)
    try:
        if catch_up:
            for reply in session.get("horizon_nav/*/**", timeout=2.0):
                if reply.ok is not None:
                    bridge.on_sample(reply.ok)
        stop.wait()
    finally:
        sub.undeclare()
    return bridge

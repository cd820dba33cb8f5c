"""Telemetry over Eclipse Zenoh: publish the device's streams, take its commands.

Keys ``horizon_nav/<device_id>/<stream>`` (`msgs.keys`), payloads protobuf with their type in
the Zenoh encoding (``application/protobuf;horizon_nav.v1.<Message>``). A late joiner gets the
latest state, fix, track, health and config at once: a queryable on the device's own keys
answers ``get`` with the last message of each (``session.get("horizon_nav/<id>/**")``).
Commands (``cmd/locate``, ``cmd/cancel``, ``cmd/set_prior``) are decoded and validated on
Zenoh's thread and queued for the runner; a malformed one is counted and dropped.

Zenoh in peer mode works without any router or network: publications then reach nobody, the
device keeps capturing and storing, and a ground station that connects later asks the
queryable for the current state (and reads the bundles on disk for the rest).
"""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import threading
import time
from dataclasses import dataclass
from typing import Any

from google.protobuf.message import Message

from horizon_nav.appliance.config import ZenohSection
from horizon_nav.msgs.encoding import decode, encode, encoding_for
from horizon_nav.msgs.errors import MalformedMessage
from horizon_nav.msgs.keys import (
    COMMAND_STREAMS,
    STREAM_MESSAGE,
    InvalidKey,
    Stream,
    key,
    parse_key,
)

log = logging.getLogger(__name__)

# What a late joiner gets at once: the last of each (the horizon image and its points too,
# so a GUI that (re)connects after a capture still shows it).
CACHED = (Stream.STATE, Stream.FIX, Stream.TRACK, Stream.HEALTH, Stream.CONFIG,
          Stream.IMAGE_HORIZON, Stream.HORIZON_POINTS, Stream.CALIBRATION)  # fmt: skip


def zenoh_config(section: ZenohSection) -> Any:
    """A `zenoh.Config` from the config section (multicast scouting off unless asked)."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(section.mode))
    if section.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(section.listen)))
    if section.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(section.connect)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(section.multicast_scouting))
    if section.connect:
        # Retry a missing or lost peer every 0.2-1 s (Zenoh's default backs off to 4 s): a
        # viewer started before the device sees the start of its first press.
        retry = {"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 1.5}
        conf.insert_json5("connect/retry", json.dumps(retry))
    return conf


@dataclass(frozen=True)
class Command:
    stream: Stream
    message: Message


class Telemetry:
    """One Zenoh session for a device: `publish`, `commands` (a queue), counters."""

    def __init__(self, section: ZenohSection, device_id: str, *, session: Any = None) -> None:
        import zenoh

        self.device_id = device_id
        self._own = session is None
        try:
            self.session = session if session is not None else zenoh.open(zenoh_config(section))
        except zenoh.ZError as exc:
            raise OSError(
                f"cannot start Zenoh on {list(section.listen)}: {exc}; is another device "
                "service running, or the port taken? Set zenoh.listen"
            ) from exc
        self.commands: queue.Queue[Command] = queue.Queue(maxsize=256)
        self.malformed = 0
        self.published = 0
        self.commands_received = 0
        self._latest: dict[Stream, tuple[bytes, str]] = {}
        self._lock = threading.Lock()
        self._publishers: dict[Stream, Any] = {}
        self._sub = self.session.declare_subscriber(f"horizon_nav/{device_id}/cmd/**",
                                                    self._on_command)  # fmt: skip
        self._queryable = self.session.declare_queryable(f"horizon_nav/{device_id}/**",
                                                         self._on_query)  # fmt: skip

    def publish(self, stream: Stream, message: Message) -> None:
        """Encode (validating) and put; a bad message is a bug, logged and not sent."""
        try:
            payload, encoding = encode(message)
        except MalformedMessage as exc:
            log.error("not publishing an invalid %s: %s", stream.value, exc)
            return
        import zenoh

        self._publisher(stream, zenoh.Encoding(encoding)).put(payload)
        self.published += 1
        if stream in CACHED:
            with self._lock:
                self._latest[stream] = (payload, encoding)

    def _publisher(self, stream: Stream, encoding: Any) -> Any:
        pub = self._publishers.get(stream)
        if pub is None:
            pub = self.session.declare_publisher(key(self.device_id, stream), encoding=encoding)
            self._publishers[stream] = pub
        return pub

    def wait_for_listener(self, stream: Stream, timeout_s: float) -> bool:
        """True once a subscriber matches ``stream`` (a GUI, the ground bridge), False after
        ``timeout_s``: a demo that presses at once then shows its viewer the whole press."""
        import zenoh

        pub = self._publisher(stream, zenoh.Encoding(encoding_for(STREAM_MESSAGE[stream])))
        deadline = time.monotonic() + timeout_s
        while not pub.matching_status.matching:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)
        return True

    def peers(self) -> int:
        """Zenoh peers and routers connected now (0 when the session is closed)."""
        try:
            info = self.session.info
            return len(list(info.peers_zid())) + len(list(info.routers_zid()))
        except Exception:  # a closed session
            return 0

    def _on_command(self, sample: Any) -> None:
        k = str(sample.key_expr)
        try:
            # The header names the sender (a GUI, the ground), the key the target: decode by
            # the stream's type without decode_sample's same-device check.
            _device, stream = parse_key(k)
            if stream not in COMMAND_STREAMS:
                raise MalformedMessage(f"{k} is not a command stream")
            message = decode(sample.payload.to_bytes(), sample.encoding, STREAM_MESSAGE[stream])
        except (MalformedMessage, InvalidKey) as exc:
            with self._lock:
                self.malformed += 1
            log.warning("dropped a malformed command on %s: %s", k, exc)
            return
        try:
            self.commands.put_nowait(Command(stream, message))
            with self._lock:
                self.commands_received += 1
        except queue.Full:
            log.warning("command queue full: dropped %s", k)

    def _on_query(self, query: Any) -> None:
        import zenoh

        with self._lock:
            latest = dict(self._latest)
        for stream, (payload, encoding) in latest.items():
            k = key(self.device_id, stream)
            if zenoh.KeyExpr(k).intersects(query.key_expr):
                query.reply(k, payload, encoding=zenoh.Encoding(encoding))

    def close(self) -> None:
        for ent in (self._sub, self._queryable, *self._publishers.values()):
            with contextlib.suppress(Exception):  # closing anyway
                ent.undeclare()
        if self._own:
            self.session.close()

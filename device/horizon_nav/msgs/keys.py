"""Zenoh key expressions: ``horizon_nav/<device_id>/<stream>``.

Streams, and the message each carries (`STREAM_MESSAGE`):

=================  ==============  =====================================================
stream             message         direction
=================  ==============  =====================================================
state              State           device -> all
imu                ImuBatch        device -> all
image/star         Image (STAR)    device -> all
image/horizon      Image (HORIZON) device -> all
horizon/points     HorizonPoints   device -> all
fix                Fix             device -> all
track              Track           device -> all
health             Health          device -> all
config             Config          device -> all
log                Log             device -> all
calibration        Calibration     device -> all
cmd/locate         Locate          GUI / ground -> device
cmd/cancel         Cancel          GUI / ground -> device
cmd/set_prior      SetPrior        GUI / ground -> device
cmd/calibrate      Calibrate       GUI / ground -> device
=================  ==============  =====================================================

A device id is 1-64 characters of ``a-z``, ``0-9``, ``-`` and ``_``, starting with a letter or
digit: one Zenoh chunk, free of the key-expression wildcards and separators (``*``, ``$``,
``/``, ``?``, ``#``), and the same in file names and URLs.
"""

from __future__ import annotations

import re
from enum import StrEnum

from google.protobuf.message import Message

from horizon_nav.msgs.v1 import messages_pb2 as pb

PREFIX = "horizon_nav"
DEVICE_ID_RE = re.compile(r"[a-z0-9][a-z0-9_-]{0,63}")


class InvalidKey(ValueError):
    """A device id or key expression that does not follow the scheme (the message says how)."""


class Stream(StrEnum):
    STATE = "state"
    IMU = "imu"
    IMAGE_STAR = "image/star"
    IMAGE_HORIZON = "image/horizon"
    HORIZON_POINTS = "horizon/points"
    FIX = "fix"
    TRACK = "track"
    HEALTH = "health"
    CONFIG = "config"
    LOG = "log"
    CALIBRATION = "calibration"
    CMD_LOCATE = "cmd/locate"
    CMD_CANCEL = "cmd/cancel"
    CMD_SET_PRIOR = "cmd/set_prior"
    CMD_CALIBRATE = "cmd/calibrate"


STREAM_MESSAGE: dict[Stream, type[Message]] = {
    Stream.STATE: pb.State,
    Stream.IMU: pb.ImuBatch,
    Stream.IMAGE_STAR: pb.Image,
    Stream.IMAGE_HORIZON: pb.Image,
    Stream.HORIZON_POINTS: pb.HorizonPoints,
    Stream.FIX: pb.Fix,
    Stream.TRACK: pb.Track,
    Stream.HEALTH: pb.Health,
    Stream.CONFIG: pb.Config,
    Stream.LOG: pb.Log,
    Stream.CALIBRATION: pb.Calibration,
    Stream.CMD_LOCATE: pb.Locate,
    Stream.CMD_CANCEL: pb.Cancel,
    Stream.CMD_SET_PRIOR: pb.SetPrior,
    Stream.CMD_CALIBRATE: pb.Calibrate,
}
"""The message type each stream carries."""

COMMAND_STREAMS = frozenset(
    {Stream.CMD_LOCATE, Stream.CMD_CANCEL, Stream.CMD_SET_PRIOR, Stream.CMD_CALIBRATE}
)

# Image streams: the Image.kind their messages must have.
IMAGE_STREAM_KIND: dict[Stream, int] = {
    Stream.IMAGE_STAR: pb.IMAGE_KIND_STAR,
    Stream.IMAGE_HORIZON: pb.IMAGE_KIND_HORIZON,
}


def validate_device_id(device_id: str) -> str:
    """``device_id`` unchanged when it follows the scheme, else `InvalidKey` saying why."""
    if not isinstance(device_id, str):
        raise InvalidKey(f"device id must be a string, got {type(device_id).__name__}")
    if DEVICE_ID_RE.fullmatch(device_id) is None:
        raise InvalidKey(
            f"invalid device id {device_id!r}: use 1-64 characters of a-z, 0-9, '-' and '_', "
            "starting with a letter or digit (for example 'hn-0001')"
        )
    return device_id


def key(device_id: str, stream: Stream | str) -> str:
    """The key expression one device publishes (or receives commands) on."""
    return f"{PREFIX}/{validate_device_id(device_id)}/{_stream(stream).value}"


def subscription(stream: Stream | str | None = None, device_id: str | None = None) -> str:
    """A key expression to subscribe with: one stream (or every stream, ``None``) of one
    device (or of every device, ``None``). ``subscription(Stream.FIX)`` is
    ``horizon_nav/*/fix``; ``subscription(device_id="hn-0001")`` is ``horizon_nav/hn-0001/**``.
    """
    dev = "*" if device_id is None else validate_device_id(device_id)
    tail = "**" if stream is None else _stream(stream).value
    return f"{PREFIX}/{dev}/{tail}"


def parse_key(key_expr: str) -> tuple[str, Stream]:
    """``(device_id, stream)`` of a concrete key, or `InvalidKey` (not ours, a bad device id,
    or a stream this version does not know)."""
    parts = str(key_expr).split("/", 2)
    if len(parts) != 3 or parts[0] != PREFIX:
        raise InvalidKey(f"key {key_expr!r} is not {PREFIX}/<device_id>/<stream>")
    device_id, name = parts[1], parts[2]
    validate_device_id(device_id)
    try:
        stream = Stream(name)
    except ValueError:
        raise InvalidKey(
            f"key {key_expr!r}: unknown stream {name!r} (known: "
            f"{', '.join(s.value for s in Stream)})"
        ) from None
    return device_id, stream


def _stream(stream: Stream | str) -> Stream:
    try:
        return Stream(stream)
    except ValueError:
        raise InvalidKey(
            f"unknown stream {stream!r} (known: {', '.join(s.value for s in Stream)})"
        ) from None

"""Payload encoding: the Zenoh encoding string that names a payload's type, and decoding that
checks it.

Every payload is one serialized message whose Zenoh encoding is
``application/protobuf;horizon_nav.v1.<Message>`` (`encoding_for`). A receiver passes the
sample's payload bytes and ``str(sample.encoding)`` to `decode` with the type it expects (or to
`decode_sample` with the key, which knows the type from the stream); anything unusable is one
exception, `MalformedMessage`, with the reason: the receiver counts it and drops the payload.

Sending::

    payload, enc = encode(msg)
    session.put(keys.key(device_id, Stream.FIX), payload, encoding=zenoh.Encoding(enc))

Receiving::

    try:
        got = decode_sample(str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding))
    except MalformedMessage as e:
        counters.malformed_received += 1
        log.warning("dropped a payload: %s", e.reason)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TypeVar

from google.protobuf.message import Message

from horizon_nav.msgs.errors import MalformedMessage
from horizon_nav.msgs.keys import IMAGE_STREAM_KIND, STREAM_MESSAGE, InvalidKey, Stream, parse_key
from horizon_nav.msgs.v1 import messages_pb2 as pb
from horizon_nav.msgs.validate import validate

__all__ = [
    "MEDIA_TYPE",
    "MalformedMessage",
    "Received",
    "decode",
    "decode_sample",
    "encode",
    "encoding_for",
    "type_name",
]

M = TypeVar("M", bound=Message)

MEDIA_TYPE = "application/protobuf"
MAX_PAYLOAD_BYTES = 256 * 1024 * 1024  # larger is refused undecoded (a full-size PNG16 is ~30 MB)


def type_name(message: Message | type[Message]) -> str:
    """The full protobuf name: ``horizon_nav.v1.Fix``."""
    return str(message.DESCRIPTOR.full_name)


def encoding_for(message: Message | type[Message]) -> str:
    """The Zenoh encoding string of a message or message type:
    ``application/protobuf;horizon_nav.v1.Fix``."""
    return f"{MEDIA_TYPE};{type_name(message)}"


def encode(message: Message, *, check: bool = True) -> tuple[bytes, str]:
    """``(payload, encoding)`` for one message; ``check`` validates it first (a message this
    side builds wrongly fails here, not at every receiver)."""
    if check:
        validate(message)
    return message.SerializeToString(deterministic=True), encoding_for(message)


def named_type(encoding: str | object) -> str:
    """The message type an encoding string names, or `MalformedMessage` when it names none."""
    enc = encoding if isinstance(encoding, str) else str(encoding)
    media, sep, schema = enc.partition(";")
    if media != MEDIA_TYPE:
        raise MalformedMessage(f"encoding {enc!r} is not {MEDIA_TYPE}")
    if not sep or not schema:
        raise MalformedMessage(f"encoding {enc!r} names no message type "
                               f"({MEDIA_TYPE};horizon_nav.v1.<Message>)")  # fmt: skip
    return schema


def decode(
    payload: bytes | bytearray | memoryview,
    encoding: str | object,
    expected: type[M],
    *,
    check: bool = True,
) -> M:
    """The ``expected`` message in ``payload``, after checking that ``encoding`` (a string, or
    a ``zenoh.Encoding``) names that type; ``check`` also applies the schema's rules
    (`horizon_nav.msgs.validate`). Raises `MalformedMessage` for a missing or other type,
    bytes that do not decode, or a message that breaks the rules."""
    want = type_name(expected)
    try:
        got = named_type(encoding)
    except MalformedMessage as e:
        raise MalformedMessage(f"{e.reason}; expected {encoding_for(expected)}",
                               type_name=want) from None  # fmt: skip
    if got != want:
        raise MalformedMessage(f"payload is {got} (encoding {str(encoding)!r}), expected {want}",
                               type_name=want)  # fmt: skip
    if not isinstance(payload, bytes | bytearray | memoryview):  # zenoh.ZBytes: .to_bytes()
        raise MalformedMessage(f"{want}: payload is a {type(payload).__name__}, not bytes",
                               type_name=want)  # fmt: skip
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MalformedMessage(f"{want}: payload of {len(payload)} bytes is over the "
                               f"{MAX_PAYLOAD_BYTES}-byte limit", type_name=want)  # fmt: skip
    msg = expected()
    try:
        msg.ParseFromString(bytes(payload))
    except Exception as e:  # DecodeError, and whatever else a hostile payload provokes
        raise MalformedMessage(
            f"{want}: {len(payload)}-byte payload does not decode ({type(e).__name__}: {e})",
            type_name=want,
        ) from None
    if check:
        validate(msg)
    return msg


@dataclass(frozen=True)
class Received:
    """A decoded sample: who sent it, on which stream, and the message."""

    device_id: str
    stream: Stream
    message: Message


def decode_sample(key_expr: str, payload: bytes | bytearray | memoryview,
                  encoding: str | object) -> Received:  # fmt: skip
    """Decode a sample by its key: the stream fixes the type (`keys.STREAM_MESSAGE`), the
    header's device id must be the key's, and an image's kind must be its stream's. Raises
    `MalformedMessage` for any of those or anything `decode` refuses."""
    try:
        device_id, stream = parse_key(key_expr)
    except InvalidKey as e:
        raise MalformedMessage(str(e)) from None
    msg: Any = decode(payload, encoding, STREAM_MESSAGE[stream])
    name = type_name(msg)
    if msg.header.device_id != device_id:
        raise MalformedMessage(f"{name} on {key_expr!r} says it is from device "
                               f"{msg.header.device_id!r}", type_name=name)  # fmt: skip
    kind = IMAGE_STREAM_KIND.get(stream)
    if kind is not None and msg.kind != kind:
        got = pb.ImageKind.Name(msg.kind) if msg.kind in pb.ImageKind.values() else msg.kind
        raise MalformedMessage(f"{name} of kind {got} on stream {stream.value}", type_name=name)
    return Received(device_id, stream, msg)

"""The one error a receiver handles: `MalformedMessage` (count it, drop the payload)."""

from __future__ import annotations


class MalformedMessage(ValueError):
    """A payload or message that cannot be used: the wrong type for its stream or encoding,
    bytes that do not decode, or values that break the schema's rules (an array of the wrong
    length, a NaN position, a Config whose hash does not match its text).

    ``reason`` says which, naming the message type; ``type_name`` is the full protobuf name
    expected (``horizon_nav.v1.Fix``) when known.
    """

    def __init__(self, reason: str, *, type_name: str | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.type_name = type_name

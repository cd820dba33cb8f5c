"""Messages: the protobuf schema's generated code and its Python side.

- ``v1/messages_pb2`` (generated from ``device/proto/horizon_nav/v1/messages.proto`` by
  `codegen`, committed; ``make proto`` regenerates it)
- `keys`: the Zenoh key scheme ``horizon_nav/<device_id>/<stream>`` and each stream's message
- `encoding`: the Zenoh encoding ``application/protobuf;horizon_nav.v1.<Message>``, `decode`
- `validate`: the schema's rules beyond protobuf's own (lengths, finiteness, required fields)
- `convert`: messages <-> core types (locate result, ImuSamples, images, FilterState, ...)
- `vectors`: the shared test vectors in ``tests/vectors``

Anything a receiver cannot use raises `MalformedMessage`. core never imports this package.
"""

from horizon_nav.msgs.errors import MalformedMessage

__all__ = ["MalformedMessage"]

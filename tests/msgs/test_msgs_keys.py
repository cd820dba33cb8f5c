"""The Zenoh key scheme, checked against zenoh's own key-expression rules."""

from __future__ import annotations

import pytest
import zenoh

from horizon_nav.msgs import keys
from horizon_nav.msgs.keys import STREAM_MESSAGE, InvalidKey, Stream
from horizon_nav.msgs.v1 import messages_pb2 as pb

SPEC_STREAMS = [
    "state", "imu", "image/star", "image/horizon", "horizon/points", "fix", "track", "health",
    "config", "log", "calibration", "cmd/locate", "cmd/cancel", "cmd/set_prior",
    "cmd/calibrate",
]  # fmt: skip


def test_streams_are_the_specified_ones_and_each_carries_a_headed_message() -> None:
    assert [s.value for s in Stream] == SPEC_STREAMS
    assert set(STREAM_MESSAGE) == set(Stream)
    for stream, cls in STREAM_MESSAGE.items():
        assert cls.DESCRIPTOR.fields_by_name["header"].number == 1, stream
        assert cls.DESCRIPTOR.fields_by_name["header"].message_type is pb.Header.DESCRIPTOR
    assert STREAM_MESSAGE[Stream.IMAGE_STAR] is pb.Image
    assert STREAM_MESSAGE[Stream.CMD_SET_PRIOR] is pb.SetPrior


@pytest.mark.parametrize("stream", list(Stream))
def test_key_round_trips_and_is_a_valid_zenoh_key(stream: Stream) -> None:
    k = keys.key("hn-0001", stream)
    assert k == f"horizon_nav/hn-0001/{stream.value}"
    assert keys.parse_key(k) == ("hn-0001", stream)
    ke = zenoh.KeyExpr(k)  # zenoh's own validation: raises on an invalid key
    assert str(ke) == k
    assert zenoh.KeyExpr(keys.subscription(stream)).intersects(ke)
    assert zenoh.KeyExpr(keys.subscription(device_id="hn-0001")).intersects(ke)
    assert not zenoh.KeyExpr(keys.subscription(device_id="hn-0002")).intersects(ke)


def test_key_accepts_stream_names_as_strings() -> None:
    assert keys.key("sim", "cmd/set_prior") == "horizon_nav/sim/cmd/set_prior"
    assert keys.subscription("fix") == "horizon_nav/*/fix"
    assert keys.subscription() == "horizon_nav/*/**"
    with pytest.raises(InvalidKey, match="unknown stream 'fixes'"):
        keys.key("sim", "fixes")


@pytest.mark.parametrize("device_id", ["a", "hn-0001", "0", "rover_2", "x" * 64])
def test_valid_device_ids(device_id: str) -> None:
    assert keys.validate_device_id(device_id) == device_id
    zenoh.KeyExpr(keys.key(device_id, Stream.FIX))


@pytest.mark.parametrize(
    "device_id",
    ["", "HN-1", "-x", "_x", "a/b", "a*", "*", "**", "a$b", "a?b", "a#b", "a b", "é", "x" * 65,
     "a\n"],
)  # fmt: skip
def test_invalid_device_ids_say_how_to_fix_them(device_id: str) -> None:
    with pytest.raises(InvalidKey, match="1-64 characters of a-z, 0-9"):
        keys.validate_device_id(device_id)
    with pytest.raises(InvalidKey):
        keys.key(device_id, Stream.FIX)


def test_device_id_must_be_a_string() -> None:
    with pytest.raises(InvalidKey, match="must be a string"):
        keys.validate_device_id(7)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("key_expr", "match"),
    [
        ("horizon_nav/hn-0001", "is not horizon_nav/<device_id>/<stream>"),
        ("other/hn-0001/fix", "is not horizon_nav/<device_id>/<stream>"),
        ("horizon_nav/HN/fix", "invalid device id"),
        ("horizon_nav/hn-0001/fixes", "unknown stream 'fixes'"),
        ("horizon_nav/hn-0001/image", "unknown stream 'image'"),
        ("horizon_nav/hn-0001/cmd/locate/extra", "unknown stream 'cmd/locate/extra'"),
    ],
)
def test_parse_key_refuses_other_keys(key_expr: str, match: str) -> None:
    with pytest.raises(InvalidKey, match=match):
        keys.parse_key(key_expr)

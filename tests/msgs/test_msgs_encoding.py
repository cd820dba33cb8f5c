"""Encoding strings and decoding: wrong types, truncated and garbage payloads and broken
rules are all one MalformedMessage, never another exception."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import pytest
import zenoh
from google.protobuf.message import Message
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from horizon_nav.msgs import vectors
from horizon_nav.msgs.encoding import (
    MalformedMessage,
    decode,
    decode_sample,
    encode,
    encoding_for,
    type_name,
)
from horizon_nav.msgs.keys import STREAM_MESSAGE, Stream, key
from horizon_nav.msgs.v1 import messages_pb2 as pb
from horizon_nav.msgs.validate import validate

VECTORS = vectors.build_vectors()
ALL = [(f"{n}/{c}", m) for n, cases in VECTORS.items() for c, m in cases.items()]
FIX = VECTORS["Fix"]["ok"]
IMU = VECTORS["ImuBatch"]["typical"]


def test_encoding_strings() -> None:
    assert encoding_for(pb.Fix) == "application/protobuf;horizon_nav.v1.Fix"
    assert encoding_for(FIX) == "application/protobuf;horizon_nav.v1.Fix"
    assert type_name(pb.SetPrior) == "horizon_nav.v1.SetPrior"
    for cls in STREAM_MESSAGE.values():
        enc = encoding_for(cls)
        assert str(zenoh.Encoding(enc)) == enc  # zenoh keeps the schema as given
    assert str(zenoh.Encoding.APPLICATION_PROTOBUF.with_schema("horizon_nav.v1.Fix")) == (
        encoding_for(pb.Fix)
    )


def test_encode_decode_round_trip_with_a_zenoh_encoding_object() -> None:
    payload, enc = encode(FIX)
    assert decode(payload, zenoh.Encoding(enc), pb.Fix) == FIX
    assert decode(bytearray(payload), enc, pb.Fix) == FIX
    assert decode(memoryview(payload), enc, pb.Fix) == FIX


@pytest.mark.parametrize(
    ("encoding", "match"),
    [
        ("application/protobuf;horizon_nav.v1.Track", "payload is horizon_nav.v1.Track .*, "
         "expected horizon_nav.v1.Fix"),
        ("application/protobuf;horizon_nav.v2.Fix", "payload is horizon_nav.v2.Fix"),
        ("application/protobuf", "names no message type"),
        ("application/protobuf;", "names no message type"),
        ("zenoh/bytes", "'zenoh/bytes' is not application/protobuf"),
        ("application/json;horizon_nav.v1.Fix", "is not application/protobuf"),
        ("", "'' is not application/protobuf"),
    ],
)  # fmt: skip
def test_the_encoding_must_name_the_expected_type(encoding: str, match: str) -> None:
    payload, _ = encode(FIX)
    with pytest.raises(MalformedMessage, match=match) as e:
        decode(payload, encoding, pb.Fix)
    assert e.value.type_name == "horizon_nav.v1.Fix"
    assert "horizon_nav.v1.Fix" in e.value.reason


def test_a_track_payload_labelled_as_a_fix_does_not_pass() -> None:
    payload, _ = encode(VECTORS["Track"]["typical"])
    with pytest.raises(MalformedMessage):
        decode(payload, encoding_for(pb.Fix), pb.Fix)  # decodes as fields, fails the rules


@pytest.mark.parametrize(("case", "msg"), ALL, ids=[c for c, _ in ALL])
def test_every_truncation_is_refused_or_visibly_different(case: str, msg: Message) -> None:
    payload, enc = encode(msg)
    cls = type(msg)
    with pytest.raises(MalformedMessage, match="does not decode"):
        decode(payload[:-1], enc, cls)  # cuts the last field short
    for n in range(len(payload)):
        try:
            got = decode(payload[:n], enc, cls)
        except MalformedMessage:
            continue
        assert got != msg, n  # a cut at a field boundary is a valid, different message


def test_truncated_imu_arrays_are_refused() -> None:
    payload, enc = encode(IMU)
    header_end = len(pb.ImuBatch(header=IMU.header, sensor=IMU.sensor).SerializeToString())
    for n in range(header_end + 1, len(payload)):
        with pytest.raises(MalformedMessage):
            decode(payload[:n], enc, pb.ImuBatch)


@pytest.mark.parametrize(
    "payload",
    [b"", b"\x00", b"\xff" * 16, b"\x0a\xff\xff\xff\xff\x0f", b"\x0a\x05\x0a\x03ab",
     b"\x12\x80\x80\x80\x80\x80\x80\x80\x80\x80\x80\x01", bytes(range(256))],
    ids=["empty", "field-0", "ff", "huge-length", "short-submessage", "overlong-varint",
         "bytes-0-255"],
)  # fmt: skip
def test_garbage_is_malformed(payload: bytes) -> None:
    for cls in STREAM_MESSAGE.values():
        with pytest.raises(MalformedMessage):
            decode(payload, encoding_for(cls), cls)


def test_random_bytes_are_malformed() -> None:
    rng = np.random.default_rng(20260308)
    for cls in STREAM_MESSAGE.values():
        for _ in range(50):
            junk = rng.integers(0, 256, size=int(rng.integers(1, 200)), dtype=np.uint8)
            try:
                decode(junk.tobytes(), encoding_for(cls), cls)
            except MalformedMessage:
                continue
            pytest.fail(f"seed 20260308: random bytes decoded as a valid {cls.__name__}")


@settings(max_examples=300, derandomize=True, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
@given(data=st.binary(max_size=300), index=st.integers(0, len(STREAM_MESSAGE) - 1))
def test_decode_raises_only_malformed_message(data: bytes, index: int) -> None:
    cls = list(STREAM_MESSAGE.values())[index]
    with contextlib.suppress(MalformedMessage):
        decode(data, encoding_for(cls), cls)


@settings(max_examples=200, derandomize=True, deadline=None)
@given(flips=st.lists(st.tuples(st.integers(0, 10_000), st.integers(1, 255)), max_size=4))
def test_corrupted_vectors_raise_only_malformed_message(flips: list[tuple[int, int]]) -> None:
    for _, msg in ALL[::3]:
        payload = bytearray(msg.SerializeToString())
        for i, x in flips:
            payload[i % len(payload)] ^= x
        with contextlib.suppress(MalformedMessage):
            decode(bytes(payload), encoding_for(msg), type(msg))


def test_payload_must_be_bytes() -> None:
    with pytest.raises(MalformedMessage, match="payload is a str, not bytes"):
        decode("abc", encoding_for(pb.Fix), pb.Fix)  # type: ignore[arg-type]


def test_unknown_fields_and_enum_values_from_a_newer_sender_pass() -> None:
    payload, enc = encode(FIX)
    newer = payload + b"\xf8\x06\x2a"  # field 111, varint 42
    got = decode(newer, enc, pb.Fix)
    assert got.SerializeToString() == newer  # kept and forwarded
    state = pb.State()
    state.CopyFrom(VECTORS["State"]["idle"])
    state.state = 99  # a state this version does not know
    assert decode(state.SerializeToString(), encoding_for(state), pb.State).state == 99


def test_decode_sample_checks_stream_sender_and_image_kind() -> None:
    payload, enc = encode(FIX)
    got = decode_sample(key("hn-0001", Stream.FIX), payload, enc)
    assert (got.device_id, got.stream, got.message) == ("hn-0001", Stream.FIX, FIX)
    with pytest.raises(MalformedMessage, match=r"expected horizon_nav\.v1\.Track"):
        decode_sample(key("hn-0001", Stream.TRACK), payload, enc)
    with pytest.raises(MalformedMessage, match="says it is from device 'hn-0001'"):
        decode_sample(key("hn-0002", Stream.FIX), payload, enc)
    with pytest.raises(MalformedMessage, match="unknown stream"):
        decode_sample("horizon_nav/hn-0001/fixes", payload, enc)
    star, enc = encode(VECTORS["Image"]["star_1px_saturated"])
    assert decode_sample(key("hn-0001", Stream.IMAGE_STAR), star, enc).stream == "image/star"
    with pytest.raises(MalformedMessage, match="IMAGE_KIND_STAR on stream image/horizon"):
        decode_sample(key("hn-0001", Stream.IMAGE_HORIZON), star, enc)


def _broken(base: Message, edit: object) -> Message:
    msg = type(base)()
    msg.CopyFrom(base)
    edit(msg)  # type: ignore[operator]
    return msg


def _del(field: str) -> object:
    return lambda m: m.ClearField(field)


BROKEN = [
    ("no header", VECTORS["Fix"]["ok"], _del("header"), "Fix: no header"),
    ("device id", VECTORS["Fix"]["ok"], lambda m: setattr(m.header, "device_id", "A/B"),
     "invalid device id 'A/B'"),
    ("time", VECTORS["Log"]["info"], lambda m: setattr(m.header, "t_ns", -1), "before 1970"),
    ("state unset", VECTORS["State"]["idle"], lambda m: setattr(m, "state", 0),
     "state is not set"),
    ("failed no kind", VECTORS["State"]["failed_no_horizon"], _del("failure"),
     "FAILED without a failure kind"),
    ("kind not failed", VECTORS["State"]["idle"],
     lambda m: setattr(m, "failure", pb.FAILURE_KIND_STARS), "only FAILED has one"),
    ("gyro length", IMU, lambda m: m.gyro_rad_s.append(0.0), "gyro_rad_s must hold 12"),
    ("accel nan", IMU, lambda m: m.accel_m_s2.__setitem__(4, float("nan")),
     r"accel_m_s2\[4\] = nan"),
    ("imu order", IMU, lambda m: m.t_ns.__setitem__(2, m.t_ns[1]), "not strictly increasing"),
    ("image empty", VECTORS["Image"]["star_1px_saturated"], _del("data"), "data is empty"),
    ("image depth", VECTORS["Image"]["star_1px_saturated"],
     lambda m: setattr(m, "bit_depth", 8), "bit_depth 8 for IMAGE_ENCODING_PNG16"),
    ("image gain", VECTORS["Image"]["star_1px_saturated"], lambda m: setattr(m, "gain", 0.0),
     r"gain = 0.0 is outside \(0.0"),
    ("odd points", VECTORS["HorizonPoints"]["typical"],
     lambda m: m.observed_uv_px.append(1.0), "u, v pairs"),
    ("sigma length", VECTORS["HorizonPoints"]["typical"], lambda m: m.sigma_px.append(1.0),
     "sigma_px must hold 0 or 4"),
    ("fix covariance", FIX, lambda m: m.covariance_enu_m2.pop(), "must hold 0 or 9 values"),
    ("fix asymmetric", FIX, lambda m: m.covariance_enu_m2.__setitem__(1, 0.75),
     "not symmetric"),
    ("fix no position", FIX, _del("position_body_m"), "position_body_m must hold 3"),
    ("fix no lat", FIX, _del("lat_deg"), "ok without lat_deg"),
    ("fix nan", FIX, lambda m: setattr(m, "height_m", float("nan")), "height_m must be finite"),
    ("failed fix reason", VECTORS["Fix"]["failed_horizon"], _del("reason"),
     "not ok and no reason"),
    ("failed fix position", VECTORS["Fix"]["failed_horizon"],
     lambda m: setattr(m, "lat_deg", 1.0), "not ok but has a position"),
    ("track covariance", VECTORS["Track"]["typical"], lambda m: m.covariance_si.pop(),
     "covariance_si must hold 36"),
    ("track variance", VECTORS["Track"]["typical"],
     lambda m: m.covariance_si.__setitem__(0, -1.0), "variance .0, 0. = -1.0 is negative"),
    ("track geodetic", VECTORS["Track"]["typical"], _del("lat_deg"), "all or none"),
    ("battery", VECTORS["Health"]["typical"],
     lambda m: setattr(m.battery, "charge_fraction", 1.5), "charge_fraction = 1.5"),
    ("disk", VECTORS["Health"]["typical"], lambda m: setattr(m, "disk_free_bytes", 2**63),
     "disk_free_bytes"),
    ("config hash", VECTORS["Config"]["typical"], lambda m: setattr(m, "toml", m.toml + "#"),
     "does not match the text"),
    ("config schema", VECTORS["Config"]["empty"], _del("schema_version"), "schema_version 0"),
    ("log level", VECTORS["Log"]["info"], _del("level"), "level is not set"),
    ("locate id", VECTORS["Locate"]["no_hint"], _del("request_id"), "request_id is empty"),
    ("locate azimuth", VECTORS["Locate"]["with_hint"],
     lambda m: setattr(m, "azimuth_hint_deg", 360.0), "must be < 360"),
    ("prior sigma", VECTORS["SetPrior"]["typical"], lambda m: setattr(m, "sigma_m", 0.0),
     "sigma_m = 0.0 is outside"),
    ("prior lat", VECTORS["SetPrior"]["typical"], lambda m: setattr(m, "lat_deg", 91.0),
     "lat_deg = 91.0 is outside"),
]  # fmt: skip


@pytest.mark.parametrize(("what", "base", "edit", "match"), BROKEN, ids=[b[0] for b in BROKEN])
def test_broken_rules_are_malformed_on_both_sides(what: str, base: Message, edit: object,
                                                  match: str) -> None:  # fmt: skip
    validate(base)
    msg = _broken(base, edit)
    with pytest.raises(MalformedMessage, match=match):
        encode(msg)  # the sender's check
    payload = msg.SerializeToString()
    with pytest.raises(MalformedMessage, match=match):
        decode(payload, encoding_for(msg), type(msg))  # the receiver's
    assert decode(payload, encoding_for(msg), type(msg), check=False) == msg


def test_config_that_does_not_parse_is_malformed() -> None:
    import hashlib

    text = "[device\nid = 1\n"
    msg = pb.Config(header=pb.Header(device_id="a"), toml=text, schema_version=1,
                    sha256=hashlib.sha256(text.encode()).hexdigest())  # fmt: skip
    with pytest.raises(MalformedMessage, match="toml does not parse"):
        validate(msg)


def test_validate_takes_messages_only() -> None:
    with pytest.raises(TypeError):
        validate(Path("x"))  # type: ignore[arg-type]

"""Fuzzing the commands the device takes from Zenoh (cmd/locate, cmd/cancel, cmd/set_prior):
random bytes, truncated and bit-flipped valid commands, wrong encodings and type names, keys
that are not command streams, and well-formed commands whose fields are out of range (NaN,
inf, latitude 1e9, negative sigma, megabyte strings).

Properties: `decode` / `decode_sample` raise nothing but `MalformedMessage`, whose reason names
the offending field (an independent oracle below says which fields are bad); a command without
bad fields round-trips; `Telemetry._on_command` (the device's receive path, here on a fake
session) counts every malformed one and queues only valid ones; `bundle_prior_from_set_prior`
never raises on a validated SetPrior.

Deterministic (``derandomize``, no example database).
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from typing import Any

import pytest
from google.protobuf.message import Message
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from horizon_nav.appliance.config import ZenohSection
from horizon_nav.appliance.telemetry import Telemetry
from horizon_nav.msgs import convert
from horizon_nav.msgs.encoding import MalformedMessage, decode, decode_sample, encode, encoding_for
from horizon_nav.msgs.keys import COMMAND_STREAMS, STREAM_MESSAGE, Stream, key
from horizon_nav.msgs.v1 import messages_pb2 as pb
from horizon_nav.msgs.validate import MAX_REQUEST_ID_CHARS, validate

DEVICE = "hn-fuzz"
FUZZ = settings(max_examples=120, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
COMMANDS = sorted(COMMAND_STREAMS, key=lambda s: s.value)


# --------------------------------------------------------------------------- a fake session


class _Entity:
    def undeclare(self) -> None:
        pass


class _Session:
    def declare_subscriber(self, key_expr: str, callback: Any) -> _Entity:
        return _Entity()

    def declare_queryable(self, key_expr: str, callback: Any) -> _Entity:
        return _Entity()


@dataclass
class _Payload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclass
class _Sample:
    key_expr: str
    payload: _Payload
    encoding: str


@pytest.fixture(scope="module")
def telemetry() -> Telemetry:
    return Telemetry(ZenohSection(), DEVICE, session=_Session())


def _receive(tel: Telemetry, key_expr: str, payload: bytes, encoding: str) -> Message | None:
    """What the device's subscriber callback does with one sample: the queued command, or None
    after checking it was counted as malformed. Raises whatever escapes the callback."""
    malformed, received = tel.malformed, tel.commands_received
    tel._on_command(_Sample(key_expr, _Payload(payload), encoding))
    if tel.commands_received == received + 1:
        assert tel.malformed == malformed
        cmd = tel.commands.get_nowait()
        validate(cmd.message)
        assert isinstance(cmd.message, STREAM_MESSAGE[cmd.stream])
        return cmd.message
    assert tel.malformed == malformed + 1 and tel.commands_received == received
    assert tel.commands.empty()
    return None


# --------------------------------------------------------------------------- strategies

text = st.text(st.characters(exclude_categories=["Cs"]), max_size=24)
floats = st.one_of(
    st.floats(),
    st.sampled_from([1e9, -1e9, 90.0, -90.0, 90.0000001, 180.0, -180.0, -180.0000001, 360.0,
                     359.999999, 0.0, -0.0, 5e-324, 1e308, -1.0]),
)  # fmt: skip
device_ids = st.one_of(st.sampled_from([DEVICE, "gui-1", "0", "a" * 64]), text)
t_ns = st.one_of(st.integers(-(2**63), 2**63 - 1), st.just(1_800_000_000_000_000_000))
request_ids = st.one_of(
    text,
    st.sampled_from(["", "r-1", "r" * MAX_REQUEST_ID_CHARS, "r" * (MAX_REQUEST_ID_CHARS + 1),
                     "x" * 10_000]),
)  # fmt: skip


@st.composite
def headers(draw: st.DrawFn) -> pb.Header | None:
    if draw(st.integers(0, 9)) == 0:
        return None
    return pb.Header(device_id=draw(device_ids), seq=draw(st.integers(0, 2**64 - 1)),
                     t_ns=draw(t_ns))  # fmt: skip


@st.composite
def commands(draw: st.DrawFn, stream: Stream | None = None) -> tuple[Stream, Message]:
    """Any command, valid or not (serializable: strings are valid Unicode)."""
    stream = stream or draw(st.sampled_from(COMMANDS))
    msg: Message
    if stream is Stream.CMD_LOCATE:
        msg = pb.Locate(request_id=draw(request_ids))
        if draw(st.booleans()):
            msg.azimuth_hint_deg = draw(floats)
    elif stream is Stream.CMD_CANCEL:
        msg = pb.Cancel(request_id=draw(request_ids))
    elif stream is Stream.CMD_CALIBRATE:
        msg = pb.Calibrate(request_id=draw(request_ids), images=draw(st.integers(0, 2**32 - 1)))
    else:
        msg = pb.SetPrior(request_id=draw(request_ids), lat_deg=draw(floats),
                          lon_deg=draw(floats), sigma_m=draw(floats))  # fmt: skip
    h = draw(headers())
    if h is not None:
        msg.header.CopyFrom(h)  # type: ignore[attr-defined]
    return stream, msg


@st.composite
def valid_commands(draw: st.DrawFn) -> tuple[Stream, Message]:
    """Commands that follow every rule (built directly: filtering `commands` wastes most)."""
    stream = draw(st.sampled_from(COMMANDS))
    header = pb.Header(
        device_id=draw(st.from_regex(r"[a-z0-9][a-z0-9_-]{0,63}", fullmatch=True)),
        seq=draw(st.integers(0, 2**64 - 1)),
        t_ns=draw(st.integers(0, 2**63 - 1)),
    )
    rid = draw(st.text(st.characters(exclude_categories=["Cs"]), min_size=1, max_size=24))
    msg: Message
    if stream is Stream.CMD_LOCATE:
        msg = pb.Locate(header=header, request_id=rid)
        if draw(st.booleans()):
            msg.azimuth_hint_deg = draw(st.floats(0.0, 360.0, exclude_max=True))
    elif stream is Stream.CMD_CANCEL:
        msg = pb.Cancel(header=header, request_id=draw(st.sampled_from(["", rid])))
    elif stream is Stream.CMD_CALIBRATE:
        n = draw(st.one_of(st.just(0), st.integers(6, 20)))
        msg = pb.Calibrate(header=header, request_id=rid, images=n)
    else:
        msg = pb.SetPrior(
            header=header,
            request_id=rid,
            lat_deg=draw(st.floats(-90.0, 90.0)),
            lon_deg=draw(st.floats(-180.0, 360.0, exclude_max=True)),
            sigma_m=draw(st.floats(0.0, 1e12, exclude_min=True)),
        )
    assert not bad_fields(msg)
    return stream, msg


def bad_fields(m: Any) -> list[str]:
    """The oracle: the fields of command ``m`` that break the schema's rules (written from the
    .proto comments, independently of `validate`)."""
    bad = []
    if not m.HasField("header"):
        bad.append("header")
    else:
        d = m.header.device_id
        ok_id = (1 <= len(d) <= 64 and d[0] in "abcdefghijklmnopqrstuvwxyz0123456789"
                 and all(ch in "abcdefghijklmnopqrstuvwxyz0123456789-_" for ch in d))  # fmt: skip
        if not ok_id:
            bad.append("header")
        if m.header.t_ns < 0:
            bad.append("header.t_ns")
    if len(m.request_id) > MAX_REQUEST_ID_CHARS:
        bad.append("request_id")
    if isinstance(m, pb.Locate):
        if m.request_id == "":
            bad.append("request_id")
        if m.HasField("azimuth_hint_deg") and not 0.0 <= m.azimuth_hint_deg < 360.0:
            bad.append("azimuth_hint_deg")
    if isinstance(m, pb.Calibrate):
        if m.request_id == "":
            bad.append("request_id")
        if m.images != 0 and not 6 <= m.images <= 20:
            bad.append("images")
    if isinstance(m, pb.SetPrior):
        if not -90.0 <= m.lat_deg <= 90.0:
            bad.append("lat_deg")
        if not -180.0 <= m.lon_deg < 360.0:
            bad.append("lon_deg")
        if not 0.0 < m.sigma_m < math.inf:
            bad.append("sigma_m")
    return bad


def _check_use(msg: Any) -> None:
    """What the device does with a valid command must not raise either (service.handle_command:
    the prior, the hint in radians)."""
    if isinstance(msg, pb.SetPrior):
        prior = convert.bundle_prior_from_set_prior(msg)
        assert math.isfinite(prior.lat_deg + prior.lon_deg) and prior.sigma_m > 0
    if isinstance(msg, pb.Locate) and msg.HasField("azimuth_hint_deg"):
        assert 0.0 <= math.radians(msg.azimuth_hint_deg) < 2 * math.pi


# --------------------------------------------------------------------------- properties


@FUZZ
@given(sm=commands())
@example(sm=(Stream.CMD_SET_PRIOR, pb.SetPrior(header=pb.Header(device_id=DEVICE), lat_deg=1e9,
                                               lon_deg=0.0, sigma_m=100.0)))  # fmt: skip
@example(sm=(Stream.CMD_SET_PRIOR, pb.SetPrior(header=pb.Header(device_id=DEVICE), lat_deg=0.0,
                                               lon_deg=0.0, sigma_m=-1.0)))  # fmt: skip
@example(sm=(Stream.CMD_SET_PRIOR, pb.SetPrior(header=pb.Header(device_id=DEVICE),
                                               lat_deg=math.nan, sigma_m=1.0)))  # fmt: skip
@example(sm=(Stream.CMD_LOCATE, pb.Locate(header=pb.Header(device_id=DEVICE), request_id="r",
                                          azimuth_hint_deg=math.inf)))  # fmt: skip
@example(sm=(Stream.CMD_CALIBRATE, pb.Calibrate(header=pb.Header(device_id=DEVICE),
                                                request_id="r", images=5)))  # fmt: skip
def test_out_of_range_fields_are_malformed_naming_the_field(sm: tuple[Stream, Message]) -> None:
    stream, msg = sm
    payload, enc = encode(msg, check=False)
    bad = bad_fields(msg)
    if bad:
        with pytest.raises(MalformedMessage) as info:
            decode(payload, enc, STREAM_MESSAGE[stream])
        reason = info.value.reason
        assert any(f in reason for f in bad), f"{reason!r} names none of {bad}"
        assert info.value.type_name == encoding_for(msg).split(";")[1]
        assert len(reason) < 1000
        return
    got = decode(payload, enc, STREAM_MESSAGE[stream])
    assert got == msg
    _check_use(got)


def test_a_megabyte_request_id_is_malformed() -> None:
    # accepted (and echoed in every State) before the request_id limit
    msg = pb.Locate(header=pb.Header(device_id=DEVICE), request_id="x" * 1_000_000)
    payload, enc = encode(msg, check=False)
    with pytest.raises(MalformedMessage, match="request_id of 1000000 characters"):
        decode(payload, enc, pb.Locate)


@FUZZ
@given(stream=st.sampled_from(COMMANDS), payload=st.binary(max_size=300),
       encoding=st.one_of(st.none(), text, st.sampled_from([encoding_for(c) for c in
                                                            STREAM_MESSAGE.values()])))  # fmt: skip
def test_random_payloads_are_counted_and_dropped(
    telemetry: Telemetry, stream: Stream, payload: bytes, encoding: str | None
) -> None:
    enc = encoding_for(STREAM_MESSAGE[stream]) if encoding is None else encoding
    got = _receive(telemetry, key(DEVICE, stream), payload, enc)
    with contextlib.suppress(MalformedMessage):
        decode_sample(key(DEVICE, stream), payload, enc)
    if got is not None:
        assert enc == encoding_for(STREAM_MESSAGE[stream])
        _check_use(got)


corruption = st.lists(
    st.one_of(
        st.tuples(st.just("flip"), st.integers(0, 10**4), st.integers(1, 255)),
        st.tuples(st.just("truncate"), st.integers(0, 10**4), st.just(0)),
        st.tuples(st.just("insert"), st.integers(0, 10**4), st.integers(0, 255)),
        st.tuples(st.just("delete"), st.integers(0, 10**4), st.just(0)),
    ),
    min_size=0,
    max_size=4,
)


def _corrupt(payload: bytes, edits: list[tuple[str, int, int]]) -> bytes:
    b = bytearray(payload)
    for op, at, x in edits:
        i = at % (len(b) + 1)
        if op == "flip" and b:
            b[i % len(b)] ^= x
        elif op == "truncate":
            del b[i:]
        elif op == "insert":
            b.insert(i, x)
        elif op == "delete" and b:
            del b[i % len(b)]
    return bytes(b)


@FUZZ
@given(sm=valid_commands(), edits=corruption)
def test_truncated_and_bit_flipped_commands_are_counted_and_dropped(
    telemetry: Telemetry, sm: tuple[Stream, Message], edits: list[tuple[str, int, int]]
) -> None:
    stream, msg = sm
    payload, enc = encode(msg)
    damaged = _corrupt(payload, edits)
    got = _receive(telemetry, key(DEVICE, stream), damaged, enc)
    if damaged == payload:
        assert got == msg  # a valid command round-trips through the device's receive path
    if got is not None:
        _check_use(got)


@FUZZ
@given(sm=valid_commands(), other=st.sampled_from(list(STREAM_MESSAGE.values())),
       mangle=st.sampled_from(["other-type", "no-type", "media", "text"]), junk=text)  # fmt: skip
def test_wrong_encodings_and_type_names_are_malformed(
    telemetry: Telemetry, sm: tuple[Stream, Message], other: type[Message], mangle: str, junk: str
) -> None:
    stream, msg = sm
    payload, enc = encode(msg)
    bad = {"other-type": encoding_for(other), "no-type": "application/protobuf",
           "media": f"text/plain;{enc.split(';')[1]}", "text": junk}[mangle]  # fmt: skip
    got = _receive(telemetry, key(DEVICE, stream), payload, bad)
    assert (got is not None) == (bad == enc)


@FUZZ
@given(tail=text, sm=valid_commands())
@example(
    tail="cmd/locate/extra", sm=(Stream.CMD_CANCEL, pb.Cancel(header=pb.Header(device_id=DEVICE)))
)
@example(tail="state", sm=(Stream.CMD_CANCEL, pb.Cancel(header=pb.Header(device_id=DEVICE))))
def test_keys_that_are_not_command_streams_are_malformed(
    telemetry: Telemetry, tail: str, sm: tuple[Stream, Message]
) -> None:
    stream, msg = sm
    payload, enc = encode(msg)
    k = f"horizon_nav/{DEVICE}/{tail}"
    got = _receive(telemetry, k, payload, enc)
    if tail == stream.value:
        assert got == msg
    elif tail not in {s.value for s in COMMANDS}:
        assert got is None
    with contextlib.suppress(MalformedMessage):
        decode_sample(k, payload, enc)


@FUZZ
@given(sm=commands(Stream.CMD_SET_PRIOR))
def test_bundle_prior_from_set_prior_raises_only_malformed_message(
    sm: tuple[Stream, Message],
) -> None:
    _, msg = sm
    try:
        prior = convert.bundle_prior_from_set_prior(msg)  # type: ignore[arg-type]
    except MalformedMessage:
        assert bad_fields(msg)
        return
    assert not bad_fields(msg)
    assert -90 <= prior.lat_deg <= 90 and 0 < prior.sigma_m < math.inf

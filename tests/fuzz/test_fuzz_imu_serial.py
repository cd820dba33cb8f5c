"""Fuzzing the serial IMU link (`FrameDecoder`, `SerialImu.read`): random byte streams in any
chunking, valid frames between runs of garbage, bit-flipped frames, frames split across reads,
and frames with a good CRC but hostile contents (sequence jumps and repeats, the sensor clock
stepping back or jumping, full-scale deltas, fault bits).

Properties: the decoder never raises, accounts for every byte (frames x 37 + skipped bytes +
what it holds for the next call) and keeps at most one frame's worth; valid frames are recovered
in order whatever garbage or chunking surrounds them; a damaged frame is dropped (CRC-16 finds
every burst of up to 16 bits), never decoded wrong; `SerialImu.read` raises nothing but
`ImuDropout` (with ``on_dropout="raise"``) and returns samples that are finite and strictly
increasing in time across reads.

Deterministic (``derandomize``, no example database).
"""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from horizon_nav.appliance.hal.imu_icm42688 import ImuDropout
from horizon_nav.appliance.hal.imu_serial import (
    DELTA_ANGLE_LSB_RAD,
    DELTA_VELOCITY_LSB_M_S,
    FRAME_LEN,
    PAYLOAD_LEN,
    SYNC,
    FrameDecoder,
    SerialImu,
    SerialImuOptions,
    crc16_ccitt_false,
    encode_frame,
)

FUZZ = settings(max_examples=120, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
T0 = 1_800_000_000_000_000_000


def _frame(i: int, *, seq: int | None = None, time_us: int | None = None,
           status: int = 0) -> bytes:  # fmt: skip
    return encode_frame(seq=i if seq is None else seq,
                        sensor_time_us=2500 * i if time_us is None else time_us,
                        delta_angle_rad=[1e-4 * i, -2e-5, 3e-6],
                        delta_velocity_m_s=[0.0, 0.0, 0.0245], status=status)  # fmt: skip


def _chunked(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    edges = [0, *points, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(edges)]


def _feed(chunks: list[bytes]) -> tuple[FrameDecoder, list[int]]:
    dec = FrameDecoder()
    seqs = []
    total = 0
    for c in chunks:
        seqs += [f.seq for f in dec.feed(c)]
        total += len(c)
        held = len(dec._buf)
        assert held < FRAME_LEN  # at most one partial frame waits
        assert dec.stats.frames * FRAME_LEN + dec.stats.garbage_bytes + held == total
    return dec, seqs


@FUZZ
@given(data=st.binary(max_size=800), cuts=st.lists(st.integers(0, 800), max_size=8))
@example(data=b"\xa5" * 100 + b"\x5a" * 3 + b"\xa5\x5a\x20" + b"\x00" * 40, cuts=[1, 2, 50])
def test_random_bytes_never_raise_and_every_byte_is_accounted_for(
    data: bytes, cuts: list[int]
) -> None:
    _feed(_chunked(data, cuts))


garbage = st.one_of(
    st.binary(max_size=60),
    st.sampled_from([b"\xa5", b"\xa5\x5a", b"\xa5\x5a\x20", b"\xa5\x5a\x20" + b"\x00" * 30,
                     b"\xa5\x5a\x99junk"]),
    st.builds(lambda i, n: _frame(i)[:n], st.integers(0, 50), st.integers(1, FRAME_LEN - 1)),
)  # fmt: skip


@FUZZ
@given(gaps=st.lists(garbage, min_size=1, max_size=8), cuts=st.lists(st.integers(0, 800),
                                                                     max_size=10))  # fmt: skip
def test_valid_frames_are_recovered_between_garbage_in_any_chunking(
    gaps: list[bytes], cuts: list[int]
) -> None:
    stream = b"".join(g + _frame(100 + i) for i, g in enumerate(gaps))
    _, seqs = _feed(_chunked(stream, cuts))
    # garbage could in principle hold a false frame with a good CRC; it would show as an
    # extra seq, and a real frame would only be lost if the false one overlapped it
    assert seqs == [100 + i for i in range(len(gaps))]


@FUZZ
@given(n=st.integers(3, 8), damage=st.lists(st.tuples(st.integers(0, 7), st.integers(0, 36),
                                                      st.integers(1, 255)),
                                            min_size=1, max_size=3, unique_by=lambda d: d[0]),
       cuts=st.lists(st.integers(0, 400), max_size=6))  # fmt: skip
def test_a_damaged_frame_is_dropped_never_decoded_wrong(n: int,
                                                        damage: list[tuple[int, int, int]],
                                                        cuts: list[int]) -> None:  # fmt: skip
    frames = [bytearray(_frame(i)) for i in range(n)]
    hit = set()
    for k, at, x in damage:  # one byte per damaged frame: a burst of at most 8 bits
        if k < n:
            frames[k][at] ^= x
            hit.add(k)
    dec, seqs = _feed(_chunked(b"".join(bytes(f) for f in frames), cuts))
    assert seqs == [i for i in range(n) if i not in hit]
    assert dec.stats.crc_errors + dec.stats.bad_length <= len(hit) * FRAME_LEN


# --------------------------------------------------------------------------- SerialImu


def _raw_frame(seq: int, time_us: int, raw: list[int], status: int) -> bytes:
    """A frame with a good CRC from raw wire values (the whole int32 range, which
    `encode_frame` keeps symmetric)."""
    payload = (seq % 2**16).to_bytes(2, "big") + (time_us % 2**32).to_bytes(4, "big")
    payload += b"".join(v.to_bytes(4, "big", signed=True) for v in raw) + status.to_bytes(2, "big")
    body = SYNC + bytes([PAYLOAD_LEN]) + payload
    return body + crc16_ccitt_false(body).to_bytes(2, "big")


def test_the_raw_frame_helper_matches_encode_frame() -> None:
    raw = [1000, -2000, 3, 0, 5, -(2**31) + 1]
    assert _raw_frame(7, 2**32 + 9, raw, 0x10) == encode_frame(
        seq=7, sensor_time_us=9, delta_angle_rad=np.array(raw[:3]) * DELTA_ANGLE_LSB_RAD,
        delta_velocity_m_s=np.array(raw[3:]) * DELTA_VELOCITY_LSB_M_S, status=0x10)  # fmt: skip


class _Port:
    """A serial port that hands out the given chunks, one per poll."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []

    @property
    def in_waiting(self) -> int:
        return len(self.chunks[0]) if self.chunks else 0

    def read(self, size: int = 1) -> bytes:
        data = self.chunks.pop(0)
        if size < len(data):
            self.chunks.insert(0, data[size:])
        return data[:size]

    def close(self) -> None:
        pass


frame_spec = st.tuples(
    st.integers(-3, 40000),  # seq step (0 repeats, negative goes back, big is a gap or wrap)
    st.one_of(st.integers(-(10**6), 10**7), st.just(2500)),  # sensor time step, us
    st.lists(st.integers(-(2**31), 2**31 - 1), min_size=6, max_size=6),  # raw deltas
    st.integers(0, 0xFFFF),  # status
)


@FUZZ
@given(reads=st.lists(st.lists(st.one_of(frame_spec, st.binary(max_size=20)), max_size=6),
                      min_size=1, max_size=6),
       on_dropout=st.sampled_from(["mark", "raise"]))  # fmt: skip
def test_serial_imu_read_gives_finite_increasing_samples_or_a_dropout(
    reads: list[list[tuple[int, int, list[int], int] | bytes]], on_dropout: str
) -> None:
    port = _Port()
    clock = [T0]

    def now_ns() -> int:
        return clock[0]

    imu = SerialImu(port, options=SerialImuOptions(on_dropout=on_dropout),  # type: ignore[arg-type]
                    now_ns=now_ns, sleep_s=lambda s: None)  # fmt: skip
    seq, t_us = 0, 0
    last_t = None
    for read in reads:
        chunk = b""
        for item in read:
            if isinstance(item, bytes):
                chunk += item
                continue
            dseq, dt_us, raw, status = item
            seq, t_us = seq + dseq, t_us + dt_us
            chunk += _raw_frame(seq, t_us, raw, status)
        port.chunks.append(chunk)
        clock[0] += 20_000_000
        try:
            samples = imu.read()
        except ImuDropout as exc:  # the only exception, and only when asked for
            dropout = exc
            samples = exc.samples
        else:
            dropout = None
        if dropout is not None:
            assert on_dropout == "raise" and dropout.dropouts
        if samples is None:
            continue
        t = np.asarray(samples.t_ns)
        assert np.all(np.diff(t) > 0) and (last_t is None or t[0] > last_t)
        assert np.isfinite(samples.gyro_rad_s).all() and np.isfinite(samples.accel_m_s2).all()
        last_t = int(t[-1])
    imu.close()

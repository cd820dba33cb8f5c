"""Fuzzing the NMEA 0183 path (`NmeaParser` -> `NmeaFixDecoder`): random bytes in any chunking,
valid streams with flipped, cut and inserted bytes, sentences with a correct checksum but
fields that are garbage (NaN, inf, 1e999, 80-digit numbers, wrong hemispheres), non-ASCII.

Properties: nothing escapes `feed` / `add` / `add_all` (the reader thread would die silently);
every byte is accounted for (a sentence, a discarded byte or a counted bad line); every fix
that comes out is one the capture bundle accepts (`core.bundle.check_gnss`: before the fix an
altitude of 1e999 became an infinite height, and the bundle write of the next press failed);
a clean stream decodes to the same fixes however it is chunked.

Deterministic (``derandomize``, no example database).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from functools import reduce

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from horizon_nav.appliance.hal.base import GnssFix
from horizon_nav.appliance.hal.gnss_nmea import NmeaFixDecoder, NmeaParser
from horizon_nav.core.bundle import check_gnss

FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])  # fmt: skip


def sentence(body: str) -> bytes:
    checksum = reduce(lambda acc, ch: acc ^ ch, body.encode("latin-1"), 0)
    return f"${body}*{checksum:02X}\r\n".encode("latin-1")


CLEAN = b"".join(
    sentence(f"GPRMC,1235{s:02d}.00,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W")
    + sentence(f"GPGGA,1235{s:02d}.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
    for s in range(10)
)


def _run(chunks: list[bytes]) -> tuple[list[GnssFix], NmeaParser, NmeaFixDecoder]:
    parser, decoder = NmeaParser(), NmeaFixDecoder()
    fixes: list[GnssFix] = []
    for c in chunks:
        fixes += decoder.add_all(parser.feed(c))
    return fixes, parser, decoder


def _check_fixes(fixes: list[GnssFix]) -> None:
    """Every fix is one a bundle's gnss.json takes (as `CaptureRunner._gnss_json` writes it)."""
    rows = []
    for f in fixes:
        row = dataclasses.asdict(f)
        if not math.isfinite(row["hdop"]):
            row["hdop"] = None
        rows.append(row)
    check_gnss({"receiver": "nmea:fuzz", "fixes": rows}, source="gnss.json (fuzz)")


def _chunked(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    edges = [0, *points, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(edges)]


@FUZZ
@given(data=st.binary(max_size=600), cuts=st.lists(st.integers(0, 600), max_size=6))
@example(data=b"$GPGGA,1\xff2*00\r\n$$$\n\n*\r", cuts=[3])
def test_random_bytes_never_raise_and_are_accounted_for(data: bytes, cuts: list[int]) -> None:
    fixes, parser, decoder = _run(_chunked(data, cuts))
    _check_fixes(fixes)
    c = parser.counts
    assert c.discarded_bytes <= len(data)
    assert c.sentences <= data.count(b"$")
    assert len(parser._buf) <= parser.options.max_sentence_chars  # memory stays bounded
    assert decoder.counts.fixes == len(fixes)


@FUZZ
@given(cuts=st.lists(st.integers(0, len(CLEAN)), max_size=10))
def test_a_clean_stream_gives_the_same_fixes_however_chunked(cuts: list[int]) -> None:
    fixes, parser, _ = _run(_chunked(CLEAN, cuts))
    assert len(fixes) == 10 and fixes == _run([CLEAN])[0]
    assert parser.counts.bad_checksum == parser.counts.malformed == 0
    _check_fixes(fixes)


edits = st.lists(
    st.tuples(st.sampled_from(["flip", "delete", "insert", "truncate"]),
              st.integers(0, len(CLEAN)), st.integers(1, 255)),
    min_size=1, max_size=6,
)  # fmt: skip


@FUZZ
@given(edits=edits, cuts=st.lists(st.integers(0, len(CLEAN)), max_size=4))
def test_a_damaged_stream_never_raises_and_keeps_only_good_fixes(
    edits: list[tuple[str, int, int]], cuts: list[int]
) -> None:
    b = bytearray(CLEAN)
    for op, at, x in edits:
        i = at % max(len(b), 1)
        if op == "flip" and b:
            b[i] ^= x
        elif op == "delete" and b:
            del b[i]
        elif op == "insert":
            b.insert(i, x)
        elif op == "truncate":
            del b[i:]
    fixes, _, _ = _run(_chunked(bytes(b), cuts))
    _check_fixes(fixes)
    assert len(fixes) <= 10
    good = {f.t_ns for f in _run([CLEAN])[0]}
    # a damaged sentence that passes the XOR checksum (two flips of one bit) could move a fix;
    # with one edit the checksum catches it
    if len(edits) == 1 and edits[0][0] == "flip":
        assert {f.t_ns for f in fixes} <= good


nasty = st.sampled_from(["", "nan", "NaN", "inf", "-inf", "1e999", "-1e999", "9" * 80,
                         "-" + "9" * 60, "1e5", "100001", "-100001", "0x10", "1_0", " 1", "+5",
                         "-0", ".", "..", "e", "1e-999", "12.3.4", "\x7f", "N", "S", "E", "W",
                         "M", "235960", "240000", "999999", "9000.0000", "9000.0001",
                         "18000.0000", "18000.0001", "4807.038", "01131.000", "290299",
                         "000000", "311299", "9999"])  # fmt: skip
printable = st.characters(min_codepoint=0x20, max_codepoint=0x7E, exclude_characters="$*,\r\n")
field = st.one_of(nasty, st.text(printable, max_size=10))
GGA = ["123519.00", "4807.038", "N", "01131.000", "E", "1", "08", "0.9", "545.4", "M", "46.9",
       "M", "", ""]  # fmt: skip
RMC = ["123519.00", "A", "4807.038", "N", "01131.000", "E", "022.4", "084.4", "230394", "003.1",
       "W"]  # fmt: skip
ZDA = ["123519.00", "23", "03", "1994", "00", "00"]


@FUZZ
@given(kind=st.sampled_from(["GGA", "RMC", "ZDA"]), talker=st.sampled_from(["GP", "GN", "XX"]),
       replace=st.lists(st.tuples(st.integers(0, 13), field), min_size=1, max_size=4),
       length=st.integers(0, 16), order=st.booleans())  # fmt: skip
@example(kind="GGA", talker="GP", replace=[(8, "1e999")], length=14, order=True)
@example(kind="GGA", talker="GP", replace=[(8, "nan")], length=14, order=True)
@example(kind="GGA", talker="GP", replace=[(7, "-1")], length=14, order=True)
@example(kind="GGA", talker="GP", replace=[(8, "200000")], length=14, order=True)
@example(kind="GGA", talker="GP", replace=[(6, "9" * 40)], length=14, order=True)
def test_fields_with_a_valid_checksum_never_raise(kind: str, talker: str,
                                                  replace: list[tuple[int, str]], length: int,
                                                  order: bool) -> None:  # fmt: skip
    fields = list({"GGA": GGA, "RMC": RMC, "ZDA": ZDA}[kind])
    for i, v in replace:
        fields[i % len(fields)] = v
    fields = fields[:length]
    damaged = sentence(",".join([talker + kind, *fields]))
    # the other sentence of the epoch, intact, before or after the damaged one
    other = (
        sentence("GPRMC," + ",".join(RMC)) if kind == "GGA" else sentence("GPGGA," + ",".join(GGA))
    )
    fixes, parser, _ = _run([damaged + other] if order else [other + damaged])
    _check_fixes(fixes)
    # the checksum is right: both are sentences, unless the damaged one is over-long
    assert parser.counts.sentences == (2 if len(damaged) - 1 <= 120 else 1)
    assert len(fixes) <= 1


@pytest.mark.parametrize(
    ("altitude", "separation", "hdop", "satellites"),
    [
        ("1e999", "46.9", "0.9", "08"),  # an infinite height before the fix
        ("nan", "46.9", "0.9", "08"),  # a NaN height before the fix
        ("200000", "46.9", "0.9", "08"),  # a height gnss.json refuses (the press's bundle failed)
        ("545.4", "inf", "0.9", "08"),
        ("545.4", "46.9", "-1", "08"),  # a negative HDOP (gnss.json refuses it)
        ("545.4", "46.9", "inf", "08"),
        ("545.4", "46.9", "0.9", "9" * 30),  # satellites beyond 64 bits (gnss.json refuses it)
        (" 545.4", "46.9", "0.9", "08"),  # float() takes spaces and "1_0"; NMEA has neither
    ],
)
def test_garbled_gga_values_are_malformed_not_fixes(altitude: str, separation: str, hdop: str,
                                                    satellites: str) -> None:  # fmt: skip
    gga = f"GPGGA,123519,4807.038,N,01131.000,E,1,{satellites},{hdop},{altitude},M,{separation},M,,"
    rmc = "GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W"
    fixes, parser, decoder = _run([sentence(rmc) + sentence(gga)])
    assert fixes == [] and decoder.counts.malformed == 1 and parser.counts.sentences == 2


def test_a_checksum_that_is_not_two_hex_digits_is_malformed() -> None:
    # "*+0" was parsed as the hex number 0 (the right checksum of this body) before the fix
    body = "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,G"
    assert reduce(lambda acc, ch: acc ^ ch, body.encode(), 0) == 0
    _, parser, _ = _run([f"${body}*+0\r\n".encode()])
    assert parser.counts.sentences == 0 and parser.counts.malformed == 1

"""NMEA GNSS at the interface: the parser and decoder on sentences composed here (checksums
computed independently, plus the classic published GGA/RMC examples with their printed
checksums), and the serial backend end to end through a pseudo-terminal pair."""

from __future__ import annotations

import contextlib
import datetime as dt
import os
import time
from collections.abc import Iterator
from functools import reduce
from typing import Any

import pytest

from horizon_nav.appliance.hal.base import DeviceNotFound, Gnss, GnssFix, HalError
from horizon_nav.appliance.hal.gnss_nmea import (
    NmeaFixDecoder,
    NmeaGnss,
    NmeaGnssOptions,
    NmeaOptions,
    NmeaParser,
    parse_angle_deg,
    parse_time_of_day_ns,
)

# The textbook examples (NMEA 0183 references reproduce them with these checksums).
GGA_EXAMPLE = b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n"
RMC_EXAMPLE = b"$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\r\n"


def sentence(body: str) -> bytes:
    checksum = reduce(lambda acc, ch: acc ^ ch, body.encode("ascii"), 0)
    return f"${body}*{checksum:02X}\r\n".encode("ascii")


def utc_ns(*args: int, frac_ns: int = 0) -> int:
    t = dt.datetime(*args, tzinfo=dt.UTC)
    return int(t.timestamp()) * 1_000_000_000 + frac_ns


def decode(data: bytes, options: NmeaOptions | None = None) -> tuple[list[GnssFix], Any]:
    parser = NmeaParser(options)
    decoder = NmeaFixDecoder(options)
    fixes = decoder.add_all(parser.feed(data))
    return fixes, (parser.counts, decoder.counts)


def test_published_example_gives_the_fix() -> None:
    (fix,), (pc, dc) = decode(GGA_EXAMPLE + RMC_EXAMPLE)
    assert fix.t_ns == utc_ns(1994, 3, 23, 12, 35, 19)
    assert fix.lat_deg == pytest.approx(48 + 7.038 / 60, abs=1e-12)
    assert fix.lon_deg == pytest.approx(11 + 31.0 / 60, abs=1e-12)
    assert fix.height_m == pytest.approx(545.4 + 46.9)  # MSL altitude + geoid separation
    assert (fix.quality, fix.satellites, fix.hdop) == (1, 8, pytest.approx(0.9))
    assert pc.sentences == 2 and pc.bad_checksum == 0
    assert dc.fixes == 1


def test_byte_by_byte_feeding_gives_the_same_fixes() -> None:
    data = RMC_EXAMPLE + GGA_EXAMPLE
    parser, decoder = NmeaParser(), NmeaFixDecoder()
    fixes = []
    for i in range(len(data)):
        fixes += decoder.add_all(parser.feed(data[i : i + 1]))
    assert fixes == decode(data)[0] and len(fixes) == 1


def test_multi_constellation_southern_western_fractional() -> None:
    data = sentence("GNRMC,083015.25,A,3351.1234,S,15112.5000,W,0.0,0.0,150625,,,A")
    data += sentence("GNGGA,083015.25,3351.1234,S,15112.5000,W,4,31,0.6,12.0,M,-28.5,M,1.0,0001")
    data += sentence("GLGSV,3,1,10,65,12,034,20,66,45,078,33,67,30,145,28,72,05,300,")  # ignored
    data += sentence("GAGGA,083016.25,3351.1240,S,15112.5010,W,5,12,0.8,12.5,M,-28.5,M,,")
    data += sentence("GBGGA,083017.25,3351.1250,S,15112.5020,W,1,9,1.1,13.0,M,-28.5,M,,")
    fixes, (pc, dc) = decode(data)
    assert [f.t_ns for f in fixes] == [
        utc_ns(2025, 6, 15, 8, 30, s, frac_ns=250_000_000) for s in (15, 16, 17)
    ]
    first = fixes[0]
    assert first.lat_deg == pytest.approx(-(33 + 51.1234 / 60), abs=1e-12)
    assert first.lon_deg == pytest.approx(-(151 + 12.5 / 60), abs=1e-12)
    assert first.height_m == pytest.approx(12.0 - 28.5)
    assert [f.quality for f in fixes] == [4, 5, 1]
    assert dc.ignored == 1 and pc.sentences == 5


def test_bad_input_is_counted_not_raised() -> None:
    good = sentence("GPGGA,120000,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
    corrupted = bytearray(good)
    corrupted[20] = ord("9") if corrupted[20] != ord("9") else ord("8")  # a flipped digit
    data = (
        sentence("GPRMC,120000,A,4807.038,N,01131.000,E,0.0,0.0,010124,,")
        + bytes(corrupted)
        + b"\xb5b\x01\x07\x5c\x00binary UBX frame\x00\xff"  # another protocol on the port
        + b"$GPGGA,120001,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,\r\n"  # no checksum
        + b"$GPGGA,1200$"
        + sentence("GPGGA,120002,4807.038,N,01131.000,E,1,08,0.9,1,M,2,M,,")[1:]
        + b"$GPGGA,"
        + b"9" * 200
        + b"\r\n"  # runaway line
        + sentence("GPGGA,120003,4861.000,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")  # 61 min
        + sentence("GPGGA,120004,4807.038,N,01131.000,E,1,08,0.9,545.4,M")  # too few fields
        + b"$GPGGA,120005*ZZ\r\n"  # checksum not hex
    )
    fixes, (pc, dc) = decode(data)
    assert [f.t_ns for f in fixes] == [utc_ns(2024, 1, 1, 12, 0, 2)]
    assert fixes[0].height_m == pytest.approx(3.0)
    assert pc.bad_checksum == 1
    assert pc.missing_checksum == 1
    assert pc.malformed == 2  # the cut-short sentence, the non-hex checksum
    assert pc.overlong == 1
    assert pc.discarded_bytes > 0
    assert dc.malformed == 2  # 61 minutes, too few fields


def test_day_rollover_either_order() -> None:
    # RMC just before midnight, then the next epoch's GGA just after: the next day.
    a = sentence("GPRMC,235959.50,A,4807.038,N,01131.000,E,0.0,0.0,311224,,")
    a += sentence("GPGGA,000000.50,4807.038,N,01131.000,E,1,08,0.9,1.0,M,2.0,M,,")
    (fix,), _ = decode(a)
    assert fix.t_ns == utc_ns(2025, 1, 1, 0, 0, 0, frac_ns=500_000_000)
    # GGA of 23:59:59.8 first, then an RMC already on the new day: still 31 December.
    b = sentence("GPRMC,000000.20,A,4807.038,N,01131.000,E,0.0,0.0,010125,,")
    parser, decoder = NmeaParser(), NmeaFixDecoder()
    decoder.add_all(parser.feed(b))
    (fix,) = decoder.add_all(
        parser.feed(sentence("GPGGA,235959.80,4807.038,N,01131.000,E,1,08,0.9,1,M,2,M,,"))
    )
    assert fix.t_ns == utc_ns(2024, 12, 31, 23, 59, 59, frac_ns=800_000_000)


def test_gga_waits_for_a_date_and_bounded() -> None:
    parser = NmeaParser()
    decoder = NmeaFixDecoder(NmeaOptions(max_pending=2))
    ggas = b"".join(
        sentence(f"GPGGA,10000{s},4807.038,N,01131.000,E,1,08,0.9,1,M,2,M,,") for s in range(4)
    )
    assert decoder.add_all(parser.feed(ggas)) == []
    fixes = decoder.add_all(
        parser.feed(sentence("GPRMC,100004,A,4807.038,N,01131.000,E,0.0,0.0,020324,,"))
    )
    assert [f.t_ns for f in fixes] == [utc_ns(2024, 3, 2, 10, 0, s) for s in (2, 3)]
    assert decoder.counts.dropped_no_date == 2
    zda = sentence("GPZDA,100010.00,05,03,2024,00,00")
    zda += sentence("GPGGA,100010,4807.038,N,01131.000,E,1,08,0.9,1,M,2,M,,")
    (fix,) = decoder.add_all(parser.feed(zda))
    assert fix.t_ns == utc_ns(2024, 3, 5, 10, 0, 10)


def test_no_fix_duplicates_and_missing_separation() -> None:
    data = sentence("GPRMC,090000,V,,,,,,,010724,,,N")
    data += sentence("GPGGA,090000,,,,,0,00,99.99,,,,,,")  # searching
    data += sentence("GPGGA,090001,4807.038,N,01131.000,E,1,08,0.9,100.0,M,30.0,M,,")
    data += sentence("GNGGA,090001,4807.038,N,01131.000,E,1,12,0.7,100.0,M,30.0,M,,")  # same
    data += sentence("GPGGA,090002,4807.038,N,01131.000,E,1,08,0.9,100.0,M,,,,")  # no sep.
    data += sentence("QZGGA,090003,4807.038,N,01131.000,E,1,08,0.9,100.0,M,30.0,M,,")
    fixes, (_, dc) = decode(data)
    assert [f.height_m for f in fixes] == [pytest.approx(h) for h in (130.0, 100.0, 130.0)]
    assert fixes[0].satellites == 8  # the first talker of the epoch wins
    assert dc.no_fix == 1 and dc.duplicates == 1 and dc.missing_geoid_separation == 1
    assert dc.other_talker == 0 and dc.fixes == 3  # QZ (QZSS) is accepted too
    _, (_, dc) = decode(data, NmeaOptions(talkers=frozenset({"GP"})))
    assert dc.other_talker == 2


def test_field_parsers() -> None:
    assert parse_time_of_day_ns("235960") == 86_400_000_000_000  # a leap second
    assert parse_time_of_day_ns("000000.123456789123") == 123_456_789
    with pytest.raises(ValueError, match="time"):
        parse_time_of_day_ns("246000")
    assert parse_angle_deg("0000.000", "S", degree_digits=2) == 0.0
    assert parse_angle_deg("17959.9999", "W", degree_digits=3) == pytest.approx(
        -(179 + 59.9999 / 60)
    )
    with pytest.raises(ValueError, match="angle"):
        parse_angle_deg("9100.000", "N", degree_digits=2)
    with pytest.raises(ValueError, match="hemisphere"):
        parse_angle_deg("4807.038", "E", degree_digits=2)


# --------------------------------------------------------------------------- the backend


@pytest.fixture
def pty_pair() -> Iterator[tuple[int, str]]:
    master, slave = os.openpty()
    name = os.ttyname(slave)
    yield master, name
    for fd in (master, slave):
        with contextlib.suppress(OSError):
            os.close(fd)


def read_until(gnss: NmeaGnss, n: int, timeout_s: float = 3.0) -> list[GnssFix]:
    fixes: list[GnssFix] = []
    deadline = time.monotonic() + timeout_s
    while len(fixes) < n and time.monotonic() < deadline:
        fixes += gnss.read()
        time.sleep(0.01)
    return fixes


def test_serial_backend_through_a_pseudo_terminal(pty_pair: tuple[int, str]) -> None:
    master, name = pty_pair
    gnss = NmeaGnss(NmeaGnssOptions(port=name, baudrate=115200, read_timeout_s=0.05))
    assert isinstance(gnss, Gnss)
    try:
        epoch1 = sentence("GNRMC,101500.00,A,3415.0000,N,11815.0000,W,0.0,0.0,140725,,,A")
        epoch1 += sentence("GNGGA,101500.00,3415.0000,N,11815.0000,W,1,14,0.8,350.2,M,-33.1,M,,")
        bad = bytearray(sentence("GNGGA,101501.00,3415.0001,N,11815.0000,W,1,14,0.8,350,M,-33,M,,"))
        bad[30] ^= 0x01  # corrupted on the wire
        epoch3 = sentence("GNGGA,101502.00,3415.0002,N,11815.0000,W,2,15,0.7,350.4,M,-33.1,M,,")
        stream = epoch1 + bytes(bad) + epoch3
        # Written in uneven chunks, as a UART delivers them.
        for i in range(0, len(stream), 37):
            os.write(master, stream[i : i + 37])
            time.sleep(0.002)
        fixes = read_until(gnss, 2)
        assert [f.t_ns for f in fixes] == [
            utc_ns(2025, 7, 14, 10, 15, 0),
            utc_ns(2025, 7, 14, 10, 15, 2),
        ]
        assert fixes[0].height_m == pytest.approx(350.2 - 33.1)
        assert fixes[1].quality == 2 and fixes[1].lat_deg == pytest.approx(34 + 15.0002 / 60)
        counts = gnss.counts
        assert counts["bad_checksum"] == 1 and counts["fixes"] == 2 and counts["sentences"] == 3
        assert gnss.read() == []  # handed over once
    finally:
        gnss.close()


def test_serial_port_loss_is_reported(pty_pair: tuple[int, str]) -> None:
    master, name = pty_pair
    gnss = NmeaGnss(NmeaGnssOptions(port=name, read_timeout_s=0.05))
    try:
        os.close(master)  # the receiver goes away: the tty hangs up

        def read_for_3_s() -> None:
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline:
                gnss.read()
                time.sleep(0.02)

        with pytest.raises(HalError, match="serial port failed"):
            read_for_3_s()
    finally:
        gnss.close()


def test_missing_port_is_device_not_found() -> None:
    with pytest.raises(DeviceNotFound, match=r"/dev/ttyNOPE.*dialout"):
        NmeaGnss(NmeaGnssOptions(port="/dev/ttyNOPE"))


# --------------------------------------------------------------------------- faults over time


class ScriptedPort:
    """A serial port whose ``read`` hands out a script: bytes, ``None`` (a read timeout: no
    bytes), or an exception to raise (the port failing); then timeouts for ever."""

    in_waiting = 0

    def __init__(self, script: list[Any], timeout_s: float = 0.005) -> None:
        self.script = list(script)
        self.timeout_s = timeout_s
        self.closed = False

    def read(self, n: int) -> bytes:
        if not self.script:
            time.sleep(self.timeout_s)
            return b""
        item = self.script.pop(0)
        if isinstance(item, BaseException):
            raise item
        if item is None:
            time.sleep(self.timeout_s)
            return b""
        return bytes(item)

    def close(self) -> None:
        self.closed = True


def scripted_gnss(*opens: Any) -> tuple[NmeaGnss, list[Any]]:
    """`NmeaGnss` whose successive port opens give these `ScriptedPort`\\ s (or raise these
    exceptions: the receiver not back yet)."""
    pending = list(opens)
    opened: list[Any] = []

    def factory(port: str, **_: Any) -> ScriptedPort:
        item = pending.pop(0) if pending else ScriptedPort([])
        if isinstance(item, BaseException):
            raise item
        opened.append(item)
        return item  # type: ignore[no-any-return]

    options = NmeaGnssOptions(port="/dev/ttyFAKE", read_timeout_s=0.005, reopen_s=0.01)
    return NmeaGnss(options, serial_factory=factory), opened


def epoch(second: int) -> bytes:
    """RMC + GGA for 10:15:<second> on 2025-07-14."""
    t = f"1015{second:02d}.00"
    return sentence(f"GNRMC,{t},A,3415.0000,N,11815.0000,W,0.0,0.0,140725,,,A") + sentence(
        f"GNGGA,{t},3415.0000,N,11815.0000,W,1,14,0.8,350.2,M,-33.1,M,,"
    )


def collect(gnss: NmeaGnss, n: int, timeout_s: float = 3.0) -> tuple[list[int], list[str]]:
    """Read like the runner until ``n`` fixes arrived: their seconds, and the errors raised."""
    seconds: list[int] = []
    errors: list[str] = []
    deadline = time.monotonic() + timeout_s
    while len(seconds) < n and time.monotonic() < deadline:
        try:
            seconds += [(f.t_ns // 1_000_000_000) % 60 for f in gnss.read()]
        except HalError as exc:
            errors.append(str(exc))
        time.sleep(0.005)
    return seconds, errors


def test_garbage_on_the_line_is_counted_and_fixes_resume() -> None:
    """Line noise (random bytes with stray '$' and newlines), a wrong baud rate's high-bit
    bytes, an endless '$' line, then good sentences: nothing raised, the good epochs decoded."""
    import numpy as np

    rng = np.random.default_rng(4242)
    noise = rng.integers(0, 256, 3000, dtype=np.uint8).tobytes()
    wrong_baud = bytes(int(b) | 0x80 for b in rng.integers(0, 256, 500))
    endless = b"$GPGGA," + b"9" * 600
    script = [epoch(0), noise, wrong_baud, endless, None, epoch(1), epoch(2)]
    gnss, _ = scripted_gnss(ScriptedPort(script))
    try:
        seconds, errors = collect(gnss, 3)
        assert seconds == [0, 1, 2] and errors == []
        c = gnss.counts
        assert c["discarded_bytes"] > 1000 and c["overlong"] >= 1
        assert c["port_errors"] == 0 and c["fixes"] == 3
        assert gnss.read() == []  # and no error once the line is quiet
    finally:
        gnss.close()


def test_a_receiver_that_stops_mid_sentence_then_resumes() -> None:
    cut = epoch(1)[:70]  # RMC whole, GGA cut mid-sentence
    script = [epoch(0), cut, None, None, None, epoch(2)]
    gnss, _ = scripted_gnss(ScriptedPort(script))
    try:
        seconds, errors = collect(gnss, 2)
        assert seconds == [0, 2] and errors == []  # the cut epoch is lost, nothing else
        assert gnss.counts["malformed"] == 1  # the GGA cut short by the next '$'
    finally:
        gnss.close()


def test_a_failing_port_is_reported_reopened_and_fixes_resume() -> None:
    """The port errors mid-sentence (a USB receiver unplugged), is not back at the first
    reopen, comes back mid-sentence: `read` raises meanwhile, then fixes flow again; the tail
    after the reconnect is not glued onto the head before it (together they would pass)."""
    whole = sentence("GNGGA,101501.00,3415.0000,N,11815.0000,W,1,14,0.8,350.2,M,-33.1,M,,")
    head, tail = whole[:30], whole[30:]
    first = ScriptedPort([epoch(0), head, OSError(5, "Input/output error")])
    second = ScriptedPort([None, tail, epoch(2)])
    gnss, opened = scripted_gnss(first, OSError(2, "No such file or directory"), second)
    try:
        seconds, errors = collect(gnss, 2)
        assert seconds == [0, 2]  # 10:15:01 (head + tail) is never decoded
        assert errors and all("serial port failed" in e and "reopening" in e for e in errors)
        assert first.closed and opened == [first, second]
        c = gnss.counts
        assert (c["port_errors"], c["reopens"]) == (1, 1)
        assert gnss.read() == []  # recovered: no error raised any more
    finally:
        gnss.close()
    assert second.closed


def test_a_decoder_exception_does_not_stop_the_reader(monkeypatch: Any) -> None:
    gnss, _ = scripted_gnss(ScriptedPort([None] * 10 + [epoch(0), epoch(1), None, epoch(2)]))
    try:
        real = gnss._decoder.add_all

        def flaky(sentences: Any) -> list[GnssFix]:
            sentences = list(sentences)
            if any("101501" in s.raw for s in sentences):
                raise IndexError("a decoder bug")
            return real(sentences)

        monkeypatch.setattr(gnss._decoder, "add_all", flaky)
        seconds, errors = collect(gnss, 2)
        assert seconds == [0, 2] and errors == []
        assert gnss.counts["decode_errors"] == 1
    finally:
        gnss.close()

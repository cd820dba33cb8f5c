"""GNSS truth for Earth field tests: NMEA 0183 from a receiver on a serial port (pyserial).

Three layers, the first two pure:

* `NmeaParser`: bytes in any chunking -> `NmeaSentence`\\ s. Frames ``$...*hh`` lines, checks
  the XOR checksum, splits talker (``GP`` GPS, ``GN`` multi-constellation, ``GL`` GLONASS,
  ``GA`` Galileo, ``GB``/``BD`` BeiDou, ``GQ`` QZSS; ``P...`` proprietary) and type. A bad
  checksum, a missing one, a line that is not a sentence, an over-long line or a sentence cut
  short by the start of the next are counted in `NmeaParser.counts`, never raised.
* `NmeaFixDecoder`: sentences -> `GnssFix`\\ es. GGA carries the position, fix quality, HDOP,
  satellites, altitude above mean sea level and the geoid separation (height above the WGS84
  ellipsoid = MSL altitude + separation) but only the time of day; RMC (or ZDA) carries the
  date. The GGA time of day is put on the date of the nearest RMC/ZDA instant (so epochs either
  side of midnight land on the right day whatever the sentence order); GGAs that arrive before
  any date wait (up to ``max_pending``) and are decoded when one comes. A GGA without a position
  (no fix yet) or with fields that do not parse is counted, as are epochs repeated by a second
  talker (GPGGA and GNGGA for one epoch: the first wins).
* `NmeaGnss`: the `Gnss` backend. A reader thread drains the port continuously (a tty buffers
  only a few seconds of NMEA, and `read` may be called rarely) through the parser and decoder;
  `read` hands over the fixes decoded since the last call.

Faults over time: garbage on the line (a wrong baud rate, line noise, another protocol) and
sentences cut short are counted by the parser, never raised; fixes resume with the first good
sentences. A port that fails (unplugged USB receiver, a UART error) is closed and reopened
every ``reopen_s`` (doubling up to ``max_reopen_s``); the partial sentence from before the
failure is dropped, so it cannot join the first bytes after it. `read` raises `HalError`
while the port has failed and no byte has arrived since (the runner counts it and goes on);
once data flows again it returns fixes as before. An exception from the decoder is counted
(``decode_errors``) and logged, and the reader goes on: the thread never dies silently.

Times: UTC ns from the sentence (the receiver's solution time), not the host clock. A leap
second (``23:59:60``) maps onto the next day's 00:00:00, as Unix time does.

Tested here: parser and decoder on composed sentences, and `NmeaGnss` end to end through a
pseudo-terminal. Untested: a real receiver and its baud rate / sentence configuration.
"""

from __future__ import annotations

import datetime as dt
import logging
import math
import threading
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from horizon_nav.appliance.hal.base import DeviceNotFound, GnssFix, HalError

log = logging.getLogger(__name__)

NS_PER_S = 1_000_000_000
NS_PER_DAY = 86_400 * NS_PER_S
_EPOCH_ORDINAL = dt.date(1970, 1, 1).toordinal()

KNOWN_TALKERS = frozenset({"GP", "GN", "GL", "GA", "GB", "BD", "GQ", "QZ", "GI"})


def nmea_checksum(body: str) -> int:
    """XOR of the characters between ``$`` and ``*``."""
    value = 0
    for ch in body.encode("ascii"):
        value ^= ch
    return value


def compose_sentence(body: str) -> bytes:
    """``$body*hh\\r\\n`` with its checksum (for tests and simulators)."""
    return f"${body}*{nmea_checksum(body):02X}\r\n".encode("ascii")


@dataclass(frozen=True)
class NmeaSentence:
    """One checked sentence: ``talker`` (``GP``, ``GN``, ...; ``P`` for proprietary), ``kind``
    (``GGA``, ``RMC``, ...; the rest of the address for proprietary), ``fields`` after the
    address, ``raw`` the text between ``$`` and ``*``."""

    talker: str
    kind: str
    fields: tuple[str, ...]
    raw: str


@dataclass
class NmeaParserCounts:
    """What the parser saw: ``sentences`` accepted, ``bad_checksum``, ``missing_checksum``
    (with ``require_checksum``), ``malformed`` (not a sentence: bad address, non-ASCII, cut
    short), ``overlong`` (no line end within ``max_sentence_chars``), ``discarded_bytes``
    (outside any sentence: binary protocols sharing the port, line noise)."""

    sentences: int = 0
    bad_checksum: int = 0
    missing_checksum: int = 0
    malformed: int = 0
    overlong: int = 0
    discarded_bytes: int = 0


@dataclass(frozen=True)
class NmeaOptions:
    """``require_checksum``: drop sentences without ``*hh`` (NMEA 0183 makes it mandatory for
    GGA/RMC). ``max_sentence_chars``: the standard's limit is 82 with ``$`` and CR LF; some
    receivers exceed it in proprietary sentences. ``talkers``: accepted talker IDs.
    ``max_pending``: GGAs held while no date has been seen."""

    require_checksum: bool = True
    max_sentence_chars: int = 120
    talkers: frozenset[str] = KNOWN_TALKERS
    max_pending: int = 10


class NmeaParser:
    """Incremental NMEA 0183 framing and checksum (module doc)."""

    def __init__(self, options: NmeaOptions | None = None) -> None:
        self.options = options or NmeaOptions()
        self.counts = NmeaParserCounts()
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[NmeaSentence]:
        """Sentences completed by ``data`` (a partial one is kept for the next call)."""
        self._buf += data
        out: list[NmeaSentence] = []
        limit = self.options.max_sentence_chars
        while True:
            start = self._buf.find(b"$")
            if start < 0:
                self.counts.discarded_bytes += len(self._buf)
                self._buf.clear()
                break
            if start:
                self.counts.discarded_bytes += start
                del self._buf[:start]
            end = self._buf.find(b"\n")
            if end < 0:
                if len(self._buf) > limit:
                    self.counts.overlong += 1
                    nxt = self._buf.find(b"$", 1)
                    del self._buf[: nxt if nxt > 0 else len(self._buf)]
                    continue
                break
            line = bytes(self._buf[:end])
            del self._buf[: end + 1]
            # A sentence cut short by the next one ("$GPGGA,12$GPRMC,...") keeps the last start.
            cut = line.rfind(b"$")
            if cut > 0:
                self.counts.malformed += 1
                line = line[cut:]
            if len(line) > limit:
                self.counts.overlong += 1
                continue
            sentence = self._parse_line(line.rstrip(b"\r"))
            if sentence is not None:
                out.append(sentence)
        return out

    def drop_partial(self) -> int:
        """Forget the sentence in progress (the port was reopened: what follows is not its
        continuation); its bytes are counted in ``discarded_bytes``. Returns how many."""
        n = len(self._buf)
        self.counts.discarded_bytes += n
        self._buf.clear()
        return n

    def _parse_line(self, line: bytes) -> NmeaSentence | None:
        try:
            text = line.decode("ascii")
        except UnicodeDecodeError:
            self.counts.malformed += 1
            return None
        body = text[1:]
        star = body.rfind("*")
        if star >= 0:
            given = body[star + 1 :].strip()
            body = body[:star]
            hex_ok = len(given) == 2 and all(c in "0123456789abcdefABCDEF" for c in given)
            checksum = int(given, 16) if hex_ok else -1  # not "+F", "-1", "0x"
            if checksum < 0:
                self.counts.malformed += 1
                return None
            if checksum != nmea_checksum(body):
                self.counts.bad_checksum += 1
                return None
        elif self.options.require_checksum:
            self.counts.missing_checksum += 1
            return None
        parts = body.split(",")
        address = parts[0]
        if not address.isalnum() or not address.isupper() or len(address) < 2:
            self.counts.malformed += 1
            return None
        if address.startswith("P"):
            talker, kind = "P", address[1:]
        elif len(address) == 5:
            talker, kind = address[:2], address[2:]
        else:
            self.counts.malformed += 1
            return None
        self.counts.sentences += 1
        return NmeaSentence(talker=talker, kind=kind, fields=tuple(parts[1:]), raw=body)


# --------------------------------------------------------------------------- field parsing


class NmeaFieldError(ValueError):
    """A field that does not parse (the sentence is counted as malformed)."""


def parse_time_of_day_ns(text: str) -> int:
    """``hhmmss[.sss...]`` -> ns since midnight, exactly (the fraction is read as digits)."""
    if len(text) < 6 or not text[:6].isdigit():
        raise NmeaFieldError(f"time {text!r}")
    hh, mm, ss = int(text[0:2]), int(text[2:4]), int(text[4:6])
    frac = text[6:]
    if frac:
        if frac[0] != "." or not (frac[1:].isdigit() or frac == "."):
            raise NmeaFieldError(f"time {text!r}")
        digits = frac[1:][:9]
        frac_ns = int(digits.ljust(9, "0")) if digits else 0
    else:
        frac_ns = 0
    if hh > 23 or mm > 59 or ss > 60:
        raise NmeaFieldError(f"time {text!r}")
    return ((hh * 60 + mm) * 60 + ss) * NS_PER_S + frac_ns


def parse_angle_deg(text: str, hemisphere: str, *, degree_digits: int) -> float:
    """``ddmm.mmmm`` (latitude, 2 degree digits) or ``dddmm.mmmm`` (longitude, 3) with its
    hemisphere letter -> signed degrees (north and east positive)."""
    whole, _, frac = text.partition(".")
    if len(whole) != degree_digits + 2 or not whole.isdigit() or (frac and not frac.isdigit()):
        raise NmeaFieldError(f"angle {text!r}")
    degrees = int(whole[:degree_digits])
    minutes = float(f"{whole[degree_digits:]}.{frac or '0'}")
    limit = 90 if degree_digits == 2 else 180
    if minutes >= 60.0 or degrees + minutes / 60.0 > limit:
        raise NmeaFieldError(f"angle {text!r}")
    value = degrees + minutes / 60.0
    positive, negative = ("N", "S") if degree_digits == 2 else ("E", "W")
    if hemisphere == positive:
        return value
    if hemisphere == negative:
        return -value
    raise NmeaFieldError(f"hemisphere {hemisphere!r}")


def parse_date_days(ddmmyy: str) -> int:
    """RMC's ``ddmmyy`` -> days since 1970-01-01 (years 80..99 are 19xx, the rest 20xx)."""
    if len(ddmmyy) != 6 or not ddmmyy.isdigit():
        raise NmeaFieldError(f"date {ddmmyy!r}")
    day, month, yy = int(ddmmyy[0:2]), int(ddmmyy[2:4]), int(ddmmyy[4:6])
    year = 1900 + yy if yy >= 80 else 2000 + yy
    try:
        return dt.date(year, month, day).toordinal() - _EPOCH_ORDINAL
    except ValueError as exc:
        raise NmeaFieldError(f"date {ddmmyy!r}") from exc


# What a GGA value can be on or near the Earth (and what a bundle's gnss.json accepts,
# `core.bundle.check_gnss`): a fix outside these is a garbled sentence, not a position.
MAX_ABS_HEIGHT_M = 1e5
MAX_HDOP = 1e4


def _float(text: str, what: str, *, low: float = -math.inf, high: float = math.inf) -> float:
    """A decimal field; NaN, inf and values outside [low, high] are errors (float() alone
    would take "nan", "inf", "1e999", " 1" and "1_0")."""
    if not text or not all(c in "0123456789+-.eE" for c in text):
        raise NmeaFieldError(f"{what} {text!r}")
    try:
        value = float(text)
    except ValueError as exc:
        raise NmeaFieldError(f"{what} {text!r}") from exc
    if not low <= value <= high:  # also refuses inf (1e999)
        raise NmeaFieldError(f"{what} {text!r} outside {low:g}..{high:g}")
    return value


def _int(text: str, what: str, *, high: int | None = None) -> int:
    if not text.isdigit():
        raise NmeaFieldError(f"{what} {text!r}")
    value = int(text)
    if high is not None and value > high:
        raise NmeaFieldError(f"{what} {text!r} above {high}")
    return value


@dataclass(frozen=True)
class Gga:
    """A GGA's content; ``lat_deg`` None when the receiver has no position yet.
    ``geoid_separation_m`` None when the field is empty."""

    tod_ns: int
    lat_deg: float | None
    lon_deg: float | None
    quality: int
    satellites: int
    hdop: float
    altitude_msl_m: float | None
    geoid_separation_m: float | None


def parse_gga(fields: tuple[str, ...]) -> Gga:
    """GGA fields after the address: time, lat, N/S, lon, E/W, quality, satellites, HDOP,
    altitude, M, separation, M[, age, station]."""
    if len(fields) < 12:
        raise NmeaFieldError(f"GGA has {len(fields)} fields, at least 12 expected")
    tod = parse_time_of_day_ns(fields[0])
    quality = _int(fields[5], "fix quality", high=99) if fields[5] else 0
    satellites = _int(fields[6], "satellites", high=999) if fields[6] else 0
    hdop = _float(fields[7], "HDOP", low=0.0, high=MAX_HDOP) if fields[7] else float("nan")
    if not fields[1] or not fields[3]:
        return Gga(tod, None, None, quality, satellites, hdop, None, None)
    lat = parse_angle_deg(fields[1], fields[2], degree_digits=2)
    lon = parse_angle_deg(fields[3], fields[4], degree_digits=3)
    alt = None
    if fields[8]:
        if fields[9] not in ("M", ""):
            raise NmeaFieldError(f"altitude unit {fields[9]!r}")
        alt = _float(fields[8], "altitude", low=-MAX_ABS_HEIGHT_M, high=MAX_ABS_HEIGHT_M)
    sep = None
    if fields[10]:
        if fields[11] not in ("M", ""):
            raise NmeaFieldError(f"separation unit {fields[11]!r}")
        sep = _float(fields[10], "geoid separation", low=-1000.0, high=1000.0)
    if alt is not None and not abs(alt + (sep or 0.0)) <= MAX_ABS_HEIGHT_M:
        raise NmeaFieldError(f"height above the ellipsoid {alt + (sep or 0.0):g} m")
    return Gga(tod, lat, lon, quality, satellites, hdop, alt, sep)


def parse_rmc_instant(fields: tuple[str, ...]) -> tuple[int, int] | None:
    """RMC fields -> (days since epoch, time of day ns), None when time or date is empty."""
    if len(fields) < 9:
        raise NmeaFieldError(f"RMC has {len(fields)} fields, at least 9 expected")
    if not fields[0] or not fields[8]:
        return None
    return parse_date_days(fields[8]), parse_time_of_day_ns(fields[0])


def parse_zda_instant(fields: tuple[str, ...]) -> tuple[int, int] | None:
    """ZDA fields (time, day, month, year, zone h, zone min) -> (days, time of day ns)."""
    if len(fields) < 4:
        raise NmeaFieldError(f"ZDA has {len(fields)} fields, at least 4 expected")
    if not all(fields[:4]):
        return None
    tod = parse_time_of_day_ns(fields[0])
    try:
        day = dt.date(_int(fields[3], "year"), _int(fields[2], "month"), _int(fields[1], "day"))
    except ValueError as exc:
        raise NmeaFieldError(f"ZDA date {fields[1:4]}") from exc
    return day.toordinal() - _EPOCH_ORDINAL, tod


def resolve_day(tod_ns: int, *, anchor_days: int, anchor_tod_ns: int) -> int:
    """The UTC ns of time of day ``tod_ns`` on the day (the anchor's, or one either side)
    nearest the anchor instant (a date sentence's)."""
    anchor = anchor_days * NS_PER_DAY + anchor_tod_ns
    candidates = [(anchor_days + d) * NS_PER_DAY + tod_ns for d in (-1, 0, 1)]
    return min(candidates, key=lambda t: abs(t - anchor))


@dataclass
class NmeaDecoderCounts:
    """``fixes`` decoded; ``no_fix`` GGAs without a position; ``no_height`` with a position
    but no altitude (a 2-D fix: a `GnssFix` needs a height); ``malformed`` sentences whose
    fields did not parse; ``duplicates`` epochs repeated by another talker; ``dropped_no_date``
    GGAs dropped while waiting for a date; ``missing_geoid_separation`` fixes whose separation
    was empty (taken as 0: the height is then above whatever surface the receiver uses);
    ``other_talker`` sentences from talkers not accepted; ``ignored`` other sentence types."""

    fixes: int = 0
    no_fix: int = 0
    no_height: int = 0
    malformed: int = 0
    duplicates: int = 0
    dropped_no_date: int = 0
    missing_geoid_separation: int = 0
    other_talker: int = 0
    ignored: int = 0


class NmeaFixDecoder:
    """GGA + RMC/ZDA sentences -> `GnssFix` (module doc)."""

    def __init__(self, options: NmeaOptions | None = None) -> None:
        self.options = options or NmeaOptions()
        self.counts = NmeaDecoderCounts()
        self._anchor: tuple[int, int] | None = None
        self._pending: deque[Gga] = deque()
        self._last_tod_ns: int | None = None
        self._warned_separation = False

    def add(self, sentence: NmeaSentence) -> list[GnssFix]:
        if sentence.talker == "P":
            self.counts.ignored += 1
            return []
        if sentence.talker not in self.options.talkers:
            self.counts.other_talker += 1
            return []
        try:
            if sentence.kind == "GGA":
                return self._gga(parse_gga(sentence.fields))
            if sentence.kind == "RMC":
                return self._date(parse_rmc_instant(sentence.fields))
            if sentence.kind == "ZDA":
                return self._date(parse_zda_instant(sentence.fields))
        except NmeaFieldError as exc:
            self.counts.malformed += 1
            log.debug("malformed %s%s: %s", sentence.talker, sentence.kind, exc)
            return []
        self.counts.ignored += 1
        return []

    def add_all(self, sentences: Iterable[NmeaSentence]) -> list[GnssFix]:
        out: list[GnssFix] = []
        for s in sentences:
            out += self.add(s)
        return out

    def _date(self, instant: tuple[int, int] | None) -> list[GnssFix]:
        if instant is None:
            return []
        self._anchor = instant
        out: list[GnssFix] = []
        while self._pending:
            out += self._emit(self._pending.popleft())
        return out

    def _gga(self, gga: Gga) -> list[GnssFix]:
        if gga.lat_deg is None:
            self.counts.no_fix += 1
            return []
        if gga.tod_ns == self._last_tod_ns or any(p.tod_ns == gga.tod_ns for p in self._pending):
            self.counts.duplicates += 1
            return []
        self._last_tod_ns = gga.tod_ns
        if self._anchor is None:
            self._pending.append(gga)
            if len(self._pending) > self.options.max_pending:
                self._pending.popleft()
                self.counts.dropped_no_date += 1
            return []
        return self._emit(gga)

    def _emit(self, gga: Gga) -> list[GnssFix]:
        assert self._anchor is not None and gga.lat_deg is not None and gga.lon_deg is not None
        if gga.altitude_msl_m is None:
            self.counts.no_height += 1
            return []
        separation = gga.geoid_separation_m
        if separation is None:
            self.counts.missing_geoid_separation += 1
            if not self._warned_separation:
                self._warned_separation = True
                log.warning(
                    "GGA without geoid separation: heights are the receiver's altitude as is "
                    "(configure the receiver to report the separation)"
                )
            separation = 0.0
        t_ns = resolve_day(gga.tod_ns, anchor_days=self._anchor[0], anchor_tod_ns=self._anchor[1])
        self.counts.fixes += 1
        return [
            GnssFix(
                t_ns=t_ns,
                lat_deg=gga.lat_deg,
                lon_deg=gga.lon_deg,
                height_m=gga.altitude_msl_m + separation,
                quality=gga.quality,
                hdop=gga.hdop,
                satellites=gga.satellites,
            )
        ]


# --------------------------------------------------------------------------- the backend


@dataclass(frozen=True)
class NmeaGnssOptions:
    """``port``: the receiver's serial device (``/dev/serial0`` is the CM4's UART with
    ``enable_uart=1``; USB receivers appear as ``/dev/ttyACM0`` or ``/dev/ttyUSB0``).
    ``baudrate``: the receiver's (9600 is the NMEA default; many are set to 38400 or 115200).
    ``read_timeout_s``: how long the reader thread blocks per read (bounds `close`).
    ``max_fixes``: fixes kept between `read` calls (oldest dropped). ``reopen_s``: the first
    wait before reopening a failed port, doubled per failed attempt up to ``max_reopen_s``."""

    port: str = "/dev/serial0"
    baudrate: int = 9600
    nmea: NmeaOptions = field(default_factory=NmeaOptions)
    read_timeout_s: float = 0.1
    max_fixes: int = 3600
    reopen_s: float = 1.0
    max_reopen_s: float = 30.0


class NmeaGnss:
    """A `Gnss` on an NMEA serial receiver (module doc). ``serial_factory(port, baudrate,
    timeout)`` opens the port (default ``serial.Serial``, imported here); it is called again to
    reopen a port that failed."""

    def __init__(
        self,
        options: NmeaGnssOptions | None = None,
        *,
        serial_factory: Callable[..., Any] | None = None,
    ) -> None:
        self.options = o = options or NmeaGnssOptions()
        self.name = f"nmea:{o.port}"
        if serial_factory is None:
            try:
                import serial
            except ImportError as exc:
                raise DeviceNotFound(
                    f"GNSS {self.name}: pyserial is missing ({exc}); it is a project "
                    "dependency: reinstall the environment (`uv sync`)"
                ) from exc
            serial_factory = serial.Serial
            open_errors: tuple[type[BaseException], ...] = (serial.SerialException, OSError)
        else:
            open_errors = (OSError,)
        self._serial_factory = serial_factory
        self._open_errors = open_errors
        try:
            self._port: Any = self._open_port()
        except open_errors as exc:
            raise DeviceNotFound(
                f"GNSS {self.name}: cannot open {o.port} ({exc}); check the receiver is "
                "connected and powered, the port name (`ls /dev/serial* /dev/ttyACM* "
                "/dev/ttyUSB*`), `enable_uart=1` for the CM4 UART, and that this user is in "
                "the 'dialout' group"
            ) from exc
        self._parser = NmeaParser(o.nmea)
        self._decoder = NmeaFixDecoder(o.nmea)
        self._fixes: deque[GnssFix] = deque(maxlen=o.max_fixes)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._error: BaseException | None = None  # the port failed and nothing came since
        self._stats = {"port_errors": 0, "reopens": 0, "decode_errors": 0}
        self._thread = threading.Thread(target=self._run, name=f"gnss {o.port}", daemon=True)
        self._thread.start()

    def _open_port(self) -> Any:
        o = self.options
        return self._serial_factory(o.port, baudrate=o.baudrate, timeout=o.read_timeout_s)

    def _run(self) -> None:
        """The reader thread: read, decode, and reopen the port when it fails (module doc)."""
        backoff_s = self.options.reopen_s
        while not self._stop.is_set():
            if self._port is None:
                if self._stop.wait(backoff_s):
                    return
                backoff_s = min(2.0 * backoff_s, self.options.max_reopen_s)
                self._reopen()
                continue
            try:
                waiting = int(getattr(self._port, "in_waiting", 0) or 0)
                data = self._port.read(max(1, waiting))
            except Exception as exc:  # pyserial raises SerialException, OSError, TypeError
                if not self._stop.is_set():
                    self._port_failed(exc)
                continue
            if data:
                backoff_s = self.options.reopen_s
                self._take(data)

    def _take(self, data: bytes) -> None:
        """Bytes through the parser and decoder; a decoder exception is counted, not fatal."""
        with self._lock:
            self._error = None
            try:
                fixes = self._decoder.add_all(self._parser.feed(data))
            except Exception as exc:  # a decoder bug must not stop the receiver
                self._stats["decode_errors"] += 1
                self._parser.drop_partial()
                log.warning("%s: decoding failed, bytes dropped: %r", self.name, exc)
                return
            self._fixes.extend(fixes)

    def _port_failed(self, exc: BaseException) -> None:
        """Close the failed port (best effort); the reader reopens it."""
        log.error(
            "%s: reading failed (%s); reopening in %g s", self.name, exc, self.options.reopen_s
        )
        with self._lock:
            self._error = exc
            self._stats["port_errors"] += 1
            self._parser.drop_partial()
        port, self._port = self._port, None
        try:
            port.close()
        except Exception as close_exc:  # the port is gone already
            log.debug("%s: closing the failed port: %s", self.name, close_exc)

    def _reopen(self) -> None:
        try:
            port = self._open_port()
        except self._open_errors as exc:
            log.debug("%s: reopening failed: %s", self.name, exc)
            with self._lock:
                self._error = exc
            return
        if self._stop.is_set():
            port.close()
            return
        self._port = port
        with self._lock:
            self._stats["reopens"] += 1
        log.info("%s: port reopened", self.name)

    def read(self) -> list[GnssFix]:
        """Fixes decoded since the last call, oldest first. Raises `HalError` while the port
        has failed and no data came since (unplugged receiver: it is being reopened), or when
        the reader thread has stopped."""
        with self._lock:
            out = list(self._fixes)
            self._fixes.clear()
            error = self._error
        if out:
            return out
        if error is not None:
            raise HalError(
                f"GNSS {self.name}: the serial port failed ({error}); reopening every "
                f"{self.options.reopen_s:g}..{self.options.max_reopen_s:g} s: check the cable "
                "and the receiver's power"
            ) from error
        if not self._thread.is_alive() and not self._stop.is_set():
            raise HalError(f"GNSS {self.name}: the reader stopped; close and reopen the backend")
        return out

    @property
    def counts(self) -> dict[str, int]:
        """Parser and decoder counters (sentences, bad checksums, malformed, fixes, ...) and
        the port's (``port_errors``, ``reopens``, ``decode_errors``)."""
        with self._lock:
            merged = dict(vars(self._parser.counts))
            for key, value in vars(self._decoder.counts).items():
                merged[f"decoder_{key}" if key in merged else key] = value
            merged.update(self._stats)
        return merged

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=max(1.0, 5 * self.options.read_timeout_s))
        port, self._port = self._port, None
        if port is not None:
            port.close()

"""Named limits on the devices' telemetry, evaluated on every sample, with alarm states kept
as flight-control tools (Yamcs, Open MCT) keep them and acknowledged as ISA-18.2 has it:

- a breach makes an alarm active and unacknowledged; an escalation (warn -> alarm) makes it
  unacknowledged again, a de-escalation keeps the acknowledgement;
- an acknowledged alarm stays shown until its value is back to normal;
- an alarm back to normal but never acknowledged stays shown ("cleared, unacknowledged")
  until someone acknowledges it, so a short excursion is not missed.

Numeric limits breach strictly past a threshold and, with a deadband, clear only once the
value is back past it by more than the deadband, so a value hovering at a threshold does not
chatter. The limits come from TOML (`load_limits`; the defaults ship as limits.toml). Pure
logic: the bridge feeds `AlarmBoard.evaluate` and draws the `Transition`s and `rows`.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from enum import IntEnum
from pathlib import Path
from typing import Any, Literal

DEFAULT_LIMITS = Path(__file__).with_name("limits.toml")
LIMIT_KEYS = ("quantity", "above", "below", "states", "deadband", "description", "unit",
              "enabled")  # fmt: skip
LEVEL_KEYS = ("warn", "alarm")
Kind = Literal["above", "below", "states"]
KINDS: tuple[Kind, ...] = ("above", "below", "states")
Value = float | str


class LimitsError(ValueError):
    """A limits file that cannot be used; the message names the file, the limit and the fix."""


class Severity(IntEnum):
    NORMAL = 0
    WARN = 1
    ALARM = 2

    def __str__(self) -> str:
        return self.name.lower()

    def __format__(self, spec: str) -> str:
        return format(str(self), spec)


@dataclass(frozen=True)
class Limit:
    """One named limit on one quantity: numeric (``above`` / ``below`` thresholds, either of
    which may be None) or categorical (``states``: the values that warn or alarm)."""

    name: str
    quantity: str
    kind: Kind
    warn: float | None = None
    alarm: float | None = None
    warn_states: frozenset[str] = frozenset()
    alarm_states: frozenset[str] = frozenset()
    deadband: float = 0.0
    description: str = ""
    unit: str = ""

    def classify(self, value: Value, held: Severity = Severity.NORMAL) -> Severity | None:
        """The severity of ``value`` given the one ``held`` now (for the deadband); None for a
        value of the wrong kind (text on a numeric limit), which changes nothing."""
        if self.kind == "states":
            state = str(value).strip().lower()
            if state in self.alarm_states:
                return Severity.ALARM
            return Severity.WARN if state in self.warn_states else Severity.NORMAL
        if isinstance(value, str):
            return None
        for severity, threshold in ((Severity.ALARM, self.alarm), (Severity.WARN, self.warn)):
            if threshold is not None and self._past(value, threshold, held >= severity):
                return severity
        return Severity.NORMAL

    def _past(self, x: float, threshold: float, held: bool) -> bool:
        # Entering needs strictly past the threshold; a held level lasts to the deadband.
        if self.kind == "above":
            return x >= threshold - self.deadband if held else x > threshold
        return x <= threshold + self.deadband if held else x < threshold

    def threshold(self, severity: Severity) -> float | None:
        return self.alarm if severity == Severity.ALARM else self.warn


# ---------------------------------------------------------------------------------------------
# Loading


def load_limits(path: Path | None = None) -> list[Limit]:
    """The shipped default limits, with the user file at ``path`` (if any) merged over them by
    name: a table replaces the default of that name, ``enabled = false`` removes it."""
    limits = {lim.name: lim for lim in _parse_file(DEFAULT_LIMITS)}
    if path is None:
        return list(limits.values())
    for name, table in _limit_tables(_read_toml(Path(path)), Path(path)).items():
        enabled = table.get("enabled", True)
        if not isinstance(enabled, bool):
            raise _error(path, name, f"enabled = {enabled!r}", "write enabled = true or false")
        if enabled:
            limits[name] = _parse_limit(name, table, Path(path))
        elif limits.pop(name, None) is None:
            raise _error(path, name, "disabled, but there is no default limit of that name",
                         f"the defaults are {', '.join(sorted(limits))}")  # fmt: skip
    return list(limits.values())


def _parse_file(path: Path) -> list[Limit]:
    tables = _limit_tables(_read_toml(path), path)
    return [_parse_limit(name, table, path) for name, table in tables.items()]


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except OSError as exc:
        raise LimitsError(f"{path}: cannot read the limits file ({exc}): check the path") from exc
    except tomllib.TOMLDecodeError as exc:  # its message gives the line and column
        raise LimitsError(f"{path}: not valid TOML: {exc}; fix the syntax there") from exc


def _limit_tables(doc: Mapping[str, Any], path: Path) -> dict[str, Mapping[str, Any]]:
    extra = sorted(set(doc) - {"limits"})
    if extra:
        raise LimitsError(f"{path}: unknown top-level key {extra[0]!r}: every limit is a "
                          f"table [limits.NAME]")  # fmt: skip
    tables = doc.get("limits", {})
    if not isinstance(tables, dict):
        raise LimitsError(f"{path}: 'limits' is not a table: write [limits.NAME] tables")
    for name, table in tables.items():
        if not isinstance(table, dict):
            raise _error(path, name, "is not a table", f"write it as [limits.{name}]")
    return tables


def _parse_limit(name: str, table: Mapping[str, Any], path: Path) -> Limit:
    """One ``[limits.NAME]`` table, checked."""
    unknown = sorted(set(table) - set(LIMIT_KEYS))
    if unknown:
        raise _error(path, name, f"unknown key {unknown[0]!r}", f"the keys are "
                     f"{', '.join(LIMIT_KEYS)}")  # fmt: skip
    quantity = table.get("quantity")
    if not isinstance(quantity, str) or not quantity.strip():
        raise _error(path, name, "no quantity", 'add quantity = "..." (what the bridge feeds)')
    kinds = [k for k in KINDS if k in table]
    if len(kinds) != 1:
        got = " and ".join(kinds) if kinds else "none"
        raise _error(path, name, f"needs exactly one of above, below, states (got {got})",
                     "keep one of them")  # fmt: skip
    kind = kinds[0]
    text = {k: table.get(k, "") for k in ("description", "unit")}
    for key, value in text.items():
        if not isinstance(value, str):
            raise _error(path, name, f"{key} = {value!r} is not a string", "quote it")
    if kind == "states":
        if "deadband" in table:
            raise _error(path, name, "a deadband on a categorical limit",
                         "remove it: a deadband is for numeric limits only")  # fmt: skip
        warn_states, alarm_states = _states(name, table["states"], path)
        return Limit(name, quantity, kind, warn_states=warn_states, alarm_states=alarm_states,
                     description=text["description"], unit=text["unit"])  # fmt: skip
    warn, alarm = _thresholds(name, kind, table[kind], path)
    deadband = _number(name, "deadband", table.get("deadband", 0.0), path)
    if deadband < 0:
        raise _error(path, name, f"deadband {deadband} is negative", "make it 0 or more")
    return Limit(name, quantity, kind, warn=warn, alarm=alarm, deadband=deadband,
                 description=text["description"], unit=text["unit"])  # fmt: skip


def _levels(name: str, key: str, sub: Any, path: Path) -> Mapping[str, Any]:
    """The ``{warn = ..., alarm = ...}`` table of ``key``, with at least one of them."""
    if not isinstance(sub, dict):
        raise _error(path, name, f"{key} is not a table", f"write {key} = {{ warn = ..., "
                     "alarm = ... }")  # fmt: skip
    unknown = sorted(set(sub) - set(LEVEL_KEYS))
    if unknown:
        raise _error(path, name, f"unknown key {unknown[0]!r} in {key}", "use warn and alarm")
    if not sub:
        raise _error(path, name, f"{key} is empty", "give it a warn or an alarm level (or both)")
    return sub


def _thresholds(name: str, kind: Kind, sub: Any, path: Path) -> tuple[float | None, float | None]:
    levels = _levels(name, kind, sub, path)
    warn, alarm = (_number(name, f"{kind}.{k}", levels[k], path) if k in levels else None
                   for k in LEVEL_KEYS)  # fmt: skip
    if warn is not None and alarm is not None:
        if kind == "above" and warn > alarm:
            raise _error(path, name, f"above: warn {warn} is past alarm {alarm}",
                         "for `above` warn must be <= alarm")  # fmt: skip
        if kind == "below" and warn < alarm:
            raise _error(path, name, f"below: warn {warn} is past alarm {alarm}",
                         "for `below` warn must be >= alarm")  # fmt: skip
    return warn, alarm


def _states(name: str, sub: Any, path: Path) -> tuple[frozenset[str], frozenset[str]]:
    levels = _levels(name, "states", sub, path)
    out: dict[str, frozenset[str]] = {}
    for key in LEVEL_KEYS:
        values = levels.get(key, [])
        if not isinstance(values, list) or not all(isinstance(v, str) for v in values):
            raise _error(path, name, f"states.{key} = {values!r}",
                         f'write a list of strings: {key} = ["..."]')  # fmt: skip
        out[key] = frozenset(v.strip().lower() for v in values)
    if not out["warn"] and not out["alarm"]:
        raise _error(path, name, "states lists no state", "name a state to warn or alarm on")
    both = sorted(out["warn"] & out["alarm"])
    if both:
        raise _error(path, name, f"state {both[0]!r} both warns and alarms", "keep it in one")
    return out["warn"], out["alarm"]


def _number(name: str, key: str, value: Any, path: Path) -> float:
    # bool is an int to Python, but `warn = true` is a mistake, not 1.0.
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _error(path, name, f"{key} = {value!r} is not a finite number",
                     "write a number, e.g. 1.5")  # fmt: skip
    return float(value)


def _error(path: Path | str, name: str, what: str, fix: str) -> LimitsError:
    return LimitsError(f"{path}: limit {name!r}: {what}: {fix}")


# ---------------------------------------------------------------------------------------------
# The board


@dataclass
class Transition:
    """One change of one alarm (a severity change or an acknowledgement), for the bridge to
    log as an event; ``level`` is a Rerun TextLog level."""

    device: str
    limit: str
    t_s: float
    severity: Severity
    previous: Severity
    acknowledged: bool
    value: Value
    text: str
    level: str


@dataclass
class AlarmRow:
    """One line of the status table: an active alarm, or a cleared one not yet acknowledged."""

    device: str
    limit: str
    severity: Severity
    acknowledged: bool
    cleared: bool
    value: Value
    unit: str
    since_t_s: float
    description: str

    @property
    def state(self) -> str:
        if self.cleared:
            return "cleared, unacknowledged"
        name = self.severity.name
        return f"{name} (acknowledged)" if self.acknowledged else name


@dataclass
class _Alarm:
    severity: Severity
    acknowledged: bool
    value: Value
    since_t_s: float


class AlarmBoard:
    """The alarm state of every (device, limit); see the module doc for the rules. Only the
    alarms shown are kept: a (device, limit) back to normal and acknowledged is forgotten."""

    def __init__(self, limits: list[Limit]) -> None:
        self.limits = list(limits)
        self._by_quantity: dict[str, list[Limit]] = {}
        self._by_name: dict[str, Limit] = {}
        self._alarms: dict[tuple[str, str], _Alarm] = {}
        self._devices: set[str] = set()
        for lim in self.limits:
            if lim.name in self._by_name:
                raise LimitsError(f"two limits named {lim.name!r}: give each a unique name")
            self._by_name[lim.name] = lim
            self._by_quantity.setdefault(lim.quantity, []).append(lim)

    def evaluate(self, device: str, quantity: str, value: Value | None,
                 t_s: float) -> list[Transition]:  # fmt: skip
        """Check ``value`` against every limit on ``quantity``; the changes it makes. None or
        NaN (no value now) changes nothing; repeating a value changes nothing."""
        self._devices.add(device)
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return []
        value = value if isinstance(value, str) else float(value)
        out = []
        for lim in self._by_quantity.get(quantity, []):
            key = (device, lim.name)
            alarm = self._alarms.get(key)
            held = alarm.severity if alarm else Severity.NORMAL
            severity = lim.classify(value, held)
            if severity is None:
                continue
            if alarm is None:
                if severity == Severity.NORMAL:
                    continue
                alarm = self._alarms[key] = _Alarm(Severity.NORMAL, True, value, t_s)
            alarm.value = value
            if severity != held:
                out.append(self._change(device, lim, alarm, severity, t_s))
        return out

    def _change(self, device: str, lim: Limit, alarm: _Alarm, severity: Severity,
                t_s: float) -> Transition:  # fmt: skip
        previous = alarm.severity
        if severity > previous:  # a breach or an escalation needs a (new) acknowledgement
            alarm.acknowledged = False
        alarm.severity, alarm.since_t_s = severity, t_s
        if severity == Severity.NORMAL and alarm.acknowledged:
            del self._alarms[(device, lim.name)]
        if severity == Severity.NORMAL:
            text = f"{device} {lim.name} back to normal: {lim.quantity} {_fmt(alarm.value)}"
        else:
            text = f"{device} {lim.name} {severity.name}: {_breach(lim, alarm.value, severity)}"
        text += f" ({lim.description})" if lim.description else ""
        if severity == Severity.NORMAL and not alarm.acknowledged:
            text += "; cleared, unacknowledged"
        level = {Severity.WARN: "WARN", Severity.ALARM: "ERROR"}.get(severity, "INFO")
        return Transition(device, lim.name, t_s, severity, previous, alarm.acknowledged,
                          alarm.value, text, level)  # fmt: skip

    def acknowledge(self, t_s: float, *, device: str | None = None, limit: str | None = None,
                    by: str = "operator") -> list[Transition]:  # fmt: skip
        """Acknowledge the unacknowledged alarms of ``device`` and ``limit`` (None: all); a
        cleared one then leaves the table. One INFO Transition per alarm acknowledged."""
        out = []
        for (dev, name), alarm in sorted(self._alarms.items()):
            if alarm.acknowledged or device not in (None, dev) or limit not in (None, name):
                continue
            alarm.acknowledged = True
            what = "cleared alarm" if alarm.severity == Severity.NORMAL else alarm.severity.name
            if alarm.severity == Severity.NORMAL:
                del self._alarms[(dev, name)]
            out.append(Transition(dev, name, t_s, alarm.severity, alarm.severity, True,
                                  alarm.value, f"{dev} {name} {what} acknowledged by {by}",
                                  "INFO"))  # fmt: skip
        return out

    def rows(self) -> list[AlarmRow]:
        """What the status table shows, worst first, then by device and limit."""
        rows = [AlarmRow(dev, name, a.severity, a.acknowledged, a.severity == Severity.NORMAL,
                         a.value, self._by_name[name].unit, a.since_t_s,
                         self._by_name[name].description)
                for (dev, name), a in self._alarms.items()]  # fmt: skip
        return sorted(rows, key=lambda r: (-r.severity, r.device, r.limit))

    def table_markdown(self) -> str:
        """The status table in markdown: device | limit | state | value | since | ack."""
        lines = ["| device | limit | state | value | since | ack |",
                 "| --- | --- | --- | --- | --- | --- |"]  # fmt: skip
        for r in self.rows():
            value = f"{_fmt(r.value)} {r.unit}".strip()
            cells = [r.device, r.limit, r.state, value, _utc(r.since_t_s),
                     "yes" if r.acknowledged else "no"]  # fmt: skip
            lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        if len(lines) == 2:
            lines.append("| all | - | normal | - | - | - |")
        return "\n".join(lines)

    def device_summary(self) -> dict[str, Severity]:
        """The worst active severity of every device seen (NORMAL if none)."""
        worst = dict.fromkeys(sorted(self._devices), Severity.NORMAL)
        for (dev, _name), alarm in self._alarms.items():
            worst[dev] = max(worst[dev], alarm.severity)
        return worst

    @property
    def active(self) -> int:
        """How many alarms are showing: active, or cleared but not acknowledged."""
        return len(self._alarms)


def _breach(lim: Limit, value: Value, severity: Severity) -> str:
    """'battery_fraction 0.08 below 0.10' / 'integrity_status fault'."""
    threshold = lim.threshold(severity)
    if lim.kind == "states" or threshold is None:
        return f"{lim.quantity} {_fmt(value)}"
    return f"{lim.quantity} {_fmt(value)} {lim.kind} {_fmt(threshold)} {lim.unit}".rstrip()


def _fmt(value: Value) -> str:
    # Two decimals for fractions, fewer as values grow: 0.08, 75.5, 312.
    if isinstance(value, str) or not math.isfinite(value):
        return str(value)
    digits = 2 if abs(value) < 10 else 1 if abs(value) < 100 else 0
    return f"{value:.{digits}f}"


def _utc(t_s: float) -> str:
    return datetime.fromtimestamp(t_s, UTC).strftime("%Y-%m-%dT%H:%M:%SZ")

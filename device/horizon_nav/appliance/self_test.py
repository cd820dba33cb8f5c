"""Self-tests of the device's backends: at open (`require_self_test`, the factory's IMU check)
and on demand (`run_self_tests`, behind ``horizon-nav device --self-test``).

Of the `hal.base` Protocols only `Imu` has a ``self_test``; a camera, GNSS or button backend
that has a ``self_test() -> SelfTestResult`` method is run too, the others are opened (an open
that fails is a failed check: no chip, no port, no permission) and closed. A report is one
`CheckRow` per check: the open, the self-test's verdict (its reason when it failed), and each
measured value beside the limits it was judged against (`SelfTestResult.limits`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from horizon_nav.appliance.hal.base import HalError, Imu, SelfTestFailed, SelfTestResult

log = logging.getLogger(__name__)

Limits = tuple[float | None, float | None]


@dataclass(frozen=True)
class CheckRow:
    """One check of one device: ``device`` kind ("imu", "camera", ...), ``backend``, ``check``
    ("open", "self-test" or a measured value's name), ``ok`` (None: informational, no limit),
    ``value`` measured, ``low`` / ``high`` its limits (None: unbounded), ``detail`` (why it
    failed and what to do, or a note)."""

    device: str
    backend: str
    check: str
    ok: bool | None
    value: float | None = None
    low: float | None = None
    high: float | None = None
    detail: str = ""


@dataclass(frozen=True)
class DeviceOpener:
    """How to open one device for the self-test: ``kind``, the configured ``backend`` (named
    even when the open fails), ``open`` (returns the device, or None when none is configured)."""

    kind: str
    backend: str
    open: Callable[[], Any]


@dataclass(frozen=True)
class SelfTestReport:
    """The rows of every device checked; ``ok`` when no row failed."""

    rows: tuple[CheckRow, ...]

    @property
    def ok(self) -> bool:
        return all(r.ok is not False for r in self.rows)

    @property
    def failed(self) -> tuple[CheckRow, ...]:
        return tuple(r for r in self.rows if r.ok is False)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict: ``ok``, ``rows`` (each `CheckRow`'s fields; NaN as None)."""
        rows = []
        for r in self.rows:
            d = asdict(r)
            if d["value"] is not None and not math.isfinite(d["value"]):
                d["value"] = None
            rows.append(d)
        return {"ok": self.ok, "rows": rows}

    def table(self) -> str:
        """A fixed-width table (device, backend, check, result, measured, limits, detail) and
        a last line saying whether everything passed."""
        head = ("device", "backend", "check", "result", "measured", "limits", "detail")
        body = [
            (r.device, r.backend, r.check, _verdict(r.ok), _number(r.value),
             _limits_text(r.low, r.high), r.detail)
            for r in self.rows
        ]  # fmt: skip
        widths = [max(len(row[i]) for row in (head, *body)) for i in range(len(head) - 1)]
        lines = [
            "  ".join(c.ljust(w) for c, w in zip(row[:-1], widths, strict=True)) + "  " + row[-1]
            for row in (head, *body)
        ]
        n_failed = len(self.failed)
        lines.append("all checks passed" if self.ok else f"{n_failed} check(s) FAILED")
        return "\n".join(line.rstrip() for line in lines)


def _verdict(ok: bool | None) -> str:
    return "-" if ok is None else ("pass" if ok else "FAIL")


def _number(value: float | None) -> str:
    return "" if value is None else f"{value:.4g}"


def _limits_text(low: float | None, high: float | None) -> str:
    if low is not None and high is not None:
        return f"{low:g} .. {high:g}"
    if low is not None:
        return f">= {low:g}"
    if high is not None:
        return f"<= {high:g}"
    return ""


def within(value: float, limits: Limits) -> bool:
    """``value`` inside ``limits`` (inclusive; None: unbounded; NaN is never inside)."""
    low, high = limits
    if not math.isfinite(value):
        return False
    return (low is None or value >= low) and (high is None or value <= high)


def result_rows(kind: str, backend: str, result: SelfTestResult) -> list[CheckRow]:
    """The verdict row, then one row per measured value (judged when it has limits)."""
    rows = [CheckRow(kind, backend, "self-test", result.ok, detail=result.reason or "")]
    for name, value in result.details.items():
        lim = result.limits.get(name)
        if lim is None:
            rows.append(CheckRow(kind, backend, name, None, float(value)))
        else:
            ok = within(float(value), lim)
            rows.append(CheckRow(kind, backend, name, ok, float(value), lim[0], lim[1]))
    return rows


def _backend_name(device: Any, configured: str) -> str:
    return str(getattr(device, "name", None) or configured)


def _close(kind: str, device: Any) -> None:
    try:
        device.close()
    except (HalError, OSError) as exc:  # the check's result stands; closing is best effort
        log.warning("%s: close after the self-test failed: %s", kind, exc)


def check_device(opener: DeviceOpener) -> list[CheckRow]:
    """Open one device, run its self-test if it has one, close it; every outcome a row."""
    kind = opener.kind
    try:
        device = opener.open()
    except (HalError, ValueError, OSError) as exc:
        return [CheckRow(kind, opener.backend, "open", False, detail=str(exc))]
    if device is None:
        return [CheckRow(kind, opener.backend, "open", None, detail="not configured")]
    backend = _backend_name(device, opener.backend)
    rows = [CheckRow(kind, backend, "open", True)]
    try:
        test = getattr(device, "self_test", None)
        if not callable(test):
            rows.append(CheckRow(kind, backend, "self-test", None, detail="none (opened only)"))
            return rows
        try:
            result = test()
        except (HalError, OSError) as exc:
            rows.append(CheckRow(kind, backend, "self-test", False, detail=str(exc)))
            return rows
        return rows + result_rows(kind, backend, result)
    finally:
        _close(kind, device)


def run_self_tests(openers: Sequence[DeviceOpener]) -> SelfTestReport:
    """`check_device` for each opener in turn (one device open at a time)."""
    rows: list[CheckRow] = []
    for opener in openers:
        rows += check_device(opener)
    return SelfTestReport(tuple(rows))


def require_self_test(imu: Imu) -> SelfTestResult:
    """The IMU's self-test at open: its result when it passes; when it fails (or raises),
    the IMU is closed and `SelfTestFailed` (a `HalError`) says what failed and what to do."""
    name = getattr(imu, "name", type(imu).__name__)
    try:
        result = imu.self_test()
    except BaseException:
        _close("imu", imu)
        raise
    if not result.ok:
        _close("imu", imu)
        raise SelfTestFailed(
            f"IMU {name}: the self-test at start failed: {result.reason}. Keep the device still "
            "while the service starts and restart it; if it fails again, `horizon-nav device "
            "--self-test` repeats the test and prints each measured value against its limit"
        )
    log.info("IMU %s: self-test passed", name)
    return result

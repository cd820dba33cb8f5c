"""The IMU inside a Luxonis OAK camera (BMI270 or BNO086), through depthai 3.x.

NOT TESTED ON HARDWARE: no OAK is attached to the machines this was written and tested on.
It is written against the installed depthai 3.12 API as inspected there (``dai.Device.
getAllAvailableDevices``, ``dai.Device(DeviceInfo)``, ``Device.getConnectedIMU``,
``dai.Pipeline(device)``, ``pipeline.create(dai.node.IMU)``, ``IMU.enableIMUSensor([...],
rate)``, ``IMU.setBatchReportThreshold`` / ``setMaxBatchReports``, ``IMU.out.
createOutputQueue(maxSize, blocking)``, ``pipeline.start()``, ``MessageQueue.tryGetAll()`` ->
``IMUData.packets`` -> ``IMUPacket.gyroscope`` / ``acceleroMeter`` with ``x, y, z``,
``sequence`` and ``timestamp`` (``dai.Timestamp``: ``sec``, ``nsec``)). What runs here: with no
device attached, `open_depthai_imu` raises `DeviceNotFound` at once, and the sample pairing
(`pair_accel_to_gyro`) is exercised by the tests on made-up reports.

Units: depthai reports the gyroscope in rad/s and the accelerometer in m/s^2 (the RAW sensors
are the ones the BMI270 supports; calibrated ones exist on the BNO086), in the IMU chip's axes
(``R_imu_from_cam`` comes from the OAK's calibration, not from here).

Times: a report's ``timestamp`` is depthai's host-synchronised clock, ``dai::Clock::now()``,
which is ``std::chrono::steady_clock`` = ``CLOCK_MONOTONIC`` on Linux (checked: it equals
``time.monotonic()``); the device's own clock is aligned to it by depthai's timesync. UTC is
that plus the offset between ``now_ns()`` and the monotonic clock, measured at each read
between two monotonic readings. Accelerometer samples are interpolated (linearly, per axis) to
the gyroscope's times; a gap in the gyroscope's sequence numbers is a `Dropout` (marked, or
raised with ``on_dropout="raise"``).
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from horizon_nav.appliance.hal.base import DeviceNotFound, HalError, SelfTestResult
from horizon_nav.appliance.hal.imu_icm42688 import Dropout, ImuDropout, samples_from_rows
from horizon_nav.core.imu.samples import ImuSamples

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
SEQ_WRAP = 1 << 32


@dataclass(frozen=True)
class DepthaiImuOptions:
    """``device_id`` ("": the first OAK found; else its device id or name); ``rate_hz`` (200:
    asked of both sensors; the chip picks its nearest rate); ``sensors`` ("raw": the
    ``*_RAW`` reports every OAK IMU supports; "calibrated": the BNO086's calibrated ones);
    ``batch_report_threshold`` (5) and ``max_batch_reports`` (20): reports per message;
    ``queue_size`` (64 messages, non-blocking: the oldest are dropped when the host lags);
    ``on_dropout`` ("mark" or "raise"); ``self_test_s`` (1.0)."""

    device_id: str = ""
    rate_hz: float = 200.0
    sensors: Literal["raw", "calibrated"] = "raw"
    batch_report_threshold: int = 5
    max_batch_reports: int = 20
    queue_size: int = 64
    on_dropout: Literal["mark", "raise"] = "mark"
    self_test_s: float = 1.0


def pair_accel_to_gyro(
    gyro_t_ns: I64, gyro_rad_s: F64, accel_t_ns: I64, accel_m_s2: F64
) -> tuple[I64, F64, F64]:
    """Samples at the gyro times (N,) with the accelerometer (M, 3) linearly interpolated per
    axis (held at the ends); accelerometer rows must be time-ordered. Returns t_ns (N,), gyro
    (N, 3), accel (N, 3)."""
    if len(accel_t_ns) == 0:
        raise ValueError("no accelerometer reports to pair with the gyro")
    ta = np.asarray(accel_t_ns, dtype=np.float64)
    tg = np.asarray(gyro_t_ns, dtype=np.float64)
    acc = np.stack([np.interp(tg, ta, accel_m_s2[:, i]) for i in range(3)], axis=1)
    return np.asarray(gyro_t_ns, dtype=np.int64), np.asarray(gyro_rad_s, dtype=np.float64), acc


def _ts_ns(ts: Any) -> int:
    """A ``dai.Timestamp`` (sec, nsec) in ns."""
    return int(ts.sec) * 1_000_000_000 + int(ts.nsec)


class DepthaiImu:
    """An `Imu` on a running depthai pipeline (made by `open_depthai_imu`, which owns the
    device; ``close`` stops the pipeline and closes the device)."""

    name = "depthai"

    def __init__(
        self,
        *,
        device: Any,
        pipeline: Any,
        queue: Any,
        options: DepthaiImuOptions,
        imu_type: str,
        now_ns: Callable[[], int] = time.time_ns,
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
        sleep_s: Callable[[float], None] = time.sleep,
    ) -> None:
        self.options = options
        self.rate_hz = float(options.rate_hz)
        self.imu_type = imu_type
        self._device = device
        self._pipeline = pipeline
        self._queue = queue
        self._now_ns = now_ns
        self._monotonic_ns = monotonic_ns
        self._sleep = sleep_s
        self._last_accel: tuple[int, F64] | None = None
        self._last_seq: int | None = None
        self._last_t_ns: int | None = None
        self._pending: list[tuple[I64, F64, F64]] = []
        self.dropouts: deque[Dropout] = deque(maxlen=1000)
        self.reports = 0

    @property
    def _where(self) -> str:
        return f"OAK IMU ({self.imu_type})"

    def _utc_offset_ns(self) -> int:
        m0 = self._monotonic_ns()
        u = self._now_ns()
        m1 = self._monotonic_ns()
        return u - (m0 + m1) // 2

    def _drain(self) -> None:
        if self._queue is None:
            raise HalError(f"{self._where} is closed; open a new one")
        try:
            messages = self._queue.tryGetAll()
        except Exception as exc:  # depthai raises RuntimeError / QueueException on a lost device
            raise HalError(
                f"{self._where}: reading the IMU queue failed ({exc}); the OAK was unplugged or "
                "crashed: check the USB cable and `dmesg`, then reopen"
            ) from exc
        offset = self._utc_offset_ns()
        g_t: list[int] = []
        g_v: list[tuple[float, float, float]] = []
        a_t: list[int] = []
        a_v: list[tuple[float, float, float]] = []
        gaps: list[tuple[int, int]] = []  # (index in the gyro rows, reports lost)
        for msg in messages:
            for packet in getattr(msg, "packets", []):
                g = packet.gyroscope
                a = packet.acceleroMeter
                seq = int(g.sequence)
                if self._last_seq is not None:
                    step = (seq - self._last_seq) % SEQ_WRAP
                    if step == 0 or step > SEQ_WRAP // 2:
                        continue  # a repeat
                    if step > 1:
                        gaps.append((len(g_t), step - 1))
                self._last_seq = seq
                g_t.append(_ts_ns(g.timestamp) + offset)
                g_v.append((float(g.x), float(g.y), float(g.z)))
                a_t.append(_ts_ns(a.timestamp) + offset)
                a_v.append((float(a.x), float(a.y), float(a.z)))
                self.reports += 1
        if not g_t:
            return
        accel_t = np.asarray(a_t, dtype=np.int64)
        accel = np.asarray(a_v, dtype=np.float64)
        order = np.argsort(accel_t, kind="stable")
        accel_t, accel = accel_t[order], accel[order]
        if self._last_accel is not None:
            accel_t = np.concatenate([[self._last_accel[0]], accel_t])
            accel = np.vstack([self._last_accel[1], accel])
        self._last_accel = (int(accel_t[-1]), accel[-1].copy())
        t, gyro, acc = pair_accel_to_gyro(
            np.asarray(g_t, dtype=np.int64), np.asarray(g_v, dtype=np.float64), accel_t, accel
        )
        keep = np.ones(len(t), dtype=bool)
        last = self._last_t_ns
        for i in range(len(t)):  # drop anything not after the previous sample
            if last is not None and t[i] <= last:
                keep[i] = False
            else:
                last = int(t[i])
        self._pending.append((t[keep], gyro[keep], acc[keep]))
        if last is not None:
            self._last_t_ns = last
        found = [
            Dropout(
                start_ns=int(t[i - 1]) if i > 0 else int(t[i]),
                end_ns=int(t[i]),
                lost_samples=lost,
                reason=f"{lost} gyro reports missing from depthai (the host queue of "
                f"{self.options.queue_size} overflowed? read more often)",
            )
            for i, lost in gaps
        ]
        if found:
            self.dropouts.extend(found)
            msg_text = "IMU dropout: " + "; ".join(d.reason for d in found)
            log.warning("%s: %s", self._where, msg_text)
            if self.options.on_dropout == "raise":
                raise ImuDropout(msg_text, dropouts=found, samples=self._take())

    def _take(self) -> ImuSamples | None:
        pending, self._pending = self._pending, []
        pending = [p for p in pending if len(p[0])]
        if not pending:
            return None
        return samples_from_rows(
            np.concatenate([p[0] for p in pending]),
            np.concatenate([p[1] for p in pending]),
            np.concatenate([p[2] for p in pending]),
        )

    def read(self) -> ImuSamples | None:
        self._drain()
        return self._take()

    def self_test(self) -> SelfTestResult:
        """depthai exposes no chip self-test: checks that reports arrive at >= 50 % of
        ``rate_hz`` for ``self_test_s`` with finite values (samples stay for the next read)."""
        n0 = self.reports
        t0 = self._monotonic_ns()
        self._sleep(self.options.self_test_s)
        self._drain()
        elapsed_s = max((self._monotonic_ns() - t0) * 1e-9, 1e-3)
        rate = (self.reports - n0) / elapsed_s
        details = {"rate_hz": rate, "reports": float(self.reports - n0)}
        if self._pending and len(self._pending[-1][2]):
            details["accel_norm_m_s2"] = float(np.linalg.norm(self._pending[-1][2][-1]))
        if rate < 0.5 * self.rate_hz:
            return SelfTestResult(
                ok=False,
                details=details,
                reason=f"{rate:.0f} IMU reports/s, asked for {self.rate_hz:g}: check the OAK's "
                "USB link (USB2 cables drop rates) and the IMU firmware version",
            )
        return SelfTestResult(ok=True, details=details, reason="no chip self-test via depthai")

    def close(self) -> None:
        """Stops the pipeline and closes the device; a second call does nothing."""
        if self._queue is None:
            return
        self._queue = None
        for what, fn in (("pipeline", self._pipeline.stop), ("device", self._device.close)):
            try:
                fn()
            except Exception as exc:  # closing a device that is gone
                log.debug("%s: stopping the %s: %s", self._where, what, exc)


def open_depthai_imu(
    options: DepthaiImuOptions = DepthaiImuOptions(),
    *,
    now_ns: Callable[[], int] = time.time_ns,
    sleep_s: Callable[[float], None] = time.sleep,
) -> DepthaiImu:
    """Find the OAK, build a pipeline with only the IMU node, start it."""
    try:
        import depthai as dai
    except ImportError as exc:
        raise HalError(
            "depthai is not installed: install horizon-nav with its dependencies"
        ) from exc
    infos = list(dai.Device.getAllAvailableDevices())
    if options.device_id:
        infos = [i for i in infos if options.device_id in (i.getDeviceId(), getattr(i, "name", ""))]
    if not infos:
        which = f" with id or name {options.device_id!r}" if options.device_id else ""
        raise DeviceNotFound(
            f"no Luxonis OAK device{which} found by depthai {dai.__version__}: plug it in, check "
            "`lsusb` for 03e7 (Intel Movidius), the udev rule for 03e7 and that no other process "
            "holds the device"
        )
    info = infos[0]
    try:
        device = dai.Device(info)
    except RuntimeError as exc:
        raise DeviceNotFound(
            f"the OAK {info.getDeviceId()} was found but would not connect ({exc}): replug it, "
            "use a USB3 port and cable, and check its power"
        ) from exc
    try:
        imu_type = str(device.getConnectedIMU())
        if not imu_type or imu_type.upper() == "NONE":
            raise DeviceNotFound(
                f"the OAK {info.getDeviceId()} has no IMU (getConnectedIMU: {imu_type!r}); "
                "choose another imu.backend"
            )
        pipeline = dai.Pipeline(device)
        imu = pipeline.create(dai.node.IMU)
        if options.sensors == "raw":
            kinds = [dai.IMUSensor.ACCELEROMETER_RAW, dai.IMUSensor.GYROSCOPE_RAW]
        else:
            kinds = [dai.IMUSensor.ACCELEROMETER_CALIBRATED, dai.IMUSensor.GYROSCOPE_CALIBRATED]
        imu.enableIMUSensor(kinds, round(options.rate_hz))
        imu.setBatchReportThreshold(options.batch_report_threshold)
        imu.setMaxBatchReports(options.max_batch_reports)
        queue = imu.out.createOutputQueue(maxSize=options.queue_size, blocking=False)
        pipeline.start()
    except DeviceNotFound:
        device.close()
        raise
    except RuntimeError as exc:
        device.close()
        raise HalError(
            f"starting the IMU pipeline on the OAK {info.getDeviceId()} failed ({exc}); update "
            "its IMU firmware or try sensors='raw'"
        ) from exc
    log.info("OAK %s IMU %s at %g Hz", info.getDeviceId(), imu_type, options.rate_hz)
    return DepthaiImu(
        device=device,
        pipeline=pipeline,
        queue=queue,
        options=options,
        imu_type=imu_type,
        now_ns=now_ns,
        sleep_s=sleep_s,
    )

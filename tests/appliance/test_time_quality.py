"""The time quality: the kernel's clock state, chrony's reference, the RTC, their combination,
the Health fields and the press's warning."""

from __future__ import annotations

import logging
import subprocess
from pathlib import Path
from types import SimpleNamespace

import pytest

from horizon_nav.appliance import time_quality as tq
from horizon_nav.appliance.hal.battery_sim import SimBattery, SimBatteryOptions
from horizon_nav.appliance.power import LowBatteryPolicy, PowerGuard
from horizon_nav.appliance.service import TelemetryPublisher, health_message
from horizon_nav.msgs.v1 import messages_pb2 as pb
from horizon_nav.msgs.validate import validate

NOW = 1_773_000_000.0
DAY = 86400.0
# chronyc -c -n tracking, synchronised to a PPS refclock / to a server / not synchronised
PPS = "50505300,PPS,1,1773000000.1,-0.000000072,0.000000011,0.000000195,-1.789,-0.000,0.016,0.000000001,0.000011804,16.0,Normal"  # noqa: E501
SERVER = "C0A80101,192.168.1.1,2,1773000000.1,0.000250000,0.0001,0.0002,3.1,0.0,0.1,0.020000000,0.001500000,64.0,Normal"  # noqa: E501
NMEA = "4E4D4541,NMEA,1,1773000000.1,0.002,0.001,0.03,0.1,0.0,0.1,0.0,0.1,16.0,Normal"
UNSYNC = "00000000,,0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,1.0,1.0,0.0,Not synchronised"
UNSYNCED_KERNEL = tq.KernelClock(synchronized=False, maxerror_s=16.0, esterror_s=16.0, pps=False)
NO_RTC = tq.RtcState(present=False, detail="no RTC (/sys/class/rtc/rtc0 missing)")


def test_chrony_tracking_lines_parse_and_name_their_reference() -> None:
    pps = tq.parse_chrony_tracking(PPS)
    assert pps.synchronized and pps.source() is tq.TimeSource.GNSS_PPS
    assert pps.uncertainty_s == pytest.approx(0.000000072 + 0.000011804 + 0.0000000005)
    server = tq.parse_chrony_tracking(SERVER)
    assert server.source() is tq.TimeSource.NETWORK
    assert server.uncertainty_s == pytest.approx(0.00025 + 0.0015 + 0.01)
    assert tq.parse_chrony_tracking(NMEA).source() is tq.TimeSource.GNSS
    assert not tq.parse_chrony_tracking(UNSYNC).synchronized
    for bad in ("", "506 Cannot talk to daemon", PPS.replace(",1,", ",one,", 1)):
        with pytest.raises(ValueError, match="chronyc tracking"):
            tq.parse_chrony_tracking(bad)


def test_chronyc_absent_or_chronyd_not_running_is_none() -> None:
    def missing(*_a: object, **_k: object) -> subprocess.CompletedProcess[str]:
        raise FileNotFoundError("chronyc")

    def not_running(cmd: list[str], **_k: object) -> subprocess.CompletedProcess[str]:
        assert cmd == ["chronyc", "-c", "-n", "tracking"]
        return subprocess.CompletedProcess(cmd, 1, "", "506 Cannot talk to daemon")

    def running(cmd: list[str], **_k: object) -> subprocess.CompletedProcess[str]:
        return subprocess.CompletedProcess(cmd, 0, PPS + "\n", "")

    assert tq.read_chrony_tracking(missing) is None
    assert tq.read_chrony_tracking(not_running) is None
    t = tq.read_chrony_tracking(running)
    assert t is not None and t.ref_name == "PPS"


def test_the_kernel_flags_decode() -> None:
    k = tq.kernel_clock_from_timex(0x0001 | 0x0004 | 0x0100, 1500, 20)
    assert k.synchronized and k.pps and k.maxerror_s == pytest.approx(0.0015)
    assert not tq.kernel_clock_from_timex(0x0040, 16_000_000, 16_000_000).synchronized
    assert not tq.kernel_clock_from_timex(0x0004, 0, 0).pps  # PPS time without a signal


def test_the_real_kernel_clock_reads_or_says_why() -> None:
    k, error = None, ""
    try:
        k = tq.read_kernel_clock()
    except OSError as exc:  # a sandbox's seccomp filter: said, with the cause
        error = str(exc)
    if k is None:
        assert "adjtimex" in error and "ProtectClock" in error
    else:
        assert k.esterror_s >= 0.0 and 0.0 <= k.maxerror_s <= 16.0  # the kernel's cap


def test_the_rtc_from_sysfs_and_the_boot_units_state(tmp_path: Path) -> None:
    rtc = tmp_path / "rtc0"
    state = tmp_path / "state"
    assert not tq.read_rtc(rtc, state).present
    rtc.mkdir()
    (rtc / "name").write_text("rtc-rv3028 1-0052\n")
    (rtc / "hctosys").write_text("0\n")
    r = tq.read_rtc(rtc, state)
    assert r.present and r.name == "rtc-rv3028 1-0052" and not r.set_at_boot
    state.write_text(f"set=yes\nrtc_synced_utc={NOW - 30 * DAY:.0f}\ndetail=hwclock --hctosys\n")
    r = tq.read_rtc(rtc, state)
    assert r.set_at_boot and r.synced_utc_s == pytest.approx(NOW - 30 * DAY)
    state.write_text("set=no\ndetail=the RTC's time is invalid (battery flat?)\n")
    (rtc / "hctosys").write_text("1\n")  # the kernel set it itself
    r = tq.read_rtc(rtc, state)
    assert r.set_at_boot and r.synced_utc_s is None and "invalid" in r.detail


def test_assess_prefers_chrony_then_the_kernel_then_the_rtc() -> None:
    rtc_month = tq.RtcState(present=True, set_at_boot=True, synced_utc_s=NOW - 30 * DAY)
    q = tq.assess(UNSYNCED_KERNEL, tq.parse_chrony_tracking(PPS), rtc_month, now_s=NOW)
    assert q.source is tq.TimeSource.GNSS_PPS and q.synchronized and not q.poor()
    assert "chrony: PPS" in q.detail
    synced = tq.KernelClock(synchronized=True, maxerror_s=0.05, esterror_s=0.001, pps=False)
    q = tq.assess(synced, None, NO_RTC, now_s=NOW)
    assert q.source is tq.TimeSource.NETWORK and q.uncertainty_s == pytest.approx(0.05)
    q = tq.assess(UNSYNCED_KERNEL, tq.parse_chrony_tracking(UNSYNC), rtc_month, now_s=NOW)
    assert q.source is tq.TimeSource.RTC and not q.synchronized
    assert q.uncertainty_s == pytest.approx(1.0 + 10e-6 * 30 * DAY)  # 26.9 s
    assert q.poor() and q.attitude_error_arcsec("earth") == pytest.approx(27.0 * 15.041, rel=0.01)
    unknown_age = tq.RtcState(present=True, set_at_boot=True)
    assert tq.assess(UNSYNCED_KERNEL, None, unknown_age, now_s=NOW).uncertainty_s is None


def test_a_clock_never_set_is_none_and_an_unreadable_state_unknown() -> None:
    q = tq.assess(UNSYNCED_KERNEL, None, NO_RTC, now_s=NOW)
    assert q.source is tq.TimeSource.NONE and q.uncertainty_s is None and q.poor()
    assert "never set since power-on" in q.detail and "no RTC" in q.detail
    q = tq.assess(None, None, NO_RTC, now_s=NOW, kernel_error="adjtimex: EPERM")
    assert q.source is tq.TimeSource.UNKNOWN and "EPERM" in q.detail


def test_the_monitor_reads_each_source_once_per_refresh_and_survives_errors() -> None:
    calls: list[str] = []
    clock = [0.0]

    def kernel() -> tq.KernelClock:
        calls.append("kernel")
        raise OSError("adjtimex: Operation not permitted")

    def chrony() -> tq.ChronyTracking | None:
        calls.append("chrony")
        return tq.parse_chrony_tracking(SERVER)

    m = tq.TimeQualityMonitor(read_kernel=kernel, read_chrony=chrony, read_rtc=lambda: NO_RTC,
                              now_s=lambda: NOW, monotonic_s=lambda: clock[0],
                              refresh_s=10.0)  # fmt: skip
    assert m.read().source is tq.TimeSource.NETWORK  # chrony answers though adjtimex cannot
    clock[0] = 9.0
    m.read()
    assert calls == ["kernel", "chrony"]
    clock[0] = 10.0
    m.read()
    assert calls == ["kernel", "chrony"] * 2


def _stub_runner(tmp_path: Path, quality: tq.TimeQuality) -> SimpleNamespace:
    rec = SimpleNamespace(read_errors=0, latest_t_ns=0, last_error=None)
    recorder = SimpleNamespace(health=lambda: rec, fault=lambda: None, stall=lambda: None)
    camera_health = SimpleNamespace(status=lambda: ("ok", ""), errors=0)
    dev = SimpleNamespace(camera=object(), imu=SimpleNamespace(name="sim"),
                          clock=SimpleNamespace(now_ns=lambda: 0),
                          time_quality=tq.SimTimeQuality(quality))  # fmt: skip
    return SimpleNamespace(recorder=recorder, store=SimpleNamespace(root=tmp_path),
                           camera_health=camera_health, dev=dev, imu_self_test=None,
                           gnss_status=SimpleNamespace(backend=None),
                           setup=SimpleNamespace(config_snapshot={},
                                                 imu_calibration_source=""))  # fmt: skip


def test_health_carries_the_battery_the_monitor_and_the_time(tmp_path: Path) -> None:
    rtc = tq.TimeQuality(tq.TimeSource.RTC, 27.0, False, "set from the RTC at boot")
    runner = _stub_runner(tmp_path, rtc)
    pub = TelemetryPublisher(None, "hn-0001", SimpleNamespace(now_ns=lambda: 5), "moon")
    cell = SimBattery(lambda: 0, SimBatteryOptions(start_fraction=0.5))
    guard = PowerGuard(cell, LowBatteryPolicy(), poweroff=lambda r: None, sync=lambda: None)
    msg = health_message(runner, pub, 0.0, None, guard)  # type: ignore[arg-type]
    assert msg.battery_monitor.status == pb.DEVICE_STATUS_DEGRADED  # no reading yet
    assert not msg.HasField("battery")
    guard.poll(0.0, SimpleNamespace(capture_active=lambda: False))  # type: ignore[arg-type]
    msg = health_message(runner, pub, 0.0, None, guard)  # type: ignore[arg-type]
    validate(msg)
    assert msg.battery.charge_fraction == pytest.approx(0.5)
    assert msg.battery.external_power is False and msg.battery.shutdown_reason == ""
    assert msg.battery_monitor.status == pb.DEVICE_STATUS_OK
    assert msg.battery_monitor.backend == "sim"
    assert msg.time.source == pb.TIME_SOURCE_RTC and msg.time.uncertainty_s == 27.0
    never = tq.TimeQuality(tq.TimeSource.NONE, None, False, "never set")
    msg = health_message(_stub_runner(tmp_path, never), pub, 0.0, None)  # type: ignore[arg-type]
    validate(msg)
    assert msg.time.source == pb.TIME_SOURCE_NONE and not msg.time.HasField("uncertainty_s")
    assert not msg.HasField("battery_monitor") and not msg.HasField("battery")


def test_the_press_warns_when_the_clock_is_poor(caplog: pytest.LogCaptureFixture) -> None:
    from horizon_nav.appliance.runner import CaptureRunner

    never = tq.TimeQuality(tq.TimeSource.RTC, 27.0, False, "set from the RTC at boot")
    fake = SimpleNamespace(dev=SimpleNamespace(time_quality=tq.SimTimeQuality(never)),
                           setup=SimpleNamespace(terrain=SimpleNamespace(
                               body=SimpleNamespace(name="Earth"))))  # fmt: skip
    with caplog.at_level(logging.WARNING):
        CaptureRunner._warn_time_quality(fake)  # type: ignore[arg-type]
    assert "the clock's UTC is poor (rtc" in caplog.text and "406 arcsec" in caplog.text
    caplog.clear()
    fake.dev.time_quality = tq.SimTimeQuality()  # the sim's exact clock
    CaptureRunner._warn_time_quality(fake)  # type: ignore[arg-type]
    assert caplog.text == ""

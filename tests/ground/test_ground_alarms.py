"""The ground station's limits and alarms: the shipped defaults, a user file merged over them,
every config mistake caught, and the ISA-18.2 alarm states (acknowledge, clear, re-arm)."""

from __future__ import annotations

import importlib.resources
import math
from pathlib import Path

import pytest

from horizon_nav.ground.alarms import (
    DEFAULT_LIMITS,
    AlarmBoard,
    Limit,
    LimitsError,
    Severity,
    Transition,
    load_limits,
)

T0 = 1_700_000_000.0  # 2023-11-14T22:13:20Z
DEFAULT_NAMES = {"fix_age", "hpl", "battery", "disk", "cpu_temperature", "imu", "camera",
                 "link_status", "integrity", "link_loss", "path_deviation", "schedule",
                 "capture_failed", "battery_monitor", "battery_shutdown", "time_source",
                 "time_uncertainty", "imu_calibration"}  # fmt: skip
N, W, A = Severity.NORMAL, Severity.WARN, Severity.ALARM


def _board() -> AlarmBoard:
    return AlarmBoard(load_limits())


def _changes(ts: list[Transition]) -> list[tuple[str, Severity, Severity, bool, str]]:
    return [(t.limit, t.previous, t.severity, t.acknowledged, t.level) for t in ts]


def _states(board: AlarmBoard) -> list[tuple[str, str, str]]:
    return [(r.device, r.limit, r.state) for r in board.rows()]


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "limits.toml"
    path.write_text(text)
    return path


# --- the limits --------------------------------------------------------------------------------


def test_the_shipped_defaults_load_with_the_eighteen_names() -> None:
    limits = {lim.name: lim for lim in load_limits()}
    assert set(limits) == DEFAULT_NAMES
    assert len(load_limits()) == 18
    battery = limits["battery"]
    assert (battery.quantity, battery.kind, battery.warn, battery.alarm, battery.deadband) == (
        "battery_fraction", "below", 0.25, 0.10, 0.02)  # fmt: skip
    assert limits["integrity"].alarm_states == {"fault"}
    assert limits["capture_failed"].warn_states == {"failed"}
    assert limits["capture_failed"].alarm_states == frozenset()
    assert limits["link_loss"].quantity == "link_age_s"
    assert all(lim.description for lim in limits.values())


def test_the_defaults_ship_inside_the_package() -> None:
    shipped = importlib.resources.files("horizon_nav.ground").joinpath("limits.toml")
    assert shipped.is_file()
    assert Path(str(shipped)).resolve() == DEFAULT_LIMITS.resolve()


def test_a_user_file_overrides_one_limit_and_disables_another(tmp_path: Path) -> None:
    path = _write(tmp_path, """
[limits.hpl]
quantity = "hpl_m"
above = { alarm = 50.0 }
description = "tight for this site"

[limits.schedule]
enabled = false

[limits.dust]
quantity = "dust_level"
states = { alarm = ["heavy"] }
""")  # fmt: skip
    limits = {lim.name: lim for lim in load_limits(path)}
    assert set(limits) == (DEFAULT_NAMES - {"schedule"}) | {"dust"}
    hpl = limits["hpl"]  # replaced entirely: no warn level, no unit left over from the default
    assert (hpl.warn, hpl.alarm, hpl.unit, hpl.description) == (
        None,
        50.0,
        "",
        "tight for this site",
    )
    assert limits["battery"] == {lim.name: lim for lim in load_limits()}["battery"]


_MISTAKES = {
    "unknown key": ("[limits.hpl]\nquantity = 'hpl_m'\nabvoe = { warn = 1.0 }\n", "hpl", "abvoe"),
    "both above and below": ("[limits.hpl]\nquantity = 'q'\nabove = { warn = 1.0 }\n"
                             "below = { warn = 0.5 }\n", "hpl", "exactly one"),
    "none of above/below/states": ("[limits.hpl]\nquantity = 'q'\n", "hpl", "exactly one"),
    "above in the wrong order": ("[limits.hpl]\nquantity = 'q'\n"
                                 "above = { warn = 300.0, alarm = 100.0 }\n", "hpl", "<= alarm"),
    "below in the wrong order": ("[limits.battery]\nquantity = 'q'\n"
                                 "below = { warn = 0.1, alarm = 0.25 }\n", "battery", ">= alarm"),
    "non-numeric threshold": ("[limits.disk]\nquantity = 'q'\nbelow = { warn = 'low' }\n",
                              "disk", "not a finite number"),
    "boolean threshold": ("[limits.disk]\nquantity = 'q'\nbelow = { warn = true }\n", "disk",
                          "not a finite number"),
    "neither warn nor alarm": ("[limits.disk]\nquantity = 'q'\nbelow = {}\n", "disk", "empty"),
    "empty states table": ("[limits.imu]\nquantity = 'q'\nstates = {}\n", "imu", "empty"),
    "states listing nothing": ("[limits.imu]\nquantity = 'q'\nstates = { warn = [] }\n", "imu",
                               "no state"),
    "states not a list": ("[limits.imu]\nquantity = 'q'\nstates = { warn = 'degraded' }\n",
                          "imu", "list of strings"),
    "missing quantity": ("[limits.cpu]\nabove = { warn = 1.0 }\n", "cpu", "no quantity"),
    "deadband on states": ("[limits.imu]\nquantity = 'q'\nstates = { warn = ['x'] }\n"
                           "deadband = 1.0\n", "imu", "numeric limits only"),
    "negative deadband": ("[limits.cpu]\nquantity = 'q'\nabove = { warn = 1.0 }\n"
                          "deadband = -1.0\n", "cpu", "negative"),
    "disabling an unknown limit": ("[limits.batery]\nenabled = false\n", "batery", "battery"),
}  # fmt: skip


@pytest.mark.parametrize(("text", "name", "hint"), _MISTAKES.values(), ids=_MISTAKES.keys())
def test_every_config_mistake_names_the_file_and_the_limit(tmp_path: Path, text: str, name: str,
                                                           hint: str) -> None:  # fmt: skip
    path = _write(tmp_path, text)
    with pytest.raises(LimitsError) as err:
        load_limits(path)
    message = str(err.value)
    assert str(path) in message
    assert f"'{name}'" in message
    assert hint in message


def test_a_toml_syntax_error_gives_its_line(tmp_path: Path) -> None:
    path = _write(tmp_path, "[limits.hpl]\nquantity = 'hpl_m'\nabove = { warn = }\n")
    with pytest.raises(LimitsError, match=r"not valid TOML.*line 3"):
        load_limits(path)


def test_a_missing_file_says_so(tmp_path: Path) -> None:
    with pytest.raises(LimitsError, match="cannot read"):
        load_limits(tmp_path / "nope.toml")


# --- the board ---------------------------------------------------------------------------------


def test_a_battery_falling_through_warn_and_alarm_then_recovering() -> None:
    board = _board()

    def feed(value: float, dt: float) -> list[Transition]:
        return board.evaluate("sim-1", "battery_fraction", value, T0 + dt)

    assert feed(0.50, 0) == []
    assert board.rows() == [] and board.active == 0

    [t] = feed(0.20, 10)
    assert _changes([t]) == [("battery", N, W, False, "WARN")]
    assert t.text == "sim-1 battery WARN: battery_fraction 0.20 below 0.25 (the battery's charge)"
    assert feed(0.19, 15) == []  # still warn: nothing new to log

    [t] = feed(0.08, 20)
    assert _changes([t]) == [("battery", W, A, False, "ERROR")]
    assert t.text == "sim-1 battery ALARM: battery_fraction 0.08 below 0.10 (the battery's charge)"
    [row] = board.rows()
    assert (row.severity, row.acknowledged, row.cleared, row.value, row.since_t_s) == (
        A, False, False, 0.08, T0 + 20)  # fmt: skip
    assert row.description == "the battery's charge" and row.state == "ALARM"

    assert feed(0.11, 30) == []  # inside the 0.02 deadband: still an alarm
    assert _changes(feed(0.13, 40)) == [("battery", A, W, False, "WARN")]
    assert _changes(feed(0.30, 50)) == [("battery", W, N, False, "INFO")]
    [row] = board.rows()
    assert (row.severity, row.cleared, row.value, row.since_t_s) == (N, True, 0.30, T0 + 50)
    assert row.state == "cleared, unacknowledged"
    assert board.active == 1

    [ack] = board.acknowledge(T0 + 60, by="flight")
    assert (ack.severity, ack.acknowledged, ack.level) == (N, True, "INFO")
    assert "acknowledged by flight" in ack.text
    assert board.rows() == [] and board.active == 0


def test_an_acknowledged_alarm_stays_until_the_value_clears() -> None:
    board = _board()
    board.evaluate("sim-1", "hpl_m", 400.0, T0)
    [ack] = board.acknowledge(T0 + 1)
    assert (ack.limit, ack.severity, ack.acknowledged) == ("hpl", A, True)
    assert _states(board) == [("sim-1", "hpl", "ALARM (acknowledged)")]
    assert board.acknowledge(T0 + 2) == []  # nothing left to acknowledge
    assert board.evaluate("sim-1", "hpl_m", 350.0, T0 + 3) == []
    assert _states(board) == [("sim-1", "hpl", "ALARM (acknowledged)")]
    assert _changes(board.evaluate("sim-1", "hpl_m", 20.0, T0 + 4)) == [
        ("hpl", A, N, True, "INFO")]  # fmt: skip
    assert board.rows() == [] and board.active == 0


def test_a_cleared_alarm_stays_until_acknowledged_and_can_come_back() -> None:
    board = _board()
    board.evaluate("sim-1", "disk_free_gb", 0.3, T0)
    board.evaluate("sim-1", "disk_free_gb", 5.0, T0 + 1)
    assert _states(board) == [("sim-1", "disk", "cleared, unacknowledged")]
    assert board.evaluate("sim-1", "disk_free_gb", 6.0, T0 + 2) == []
    assert _states(board) == [("sim-1", "disk", "cleared, unacknowledged")]
    # breaches again before anyone acknowledged: active again
    assert _changes(board.evaluate("sim-1", "disk_free_gb", 1.0, T0 + 3)) == [
        ("disk", N, W, False, "WARN")]  # fmt: skip
    assert _states(board) == [("sim-1", "disk", "WARN")]
    board.evaluate("sim-1", "disk_free_gb", 5.0, T0 + 4)
    board.acknowledge(T0 + 5)
    assert board.rows() == []


def test_an_escalation_re_arms_the_acknowledgement_and_a_de_escalation_keeps_it() -> None:
    board = _board()
    board.evaluate("sim-1", "cpu_temperature_c", 78.0, T0)
    board.acknowledge(T0 + 1)
    assert _states(board) == [("sim-1", "cpu_temperature", "WARN (acknowledged)")]
    assert _changes(board.evaluate("sim-1", "cpu_temperature_c", 90.0, T0 + 2)) == [
        ("cpu_temperature", W, A, False, "ERROR")]  # fmt: skip
    assert _states(board) == [("sim-1", "cpu_temperature", "ALARM")]
    board.acknowledge(T0 + 3)
    assert _changes(board.evaluate("sim-1", "cpu_temperature_c", 78.0, T0 + 4)) == [
        ("cpu_temperature", A, W, True, "WARN")]  # fmt: skip
    assert _states(board) == [("sim-1", "cpu_temperature", "WARN (acknowledged)")]


@pytest.mark.parametrize(("deadband", "expected"), [(2.0, 1), (0.0, 10)])
def test_a_deadband_stops_a_value_oscillating_at_the_threshold_chattering(
    deadband: float, expected: int
) -> None:
    limit = Limit("cpu", "cpu_temperature_c", "above", warn=75.0, alarm=85.0, deadband=deadband)
    board = AlarmBoard([limit])
    changes = []
    for i in range(10):
        changes += board.evaluate("sim-1", "cpu_temperature_c", 76.0 if i % 2 == 0 else 74.0, i)
    assert len(changes) == expected
    if deadband:
        assert board.evaluate("sim-1", "cpu_temperature_c", 73.0, 20) == []  # at warn - 2: held
        assert _changes(board.evaluate("sim-1", "cpu_temperature_c", 72.9, 21)) == [
            ("cpu", W, N, False, "INFO")]  # fmt: skip


def test_categorical_integrity_states() -> None:
    board = _board()
    assert board.evaluate("sim-1", "integrity_status", "ok", T0) == []
    [t] = board.evaluate("sim-1", "integrity_status", "ambiguous", T0 + 1)
    assert (t.limit, t.severity, t.level, t.value) == ("integrity", W, "WARN", "ambiguous")
    [t] = board.evaluate("sim-1", "integrity_status", "fault", T0 + 2)
    assert (t.severity, t.level) == (A, "ERROR")
    assert t.text == "sim-1 integrity ALARM: integrity_status fault (the fix's integrity check)"
    [t] = board.evaluate("sim-1", "integrity_status", "ok", T0 + 3)
    assert (t.previous, t.severity) == (A, N)
    assert board.evaluate("sim-1", "integrity_status", 3.0, T0 + 4) == []  # an unknown state


def test_no_value_or_nan_changes_nothing() -> None:
    board = _board()
    board.evaluate("sim-1", "hpl_m", 150.0, T0)
    before = board.rows()
    assert board.evaluate("sim-1", "hpl_m", None, T0 + 1) == []
    assert board.evaluate("sim-1", "hpl_m", math.nan, T0 + 2) == []
    assert board.evaluate("sim-1", "hpl_m", "no bound", T0 + 3) == []  # text on a numeric limit
    assert board.rows() == before
    assert board.evaluate("sim-2", "hpl_m", None, T0) == []
    assert board.rows() == before


def test_two_devices_are_independent() -> None:
    board = _board()
    board.evaluate("sim-1", "battery_fraction", 0.05, T0)
    board.evaluate("sim-2", "battery_fraction", 0.20, T0)
    board.evaluate("sim-3", "battery_fraction", 0.90, T0)
    assert _states(board) == [("sim-1", "battery", "ALARM"), ("sim-2", "battery", "WARN")]
    assert board.device_summary() == {"sim-1": A, "sim-2": W, "sim-3": N}
    [t] = board.evaluate("sim-2", "battery_fraction", 0.90, T0 + 1)
    assert t.device == "sim-2"
    assert board.device_summary() == {"sim-1": A, "sim-2": N, "sim-3": N}  # cleared is not active
    assert [r.severity for r in board.rows()] == [A, N]  # worst first


def test_acknowledging_one_alarm_touches_only_that_one() -> None:
    board = _board()
    for dev in ("sim-1", "sim-2"):
        board.evaluate(dev, "battery_fraction", 0.05, T0)
        board.evaluate(dev, "hpl_m", 500.0, T0)
    [t] = board.acknowledge(T0 + 1, device="sim-2", limit="hpl")
    assert (t.device, t.limit, t.acknowledged) == ("sim-2", "hpl", True)
    acked = {(r.device, r.limit) for r in board.rows() if r.acknowledged}
    assert acked == {("sim-2", "hpl")}
    assert {(t.device, t.limit) for t in board.acknowledge(T0 + 2, device="sim-1")} == {
        ("sim-1", "battery"), ("sim-1", "hpl")}  # fmt: skip
    assert [t.limit for t in board.acknowledge(T0 + 3, limit="battery")] == ["battery"]
    assert board.active == 4


def test_the_markdown_table_shows_the_device_and_the_state() -> None:
    board = _board()
    assert "| all | - | normal | - | - | - |" in board.table_markdown()
    board.evaluate("sim-1", "hpl_m", 400.0, T0)
    board.acknowledge(T0 + 1)
    board.evaluate("sim-2", "fix_age_s", 320.0, T0 + 2)
    lines = board.table_markdown().splitlines()
    assert lines[0] == "| device | limit | state | value | since | ack |"
    assert lines[2] == "| sim-1 | hpl | ALARM (acknowledged) | 400 m | 2023-11-14T22:13:20Z | yes |"
    assert lines[3] == "| sim-2 | fix_age | WARN | 320 s | 2023-11-14T22:13:22Z | no |"
    assert "normal" not in board.table_markdown()


def test_severities_read_lower_case() -> None:
    assert [str(s) for s in Severity] == ["normal", "warn", "alarm"]
    assert f"{Severity.ALARM}" == "alarm"
    assert Severity.ALARM > Severity.WARN > Severity.NORMAL


def test_two_limits_of_one_name_are_refused() -> None:
    lim = Limit("hpl", "hpl_m", "above", alarm=1.0)
    with pytest.raises(LimitsError, match="two limits named 'hpl'"):
        AlarmBoard([lim, lim])

"""The flight battery: the pack's physics (sitl/battery.py), its way to the autopilot, the failsafes, the telemetry.

Analytic checks of the pack (coulomb counting, linear open-circuit voltage, sag
I R, the momentum-theory load and the quadratic for the current), then the
vehicle's levels and each stack's action, then BATTERY_STATUS / SYS_STATUS on
the wire, in process and over the two processes' simulator link.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from vehicle_helpers import Gcs, live_vehicle

from autopilot.vehicle import StatusText
from autopilot.vehicle.battery_monitor import BatteryLevel
from dscquad.parameters import ParamError
from dscquad.sensor_types import BatteryReading
from dscquad.vehicle_types import FlightMode
from mavlink_bridge import mavlink as M
from mavlink_bridge.battery_codec import battery_status, reading_from
from missions.build import simulator, vehicle
from missions.scenario import load_scenario
from sitl.battery import BATTERY_PERIOD_S, Battery, BatteryParams

K_F = 1e-5  # the paper's k_f (eq. 14)


def test_the_pack_at_rest_reads_its_open_circuit_voltage_linear_in_the_charge():
    for remaining, cell_v in ((1.0, 4.05), (0.5, 3.825), (0.0, 3.6)):
        b = Battery(BatteryParams(enabled=True, initial_remaining=remaining, avionics_current_a=0.0), K_F)
        b.step((0.0,) * 4, 0.002)
        assert b.current_a == 0.0 and b.voltage_v == pytest.approx(4 * cell_v, abs=1e-12)


@pytest.mark.parametrize("avionics_a", [0.0, 0.5, 3.0])
def test_a_pack_powered_on_before_its_first_step_draws_the_avionics_current(avionics_a):
    """Its first reading is the one after a motorless step: I = I_avionics, V = V_oc - I R, nothing drawn yet."""
    p = BatteryParams(enabled=True, avionics_current_a=avionics_a)
    first = Battery(p, K_F).reading(0)
    stepped = Battery(p, K_F)
    v_oc = stepped.open_circuit_v
    stepped.step((0.0,) * 4, 0.002)
    assert first.current_a == avionics_a == stepped.current_a
    assert first.voltage_v == pytest.approx(v_oc - avionics_a * p.n_cells * p.r_internal_ohm, rel=1e-12)
    assert first.voltage_v == pytest.approx(stepped.voltage_v, abs=1e-6) and first.discharged_mah == 0.0


@pytest.mark.parametrize("omega", [400.0, 700.0, 900.0])
def test_the_current_solves_power_equals_terminal_voltage_times_current_and_the_voltage_sags_by_i_r(omega):
    p = BatteryParams(enabled=True, avionics_current_a=0.0)
    b = Battery(p, K_F)
    v_oc = b.open_circuit_v
    b.step((omega,) * 4, 0.002)
    thrust = K_F * omega**2  # per rotor (eq. 1)
    shaft = thrust**1.5 / (p.figure_of_merit * math.sqrt(2.0 * p.air_density_kg_m3 * math.pi * p.rotor_radius_m**2))
    power = 4 * shaft / p.efficiency  # momentum theory over FM and eta
    r = p.n_cells * p.r_internal_ohm
    assert b.voltage_v == pytest.approx(v_oc - b.current_a * r, rel=1e-12)
    assert b.voltage_v * b.current_a == pytest.approx(power, rel=1e-9)


def test_coulomb_counting_drains_the_capacity_at_the_current_drawn():
    """A 2 kg hover (w = 700 rad/s) on the default 5000 mAh 4S pack: about 15 A, so 1 % every 12 s."""
    b = Battery(BatteryParams(enabled=True), K_F)
    drawn_as = 0.0
    for _ in range(5000):  # 10 s
        b.step((700.0,) * 4, 0.002)
        drawn_as += b.current_a * 0.002
    assert b.discharged_mah == pytest.approx(drawn_as / 3.6, rel=1e-12)
    assert b.remaining == pytest.approx(1.0 - drawn_as / 3.6 / 5000.0, rel=1e-12)
    assert 14.0 < b.current_a < 17.0


@pytest.mark.parametrize(
    "table, says",
    [
        ({"n_cells": 0}, "n_cells"),
        ({"v_empty_v": 4.1}, "v_empty_v"),
        ({"capacity_mah": -5.0}, "capacity_mah"),
        ({"enabled": "yes"}, "enabled"),
    ],
)
def test_bad_battery_tables_are_refused_naming_the_key(tmp_path, table, says):
    body = "\n".join(f"{k} = {v!r}".replace("'", '"') for k, v in table.items())
    path = tmp_path / "b.toml"
    head = '[scenario]\nname = "b"\nduration_s = 1.0\n\n[reference]\nkind = "paper"\n\n'
    path.write_text(f"{head}[battery]\n{body}\n", encoding="utf-8")
    with pytest.raises((ParamError, ValueError), match=says):
        load_scenario(str(path))


def test_the_battery_is_off_in_every_built_in_scenario_and_builds_nothing():
    for name in ("nominal", "wind", "noise"):
        sc = load_scenario(name)
        assert not sc.battery.enabled and simulator(sc).battery is None


def _hover_until_empty(com_low_bat_act: int = 0, low_act: int = 0, crt_act: int = 0, seconds: float = 40.0):
    """A 100 mAh pack (minutes become seconds): take off and hold; the vehicle hears the pack at 10 Hz."""
    sc = dataclasses.replace(load_scenario("nominal"), battery=BatteryParams(enabled=True, capacity_mah=100.0))
    sim = simulator(sc, ground_down_m=0.0)
    v = vehicle(sc)
    for name, value in (
        ("COM_LOW_BAT_ACT", com_low_bat_act),
        ("BATT_FS_LOW_ACT", low_act),
        ("BATT_FS_CRT_ACT", crt_act),
    ):
        v.params.set(name, value)
    every = round(BATTERY_PERIOD_S / sc.run.dt_s)
    events: list[tuple[float, str, FlightMode]] = []

    def fly(sec: float) -> None:
        for _ in range(round(sec / sc.run.dt_s)):
            if sim.steps % every == 0:
                assert sim.battery is not None
                v.battery_measured(sim.battery.reading(sim.time_us))
            _, out = v.control(sim.observe())
            sim.advance(out.command)
            events.extend((sim.time_us * 1e-6, e.text, v.mode) for e in v.drain_events() if isinstance(e, StatusText))

    fly(0.5)
    assert v.arm().ok and v.takeoff().ok
    fly(seconds)
    return v, sim, events


def test_px4_com_low_bat_act_3_returns_at_critical_and_lands_at_emergency_then_refuses_to_arm():
    v, sim, events = _hover_until_empty(com_low_bat_act=3)
    texts = [t for _, t, _ in events]
    low = texts.index("Low battery level! Return advised")
    crit = texts.index("Critical battery level! Landing advised")
    ret = next(i for i, t in enumerate(texts) if t.startswith("Failsafe: battery critical") and "Return" in t)
    land = next(i for i, t in enumerate(texts) if t.startswith("Failsafe: battery emergency") and "Land" in t)
    assert low < crit < ret < land < texts.index("Landing detected")
    assert not v.armed and v.landed and v.battery.level is BatteryLevel.EMERGENCY
    refused = v.arm()
    assert not refused.ok and "battery emergency" in refused.reason


def test_px4_default_only_warns_and_keeps_flying():
    v, _, events = _hover_until_empty(com_low_bat_act=0, seconds=22.0)
    texts = [t for _, t, _ in events]
    assert "Critical battery level! Landing advised" in texts and not any(t.startswith("Failsafe") for t in texts)
    assert v.mode is FlightMode.HOLD and v.armed


@pytest.mark.parametrize(
    "low_act, crt_act, at_low, at_crit",
    [
        (2, 1, FlightMode.RETURN, FlightMode.LAND),
        (0, 2, FlightMode.HOLD, FlightMode.RETURN),
        (0, 5, FlightMode.HOLD, None),
    ],
)
def test_ardupilot_batt_fs_low_and_critical_actions(low_act, crt_act, at_low, at_crit):
    """BATT_FS_LOW_ACT at low, BATT_FS_CRT_ACT at critical (2 RTL, 1 Land, 5 Terminate: motors stopped, disarmed)."""
    v, _, events = _hover_until_empty(low_act=low_act, crt_act=crt_act, seconds=22.0)
    after_low = next(m for _, t, m in events if t == "Low battery level! Return advised")
    assert after_low is at_low
    if at_crit is None:
        assert any(t == "Failsafe: battery critical (7 % left), flight termination" for _, t, _ in events)
        assert not v.armed
    else:
        assert next(m for _, t, m in events if t == "Critical battery level! Landing advised") is at_crit


def test_battery_status_round_trips_to_the_messages_resolution():
    r = BatteryReading(0, 15.8912, 15.437, 1234.4, 0.7534)
    back = reading_from(battery_status(r, charge_state=2), 4000)
    assert back == BatteryReading(4000, 15.891, 15.44, 1234.0, 0.75)


def test_battery_status_and_sys_status_flow_at_the_requested_interval():
    """In process, a battery scenario: BATTERY_STATUS streams (0.5 Hz by default); SET_MESSAGE_INTERVAL to 10 Hz is
    accepted (it used to be DENIED) and SYS_STATUS carries the same voltage, current and remaining charge."""
    sc = dataclasses.replace(load_scenario("nominal"), battery=BatteryParams(enabled=True))
    with live_vehicle(speed=1.0, scenario=sc) as loop:
        gcs = Gcs(loop.gcs_port)
        try:
            gcs.wait("HEARTBEAT", 10)
            ack = gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_BATTERY_STATUS, 100_000)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            # Ten in a row, timed by the vehicle's clock (the ATTITUDE before each): a loaded machine runs the
            # simulation slower than the wall clock, so counting in wall seconds is no measure of the rate.
            stamps_ms: list[int] = []
            attitude_ms = None
            while len(stamps_ms) < 10:
                m = gcs.wait(["ATTITUDE", "BATTERY_STATUS"], 30)
                if m.get_type() == "ATTITUDE":
                    attitude_ms = m.time_boot_ms
                elif attitude_ms is not None:
                    stamps_ms.append(attitude_ms)
                    b = m
            span_s = (stamps_ms[-1] - stamps_ms[0]) * 1e-3
            assert 0.7 < span_s < 1.2  # nine 0.1 s intervals, timed to 50 ms (ATTITUDE at 20 Hz); 0.5 Hz: 18 s
            assert b.type == M.MAV_BATTERY_TYPE_LIPO and b.charge_state == M.MAV_BATTERY_CHARGE_STATE_OK
            assert 15.5 < b.voltages[0] / 1000 <= 16.2 and b.battery_remaining == 100 and b.current_battery > 0
            sys = gcs.wait("SYS_STATUS", 3)
            assert abs(sys.voltage_battery - b.voltages[0]) < 50 and sys.battery_remaining == 100
            assert sys.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_BATTERY
        finally:
            gcs.close()


@pytest.mark.slow
def test_two_processes_the_simulator_sends_the_pack_and_the_vehicle_reports_it(tmp_path):
    """dscquad fly with a [battery] scenario: the simulator sends BATTERY_STATUS over the simulator link, the vehicle
    reports it to the ground station; armed and climbing, the current rises and the voltage sags."""
    from test_fly_two_process import fly

    path = tmp_path / "battery.toml"
    nominal = (Path(__file__).resolve().parents[1] / "missions" / "scenarios" / "nominal.toml").read_text("utf-8")
    path.write_text(nominal.replace('name = "nominal"', 'name = "battery"') + "\n[battery]\nenabled = true\n")
    with fly(tmp_path, str(path), "--speed", "2") as (_, gcs_port):
        gcs = Gcs(gcs_port)
        try:
            gcs.wait("HEARTBEAT", 20)
            assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_BATTERY_STATUS, 100_000).result == 0
            idle = gcs.wait("BATTERY_STATUS", 10)
            assert idle.current_battery == 50  # disarmed: the avionics' 0.5 A only
            arm = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert arm.result == M.MAV_RESULT_ACCEPTED
            nan = math.nan
            assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan).result == M.MAV_RESULT_ACCEPTED
            hover = gcs.wait("BATTERY_STATUS", 20, lambda m: m.current_battery > 1000)  # > 10 A
            assert hover.voltages[0] < idle.voltages[0] and hover.current_consumed >= idle.current_consumed
        finally:
            gcs.close()


# -- a scenario run's log: the pack as columns and as the ULog's battery_status ---------------------


def _battery_scenario(tmp_path: Path, duration_s: float) -> Path:
    """nominal with ``[battery]`` on, ``duration_s`` long, as a file the two processes can load."""
    nominal = (Path(__file__).resolve().parents[1] / "missions" / "scenarios" / "nominal.toml").read_text("utf-8")
    text = nominal.replace('name = "nominal"', 'name = "battery"')
    text = text.replace("duration_s = 20.0", f"duration_s = {duration_s}")
    path = tmp_path / "battery.toml"
    path.write_text(text + "\n[battery]\nenabled = true\n")
    return path


def test_a_run_with_a_battery_logs_the_pack_last_coulomb_counted_from_its_own_current(tmp_path):
    """The run's table ends with BATTERY_COLUMNS; the charge drawn is the sum of the logged current over the
    steps (mAh = A s / 3.6), the state of charge follows from it and the capacity, and the voltage sags
    below the open-circuit voltage of the charge the step started with by I R."""
    from dscquad.log_schema import BATTERY_COLUMNS, COLUMNS
    from missions.runner import run_in_process

    sc = load_scenario(str(_battery_scenario(tmp_path, 2.0)))
    rec = run_in_process(sc)
    assert rec.columns == (*COLUMNS, *BATTERY_COLUMNS) and rec.table.shape == (sc.steps, len(rec.columns))
    volts, amps, remaining, mah = (rec.column(c) for c in BATTERY_COLUMNS)
    p = sc.battery
    assert np.allclose(mah, np.cumsum(amps) * sc.run.dt_s / 3.6, rtol=1e-12, atol=1e-12)
    assert np.allclose(remaining, 1.0 - mah / p.capacity_mah, rtol=0, atol=1e-15)
    before = np.concatenate([[p.initial_remaining], remaining[:-1]])  # the step draws at the charge it started with
    v_oc = p.n_cells * (p.v_empty_v + before * (p.v_charged_v - p.v_empty_v))
    assert np.allclose(volts, v_oc - amps * p.n_cells * p.r_internal_ohm, rtol=0, atol=1e-12)
    assert amps.min() > 10.0  # flying: the motors draw, not just the avionics' 0.5 A
    assert np.all(np.diff(remaining) < 0) and volts.max() < v_oc.max()


@pytest.mark.slow
def test_two_processes_log_the_same_pack_as_one_and_the_ulog_carries_it(tmp_path):
    """``dscquad run`` of a [battery] scenario, through both processes and in one: the same header, the
    pack's columns equal to the float32 wire's precision, and flight.ulg's battery_status the CSV's."""
    import subprocess
    import sys

    import pyulog

    from dscquad.log_schema import BATTERY_COLUMNS, COLUMNS

    path = _battery_scenario(tmp_path, 2.0)
    tables = {}
    for mode, extra in (("one", ["--in-process"]), ("two", [])):
        out = tmp_path / mode
        r = subprocess.run(
            [sys.executable, "-m", "missions.cli", "run", str(path), "--out", str(out), *extra],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert r.returncode == 0, r.stderr
        header = (out / "timeseries.csv").read_text("utf-8").split("\n", 1)[0].split(",")
        assert header == [*COLUMNS, *BATTERY_COLUMNS]
        tables[mode] = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1, ndmin=2)
        log = pyulog.ULog(str(out / "flight.ulg"))
        bat = next(d for d in log.data_list if d.name == "battery_status").data
        t = tables[mode][:, 0]
        rows = np.searchsorted(t, bat["timestamp"] * 1e-6 - 1e-9)
        volts = tables[mode][:, header.index("battery_voltage_v")]
        assert len(rows) == 10 and np.allclose(bat["voltage_v"], volts[rows], rtol=1e-6, atol=0)  # float32, %.10g
    one, two = tables["one"], tables["two"]
    assert one.shape == two.shape == (1000, len(COLUMNS) + len(BATTERY_COLUMNS))
    k = len(COLUMNS)
    assert np.max(np.abs(one[:, k:] - two[:, k:]) / np.maximum(np.abs(one[:, k:]), 1e-9)) < 1e-3

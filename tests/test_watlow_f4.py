"""Watlow F4 over Modbus RTU: driver against literal frames, emulator against literal frames, then both,
and minimalmodbus (a master labq did not write) reading and writing blocks of the emulator.

The frames and registers are those of docs/instruments/watlow_f4.md (TestEquity's F4 register list,
CRC-16/Modbus low byte first, Watlow's alarm-status coding) and the Watlow communications guide's
exception example `01 86 03 02 61`; the connect frames (registers 606 and 901) have CRCs computed by
minimalmodbus, not by our emulator. Register 30000 stands for one that no F4 has.
"""

from __future__ import annotations

import contextlib
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from labq.drivers.link import RetryPolicy, SerialLink
from labq.drivers.watlow_f4 import ModbusExceptionReply, WatlowF4
from labq.sim_instruments.emulators.base import Refused
from labq.sim_instruments.emulators.watlow_f4 import WatlowF4Emulator, crc16_modbus
from support import PortLink, ScriptedPort, StandInChamberLab, hex_bytes, labqsim_serial, served_clock, sim_serve

from labq.clock import VirtualClock
from labq.errors import InstrumentError, InstrumentTimeout, LimitError, ProtocolError
from labq.limits import Limits
from labq.roles import TemperatureChamber

H = bytes.fromhex
READ_PV, PV_25_3, PV_MINUS_40 = H("01 03 00 64 00 01 C5 D5"), H("01 03 02 00 FD 79 C5"), H("01 03 02 FE 70 F9 C0")
SET_25, SET_MINUS_40 = H("01 06 01 2C 00 FA C9 BC"), H("01 06 01 2C FE 70 08 7B")
BAD_REGISTER, BAD_VALUE = H("01 83 02 C0 F1"), H("01 86 03 02 61")
NO_REGISTER = 30000  # beyond the F4's register map
CONNECT = [
    (H("01 03 02 5E 00 01 E4 60"), H("01 03 02 00 01 79 84")),  # 606 decimals = 1
    (H("01 03 03 85 00 01 95 A7"), H("01 03 02 00 01 79 84")),  # 901 units = 1 (°C)
]


def scripted(script: list[tuple[bytes, bytes]], **kw: Any) -> tuple[WatlowF4, ScriptedPort]:
    clock = VirtualClock()
    port = ScriptedPort(CONNECT + script, show=hex_bytes)
    return WatlowF4(PortLink(port, clock, "chamber"), name="chamber", clock=clock, **kw), port


# --- driver against literal frames ---------------------------------------------------------------
def test_read_temperature_frames() -> None:
    chamber, port = scripted([(READ_PV, PV_25_3), (READ_PV, PV_MINUS_40)])
    assert chamber.read_temperature_c() == pytest.approx(25.3)
    assert chamber.read_temperature_c() == pytest.approx(-40.0)  # two's complement 0xFE70
    assert not port.script and isinstance(chamber, TemperatureChamber)


def test_setpoint_frames_and_echo() -> None:
    chamber, port = scripted([(SET_25, SET_25), (SET_MINUS_40, SET_MINUS_40)])
    chamber.set_setpoint_c(25.0)
    chamber.set_setpoint_c(-40.0)
    assert not port.script


def test_out_of_limits_is_refused_before_any_byte() -> None:
    limits = {"temperature_c": Limits("temperature_c", -45.0, 90.0)}
    chamber, port = scripted([], limits=limits)
    sent = len(port.written)
    with pytest.raises(LimitError, match="outside the limits"):
        chamber.set_setpoint_c(120.0)
    with pytest.raises(LimitError):
        chamber.set_setpoint_c(float("nan"))
    assert len(port.written) == sent


def test_exception_replies_are_typed_and_not_retried() -> None:
    chamber, _ = scripted([(READ_PV, BAD_REGISTER), (SET_25, BAD_VALUE)])
    with pytest.raises(ModbusExceptionReply, match="illegal data address") as caught:
        chamber.read_temperature_c()
    assert caught.value.code == 2
    with pytest.raises(ModbusExceptionReply, match="illegal data value"):
        chamber.set_setpoint_c(25.0)
    assert chamber.link.faults == []


def test_bad_crc_and_silence_are_retried_then_raised() -> None:
    corrupt = PV_25_3[:-1] + b"\x00"
    chamber, _ = scripted([(READ_PV, corrupt), (READ_PV, PV_25_3)])
    assert chamber.read_temperature_c() == pytest.approx(25.3)
    assert "ProtocolError" in chamber.link.faults[0]
    chamber, _ = scripted([(READ_PV, b"")] * 3)
    with pytest.raises(InstrumentTimeout):
        chamber.read_temperature_c()
    assert len(chamber.link.faults) == 3


def test_ramp_limit_steps_the_setpoint_on_the_clock() -> None:
    limits = {"temperature_c": Limits("temperature_c", -45.0, 90.0, max_rate_per_min=3.0)}
    read_sp = H("01 03 01 2C 00 01 44 3F")
    steps = [(H(f"01 06 01 2C {raw:04X}"), None) for raw in (255, 260, 265, 270, 275, 280)]
    script = [(read_sp, H("01 03 02 00 FA 38 07"))]  # SP = 25.0
    for frame, _ in steps:
        full = frame + crc16_modbus(frame)
        script.append((full, full))
    chamber, port = scripted(script, limits=limits)
    start = chamber.clock.now()
    chamber.set_setpoint_c(28.0)  # 3 K at 3 K/min: 0.5 K every 10 s, one minute in all
    assert chamber.clock.now() - start == pytest.approx(60.0, abs=0.1)  # + the 4 ms RTU silent gap per frame
    assert not port.script


def test_a_busy_slave_is_retried_and_a_cut_reply_is_garbled_not_silent() -> None:
    busy = H("01 83 06") + crc16_modbus(H("01 83 06"))  # exception 6: slave device busy
    chamber, _ = scripted([(READ_PV, busy), (READ_PV, PV_25_3[:4]), (READ_PV, PV_25_3)])
    assert chamber.read_temperature_c() == pytest.approx(25.3)
    assert "InstrumentTimeout" in chamber.link.faults[0] and "busy" in chamber.link.faults[0]
    assert "ProtocolError" in chamber.link.faults[1] and "cut short" in chamber.link.faults[1]


def test_an_exception_reply_costs_no_read_timeout() -> None:
    lab = stand_in_lab()
    with labqsim_serial("f4-exception", WatlowF4Emulator(lab, "chamber")) as url:
        link = SerialLink(url, name="chamber", clock=lab.clock, timeout_s=0.5)
        chamber = WatlowF4(link, name="chamber", clock=lab.clock)
        start = lab.clock.now()
        with pytest.raises(ModbusExceptionReply, match="illegal data address"):
            chamber._read(NO_REGISTER)
        assert lab.clock.now() - start < 0.05  # 8 + 5 bytes at 9600 baud and the silent gap, not 0.5 s


def _minimalmodbus_session(port: Any, air_c: float) -> None:
    """What a third-party master does against a chamber whose air is near `air_c`: single and block reads
    (100-101, 100-108, the input setup 600-628, the clock 1916-1921), single and block writes (SP1, the
    range 602-603, the clock), and the exceptions of a missing, an invalid and a read-only register."""
    import minimalmodbus

    f4 = minimalmodbus.Instrument(port, 1, mode=minimalmodbus.MODE_RTU)
    assert f4.read_register(100, 1, signed=True) == pytest.approx(air_c, abs=0.5)
    pv, error = f4.read_registers(100, 2)  # PV and the input-1 error flag in one frame
    assert pv == pytest.approx(10 * air_c, abs=5) and error == 0
    block = f4.read_registers(100, 9)  # 100-108: alarm 1, power, inputs 2 and 3, alarm 2 in between
    assert block[1:3] == [0, 0] and block[4:7] == [0, 0, 0] and block[8] == 0
    setup = f4.read_registers(600, 29)
    assert (setup[0], setup[6], setup[8], setup[10], setup[20]) == (0, 1, 0, 4, 4)  # TC, 1 decimal, °C, off
    f4.write_register(300, -40.0, 1, functioncode=6, signed=True)
    assert f4.read_register(300, 1, signed=True) == -40.0
    f4.write_registers(602, [-600 & 0xFFFF, 1500])  # the range -60.0 .. 150.0 °C in one frame
    assert f4.read_registers(602, 2) == [-600 & 0xFFFF, 1500]
    f4.write_registers(1916, [13, 45, 10, 3, 15, 2024])
    hour, minute, second, month, day, year = f4.read_registers(1916, 6)
    assert (hour, minute, month, day, year) == (13, 45, 3, 15, 2024) and 10 <= second <= 12
    with pytest.raises(minimalmodbus.IllegalRequestError):
        f4.read_register(NO_REGISTER)
    with pytest.raises(minimalmodbus.IllegalRequestError):
        f4.write_registers(1919, [2, 30])  # 30 February
    with pytest.raises(minimalmodbus.IllegalRequestError):
        f4.write_register(600, 1)  # the input setup is read-only here


def test_minimalmodbus_reads_and_writes_the_emulator() -> None:
    import serial

    lab = stand_in_lab()
    with labqsim_serial("f4-minimalmodbus", WatlowF4Emulator(lab, "chamber")) as url:
        port = serial.serial_for_url(url, baudrate=9600, timeout=0.5)
        _minimalmodbus_session(port, lab.chamber.air_temperature_c())
        port.close()


@pytest.mark.parametrize(
    ("alarm1", "alarm2", "messages"),
    [
        (0, 0, ()),
        (9, 10, ()),  # waiting for in range, disabled: no alarm
        (1, 0, ("alarm 1: high",)),
        (4, 11, ("alarm 1: low, latched", "alarm 2: error")),
        (12, 0, ("alarm 1: status code 12",)),  # outside Watlow's list: flagged, never taken for none
    ],
)
def test_alarm_status_codes(alarm1: int, alarm2: int, messages: tuple[str, ...]) -> None:
    def reply(value: int) -> bytes:
        frame = H("01 03 02") + value.to_bytes(2, "big")
        return frame + crc16_modbus(frame)

    read = {r: H("01 03") + r.to_bytes(2, "big") + H("00 01") for r in (102, 106, 200, 2000)}
    script = [
        (f + crc16_modbus(f), reply(v))
        for f, v in ((read[102], alarm1), (read[106], alarm2), (read[200], 0), (read[2000], 1))
    ]
    chamber, port = scripted(script)
    status = chamber.status()
    assert status.messages == messages and status.alarm is bool(messages) and status.mode == "CONSTANT"
    assert not port.script


# --- every reply: nothing escapes but typed errors -----------------------------------------------
@settings(max_examples=40, deadline=None)
@given(st.binary(max_size=12))
def test_any_reply_raises_only_typed_errors(junk: bytes) -> None:
    chamber, _ = scripted([(READ_PV, junk), (READ_PV, b""), (READ_PV, b"")])
    with contextlib.suppress(ModbusExceptionReply, ProtocolError, InstrumentTimeout):
        value = chamber.read_temperature_c()
        assert -3276.8 <= value <= 3276.7


@settings(max_examples=25, deadline=None)
@given(st.binary(min_size=3, max_size=5))
def test_any_reply_with_a_good_crc(body: bytes) -> None:
    frame = body + crc16_modbus(body)
    chamber, _ = scripted([(READ_PV, frame), (READ_PV, b""), (READ_PV, b"")])
    with contextlib.suppress(InstrumentError):
        chamber.read_temperature_c()


# --- emulator against literal frames -------------------------------------------------------------
def stand_in_lab() -> StandInChamberLab:
    """The chamber the literal lines below read: air at 25.3 °C, set point 23 °C."""
    return StandInChamberLab(setpoint_c=23.0, air_c=25.3)


def test_crc_matches_the_documented_frames() -> None:
    for frame in (READ_PV, PV_25_3, PV_MINUS_40, SET_25, SET_MINUS_40, BAD_REGISTER, BAD_VALUE):
        assert crc16_modbus(frame[:-2]) == frame[-2:]


def test_emulator_documented_frames() -> None:
    lab = stand_in_lab()
    f4 = WatlowF4Emulator(lab, "chamber")
    assert f4.feed(READ_PV) == PV_25_3
    lab.chamber.air_c = -40.0
    assert f4.feed(READ_PV) == PV_MINUS_40
    assert f4.feed(SET_25) == SET_25 and lab.chamber.setpoint_c == 25.0
    assert f4.feed(SET_MINUS_40) == SET_MINUS_40 and lab.chamber.setpoint_c == -40.0
    bad_read = H("01 03 75 30 00 01") + crc16_modbus(H("01 03 75 30 00 01"))  # register 30000: none
    assert f4.feed(bad_read) == BAD_REGISTER
    too_hot = H("01 06 01 2C 27 10")  # 1000.0 °C, beyond the set-point range
    assert f4.feed(too_hot + crc16_modbus(too_hot)) == BAD_VALUE


def test_emulator_framing_crc_addresses_and_functions() -> None:
    lab = stand_in_lab()
    f4 = WatlowF4Emulator(lab, "chamber")
    assert f4.feed(READ_PV[:-1] + b"\x00") == b""  # bad CRC: no reply
    assert f4.feed(READ_PV[:3]) + f4.feed(READ_PV[3:]) == PV_25_3  # split frame
    f4.feed(READ_PV[:5])
    lab.clock.advance(0.1)  # the rest never came: the gap drops the partial frame
    assert f4.feed(READ_PV) == PV_25_3
    other = H("02 03 00 64 00 01")
    assert f4.feed(other + crc16_modbus(other)) == b""  # another slave's frame
    broadcast = H("00 06 01 2C 00 FA")
    assert f4.feed(broadcast + crc16_modbus(broadcast)) == b"" and lab.chamber.setpoint_c == 25.0
    unknown = H("01 2B 0E 01 00")
    assert f4.feed(unknown + crc16_modbus(unknown)) == H("01 AB 01") + crc16_modbus(H("01 AB 01"))
    write_pv = H("01 06 00 64 00 01")
    assert f4.feed(write_pv + crc16_modbus(write_pv))[1:3] == H("86 02")  # read-only register
    multi = H("01 10 01 2C 00 01 02 01 2C")  # function 16: SP1 = 30.0
    assert f4.feed(multi + crc16_modbus(multi)) == H("01 10 01 2C 00 01") + crc16_modbus(H("01 10 01 2C 00 01"))
    assert lab.chamber.setpoint_c == 30.0
    block = H("01 03 75 2F 00 03")  # 29999..30001: none of them exists
    assert f4.feed(block + crc16_modbus(block))[1:3] == H("83 02")
    big = H("01 03 00 64 00 7E")  # 126 registers: more than a read may ask
    assert f4.feed(big + crc16_modbus(big))[1:3] == H("83 03")


def test_emulator_units_decimals_alarms_and_conditioning() -> None:
    lab = stand_in_lab()
    f4 = WatlowF4Emulator(lab, "chamber")
    fahrenheit = H("01 06 03 85 00 00")
    assert f4.feed(fahrenheit + crc16_modbus(fahrenheit)) == fahrenheit + crc16_modbus(fahrenheit)
    assert f4.read_register(100) == 775  # 25.3 °C = 77.54 °F, one decimal
    lab.chamber.alarms.append("high limit")
    assert f4.read_register(102) == 1
    f4.write_register(2000, 0)
    assert lab.chamber.mode == "STANDBY" and f4.read_register(2000) == 0


def read_frame(first: int, count: int = 1) -> bytes:
    frame = H("01 03") + first.to_bytes(2, "big") + count.to_bytes(2, "big")
    return frame + crc16_modbus(frame)


def words(reply: bytes) -> list[int]:
    """The signed values of a function-03 reply (after checking its CRC)."""
    assert crc16_modbus(reply[:-2]) == reply[-2:] and reply[1] == 3, hex_bytes(reply)
    return [int.from_bytes(reply[3 + 2 * i : 5 + 2 * i], "big", signed=True) for i in range(reply[2] // 2)]


def test_emulator_answers_the_block_100_108() -> None:
    # docs/instruments/watlow_f4.md#block-reads-and-inactive-registers: a block of existing registers is one
    # reply; inputs 2 and 3 of a temperature-only chamber are inactive and read 0.
    lab = stand_in_lab()  # air 25.3 °C, set point 23.0 °C, ambient 22 °C: the loop cools a little
    f4 = WatlowF4Emulator(lab, "chamber")
    assert words(f4.feed(read_frame(100, 2))) == [253, 0]
    block = words(f4.feed(read_frame(100, 9)))
    assert block[:3] == [253, 0, 0] and block[3] == 0 and block[4:7] == [0, 0, 0] and block[8] == 0
    assert block[7] == 2233  # cooling (1B): 100 % x ((23.0 - 25.3) / 10 + (23.0 - 22.0) / 150), in 0.01 %
    lab.chamber.setpoint_c = 60.0
    assert words(f4.feed(read_frame(103, 5)))[0::4] == [10000, 0]  # far below the set point: full heat
    lab.chamber.mode = "STANDBY"
    assert words(f4.feed(read_frame(103, 5)))[0::4] == [0, 0]  # control off: no output


@pytest.mark.parametrize(
    ("text", "error", "status"), [("high limit", 0, 1), ("low limit", 0, 2), ("sensor break", 1, 11)]
)
def test_emulator_alarm_status_follows_the_world(text: str, error: int, status: int) -> None:
    lab = stand_in_lab()
    f4 = WatlowF4Emulator(lab, "chamber")
    lab.chamber.alarms.append(text)
    assert words(f4.feed(read_frame(101, 2))) == [error, status]


def test_emulator_input_setup_600_628() -> None:
    f4 = WatlowF4Emulator(stand_in_lab(), "chamber", range_c=(-60.0, 150.0), sensor_type=1)
    setup = words(f4.feed(read_frame(600, 29)))
    named = {600: 1, 602: -600, 603: 1500, 606: 1, 608: 0, 610: 4, 616: 1, 620: 4, 626: 1}
    assert {600 + i: v for i, v in enumerate(setup) if v} == {r: v for r, v in named.items() if v}
    for register in (600, 608, 610, 612, 601):  # setup read-only here; an inactive input's range too
        frame = H("01 06") + register.to_bytes(2, "big") + H("00 01")
        assert f4.feed(frame + crc16_modbus(frame))[1:3] == H("86 02"), register
    assert f4.feed(read_frame(629))[1:3] == H("83 02")  # past input 3's setup: no register


def test_emulator_clock_events_and_terminate() -> None:
    lab = stand_in_lab()
    f4 = WatlowF4Emulator(lab, "chamber", clock_start="2024-03-15T13:45:10")
    assert words(f4.feed(read_frame(1916, 6))) == [13, 45, 10, 3, 15, 2024]
    lab.clock.advance(3600 + 65)
    assert words(f4.feed(read_frame(1916, 6))) == [14, 46, 15, 3, 15, 2024]
    new_year = H("01 10 07 7C 00 06 0C 00 17 00 3B 00 3B 00 0C 00 1F 07 E8")  # 23:59:59 on 12/31/2024
    assert f4.feed(new_year + crc16_modbus(new_year))[:6] == H("01 10 07 7C 00 06")
    lab.clock.advance(1.0)
    assert words(f4.feed(read_frame(1916, 6))) == [0, 0, 0, 1, 1, 2025]
    feb_30 = H("01 10 07 7F 00 02 04 00 02 00 1E")  # month 2, day 30 together: no such date
    assert f4.feed(feb_30 + crc16_modbus(feb_30))[1:3] == H("90 03")
    assert words(f4.feed(read_frame(1919, 3))) == [1, 1, 2025]  # unchanged
    f4.write_register(1916, 8)
    assert f4.read_register(1916) == 8
    f4.write_register(2070, 1)  # event 8 (the compressor on TestEquity chambers)
    assert f4.read_register(2070) == 1
    with pytest.raises(Refused):
        f4.read_register(2080)  # there is no event 9
    f4.write_register(1217, 1)  # terminate profile: done at once, the register reads 0 again
    assert f4.read_register(1217) == 0


def test_emulator_block_write_is_checked_whole() -> None:
    lab = stand_in_lab()
    f4 = WatlowF4Emulator(lab, "chamber")
    sp_and_missing = H("01 10 01 2C 00 02 04 01 2C 00 00")  # 300 (SP1) and 301, which does not exist
    assert f4.feed(sp_and_missing + crc16_modbus(sp_and_missing))[1:3] == H("90 02")
    assert lab.chamber.setpoint_c == 23.0  # nothing written


# --- driver against emulator, in process (labqsim://) -------------------------------------------
def test_driver_against_emulator_in_process() -> None:
    from labq.sim_instruments.world.lab import Lab

    lab = Lab.for_tests(VirtualClock(), seed=4)
    with labqsim_serial("f4-test", WatlowF4Emulator(lab, "chamber")) as url:
        link = SerialLink(url, name="chamber", clock=lab.clock, timeout_s=0.5)
        limits = {"temperature_c": Limits("temperature_c", -45.0, 90.0)}
        chamber = WatlowF4(link, name="chamber", clock=lab.clock, limits=limits, safe_temperature_c=23.0)
        chamber.set_setpoint_c(40.0)
        assert chamber.read_setpoint_c() == pytest.approx(40.0)
        lab.clock.sleep(3 * 3600)
        assert chamber.read_temperature_c() == pytest.approx(40.0, abs=0.5)  # settled within the noise
        assert chamber.status().mode == "CONSTANT"
        chamber.set_conditioning(False)
        assert chamber.status().mode == "STANDBY" and lab.chamber.mode == "STANDBY"
        chamber.safe_state()
        assert lab.chamber.setpoint_c == pytest.approx(23.0)
        with pytest.raises(ModbusExceptionReply):
            chamber._write(100, 0)
        snap = chamber.snapshot()
        assert snap["decimals"] == 1 and snap["units"] == "C"


@settings(max_examples=80, deadline=None)
@given(st.lists(st.binary(max_size=12), max_size=4))
def test_emulator_survives_any_bytes(chunks: list[bytes]) -> None:
    lab = stand_in_lab()
    f4 = WatlowF4Emulator(lab, "chamber")
    for chunk in chunks:
        assert isinstance(f4.feed(chunk), bytes)
    lab.clock.advance(0.5)  # a silent gap, as a host's timeout before its retry
    assert f4.feed(READ_PV) == PV_25_3


def test_chamber_faults_reach_the_world_and_the_wire() -> None:
    from labq.sim_instruments.world.lab import Lab

    lab = Lab.for_tests(VirtualClock(), seed=5)
    f4 = WatlowF4Emulator(lab, "chamber", faults={"alarm_at_s": 600.0, "max_reachable_c": 30.0})
    f4.write_register(300, 400)  # 40.0 °C: beyond what this chamber can reach
    lab.clock.sleep(590.0)
    assert f4.read_register(102) == 0 and f4.read_register(100) < 310  # never past 31 °C
    lab.clock.sleep(20.0)
    assert f4.read_register(102) == 1 and f4.read_register(2000) == 0  # the alarm tripped control off
    with pytest.raises(TypeError, match="unknown chamber fault"):
        WatlowF4Emulator(lab, "chamber", faults={"alarm_at": 1.0})


# --- faults in process, and the real stack against `labq sim serve` -----------------------------
@pytest.mark.parametrize(
    "faults", [{"disconnect_after_writes": 4}, {"timeout_probability": 0.2}, {"corrupt_byte_probability": 0.02}]
)
def test_link_faults_end_in_a_retry_or_a_typed_error(faults: dict[str, Any]) -> None:
    lab = stand_in_lab()
    with labqsim_serial("f4-faults", WatlowF4Emulator(lab, "chamber"), faults, seed=3) as url:
        link = SerialLink(url, name="chamber", clock=lab.clock, timeout_s=0.2, retry=RetryPolicy(4, 0.05, 2.0))
        chamber = WatlowF4(link, name="chamber", clock=lab.clock)
        good = 0
        for _ in range(20):
            start = lab.clock.now()
            with contextlib.suppress(InstrumentError):
                good += chamber.read_temperature_c() == pytest.approx(25.3)  # CRC: never a wrong value
            assert lab.clock.now() - start <= link.retry.worst_case_s(0.2) + 0.5
        assert good >= 17 and link.faults


SERVE_BENCH = """
[bench]
name = "F4 over loopback TCP"
clock = "scaled"
time_scale = 1.0
[simulation]
seed = 5
[instruments.chamber]
driver = "watlow_f4"
port = "socket://127.0.0.1:0"
"""


def test_driver_against_labq_sim_serve(tmp_path: Any) -> None:
    with sim_serve(tmp_path / "bench.toml", SERVE_BENCH) as served:  # SIGTERM on leaving, checks exit 0
        entry, clock = served["instruments"]["chamber"], served_clock(served)
        assert entry["model"] == "Watlow F4"
        link = SerialLink(entry["serial_url"], name="chamber", clock=clock, timeout_s=0.3)  # an exception
        # reply is shorter than minimalmodbus expects, so it waits out the timeout once
        chamber = WatlowF4(link, name="chamber", clock=clock)
        assert chamber.read_temperature_c() == pytest.approx(22.0, abs=0.5)  # the world starts at 22 °C
        chamber.set_setpoint_c(-40.0)
        assert chamber.read_setpoint_c() == -40.0
        with pytest.raises(ModbusExceptionReply, match="illegal data value"):
            chamber.set_setpoint_c(500.0)
        assert chamber.status().mode == "CONSTANT" and link.faults == []
        chamber.safe_state()
        assert chamber.read_setpoint_c() == 25.0
        chamber.close()


def test_minimalmodbus_against_labq_sim_serve(tmp_path: Any) -> None:
    import serial

    with sim_serve(tmp_path / "bench.toml", SERVE_BENCH) as served:  # SIGTERM on leaving, checks exit 0
        port = serial.serial_for_url(served["instruments"]["chamber"]["serial_url"], baudrate=9600, timeout=1.0)
        _minimalmodbus_session(port, 22.0)  # the world starts at 22 °C
        port.close()

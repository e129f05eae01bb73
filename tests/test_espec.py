"""Espec (SU/SH): driver against literal lines, emulator against literal lines, then both in process.

Literal exchanges are those of docs/instruments/espec.md (Espec EHS manual §1.3 and its RS-485
examples, ChamberConnectLibrary, ATWG's SH-641 dialog): `TEMP, S20.0` -> `OK:TEMP, S20.0`, `TEMP?` ->
`26.4,0.0,140.0,-50.0`, `MON?` -> `24.1,,CONSTANT,0`, `TYPE?` -> `T,T,S2,160.0`, `1,MON?` ->
`24.1,100,CONSTANT,0`, `NA:CMD ERR`, `NA:DATA OUT OF RANGE`.
"""

from __future__ import annotations

import contextlib
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from labq.drivers.espec import Espec, EspecRefused, parse_alarm, parse_mode, parse_mon, parse_temp
from labq.drivers.instrument import MalformedReply
from labq.drivers.link import RetryPolicy, SerialLink
from labq.sim_instruments.emulators.espec import EspecEmulator
from support import PortLink, ScriptedPort, StandInChamberLab, labqsim_serial, served_clock, sim_serve

from labq.clock import VirtualClock
from labq.errors import InstrumentError, InstrumentTimeout, LimitError
from labq.limits import Limits
from labq.roles import TemperatureChamber


def scripted(script: list[tuple[bytes, bytes]], **kw: Any) -> tuple[Espec, ScriptedPort]:
    clock = VirtualClock()
    port = ScriptedPort(script)
    return Espec(PortLink(port, clock, "chamber"), name="chamber", clock=clock, **kw), port


# --- driver against literal lines ----------------------------------------------------------------
def test_monitor_lines_from_the_manual() -> None:
    chamber, port = scripted(
        [
            (b"TEMP?\r\n", b"26.4,0.0,140.0,-50.0\r\n"),
            (b"MON?\r\n", b"24.1,,CONSTANT,0\r\n"),
            (b"TYPE?\r\n", b"T,T,S2,160.0\r\n"),
            (b"ROM?\r\n", b"P1.10\r\n"),
        ]
    )
    assert chamber.read_temperature_c() == pytest.approx(26.4)
    status = chamber.status()
    assert status.mode == "CONSTANT" and not status.alarm
    assert chamber.identify() == "Espec,T,T,S2,160.0,ROM P1.10"
    assert not port.script and isinstance(chamber, TemperatureChamber)


def test_setpoint_is_echoed_and_checked() -> None:
    chamber, port = scripted([(b"TEMP, S20.0\r\n", b"OK:TEMP, S20.0\r\n")])  # manual: the OK: echo
    chamber.set_setpoint_c(20.0)
    assert not port.script
    # An echo of another value is a garbled exchange: retried, then accepted.
    chamber, port = scripted(
        [
            (b"TEMP, S20.0\r\n", b"OK:TEMP, S2O.0\r\n"),
            (b"TEMP, S20.0\r\n", b"OK:TEMP,S20.0\r\n"),  # no space after the comma is the same command
        ]
    )
    chamber.set_setpoint_c(20.0)
    assert len(chamber.link.faults) == 1 and not port.script


def test_na_replies_are_typed_and_not_retried() -> None:
    chamber, _ = scripted([(b"TEMP, S200.0\r\n", b"NA:DATA OUT OF RANGE\r\n"), (b"HUMI?\r\n", b"NA:CMD ERR\r\n")])
    with pytest.raises(EspecRefused, match="DATA OUT OF RANGE") as caught:
        chamber.set_setpoint_c(200.0)
    assert caught.value.message == "DATA OUT OF RANGE"
    with pytest.raises(EspecRefused, match="CMD ERR"):
        chamber.query("HUMI?")
    assert chamber.link.faults == []


def test_limits_refuse_before_any_byte_and_safe_state() -> None:
    limits = {"temperature_c": Limits("temperature_c", -45.0, 90.0)}
    chamber, port = scripted([(b"MODE, STANDBY\r\n", b"OK:MODE, STANDBY\r\n")], limits=limits)
    with pytest.raises(LimitError):
        chamber.set_setpoint_c(95.0)
    with pytest.raises(LimitError):
        chamber.set_mode("RUN")
    assert port.written == []
    chamber.safe_state()
    assert not port.script


def test_rs485_in_the_manuals_form() -> None:
    # EHS manual §1.3 and Table 3.3: the address goes in front of each command; a monitor reply is bare
    # data, a setting reply is OK: with the address and the command, an error NA: alone.
    chamber, port = scripted(
        [
            (b"3,MON?\r\n", b"24.1,100,OFF,2\r\n"),
            (b"3,ALARM?\r\n", b"2,3,10\r\n"),
            (b"3,MODE, STANDBY\r\n", b"OK:3,MODE,STANDBY\r\n"),
            (b"3,TEMP, S300.0\r\n", b"NA:DATA OUT OF RANGE\r\n"),
        ],
        address=3,
    )
    status = chamber.status()
    assert status.alarm and status.mode == "OFF" and status.messages == ("alarm code 3", "alarm code 10")
    chamber.set_mode("STANDBY")
    with pytest.raises(EspecRefused, match="DATA OUT OF RANGE"):
        chamber.set_setpoint_c(300.0)
    assert not port.script


def test_rs485_echo_of_another_address_or_none_is_garbled() -> None:
    chamber, port = scripted(
        [
            (b"3,MODE, STANDBY\r\n", b"OK:MODE, STANDBY\r\n"),  # the address missing from the echo
            (b"3,MODE, STANDBY\r\n", b"OK:2,MODE, STANDBY\r\n"),  # another chamber's
            (b"3,MODE, STANDBY\r\n", b"OK:3,MODE, STANDBY\r\n"),
        ],
        address=3,
    )
    chamber.set_mode("STANDBY")
    assert len(chamber.link.faults) == 2 and not port.script


@pytest.mark.parametrize(
    ("reply", "mode"),
    [("0", "CONSTANT"), ("1", "RUN"), ("STANDBY", "STANDBY"), ("RUN PAUSE", "RUN PAUSE"),
     ("RMT RUN END HOLD", "RMT RUN END HOLD")],
)  # fmt: skip
def test_mode_names_and_the_ehs_codes(reply: str, mode: str) -> None:
    # EHS Table 3.9: MODE? answers 0 (constant mode) or 1 (program mode); the SCP-220 / P-300 a name.
    assert parse_mode(reply) == mode


def test_silence_is_a_bounded_timeout() -> None:
    chamber, _ = scripted([(b"TEMP?\r\n", b"")] * 3)
    with pytest.raises(InstrumentTimeout):
        chamber.read_temperature_c()
    assert len(chamber.link.faults) == 3


# --- every reply parser: nothing escapes but MalformedReply ---------------------------------------
@settings(max_examples=200, deadline=None)
@given(st.text(max_size=30) | st.text(alphabet="0123456789,.-+ CONSTANDBYF", max_size=24))
def test_parsers_raise_only_malformed_reply(reply: str) -> None:
    for parse in (parse_temp, parse_mon, parse_alarm, parse_mode):
        with contextlib.suppress(MalformedReply):
            parse(reply)


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=24))
def test_driver_with_any_reply_raises_only_typed_errors(junk: bytes) -> None:
    chamber, _ = scripted([(b"TEMP?\r\n", junk + b"\r\n")] + [(b"TEMP?\r\n", b"")] * 2)
    with contextlib.suppress(InstrumentError):
        chamber.read_temperature_c()


# --- emulator against literal lines --------------------------------------------------------------
def stand_in_lab() -> StandInChamberLab:
    """The chamber the literal lines below read: air at 26.4 °C, set point 0 °C."""
    return StandInChamberLab(setpoint_c=0.0, air_c=26.4)


def test_emulator_manual_lines() -> None:
    lab = stand_in_lab()
    espec = EspecEmulator(lab, "chamber", range_c=(-50.0, 140.0))
    assert espec.feed(b"TEMP?\r\n") == b"26.4,0.0,140.0,-50.0\r\n"
    assert espec.feed(b"TEMP, S20.0\r\n") == b"OK:TEMP, S20.0\r\n" and lab.chamber.setpoint_c == 20.0
    assert espec.feed(b"TEMP,S25.0 H60.0 L-45.0\r\n") == b"OK:TEMP,S25.0 H60.0 L-45.0\r\n"
    assert espec.feed(b"TEMP?\r\n") == b"26.4,25.0,60.0,-45.0\r\n"
    assert espec.feed(b"MON?\r\n") == b"26.4,,CONSTANT,0\r\n"
    assert espec.feed(b"TYPE?\r\n") == b"T,S2,140.0\r\n"  # temperature-only: three fields
    assert espec.feed(b"MODE, STANDBY\r\n") == b"OK:MODE, STANDBY\r\n" and lab.chamber.mode == "STANDBY"
    assert espec.feed(b"MODE?\r\n") == b"STANDBY\r\n"


def test_emulator_errors() -> None:
    lab = stand_in_lab()
    espec = EspecEmulator(lab, "chamber")
    assert espec.feed(b"FOO?\r\n") == b"NA:CMD ERR\r\n"
    assert espec.feed(b"FOO, 1\r\n") == b"NA:CMD ERR\r\n"
    assert espec.feed(b"TEMP, X20\r\n") == b"NA:PARA ERR\r\n"
    assert espec.feed(b"TEMP, S200.0\r\n") == b"NA:DATA OUT OF RANGE\r\n"
    assert espec.feed(b"TEMP, S50.0 H40.0\r\n") == b"NA:DATA OUT OF RANGE\r\n"  # SP above its alarm limit
    assert espec.feed(b"MODE, RUN\r\n") == b"NA:PARA ERR\r\n"
    assert espec.feed(b"HUMI?\r\n") == b"NA:CONT NOT READY-1\r\n"
    assert lab.chamber.setpoint_c == 0.0  # nothing refused changed the world
    lab.chamber.alarms.extend(["high limit", "refrigerator"])
    assert espec.feed(b"ALARM?\r\n") == b"2,3,10\r\n"
    assert espec.feed(b"POWER, OFF\r\n") == b"OK:POWER, OFF\r\n" and lab.chamber.mode == "OFF"


def test_emulator_rs485_addressing() -> None:
    espec = EspecEmulator(stand_in_lab(), "chamber", address=2)
    assert espec.feed(b"2,TEMP?\r\n") == b"26.4,0.0,150.0,-60.0\r\n"  # monitor: bare data
    assert espec.feed(b"2,MODE, STANDBY\r\n") == b"OK:2,MODE, STANDBY\r\n"  # setting: address and command
    assert espec.feed(b"2,FOO?\r\n") == b"NA:CMD ERR\r\n"
    assert espec.feed(b"1,TEMP?\r\n") == b""  # another address: silence
    assert espec.feed(b"TEMP?\r\n") == b""


def test_emulator_monitor_commands_of_the_p300_and_scp220_lists() -> None:
    lab = stand_in_lab()
    espec = EspecEmulator(lab, "chamber", clock_start="2024-03-15T13:45:10")
    ask = lambda line: espec.feed(line + b"\r\n")  # noqa: E731
    assert ask(b"KEYPROTECT?") == b"OFF\r\n"
    assert ask(b"SRQ?") == ask(b"MASK?") == b"00000000\r\n"
    assert ask(b"DATE?") == b"24.03/15\r\n" and ask(b"TIME?") == b"13:45:10\r\n"
    lab.clock.advance(3600 * 24 + 61)
    assert ask(b"DATE?") == b"24.03/16\r\n" and ask(b"TIME?") == b"13:46:11\r\n"
    assert ask(b"ROM?,DISP").endswith(b"\r\n") and not ask(b"ROM?,DISP").startswith(b"NA:")
    assert ask(b"MON?,DETAIL") == ask(b"MODE?,DETAIL") == b"NA:PARA ERR\r\n"  # the SCP-220 has no DETAIL
    assert ask(b"CONSTANT SET?,TEMP") == b"0.0,ON\r\n"
    assert ask(b"CONSTANT SET?,HUMI") == ask(b"TEMP PTC?") == b"NA:CONT NOT READY-1\r\n"  # no humidity, PTCON
    assert ask(b"PRGM USE?,RAM") == ask(b"TIMER ON?") == b"0\r\n"  # no programs, no timers
    assert ask(b"PRGM MON?") == b"NA:CONT NOT READY-2\r\n"  # no program running
    assert ask(b"PRGM DATA?,RAM:1") == b"NA:DATA NOT READY\r\n"
    p300 = EspecEmulator(lab, "chamber", controller="P-300")
    assert p300.feed(b"MON?,DETAIL\r\n") == b"26.4,,CONSTANT,0\r\n"
    assert p300.feed(b"MODE?,DETAIL\r\n") == b"CONSTANT\r\n"


def test_emulator_settings_of_the_lists() -> None:
    lab = stand_in_lab()
    espec = EspecEmulator(lab, "chamber", clock_start="2024-03-15T13:45:10")
    ask = lambda line: espec.feed(line + b"\r\n")  # noqa: E731
    assert ask(b"KEYPROTECT,ON") == b"OK:KEYPROTECT,ON\r\n" and ask(b"KEYPROTECT?") == b"ON\r\n"
    assert ask(b"KEYPROTECT,off") == b"OK:KEYPROTECT,off\r\n" and ask(b"KEYPROTECT?") == b"OFF\r\n"
    assert ask(b"MASK,01010010") == b"OK:MASK,01010010\r\n" and ask(b"MASK?") == b"01010010\r\n"
    assert ask(b"MASK,0101") == b"NA:PARA ERR\r\n"
    assert ask(b"DATE,25.1/2. THU") == b"OK:DATE,25.1/2. THU\r\n" and ask(b"DATE?") == b"25.01/02\r\n"
    assert ask(b"TIME,8:5:0") == b"OK:TIME,8:5:0\r\n" and ask(b"TIME?") == b"08:05:00\r\n"
    assert ask(b"DATE,25.2/30") == b"NA:DATA OUT OF RANGE\r\n"
    lab.chamber.alarms.append("high limit")
    assert ask(b"MODE, STANDBY") == b"OK:MODE, STANDBY\r\n"
    assert ask(b"SRQ?") == b"01010000\r\n"  # an alarm, a change of state
    lab.chamber.alarms.clear()
    assert ask(b"SRQ,RESET") == b"OK:SRQ,RESET\r\n" and ask(b"SRQ?") == b"00000000\r\n"
    assert ask(b"PRGM,RUN,RAM:1,STEP1") == b"NA:DATA NOT READY\r\n"  # no program 1 is stored
    assert ask(b"PRGM,PAUSE") == ask(b"PRGM,END,STANDBY") == b"NA:CONT NOT READY-2\r\n"
    assert ask(b"MODE,RUN1") == b"NA:DATA NOT READY\r\n"
    assert ask(b"POWER,off") == b"OK:POWER,off\r\n" and lab.chamber.mode == "OFF"
    assert ask(b"KEYPROTECT,ON") == b"NA:CONT NOT READY-4\r\n"  # no key lock while the controller is off


@settings(max_examples=80, deadline=None)
@given(st.binary(max_size=40))
def test_emulator_survives_any_bytes(data: bytes) -> None:
    espec = EspecEmulator(stand_in_lab(), "chamber")
    assert isinstance(espec.feed(data), bytes)
    assert espec.feed(b"\r\nMODE?\r\n").endswith(b"\r\n")


# --- driver against emulator, in process (labqsim://) -------------------------------------------
def test_driver_against_emulator_in_process() -> None:
    from labq.sim_instruments.world.lab import Lab

    lab = Lab.for_tests(VirtualClock(), seed=7)
    with labqsim_serial("espec-test", EspecEmulator(lab, "chamber", faults={"alarm_at_s": 7200})) as url:
        link = SerialLink(url, name="chamber", clock=lab.clock, timeout_s=0.5)
        limits = {"temperature_c": Limits("temperature_c", -45.0, 90.0, max_rate_per_min=3.0)}
        chamber = Espec(link, name="chamber", clock=lab.clock, limits=limits, safe_mode="STANDBY")
        start = lab.clock.now()
        chamber.set_setpoint_c(-10.0)  # from 22 °C at 3 K/min: about 10.7 minutes of stepping
        # 64 steps plus their wire time at 9600 baud (~30 ms per exchange): never faster than the limit
        assert 640.0 <= lab.clock.now() - start <= 640.0 + 64 * 0.05
        assert chamber.read_setpoint_c() == pytest.approx(-10.0)
        lab.clock.sleep(3600)
        assert chamber.read_temperature_c() == pytest.approx(-10.0, abs=0.5)
        assert chamber.status().mode == "CONSTANT"
        assert chamber.identify().startswith("Espec,T,S2,")
        lab.clock.sleep(3600)  # the scheduled alarm trips at 2 h
        status = chamber.status()
        assert status.alarm and status.mode == "OFF" and status.messages == ("alarm code 3",)
        chamber.safe_state()
        assert lab.chamber.mode == "STANDBY"
        assert chamber.snapshot()["setpoint_c"] == pytest.approx(-10.0)


def test_driver_against_emulator_over_rs485() -> None:
    lab = stand_in_lab()
    with labqsim_serial("espec-rs485", EspecEmulator(lab, "chamber", address=5)) as url:
        link = SerialLink(url, name="chamber", clock=lab.clock, timeout_s=0.2)
        chamber = Espec(link, name="chamber", clock=lab.clock, address=5)
        chamber.set_setpoint_c(30.0)
        assert chamber.read_setpoint_c() == 30.0 and lab.chamber.setpoint_c == 30.0
        chamber.set_mode("STANDBY")
        assert chamber.status().mode == "STANDBY" and chamber.read_mode() == "STANDBY"
        assert link.faults == []
        other = Espec(
            SerialLink(url, name="chamber", clock=lab.clock, timeout_s=0.2, retry=RetryPolicy(1, 0.0, 0.0)),
            name="chamber",
            clock=lab.clock,
            address=4,
        )
        with pytest.raises(InstrumentTimeout):  # nobody at address 4
            other.read_temperature_c()


# --- faults in process, and the real stack against `labq sim serve` -----------------------------
@pytest.mark.parametrize("faults", [{"disconnect_after_writes": 3}, {"timeout_probability": 0.2}])
def test_link_faults_end_in_a_retry_or_a_typed_error(faults: dict[str, Any]) -> None:
    lab = stand_in_lab()
    with labqsim_serial("espec-faults", EspecEmulator(lab, "chamber"), faults, seed=3) as url:
        link = SerialLink(url, name="chamber", clock=lab.clock, timeout_s=0.2, retry=RetryPolicy(4, 0.05, 2.0))
        chamber = Espec(link, name="chamber", clock=lab.clock)
        good = 0
        for _ in range(20):
            start = lab.clock.now()
            with contextlib.suppress(InstrumentError):
                good += chamber.read_temperature_c() == pytest.approx(26.4)
            assert lab.clock.now() - start <= link.retry.worst_case_s(0.2) + 0.5
        assert good >= 17 and link.faults


SERVE_BENCH = """
[bench]
name = "Espec over loopback TCP"
clock = "scaled"
time_scale = 1.0
[simulation]
seed = 5
[instruments.chamber]
driver = "espec"
port = "socket://127.0.0.1:0"
"""


def test_driver_against_labq_sim_serve(tmp_path: Any) -> None:
    with sim_serve(tmp_path / "bench.toml", SERVE_BENCH) as served:  # SIGTERM on leaving, checks exit 0
        entry, clock = served["instruments"]["chamber"], served_clock(served)
        assert entry["model"] == "Espec SU-262"
        link = SerialLink(entry["serial_url"], name="chamber", clock=clock, timeout_s=1.0)
        chamber = Espec(link, name="chamber", clock=clock)
        assert chamber.read_temperature_c() == pytest.approx(22.0, abs=0.5)
        chamber.set_setpoint_c(85.0)
        assert chamber.read_setpoint_c() == 85.0
        with pytest.raises(EspecRefused, match="DATA OUT OF RANGE"):
            chamber.set_setpoint_c(300.0)
        chamber.safe_state()
        assert chamber.status().mode == "STANDBY" and link.faults == []
        chamber.close()

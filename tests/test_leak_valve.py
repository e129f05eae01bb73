"""The simulated leak valve (simulation only): driver and emulator against the protocol documented at the
top of both modules, then the driver against the emulator in process, pumping a real simulated vacuum."""

from __future__ import annotations

import contextlib
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from labq.drivers.instrument import MalformedReply
from labq.drivers.leak_valve import LeakValve, ValveError, parse_error, parse_percent, parse_pressure
from labq.drivers.link import RetryPolicy, SerialLink
from labq.sim_instruments.emulators.leak_valve import LeakValveEmulator
from support import PortLink, ScriptedPort, labqsim_serial, served_clock, sim_serve

from labq.clock import VirtualClock
from labq.errors import InstrumentError, LimitError
from labq.limits import Limits
from labq.roles import PressureController, PressureGauge


def scripted(script: list[tuple[bytes, bytes]], **kw: Any) -> tuple[LeakValve, ScriptedPort]:
    clock = VirtualClock()
    port = ScriptedPort([(b"*CLS\n", b""), *script])
    return LeakValve(PortLink(port, clock, "valve"), name="valve", clock=clock, **kw), port


def test_driver_lines() -> None:
    valve, port = scripted(
        [
            (b"PRES:TARG 1.000000E+01\n", b""),
            (b"SYST:ERR?\n", b'0,"No error"\n'),
            (b"PRES:TARG?\n", b"1.000000E+01\n"),
            (b"PRES?\n", b"9.876543E+00\n"),
            (b"VALV?\n", b"12.50\n"),
        ]
    )
    valve.set_target_pa(10.0)
    assert valve.target_pa == 10.0
    assert valve.read_pressure_pa().pressure_pa == pytest.approx(9.876543)
    assert valve.valve_percent == 12.5
    assert not port.script
    assert isinstance(valve, PressureController) and isinstance(valve, PressureGauge)


def test_queued_errors_are_raised_and_drained() -> None:
    valve, port = scripted(
        [
            (b"PRES:TARG 5.000000E+04\n", b""),
            (b"SYST:ERR?\n", b'-222,"Data out of range"\n'),
            (b"SYST:ERR?\n", b'-113,"Undefined header"\n'),
            (b"SYST:ERR?\n", b'0,"No error"\n'),
        ]
    )
    with pytest.raises(ValveError, match="-222") as caught:
        valve.set_target_pa(5e4)
    assert caught.value.code == -222 and not port.script


def test_limits_refuse_before_any_byte() -> None:
    valve, port = scripted([], limits={"pressure_pa": Limits("pressure_pa", 0.01, 3000.0)})
    sent = len(port.written)
    for bad in (5000.0, 0.001, float("nan")):
        with pytest.raises(LimitError):
            valve.set_target_pa(bad)
    assert len(port.written) == sent


@settings(max_examples=150, deadline=None)
@given(st.text(max_size=30))
def test_parsers_raise_only_malformed_reply(reply: str) -> None:
    for parse in (parse_error, parse_percent, parse_pressure):
        with contextlib.suppress(MalformedReply):
            parse(reply)


@settings(max_examples=50, deadline=None)
@given(st.binary(max_size=24))
def test_driver_with_any_reply_raises_only_typed_errors(junk: bytes) -> None:
    valve, _ = scripted([(b"PRES?\n", junk + b"\n")] + [(b"PRES?\n", b"")] * 2)
    with contextlib.suppress(InstrumentError):
        valve.read_pressure_pa()


class StandInVacuum:
    class params:  # the world's parameter record, as the emulator reads it
        atmosphere_pa = 101325.0
        max_valve_conductance_m3_per_s = 1e-2

    def __init__(self) -> None:
        self.target_pa, self.conductance_m3_per_s = 1e-3, 0.0

    def set_target_pa(self, pressure_pa: float) -> None:
        self.target_pa, self.conductance_m3_per_s = pressure_pa, 2.5e-3


class StandInLab:
    def __init__(self) -> None:
        self.clock, self.vacuum = VirtualClock(), StandInVacuum()

    def gauge_pressure_pa(self, name: str) -> float:
        return 9.876543


def test_emulator_lines() -> None:
    lab = StandInLab()
    valve = LeakValveEmulator(lab, "valve")
    assert valve.feed(b"*IDN?\n") == b"labq,LV-SIM,0001,1.0\n"
    assert valve.feed(b"PRES:TARG 10\n") == b"" and lab.vacuum.target_pa == 10.0
    assert valve.feed(b"pressure:target?\n") == b"1.000000E+01\n"  # long form, any case
    assert valve.feed(b"PRES?;VALV?\n") == b"9.876543E+00;25.00\n"
    assert valve.feed(b"PRES:TARG 2e5\n") == b""  # above atmosphere
    assert valve.feed(b"PRES:TARG ten\n") == b""
    assert valve.feed(b"FOO?\n") == b""
    assert valve.feed(b"SYST:ERR?\n") == b'-222,"Data out of range"\n'
    assert valve.feed(b"SYST:ERR?\n") == b'-104,"Data type error"\n'
    assert valve.feed(b"SYSTEM:ERROR?\n") == b'-113,"Undefined header"\n'
    assert valve.feed(b"SYST:ERR?\n") == b'0,"No error"\n'
    assert lab.vacuum.target_pa == 10.0


def test_driver_against_emulator_in_process() -> None:
    from labq.sim_instruments.world.lab import Lab

    lab = Lab.for_tests(VirtualClock(), seed=11)
    with labqsim_serial("valve-test", LeakValveEmulator(lab, "valve")) as url:
        link = SerialLink(url, name="valve", clock=lab.clock, timeout_s=0.5)
        valve = LeakValve(link, name="valve", clock=lab.clock, limits={"pressure_pa": [0.01, 3000.0]})
        lab.clock.sleep(600)  # pump down first
        valve.set_target_pa(100.0)
        lab.clock.sleep(10 * lab.vacuum.time_constant_s())
        assert lab.vacuum.pressure_pa() == pytest.approx(100.0, rel=1e-3)  # the valve reached its target
        reading = valve.read_pressure_pa().pressure_pa  # its own sensor: true pressure x calibration
        assert reading == pytest.approx(100.0 * lab.gauge_factor("valve"), rel=1e-4)
        assert 0.0 < valve.valve_percent < 100.0
        snap = valve.snapshot()
        assert snap["idn"] == "labq,LV-SIM,0001,1.0" and snap["target_pa"] == pytest.approx(100.0)
        with pytest.raises(LimitError):
            valve.set_target_pa(1e4)


# --- faults in process, and the real stack (pyvisa-py SOCKET) against `labq sim serve` ----------
@pytest.mark.parametrize("faults", [{"disconnect_after_writes": 3}, {"timeout_probability": 0.2}])
def test_link_faults_end_in_a_retry_or_a_typed_error(faults: dict[str, Any]) -> None:
    lab = StandInLab()
    with labqsim_serial("valve-faults", LeakValveEmulator(lab, "valve"), faults, seed=3) as url:
        link = SerialLink(url, name="valve", clock=lab.clock, timeout_s=0.2, retry=RetryPolicy(4, 0.05, 2.0))
        valve = LeakValve(link, name="valve", clock=lab.clock)
        good = 0
        for _ in range(20):
            start = lab.clock.now()
            with contextlib.suppress(InstrumentError):
                good += valve.read_pressure_pa().pressure_pa == pytest.approx(9.876543)
            assert lab.clock.now() - start <= link.retry.worst_case_s(0.2) + 0.5
        assert good >= 17 and link.faults


SERVE_BENCH = """
[bench]
name = "leak valve over loopback TCP"
clock = "scaled"
time_scale = 1.0
[simulation]
seed = 5
[instruments.valve]
driver = "leak_valve"
resource = "TCPIP0::127.0.0.1::0::SOCKET"
"""


def test_driver_against_labq_sim_serve(tmp_path: Any) -> None:
    from labq.drivers.link import VisaLink

    with sim_serve(tmp_path / "bench.toml", SERVE_BENCH) as served:  # SIGTERM on leaving, checks exit 0
        entry, clock = served["instruments"]["valve"], served_clock(served)
        link = VisaLink(entry["visa"], name="valve", clock=clock, visa_library="@py", timeout_s=1.0)
        valve = LeakValve(link, name="valve", clock=clock, limits={"pressure_pa": [0.01, 3000.0]})
        assert valve.identify() == "labq,LV-SIM,0001,1.0"
        valve.set_target_pa(200.0)
        assert valve.target_pa == 200.0 and valve.valve_percent > 0.0
        assert valve.read_pressure_pa().pressure_pa > 200.0  # still at atmosphere, pumping down
        with pytest.raises(LimitError):
            valve.set_target_pa(5000.0)
        assert link.faults == []
        valve.close()

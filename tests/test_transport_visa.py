"""The in-process pyvisa backend "@labq": real pyvisa resources over a registered emulator, on a clock."""

from __future__ import annotations

import struct
import time
from types import SimpleNamespace

import pytest
import pyvisa
from labq.drivers.link import RetryPolicy, VisaLink
from labq.sim_instruments.emulators.base import LineEmulator
from labq.sim_instruments.transports import registry
from labq.sim_instruments.transports.registry import LAN_BYTE_S, LAN_EXCHANGE_S

from labq.clock import VirtualClock
from labq.errors import DisconnectedError, InstrumentTimeout


class Meter(LineEmulator):
    """A small SCPI-ish test instrument: enough commands to exercise the transport, nothing more."""

    model = "METER"

    def __init__(self, lab, name, **options):
        super().__init__(lab, name, **options)
        self.volts, self.cleared, self.stb = 1.25, 0, 0x10

    def handle(self, line):
        for cmd in line.split(";"):
            cmd = cmd.strip().upper()
            if cmd == "*IDN?":
                return "LabQ,METER,0001,1.0"
            if cmd.startswith("VOLT "):
                self.volts = float(cmd[5:])
            elif cmd == "VOLT?":
                return f"{self.volts:.6e}"
            elif cmd.startswith("SLOW? "):
                self.busy_for(float(cmd[6:]))
                return "DONE"
            elif cmd == "BLOCK?":
                payload = struct.pack("<4d", 10.0, 10.0, 2.5e-10, -1.0)  # holds 0x0a bytes (10.0 = ...\x24\x40)
                return b"#2" + str(len(payload)).encode() + payload
            elif cmd == "*STB?":
                return str(self.stb)
        return None  # unknown command: silence, as an SR830 would

    def device_clear(self):
        self.cleared += 1


@pytest.fixture
def lab():
    return SimpleNamespace(clock=VirtualClock())


@pytest.fixture
def meter(lab):
    emulator = Meter(lab, "meter")
    endpoints = [
        registry.register_visa("GPIB0::9::INSTR", emulator),
        registry.register_visa("TCPIP0::meter.sim::5025::SOCKET", emulator),
    ]
    yield emulator
    for e in endpoints:
        registry.unregister(e)


@pytest.fixture
def rm():
    return pyvisa.ResourceManager("@labq")


def test_gpib_resource_is_a_real_pyvisa_instrument_and_names_are_normalised(rm, meter):
    inst = rm.open_resource("GPIB::9", read_termination="\n", write_termination="\n")
    assert type(inst).__name__ == "GPIBInstrument"
    assert inst.query("*IDN?") == "LabQ,METER,0001,1.0"
    inst.write("VOLT 2.5")
    assert inst.query_ascii_values("VOLT?") == [2.5]
    assert "GPIB0::9::INSTR" in rm.list_resources()


def test_each_exchange_costs_its_wire_time_on_the_clock(rm, meter, lab):
    inst = rm.open_resource("GPIB0::9::INSTR", read_termination="\n", write_termination="\n")
    t0 = lab.clock.now()
    reply = inst.query("*IDN?")
    assert lab.clock.now() - t0 == pytest.approx(LAN_EXCHANGE_S + (len(reply) + 1) * LAN_BYTE_S)


def test_an_unanswered_query_times_out_at_once_but_costs_the_timeout_in_lab_time(rm, meter, lab):
    inst = rm.open_resource("GPIB0::9::INSTR", read_termination="\n", write_termination="\n", timeout=3000)
    t0, wall0 = lab.clock.now(), time.perf_counter()
    with pytest.raises(pyvisa.VisaIOError) as err:
        inst.query("NOSUCH?")
    assert err.value.error_code == pyvisa.constants.StatusCode.error_timeout
    assert lab.clock.now() - t0 == pytest.approx(3.0)
    assert time.perf_counter() - wall0 < 1.0  # no real waiting (generous: a loaded 2-core machine)


def test_a_busy_instrument_replies_no_earlier_than_ready_at(rm, meter, lab):
    inst = rm.open_resource("GPIB0::9::INSTR", read_termination="\n", write_termination="\n", timeout=2000)
    inst.write("SLOW? 5")
    ready_at = meter.ready_at
    with pytest.raises(pyvisa.VisaIOError):  # 2 s timeout < 5 s busy
        inst.read()
    assert lab.clock.now() < ready_at
    inst.timeout = 10000
    assert inst.read() == "DONE"
    assert lab.clock.now() >= ready_at


def test_a_socket_without_read_termination_times_out_as_on_pyvisa_py(rm, meter, lab):
    inst = rm.open_resource("TCPIP::meter.sim::5025::SOCKET", timeout=1000)
    assert type(inst).__name__ == "TCPIPSocket"
    inst.write_termination = "\n"
    with pytest.raises(pyvisa.VisaIOError):
        inst.query("*IDN?")  # no termchar and no END on a raw socket: the read never completes
    inst.read_termination = "\n"
    inst.clear()
    assert inst.query("*IDN?") == "LabQ,METER,0001,1.0"


def test_gpib_end_completes_a_read_without_a_termination_character(rm, meter):
    inst = rm.open_resource("GPIB0::9::INSTR", write_termination="\n")
    assert inst.query("*IDN?") == "LabQ,METER,0001,1.0\n"  # ended by EOI, terminator kept


def test_binary_block_with_embedded_terminators_reads_whole(rm, meter):
    inst = rm.open_resource("TCPIP0::meter.sim::5025::SOCKET", read_termination="\n", write_termination="\n")
    values = inst.query_binary_values("BLOCK?", datatype="d", is_big_endian=False, expect_termination=True)
    assert values == [10.0, 10.0, 2.5e-10, -1.0]
    assert inst.query("*IDN?").startswith("LabQ")  # nothing of the block left behind


def test_several_replies_to_one_line_are_read_one_by_one(rm, lab):
    class Multi(LineEmulator):
        def respond(self, line):
            return b"1\n2\n"  # two replies, each framed, to one line

    endpoint = registry.register_visa("GPIB0::11::INSTR", Multi(lab, "multi"))
    try:
        inst = rm.open_resource("GPIB0::11::INSTR", read_termination="\n", write_termination="\n")
        assert inst.query("A?;B?") == "1"
        assert inst.read() == "2"
    finally:
        registry.unregister(endpoint)


def test_read_stb_uses_the_emulator_and_clear_resets_it(rm, meter):
    inst = rm.open_resource("GPIB0::9::INSTR", read_termination="\n", write_termination="\n")
    assert inst.read_stb() == 0x10  # through *STB? when the emulator has no serial_poll()
    meter.serial_poll = lambda: 0x40
    assert inst.read_stb() == 0x40
    inst.write("SLOW? 1")  # a reply is pending ...
    inst.write_raw(b"VOLT 9")  # ... and half a command is in the instrument's input
    inst.clear()
    assert meter.cleared == 1
    inst.write("VOLT?")
    assert inst.read() == f"{meter.volts:.6e}"  # neither the stale reply nor the half command survived
    assert meter.volts == 1.25


def test_an_unknown_resource_is_not_found_and_a_link_reports_it_typed(rm, meter, lab):
    with pytest.raises(pyvisa.VisaIOError) as err:
        rm.open_resource("GPIB0::29::INSTR")
    assert err.value.error_code == pyvisa.constants.StatusCode.error_resource_not_found
    with pytest.raises(DisconnectedError, match="GPIB0::29"):
        VisaLink("GPIB0::29::INSTR", name="ghost", clock=lab.clock, visa_library="@labq")


def test_visa_link_over_labq_retries_a_silent_instrument_then_raises_typed(meter, lab):
    retry = RetryPolicy(attempts=3, backoff_s=0.1)
    link = VisaLink("GPIB0::9::INSTR", name="meter", clock=lab.clock, visa_library="@labq", timeout_s=1.0, retry=retry)
    assert link.transact(lambda: link.query("*IDN?")).startswith("LabQ")
    t0 = lab.clock.now()
    with pytest.raises(InstrumentTimeout, match="meter"):
        link.transact(lambda: link.query("NOSUCH?"))
    spent = lab.clock.now() - t0
    assert 3.0 <= spent <= retry.worst_case_s(1.0) + 3 * 8 * 0.05 + 0.01  # three tries plus input clearing
    assert len(link.faults) == 3


def test_an_asrl_resource_charges_serial_wire_time_at_its_baud_rate(rm, lab):
    class Crlf(LineEmulator):
        reply_terminator = b"\r"

        def handle(self, line):
            return "OK" if line == "X?" else None

    endpoint = registry.register_visa("ASRL3::INSTR", Crlf(lab, "crlf"))
    try:
        inst = rm.open_resource("ASRL3::INSTR", read_termination="\r", write_termination="\r")
        assert type(inst).__name__ == "SerialInstrument"
        t0 = lab.clock.now()
        assert inst.query("X?") == "OK"
        assert lab.clock.now() - t0 == pytest.approx(6 * 10 / 9600)
        inst.baud_rate = 19200
        t0 = lab.clock.now()
        inst.query("X?")
        assert lab.clock.now() - t0 == pytest.approx(6 * 10 / 19200)
    finally:
        registry.unregister(endpoint)

"""E5061B emulator on the wire: SCPI forms, the error queue, data blocks and sweep timing (E5061B
programming manual: common commands, SCPI syntax, error messages), and PyMeasure's E5062A driver."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from labq.sim_instruments.emulators.e5061b import E5061BEmulator
from labq.sim_instruments.world import Lab

from labq.clock import VirtualClock


@pytest.fixture
def lab() -> Lab:
    return Lab.for_tests(
        VirtualClock(),
        seed=5061,
        duts={"gyro": {"probe": "na", "package": "sealed"}},
        chamber={"fluctuation_k": 0.0, "initial_c": 20.0},
    )


@pytest.fixture
def na(lab: Lab) -> E5061BEmulator:
    emu = E5061BEmulator(lab, "na", serial_number="MY12345678")
    emu.feed(b":TRIG:SOUR BUS\n")  # no free-running sweeps in these tests
    return emu


def test_identity_and_error_queue(na: E5061BEmulator) -> None:
    assert na.feed(b"*IDN?\n") == b"Keysight Technologies,E5061B,MY12345678,A.03.10\n"
    assert na.feed(b":SYST:ERR?\n") == b'+0,"No error"\n'
    assert na.feed(b":SENS1:FOO 3\n") == b""
    assert na.feed(b":SENS1:SWE:POIN\n") == b""
    assert na.feed(b":SENS1:SWE:POIN many\n") == b""
    assert na.feed(b":CALC1:FORM BANANA\n") == b""
    # SCPI codes, oldest first (ENA programming manual, error messages).
    assert na.feed(b":SYST:ERR?\n") == b'-113,"Undefined header"\n'
    assert na.feed(b":SYST:ERR?\n") == b'-109,"Missing parameter"\n'
    assert na.feed(b":SYST:ERR?\n") == b'-104,"Data type error"\n'
    assert na.feed(b":SYST:ERR?\n") == b'-224,"Illegal parameter value"\n'
    assert na.feed(b":SYST:ERR?\n") == b'+0,"No error"\n'


def test_short_long_forms_case_and_suffixes(na: E5061BEmulator) -> None:
    na.feed(b":sense1:frequency:start 1000\n")
    assert na.feed(b":SENS1:FREQ:STAR?\n") == b"+1.00000000000E+003\n"
    na.feed(b"SENSe:FREQuency:STOP 3 kHz\n")  # no suffix means channel 1, units accepted
    assert na.feed(b":SENS1:FREQ:STOP?\n") == b"+3.00000000000E+003\n"
    # A compound query is one response message: the answers joined by ';', one terminator (IEEE 488.2).
    assert na.feed(b":SENS1:FREQ:CENT?;SPAN?\n") == b"+2.00000000000E+003;+2.00000000000E+003\n"
    na.feed(b":SENS1:SWE:POIN 5000\n")  # clamped to the limit (ENA convention), no error
    assert na.feed(b":SENS1:SWE:POIN?\n") == b"1601\n"
    na.feed(b":SENS1:BAND 12\n")  # rounded to the IFBW steps (1, 1.5, 2, 3, 4, 5, 7 per decade)
    assert na.feed(b":SENS1:BWID:RES?\n") == b"+1.00000000000E+001\n"
    na.feed(b":CALC1:PAR1:DEF T/R\n:SOUR1:POW:GPP -10\n")
    assert na.feed(b":CALC1:PAR1:DEF?\n") == b"TR\n"
    assert na.feed(b":SOUR1:POW:GPP?\n") == b"-1.00000000000E+001\n"
    assert na.feed(b":SYST:ERR?\n") == b'+0,"No error"\n'


def test_sweep_time_and_opc_wait_for_the_sweep_on_the_clock(lab: Lab, na: E5061BEmulator) -> None:
    na.feed(b":SENS1:FREQ:STAR 3990\n:SENS1:FREQ:STOP 4010\n:SENS1:SWE:POIN 21\n:SENS1:BAND 100\n")
    auto = float(na.feed(b":SENS1:SWE:TIME?\n"))
    assert auto == pytest.approx(21 * (1 / 100 + 50e-6) + 2e-3)  # N·(1/IFBW + settling) + retrace
    na.feed(b":SENS1:SWE:TIME 5\n")
    assert float(na.feed(b":SENS1:SWE:TIME?\n")) == pytest.approx(5.0)
    t0 = lab.clock.now()
    na.feed(b":TRIG:SING\n")
    assert na.feed(b"*OPC?\n") == b"1\n"
    assert na.ready_at == pytest.approx(t0 + 5.0)  # the reply is held until the sweep has finished
    lab.clock.sleep(2.5)  # mid-sweep: the trace is partly updated
    half = np.array(na.feed(b":CALC1:DATA:SDAT?\n").decode().split(","), float)
    assert np.count_nonzero(half) in range(16, 26)  # about half of the 42 numbers
    lab.clock.sleep(2.5)
    full = np.array(na.feed(b":CALC1:DATA:SDAT?\n").decode().split(","), float)
    assert np.count_nonzero(full) == 42
    assert na.feed(b":INIT1:CONT OFF\n:TRIG:SING\n:SYST:ERR?\n") == b'-211,"Trigger ignored"\n'


def test_binary_blocks_and_byte_order(lab: Lab, na: E5061BEmulator) -> None:
    na.feed(b":SENS1:FREQ:STAR 3990;STOP 4010\n:SENS1:SWE:POIN 3\n:CALC1:PAR1:DEF TR\n")
    na.feed(b":FORM:DATA REAL\n:FORM:BORD SWAP\n")
    block = na.feed(b":SENS1:FREQ:DATA?\n")
    # IEEE 488.2 definite block: #6, six digits of byte count, 8-byte values, one LF (pymeasure reads so).
    assert block[:8] == b"#6000024" and block.endswith(b"\n") and len(block) == 8 + 24 + 1
    assert struct.unpack("<3d", block[8:32]) == (3990.0, 4000.0, 4010.0)
    na.feed(b":FORM:BORD NORM\n")
    assert struct.unpack(">3d", na.feed(b":SENS1:FREQ:DATA?\n")[8:32]) == (3990.0, 4000.0, 4010.0)
    na.feed(b":FORM:DATA REAL32\n")
    block = na.feed(b":SENS1:FREQ:DATA?\n")
    assert block[:8] == b"#6000012" and struct.unpack(">3f", block[8:20]) == (3990.0, 4000.0, 4010.0)
    na.feed(b"*RST\n")  # *RST does not change the byte order
    assert na.feed(b":FORM:BORD?\n") == b"NORM\n"
    assert na.feed(b":FORM:DATA?\n") == b"ASC\n"


def test_formatted_data_two_numbers_per_point(lab: Lab, na: E5061BEmulator) -> None:
    na.feed(b":TRIG:SOUR BUS\n")
    f0 = lab.truth()["duts"]["gyro"]["modes"]["drive"]["f0_hz"]
    na.feed(f":SENS1:FREQ:STAR {f0 - 5:.4f};STOP {f0 + 5:.4f}\n".encode())
    na.feed(b":SENS1:SWE:POIN 11\n:CALC1:PAR1:DEF TR\n:CALC1:FORM MLOG\n:SENS1:BAND 10\n")
    na.feed(b":TRIG:SING\n")
    na.feed(b"*OPC?\n")
    lab.clock.sleep(na.ready_at - lab.clock.now())
    fdat = np.array(na.feed(b":CALC1:DATA:FDAT?\n").decode().split(","), float)
    sdat = np.array(na.feed(b":CALC1:DATA:SDAT?\n").decode().split(","), float)
    assert fdat.size == sdat.size == 22
    assert np.all(fdat[1::2] == 0.0)  # the second number is 0 for a rectangular format
    z = sdat[0::2] + 1j * sdat[1::2]
    assert fdat[0::2] == pytest.approx(20 * np.log10(np.abs(z)))
    na.feed(b":CALC1:MARK1:STAT ON\n")
    na.feed(f":CALC1:MARK1:X {f0:.4f}\n".encode())
    y, zero = na.feed(b":CALC1:MARK1:Y?\n").decode().split(",")
    assert float(y) == pytest.approx(fdat[10]) and float(zero) == 0.0


def test_pymeasure_e5062a_driver_starts_and_reads_a_sweep(lab: Lab, na: E5061BEmulator) -> None:
    pytest.importorskip("pymeasure")
    from labq.sim_instruments.transports import registry
    from pymeasure.instruments.agilent.agilentE5062A import AgilentE5062A

    endpoint = registry.register_visa("TCPIP0::na.sim::5025::SOCKET", na)
    try:
        # At start-up it asks CALC{1..4}:PAR:COUN? and SOUR{1..4}:POW:ATT?, then sets REAL and SWAPped.
        vna = AgilentE5062A(
            "TCPIP0::na.sim::5025::SOCKET", visa_library="@labq", read_termination="\n", write_termination="\n"
        )
        assert na.data_format == "REAL" and na.byte_order == "SWAP"
        ch = vna.channels[1]
        ch.start_frequency = 1e6  # the E5062A's own range starts at 300 kHz
        ch.stop_frequency = 2e6
        ch.scan_points = 21
        assert ch.scan_points == 21
        assert ch.start_frequency == pytest.approx(1e6)
        assert ch.frequencies == pytest.approx(np.linspace(1e6, 2e6, 21))
        vna.trigger_single()
        vna.wait_for_complete()
        assert lab.clock.now() >= na.ready_at  # *OPC? came back only after the sweep
        primary, secondary = ch.data  # FDAT? in REAL, SWAPped: two numbers per point
        assert primary.size == secondary.size == 21 and np.all(np.isfinite(primary))
    finally:
        registry.unregister(endpoint)


def test_what_is_not_emulated_is_refused_not_faked(na: E5061BEmulator) -> None:
    # Segment, power and bias sweeps would need a segment table or a CW power sweep: refused, not swept
    # linearly; the IF-bandwidth auto flag had no effect and no client: no such header here.
    assert na.feed(b":SENS1:SWE:TYPE SEGM;TYPE?\n") == b"LIN\n"
    assert na.feed(b":SENS1:BWA ON\n:ABOR?\n") == b""  # and a query of a command-only header
    assert na.feed(b":SYST:ERR?\n") == b'-224,"Illegal parameter value"\n'
    assert na.feed(b":SYST:ERR?\n" * 3) == b'-113,"Undefined header"\n' * 2 + b'+0,"No error"\n'


# -- issue 14: the defects found against the manual, IEEE 488.2, SCPI and third-party clients -----------
# (docs/instruments/README.md, rows 2-6 and 20; each test failed on the code before its fix)


def test_wai_holds_the_rest_of_the_message_until_the_sweep_is_done_in_lab_time(lab: Lab, na: E5061BEmulator) -> None:
    """IEEE 488.2 §10.39: after `*WAI` nothing is executed until the triggered sweep is complete; through
    the in-process VISA transport the data answer arrives at the sweep's end and is the new sweep's."""
    import pyvisa
    from labq.sim_instruments.transports import registry

    f0 = lab.truth()["duts"]["gyro"]["modes"]["drive"]["f0_hz"]
    na.feed(f":SENS1:FREQ:STAR {f0 - 1:.3f};STOP {f0 + 1:.3f};:SENS1:SWE:POIN 5;:CALC1:PAR1:DEF TR\n".encode())
    na.feed(b":SENS1:SWE:TIME:AUTO OFF;:SENS1:SWE:TIME 3\n")
    endpoint = registry.register_visa("TCPIP0::na.wai::5025::SOCKET", na)
    try:
        vna = pyvisa.ResourceManager("@labq").open_resource(
            "TCPIP0::na.wai::5025::SOCKET", read_termination="\n", write_termination="\n", timeout=10_000
        )
        t0 = lab.clock.now()
        vna.write(":TRIG:SING;*WAI;:CALC1:DATA:SDAT?")
        vna.write(":SENS1:SWE:POIN?")  # a later message waits behind the held one
        held = np.array(vna.read().split(","), float)
        answered_s = lab.clock.now() - t0
        assert vna.read() == "5" and lab.clock.now() - t0 >= 3.0
        assert 3.0 <= answered_s < 3.2  # at the sweep's end (the line is polled every 0.1 s), not before
        assert np.count_nonzero(held) == 10  # every point of the new sweep, none of the empty old trace
        assert np.array_equal(held, np.array(vna.query(":CALC1:DATA:SDAT?").split(","), float))
        vna.close()
    finally:
        registry.unregister(endpoint)
    # With nothing pending *WAI holds nothing; a device clear drops what it held.
    assert na.feed(b"*WAI;:SENS1:SWE:POIN?\n") == b"5\n"
    assert na.feed(b":TRIG:SING;*WAI;:SENS1:SWE:POIN?\n") == b"" and na.holding()
    na.reset_input()
    lab.clock.sleep(5.0)
    assert na.feed(b"") == b"" and na.feed(b":SENS1:SWE:POIN?\n") == b"5\n"


def test_opc_sets_the_event_bit_only_when_the_sweep_is_done(lab: Lab, na: E5061BEmulator) -> None:
    na.feed(b":SENS1:SWE:POIN 3;:SENS1:SWE:TIME:AUTO OFF;:SENS1:SWE:TIME 2\n*CLS\n")
    na.feed(b":TRIG:SING;*OPC\n")
    assert na.feed(b"*ESR?\n") == b"0\n"  # IEEE 488.2 §10.18: OPC is set when the operation completes
    lab.clock.sleep(2.1)
    assert na.feed(b"*ESR?\n") == b"1\n"


def test_attenuation_does_nothing_and_reads_zero(lab: Lab, na: E5061BEmulator) -> None:
    """E5061B help, `:SOURce:POWer:ATTenuation`: the command does nothing; the query answers 0."""
    na.feed(b":CALC1:PAR1:DEF S21;:SENS1:SWE:POIN 2\n")
    before = na.sweeps.channels[1].source_v()
    na.feed(b":SOUR1:POW:ATT 20\n:SOUR2:POW:ATT:DATA 40\n")
    assert float(na.feed(b":SOUR1:POW:ATT?\n")) == 0.0 and float(na.feed(b":SOUR2:POW:ATT?\n")) == 0.0
    assert na.sweeps.channels[1].source_v() == before  # the source level is not lowered
    assert na.feed(b":SYST:ERR?\n") == b'+0,"No error"\n'


def test_min_max_and_def_are_numeric_values(na: E5061BEmulator) -> None:
    """SCPI-99 vol. 1 §7.2.1: MINimum, MAXimum (and DEFault) stand for the command's limits (and preset)."""
    na.feed(b":SENS1:SWE:POIN MAX\n")
    assert na.feed(b":SENS1:SWE:POIN?\n") == b"1601\n"
    na.feed(b":SENS1:SWE:POIN minimum\n")
    assert na.feed(b":SENS1:SWE:POIN?;POIN? MAX\n") == b"2;1601\n"
    na.feed(b":SENS1:SWE:POIN DEF;:SENS1:FREQ:STOP MAX;STAR MIN\n")
    assert na.feed(b":SENS1:SWE:POIN?\n") == b"201\n"
    assert na.feed(b":SENS1:FREQ:STAR?;STOP?\n") == b"+5.00000000000E+000;+3.00000000000E+009\n"
    na.feed(b":SENS1:BAND MAX;:SOUR1:POW MIN;:SOUR1:POW:GPP MAX\n")
    assert float(na.feed(b":SENS1:BAND?\n")) == 30e3
    assert float(na.feed(b":SOUR1:POW?\n")) == -45.0 and float(na.feed(b":SOUR1:POW:GPP?\n")) == 10.0
    na.feed(b":SENS1:SWE:TIME MIN\n")
    assert float(na.feed(b":SENS1:SWE:TIME?\n")) == pytest.approx(float(na.feed(b":SENS1:SWE:TIME? MIN\n")))
    assert na.feed(b":SYST:ERR?\n") == b'+0,"No error"\n'
    na.feed(b":CALC1:MARK1:X DEF\n")  # a marker has no preset position: a data type error
    assert na.feed(b":SYST:ERR?\n") == b'-104,"Data type error"\n'


def test_the_receivers_a_b_r1_and_the_gain_phase_parameters(lab: Lab, na: E5061BEmulator) -> None:
    """A, B, R1 (devicehub-go's E5061B driver) and T, R, T/R (option 005) are measurement parameters:
    R1 and R the incident wave, B and T the DUT's output, A the reflection of a matched port, T/R and S21
    the ratio."""
    f0 = lab.truth()["duts"]["gyro"]["modes"]["drive"]["f0_hz"]
    na.feed(f":SENS1:FREQ:CENT {f0:.4f};SPAN 0;:SENS1:SWE:POIN 3;:SENS1:BAND 10\n".encode())
    na.feed(b":SOUR1:POW -10;:SOUR1:POW:GPP -10;:FORM:DATA ASC;:SENS1:SWE:TIME 30\n")  # 10 s per point:
    # the resonator (tau ~ 3 s) has settled under the steady drive at f0 by the last point, which is read

    def measure(parameter: str) -> complex:
        na.feed(f":CALC1:PAR1:DEF {parameter}\n".encode())
        na.feed(b":TRIG:SING\n")
        na.feed(b"*OPC?\n")
        lab.clock.sleep(na.ready_at - lab.clock.now())
        data = np.array(na.feed(b":CALC1:DATA:SDAT?\n").decode().split(","), float)
        assert na.feed(b":CALC1:PAR1:DEF?\n") == f"{parameter}\n".encode()
        return complex(data[-2], data[-1])

    v = np.sqrt(1e-3 * 10 ** (-10 / 10) * 50.0)  # -10 dBm into 50 ohm, V rms
    r1, b, a, s21 = (measure(p) for p in ("R1", "B", "A", "S21"))
    assert abs(r1) == pytest.approx(v, rel=1e-3) and abs(a) < 1e-3 * v
    assert b / r1 == pytest.approx(s21, rel=0.05)  # B/R1 is the transmission
    t, r, tr = (measure(p) for p in ("T", "R", "TR"))
    assert abs(r) == pytest.approx(v, rel=1e-3) and t / r == pytest.approx(tr, rel=0.05)
    assert na.feed(b":SYST:ERR?\n") == b'+0,"No error"\n'


def test_display_layouts_read_back_as_written(na: E5061BEmulator) -> None:
    """PyMeasure test_ch_display_layout writes D12_34 and reads it back; an unknown layout is refused."""
    assert na.feed(b"DISPlay:SPLit?\n") == b"D1\n"
    na.feed(b"DISPlay:SPLit D12_34\nDISP:WIND2:SPL D1_2\n")
    assert na.feed(b"DISPlay:SPLit?;:DISP:WIND2:SPL?;:DISP:WIND1:SPL?\n") == b"D12_34;D1_2;D1\n"
    na.feed(b"DISP:SPL D99\n")
    assert na.feed(b"DISP:SPL?;:SYST:ERR?\n") == b'D12_34;-224,"Illegal parameter value"\n'


@pytest.mark.parametrize(
    ("code", "bit"), [(-113, 5), (-224, 4), (-222, 4), (-350, 3), (-410, 2)], ids=["CME", "EXE", "EXE2", "DDE", "QYE"]
)
def test_each_error_class_sets_its_own_event_bit(na: E5061BEmulator, code: int, bit: int) -> None:
    """IEEE 488.2 §11.5.1.1: -1xx command errors set CME (5), -2xx EXE (4), -3xx DDE (3), -4xx QYE (2)."""
    na.feed(b"*CLS\n")
    na.queue_error(code)
    assert na.feed(b"*ESR?\n") == f"{1 << bit}\n".encode()


def test_an_execution_error_on_the_wire_sets_exe_not_cme(na: E5061BEmulator) -> None:
    na.feed(b"*CLS\n:CALC1:PAR1:DEF XYZ\n")  # a header that exists, a value it does not take: -224
    assert na.feed(b"*ESR?;:SYST:ERR?\n") == b'16;-224,"Illegal parameter value"\n'
    na.feed(b"*CLS\n" + b":SENS1:FOO\n" * 101)  # 100 entries and an overflow: CME and DDE
    assert na.feed(b"*ESR?\n") == b"40\n"

"""SR830 emulator on the wire: literal exchanges from the SR830 manual (ch. 5) and from the clients'
own tests (pymeasure tests/instruments/srs/test_sr830.py, QCoDeS SR830.py, InstrumentKit srs830.py);
and PyMeasure's SR830 driver against it, in process."""

from __future__ import annotations

import math
import struct

import pytest
from labq.sim_instruments.emulators.sr830 import SR830Emulator
from labq.sim_instruments.world import Lab

from labq.clock import VirtualClock


@pytest.fixture
def lab() -> Lab:
    return Lab.for_tests(
        VirtualClock(),
        seed=830,
        duts={"gyro": {"probe": "li", "package": "sealed"}},
        chamber={"fluctuation_k": 0.0, "initial_c": 20.0},
    )


@pytest.fixture
def li(lab: Lab) -> SR830Emulator:
    return SR830Emulator(lab, "li", serial_number="s/n12345")


def test_identity_and_power_on_status(li: SR830Emulator) -> None:
    # pymeasure test_sr830.py: the *IDN? reply.
    assert li.feed(b"*IDN?\n") == b"Stanford_Research_Systems,SR830,s/n12345,ver1.07\n"
    assert li.feed(b"*ESR?\n") == b"128\n"  # PON, set at power-on, cleared by the read (manual 5-20)
    assert li.feed(b"*ESR?\n") == b"0\n"
    assert li.feed(b"*STB?\n") == b"3\n"  # SCN (no scan) and IFC (no command executing)


def test_client_variants_parse(li: SR830Emulator) -> None:
    # pymeasure: SENS14 / ("SENS?", "14"), FREQ4.00000e+03, SRAT4.000000, DDEF?1; and a trailing ';'.
    assert li.feed(b"SENS14\nSENS?\n") == b"14\n"
    assert li.feed(b"FREQ4.00000e+03\nFREQ?\n") == b"4000.00\n"
    assert li.feed(b"SRAT4.000000\nSRAT?\n") == b"4\n"
    assert li.feed(b"DDEF?1;\n") == b"0,0\n"
    assert li.feed(b"AUXV1,0.5;\nAUXV? 1\n") == b"0.500\n"
    # QCoDeS: a space before the '?', and spaces inside the argument list.
    assert li.feed(b"SRAT ?\n") == b"4\n"
    assert li.feed(b"DDEF ? 1\n") == b"0,0\n"
    # InstrumentKit: FREQ 1.000000e+03.
    assert li.feed(b"FREQ 1.000000e+03\nfreq?\n") == b"1000.00\n"
    # Several queries on one line: one reply each, each with its terminator (manual 5-2).
    assert li.feed(b"SENS?;OFLT?;OFSL?\n") == b"14\n8\n1\n"
    assert li.feed(b"*ESR?\n") == b"128\n"  # none of that was an error


def test_errors_set_status_bits_and_send_nothing(li: SR830Emulator) -> None:
    li.feed(b"*CLS\n")
    assert li.feed(b"BOGUS?\n") == b""  # unknown mnemonic: no reply, CMD (bit 5)
    assert li.feed(b"*ESR?\n") == b"32\n"
    assert li.feed(b"OUTX 2\n") == b""  # InstrumentKit's serial OUTX 2: out of range, EXE (bit 4)
    assert li.feed(b"*ESR?\n") == b"16\n"
    assert li.feed(b"SLVL 0\nSLVL?\n") == b"1.000\n"  # it cannot be set to 0; the value is unchanged
    assert li.feed(b"*ESR? 4\n*ESR?\n") == b"1\n0\n"  # one bit read clears that bit
    assert li.feed(b"SENS 27\nSENS?\n") == b"26\n"
    assert li.feed(b"SNAP? 1\n") == b""  # SNAP? needs 2 to 6 parameters
    assert li.feed(b"*ESR?\n") == b"48\n"


def test_ranges_tables_and_phase_wrap(li: SR830Emulator) -> None:
    li.feed(b"*CLS\n")
    assert li.feed(b"SLVL 0.0041\nSLVL?\n") == b"0.004\n"  # 2 mV steps, 4 mV minimum
    assert li.feed(b"PHAS 270\nPHAS?\n") == b"-90.00\n"  # reads back wrapped to ±180, to 0.01°
    assert li.feed(b"PHAS 730\n*ESR?\n") == b"16\n"
    assert li.feed(b"FREQ 102001\n*ESR?\n") == b"16\n"
    assert li.feed(b"HARM 2;FREQ 60000\n*ESR?\n") == b"16\n"  # HARM·f ≤ 102 kHz
    li.feed(b"FREQ 100\n")  # above 30 s only at a detection frequency up to 200 Hz (p. 5-6)
    assert li.feed(b"OFLT 19\nOFLT?\nOFLT 20\nOFLT?\n") == b"19\n19\n"


def test_snap_format_and_overload_bits(lab: Lab, li: SR830Emulator) -> None:
    f0 = lab.truth()["duts"]["gyro"]["modes"]["drive"]["f0_hz"]
    li.feed(f"FREQ {f0:.4f};SLVL 1;SENS 23;OFLT 8;OFSL 3\n".encode())
    lab.clock.sleep(60.0)
    values = li.feed(b"SNAP? 1,2,3,4,9\n").decode().rstrip("\n").split(",")
    assert len(values) == 5 and values[4] == f"{float(f'{f0:.5g}'):#.6g}"  # FREQ rounds to 5 digits (p. 5-4)
    x, y, r = (float(v) for v in values[:3])
    assert r == pytest.approx(abs(complex(x, y)), rel=1e-5)
    assert li.feed(b"LIAS?\n") == b"0\n"
    li.feed(b"SENS 10\n")  # 5 µV full scale: the output overloads and clips
    assert float(li.feed(b"OUTP? 1\n")) <= 5e-6
    assert li.feed(b"LIAS? 2\n") == b"1\n"
    li.feed(b"SENS 23\n")
    li.feed(b"LIAS?\n")
    assert li.feed(b"LIAS?\n") == b"0\n"  # cleared by the read, and no overload now
    # Crossing 200 Hz detection frequency sets LIAS bit 4.
    li.feed(b"FREQ 100\n")
    assert li.feed(b"LIAS? 4\n") == b"1\n"


def test_buffer_points_formats_and_scan_bits(lab: Lab, li: SR830Emulator) -> None:
    li.feed(b"SRAT 10;SEND 0;REST\n")  # 64 Hz, one shot
    t0 = lab.clock.now()
    li.feed(b"STRT\n")
    assert li.feed(b"*STB? 0\n") == b"0\n"  # a scan is running
    lab.clock.sleep(1.0)
    assert li.feed(b"SPTS?\n") == b"65\n"  # points at t0 + k/64 for k = 0..64
    trca = li.feed(b"TRCA? 1,0,3\n")
    assert trca.count(b",") == 3 and trca.endswith(b",\n")  # every value followed by a comma (p. 5-16)
    assert trca.split(b",")[0][-5:-3] in (b"e-", b"e+") and len(trca.split(b",")[0].split(b"e")[1]) == 4
    binary = li.feed(b"TRCB? 1,0,3\n")
    assert len(binary) == 12  # float32 LSB first, no terminator
    values = struct.unpack("<3f", binary)
    text = [float(v) for v in trca.decode().rstrip(",\n").split(",")]
    assert values == pytest.approx(text, rel=1e-6)
    trcl = li.feed(b"TRCL ? 1, 0, 3\n")  # QCoDeS's spacing
    m, e = struct.unpack("<hh", trcl[:4])
    assert m * 2.0 ** (e - 124) == pytest.approx(text[0], rel=1e-4)
    assert li.feed(b"TRCA? 1,60,10\n") == b""  # j + k > N is an error
    li.feed(b"PAUS\n")
    n = int(li.feed(b"SPTS?\n"))
    lab.clock.sleep(5.0)
    assert int(li.feed(b"SPTS?\n")) == n
    assert li.feed(b"*STB? 0\n") == b"1\n"
    assert lab.clock.now() > t0


def test_rs232_replies_only_after_outx_0_and_end_with_cr(lab: Lab) -> None:
    li = SR830Emulator(lab, "li", interface="rs232", reply_terminator="\r")
    assert li.feed(b"*IDN?\r") == b""  # replies go to GPIB until OUTX 0 (manual 5-4)
    assert li.feed(b"OUTX 0\r*IDN?\r").startswith(b"Stanford_Research_Systems,SR830,")
    assert li.feed(b"OUTX?\r") == b"0\r"


def test_pymeasure_sr830_driver_reads_and_sets_and_traces_the_resonance(lab: Lab, li: SR830Emulator) -> None:
    pytest.importorskip("pymeasure")
    from labq.sim_instruments.transports import registry
    from pymeasure.instruments.srs.sr830 import SR830

    endpoint = registry.register_visa("GPIB0::8::INSTR", li)
    try:
        drv = SR830("GPIB0::8::INSTR", visa_library="@labq", read_termination="\n", write_termination="\n")
        truth = lab.truth()["duts"]["gyro"]["modes"]["drive"]
        f0, gamma = truth["f0_hz"], truth["linewidth_hz"]
        drv.sensitivity = 0.1
        drv.time_constant = 0.1
        drv.sine_voltage = 1.0
        assert drv.sensitivity == pytest.approx(0.1)
        assert drv.sine_voltage == pytest.approx(1.0)
        measured, expected = [], []
        for df in (-3.0, 0.0, 3.0):
            drv.frequency = f0 + df * gamma
            f = drv.frequency  # PyMeasure sends FREQ%0.5e; the SR830 keeps 5 digits: 0.1 Hz at 4 kHz
            assert f == pytest.approx(f0 + df * gamma, abs=0.05)
            lab.clock.sleep(12 * truth["ringdown_tau_s"])
            x, y, r, theta = drv.x, drv.y, drv.magnitude, drv.theta
            assert r == pytest.approx(abs(complex(x, y)), rel=1e-4)
            assert theta == pytest.approx(math.degrees(math.atan2(y, x)), abs=0.01)
            measured.append(r)
            expected.append(1 / (1 + (2 * (f - f0) / gamma) ** 2) ** 0.5)  # the true Lorentzian |H|
        for i in (0, 2):
            assert measured[i] / measured[1] == pytest.approx(expected[i] / expected[1], rel=0.01)
    finally:
        registry.unregister(endpoint)


# -- issue 14: where the emulator disagreed with the manual (docs/instruments/README.md, rows 8-14) -------
# Each test failed on the code before its fix.


def test_freq_is_rounded_to_five_digits_or_a_tenth_of_a_millihertz(li: SR830Emulator) -> None:
    """p. 5-4: "rounded to 5 digits or 0.0001 Hz, whichever is greater"."""
    for sent, read in (
        (b"1234.567", 1234.6),
        (b"12345.678", 12346.0),
        (b"4.0012345", 4.0012),
        (b"0.0123456", 0.0123),
        (b"3999.5794", 3999.6),
    ):
        assert float(li.feed(b"FREQ " + sent + b"\nFREQ?\n")) == read
    assert li.feed(b"FREQ 1000\nFREQ?\n") == b"1000.00\n"  # the manual's SNAP? example prints 1000.00


def test_harm_beyond_102_khz_is_set_to_the_largest_allowed(li: SR830Emulator) -> None:
    """p. 5-4: a harmonic whose detection frequency would exceed 102 kHz is set to the largest allowed."""
    li.feed(b"*CLS\n")
    assert li.feed(b"FREQ 1000;HARM 200\nHARM?\n") == b"102\n"
    assert li.feed(b"HARM 1;FREQ 60000;HARM 2\nHARM?\n") == b"1\n"
    assert li.feed(b"*ESR?\n") == b"0\n"  # not an error
    assert li.feed(b"HARM 20000\nHARM?\n*ESR?\n") == b"1\n16\n"  # outside 1..19999 it is


def test_time_constants_above_30_s_only_up_to_200_hz(li: SR830Emulator) -> None:
    """p. 5-6: above 30 s may not be set when harmonic x frequency exceeds 200 Hz."""
    li.feed(b"*CLS\nFREQ 1000\n")
    assert li.feed(b"OFLT 14\nOFLT?\n*ESR?\n") == b"8\n16\n"
    assert li.feed(b"OFLT 13\nOFLT?\n") == b"13\n"
    li.feed(b"FREQ 150;OFLT 16\n")
    assert li.feed(b"OFLT?\n*ESR?\n") == b"16\n0\n"
    li.feed(b"FREQ 50;HARM 5\n")  # 250 Hz detection: 300 s is cut to 30 s [inferred]
    assert li.feed(b"OFLT?\n") == b"13\n"


def test_an_external_reference_is_measured_and_freq_is_refused(lab: Lab) -> None:
    """p. 5-4: FREQ? returns the reference frequency in internal or external mode; FREQ f is allowed only
    with the internal reference."""
    li = SR830Emulator(lab, "li", external_reference_hz=4000.1234)
    li.feed(b"*CLS\nFREQ 1000\nFMOD 0\n")
    assert li.feed(b"FREQ?\n") == b"4000.10\n"  # measured, to the SR830's 5 digits
    assert li.feed(b"FREQ 500\n*ESR?\nFREQ?\n") == b"16\n4000.10\n"
    lab.clock.sleep(5.0)
    snap = li.feed(b"SNAP? 3,9\n").decode().split(",")
    assert float(snap[0]) > 0 and float(snap[1]) == 4000.1  # locked: the sine output follows REF IN
    assert li.feed(b"LIAS? 3\n") == b"0\n"
    li.feed(b"FMOD 1\n")
    assert li.feed(b"FREQ?\n") == b"1000.00\n"
    bare = SR830Emulator(lab, "bare")  # nothing on REF IN: unlocked, the last frequency held
    bare.feed(b"FREQ 2000\nFMOD 0\n")
    assert bare.feed(b"FREQ?\nLIAS? 3\nOUTP? 3\n") == b"2000.00\n1\n0\n"


def test_numbers_print_with_three_digit_exponents(lab: Lab, li: SR830Emulator) -> None:
    """p. 5-16 (`-1.234567e-009`) and PyMeasure test_snap (`-4.17234e-007,-5.9605e-007`)."""
    from labq.sim_instruments.emulators.sr830_syntax import format_value

    assert [format_value(x) for x in (-4.17234e-7, -5.9605e-7, -0.000500266, 0.951359, 1.234, 0.0)] == [
        "-4.17234e-007",
        "-5.9605e-007",
        "-0.000500266",
        "0.951359",
        "1.234",
        "0",
    ]
    li.feed(b"FREQ 100;SENS 0\n")  # far below the 4 kHz resonance, on the 2 nV range
    lab.clock.sleep(2.0)
    for value in li.feed(b"SNAP? 1,2,3\n").decode().strip().split(","):
        _mantissa, e, exponent = value.partition("e")
        assert not e or (len(exponent) == 4 and exponent[0] in "+-"), value


def test_fast_streams_x_and_y_over_gpib_after_strd_waits_half_a_second(lab: Lab, li: SR830Emulator) -> None:
    """p. 5-18: with FAST on, each sample goes out over GPIB at once as X, Y int16 (±30000 = full scale,
    offsets and expands applied); STRD starts the scan 0.5 s after it is received."""
    f0 = lab.truth()["duts"]["gyro"]["modes"]["drive"]["f0_hz"]
    li.feed(f"FREQ {f0:.1f};SENS 22;OFLT 8;DDEF 1,0,0;DDEF 2,0,0\n".encode())
    lab.clock.sleep(30.0)
    assert li.feed(b"REST;SRAT 10;SEND 0;FAST 2;STRD\nFAST?\n") == b"2\n"
    lab.clock.sleep(0.49)
    assert li.feed(b"") == b"" and li.feed(b"SPTS?\n") == b"0\n"  # nothing before 0.5 s
    lab.clock.sleep(0.01 + 10 / 64)
    stream = li.feed(b"")
    assert len(stream) == 4 * 11  # the samples at 0.5 s + k/64, k = 0..10, as they are taken
    counts = struct.unpack("<22h", stream)
    x_trace = [float(v) for v in li.feed(b"TRCA? 1,0,11\n").decode().rstrip(",\n").split(",")]
    y_trace = [float(v) for v in li.feed(b"TRCA? 2,0,11\n").decode().rstrip(",\n").split(",")]
    full_scale = 0.05  # SENS 22 = 50 mV
    assert [c * full_scale / 30000 for c in counts[0::2]] == pytest.approx(x_trace, abs=full_scale / 30000)
    assert [c * full_scale / 30000 for c in counts[1::2]] == pytest.approx(y_trace, abs=full_scale / 30000)
    assert max(abs(c) for c in counts) > 300  # a real signal, not zeros
    li.feed(b"OEXP 1,-5,1\n")  # -5 % offset, x10 expand on X
    lab.clock.sleep(1 / 64)
    x, _y = struct.unpack("<hh", li.feed(b"")[:4])
    raw = float(li.feed(b"OUTP? 1\n")) / full_scale
    assert x == pytest.approx(30000 * (raw + 0.05) * 10, abs=50) and x != counts[-2]
    li.feed(b"PAUS;FAST 0\n")
    lab.clock.sleep(1.0)
    assert li.feed(b"") == b""


def test_fast_sends_nothing_over_rs232_and_outx_selects_the_interface(lab: Lab) -> None:
    rs232 = SR830Emulator(lab, "li", interface="rs232", reply_terminator="\r")
    assert rs232.feed(b"OUTX 0;FAST 2;SRAT 13;STRD\n") == b""
    lab.clock.sleep(1.0)
    assert rs232.feed(b"") == b"" and int(rs232.feed(b"SPTS?\n")) == 257  # 0.5 s at 512 Hz, stored, not streamed
    gpib = SR830Emulator(lab, "li2")
    assert gpib.feed(b"OUTX 0\n*IDN?\n") == b""  # replies go to RS-232 now (p. 5-10)
    assert gpib.feed(b"OUTX 1\n*IDN?\n").startswith(b"Stanford_Research_Systems")

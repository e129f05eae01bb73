"""Pfeiffer TPG 36x: driver against literal bytes, emulator against literal bytes, then the two together,
and pylablib's Pfeiffer driver (a client labq did not write) against the emulator.

Literal exchanges are those of docs/instruments/tpg36x.md (the mnemonic protocol: framing, PRx status
codes, the error word, the mnemonic table) and InstrumentKit's `tests/test_pfeiffer/test_tpg36x.py`
(the PR1 line, AYT's `TPG 362` form); the corpus replays are in test_conformance_corpus.py.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from labq.drivers.link import RetryPolicy, SerialLink
from labq.drivers.pfeiffer_tpg36x import (
    GaugeCommandError,
    TPG36x,
    parse_error_word,
    parse_fields,
    parse_integers,
    parse_pressure,
    parse_unit,
)
from labq.sim_instruments.emulators.tpg36x import TPG36xEmulator
from support import PortLink, ScriptedPort, served_clock, sim_serve

from labq.clock import VirtualClock
from labq.errors import InstrumentError, InstrumentTimeout, ProtocolError
from labq.roles import GaugeStatus, PressureGauge

ACK, NAK, ENQ = b"\x06\r\n", b"\x15\r\n", b"\x05"


# --- fakes: a stand-in world (the scripted port and its link are support's) ---------------------
class StandInLab:
    def __init__(self, clock: VirtualClock, pressure_pa: float = 12.345) -> None:
        self.clock, self.pressure_pa = clock, pressure_pa

    def gauge_pressure_pa(self, name: str) -> float:
        return self.pressure_pa * (1.0 if name == "gauge" else 1.02)  # channel 2: its own error


CONNECT = [
    (b"\x03", b""),
    (b"UNI,2\r\n", ACK),
    (b"UNI\r\n", ACK),
    (ENQ, b"2\r\n"),
    (b"AYT\r\n", ACK),
    (ENQ, b"TPG362,PTG28290,44990000,010100,010100\r\n"),  # manual: AYT reply layout
]


def scripted(script: list[tuple[bytes, bytes]], **kw: Any) -> tuple[TPG36x, ScriptedPort, VirtualClock]:
    clock = VirtualClock()
    port = ScriptedPort(CONNECT + script, pending=kw.pop("pending", b""))
    return TPG36x(PortLink(port, clock, "gauge"), name="gauge", clock=clock, **kw), port, clock


# --- driver against literal bytes ----------------------------------------------------------------
def test_connect_stops_the_stream_sets_pascal_and_identifies() -> None:
    # A power-up stream line is waiting before the first byte; the driver must drop it.
    gauge, port, _ = scripted([], pending=b"0,1.0000E+03,0,9.9000E+02\r\n")
    assert port.written[0] == b"\x03"
    assert gauge.idn == "TPG362,PTG28290,44990000,010100,010100" and gauge.model == "TPG 362"
    assert not port.script
    assert isinstance(gauge, PressureGauge)


def test_connect_reads_the_model_from_either_form_of_ayt() -> None:
    # InstrumentKit's test writes the type with a space (`TPG 362`), a recorded unit without (`TPG362`).
    clock = VirtualClock()
    script = [*CONNECT[:-1], (ENQ, b"TPG 362,PTG28290,44990000,010100,010100\r\n")]
    gauge = TPG36x(PortLink(ScriptedPort(script), clock, "gauge"), name="gauge", clock=clock)
    assert gauge.model == "TPG 362"


def test_rs485_messages_end_with_cr_alone() -> None:
    # docs/instruments/tpg36x.md#link: no line feed may be sent on the RS-485 bus.
    clock = VirtualClock()
    script = [
        (b"\x03", b""),
        (b"UNI,2\r", ACK),
        (b"UNI\r", ACK),
        (ENQ, b"2\r\n"),
        (b"AYT\r", ACK),
        (ENQ, b"TPG362,PTG28290,1,010100,010100\r\n"),
        (b"PR1\r", ACK),
        (ENQ, b"0,2.0000E-02\r\n"),
    ]
    port = ScriptedPort(script)
    gauge = TPG36x(PortLink(port, clock, "gauge"), name="gauge", clock=clock, interface="rs485")
    assert gauge.read_pressure_pa().pressure_pa == pytest.approx(0.02) and not port.script
    with pytest.raises(InstrumentError, match="interface must be one of"):
        TPG36x(PortLink(ScriptedPort([]), clock, "gauge"), name="gauge", clock=clock, interface="rs232")


def test_pr1_from_the_manual() -> None:
    # docs/instruments/tpg36x.md#framing / InstrumentKit: T: PR1\r\n  R: \x06\r\n  T: \x05  R: 0,2.0000E-2\r\n
    gauge, port, _ = scripted([(b"PR1\r\n", ACK), (ENQ, b"0,2.0000E-2\r\n")])
    reading = gauge.read_pressure_pa()
    assert reading.status is GaugeStatus.OK and reading.pressure_pa == pytest.approx(2.0e-2)
    assert not port.script


def test_reading_converts_from_the_unit_the_gauge_reports() -> None:
    clock = VirtualClock()
    script = [
        (b"\x03", b""),
        (b"UNI\r\n", ACK),
        (ENQ, b"1\r\n"),  # Torr, left as it was
        (b"AYT\r\n", ACK),
        (ENQ, b"TPG361,PTG28040,1,010100,010100\r\n"),
        (b"PR1\r\n", ACK),
        (ENQ, b"0,7.5006E-01\r\n"),
    ]
    gauge = TPG36x(PortLink(ScriptedPort(script), clock, "gauge"), name="gauge", clock=clock, unit_pa=False)
    assert gauge.read_pressure_pa().pressure_pa == pytest.approx(100.0, rel=1e-4)


@pytest.mark.parametrize(
    ("reply", "status", "valued"),
    [
        (b"1,5.0000E-02\r\n", GaugeStatus.UNDERRANGE, True),
        (b"2,1.1000E+04\r\n", GaugeStatus.OVERRANGE, True),
        (b"3,0.0000E+00\r\n", GaugeStatus.ERROR, False),
        (b"4,0.0000E+00\r\n", GaugeStatus.OFF, False),
        (b"5,2.0000E-2\r\n", GaugeStatus.ERROR, False),  # the 26x manual: no sensor reads 5,2.0000E-2
        (b"6,0.0000E+00\r\n", GaugeStatus.ERROR, False),
    ],
)
def test_status_codes(reply: bytes, status: GaugeStatus, valued: bool) -> None:
    gauge, _, _ = scripted([(b"PR1\r\n", ACK), (ENQ, reply)])
    reading = gauge.read_pressure_pa()
    assert reading.status is status and not reading.ok
    assert math.isfinite(reading.pressure_pa) is valued


def test_nak_reads_the_error_word_and_raises_it_named() -> None:
    # docs/instruments/tpg36x.md#errors-err-and-res: T: FOL,1,2\r\n  R: \x15\r\n  ... R: 0001\r\n (syntax)
    gauge, port, _ = scripted([(b"FOL,1,2\r\n", NAK), (b"ERR\r\n", ACK), (ENQ, b"0001\r\n")])
    with pytest.raises(GaugeCommandError, match="syntax error") as caught:
        gauge.command("FOL,1,2")
    assert caught.value.error_word == "0001" and not port.script


def test_a_garbled_reply_is_retried_and_logged() -> None:
    gauge, _port, _ = scripted(
        [(b"PR1\r\n", ACK), (ENQ, b"0,2.0\xff00E-2\r\n"), (b"PR1\r\n", ACK), (ENQ, b"0,2.0000E-02\r\n")]
    )
    assert gauge.read_pressure_pa().pressure_pa == pytest.approx(0.02)
    assert len(gauge.link.faults) == 1 and "ProtocolError" in gauge.link.faults[0]


def test_silence_ends_in_a_timeout_within_the_retry_budget() -> None:
    gauge, _, clock = scripted([(b"PR1\r\n", b"")] * 3)
    start = clock.now()
    with pytest.raises(InstrumentTimeout):
        gauge.read_pressure_pa()
    assert clock.now() - start <= gauge.link.retry.worst_case_s(0.0) + 1e-9
    assert len(gauge.link.faults) == 3


def test_sensor_switch_and_type_ids() -> None:
    gauge, _port, _ = scripted(
        [(b"SEN,1,0\r\n", ACK), (b"TID\r\n", ACK), (ENQ, b"TPR/PCR,CMR\r\n"), (b"SEN\r\n", ACK), (ENQ, b"1,0\r\n")]
    )
    gauge.set_sensor(False)
    assert gauge.gauge_types() == ("TPR/PCR", "CMR")  # the TID tokens of docs/instruments/tpg36x.md
    assert gauge.sensor_states() == (1, 0)


# --- every reply parser: nothing escapes but ProtocolError ---------------------------------------
@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=24) | st.text(alphabet="0123456789,.E+- e\x06", max_size=16).map(str.encode))
def test_parsers_raise_only_protocol_errors(got: bytes) -> None:
    for parse in (parse_pressure, parse_error_word, parse_unit, parse_fields, parse_integers):
        try:
            parse(got, name="gauge", sent=b"X")
        except ProtocolError as exc:
            assert exc.got == got
    try:
        code, value = parse_pressure(got)
    except ProtocolError:
        return
    assert 0 <= code <= 6 and math.isfinite(value)


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=20))
def test_driver_with_any_reply_raises_only_typed_errors(junk: bytes) -> None:
    gauge, _, _ = scripted([(b"PR1\r\n", ACK), (ENQ, junk + b"\r\n")] + [(b"PR1\r\n", b"")] * 2)
    with contextlib.suppress(InstrumentError):
        gauge.read_pressure_pa()


# --- emulator against literal bytes --------------------------------------------------------------
def emulator(**options: Any) -> tuple[TPG36xEmulator, StandInLab]:
    lab = StandInLab(VirtualClock())
    return TPG36xEmulator(lab, "gauge", **options), lab


def test_emulator_manual_exchanges() -> None:
    tpg, lab = emulator(gauges=["TPR/PCR", "CMR"], stream=False)
    lab.pressure_pa = 2.0  # 2.0e-2 hPa in the default unit
    assert tpg.feed(b"TID\r\n") == ACK
    assert tpg.feed(b"\x05") == b"TPR/PCR,CMR\r\n"
    assert tpg.feed(b"PR1\r\n") == ACK
    assert tpg.feed(b"\x05") == b"0,2.0000E-02\r\n"  # a,sx.xxxxEsxx; a Pirani (log.): 2 decimals, then 00
    assert tpg.feed(b"FOL,1,2\r\n") == NAK
    assert tpg.feed(b"\x05") == b"0001\r\n"  # syntax error


def test_emulator_framing_variants() -> None:
    tpg, lab = emulator(stream=False)
    assert tpg.feed(b"uni, 2\r") == ACK  # CR only, spaces and case ignored
    assert tpg.feed(b"\x05") == b"2\r\n"
    assert tpg.feed(b"PR") + tpg.feed(b"\x03") + tpg.feed(b"PR1\n") == ACK  # ETX drops "PR"
    assert tpg.feed(b"\x05\x05") == b"0,1.2345E+01\r\n" * 2  # repeated ENQ re-reads
    lab.pressure_pa = 20.0
    assert tpg.feed(b"\x05") == b"0,2.0000E+01\r\n"
    assert tpg.feed(b"UNI,7\r\n") == NAK
    assert tpg.feed(b"ERR\r\n\x05") == ACK + b"0010\r\n"  # inadmissible parameter, then cleared
    assert tpg.feed(b"ERR\r\n\x05") == ACK + b"0000\r\n"
    assert tpg.feed(b"AYT\r\n\x05") == ACK + b"TPG362,PTG28290,44990000,010100,010100\r\n"


def test_emulator_ranges_sensor_switch_and_prx() -> None:
    tpg, lab = emulator(stream=False)
    tpg.feed(b"UNI,2\r\n")
    lab.pressure_pa = 0.01  # below the CMR's 0.1 Pa, inside the PKR's range
    assert tpg.feed(b"PRX\r\n\x05") == ACK + b"1,1.0000E-01,0,1.0200E-02\r\n"  # the PKR: 1.02E-02
    lab.pressure_pa = 5e4
    assert tpg.feed(b"PR1\r\n\x05") == ACK + b"2,1.1000E+04\r\n"
    assert tpg.feed(b"SEN,1,0\r\n") == NAK  # the CMR cannot be switched
    assert tpg.feed(b"SEN,0,1\r\n\x05") == ACK + b"0,1\r\n"
    assert tpg.feed(b"PR2\r\n\x05") == ACK + b"4,0.0000E+00\r\n"
    assert tpg.feed(b"PR3\r\n") == NAK


def test_emulator_faults_and_active_errors() -> None:
    tpg, lab = emulator(stream=False, faults={"sensor_error": [10.0, 20.0], "overrange": [30.0]})
    tpg.feed(b"UNI,2\r\n")
    assert tpg.feed(b"PR1\r\n\x05") == ACK + b"0,1.2345E+01\r\n"
    lab.clock.advance(15.0)
    assert tpg.feed(b"\x05") == b"3,0.0000E+00\r\n"
    assert tpg.feed(b"RES\r\n\x05") == ACK + b"9\r\n"
    lab.clock.advance(20.0)
    assert tpg.feed(b"PR1\r\n\x05") == ACK + b"2,1.1000E+04\r\n"
    assert tpg.feed(b"RES\r\n\x05") == ACK + b"0\r\n"


def test_emulator_streams_from_power_up_until_the_first_byte() -> None:
    tpg, lab = emulator()
    assert tpg.feed(b"") == b""
    lab.clock.advance(3.5)
    assert tpg.feed(b"") == b"0,1.2345E-01,0,1.2600E-01\r\n" * 3  # PRX layout in hPa, once a second
    assert tpg.feed(b"\x03") == b""
    lab.clock.advance(5.0)
    assert tpg.feed(b"") == b""


def test_emulator_logarithmic_gauges_print_two_decimals() -> None:
    # docs/instruments/tpg36x.md#readings-pr1-pr2-prx: for TPR, PKR, IKR, PBR, IMR the 3rd and 4th
    # decimal are always 0; a CMR (linear) prints four.
    tpg, lab = emulator(stream=False)
    tpg.feed(b"UNI,2\r\n")
    assert tpg.feed(b"PRX\r\n\x05") == ACK + b"0,1.2345E+01,0,1.2600E+01\r\n"  # PKR: 12.5919 Pa
    lab.pressure_pa = 9.996  # the PKR's 10.196 Pa rounds to 1.02E+01
    assert tpg.feed(b"PR2\r\n\x05") == ACK + b"0,1.0200E+01\r\n"


def test_emulator_answers_the_mnemonic_table() -> None:
    # docs/instruments/tpg36x.md#other-mnemonics-clients-send: each is acknowledged; ENQ gives its data.
    tpg, _ = emulator(stream=False, serial_number="44998061")
    ask = lambda line: tpg.feed(line + b"\r\n\x05")  # noqa: E731
    assert ask(b"BAU") == ACK + b"0\r\n"  # pylablib's first query at construction
    assert ask(b"BAU,1") == ACK + b"1\r\n"
    assert ask(b"BAU,7") == NAK + b"0010\r\n"  # inadmissible: NAK, then ENQ gives the error word
    assert ask(b"FIL") == ACK + b"1,1\r\n"
    assert ask(b"FIL,0,2") == ACK + b"0,2\r\n"
    assert ask(b"FIL,0") == NAK + b"0001\r\n"  # one value per gauge
    assert ask(b"CAL") == ACK + b"1.000,1.000\r\n"
    assert ask(b"CAL,0.400,1.000") == NAK + b"0010\r\n"  # a linear gauge takes 0.500-2.000
    assert ask(b"CAL") == ACK + b"1.000,1.000\r\n"  # nothing stored by the refused set
    assert ask(b"FSR") == ACK + b"4,5\r\n"  # the CMR's 100 mbar full scale
    for mnemonic, reply in (
        (b"LNG", b"0"),
        (b"DCD", b"2"),
        (b"TMP", b"27"),
        (b"PNR", b"010100"),
        (b"HDW", b"010100"),
        (b"MAC", b"00:A0:41:AE:9D:AD"),
        (b"ETH", b"0,192.168.1.10,255.255.255.0,192.168.1.1"),
    ):
        assert ask(mnemonic) == ACK + reply + b"\r\n", mnemonic
    assert ask(b"ETH,1") == ACK + b"1\r\n"
    assert ask(b"ETH,0,10.0.0.2,255.0.0.0,10.0.0.1") == ACK + b"0,10.0.0.2,255.0.0.0,10.0.0.1\r\n"
    assert ask(b"ETH,0,10.0.0.300,255.0.0.0,10.0.0.1") == NAK + b"0010\r\n"
    assert ask(b"TMP,1") == NAK + b"0001\r\n"  # a read-only mnemonic takes no parameter
    assert ask(b"LOC") == NAK + b"0001\r\n"  # not modelled: refused visibly


def test_emulator_calibration_factor_and_full_scale_scale_the_reading() -> None:
    tpg, lab = emulator(stream=False)
    tpg.feed(b"UNI,2\r\n")
    assert tpg.feed(b"CAL,1.000,2.000\r\n") == ACK
    assert tpg.feed(b"PRX\r\n\x05") == ACK + b"0,1.2345E+01,0,2.5200E+01\r\n"  # the PKR's 12.59 Pa x 2
    assert tpg.feed(b"FSR,5,5\r\n") == ACK  # the CMR configured for 1000 mbar: it has 100
    assert tpg.feed(b"PR1\r\n\x05") == ACK + b"0,1.2345E+02\r\n"
    lab.pressure_pa = 2e4  # beyond the CMR's own range: overrange, whatever FSR says
    assert tpg.feed(b"\x05") == b"2,1.1000E+05\r\n"


def test_emulator_com_streams_at_the_chosen_interval() -> None:
    # docs/instruments/tpg36x.md#power-up-and-continuous-output: COM,0 every 100 ms; a byte ends it.
    tpg, lab = emulator(stream=False)
    assert tpg.feed(b"UNI,2\r\n") == ACK
    assert tpg.feed(b"COM,0\r\n") == ACK
    lab.clock.advance(0.55)
    assert tpg.feed(b"") == b"0,1.2345E+01,0,1.2600E+01\r\n" * 5
    assert tpg.feed(b"\x05") == b"0\r\n" and tpg.feed(b"") == b""  # the ENQ ended the stream
    lab.clock.advance(5.0)
    assert tpg.feed(b"") == b""
    assert tpg.feed(b"COM\r\n") == ACK  # the interval last chosen
    lab.clock.advance(0.1)
    assert tpg.feed(b"").count(b"\r\n") == 1
    assert tpg.feed(b"COM,3\r\n") == NAK


def test_emulator_tpg361_has_one_gauge_and_its_own_part_number() -> None:
    tpg, _ = emulator(model="TPG 361", gauges=["PKR"], stream=False)
    assert tpg.feed(b"AYT\r\n\x05") == ACK + b"TPG361,PTG28040,44990000,010100,010100\r\n"
    assert tpg.feed(b"FIL,2\r\n\x05") == ACK + b"2\r\n"
    assert tpg.feed(b"CAL,0.100\r\n\x05") == ACK + b"0.100\r\n"  # a logarithmic gauge goes lower
    assert tpg.feed(b"PR2\r\n") == NAK


@settings(max_examples=80, deadline=None)
@given(st.lists(st.binary(max_size=12), max_size=4))
def test_emulator_survives_any_bytes(chunks: list[bytes]) -> None:
    tpg, _ = emulator(stream=False)
    for chunk in chunks:
        assert isinstance(tpg.feed(chunk), bytes)
    assert tpg.feed(b"\x03TID\r\n\x05") == ACK + b"CMR,PKR\r\n"  # ETX recovers from any state


# --- driver against emulator, in process (labqsim://), with faults ------------------------------
@pytest.fixture
def served() -> Any:
    """`serve(emulator, faults=None)` -> a labqsim:// URL for it (unregistered afterwards)."""
    from labq.sim_instruments.transports import registry
    from labq.sim_instruments.transports.faults import spec_from_mapping, with_faults

    endpoints = []

    def serve(emulator: Any, faults: dict[str, Any] | None = None) -> str:
        wrapped = with_faults(emulator, spec_from_mapping(faults or {}), seed=1)
        endpoints.append(registry.register_serial(f"tpg-test-{len(endpoints)}", wrapped))
        return f"labqsim://{endpoints[-1].name}"

    yield serve
    for endpoint in endpoints:
        registry.unregister(endpoint)


def test_driver_against_emulator(served: Any) -> None:
    tpg, lab = emulator(model="TPG 362")
    url = served(tpg)
    lab.clock.advance(4.2)  # the gauge has been streaming since power-up: the driver must drop it
    gauge = TPG36x(SerialLink(url, name="gauge", clock=lab.clock, timeout_s=0.5), name="gauge", clock=lab.clock)
    assert gauge.idn.startswith("TPG362,") and gauge.link.faults == []
    for pressure_pa in (12.345, 0.5, 3000.0):
        lab.pressure_pa = pressure_pa
        reading = gauge.read_pressure_pa()
        assert reading.ok and reading.pressure_pa == pytest.approx(pressure_pa, rel=1e-4)  # 5 digits
    lab.pressure_pa = 0.01
    assert gauge.read_pressure_pa().status is GaugeStatus.UNDERRANGE
    snap = gauge.snapshot()
    assert (snap["idn"], snap["channels"], snap["unit"], snap["gauges"]) == (gauge.idn, [1], "Pa", ["CMR", "PKR"])
    assert snap["calibration_factors"] == [1.0, 1.0]
    assert gauge.reading() == {"pressure_pa": pytest.approx(0.1), "status": "underrange"}
    with pytest.raises(GaugeCommandError, match="inadmissible"):
        gauge.command("UNI,9")
    assert gauge.errors() == []
    channel2 = TPG36x(SerialLink(url, name="gauge", clock=lab.clock), name="gauge", clock=lab.clock, channel=2)
    assert channel2.read_pressure_pa().pressure_pa == pytest.approx(0.0102, rel=1e-4)


def test_the_world_pumping_down_through_the_gauge(served: Any) -> None:
    from labq.sim_instruments.world.lab import Lab

    lab = Lab.for_tests(VirtualClock(), seed=2, gauges={"gauge": 1.03})
    url = served(TPG36xEmulator(lab, "gauge", faults={"sensor_error": [900.0, 960.0]}))
    gauge = TPG36x(SerialLink(url, name="gauge", clock=lab.clock, timeout_s=0.5), name="gauge", clock=lab.clock)
    assert gauge.read_pressure_pa().status is GaugeStatus.OVERRANGE  # atmosphere, beyond the CMR
    lab.clock.sleep(600.0)
    assert gauge.read_pressure_pa().status is GaugeStatus.UNDERRANGE  # near base pressure: below the CMR
    lab.vacuum.set_target_pa(5.0)  # open the leak valve
    lab.clock.sleep(200.0)
    reading = gauge.read_pressure_pa()
    assert reading.ok and reading.pressure_pa == pytest.approx(1.03 * lab.vacuum.pressure_pa(), rel=1e-4)
    assert reading.pressure_pa == pytest.approx(1.03 * 5.0, rel=1e-3)
    lab.clock.sleep(110.0)
    assert gauge.read_pressure_pa().status is GaugeStatus.ERROR
    assert gauge.active_errors() == (9,)


@pytest.mark.parametrize(
    ("faults", "seen"),
    [
        ({"disconnect_after_writes": 12}, "disconnect"),
        ({"corrupt_byte_probability": 0.01}, "ProtocolError"),
        ({"timeout_probability": 0.2}, "InstrumentTimeout"),
    ],
)
def test_link_faults_end_in_a_retry_or_a_typed_error(served: Any, faults: dict[str, Any], seen: str) -> None:
    tpg, lab = emulator(stream=False)
    url = served(tpg, faults)
    link = SerialLink(url, name="gauge", clock=lab.clock, timeout_s=0.2, retry=RetryPolicy(4, 0.05, 2.0))
    gauge = TPG36x(link, name="gauge", clock=lab.clock)
    good = 0
    for _ in range(30):
        start = lab.clock.now()
        with contextlib.suppress(InstrumentError):  # a typed error after the retries is allowed
            good += gauge.read_pressure_pa().pressure_pa == pytest.approx(12.345, rel=1e-4)
        assert lab.clock.now() - start <= 4 * 4 * 0.2 + link.retry.worst_case_s(0.2)  # bounded
    # The mnemonic protocol has no checksum: a flipped digit bit can read as another number, as on a
    # bench; everything else is retried to the right value.
    assert good >= 25 and any(seen in fault for fault in link.faults)


# --- through the real stack: pyserial socket:// against `labq sim serve` ------------------------
SERVE_BENCH = """
[bench]
name = "TPG over loopback TCP"
clock = "scaled"
time_scale = 1.0
[simulation]
seed = 5
[instruments.gauge]
driver = "tpg36x"
port = "socket://127.0.0.1:0"
"""


def test_driver_against_labq_sim_serve(tmp_path: Any) -> None:
    import time

    with sim_serve(tmp_path / "bench.toml", SERVE_BENCH) as served:  # SIGTERM on leaving, checks exit 0
        entry, clock = served["instruments"]["gauge"], served_clock(served)
        assert entry["model"] == "TPG 362"
        time.sleep(1.2)  # let the gauge stream a line or two since power-up
        link = SerialLink(entry["serial_url"], name="gauge", clock=clock, timeout_s=1.0)
        gauge = TPG36x(link, name="gauge", clock=clock)
        assert gauge.idn.startswith("TPG362,PTG28290,")
        reading = gauge.read_pressure_pa()  # the chamber starts at atmosphere: beyond the CMR's range
        assert reading.status is GaugeStatus.OVERRANGE and reading.pressure_pa == pytest.approx(1.1e4)
        assert gauge.gauge_types() == ("CMR", "PKR")
        with pytest.raises(GaugeCommandError, match="syntax"):
            gauge.command("XYZ")
        assert link.faults == []
        gauge.close()


def test_channel_list_falls_back_below_the_manometer_range():
    """`channel = [1, 2]`: the CMR on channel 1 where it reaches, the PKR on channel 2 below 0.1 Pa."""
    from labq.bench import open_bench

    bench = open_bench("data/benches/sim.toml")
    try:
        gauge, lab = bench.gauge, bench.lab
        gauge.channels = [1, 2]
        lab.vacuum.set_target_pa(0.02)
        bench.clock.sleep(3600)
        reading = gauge.read_pressure_pa()
        assert reading.ok
        # the PKR is logarithmic: three significant digits (docs/instruments/tpg36x.md#readings-pr1-pr2-prx)
        assert reading.pressure_pa == pytest.approx(lab.gauge_pressure_pa(f"{gauge.name}.2"), rel=5e-3)
        lab.vacuum.set_target_pa(10.0)
        bench.clock.sleep(3600)
        reading = gauge.read_pressure_pa()
        assert reading.pressure_pa == pytest.approx(lab.gauge_pressure_pa(gauge.name), rel=1e-3)
    finally:
        bench.close()

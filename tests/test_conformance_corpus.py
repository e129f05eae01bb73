"""The conformance corpus (tests/conformance/*.toml): its integrity, and replays that hold the code to it.

Integrity: every file loads, has at least 25 exchanges, cites its sources, and every pattern, hex string and
Modbus frame is well formed. Replays: every SR830 and E5061B sequence fed to a fresh emulator, and the
SR830 driver run against a scripted port playing a corpus sequence. A sequence that shows a known defect
(docs/instruments/README.md, the row named in the reason) is `xfail(strict=False)` until the code is fixed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conformance import corpus
from labq.drivers.link import RetryPolicy, SerialLink
from support import PortLink, ScriptedPort, StandInChamberLab

from labq.clock import VirtualClock

REPO = Path(__file__).resolve().parent.parent
MIN_EXCHANGES = 25


# ------------------------------------------------------------------------------------------ integrity
@pytest.mark.parametrize("name", corpus.names())
def test_a_corpus_file_is_complete(name: str) -> None:
    c = corpus.load(name)
    exchanges = list(c.exchanges())
    assert c.instrument == name
    assert len(exchanges) >= MIN_EXCHANGES, f"{name}: {len(exchanges)} exchanges, at least {MIN_EXCHANGES} needed"
    assert (REPO / c.doc).is_file(), f"{name}: its doc {c.doc} is missing"
    cited = {entry.split(" ", 1)[0].rstrip(":,") for ex in exchanges for entry in ex.source}
    assert cited == set(c.sources), f"{name}: [sources] keys never cited: {set(c.sources) - cited}"
    for sequence in c.sequences:
        assert sequence.id.startswith(f"{name}-"), sequence.id
    for ex in exchanges:
        assert ex.source and all(s.strip() for s in ex.source), ex.where
        assert ex.sent or ex.kind == "unsolicited", ex.where
        assert ex.answer.matches(ex.answer.example), f"{ex.where}: the example does not match its own answer"


@pytest.mark.parametrize("name", corpus.names())
def test_modbus_frames_carry_a_valid_crc(name: str) -> None:
    c = corpus.load(name)
    if c.protocol != "modbus-rtu":
        pytest.skip(f"{name} is not Modbus RTU")
    for ex in c.exchanges():
        if ex.sent and ex.crc == "valid":
            assert corpus.crc_ok(ex.sent), f"{ex.where}: the sent frame's CRC is wrong ({ex.sent.hex(' ')})"
        if ex.answer.example:
            assert corpus.crc_ok(ex.answer.example), f"{ex.where}: the answer's CRC is wrong"


def test_the_modbus_crc_gives_the_catalogue_check_value() -> None:
    # CRC-16/MODBUS of the ASCII digits "123456789" is 0x4B37 (the check value of the CRC catalogue of
    # parametrised CRC algorithms); the frame carries it low byte first.
    assert corpus.modbus_crc(b"123456789") == bytes([0x37, 0x4B])
    assert corpus.crc_ok(b"123456789\x37\x4b") and not corpus.crc_ok(b"123456789\x4b\x37")


@pytest.mark.parametrize(
    ("template", "good", "bad"),
    [
        ("{sr830}\n", b"-4.17234e-007\n", b"-4.17234e-07\n"),  # three-digit exponents only
        ("{int:3..4}\n", b"4\n", b"5\n"),
        ("{float=1000~0.05}\n", b"1000.04\n", b"1000.1\n"),
        ("{block:4}\n", b"#14abcd\n", b"#15abcd\n"),  # the length field must agree with the bytes
        ("{block}\n", b"#6000002\x00\n\n", b"#6000003\x00\n\n"),
        ("{nr3c*2}{float}\n", b"1,2,3\n", b"1,2\n"),
    ],
)
def test_templates_accept_what_they_say_and_nothing_else(template: str, good: bytes, bad: bytes) -> None:
    formats = {
        **corpus.BUILTIN_FORMATS,
        "sr830": r"[+-]?(?:\d+\.?\d*|\.\d+)(?:e[+-]\d{3})?",
        "nr3c": r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?,",
    }
    compiled = corpus.Template.compile(template, formats)
    assert compiled.matches(good) and not compiled.matches(bad)


def _file(**exchange: Any) -> dict[str, Any]:
    ex = {"sent": "X?\n", "answer": "1\n", "source": ["M p. 1"], "confidence": "high", **exchange}
    return {
        "instrument": {"name": "x", "model": "X", "protocol": "ascii-lines", "doc": "docs/x.md"},
        "sources": {"M": "A manual"},
        "sequence": [{"id": "x-a", "title": "t", "interface": "gpib", "exchange": [ex]}],
    }


@pytest.mark.parametrize(
    ("exchange", "complaint"),
    [
        ({"source": ["Nobody said so"]}, "does not start with a key of"),
        ({"confidence": "medium"}, "needs a note"),
        ({"confidence": "sure"}, "confidence must be one of"),
        ({"answer_pattern": "{int}\n", "example": "one\n", "answer": None}, "does not match"),
        ({"answer_pattern": "{nothing}\n", "example": "1\n", "answer": None}, "unknown format"),
        ({"answer_pattern": "{int\n", "example": "1\n", "answer": None}, "unbalanced brace"),
        ({"answer_hex": "01 0G", "answer": None}, "bad hex byte"),
        ({"sent": ""}, "unsolicited"),
        ({"sent_pattern": "Y {float}\n"}, "does not match its own sent_pattern"),
        ({"crc": "maybe"}, "crc must be one of"),
    ],
)
def test_the_loader_refuses_a_malformed_exchange(exchange: dict[str, Any], complaint: str) -> None:
    data = _file(**exchange)
    ex = data["sequence"][0]["exchange"][0]
    for key in [k for k, v in ex.items() if v is None]:
        del ex[key]
    with pytest.raises(corpus.CorpusError, match=complaint):
        corpus.parse("x.toml", data)


def test_the_loader_refuses_an_unknown_interface_or_protocol() -> None:
    data = _file()
    data["sequence"][0]["interface"] = "bluetooth"
    with pytest.raises(corpus.CorpusError, match="interface must be one of"):
        corpus.parse("x.toml", data)
    data = _file()
    data["instrument"]["protocol"] = "morse"
    with pytest.raises(corpus.CorpusError, match="protocol must be one of"):
        corpus.parse("x.toml", data)


# ------------------------------------------------------------------------------------------ emulator side
KNOWN: dict[str, str] = {}
REPLAYED = ("sr830", "e5061b", "tpg36x", "watlow_f4", "espec")  # every sequence replayed into the emulator
NOT_MODELLED = ("SH series", "EHS")  # `applies_to` of sequences for chambers the Espec emulator does not model


def _emulator(instrument: str, sequence: corpus.Sequence) -> tuple[Any, Any]:
    """A fresh emulator of `instrument`, framed for the sequence's interface, and its lab."""
    from labq.sim_instruments.emulators.e5061b import E5061BEmulator
    from labq.sim_instruments.emulators.sr830 import SR830Emulator
    from labq.sim_instruments.world import Lab

    if instrument in ("tpg36x", "watlow_f4", "espec"):
        return _stand_in_emulator(instrument, sequence)
    lab = Lab.for_tests(
        VirtualClock(),
        seed=830,
        duts={"gyro": {"probe": "inst", "package": "sealed"}},
        chamber={"fluctuation_k": 0.0, "initial_c": 20.0},
    )
    if instrument == "e5061b":
        return E5061BEmulator(lab, "inst"), lab
    framing = {"interface": "rs232", "reply_terminator": "\r"} if sequence.interface == "rs232" else {}
    reference = (
        {"external_reference_hz": sequence.state["external_reference_hz"]}
        if ("external_reference_hz" in sequence.state)
        else {}
    )  # a signal on REF IN
    return SR830Emulator(lab, "inst", **framing, **reference), lab


class _GaugeLab:
    """The world a TPG emulator reads: one pressure at both gauges (gauge 2 with its own 2 % error)."""

    def __init__(self, pressure_pa: float) -> None:
        self.clock, self.pressure_pa = VirtualClock(), pressure_pa

    def gauge_pressure_pa(self, name: str) -> float:
        return self.pressure_pa * (1.0 if name == "inst" else 1.02)


def _stand_in_emulator(instrument: str, sequence: corpus.Sequence) -> tuple[Any, Any]:
    """The gauge's or a chamber's emulator over a stand-in world holding the sequence's `state`; what the
    state says of settings (a switched-off gauge, the F4's decimals and units) is set over the wire."""
    from labq.sim_instruments.emulators.espec import EspecEmulator
    from labq.sim_instruments.emulators.tpg36x import TPG36xEmulator
    from labq.sim_instruments.emulators.watlow_f4 import WatlowF4Emulator

    state = sequence.state
    if any(model in sequence.applies_to for model in NOT_MODELLED):
        pytest.skip(f"the emulator does not model {sequence.applies_to}")
    if instrument == "tpg36x":
        lab: Any = _GaugeLab(state["pressure_pa"])
        gauge = TPG36xEmulator(
            lab,
            "inst",
            model=state.get("model", "TPG 362"),
            gauges=list(state["gauges"]),
            stream=state.get("power") == "just switched on",
        )
        if state.get("sensor2") == "off":
            gauge.feed(b"SEN,0,1\r\n")
        return gauge, lab
    lab = StandInChamberLab(setpoint_c=20.0, air_c=state["air_c"])
    if instrument == "espec":
        controller = "P-300" if sequence.applies_to.startswith("P-300") else "SCP-220"
        return EspecEmulator(lab, "inst", address=state.get("address"), controller=controller), lab
    f4 = WatlowF4Emulator(lab, "inst", range_c=state.get("range_c", (-73.0, 190.0)))
    for register, value in ((606, state["decimals"]), (901, 1 if state["units"] == "C" else 0)):
        frame = bytes([1, 6]) + register.to_bytes(2, "big") + value.to_bytes(2, "big")
        assert f4.feed(frame + corpus.modbus_crc(frame)) != b"", f"setting register {register} was refused"
    lab.clock.sleep(0.1)  # a silent gap before the sequence's first frame
    return f4, lab


def _known(sequence_id: str) -> list[Any]:
    return [pytest.mark.xfail(reason=KNOWN[sequence_id], strict=False)] if sequence_id in KNOWN else []


@pytest.mark.parametrize(
    ("instrument", "sequence"),
    [pytest.param(name, s, id=s.id, marks=_known(s.id)) for name in REPLAYED for s in corpus.load(name).sequences],
)
def test_the_emulator_answers_as_the_corpus_says(instrument: str, sequence: corpus.Sequence) -> None:
    emulator, lab = _emulator(instrument, sequence)
    feed = _scpi_feed(emulator, lab.clock) if instrument == "e5061b" else emulator.feed
    assert corpus.emulator_mismatches(sequence, feed, lab.clock, lambda: emulator.ready_at) == []


# -- SR830 and E5061B replays (issue 14, SCPI side) -------------------------------------------------------
def _scpi_feed(emulator: Any, clock: VirtualClock) -> Any:
    """`feed` as a transport drives it: a message that `*WAI` holds is answered when the transport polls
    the idle line at `ready_at` (the pending sweep's end), so lab time passes to then first."""

    def feed(data: bytes) -> bytes:
        got = emulator.feed(data)
        if not got and emulator.holding():
            clock.sleep(max(emulator.ready_at - clock.now(), 0.0))
            got = emulator.feed(b"")
        return got

    return feed


# ------------------------------------------------------------------------------------------ driver side
class CorpusPort(ScriptedPort):
    """A scripted pyserial port playing a corpus sequence: each write must be that exchange's message (or
    a form its `sent_pattern` allows); the exchange's example answer is then waiting to be read."""

    def __init__(self, exchanges: list[corpus.Exchange]) -> None:
        assert all(ex.sent for ex in exchanges), "a driver replay has no unsolicited exchanges"
        super().__init__([])
        self.exchanges = list(exchanges)

    def write(self, data: bytes) -> int:
        data = bytes(data)
        self.written.append(data)
        assert self.exchanges, f"unexpected write {data!r}: the corpus sequence is finished"
        ex = self.exchanges.pop(0)
        assert ex.driver_may_send(data), f"wrote {data!r}; {ex.where} expects {ex.sent!r}"
        self.rx += ex.answer.example
        return len(data)


def test_the_sr830_driver_follows_the_corpus_over_rs232() -> None:
    """Connect (OUTX 0 first), configure, check *ESR?, set and read FREQ, SNAP? 1,2: `sr830-rs232-session`."""
    from labq.drivers.srs_sr830 import SR830

    sequence = corpus.load("sr830").sequence("sr830-rs232-session")
    port, clock = CorpusPort(list(sequence.exchanges)), VirtualClock()
    lockin = SR830(PortLink(port, clock, "lockin"), name="lockin", clock=clock, interface="serial")
    lockin.frequency_hz = 121.98
    assert lockin.frequency_hz == pytest.approx(121.98)
    assert lockin.xy_v == pytest.approx((-4.17234e-7, -5.9605e-7))
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def test_the_tpg36x_driver_connects_as_the_corpus_says() -> None:
    """ETX, UNI,2, UNI, AYT through ENQ: `tpg36x-connect`."""
    from labq.drivers.pfeiffer_tpg36x import TPG36x

    sequence = corpus.load("tpg36x").sequence("tpg36x-connect")
    port, clock = CorpusPort(list(sequence.exchanges)), VirtualClock()
    gauge = TPG36x(PortLink(port, clock, "gauge"), name="gauge", clock=clock)
    assert (gauge.unit_code, gauge.model) == (2, "TPG 362")
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def test_the_watlow_f4_driver_reads_as_the_corpus_says() -> None:
    """606 and 901 at connect, then PV 100 and SP 300, as Modbus frames: `watlow_f4-read-basics`."""
    from labq.drivers.watlow_f4 import WatlowF4

    sequence = corpus.load("watlow_f4").sequence("watlow_f4-read-basics")
    port, clock = CorpusPort(list(sequence.exchanges)), VirtualClock()
    chamber = WatlowF4(PortLink(port, clock, "chamber"), name="chamber", clock=clock)
    assert chamber.read_temperature_c() == pytest.approx(25.3)
    assert chamber.read_setpoint_c() == pytest.approx(25.0)
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def test_the_espec_driver_follows_the_corpus_over_rs485() -> None:
    """Mode, status, set point and temperature with address 1: the first four exchanges of `espec-rs485`."""
    from labq.drivers.espec import Espec

    sequence = corpus.load("espec").sequence("espec-rs485")
    port, clock = CorpusPort(list(sequence.exchanges[:4])), VirtualClock()
    chamber = Espec(PortLink(port, clock, "chamber"), name="chamber", clock=clock, address=1)
    chamber.set_mode("CONSTANT")
    assert chamber.status().mode == "CONSTANT"
    chamber.set_setpoint_c(25.0)
    assert chamber.read_temperature()[1] == pytest.approx(25.0)
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


# ------------------------------------------------------------------------------------------ driver side:
# the serial instruments (TPG 36x, Watlow F4, Espec). Each replay plays exchanges of the corpus through
# `CorpusPort`: the driver's own operation must send exactly these messages and parse these answers.
def _exchanges(instrument: str, sequence_id: str, *numbers: int) -> list[corpus.Exchange]:
    """Exchanges of one sequence by their 1-based number in the corpus file (all of them if none named)."""
    exchanges = corpus.load(instrument).sequence(sequence_id).exchanges
    return list(exchanges) if not numbers else [exchanges[n - 1] for n in numbers]


def _replay_tpg(exchanges: list[corpus.Exchange], **options: Any) -> tuple[Any, CorpusPort]:
    """A TPG driver connected over a `CorpusPort` that plays labq's connect (`tpg36x-connect`) first."""
    from labq.drivers.pfeiffer_tpg36x import TPG36x

    connect = [] if options.get("interface") == "rs485" else _exchanges("tpg36x", "tpg36x-connect")
    port, clock = CorpusPort(connect + exchanges), VirtualClock()
    return TPG36x(PortLink(port, clock, "gauge"), name="gauge", clock=clock, **options), port


def test_the_tpg36x_driver_reads_pressures_as_the_corpus_says() -> None:
    """PR1 of the CMR (four decimals) and PR2 of the PKR (two, `1.2600E+02`): `tpg36x-read-pressures`."""
    gauge, port = _replay_tpg(_exchanges("tpg36x", "tpg36x-read-pressures", 2, 3))
    assert gauge.read_pressure_pa().pressure_pa == pytest.approx(123.4)
    assert port.exchanges == []
    gauge, port = _replay_tpg(_exchanges("tpg36x", "tpg36x-read-pressures", 5, 6), channel=2)
    assert gauge.read_pressure_pa().pressure_pa == pytest.approx(126.0)
    assert port.exchanges == []


def test_the_tpg36x_driver_reports_refusals_as_the_corpus_says() -> None:
    """A NAK, then ERR's word named; ERR read clear; a refused unit code; the unit read back: `tpg36x-errors`."""
    from labq.drivers.pfeiffer_tpg36x import GaugeCommandError, parse_unit

    gauge, port = _replay_tpg(_exchanges("tpg36x", "tpg36x-errors", *range(2, 12)))
    with pytest.raises(GaugeCommandError, match="syntax error"):
        gauge.command("XYZ")
    assert gauge.errors() == []
    with pytest.raises(GaugeCommandError, match="inadmissible parameter"):
        gauge.command("UNI,9")
    assert gauge.query("UNI", parse_unit) == 2
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def test_the_tpg36x_driver_switches_a_sensor_as_the_corpus_says() -> None:
    """Channel 2 off (status 4), SEN read, switched on with SEN,0,2, read again: `tpg36x-sensor-switch`."""
    from labq.roles import GaugeStatus

    gauge, port = _replay_tpg(_exchanges("tpg36x", "tpg36x-sensor-switch"), channel=2)
    assert gauge.read_pressure_pa().status is GaugeStatus.OFF
    assert gauge.sensor_states() == (0, 1)
    gauge.set_sensor(True)
    assert gauge.sensor_states() == (0, 2)
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def test_the_tpg36x_driver_records_its_settings_as_the_corpus_says() -> None:
    """TID and CAL (the settings a run records; FIL is not read), then RES: `tpg36x-mnemonic-table`."""
    table = _exchanges("tpg36x", "tpg36x-mnemonic-table")
    gauge, port = _replay_tpg(table[0:2] + table[4:8])
    assert gauge.gauge_types() == ("CMR", "PKR")
    assert gauge.calibration_factors() == (1.0, 1.0)
    assert gauge.active_errors() == (0,)
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def test_the_tpg36x_driver_frames_rs485_with_cr_alone() -> None:
    """`interface = "rs485"`: every message ends with CR alone, as the manual requires: `tpg36x-rs485-cr-only`."""
    gauge, port = _replay_tpg(_exchanges("tpg36x", "tpg36x-rs485-cr-only"), interface="rs485")
    assert gauge.read_pressure_pa().pressure_pa == pytest.approx(123.4)
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def _replay_f4(exchanges: list[corpus.Exchange]) -> tuple[Any, CorpusPort]:
    """An F4 driver over a `CorpusPort` playing `exchanges`, which begin with its connect (606, 901)."""
    from labq.drivers.watlow_f4 import WatlowF4

    port, clock = CorpusPort(exchanges), VirtualClock()
    return WatlowF4(PortLink(port, clock, "chamber"), name="chamber", clock=clock), port


def test_the_watlow_f4_driver_writes_setpoints_as_the_corpus_says() -> None:
    """SP1 written with function 06 (the echo checked) and read back, positive and negative."""
    connect = _exchanges("watlow_f4", "watlow_f4-read-basics", 1, 2)
    chamber, port = _replay_f4(connect + _exchanges("watlow_f4", "watlow_f4-setpoint-writes"))
    chamber.write_setpoint_c(25.0)
    assert chamber.read_setpoint_c() == pytest.approx(25.0)
    chamber.write_setpoint_c(-40.0)
    assert chamber.read_setpoint_c() == pytest.approx(-40.0)
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def test_the_watlow_f4_driver_raises_a_refused_setpoint_as_the_corpus_says() -> None:
    """A set point above 603 gets exception 03, which is raised and leaves SP1 as it was."""
    from labq.drivers.watlow_f4 import ModbusExceptionReply

    connect = _exchanges("watlow_f4", "watlow_f4-read-basics", 1, 2)
    chamber, port = _replay_f4(connect + _exchanges("watlow_f4", "watlow_f4-exceptions", 1, 4, 5))
    chamber.write_setpoint_c(25.0)
    with pytest.raises(ModbusExceptionReply, match="illegal data value"):
        chamber.write_setpoint_c(999.9)
    assert chamber.read_setpoint_c() == pytest.approx(25.0)
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def test_the_watlow_f4_driver_scales_by_decimals_and_units_as_the_corpus_says() -> None:
    """606 = 0: whole degrees; 901 = 0: °F converted to °C."""
    basics = _exchanges("watlow_f4", "watlow_f4-read-basics")
    no_decimals = _exchanges("watlow_f4", "watlow_f4-no-decimals")
    chamber, port = _replay_f4([no_decimals[0], basics[1], no_decimals[1]])
    assert chamber.read_temperature_c() == pytest.approx(25.0)
    assert port.exchanges == []
    fahrenheit = _exchanges("watlow_f4", "watlow_f4-fahrenheit")
    chamber, port = _replay_f4([basics[0], *fahrenheit])
    assert chamber.read_temperature_c() == pytest.approx(25.3, abs=0.03)  # 77.5 °F
    assert port.exchanges == []


def test_the_watlow_f4_driver_reads_status_as_the_corpus_says() -> None:
    """102, 106, 200, 2000: alarm 2 disabled (10) is no alarm; conditioning on is CONSTANT; then event 1
    switched on and off (`watlow_f4-clock-events-profile`)."""
    connect = _exchanges("watlow_f4", "watlow_f4-read-basics", 1, 2)
    events = _exchanges("watlow_f4", "watlow_f4-clock-events-profile", 3, 5)
    chamber, port = _replay_f4(connect + _exchanges("watlow_f4", "watlow_f4-status") + events)
    status = chamber.status()
    assert (status.mode, status.alarm, status.messages) == ("CONSTANT", False, ())
    chamber.set_conditioning(True)
    chamber.set_conditioning(False)
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def _replay_espec(exchanges: list[corpus.Exchange], **options: Any) -> tuple[Any, CorpusPort]:
    from labq.drivers.espec import Espec

    port, clock = CorpusPort(exchanges), VirtualClock()
    return Espec(PortLink(port, clock, "chamber"), name="chamber", clock=clock, **options), port


def test_the_espec_driver_reads_an_ehs_chamber_as_the_corpus_says() -> None:
    """The EHS manual's own RS-485 examples: `1,MON?` with humidity, `1,MODE?` answered with a code."""
    chamber, port = _replay_espec(_exchanges("espec", "espec-ehs-monitors", 1, 2), address=1)
    status = chamber.status()
    assert (status.mode, status.alarm) == ("CONSTANT", False)
    assert chamber.read_mode() == "CONSTANT"  # code 0: constant mode
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def test_the_espec_driver_sets_and_reads_as_the_corpus_says() -> None:
    """The set point, the alarm limits with it, the mode: echoes checked, `TEMP?` read back (`espec-settings`)."""
    settings = _exchanges("espec", "espec-settings")
    chamber, port = _replay_espec(settings[0:2] + settings[5:9])
    chamber.set_setpoint_c(25.0)
    assert chamber.read_setpoint_c() == pytest.approx(25.0)
    chamber.set_mode("CONSTANT")
    assert chamber.read_mode() == "CONSTANT"
    chamber.safe_state()  # STANDBY
    assert chamber.status().mode == "STANDBY"
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def test_the_espec_driver_raises_refusals_as_the_corpus_says() -> None:
    """`NA:DATA OUT OF RANGE` raised by name, not retried; the set point left as it was (`espec-errors`)."""
    from labq.drivers.espec import EspecRefused

    errors = _exchanges("espec", "espec-errors")
    chamber, port = _replay_espec([errors[0], errors[3], errors[4]])
    chamber.set_setpoint_c(25.0)
    with pytest.raises(EspecRefused, match="DATA OUT OF RANGE"):
        chamber.set_setpoint_c(999.0)
    assert chamber.read_setpoint_c() == pytest.approx(25.0) and chamber.link.faults == []
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def test_the_espec_driver_identifies_as_the_corpus_says() -> None:
    """`TYPE?` then `ROM?` (`espec-identify`)."""
    chamber, port = _replay_espec(_exchanges("espec", "espec-identify"))
    assert chamber.identify() == "Espec,T,S2,150.0,ROM P1.10"
    assert port.exchanges == []


class _LfPortLink(SerialLink):
    """A `SerialLink` over a scripted port whose replies end with LF (a GPIB or LAN message, as a VISA
    resource frames it), with the same retry policy as `PortLink`."""

    def __init__(self, port: Any, clock: VirtualClock, name: str) -> None:
        self._port = port
        super().__init__("fake://", name=name, clock=clock, retry=RetryPolicy(3, 0.05, 2.0), read_termination="\n")

    def open(self) -> None:
        self.serial = self._port


def _replayed_port(instrument: str, sequence_id: str) -> tuple[CorpusPort, VirtualClock]:
    sequence = corpus.load(instrument).sequence(sequence_id)
    return CorpusPort(list(sequence.exchanges)), VirtualClock()


def test_the_sr830_driver_takes_a_stepped_sweep_point_as_the_corpus_says() -> None:
    """GPIB: connect, then one point (FREQ, FREQ? for the frequency held, LIAS?, SNAP? 1,2):
    `sr830-gpib-stepped-point`."""
    from labq.drivers.srs_sr830 import SR830

    port, clock = _replayed_port("sr830", "sr830-gpib-stepped-point")
    lockin = SR830(_LfPortLink(port, clock, "lockin"), name="lockin", clock=clock)
    fr = lockin.frequency_response(3999.6, 3999.6, 1, settle_s=0.0, integration_s=0.1)
    assert fr.frequency_hz.tolist() == [3999.6] and fr.response[0] == pytest.approx(-0.000550798 - 0.000890119j)
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def test_the_sr830_driver_records_and_reads_a_ringdown_over_rs232_as_the_corpus_says() -> None:
    """9600 baud: the buffer read in 256-point TRCA? chunks (4 s of wire each): `sr830-rs232-ringdown-readout`."""
    from labq.drivers.srs_sr830 import SR830

    port, clock = _replayed_port("sr830", "sr830-rs232-ringdown-readout")
    link = PortLink(port, clock, "lockin")
    assert link.baudrate == 9600
    lockin = SR830(link, name="lockin", clock=clock, interface="serial")
    rd = lockin.ringdown(3999.6, excite_s=1.0, record_s=5.0, time_constant_s=0.01, sample_rate_hz=64.0)
    assert rd.demod_hz == 3999.6 and rd.settings["buffer_points"] == 322
    assert np.all(rd.envelope == 1e-6 - 2e-7j)
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"


def test_the_e5061b_driver_connects_and_sweeps_as_the_corpus_says() -> None:
    """Bus trigger, REAL/SWAP, one S21 trace; a 3-point sweep waited with *OPC? and read as float64 blocks:
    `e5061b-s21-sweep-session`."""
    from labq.drivers.keysight_e5061b import E5061B

    port, clock = _replayed_port("e5061b", "e5061b-s21-sweep-session")
    vna = E5061B(_LfPortLink(port, clock, "vna"), name="vna", clock=clock, parameter="S21")
    fr = vna.frequency_response(3990.0, 4010.0, 3, settle_s=0.1, integration_s=0.01)
    assert fr.frequency_hz.tolist() == [3990.0, 4000.0, 4010.0] and fr.settings["sweep_time_s"] == 0.33
    assert port.exchanges == [], f"the driver stopped before {port.exchanges[0].where}"

"""Pfeiffer TPG 361/362 gauge controller (mnemonic protocol): pressure in Pa with the sensor status.

Framing (docs/instruments/tpg36x.md#framing): the host sends `MNE[,args]\\r\\n` (CR alone on RS-485,
`interface="rs485"`: the manual forbids line feeds on the half-duplex bus), the gauge answers ACK
`\\x06\\r\\n` or NAK `\\x15\\r\\n`; a bare ENQ `\\x05` then fetches `data\\r\\n`. After a NAK the error
word (`ERR`) says why. ETX `\\x03` clears the gauge's input buffer. A gauge may be sending values by
itself (continuous output, `COM`), so `connect` sends ETX and drops whatever is waiting. The unit is
set to pascal (`UNI,2`) at connect and read back; a reading in any other unit is still converted from
the unit the gauge reports. Logarithmic gauges print two significant decimals (`1.2600E+02`), linear
ones four; both parse alike.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from labq.drivers.instrument import Driver
from labq.drivers.link import Link

from labq.clock import Clock
from labq.errors import InstrumentError, ProtocolError
from labq.roles import GaugeReading, GaugeStatus

T = TypeVar("T")

ACK, NAK, ENQ, ETX = b"\x06", b"\x15", b"\x05", b"\x03"

# `PRx` status digit -> role status (manual: 0 ok, 1 underrange, 2 overrange, 3 sensor error,
# 4 sensor off, 5 no sensor, 6 identification error).
STATUS_CODES: dict[int, GaugeStatus] = {
    0: GaugeStatus.OK,
    1: GaugeStatus.UNDERRANGE,
    2: GaugeStatus.OVERRANGE,
    3: GaugeStatus.ERROR,
    4: GaugeStatus.OFF,
    5: GaugeStatus.ERROR,
    6: GaugeStatus.ERROR,
}
STATUS_TEXT = {3: "sensor error", 4: "sensor off", 5: "no sensor", 6: "identification error"}

# `UNI` code -> (name, pascal per unit); the 36x codes (26x: 0 mbar, 1 Torr, 2 Pa).
UNITS: dict[int, tuple[str, float | None]] = {
    0: ("mbar", 100.0),
    1: ("Torr", 101325.0 / 760.0),
    2: ("Pa", 1.0),
    3: ("Micron", 101325.0 / 760.0e3),
    4: ("hPa", 100.0),
    5: ("V", None),
}
UNIT_PA = 2

# `ERR` word, one bit per digit (36x/26x).
ERROR_BITS = ("controller error", "no hardware", "inadmissible parameter", "syntax error")

_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[Ee][+-]?\d+)?"
_PRESSURE = re.compile(rf"([0-9]),({_NUMBER})")
_WORD = re.compile(r"[01]{4}")
_INTEGER_LIST = re.compile(r"\d+(?:,\d+)*")
_MODEL = re.compile(r"TPG ?(\d{3})")  # AYT's type: `TPG362` (a recorded unit) or `TPG 362` (InstrumentKit)
INTERFACES = {"usb": "\r\n", "rs485": "\r"}  # host -> gauge message terminator


class GaugeCommandError(InstrumentError):
    """The gauge refused a command (NAK); `error_word` is its `ERR` reply, e.g. `0001` (syntax)."""

    def __init__(self, instrument: str, command: str, error_word: str) -> None:
        self.command, self.error_word = command, error_word
        super().__init__(instrument, f"refused {command!r} (NAK): {describe_error_word(error_word)}")


def describe_error_word(word: str) -> str:
    """`0010` -> `inadmissible parameter [0010]`."""
    named = [text for bit, text in zip(word, ERROR_BITS, strict=False) if bit == "1"]
    return f"{', '.join(named) or 'no error'} [{word}]"


def _text(got: bytes, name: str, sent: bytes) -> str:
    try:
        return got.decode("ascii").strip(" ")
    except UnicodeDecodeError:
        raise ProtocolError(name, sent, got, "reply is not ASCII") from None


def parse_pressure(got: bytes, *, name: str = "TPG36x", sent: bytes = b"") -> tuple[int, float]:
    """`b"0,1.2345E-02"` -> (status digit, value in the current unit)."""
    match = _PRESSURE.fullmatch(_text(got, name, sent))
    if match is None:
        raise ProtocolError(name, sent, got, "expected 'status,value'")
    code, value = int(match.group(1)), float(match.group(2))
    if code not in STATUS_CODES or not math.isfinite(value):
        raise ProtocolError(name, sent, got, "unknown status or value")
    return code, value


def parse_error_word(got: bytes, *, name: str = "TPG36x", sent: bytes = b"ERR") -> str:
    word = _text(got, name, sent)
    if not _WORD.fullmatch(word):
        raise ProtocolError(name, sent, got, "expected a 4-digit error word")
    return word


def parse_unit(got: bytes, *, name: str = "TPG36x", sent: bytes = b"UNI") -> int:
    text = _text(got, name, sent)
    if len(text) != 1 or not text.isdigit() or int(text) not in UNITS:
        raise ProtocolError(name, sent, got, "expected a unit code 0-5")
    return int(text)


def parse_fields(got: bytes, *, name: str = "TPG36x", sent: bytes = b"", minimum: int = 1) -> tuple[str, ...]:
    """A comma-separated reply (`TID`, `AYT`) with at least `minimum` non-empty printable fields."""
    text = _text(got, name, sent)
    fields = tuple(f.strip() for f in text.split(","))
    if len(fields) < minimum or not all(f and f.isprintable() for f in fields):
        raise ProtocolError(name, sent, got, f"expected {minimum} or more comma-separated fields")
    return fields


def parse_integers(got: bytes, *, name: str = "TPG36x", sent: bytes = b"") -> tuple[int, ...]:
    text = _text(got, name, sent).replace(" ", "")
    if not _INTEGER_LIST.fullmatch(text):
        raise ProtocolError(name, sent, got, "expected comma-separated integers")
    return tuple(int(v) for v in text.split(","))


def parse_factors(got: bytes, *, name: str = "TPG36x", sent: bytes = b"CAL") -> tuple[float, ...]:
    """`CAL`: `1.000,1.000` -> (1.0, 1.0)."""
    fields = parse_fields(got, name=name, sent=sent)
    if not all(re.fullmatch(r"\d\.\d{3}", f) for f in fields):
        raise ProtocolError(name, sent, got, "expected factors x.xxx")
    return tuple(float(f) for f in fields)


class TPG36x(Driver):
    """A `PressureGauge`: one channel of a TPG 361/362 (`channel` 1 or 2), or the first of several in range.

    `channel = [1, 2]` reads channel 1 and falls back to channel 2 when channel 1 is not ok (under or
    over its range, sensor off): a capacitance manometer (CMR, gas-independent, 0.25 % of reading) where
    it reaches, a wide-range gauge (PKR) below it — the usual pairing for 0.01..3000 Pa.
    """

    role = "gauge"
    model = "TPG 36x"
    write_termination = read_termination = "\r\n"

    def __init__(
        self,
        link: Link,
        *,
        name: str,
        clock: Clock | None = None,
        limits: Mapping[str, Any] | None = None,
        channel: int | list[int] = 1,
        unit_pa: bool = True,
        interface: str = "usb",
    ) -> None:
        channels = list(channel) if isinstance(channel, list | tuple) else [channel]
        if not channels or any(isinstance(c, bool) or c not in range(1, 7) for c in channels):
            raise InstrumentError(name, f"channel must be 1-6 or a list of them (got {channel!r})")
        if interface not in INTERFACES:
            raise InstrumentError(name, f"interface must be one of {', '.join(INTERFACES)} (got {interface!r})")
        self.write_termination = INTERFACES[interface]
        super().__init__(link, name=name, clock=clock, limits=limits)
        self.channels, self.unit_pa = [int(c) for c in channels], unit_pa
        self.channel = self.channels[0]
        self.unit_code = UNIT_PA
        self.idn = ""
        self.on_connect()

    # --- wire -------------------------------------------------------------------------------------
    def on_connect(self) -> None:
        """Stop a power-up stream, flush, set pascal (unless told not to), identify."""
        self.link.write_bytes(ETX)
        self.clock.sleep(0.1)  # let a streamed line in flight arrive, then drop it
        self.link.clear_input()
        if self.unit_pa:
            self.command(f"UNI,{UNIT_PA}")
        self.unit_code = self.query("UNI", parse_unit)
        self.idn = self.query("AYT", lambda got, **kw: ",".join(parse_fields(got, minimum=2, **kw)))
        kind = _MODEL.fullmatch(self.idn.split(",")[0])
        if kind is not None:
            self.model = f"TPG {kind.group(1)}"  # "TPG362" -> "TPG 362", as Pfeiffer names the model

    def _exchange(self, mnemonic: str, *, enquire: bool) -> bytes:
        reply = self._line(mnemonic)
        if reply == NAK:
            word = parse_error_word(self._fetch("ERR"), name=self.name)
            raise GaugeCommandError(self.name, mnemonic, word)
        if reply != ACK:
            raise ProtocolError(self.name, self._framed(mnemonic), reply, "expected ACK or NAK")
        return self._enquire() if enquire else b""

    def _fetch(self, mnemonic: str) -> bytes:
        reply = self._line(mnemonic)
        if reply != ACK:
            raise ProtocolError(self.name, self._framed(mnemonic), reply, "expected ACK")
        return self._enquire()

    def _framed(self, mnemonic: str) -> bytes:
        return (mnemonic + self.link.write_termination).encode("ascii")

    def _line(self, mnemonic: str) -> bytes:
        """Send `mnemonic` (framed by the link) and read the ACK or NAK line."""
        self.link.write(mnemonic)
        return self.link.read_line()

    def _enquire(self) -> bytes:
        """ENQ: the data line of the last acknowledged command."""
        self.link.write_bytes(ENQ)
        return self.link.read_line()

    def query(self, mnemonic: str, parse: Callable[..., T]) -> T:  # type: ignore[override]
        """Send `mnemonic`, ENQ, and parse the data line, all within one retried exchange."""
        sent = mnemonic.encode("ascii")
        return self.link.transact(lambda: parse(self._exchange(mnemonic, enquire=True), name=self.name, sent=sent))

    def command(self, mnemonic: str) -> None:
        """A set command: ACK is enough (a NAK raises `GaugeCommandError`)."""
        self.link.transact(lambda: self._exchange(mnemonic, enquire=False))

    # --- role -------------------------------------------------------------------------------------
    def read_pressure_pa(self) -> GaugeReading:
        reading = self._read_channel(self.channels[0])
        for channel in self.channels[1:]:
            if reading.ok:
                break
            reading = self._read_channel(channel)
        return reading

    def _read_channel(self, channel: int) -> GaugeReading:
        code, value = self.query(f"PR{channel}", parse_pressure)
        status = STATUS_CODES[code]
        unit, factor = UNITS[self.unit_code]
        if factor is None:
            raise InstrumentError(self.name, f"the gauge reports in {unit}, which has no pressure scale")
        pressure_pa = value * factor if status in _VALUED else math.nan
        return GaugeReading(pressure_pa=pressure_pa, status=status)

    def identify(self) -> str:
        """`AYT` as read at connect: type, part number, serial, firmware, hardware (`TPG362,PTG28290,...`)."""
        return self.idn

    def gauge_types(self) -> tuple[str, ...]:
        """`TID`: one gauge token per channel (`CMR`, `TPR/PCR`, `PKR`, `noSEn`...)."""
        return self.query("TID", parse_fields)

    def calibration_factors(self) -> tuple[float, ...]:
        """`CAL`: the factor each channel's reading is multiplied by (1.000 unless set for a gas)."""
        return self.query("CAL", parse_factors)

    def errors(self) -> list[str]:
        """`ERR` (clears on read): the named error bits, empty if none."""
        word = self.query("ERR", parse_error_word)
        return [text for bit, text in zip(word, ERROR_BITS, strict=True) if bit == "1"]

    def active_errors(self) -> tuple[int, ...]:
        """`RES`: the active error numbers (0 alone if none)."""
        return self.query("RES", parse_integers)

    def sensor_states(self) -> tuple[int, ...]:
        """`SEN`: per channel 0 cannot switch, 1 off, 2 on."""
        return self.query("SEN", parse_integers)

    def set_sensor(self, on: bool) -> None:
        """Switch this channel's sensor on or off (`SEN,a,b`, 0 = leave the other channel alone)."""
        states = ["0"] * max(2, self.channel)
        states[self.channel - 1] = "2" if on else "1"
        self.command("SEN," + ",".join(states))

    def settings(self) -> dict[str, Any]:
        return {
            "channels": self.channels,
            "unit": UNITS[self.unit_code][0],
            "gauges": list(self.gauge_types()),
            "calibration_factors": list(self.calibration_factors()),
        }

    def reading(self) -> dict[str, Any]:
        r = self.read_pressure_pa()
        return {"pressure_pa": r.pressure_pa, "status": str(r.status)}

    def safe_state(self) -> None:
        """A gauge drives nothing: its safe state is simply being left as it is."""


_VALUED = (GaugeStatus.OK, GaugeStatus.UNDERRANGE, GaugeStatus.OVERRANGE)

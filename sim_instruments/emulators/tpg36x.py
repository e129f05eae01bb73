"""Pfeiffer TPG 361/362 emulator: the mnemonic protocol over a simulated vacuum gauge.

Wire behaviour (docs/instruments/tpg36x.md#framing): `MNE[,args]` ended by CR and/or LF (spaces
ignored, case ignored) gets ACK `\\x06\\r\\n` or NAK `\\x15\\r\\n`; a bare ENQ `\\x05` returns the data
of the last accepted mnemonic, re-read fresh on every ENQ, or the error word after a NAK; ETX `\\x03`
clears the input. From power-up, and after `COM[,x]` (0: 100 ms, 1: 1 s, 2: 1 min), the gauge sends
`PRX`-style lines by itself, one per interval of clock time, until the next byte arrives; a transport
collects them by calling `feed(b"")` when the host reads.

Mnemonics: `PR1`/`PR2`/`PRX`, `UNI`, `TID`, `AYT`, `ERR`, `RES`, `SEN`, `COM`, the stored settings of
`tpg36x_settings` (`BAU`, `FIL`, `CAL`, `FSR`, `LNG`, `DCD`, `ETH`) and the identity queries `PNR`,
`HDW`, `MAC`, `TMP`; any other mnemonic gets NAK with the syntax bit.

Channel 1 is the chamber gauge and reads `lab.gauge_pressure_pa(name)`; channel 2 reads
`lab.gauge_pressure_pa(f"{name}.2")` (its own calibration error). Each channel reports underrange or
overrange outside its gauge type's range, in the current unit, times its `CAL` factor (a linear gauge
also scaled by its configured `FSR` against its real full scale), formatted `0,1.2345E-02`; logarithmic
gauges print two decimals and `00` (`0,1.2600E+02`; docs/instruments/tpg36x.md#readings-pr1-pr2-prx).

Options: `model` ("TPG 362" or "TPG 361"), `gauges` (TID tokens per channel, default `["CMR", "PKR"]`,
`"noSEn"` for an empty socket), `stream` (power-up streaming, default true), `serial_number`, `firmware`
(AYT's firmware and hardware fields, PNR and HDW), `inner_temperature_c` (what TMP reads: the unit's
inside, a few kelvin above a lab at 22 °C), and `faults`:
`sensor_error` / `overrange` = `[from_s]` or `[from_s, to_s]` (clock seconds) or `true` (always),
applied to channel 1 (`fault_channel` to choose another). An unknown option or fault raises TypeError.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any

from labq.sim_instruments.emulators.base import Emulator, Refused
from labq.sim_instruments.emulators.tpg36x_settings import (
    FULL_SCALE_PA,
    INADMISSIBLE,
    LOG_GAUGES,
    SYNTAX,
    SettingStore,
    default_full_scale,
    settings,
)

ACK_LINE, NAK_LINE = b"\x06\r\n", b"\x15\r\n"
ENQ, ETX = 0x05, 0x03

# Measuring ranges in Pa per TID token (Pfeiffer gauge data sheets; CMR as configured for this bench).
GAUGE_RANGES_PA: dict[str, tuple[float, float]] = {
    "CMR": (1e-1, 1.1e4),
    "CMR/APR": (1e-1, 1.1e4),
    "TPR/PCR": (5e-2, 1.5e5),
    "PKR": (5e-7, 1e5),
    "IKR": (2e-7, 1.0),
    "PBR": (5e-8, 1e5),
    "IMR": (5e-4, 1e5),
}
SWITCHABLE = {"PKR", "IKR", "PBR", "IMR"}  # cold-cathode / hot-cathode gauges can be switched off
PA_PER_UNIT = {0: 100.0, 1: 101325.0 / 760.0, 2: 1.0, 3: 101325.0 / 760.0e3, 4: 100.0}
VOLT_UNIT = 5
# AYT type and part number (TPG36x product identification: PT G28 040 = TPG 361, PT G28 290 = TPG 362).
PART_NUMBERS = {"TPG 361": ("TPG361", "PTG28040"), "TPG 362": ("TPG362", "PTG28290")}
COM_INTERVALS_S = (0.1, 1.0, 60.0)  # COM,0 / COM,1 (the default) / COM,2

_MAX_LINE = 80  # characters of a line kept; the rest of a longer line is dropped
_CONTROL = re.compile(rb"[\x03\x05\r\n]")  # ETX, ENQ, CR, LF: the bytes that act at once
_MAX_STREAM_LINES = 64  # what a host's receive buffer holds of an unread power-up stream


class TPG36xEmulator(Emulator):
    model = "TPG 362"

    def __init__(
        self,
        lab: Any,
        name: str,
        *,
        model: str = "TPG 362",
        gauges: list[str] | None = None,
        stream: bool = True,
        serial_number: str = "44990000",
        firmware: str = "010100",
        inner_temperature_c: float = 27.0,
        faults: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(lab, name)
        if model not in PART_NUMBERS:
            raise TypeError(f"{name}: model must be one of {sorted(PART_NUMBERS)}, not {model!r}")
        self.model = model
        channels = 1 if model == "TPG 361" else 2
        self.gauges = [str(g) for g in (gauges if gauges is not None else ["CMR", "PKR"][:channels])]
        if len(self.gauges) != channels:
            raise TypeError(f"{name}: gauges must name {channels} gauge(s), got {self.gauges!r}")
        self.sensor_on = [True] * channels
        self.unit = 4  # hPa, the factory default
        self.faults = _check_faults(name, faults or {})
        self.fault_channel = int(self.faults.get("fault_channel", 1))
        self.serial_number, self.firmware = str(serial_number), str(firmware)
        self.inner_temperature_c = float(inner_temperature_c)
        self.settings = SettingStore(settings(self._power_up_full_scale), self.gauges)
        self._line = bytearray()
        self._data: Callable[[], str] | None = None  # what ENQ returns: the last accepted request
        self._error_bits = 0
        self._com_code = 1
        self._streaming = bool(stream)
        self._next_stream_s = self.clock.now() + COM_INTERVALS_S[self._com_code]
        identity = {
            "AYT": self._identification,
            "PNR": lambda: self.firmware,
            "HDW": lambda: self.firmware,
            "MAC": self._mac_address,
            "TMP": lambda: str(round(self.inner_temperature_c)),
            "TID": lambda: ",".join(self.gauges),
        }
        self._table: dict[str, Callable[[list[str]], Callable[[], str] | None]] = {
            "PRX": self._prx,
            "UNI": self._uni,
            "ERR": self._err,
            "SEN": self._sen,
            "RES": self._res,
            "COM": self._com,
        }
        self._table.update({name: _query(reply) for name, reply in identity.items()})
        self._table.update({name: self._setting(name) for name in self.settings.table})
        for ch in range(1, channels + 1):
            self._table[f"PR{ch}"] = self._pr(ch)

    # --- framing ----------------------------------------------------------------------------------
    def feed(self, data: bytes) -> bytes:
        out = bytearray(self._stream_due())
        if data:
            self._streaming = False  # the first received character ends the power-up stream
        start = 0
        while start < len(data):
            found = _CONTROL.search(data, start)
            end = len(data) if found is None else found.start()
            if end > start and len(self._line) < _MAX_LINE:  # text: kept up to _MAX_LINE, spaces dropped
                self._line += data[start:end].replace(b" ", b"")[: _MAX_LINE - len(self._line)]
            if found is None:
                break
            start, byte = end + 1, data[end]
            if byte == ENQ:
                out += self._enquire()
            elif byte == ETX:
                self._line.clear()
            elif self._line:  # CR or LF ends the line
                out += self._execute(bytes(self._line))
                self._line.clear()
        return bytes(out)

    def reset_input(self) -> None:
        self._line.clear()

    def _stream_due(self) -> bytes:
        if not self._streaming:
            return b""
        now, interval_s = self.clock.now(), COM_INTERVALS_S[self._com_code]
        due = int((now - self._next_stream_s) // interval_s) + 1 if now >= self._next_stream_s else 0
        self._next_stream_s += due * interval_s
        line = self._prx([])().encode("ascii") + b"\r\n"
        return line * min(due, _MAX_STREAM_LINES)

    def _execute(self, raw: bytes) -> bytes:
        text = raw.decode("ascii", errors="replace").upper()
        mnemonic, _, rest = text.partition(",")
        args = rest.split(",") if rest else []
        handler = self._table.get(mnemonic)
        try:
            if handler is None:
                raise Refused(SYNTAX)
            self._data = handler(args)
        except Refused as refused:
            self._error_bits |= refused.code
            self._data = None
            return NAK_LINE
        return ACK_LINE

    def _enquire(self) -> bytes:
        if self._data is None:
            return self._take_error_word().encode("ascii") + b"\r\n"
        return self._data().encode("ascii") + b"\r\n"

    def _take_error_word(self) -> str:
        word = format(self._error_bits, "04b")
        self._error_bits = 0
        return word

    # --- mnemonics (each returns what a following ENQ reads, or raises Refused(error bits)) --------
    def _pr(self, channel: int) -> Callable[[list[str]], Callable[[], str]]:
        def handler(args: list[str]) -> Callable[[], str]:
            if args:
                raise Refused(SYNTAX)
            return lambda: self._reading(channel)

        return handler

    def _prx(self, args: list[str]) -> Callable[[], str]:
        if args:
            raise Refused(SYNTAX)
        return lambda: ",".join(self._reading(ch) for ch in range(1, len(self.gauges) + 1))

    def _uni(self, args: list[str]) -> Callable[[], str]:
        if len(args) > 1:
            raise Refused(SYNTAX)
        if args:
            self.unit = _choice(args[0], range(6))
        return lambda: str(self.unit)

    def _identification(self) -> str:
        kind, part = PART_NUMBERS[self.model]
        return f"{kind},{part},{self.serial_number},{self.firmware},{self.firmware}"

    def _mac_address(self) -> str:
        """Pfeiffer's OUI and three bytes of the serial number (the layout is InstrumentKit's, the bytes a
        model choice)."""
        low = int(self.serial_number) & 0xFFFFFF if self.serial_number.isdigit() else 0
        return "00:A0:41:" + ":".join(f"{(low >> s) & 0xFF:02X}" for s in (16, 8, 0))

    def _setting(self, name: str) -> Callable[[list[str]], Callable[[], str]]:
        return lambda args: self.settings.handle(name, args)

    def _com(self, args: list[str]) -> Callable[[], str]:
        """Continuous output at the chosen interval, the first line one interval after the ACK."""
        if len(args) > 1:
            raise Refused(SYNTAX)
        if args:
            self._com_code = _choice(args[0], range(len(COM_INTERVALS_S)))
        self._streaming = True
        self._next_stream_s = self.clock.now() + COM_INTERVALS_S[self._com_code]
        return lambda: str(self._com_code)

    def _err(self, args: list[str]) -> Callable[[], str]:
        if args:
            raise Refused(SYNTAX)
        word = self._take_error_word()  # clears when read
        return lambda: word

    def _sen(self, args: list[str]) -> Callable[[], str]:
        if args:
            if len(args) != len(self.gauges):
                raise Refused(SYNTAX)
            wanted = [_choice(a, range(3)) for a in args]
            for ch, want in enumerate(wanted):
                if want and self.gauges[ch] not in SWITCHABLE:
                    raise Refused(INADMISSIBLE)
            for ch, want in enumerate(wanted):
                if want:
                    self.sensor_on[ch] = want == 2
        return lambda: ",".join(self._sensor_state(ch) for ch in range(len(self.gauges)))

    def _res(self, args: list[str]) -> Callable[[], str]:
        if len(args) > 1 or (args and args[0] != "1"):
            raise Refused(SYNTAX)
        return self._active_errors

    # --- the gauge --------------------------------------------------------------------------------
    def _sensor_state(self, index: int) -> str:
        if self.gauges[index] not in SWITCHABLE:
            return "0"
        return "2" if self.sensor_on[index] else "1"

    def _active_errors(self) -> str:
        # The TPG 26x numbering (docs/instruments/tpg36x.md#errors-err-and-res), taken for the 36x:
        # 9 + 2 (n - 1) = gauge n error, 10 + 2 (n - 1) = gauge n identification error.
        errors = []
        for ch in range(1, len(self.gauges) + 1):
            if self._status_override(ch) == 3:
                errors.append(9 + 2 * (ch - 1))
            elif self.gauges[ch - 1] == "noid":
                errors.append(10 + 2 * (ch - 1))
        return ",".join(str(e) for e in errors) or "0"

    def _fault_active(self, kind: str) -> bool:
        window = self.faults.get(kind)
        if window is None or window is False:
            return False
        if window is True:
            return True
        start, *end = (float(v) for v in window)
        now = self.clock.now()
        return now >= start and (not end or now < end[0])

    def _status_override(self, channel: int) -> int | None:
        if channel != self.fault_channel:
            return None
        if self._fault_active("sensor_error"):
            return 3
        if self._fault_active("overrange"):
            return 2
        return None

    def _gauge_pressure_pa(self, channel: int) -> float:
        gauge = self.name if channel == 1 else f"{self.name}.{channel}"
        return float(self.lab.gauge_pressure_pa(gauge))

    def _reading(self, channel: int) -> str:
        gauge = self.gauges[channel - 1]
        if gauge == "noSEn":
            return "5,2.0000E-02"
        if gauge == "noid" or gauge not in GAUGE_RANGES_PA:
            return "6,0.0000E+00"
        if not self.sensor_on[channel - 1]:
            return "4,0.0000E+00"
        low, high = GAUGE_RANGES_PA[gauge]
        override = self._status_override(channel)
        if override == 3:
            return "3,0.0000E+00"
        pressure_pa = self._gauge_pressure_pa(channel)
        if override == 2 or pressure_pa > high:
            status, pressure_pa = 2, high
        elif pressure_pa < low:
            status, pressure_pa = 1, low
        else:
            status = 0
        if self.unit == VOLT_UNIT:
            return f"{status},{self._volts(pressure_pa, gauge):.4E}"
        shown = pressure_pa * self._scale(channel, gauge) / PA_PER_UNIT[self.unit]
        return f"{status},{_log_digits(shown) if gauge in LOG_GAUGES else f'{shown:.4E}'}"

    def _scale(self, channel: int, gauge: str) -> float:
        """The CAL factor, and for a linear gauge its configured full scale over the one it has."""
        factor = self.settings.number("CAL", channel)
        if gauge not in LOG_GAUGES:
            configured = FULL_SCALE_PA[int(self.settings.number("FSR", channel))]
            factor *= configured / FULL_SCALE_PA[int(self._power_up_full_scale(gauge))]
        return factor

    def _power_up_full_scale(self, gauge: str) -> str:
        return default_full_scale(gauge, GAUGE_RANGES_PA.get(gauge, GAUGE_RANGES_PA["CMR"])[1])

    def _volts(self, pressure_pa: float, gauge: str) -> float:
        low, high = GAUGE_RANGES_PA[gauge]
        if gauge.startswith("CMR"):
            return 10.0 * pressure_pa / high  # linear, 10 V at full scale
        # Logarithmic gauges: U = 1.667 V per decade above the range's lower end, +0.5 V offset
        # (the shape of Pfeiffer's log characteristics; the exact constants differ per gauge).
        return 0.5 + 1.667 * math.log10(pressure_pa / low)


def _log_digits(value: float) -> str:
    """A logarithmic gauge's value: two decimals, the 3rd and 4th always 0 (`1.2600E+02`)."""
    mantissa, exponent = f"{value:.2E}".split("E")
    return f"{mantissa}00E{exponent}"


def _query(reply: Callable[[], str]) -> Callable[[list[str]], Callable[[], str]]:
    """A read-only mnemonic: no parameters, `reply` read fresh at every ENQ."""

    def handler(args: list[str]) -> Callable[[], str]:
        if args:
            raise Refused(SYNTAX)
        return reply

    return handler


FAULT_KEYS = ("sensor_error", "overrange", "fault_channel")


def _check_faults(name: str, faults: dict[str, Any]) -> dict[str, Any]:
    """The gauge's own faults; a misspelt key or a malformed window is refused (TypeError)."""
    for key, value in faults.items():
        if key not in FAULT_KEYS:
            raise TypeError(f"{name}: unknown gauge fault {key!r} (expected one of: {', '.join(FAULT_KEYS)})")
        if key == "fault_channel":
            if value not in (1, 2):
                raise TypeError(f"{name}: fault_channel must be 1 or 2")
        elif not (
            isinstance(value, bool)
            or (
                isinstance(value, list | tuple)
                and 1 <= len(value) <= 2
                and all(isinstance(v, int | float) for v in value)
            )
        ):
            raise TypeError(f"{name}: fault {key} must be true or [from_s] or [from_s, to_s]")
    return dict(faults)


def _choice(text: str, allowed: range) -> int:
    if not text.isdigit() or int(text) not in allowed:
        raise Refused(INADMISSIBLE)
    return int(text)

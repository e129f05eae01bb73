"""Watlow F4 emulator: Modbus RTU (functions 03, 06, 16) over the simulated chamber.

Framing: address, function, data, CRC-16/Modbus (low byte first). On a byte stream the frame length
follows from the function code (03 and 06 requests are 8 bytes, 16 is 9 + byte count, at most 264); a
frame whose CRC fails gets no reply and the receiver resynchronises one byte later, as a slave that waits
for the next silent gap would. Framing is linear in the bytes received: each byte is looked at once as a
possible frame start, a CRC is computed only where a 03 / 06 / 16 frame could start (at most 264 bytes),
and the buffer never holds more than one frame's worth (`MAX_ADU`, the Modbus RTU limit of 256 bytes, or
a function 16 frame's 264): garbage costs time in proportion to its length and never re-scans what was
already rejected. A frame with another function code is recognised only at the start of the input (after
a silent gap, or in one write) and answered 01. A frame for another address is ignored; address 0 is a
broadcast (executed, no reply). A partial frame followed by a silent gap (`frame_gap_s` of clock time) is
dropped, whether the next byte or an idle poll (`feed(b"")`) sees the gap.
Exceptions (standard Modbus; docs/instruments/watlow_f4.md#exceptions): 01 illegal function,
02 illegal data address (no such register, or not writable), 03 illegal data value (count or value out
of range), e.g. `01 86 03 02 61`. A block read or write is answered only if every register in it exists
(and, for a write, is writable); a block write is checked whole before any register is written.

Registers (docs/instruments/watlow_f4.md#registers), signed 16-bit with the decimals of 606:
100 chamber air temperature, 101 input 1 error (1 while the world reports a sensor alarm), 102 alarm 1
status (Watlow's coding: 0 none, 1 high, 2 low, 11 error), 103 / 107 output 1A (heat) / 1B (cool) power
in hundredths of a percent, 104 / 105 / 108 input 2 value / error and input 3 (inactive on this
temperature-only chamber: 0, as Watlow's guide has an inactive parameter read), 106 alarm 2 status
(none), 200 profile status (0: no profile), 300 set point 1, 319 set point 2, 4122 SP1 as the loop uses
it; 600-628 the three inputs' setup: 600 / 610 / 620 sensor type (input 1 `sensor_type`, inputs 2 and 3
4 = off), 602 / 603 set-point range low / high, 606 / 616 / 626 decimals (0-3), 608 / 618 / 628 units
(0 = temperature), and the setup registers the sources do not name read 0 (read-only); 901 units (1 °C,
0 °F), 1217 terminate profile (write 1; reads 0 again once done), 1916-1921 the controller's clock (hour,
minute, second, month, day, year; function 16 sets them together), 2000 + 10 (n - 1) event outputs 1-8
(event 1 = conditioning: CONSTANT when 1, STANDBY when 0). Faults (`chamber.apply_chamber_faults`: a
scheduled alarm, a setpoint not reached) are handed to the world's chamber, so every chamber emulator
shows them alike.

The output power is an estimate, since the world's chamber has no heater model: in CONSTANT,
100 % x ((reference - air) / PROPBAND_K + (reference - ambient) / FULL_POWER_SPAN_K), clipped to
±100 %, positive heating (103), negative cooling (107); 0 with control off.

Options: `slave` (address, default 1), `baudrate` (for the gap, default 9600), `range_c` (set-point
range `[low, high]` in °C, default `[-73.0, 190.0]`), `sensor_type` (register 600: 0 thermocouple, 1 RTD;
default 0), `clock_start` (the controller clock's ISO date-time at start; default the local wall time).
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable
from datetime import datetime
from typing import Any

from labq.sim_instruments.emulators.base import Emulator, Refused
from labq.sim_instruments.emulators.chamber import ControllerClock, apply_chamber_faults, chamber_now

ILLEGAL_FUNCTION, ILLEGAL_ADDRESS, ILLEGAL_VALUE = 1, 2, 3
MAX_READ, MAX_WRITE = 125, 123  # registers per request (Modbus application protocol)
MAX_ADU = 256  # bytes in a Modbus RTU frame (Modbus over serial line V1.02, §2.5.1.1)
MAX_FRAME = 9 + 255  # the longest frame a 16's byte count can announce
_FRAME_START = re.compile(rb".[\x03\x06\x10]", re.DOTALL)  # any address, then a function this slave frames
EVENT_1, EVENTS = 2000, 8  # event outputs 1-8 at 2000 + 10 (n - 1)
CLOCK_REGISTERS = (1916, 1917, 1918, 1919, 1920, 1921)  # hour, minute, second, month, day, year
INPUT_OFF = 4  # sensor type code of an input that is off
PROPBAND_K = 10.0  # the output power estimate: full power 10 K away from the working set point ...
FULL_POWER_SPAN_K = 150.0  # ... or to hold the air 150 K from ambient


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16_modbus(data: bytes | bytearray | memoryview) -> bytes:
    """CRC-16/Modbus (poly 0xA001 reflected, init 0xFFFF), low byte first as sent on the wire."""
    crc, table = 0xFFFF, _CRC_TABLE
    for byte in data:
        crc = (crc >> 8) ^ table[(crc ^ byte) & 0xFF]
    return struct.pack("<H", crc)


class WatlowF4Emulator(Emulator):
    model = "Watlow F4"

    def __init__(
        self,
        lab: Any,
        name: str,
        *,
        slave: int = 1,
        baudrate: int = 9600,
        range_c: tuple[float, float] | list[float] = (-73.0, 190.0),
        sensor_type: int = 0,
        clock_start: str | None = None,
        faults: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(lab, name)
        apply_chamber_faults(lab, name, faults or {})
        self.slave = int(slave)
        low_c, high_c = (float(v) for v in range_c)
        if sensor_type not in (0, 1, 2, 3):
            raise TypeError(f"{name}: sensor_type must be 0-3 (register 600), not {sensor_type!r}")
        self._buffer = bytearray()
        self._last_rx_s = self.clock.now()
        # The silent gap that ends a frame: 3.5 character times on the line, at least 20 ms of clock time
        # here, since a stream transport (TCP, a scaled clock) does not keep the line's timing exactly.
        self.frame_gap_s = max(3.5 * 10.0 / int(baudrate), 0.02)
        self.controller_clock = ControllerClock(self.clock, clock_start)
        self._clock_read: dict[int, int] | None = None
        # Plain stored registers (raw 16-bit signed values); the live ones are computed below.
        self.stored: dict[int, int] = {606: 1, 616: 1, 626: 1, 901: 1, 319: 0}
        self.stored.update({EVENT_1 + 10 * k: 0 for k in range(1, EVENTS)})
        self._limits = {606: (0, 3), 616: (0, 3), 626: (0, 3), 901: (0, 1)}
        self._limits.update({EVENT_1 + 10 * k: (0, 1) for k in range(EVENTS)})
        self._range_c = [low_c, high_c]
        live: dict[int, tuple[Callable[[], int], Callable[[int], None] | None]] = {
            100: (lambda: self._raw(self.lab.chamber.air_temperature_c()), None),
            101: (lambda: 1 if self._alarm_kind() == "sensor" else 0, None),
            102: (self._alarm_status, None),
            103: (lambda: round(100 * max(self._output_power_pct(), 0.0)), None),
            107: (lambda: round(100 * max(-self._output_power_pct(), 0.0)), None),
            200: (lambda: 0, None),
            300: (lambda: self._raw(self.lab.chamber.setpoint_c), self._write_setpoint),
            4122: (lambda: self._raw(self.lab.chamber.setpoint_c), None),
            600: (lambda: sensor_type, None),
            602: (lambda: self._raw(self._range_c[0]), lambda v: self._write_range(0, v)),
            603: (lambda: self._raw(self._range_c[1]), lambda v: self._write_range(1, v)),
            610: (lambda: INPUT_OFF, None),
            620: (lambda: INPUT_OFF, None),
            1217: (lambda: 0, self._terminate_profile),
            EVENT_1: (lambda: 1 if chamber_now(self.lab).mode == "CONSTANT" else 0, self._write_event1),
        }
        # Inputs 2 and 3 and the setup registers no source names: present, inactive, read 0.
        for register in (104, 105, 106, 108, *range(600, 629)):
            if register not in self.stored:
                live.setdefault(register, (lambda: 0, None))
        for register in CLOCK_REGISTERS:
            live[register] = (lambda r=register: self._clock_fields()[r], None)
        self._live = live

    # --- the controller ---------------------------------------------------------------------------
    def _alarm_kind(self) -> str | None:
        """The world's first alarm as the F4 sees it: "sensor", "low", "high", or None."""
        alarms = chamber_now(self.lab).alarms
        if not alarms:
            return None
        text = alarms[0].lower()
        return "sensor" if "sensor" in text else "low" if "low" in text else "high"

    def _alarm_status(self) -> int:
        return {None: 0, "high": 1, "low": 2, "sensor": 11}[self._alarm_kind()]

    def _output_power_pct(self) -> float:
        chamber = chamber_now(self.lab)
        if chamber.mode != "CONSTANT":
            return 0.0
        reference = chamber.reference_c()
        demand = (reference - chamber.air_temperature_c()) / PROPBAND_K
        demand += (reference - chamber.params.ambient_c) / FULL_POWER_SPAN_K
        return max(-100.0, min(100.0, 100.0 * demand))

    def _terminate_profile(self, raw: int) -> None:
        if raw not in (0, 1):
            raise Refused(ILLEGAL_VALUE)  # no profile runs here, so there is nothing else to end

    def _clock_fields(self) -> dict[int, int]:
        """The clock's six registers, read once per frame (a block read never straddles a second)."""
        if self._clock_read is None:
            now = self.controller_clock.now()
            values = (now.hour, now.minute, now.second, now.month, now.day, now.year)
            self._clock_read = dict(zip(CLOCK_REGISTERS, values, strict=True))
        return self._clock_read

    def _write_clock(self, values: dict[int, int]) -> None:
        """Set the clock from some of 1916-1921 (the others kept); a date that does not exist is refused."""
        fields = {**self._clock_fields(), **values}
        hour, minute, second, month, day, year = (fields[r] for r in CLOCK_REGISTERS)
        try:
            when = datetime(year, month, day, hour, minute, second)
        except ValueError:
            raise Refused(ILLEGAL_VALUE) from None
        self.controller_clock.set(when)
        self._clock_read = None

    # --- scaling ----------------------------------------------------------------------------------
    def _scale(self) -> float:
        return 10.0 ** self.stored[606]

    def _raw(self, temperature_c: float) -> int:
        value = temperature_c if self.stored[901] == 1 else temperature_c * 9.0 / 5.0 + 32.0
        return max(-32768, min(32767, round(value * self._scale())))

    def _celsius(self, raw: int) -> float:
        value = raw / self._scale()
        return value if self.stored[901] == 1 else (value - 32.0) * 5.0 / 9.0

    def _write_setpoint(self, raw: int) -> None:
        temperature_c = self._celsius(raw)
        if not self._range_c[0] - 1e-9 <= temperature_c <= self._range_c[1] + 1e-9:
            raise Refused(ILLEGAL_VALUE)
        self.lab.chamber.set_setpoint_c(temperature_c)

    def _write_range(self, index: int, raw: int) -> None:
        limits = list(self._range_c)
        limits[index] = self._celsius(raw)
        if limits[0] >= limits[1]:
            raise Refused(ILLEGAL_VALUE)
        self._range_c = limits

    def _write_event1(self, raw: int) -> None:
        if raw not in (0, 1):
            raise Refused(ILLEGAL_VALUE)
        self.lab.chamber.set_mode("CONSTANT" if raw else "STANDBY")

    # --- registers ----------------------------------------------------------------------------------
    def read_register(self, register: int) -> int:
        if register in self._live:
            return self._live[register][0]()
        if register in self.stored:
            return self.stored[register]
        raise Refused(ILLEGAL_ADDRESS)

    def write_register(self, register: int, raw: int) -> None:
        self._check_writable(register)
        if register in CLOCK_REGISTERS:
            self._write_clock({register: raw})
            return
        if register in self._live:
            setter = self._live[register][1]
            assert setter is not None
            setter(raw)
            return
        low, high = self._limits.get(register, (-32768, 32767))
        if not low <= raw <= high:
            raise Refused(ILLEGAL_VALUE)
        self.stored[register] = raw

    def write_registers(self, start: int, values: list[int]) -> None:
        """Function 16: every register checked writable first; the clock's registers set together."""
        registers = range(start, start + len(values))
        for register in registers:
            self._check_writable(register)
        clock = {r: v for r, v in zip(registers, values, strict=True) if r in CLOCK_REGISTERS}
        if clock:
            self._write_clock(clock)
        for register, value in zip(registers, values, strict=True):
            if register not in CLOCK_REGISTERS:
                self.write_register(register, value)

    def _check_writable(self, register: int) -> None:
        if register in CLOCK_REGISTERS or register in self.stored:
            return
        if register not in self._live or self._live[register][1] is None:
            raise Refused(ILLEGAL_ADDRESS)  # no such register, or a read-only or inactive one

    # --- framing ----------------------------------------------------------------------------------
    def feed(self, data: bytes) -> bytes:
        now = self.clock.now()
        if self._buffer and now - self._last_rx_s > self.frame_gap_s:
            self._buffer.clear()  # a silent gap ended the partial frame: the next byte starts a new one
        if not data:
            return b""
        self._last_rx_s = now
        self._buffer += data
        out = bytearray()
        buffer, start, size = self._buffer, 0, len(self._buffer)
        if 4 <= size <= MAX_ADU and buffer[1] not in (3, 6, 16) and crc16_modbus(buffer[:-2]) == buffer[-2:]:
            start = size  # another function, sent in one write: answered "illegal function"
            out += self._frame(bytes(buffer))
        while size - start >= 4:
            found = _FRAME_START.search(buffer, start)
            if found is None or size - found.start() < 4:
                start = size - 3 if found is None else found.start()  # no 03/06/16 frame starts before
                break
            start = found.start()
            length = _frame_length(buffer, start)
            if length is None:
                break  # a 16 frame whose byte count has not arrived yet
            if size - start < length:
                break  # the rest of a possible frame is still to come
            frame = bytes(buffer[start : start + length])
            if crc16_modbus(frame[:-2]) != frame[-2:]:
                start += 1  # no reply; resynchronise on the next byte
                continue
            start += length
            out += self._frame(frame)
        del buffer[:start]  # what is left is shorter than the longest frame (MAX_FRAME)
        return bytes(out)

    def reset_input(self) -> None:
        self._buffer.clear()

    def _frame(self, frame: bytes) -> bytes:
        address, function, body = frame[0], frame[1], frame[2:-2]
        if address not in (0, self.slave):
            return b""
        self._clock_read = None
        try:
            pdu = self._execute(function, body)
        except Refused as refused:
            pdu = bytes([function | 0x80, refused.code])
        if address == 0:
            return b""
        reply = bytes([self.slave]) + pdu
        return reply + crc16_modbus(reply)

    def _execute(self, function: int, body: bytes) -> bytes:
        if function == 3:
            start, count = struct.unpack(">HH", body)
            if not 1 <= count <= MAX_READ:
                raise Refused(ILLEGAL_VALUE)
            values = [self.read_register(start + i) & 0xFFFF for i in range(count)]
            return bytes([3, 2 * count]) + struct.pack(f">{count}H", *values)
        if function == 6:
            register, value = struct.unpack(">Hh", body)
            self.write_register(register, value)
            return bytes([6]) + body
        if function == 16:
            start, count, nbytes = struct.unpack(">HHB", body[:5])
            if not 1 <= count <= MAX_WRITE or nbytes != 2 * count or len(body) != 5 + nbytes:
                raise Refused(ILLEGAL_VALUE)
            self.write_registers(start, list(struct.unpack(f">{count}h", body[5:])))
            return bytes([16]) + body[:4]
        raise Refused(ILLEGAL_FUNCTION)


def _frame_length(buffer: bytearray, start: int) -> int | None:
    """The length of the 03 / 06 / 16 request frame starting at `buffer[start]` (4 bytes or more are
    there), None while a 16 frame's byte count is still to come."""
    if buffer[start + 1] != 16:
        return 8
    if len(buffer) - start < 7:
        return None
    return 9 + buffer[start + 6]

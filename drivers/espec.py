"""Espec bench-top chambers (SU/SH, SCP-220 controller; P300 speaks the same words) over RS-232/485 or LAN.

Protocol (docs/instruments/espec.md#link-and-framing): CR LF both ways. A monitor command (`TEMP?`)
returns its data line; a setting command returns `OK:` and the command as received (`TEMP, S20.0` ->
`OK:TEMP, S20.0`), which is checked here; a failure returns `NA:<message>`, raised as `EspecRefused`
naming the message (`CMD ERR`, `PARA ERR`, `DATA OUT OF RANGE`...), and not retried. On RS-485
(`address` set; Espec EHS manual §1.3, docs/instruments/espec.md#rs-485-addressing) every command
starts `address,`; a monitor reply is bare data (`1,MON?` -> `24.1,100,CONSTANT,0`), a setting reply is
`OK:` followed by the address and the command (`OK:1,MODE, CONSTANT`), an error `NA:` alone.
`MODE?` is read as a name (SCP-220, P-300) or as the EHS series' code (0 constant, 1 program).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from labq.drivers.chamber import Chamber
from labq.drivers.instrument import MalformedReply, parse_float, parse_int, parse_text
from labq.drivers.link import Link

from labq.clock import Clock
from labq.errors import InstrumentError, LimitError, ProtocolError
from labq.roles import ChamberStatus

MODES = ("CONSTANT", "STANDBY", "OFF")
SAFE_MODES = ("STANDBY", "OFF", "CONSTANT")  # CONSTANT: hold the present set point


class EspecRefused(InstrumentError):
    """The controller answered `NA:<message>`; `message` is e.g. `DATA OUT OF RANGE`."""

    def __init__(self, instrument: str, command: str, message: str) -> None:
        self.command, self.message = command, message
        super().__init__(instrument, f"refused {command!r}: NA:{message}")


def parse_temp(reply: str) -> tuple[float, float, float, float]:
    """`TEMP?` -> (PV, SP, high limit, low limit), e.g. `26.4,0.0,140.0,-50.0`."""
    fields = reply.strip().split(",")
    if len(fields) != 4:
        raise MalformedReply("expected PV,SP,high,low", reply)
    pv, sp, high, low = (parse_float(f) for f in fields)
    return pv, sp, high, low


def parse_mon(reply: str) -> tuple[float, float | None, str, int]:
    """`MON?` -> (temperature, humidity or None, mode, number of alarms), e.g. `24.1,,CONSTANT,0`."""
    fields = reply.strip().split(",")
    if len(fields) != 4:
        raise MalformedReply("expected temp,humi,mode,alarms", reply)
    mode = fields[2].strip().upper()
    if mode not in (*MODES, "RUN"):
        raise MalformedReply(f"unknown mode {fields[2]!r}", reply)
    humidity = parse_float(fields[1]) if fields[1].strip() else None
    alarms = parse_int(fields[3])
    if alarms < 0:
        raise MalformedReply("negative alarm count", reply)
    return parse_float(fields[0]), humidity, mode, alarms


def parse_alarm(reply: str) -> tuple[int, ...]:
    """`ALARM?` -> the active alarm codes (`0` none, `2,3,10` two)."""
    fields = reply.strip().split(",")
    count = parse_int(fields[0])
    codes = tuple(parse_int(f) for f in fields[1:])
    if count != len(codes):
        raise MalformedReply(f"{count} alarms announced, {len(codes)} codes sent", reply)
    return codes


EHS_MODE_CODES = {"0": "CONSTANT", "1": "RUN"}  # EHS Table 3.9: 0 constant mode, 1 program mode


def parse_mode(reply: str) -> str:
    """`MODE?`: a name (`STANDBY`, `RUN PAUSE` ...), or an EHS chamber's code (`0` -> CONSTANT, `1` -> RUN)."""
    mode = reply.strip().upper()
    if mode in EHS_MODE_CODES:
        return EHS_MODE_CODES[mode]
    if mode not in (*MODES, "RUN") and not mode.startswith(("RUN ", "RMT RUN")):
        raise MalformedReply("unknown mode", reply)
    return mode


class Espec(Chamber):
    """A `TemperatureChamber`: an Espec bench-top chamber's temperature loop."""

    role = "chamber"
    model = "Espec"
    write_termination = read_termination = "\r\n"

    def __init__(
        self,
        link: Link,
        *,
        name: str,
        clock: Clock | None = None,
        limits: Mapping[str, Any] | None = None,
        safe_mode: str = "STANDBY",
        address: int | None = None,
        ramp_step_s: float = 10.0,
    ) -> None:
        super().__init__(link, name=name, clock=clock, limits=limits, ramp_step_s=ramp_step_s)
        if safe_mode.upper() not in SAFE_MODES:
            raise LimitError(f"{name}: safe_mode must be one of {', '.join(SAFE_MODES)}, not {safe_mode!r}")
        self.safe_mode, self.address = safe_mode.upper(), address
        self.on_connect()

    # --- the wire ---------------------------------------------------------------------------------
    def ask(self, command: str) -> str:
        """One exchange (with the RS-485 address in front); raises `EspecRefused` on `NA:`."""
        reply = super().ask(self._addressed(command)).strip()
        if reply.startswith("NA:"):
            raise EspecRefused(self.name, command, reply[3:].strip())
        return reply

    def setting(self, command: str) -> None:
        """A setting command: the reply must be `OK:` and the same command, with its address on RS-485
        (spacing aside)."""

        def exchange() -> None:
            reply = self.ask(command)
            if not reply.startswith("OK:") or _squeeze(reply[3:]) != _squeeze(self._addressed(command)):
                raise ProtocolError(self.name, command.encode(), reply.encode(), "expected OK: and the echo")

        self.link.transact(exchange)

    def _addressed(self, command: str) -> str:
        return command if self.address is None else f"{self.address},{command}"

    def on_connect(self) -> None:
        self.link.clear_input()
        self._idn = None

    # --- role -------------------------------------------------------------------------------------
    def read_temperature(self) -> tuple[float, float, float, float]:
        """`TEMP?`: (PV, SP, high alarm limit, low alarm limit) in °C."""
        return self.query("TEMP?", parse_temp)

    def read_temperature_c(self) -> float:
        return self.read_temperature()[0]

    def read_setpoint_c(self) -> float:
        return self.read_temperature()[1]

    def setpoint_to_send(self, temperature_c: float) -> float:
        return round(temperature_c, 1)  # `TEMP, S` takes tenths of a degree

    def write_setpoint_c(self, temperature_c: float) -> None:
        self.setting(f"TEMP, S{temperature_c:.1f}")

    def set_alarm_limits_c(self, low_c: float, high_c: float) -> None:
        """The controller's own high / low temperature alarm limits (`TEMP, H.. L..`)."""
        if not low_c < high_c:
            raise LimitError(f"{self.name}: low alarm limit {low_c:g} must be below the high {high_c:g}")
        self.setting(f"TEMP, H{high_c:.1f} L{low_c:.1f}")

    def read_mode(self) -> str:
        return self.query("MODE?", parse_mode)

    def set_mode(self, mode: str) -> None:
        mode = mode.upper()
        if mode not in MODES:
            raise LimitError(f"{self.name}: mode must be one of {', '.join(MODES)}, not {mode!r}")
        self.setting(f"MODE, {mode}")

    def alarms(self) -> tuple[int, ...]:
        return self.query("ALARM?", parse_alarm)

    def status(self) -> ChamberStatus:
        _, _, mode, count = self.query("MON?", parse_mon)
        codes = self.alarms() if count else ()
        return ChamberStatus(mode=mode, alarm=bool(count), messages=tuple(f"alarm code {c}" for c in codes))

    def identify(self) -> str:
        """`TYPE?` and `ROM?`: e.g. `Espec,T,S2,150.0,ROM P1.10`."""
        if self._idn is None:
            kind = self.query("TYPE?", parse_text)
            rom = self.query("ROM?", parse_text)
            self._idn = f"Espec,{kind},ROM {rom}"
        return self._idn

    def settings(self) -> dict[str, Any]:
        _, sp, high, low = self.read_temperature()
        return {
            "mode": self.read_mode(),
            "setpoint_c": sp,
            "alarm_limits_c": [low, high],
            "safe_mode": self.safe_mode,
            "ramp_c_per_min": self.ramp_c_per_min,
        }

    def reading(self) -> dict[str, Any]:
        pv, sp, _, _ = self.read_temperature()
        return {"temperature_c": pv, "setpoint_c": sp}

    def safe_state(self) -> None:
        """The bench's safe mode: STANDBY or OFF, or CONSTANT to hold the present set point."""
        if self.safe_mode != "CONSTANT":
            self.set_mode(self.safe_mode)


def _squeeze(text: str) -> str:
    return "".join(text.split()).upper()

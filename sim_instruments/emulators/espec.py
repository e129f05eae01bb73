"""Espec bench-top chamber emulator (SU series, "Espec SU-262"): the ASCII protocol over the world's chamber.

Wire behaviour (docs/instruments/espec.md#link-and-framing): commands and replies end with CR LF; a space
after a comma is optional. A monitor command (`XXX?`) returns its data line; a setting command returns
`OK:` and the command as received (`TEMP, S25.0` -> `OK:TEMP, S25.0`); a command that cannot be
processed returns `NA:<message>` (docs/instruments/espec.md#errors). On RS-485 (`address` set;
docs/instruments/espec.md#rs-485-addressing) every command starts `address,`: a monitor reply is bare
data (`1,MON?` -> `24.1,,CONSTANT,0`), a setting reply is `OK:` and the command with its address
(`OK:1,MODE,CONSTANT`), an error `NA:` alone; a chamber answers its own address only.

Monitors (docs/instruments/espec.md#monitor-commands): `ROM?` (`ROM?,DISP` the display unit's), `TYPE?`
(`T,S2,150.0`: sensor, controller, maximum; no wet sensor), `MON?` (`24.1,,CONSTANT,0`), `TEMP?`
(`PV,SP,high limit,low limit`), `HUMI?`, `MODE?`, `ALARM?` (`n[,codes]`), `KEYPROTECT?`, `SRQ?` / `MASK?`
(eight 0/1 characters: 1 alarm, 2 single step done, 3 state change, 6 GPIB), `DATE?` (`yy.mm/dd`),
`TIME?` (`hh:mm:ss`), `CONSTANT SET?,TEMP` (`SP,ON`), the program and timer monitors of a chamber that
stores none (`PRGM USE?,RAM` and `TIMER ON?` / `TIMER USE?` -> `0`; `PRGM MON?`, `PRGM SET?` -> `NA:CONT
NOT READY-2`, no program running; `PRGM DATA?,RAM:n` -> `NA:DATA NOT READY`), and the product-temperature
(PTCON) monitors -> `NA:CONT NOT READY-1`. The `,DETAIL` forms of `MON?` and `MODE?` are the P-300's
(`controller = "P-300"`); the SCP-220 refuses them with `NA:PARA ERR`.

Settings: `TEMP, S<sp> H<high> L<low>` (any of them), `HUMI` (`NA:CONT NOT READY-1`), `MODE, CONSTANT|
STANDBY|OFF` (`MODE,RUN<n>`: no program n, `NA:DATA NOT READY`), `POWER, ON|OFF`, `KEYPROTECT, ON|OFF`
(the front panel only: the host keeps control; not while the controller is off, `NA:CONT NOT READY-4`),
`MASK,<8 bits>`, `SRQ,RESET`, `DATE,yy.m/d[. DOW]`, `TIME,h:m:s`, `PRGM,RUN,RAM:<n>,STEP<m>`
(`NA:DATA NOT READY`) and `PRGM,PAUSE|CONTINUE|ADVANCE|END` (`NA:CONT NOT READY-2`). Case is ignored
(Espec's own library writes `POWER,off`); the echo keeps the command as sent.

Options: `address` (None: RS-232), `range_c` (the controller's setpoint range, default -60..150 °C for
the SU-262), `controller` ("SCP-220" or "P-300"), `clock_start` (the controller clock's ISO date-time at
start; default the local wall time), `faults` (the chamber faults of `chamber.apply_chamber_faults`).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from datetime import datetime
from typing import Any

from labq.sim_instruments.emulators.base import LineEmulator, Refused
from labq.sim_instruments.emulators.chamber import ControllerClock, apply_chamber_faults, chamber_now

_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)"
_TEMP_PART = re.compile(rf"([SHL])({_NUMBER})")
_DATE = re.compile(r"(\d{1,2})\.(\d{1,2})/(\d{1,2})(?:\.\s*[A-Z]{3})?")
_TIME = re.compile(r"(\d{1,2}):(\d{1,2}):(\d{1,2})")
CONTROLLERS = ("SCP-220", "P-300")
# Alarm codes reported by ALARM? for the world's alarm texts (unknown texts report code 1). No source gives
# the codes of an SU chamber (docs/instruments/espec.md#points-that-are-not-settled).
ALARM_CODES = {"high limit": 3, "low limit": 4, "overheat": 5, "refrigerator": 10, "sensor": 20}
NO_HUMIDITY = "CONT NOT READY-1"  # no humidity, no product temperature control (PTCON)
NO_PROGRAM_RUNNING = "CONT NOT READY-2"
NO_SUCH_PROGRAM = "DATA NOT READY"
SRQ_ALARM, SRQ_STATE_CHANGE = 1, 3  # positions in SRQ? / MASK?


class EspecEmulator(LineEmulator):
    model = "Espec SU-262"
    reply_terminator = b"\r\n"

    def __init__(
        self,
        lab: Any,
        name: str,
        *,
        address: int | None = None,
        range_c: tuple[float, float] | list[float] = (-60.0, 150.0),
        controller: str = "SCP-220",
        clock_start: str | None = None,
        faults: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(lab, name)
        apply_chamber_faults(lab, name, faults or {})
        if controller not in CONTROLLERS:
            raise TypeError(f"{name}: controller must be one of {', '.join(CONTROLLERS)}, not {controller!r}")
        self.address = None if address is None else int(address)
        self.controller = controller
        self.range_c = (float(range_c[0]), float(range_c[1]))
        self.high_limit_c, self.low_limit_c = self.range_c[1], self.range_c[0]
        self.keyprotect = False
        self.controller_clock = ControllerClock(self.clock, clock_start)
        self.mask = "00000000"
        self._srq_alarm, self._mode_at_reset = False, chamber_now(lab).mode
        zero: Callable[[str], str] = lambda param: _no_param(param, "0")  # noqa: E731
        self._monitors: dict[str, Callable[[str], str]] = {
            "ROM?": self._rom,
            "TYPE?": lambda p: _no_param(p, f"T,S2,{self.range_c[1]:.1f}"),
            "MON?": lambda p: self._detail(p, self._mon),
            "TEMP?": lambda p: _no_param(p, self._temp()),
            "HUMI?": lambda p: _refuse(NO_HUMIDITY),
            "MODE?": lambda p: self._detail(p, lambda: chamber_now(self.lab).mode),
            "ALARM?": lambda p: _no_param(p, self._alarm()),
            "KEYPROTECT?": lambda p: _no_param(p, "ON" if self.keyprotect else "OFF"),
            "SRQ?": lambda p: _no_param(p, self._srq()),
            "MASK?": lambda p: _no_param(p, self.mask),
            "DATE?": lambda p: _no_param(p, f"{self._now():%y.%m/%d}"),
            "TIME?": lambda p: _no_param(p, f"{self._now():%H:%M:%S}"),
            "CONSTANT SET?": self._constant_set,
            "PRGM MON?": lambda p: _refuse(NO_PROGRAM_RUNNING),
            "PRGM SET?": lambda p: _refuse(NO_PROGRAM_RUNNING),
            "PRGM USE?": lambda p: "0" if p == "RAM" else _refuse(NO_SUCH_PROGRAM if p else "PARA ERR"),
            "PRGM DATA?": lambda p: _refuse(NO_SUCH_PROGRAM if p else "PARA ERR"),
            "TIMER ON?": zero,
            "TIMER USE?": zero,
            **{ptc: (lambda p: _refuse(NO_HUMIDITY)) for ptc in ("MON PTC?", "TEMP PTC?", "SET PTC?", "PTC?")},
        }
        self._settings: dict[str, Callable[[str], None]] = {
            "TEMP": self._set_temp,
            "HUMI": lambda args: _refuse(NO_HUMIDITY),
            "MODE": self._set_mode,
            "POWER": self._set_power,
            "KEYPROTECT": self._set_keyprotect,
            "MASK": self._set_mask,
            "SRQ": self._reset_srq,
            "DATE": self._set_date,
            "TIME": self._set_time,
            "PRGM": self._program,
        }

    def input_overflow(self) -> bytes:
        """A line longer than the input buffer: discarded and answered as an unrecognised command (on
        RS-485 nothing: whose address it carried is lost with it)."""
        return b"" if self.address is not None else b"NA:CMD ERR" + self.reply_terminator

    def handle(self, line: str) -> str | None:
        text = line.strip()
        if self.address is None:
            return self._reply(text, text)
        head, comma, rest = text.partition(",")
        if not comma or not head.strip().isdigit() or int(head) != self.address:
            return None  # not addressed to this chamber: on a multi-drop line nobody else answers
        return self._reply(rest.strip(), text)

    def _reply(self, command: str, received: str) -> str:
        """A monitor's data, or `OK:` and `received` (with its address on RS-485), or `NA:<message>`."""
        head, comma, rest = command.partition(",")
        key, param = " ".join(head.upper().split()), rest.strip().upper()
        try:
            if key.endswith("?"):
                monitor = self._monitors.get(key)
                if monitor is None:
                    raise Refused("CMD ERR")
                return monitor(param)
            setting = self._settings.get(key)
            if setting is None:
                raise Refused("CMD ERR")
            if not comma:
                raise Refused("PARA ERR")
            setting(param)
        except Refused as refused:
            return f"NA:{refused.code}"
        return f"OK:{received}"

    # --- monitors -------------------------------------------------------------------------------
    def _rom(self, param: str) -> str:
        if param not in ("", "DISP"):
            raise Refused("PARA ERR")
        return "P1.00" if param else "P1.10"  # no source prints an SU chamber's ROM strings

    def _detail(self, param: str, monitor: Callable[[], str]) -> str:
        """`MON?` / `MODE?`, and their `,DETAIL` form on a P-300 (without programs the modes read alike)."""
        if param and not (param == "DETAIL" and self.controller == "P-300"):
            raise Refused("PARA ERR")
        return monitor()

    def _mon(self) -> str:
        chamber = chamber_now(self.lab)
        return f"{chamber.air_temperature_c():.1f},,{chamber.mode},{len(chamber.alarms)}"

    def _temp(self) -> str:
        chamber = chamber_now(self.lab)
        return (
            f"{chamber.air_temperature_c():.1f},{chamber.setpoint_c:.1f},{self.high_limit_c:.1f},{self.low_limit_c:.1f}"
        )

    def _alarm(self) -> str:
        alarms = chamber_now(self.lab).alarms
        codes = [str(ALARM_CODES.get(text.lower(), 1)) for text in alarms]
        return ",".join([str(len(alarms)), *codes])

    def _srq(self) -> str:
        """Events since the last `SRQ,RESET`: an alarm seen, the operating mode changed."""
        chamber = chamber_now(self.lab)
        self._srq_alarm = self._srq_alarm or bool(chamber.alarms)
        bits = ["0"] * 8
        bits[SRQ_ALARM] = "1" if self._srq_alarm else "0"
        bits[SRQ_STATE_CHANGE] = "1" if chamber.mode != self._mode_at_reset else "0"
        return "".join(bits)

    def _constant_set(self, param: str) -> str:
        if param == "TEMP":
            return f"{chamber_now(self.lab).setpoint_c:.1f},ON"
        if param in ("HUMI", "PTC"):
            raise Refused(NO_HUMIDITY)
        raise Refused("PARA ERR")  # REF, RELAY: not modelled

    def _now(self) -> datetime:
        return self.controller_clock.now()

    # --- settings -------------------------------------------------------------------------------
    def _set_temp(self, args: str) -> None:
        parts = args.split()
        values: dict[str, float] = {}
        for part in parts:
            match = _TEMP_PART.fullmatch(part)
            if match is None or match.group(1) in values:
                raise Refused("PARA ERR")
            values[match.group(1)] = float(match.group(2))
        if not values:
            raise Refused("PARA ERR")
        low_c, high_c = self.range_c
        setpoint = values.get("S", self.lab.chamber.setpoint_c)
        high, low = values.get("H", self.high_limit_c), values.get("L", self.low_limit_c)
        for value in values.values():
            if not low_c - 10.0 <= value <= high_c + 10.0:  # alarm limits may sit just outside the range
                raise Refused("DATA OUT OF RANGE")
        if "S" in values and not low_c <= setpoint <= high_c:
            raise Refused("DATA OUT OF RANGE")
        if not low < high or ("S" in values and not low <= setpoint <= high):
            raise Refused("DATA OUT OF RANGE")
        self.high_limit_c, self.low_limit_c = high, low
        if "S" in values:
            self.lab.chamber.set_setpoint_c(setpoint)

    def _set_mode(self, args: str) -> None:
        if re.fullmatch(r"RUN\s*\d+", args):
            raise Refused(NO_SUCH_PROGRAM)  # no program is stored
        if args not in ("CONSTANT", "STANDBY", "OFF"):
            raise Refused("PARA ERR")
        self.lab.chamber.set_mode(args)

    def _set_power(self, args: str) -> None:
        if args not in ("ON", "OFF"):
            raise Refused("PARA ERR")
        chamber = chamber_now(self.lab)
        if args == "OFF":
            chamber.set_mode("OFF")
        elif chamber.mode == "OFF":
            chamber.set_mode("STANDBY")

    def _set_keyprotect(self, args: str) -> None:
        if args not in ("ON", "OFF"):
            raise Refused("PARA ERR")
        if args == "ON" and chamber_now(self.lab).mode == "OFF":
            raise Refused("CONT NOT READY-4")  # keys may not be locked while the controller is off
        self.keyprotect = args == "ON"

    def _set_mask(self, args: str) -> None:
        if not re.fullmatch(r"[01]{8}", args):
            raise Refused("PARA ERR")
        self.mask = args

    def _reset_srq(self, args: str) -> None:
        if args != "RESET":
            raise Refused("PARA ERR")
        self._srq_alarm, self._mode_at_reset = False, chamber_now(self.lab).mode

    def _set_date(self, args: str) -> None:
        match = _DATE.fullmatch(args)
        if match is None:
            raise Refused("PARA ERR")
        year, month, day = (int(g) for g in match.groups())
        self._set_clock(lambda now: now.replace(year=2000 + year, month=month, day=day))

    def _set_time(self, args: str) -> None:
        match = _TIME.fullmatch(args)
        if match is None:
            raise Refused("PARA ERR")
        hour, minute, second = (int(g) for g in match.groups())
        self._set_clock(lambda now: now.replace(hour=hour, minute=minute, second=second))

    def _set_clock(self, change: Callable[[datetime], datetime]) -> None:
        try:
            self.controller_clock.set(change(self._now()))
        except ValueError:
            raise Refused("DATA OUT OF RANGE") from None

    def _program(self, args: str) -> None:
        """No program is stored or running on this chamber."""
        action = args.split(",")[0].strip()
        if action == "RUN" and re.fullmatch(r"RUN,\s*R[AO]M:\d+,\s*STEP\d+", args):
            raise Refused(NO_SUCH_PROGRAM)
        if action in ("PAUSE", "CONTINUE", "ADVANCE", "END"):
            raise Refused(NO_PROGRAM_RUNNING)
        raise Refused("PARA ERR")


def _no_param(param: str, reply: str) -> str:
    if param:
        raise Refused("PARA ERR")
    return reply


def _refuse(message: str) -> str:
    raise Refused(message)

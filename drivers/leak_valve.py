"""Leak-valve pressure controller: SIMULATION ONLY, for the simulated lab's own leak valve.

No real leak-valve instrument was specified, so this drives a pressure controller invented for the
simulated lab (`sim_instruments/emulators/leak_valve.py`), over a small SCPI-like protocol of our own,
documented identically in both files. On a real bench, use the controller's own driver, or
`labq.manual_pressure.ManualPressureController` (the operator turns the valve, the gauge confirms).

    LF-terminated lines, case-insensitive headers in SCPI short or long form, `;` separates commands.
    *IDN?                 -> labq,LV-SIM,<serial>,1.0
    *CLS                  clear the error queue
    PRES:TARG <Pa>        target pressure (0 <= Pa <= atmosphere); the valve opens to reach it
    PRES:TARG?            -> the target, e.g. 1.000000E+01
    PRES?                 -> the controller's own pressure sensor, e.g. 9.876543E+00
    VALV?                 -> valve opening in % of full conductance, e.g. 12.50
    SYST:ERR?             -> 0,"No error" | -113,"Undefined header" | -222,"Data out of range" |
                             -104,"Data type error" (oldest first; a queue of 10)
    A command with an error sends nothing and queues the error (as SCPI instruments do).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from labq.drivers.instrument import Driver, MalformedReply, control, parse_float
from labq.drivers.link import Link

from labq.clock import Clock
from labq.errors import InstrumentError
from labq.roles import GaugeReading, GaugeStatus

_ERROR = re.compile(r'([+-]?\d+),"([^"]*)"')
ATMOSPHERE_PA = 101325.0


class ValveError(InstrumentError):
    """The controller queued an error (`SYST:ERR?`), e.g. -222 Data out of range."""

    def __init__(self, instrument: str, command: str, code: int, text: str) -> None:
        self.command, self.code = command, code
        super().__init__(instrument, f"{command!r}: error {code}, {text}")


def parse_error(reply: str) -> tuple[int, str]:
    """`-222,"Data out of range"` -> (-222, "Data out of range")."""
    match = _ERROR.fullmatch(reply.strip())
    if match is None:
        raise MalformedReply('expected <code>,"<text>"', reply)
    return int(match.group(1)), match.group(2)


def parse_percent(reply: str) -> float:
    value = parse_float(reply)
    if not 0.0 <= value <= 100.0:
        raise MalformedReply("opening outside 0-100 %", reply)
    return value


def parse_pressure(reply: str) -> float:
    value = parse_float(reply)
    if value < 0.0:
        raise MalformedReply("negative pressure", reply)
    return value


class LeakValve(Driver):
    """A `PressureController` (and `PressureGauge` through its own sensor): the simulated leak valve."""

    role = "pressure_controller"
    model = "LV-SIM"
    write_termination = read_termination = "\n"

    target_pa = control(
        "PRES:TARG?",
        "PRES:TARG {:.6E}",
        parse_pressure,
        (0.0, ATMOSPHERE_PA),
        limit="pressure_pa",
        doc="the target pressure, Pa (0..atmosphere, and inside the bench's `pressure_pa` limit)",
    )
    valve_percent = control("VALV?", None, parse_percent, doc="valve opening, % of full conductance")
    snapshot_fields = ("target_pa", "valve_percent")

    def __init__(
        self,
        link: Link,
        *,
        name: str,
        clock: Clock | None = None,
        limits: Mapping[str, Any] | None = None,
        safe_target_pa: float | None = None,
    ) -> None:
        super().__init__(link, name=name, clock=clock, limits=limits)
        self.safe_target_pa = safe_target_pa
        self.on_connect()

    def on_connect(self) -> None:
        self.link.clear_input()
        self.write("*CLS")

    def set_target_pa(self, pressure_pa: float) -> None:
        """`PRES:TARG`, refused before writing outside its range or the bench limits; a queued error is raised."""
        setting = type(self).target_pa
        command = setting.command(setting.check(self, pressure_pa))
        self.write(command)
        self.raise_errors(command)

    def raise_errors(self, command: str) -> None:
        """Read `SYST:ERR?`; the first queued error is raised as `ValveError`, the rest are drained."""
        first = None
        for _ in range(10):
            code, text = self.query("SYST:ERR?", parse_error)
            if code == 0:
                break
            first = first or (code, text)
        if first is not None:
            raise ValveError(self.name, command, *first)

    def read_pressure_pa(self) -> GaugeReading:
        return GaugeReading(self.query("PRES?", parse_pressure), GaugeStatus.OK)

    def reading(self) -> dict[str, Any]:
        return {
            "pressure_pa": self.read_pressure_pa().pressure_pa,
            "target_pa": self.target_pa,
            "valve_percent": self.valve_percent,
        }

    def safe_state(self) -> None:
        """Hold the vacuum as it is, or go to the bench's `safe_target_pa` if it names one."""
        if self.safe_target_pa is not None:
            self.set_target_pa(self.safe_target_pa)

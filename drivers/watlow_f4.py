"""Watlow F4 temperature controller (TestEquity chambers) over Modbus RTU (`labq.drivers.modbus_rtu`).

Registers (docs/instruments/watlow_f4.md#registers): 100 chamber temperature (PV), 300 static set point
1, 606 input-1 decimal places, 901 units (1 = °C, 0 = °F), 102 / 106 alarm 1 / 2 status, 200 profile
status (2, 3 = running / holding), 2000 event output 1 (TestEquity wires it to the chamber's
conditioning: 1 on, 0 off). Values are signed 16-bit two's complement with implied decimals: with
606 = 1, 253 = 25.3 °C and 0xFE70 = -40.0 °C. Reads use function 03, writes 06, one register each.

Alarm status (docs/instruments/watlow_f4.md#alarm-status): Watlow's coding (printed for the Series 96,
whose 106 / 110 are alarm 2 / 3 status; that the F4's 102 / 106 are alarm 1 / 2 status with the same
coding is inferred): 0 none, 1-8 high or low (latched, silenced), 9 waiting for the process to come
in range, 10 disabled, 11 error. 0, 9 and 10 are not an alarm; 1-8 and 11 are, and so is any code
outside the list (a status this driver cannot read is never taken for "no alarm").
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from labq.drivers.chamber import Chamber
from labq.drivers.link import Link
from labq.drivers.modbus_rtu import ModbusExceptionReply, ModbusRtu

from labq.clock import Clock
from labq.errors import LimitError, ProtocolError
from labq.roles import ChamberStatus

__all__ = ["ModbusExceptionReply", "WatlowF4"]

PV, SP1, ALARM1, ALARM2, PROFILE, DECIMALS, UNITS, EVENT1 = 100, 300, 102, 106, 200, 606, 901, 2000
PROFILE_STATES = {2: "PROFILE RUNNING", 3: "PROFILE HOLDING"}
NO_ALARM = {0: "none", 9: "waiting for in range", 10: "disabled"}
ALARM_STATES = {
    1: "high", 2: "low", 3: "high, latched", 4: "low, latched", 5: "high, silenced", 6: "low, silenced",
    7: "high, latched and silenced", 8: "low, latched and silenced", 11: "error",
}  # fmt: skip


def alarm_message(number: int, code: int) -> str | None:
    """`alarm 1: high` for an alarm state, None for none / waiting / disabled, the code if unknown."""
    if code in NO_ALARM:
        return None
    return f"alarm {number}: {ALARM_STATES.get(code, f'status code {code}')}"


class WatlowF4(Chamber):
    """A `TemperatureChamber`: the F4's loop 1, in °C whatever the controller displays."""

    role = "chamber"
    model = "Watlow F4"

    def __init__(
        self,
        link: Link,
        *,
        name: str,
        clock: Clock | None = None,
        limits: Mapping[str, Any] | None = None,
        slave: int = 1,
        safe_temperature_c: float = 25.0,
        ramp_step_s: float = 10.0,
    ) -> None:
        super().__init__(link, name=name, clock=clock, limits=limits, ramp_step_s=ramp_step_s)
        self.slave, self.safe_temperature_c = int(slave), float(safe_temperature_c)
        self.modbus = ModbusRtu(link, self.slave, self.clock)
        self.decimals, self.celsius = 1, True
        self.on_connect()

    def on_connect(self) -> None:
        self.decimals = self._read(DECIMALS)
        if not 0 <= self.decimals <= 3:
            raise ProtocolError(self.name, self.modbus.request, self.modbus.reply, "decimals outside 0-3")
        self.celsius = self._read(UNITS) == 1

    def _read(self, register: int) -> int:
        return self.modbus.read_registers(register)[0]

    def _write(self, register: int, value: int) -> None:
        self.modbus.write_register(register, value)

    # --- scaling ----------------------------------------------------------------------------------
    def _to_c(self, raw: int) -> float:
        value = raw / 10**self.decimals
        return value if self.celsius else (value - 32.0) * 5.0 / 9.0

    def _to_raw(self, temperature_c: float) -> int:
        value = temperature_c if self.celsius else temperature_c * 9.0 / 5.0 + 32.0
        raw = round(value * 10**self.decimals)
        if not -32768 <= raw <= 32767:
            raise LimitError(f"{self.name}: {temperature_c:g} °C does not fit the controller's register")
        return raw

    # --- role -------------------------------------------------------------------------------------
    def read_temperature_c(self) -> float:
        return self._to_c(self._read(PV))

    def read_setpoint_c(self) -> float:
        return self._to_c(self._read(SP1))

    def setpoint_to_send(self, temperature_c: float) -> float:
        self._to_raw(temperature_c)  # refused before any write if the register cannot hold it
        return temperature_c

    def write_setpoint_c(self, temperature_c: float) -> None:
        self._write(SP1, self._to_raw(temperature_c))

    def status(self) -> ChamberStatus:
        messages = (alarm_message(n, self._read(reg)) for n, reg in ((1, ALARM1), (2, ALARM2)))
        alarms = [m for m in messages if m is not None]
        profile = self._read(PROFILE)
        mode = PROFILE_STATES.get(profile) or ("CONSTANT" if self._read(EVENT1) else "STANDBY")
        return ChamberStatus(mode=mode, alarm=bool(alarms), messages=tuple(alarms))

    def set_conditioning(self, on: bool) -> None:
        """Event output 1: the chamber's conditioning on (CONSTANT) or off (STANDBY)."""
        self._write(EVENT1, 1 if on else 0)

    def identify(self) -> str:
        """Modbus RTU has no identification query: the model, slave address and link."""
        return f"Watlow F4,slave {self.slave},{self.link.address}"

    def settings(self) -> dict[str, Any]:
        return {
            "decimals": self.decimals,
            "units": "C" if self.celsius else "F",
            "setpoint_c": self.read_setpoint_c(),
            "safe_temperature_c": self.safe_temperature_c,
            "ramp_c_per_min": self.ramp_c_per_min,
        }

    def safe_state(self) -> None:
        """Set point to the bench's safe temperature (the F4 has no standby of its own)."""
        self.write_setpoint_c(self.safe_temperature_c)

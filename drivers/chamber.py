"""What the chamber drivers share: a set point stepped at the bench's ramp limit, on the clock."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from labq.drivers.instrument import Driver
from labq.drivers.link import Link

from labq.clock import Clock


def ramp_setpoint(
    clock: Clock, start_c: float, target_c: float, rate_c_per_min: float, step_s: float, write: Callable[[float], None]
) -> None:
    """Walk a set point from `start_c` toward `target_c` at `rate_c_per_min`, one `write` per `step_s`
    on the clock, and return when the last step's time is up (the caller then writes the target)."""
    step_c = rate_c_per_min * step_s / 60.0
    span = abs(target_c - start_c) / step_c  # in steps
    direction = 1.0 if target_c > start_c else -1.0
    steps = math.ceil(span - 1e-9)
    for i in range(1, steps):
        clock.sleep(step_s)
        write(start_c + direction * step_c * i)
    if steps:
        clock.sleep(step_s * (span - (steps - 1)))


class Chamber(Driver):
    """A `TemperatureChamber` whose static set point is a step (F4 SP1, Espec `TEMP`): with a ramp rate in
    the bench's `temperature_c` limit, `set_setpoint_c` walks there at that rate (blocking).

    A subclass reads the set point (`read_setpoint_c`) and writes one (`write_setpoint_c`); `setpoint_to_send`
    turns a target inside the bench limits into what the controller can hold, or refuses it.
    """

    def __init__(
        self,
        link: Link,
        *,
        name: str,
        clock: Clock | None = None,
        limits: Mapping[str, Any] | None = None,
        ramp_step_s: float = 10.0,
    ) -> None:
        super().__init__(link, name=name, clock=clock, limits=limits)
        self.ramp_step_s = ramp_step_s
        temperature = self.limits.get("temperature_c")
        self.ramp_c_per_min = temperature.max_rate_per_min if temperature else None

    def read_setpoint_c(self) -> float:
        raise NotImplementedError

    def read_temperature_c(self) -> float:
        raise NotImplementedError

    def write_setpoint_c(self, temperature_c: float) -> None:
        """One set-point write, unchecked."""
        raise NotImplementedError

    def setpoint_to_send(self, temperature_c: float) -> float:
        """The set point the controller will hold for `temperature_c` (`LimitError` if it cannot)."""
        return temperature_c

    def set_setpoint_c(self, temperature_c: float) -> None:
        """Check the bench limit, then step the set point there at the ramp limit (if any) and write it."""
        target_c = self.setpoint_to_send(self.check_limit("temperature_c", temperature_c))
        if self.ramp_c_per_min:
            start_c = self.read_setpoint_c()
            ramp_setpoint(self.clock, start_c, target_c, self.ramp_c_per_min, self.ramp_step_s, self.write_setpoint_c)
        self.write_setpoint_c(target_c)

    def reading(self) -> dict[str, Any]:
        return {"temperature_c": self.read_temperature_c(), "setpoint_c": self.read_setpoint_c()}

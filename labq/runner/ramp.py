"""`mode = "ramp"`: the chamber set point walks across the protocol's temperatures at `ramp_c_per_min`
while every DUT is measured again and again; each planned temperature is a slot on the ramp, measured
when the ramp's reference has reached it (at once if the measurements fell behind).

The reference starts where the first temperature settled (`start`), so a resumed run settles again at
its first unmeasured temperature and ramps on from there. The set point is moved in steps of at most one
poll's worth of ramp, so the air follows the reference smoothly and the bench's ramp limit is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from labq.roles import TemperatureChamber
from labq.runner.control import Control


@dataclass
class RampSchedule:
    """The ramp's reference: `start_c` at `start_s`, moving at `rate_c_per_min` toward `end_c`."""

    start_c: float
    end_c: float
    rate_c_per_min: float
    start_s: float

    @property
    def direction(self) -> float:
        return 1.0 if self.end_c >= self.start_c else -1.0

    def reference_c(self, time_s: float) -> float:
        moved = self.rate_c_per_min * max(time_s - self.start_s, 0.0) / 60.0
        value = self.start_c + self.direction * moved
        return min(value, self.end_c) if self.direction > 0 else max(value, self.end_c)

    def reached(self, temperature_c: float, time_s: float) -> bool:
        return self.direction * (self.reference_c(time_s) - temperature_c) >= -1e-9

    def time_of_c(self, temperature_c: float) -> float:
        """When the reference reaches `temperature_c`."""
        return self.start_s + abs(temperature_c - self.start_c) / self.rate_c_per_min * 60.0


def follow_ramp(
    chamber: TemperatureChamber, ramp: RampSchedule, slot_c: float, control: Control, poll_s: float, ahead_s: float
) -> None:
    """Move the set point along the ramp until the reference reaches `slot_c`; leave it `ahead_s` ahead
    (the points about to be measured take that long, so the air keeps moving while they are)."""
    clock = control.clock
    while True:
        now = clock.now()
        chamber.read_temperature_c()  # recorded in the air history
        if ramp.reached(slot_c, now):
            break
        chamber.set_setpoint_c(ramp.reference_c(now + min(poll_s, ramp.time_of_c(slot_c) - now)))
        left = ramp.time_of_c(slot_c) - clock.now()
        if left > 0:
            control.wait(min(poll_s, left))
    wanted = ramp.reference_c(clock.now() + max(ahead_s, 0.0))
    if math.isfinite(wanted):
        chamber.set_setpoint_c(wanted)

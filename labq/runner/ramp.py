"""`mode = "ramp"`: the chamber set point walks across the protocol's temperatures at `ramp_c_per_min`
while every DUT is measured again and again; each planned temperature is a slot on the ramp, measured
when the ramp's reference has reached it (at once if the measurements fell behind).

The reference starts where the first temperature settled (`start`), so a resumed run settles again at
its first unmeasured temperature and ramps on from there. The set point is moved in steps of at most one
poll's worth of ramp, so the air follows the reference smoothly and the bench's ramp limit is kept.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from labq.fit import FitError
from labq.protocol import Measure
from labq.roles import ResonanceProbe, TemperatureChamber
from labq.runner.chirp_fit import fit_ringdown_chirped
from labq.runner.control import Control
from labq.runner.measurement import Estimate, Measurement, ringdown_settings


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


def measure_ringdown_chirped(
    probe: ResonanceProbe, estimate: Estimate, measure: Measure, chirp_hz_per_s: Callable[[float], float]
) -> Measurement:
    """A ring-down while f0 moves linearly: the envelope de-chirped by the predicted rate before the fit.

    While the package warms at dT/dt, f0 moves at β = df0/dT · dT/dt and the free decay's phase gains
    π·β·t² (1.6 rad over a 5τ record at 0.8 °C/min here), which a constant-detuning fit turns into a biased
    Q. `chirp_hz_per_s(drive_off_time_s)` predicts β from the lag model and `fit_ringdown_chirped` fits
    with it; the fit's f0 is then f0 at the drive cut. The raw trace is stored; the fit records β as
    `extra["dechirp_hz_per_s"]` (`measure_ringdown`'s two attempts, with that fit).
    """
    out = Measurement("ringdown")
    for attempt in range(2):
        s = ringdown_settings(estimate, measure)
        trace = probe.ringdown(
            estimate.f0_hz,
            excite_s=s["excite_s"],
            record_s=s["record_s"],
            time_constant_s=s["time_constant_s"],
            sample_rate_hz=s["sample_rate_hz"],
        )
        beta = chirp_hz_per_s(trace.drive_off_time_s)
        beta = beta if math.isfinite(beta) else 0.0
        try:
            fit = fit_ringdown_chirped(
                trace.time_s,
                trace.envelope,
                trace.demod_hz,
                beta,
                time_constant_s=trace.time_constant_s,
                filter_order=trace.filter_order,
            )
        except FitError as exc:
            out.ringdown, out.fits = trace, []
            out.flags.append(f"ring-down fit failed: {exc}")
            break
        out.ringdown, out.fits = trace, [fit]
        if attempt == 0 and math.isfinite(fit.q) and fit.q > 0 and abs(fit.f0_hz - estimate.f0_hz) > fit.f0_hz / fit.q:
            estimate = Estimate(fit.f0_hz, fit.q)  # driven off resonance: too little amplitude; again at f0
            continue
        break
    return out

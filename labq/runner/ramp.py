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

from labq.protocol import Measure
from labq.results import FitResult
from labq.roles import ResonanceProbe, Ringdown, TemperatureChamber
from labq.runner.chirp_fit import fit_ringdown_chirped
from labq.runner.control import Control
from labq.runner.measurement import Estimate, Measurement, drift_during, measure_ringdown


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


RATE_PRIOR_REL = 0.02  # the lag model's predicted f0 rate, as a prior on the ring-down's chirp: ±2 % ...
RATE_FLOOR_HZ_PER_S = 1e-5  # ... and at least ±10 µHz/s (a rate predicted near 0, at a ramp's turn)
RATE_HORIZON_S = 60.0  # the air extrapolated at its slope this far past its last reading, for the rate


def measure_ringdown_chirped(
    probe: ResonanceProbe, estimate: Estimate, measure: Measure, chirp_hz_per_s: Callable[[float], float]
) -> Measurement:
    """`measure_ringdown` while f0 moves: each trace fitted by `fit_ringdown_chirped`.

    While the package warms at dT/dt, f0 moves at β = df0/dT · dT/dt and the free decay's phase gains
    π·β·t² (1.6 rad over a 5τ record at 0.8 °C/min here), and the SR830's 4 mV drive floor answers at a
    detuning that moves by ~0.2 linewidth: the fit carries both (labq/runner/chirp_fit.py). The rate is
    fitted with the lag model's prediction as a prior (±`RATE_PRIOR_REL`): `chirp_hz_per_s(t)` taken at the
    record's middle (the constant rate that best stands for one changing linearly over the record, as it
    does where the ramp starts), the caller's lag model extrapolating the air past its last reading
    (`LagModel.rate_ahead_c_per_s`; held, it under-predicts a ramp's rate by ~5 % there). σ_Q includes the
    rate's remaining uncertainty and Q's own change during the record (`drift_during`)."""

    def fit(trace: Ringdown) -> FitResult:
        record_s = float(trace.time_s[-1]) if len(trace.time_s) else 0.0
        beta = chirp_hz_per_s(trace.drive_off_time_s + record_s / 2)
        beta = beta if math.isfinite(beta) else 0.0
        result = fit_ringdown_chirped(
            trace.time_s,
            trace.envelope,
            trace.demod_hz,
            beta,
            time_constant_s=trace.time_constant_s,
            filter_order=trace.filter_order,
            rate_sigma_hz_per_s=max(RATE_PRIOR_REL * abs(beta), RATE_FLOOR_HZ_PER_S),
        )
        return drift_during(result, float(result.extra.get("record_s", 0.0)), estimate.q_per_f0)

    return measure_ringdown(probe, estimate, measure, fit)

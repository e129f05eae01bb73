"""What a temperature campaign adds to the runner: the settling strategy, the continuous ramp and the
thermal lag of every DUT, learned from its own f0 (`labq.runner.thermal_lag`).

The runner asks it to settle a new temperature (`settle`), to follow the ramp to the next slot
(`follow_ramp`), which temperature to track a resonance at (`tracking_temperature_c`), and, after each
measurement, lets it learn (`saw`) and say the device temperature to store (`device_reading`). With
`settle = "drift"` and `mode = "step"` (the defaults) it changes nothing the runner did before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from labq.protocol import PlannedPoint, Protocol
from labq.runner.air_loop import AirLoop
from labq.runner.control import Control
from labq.runner.device_settle import SetpointPlanner, bounded_setpoint, settle_device, soak, still_ahead
from labq.runner.measurement import Estimate, Measurement, measure_point
from labq.runner.ramp import RATE_HORIZON_S, RampSchedule, follow_ramp, measure_ringdown_chirped
from labq.runner.thermal_lag import AirHistory, LagModel, RecordingChamber

if TYPE_CHECKING:
    from labq.limits import Limits
    from labq.roles import ResonanceProbe
    from labq.runner.tracking import Wiring


@dataclass(frozen=True)
class DeviceReading:
    """The device temperature a point is stored with (NaN: the chamber's reading stands) and its extras."""

    temperature_c: float = math.nan
    conditions: dict[str, float] = field(default_factory=dict)


class Campaign:
    def __init__(self, bench: Any, protocol: Protocol, wiring: dict[str, Wiring], control: Control) -> None:
        from labq.model import resonance_frequency_hz

        self.protocol, self.control = protocol, control
        self.air = AirHistory()
        chamber = bench.chamber
        self.limits: Limits | None = getattr(chamber, "limits", {}).get("temperature_c") if chamber else None
        rate = self.limits.max_rate_per_min if self.limits is not None else None
        self.air_loop = AirLoop(rate / 60.0 if rate else None)  # the air's response to the set point
        self.chamber = (
            RecordingChamber(chamber, self.air, control.clock.now, self.air_loop) if chamber is not None else None
        )
        self.lags: dict[tuple[str, str], LagModel] = {}
        for dut in protocol.duts:
            for mode in protocol.modes:
                device = wiring[dut].device
                model = (lambda d, m: lambda t: resonance_frequency_hz(d, m, t))(device, mode)
                self.lags[(dut, mode)] = LagModel(self.air, model, protocol.settle.device_lag_s)
        self.ramp: RampSchedule | None = None
        self._slot_started_s = math.nan
        self._ramp_from_c = math.nan  # where the ramp starts (the settled first temperature)
        self._ahead_s = 0.0

    @property
    def active(self) -> bool:
        """Anything beyond today's behaviour (a drift settle at stepped temperatures)?"""
        return self.protocol.mode == "ramp" or self.protocol.settle_strategy != "drift"

    # ---- settling and the ramp -----------------------------------------------------------------------
    def move_to(self, target_c: float) -> None:
        """Walk the set point to `target_c` at the bench's ramp limit, a step per `poll_s`, reading the air at
        each (so the lag model sees the whole ramp); device-aware settling walks it there itself."""
        if self.limits is not None:
            self.limits.check(target_c, "chamber")  # refused before the chamber moves, as by its driver
        self.chamber.read_temperature_c()  # the start, at rest
        if self.protocol.settle_strategy == "device":
            return
        poll_s = self.protocol.settle.poll_s
        setpoint = self.chamber.read_setpoint_c()
        while abs(setpoint - target_c) > 1e-9:
            setpoint = bounded_setpoint(target_c, setpoint, poll_s, self.limits, None)
            started = self.control.clock.now()
            self.chamber.set_setpoint_c(setpoint)
            self.control.wait(poll_s - (self.control.clock.now() - started))
            self.chamber.read_temperature_c()

    def settle(self, target_c: float) -> list[str]:
        """Settle at `target_c` by the protocol's strategy ("soak" or "device")."""
        settle = self.protocol.settle
        if self.protocol.settle_strategy == "soak":
            return soak(self.chamber, target_c, settle, self.control)
        return settle_device(
            self.chamber,
            target_c,
            settle,
            self.control,
            self._predict_all,
            limits=self.limits,
            window=self.protocol.temperature_limits_c,
            planner=SetpointPlanner(self.air_loop, self._devices_and_lags),
            still=lambda time_s: self._still_ahead(time_s, target_c),
        )

    def _still_ahead(self, time_s: float, target_c: float) -> bool:
        """`still_ahead` for every DUT: its predicted temperature, lag and f0's relative slope per K."""
        states = []
        for lag in self.lags.values():
            device_c = lag.predict_c(time_s)
            if math.isfinite(device_c):
                per_k = lag.slope_hz_per_k(device_c) / float(lag.f0_model(np.array([device_c]))[0])
                states.append((device_c, lag.tau_s, abs(per_k)))
        return still_ahead(self.air_loop, states, time_s, target_c, self.protocol.settle)

    def _devices_and_lags(self, time_s: float) -> list[tuple[float, float]]:
        return [(lag.predict_c(time_s), lag.tau_s) for lag in self.lags.values()]

    def _predict_all(self, time_s: float) -> list[float]:
        return [lag.predict_c(time_s) for lag in self.lags.values()]

    def settled_at(self, temperature_c: float) -> None:
        """A temperature settled: in ramp mode the ramp starts from here once its points are measured."""
        if self.protocol.mode == "ramp" and self.ramp is None and self.protocol.temperature_c:
            self._ramp_from_c = temperature_c

    @property
    def ramping(self) -> bool:
        """Ramp mode, past the settled start (the first temperature of this session)."""
        return math.isfinite(self._ramp_from_c)

    def follow_ramp(self, slot_c: float) -> None:
        """Ramp on until the reference reaches `slot_c`; the set point kept ahead by half the last slot's
        time (the ramp's clock starts when the settled start's points are measured)."""
        now = self.control.clock.now()
        if self.ramp is None:
            end = self.protocol.temperature_c[-1] if self.protocol.temperature_c else slot_c
            self.ramp = RampSchedule(self._ramp_from_c, end, self.protocol.ramp_c_per_min, now)
        elif math.isfinite(self._slot_started_s):
            self._ahead_s = min(max(now - self._slot_started_s, 0.0), 600.0) / 2
        follow_ramp(self.chamber, self.ramp, slot_c, self.control, self.protocol.settle.poll_s, self._ahead_s)
        self._slot_started_s = self.control.clock.now()

    def wait_for_drift(self, point: PlannedPoint, chamber: Any) -> None:
        """The wait before a drift check measures again: `drift_wait_s`; after a device settle, only until
        the forecast says the devices stay still (`_still_ahead`; the chamber read every poll, so the
        prediction follows the air), at least one poll and at most `drift_wait_s`."""
        settle, clock = self.protocol.settle, self.control.clock
        lag = self.lags.get((point.dut, point.mode))
        if self.protocol.settle_strategy != "device" or lag is None or chamber is None:
            self.control.wait(settle.drift_wait_s)
            return
        end = clock.now() + settle.drift_wait_s
        while (left := end - clock.now()) > 0:
            self.control.wait(min(settle.poll_s, left))
            chamber.read_temperature_c()
            if self._still_ahead(clock.now(), point.temperature_c_set):
                return

    def drift_check_wanted(self) -> bool:
        """The f0 drift check after a new temperature: not after a soak, not while ramping."""
        return self.protocol.settle_strategy != "soak" and self.ramp is None

    # ---- the device temperature ---------------------------------------------------------------------
    def tracking_temperature_c(self, point: PlannedPoint, air_c: float) -> float:
        """Where to expect the resonance: at the predicted device temperature when the air runs ahead of
        the device (boost or ramp), else at the chamber's reading (today's behaviour)."""
        lag = self.lags.get((point.dut, point.mode))
        if not self.active or lag is None:
            return air_c
        predicted = lag.predict_c(self.control.clock.now())
        return predicted if math.isfinite(predicted) else air_c

    def measure(self, point: PlannedPoint, probe: ResonanceProbe, method: str, estimate: Estimate) -> Measurement:
        """`measure_point`; on the ramp a ring-down is de-chirped by the f0 rate the lag model predicts."""
        lag = self.lags.get((point.dut, point.mode))
        if self.ramp is None or method != "ringdown" or lag is None:
            return measure_point(probe, method, estimate, self.protocol.measure)

        def chirp(time_s: float) -> float:
            return lag.slope_hz_per_k(lag.predict_c(time_s)) * lag.rate_ahead_c_per_s(time_s, RATE_HORIZON_S)

        return measure_ringdown_chirped(probe, estimate, self.protocol.measure, chirp)

    def still_pair(self, first: Measurement, second: Measurement) -> Measurement:
        """The drift check's last two ring-downs, once it found f0 still: after a device settle, one point
        of both (`pooled_ringdowns`: Q their weighted mean, σ_Q/√2 for two alike), else `second` (today's)."""
        if self.protocol.settle_strategy != "device" or self.ramp is not None:
            return second
        return pooled_ringdowns(first, second)

    def saw(self, point: PlannedPoint, measurement: Measurement) -> None:
        """A measurement's f0 teaches the DUT's lag model (a lost or failed fit teaches nothing)."""
        lag = self.lags.get((point.dut, point.mode))
        primary = measurement.primary
        if lag is None or primary is None or "peak_at_edge" in primary.flags:
            return
        if not (math.isfinite(primary.q) and primary.q > 0):
            return
        lag.observe(observation_time_s(measurement, self.control.clock.now()), primary.f0_hz, primary.f0_sigma_hz)

    def device_reading(self, point: PlannedPoint, measurement: Measurement, lost: bool) -> DeviceReading:
        """Ramp mode: the device temperature the point's own f0 says (and its σ); else NaN."""
        lag = self.lags.get((point.dut, point.mode))
        primary = measurement.primary
        if lag is None or not self.active or primary is None:
            return DeviceReading()
        at = observation_time_s(measurement, self.control.clock.now())
        predicted = lag.predict_c(at)
        extras = {"device_temperature_predicted_c": predicted, "thermal_lag_s": lag.tau_s}
        if self.protocol.mode != "ramp" or lost:
            return DeviceReading(math.nan, extras)
        temperature, sigma = lag.infer_c(primary.f0_hz, primary.f0_sigma_hz, predicted)
        if not (math.isfinite(temperature) and math.isfinite(sigma)):
            return DeviceReading(math.nan, extras)
        start, end = measurement_span_s(measurement, at)
        moved = abs(lag.predict_c(end) - lag.predict_c(start))  # the device moves during the record ...
        sigma = math.hypot(sigma, moved / math.sqrt(12.0))  # ... : its temperature is a range, not a value
        return DeviceReading(temperature, {**extras, "device_temperature_sigma_c": sigma})


def pooled_ringdowns(first: Measurement, second: Measurement) -> Measurement:
    """`second` with its ring-down fit's Q replaced by the inverse-variance mean of both ring-downs' Q, its
    σ that of the mean, scaled by the Birge ratio √χ² when the two differ by more than their σ say (the
    ring-down's σ alone covers 51-57 % of its errors on the benchmark campaign, not 68 %).

    Both are of the same device at the same temperature: the f0 drift check between them found f0 still
    (the Q change over the pair, ≈0.35 %/K × 16 mK/min × 0.3 min, is far below σ_Q). f0 and the trace
    stay the second's (the latest, which the tracker follows); the fit's `extra` keeps each ring-down's Q,
    σ_Q and f0 (`pooled_q`, `pooled_q_sigma`, `pooled_f0_hz`), so the trace's own fit can be told apart.
    Anything but two good ring-down fits is returned as `second`."""
    a, b = first.primary, second.primary
    if (
        a is None
        or b is None
        or first.method != "ringdown"
        or second.method != "ringdown"
        or a.flags
        or b.flags
        or first.flags
        or second.flags
        or not all(math.isfinite(x) and x > 0 for x in (a.q, a.q_sigma, b.q, b.q_sigma))
    ):
        return second
    wa, wb = 1.0 / a.q_sigma**2, 1.0 / b.q_sigma**2
    q = (wa * a.q + wb * b.q) / (wa + wb)
    scale = max(1.0, abs(a.q - b.q) / math.hypot(a.q_sigma, b.q_sigma))  # the two disagree: σ grows (Birge)
    extra = {
        **b.extra,
        "pooled_q": [a.q, b.q],
        "pooled_q_sigma": [a.q_sigma, b.q_sigma],
        "pooled_f0_hz": [a.f0_hz, b.f0_hz],
    }
    fit = replace(b, q=q, q_sigma=scale * (wa + wb) ** -0.5, n=a.n + b.n, extra=extra)
    return replace(second, fits=[fit, *second.fits[1:]])


def measurement_span_s(measurement: Measurement, at_s: float) -> tuple[float, float]:
    """The clock times a measurement's data span (a ring-down's record, a sweep's readings)."""
    ring, sweep = measurement.ringdown, measurement.frequency_response
    if ring is not None and len(ring.time_s):
        return ring.drive_off_time_s, ring.drive_off_time_s + float(ring.time_s[-1])
    if sweep is not None and len(sweep.time_s):
        return float(np.min(sweep.time_s)), float(np.max(sweep.time_s))
    return at_s, at_s


def observation_time_s(measurement: Measurement, end_s: float) -> float:
    """When a measurement's f0 applies: a ring-down's first decay time after the drive was cut (where most
    of its signal is), a sweep's mean reading time, else the measurement's end."""
    ring, sweep = measurement.ringdown, measurement.frequency_response
    primary = measurement.primary
    if ring is not None and primary is not None and "dechirp_hz_per_s" in (primary.extra or {}):
        return ring.drive_off_time_s  # a de-chirped fit's f0 is the one at the drive cut
    if ring is not None and primary is not None and math.isfinite(primary.q) and primary.q > 0:
        tau = primary.q / (math.pi * primary.f0_hz)
        length = float(ring.time_s[-1]) if len(ring.time_s) else tau
        return ring.drive_off_time_s + min(tau, length / 2)
    if sweep is not None and len(sweep.time_s):
        return float(np.mean(sweep.time_s))
    return end_s

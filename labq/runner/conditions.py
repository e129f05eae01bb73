"""Setting and settling the conditions of a point: chamber temperature (ramp-limited) and gas pressure."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from labq.errors import InstrumentAlarm
from labq.protocol import Settle
from labq.roles import GaugeReading, PressureController, PressureGauge, TemperatureChamber
from labq.runner.control import Control
from labq.settling import hold_in_band


@dataclass
class Conditions:
    """What the bench read around one measurement (NaN where there is no instrument)."""

    temperature_c: float = math.nan
    pressure_pa: float = math.nan
    gauge_status: str = ""
    time_s: float = math.nan
    flags: list[str] = field(default_factory=list)


def check_chamber(chamber: TemperatureChamber | None) -> None:
    """Raise `InstrumentAlarm` if the chamber reports an alarm."""
    if chamber is None:
        return
    status = chamber.status()
    if status.alarm:
        detail = "; ".join(status.messages) or status.mode
        raise InstrumentAlarm(getattr(chamber, "name", "chamber"), f"chamber alarm: {detail}")


def settle_temperature(chamber: TemperatureChamber, target_c: float, settle: Settle, control: Control) -> list[str]:
    """Wait until the chamber is within tolerance for the hold time; return flags (empty if settled)."""

    def poll() -> tuple[float, float]:
        check_chamber(chamber)
        return control.clock.now(), chamber.read_temperature_c()

    held = hold_in_band(
        poll,
        lambda reading: abs(reading - target_c) <= settle.temperature_tolerance_c,
        clock=control.clock,
        hold_s=settle.temperature_hold_s,
        timeout_s=settle.temperature_timeout_s,
        poll_s=settle.poll_s,
        wait=control.wait,
    )
    if held.ok:
        return []
    return [f"temperature not settled: {held.reading:.3f} °C after {held.elapsed_s:.0f} s (target {target_c:g} °C)"]


def within(reading: GaugeReading | Conditions, target_pa: float, tolerance: float) -> bool:
    """A good pressure reading within ±tolerance (a fraction) of the target."""
    if isinstance(reading, Conditions):
        pressure_pa = reading.pressure_pa  # NaN when the gauge was not ok
    else:
        pressure_pa = reading.pressure_pa if reading.ok else math.nan
    return math.isfinite(pressure_pa) and abs(pressure_pa / target_pa - 1.0) <= tolerance


def settle_pressure(
    controller: PressureController,
    gauge: PressureGauge,
    target_pa: float,
    settle: Settle,
    control: Control,
) -> list[str]:
    """Ask the controller for `target_pa` and wait for the gauge to be within tolerance for the hold time."""
    controller.set_target_pa(target_pa)
    flags = wait_for_pressure(gauge, target_pa, settle, control, settle.pressure_hold_s)
    return flags or wait_for_steady_pressure(gauge, settle, control)


PRESSURE_STEADY = 5e-5  # relative change of the gauge between two polls below which the pressure is steady
PRESSURE_STEADY_MAX_S = 600.0  # at most this much longer than the tolerance hold


PRESSURE_TIME_CONSTANT_PRIOR_S = 20.0  # a small turbo-pumped chamber's V/S, until a run's own moves say


def pressure_settle_s(from_pa: float, to_pa: float, settle: Settle, time_constant_s: float) -> float:
    """Lab seconds `settle_pressure` takes from `from_pa` to `to_pa` (NaN: from far away) when the chamber
    approaches its new pressure at first order, P − P_to ∝ e^(−t/τ): into the ±tolerance band, the
    tolerance hold, then the steady rule (two readings `poll_s` apart within `PRESSURE_STEADY`, i.e. the
    relative offset below PRESSURE_STEADY / (1 − e^(−poll/τ))), each wait rounded up to whole polls."""
    if to_pa == from_pa or not math.isfinite(to_pa):
        return 0.0
    tau, poll, tolerance = max(time_constant_s, 1e-3), settle.poll_s, settle.pressure_tolerance
    offset = abs(from_pa / to_pa - 1.0) if math.isfinite(from_pa) and from_pa > 0 else 1.0
    enter = tau * math.log(offset / tolerance) if offset > tolerance else 0.0
    steady_offset = PRESSURE_STEADY / -math.expm1(-poll / tau)
    steady = tau * math.log(min(offset, tolerance) / steady_offset) if min(offset, tolerance) > steady_offset else 0.0
    after_hold = min(max(steady - settle.pressure_hold_s, 0.0), PRESSURE_STEADY_MAX_S)
    polls = math.ceil(enter / poll) + math.ceil(settle.pressure_hold_s / poll) + 1 + math.ceil(after_hold / poll)
    return poll * polls


def pressure_time_constant_s(moves: list[tuple[float, float, float]], settle: Settle) -> float:
    """The chamber's pressure time constant that best explains the observed settling times of moves
    (from_pa, to_pa, seconds): a least-squares fit of ln(seconds) on a log grid 2 … 600 s; the prior
    `PRESSURE_TIME_CONSTANT_PRIOR_S` without moves."""
    usable = [(a, b, s) for a, b, s in moves if math.isfinite(a) and math.isfinite(b) and a != b and s > 0]
    if not usable:
        return PRESSURE_TIME_CONSTANT_PRIOR_S
    grid = [2.0 * 1.05**k for k in range(118)]  # 2 … 600 s

    def misfit(tau: float) -> float:
        return sum((math.log(max(pressure_settle_s(a, b, settle, tau), 1.0)) - math.log(s)) ** 2 for a, b, s in usable)

    return min(grid, key=misfit)


def wait_for_steady_pressure(gauge: PressureGauge, settle: Settle, control: Control) -> list[str]:
    """Wait until two gauge readings `poll_s` apart differ by less than `PRESSURE_STEADY` (a flag if they
    still do after `PRESSURE_STEADY_MAX_S`).

    Within ±tolerance is not settled: a chamber approaching its new pressure with its own time constant
    (V/S ≈ 20 s) is still 0.2 % off after entering a ±5 % band and holding for a minute. The gas damping
    then relaxes during the measurement, so Q moves by ∂lnQ/∂lnP × 0.2 % within it, and the mean of the
    readings before and after (the pressure a point stores) is off by half of that: on the simulated lab
    the stored pressure read 0.1 % low at every new pressure, the fitted gas scale came out 0.1 % (4–6σ)
    high and the 30 and 100 Pa sweeps 0.09–0.14 % below the truth stored with them."""
    start = control.clock.now()
    previous = gauge.read_pressure_pa()
    while True:
        control.wait(settle.poll_s)
        reading = gauge.read_pressure_pa()
        if not (reading.ok and previous.ok):
            return []  # no reading to judge by: the tolerance hold is all there is
        change = abs(reading.pressure_pa / previous.pressure_pa - 1.0)
        if change < PRESSURE_STEADY:
            return []
        if control.clock.now() - start >= PRESSURE_STEADY_MAX_S:
            return [f"pressure still changing {change:.1e} per {settle.poll_s:g} s after {PRESSURE_STEADY_MAX_S:g} s"]
        previous = reading


def wait_for_pressure(
    gauge: PressureGauge, target_pa: float, settle: Settle, control: Control, hold_s: float
) -> list[str]:
    """Wait until the gauge reads within tolerance of `target_pa` for `hold_s`; flags if it never does."""
    held = hold_in_band(
        lambda: (control.clock.now(), gauge.read_pressure_pa()),
        lambda reading: within(reading, target_pa, settle.pressure_tolerance),
        clock=control.clock,
        hold_s=hold_s,
        timeout_s=settle.pressure_timeout_s,
        poll_s=settle.poll_s,
        wait=control.wait,
    )
    if held.ok:
        return []
    return [
        f"pressure not settled: {held.reading.pressure_pa:.4g} Pa ({held.reading.status.value}) after "
        f"{held.elapsed_s:.0f} s (target {target_pa:.4g} Pa)"
    ]


def read_conditions(chamber: TemperatureChamber | None, gauge: PressureGauge | None, control: Control) -> Conditions:
    """One reading of every condition instrument; a gauge that is not ok is flagged, never taken as a value."""
    out = Conditions(time_s=control.clock.now())
    if chamber is not None:
        out.temperature_c = chamber.read_temperature_c()
    if gauge is not None:
        reading = gauge.read_pressure_pa()
        out.gauge_status = reading.status.value
        if reading.ok:
            out.pressure_pa = reading.pressure_pa
        else:
            out.flags.append(f"gauge {reading.status.value}")
    return out

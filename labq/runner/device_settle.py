"""Settling strategies beyond today's air hold: a fixed soak, and device-aware settling with a boosted set point.

`settle = "device"`, `boost = "plan"` (the default): every `poll_s` the set point is re-planned
(`SetpointPlanner`): of the plans "hold S for k polls, then the target" (S within ±`boost_max_c` and the
limits, k up to half the horizon), the one whose forecast settles every DUT's device soonest, the air
forecast by the air loop learned from the runner's own set points and readings (`labq.runner.air_loop`)
and each device by its learned lag. The first poll's set point of that plan is sent (moved at most at the
ramp rate); so the air ramps at the bench's limit to an overshoot and back, timed to land the devices on
the target (the time-optimal shape for a ramp-limited air and a first-order package), and each poll
corrects for what the forecast got wrong.

`boost = "proportional"`: every `poll_s` the chamber set point is driven ahead of the target by
`boost_gain` × (target − the device temperature predicted `boost_lead_s` ahead, the air held as it
is: a lead for the air loop's own lag), at most `boost_max_c` away, within the bench's
limits, and never faster than the bench's ramp rate; settled when every DUT's predicted device temperature
has stayed within `device_tolerance_c` for `device_hold_s` (the f0 drift check follows, as with "drift").
The prediction is the air history through each DUT's learned lag (`labq.runner.thermal_lag`).

`settle = "soak"`: wait for the air to reach the tolerance band, then `soak_s`, and measure.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from labq.limits import Limits
from labq.protocol import Settle
from labq.roles import TemperatureChamber
from labq.runner.air_loop import AirLoop, device_forecast
from labq.runner.control import Control
from labq.settling import hold_in_band

PLAN_STEP_S = 10.0  # the forecast's step
PLAN_HORIZON_S = 1800.0  # how far ahead a plan is judged
PLAN_LEVELS = 41  # boost levels across ±boost_max_c
PLAN_TOLERANCE = 0.6  # a plan must land the forecast within this share of the tolerance (the forecast errs)
RATE_MARGIN = 1.0  # settled: each device's forecast f0 drift at most this share of `drift_ppm_per_min` ...
STILL_AHEAD_S = 40.0  # ... and in the band, over this far ahead (the drift check's pair of ring-downs, ~35 s)


def bounded_setpoint(
    wanted_c: float, current_c: float, dt_s: float, limits: Limits | None, window: tuple[float, float] | None
) -> float:
    """`wanted_c` within the bench's (and the protocol's) limits, moved from `current_c` by at most the ramp
    rate over `dt_s`."""
    low, high = -math.inf, math.inf
    for lo_hi in ((limits.minimum, limits.maximum) if limits is not None else None, window):
        if lo_hi is not None:
            low, high = max(low, lo_hi[0]), min(high, lo_hi[1])
    value = min(max(wanted_c, low), high)
    rate = limits.max_rate_per_min if limits is not None else None
    if rate and math.isfinite(current_c):
        step = rate * dt_s / 60.0
        value = min(max(value, current_c - step), current_c + step)
    return value


def settle_device(
    chamber: TemperatureChamber,
    target_c: float,
    settle: Settle,
    control: Control,
    predict: Callable[[float], list[float]],
    *,
    limits: Limits | None = None,
    window: tuple[float, float] | None = None,
    planner: SetpointPlanner | None = None,
    still: Callable[[float], bool] | None = None,
) -> list[str]:
    """Drive the set point ahead until every predicted device temperature holds near `target_c`; flags if not.

    `predict(t)` gives each DUT's predicted device temperature at clock time `t`; `planner` (with
    `boost = "plan"`) the set point to send, else the proportional law. `still(t)`, if given, says whether
    every device will stay in the band and slower than `RATE_MARGIN` × `drift_ppm_per_min` over the next
    `STILL_AHEAD_S`: once the hold is done, the settle also waits for that (polled, not restarting the
    hold). So the f0 drift check that follows passes at its first pair of readings (a device crossing the
    band at speed fails it, and costs `drift_wait_s` and two more ring-downs). The chamber is left at the
    target itself (the boost removed) when this returns.
    """
    clock = control.clock
    setpoint = chamber.read_setpoint_c()
    begin = clock.now()
    in_band_since: float | None = None
    worst = math.nan
    while True:
        cycle = clock.now()
        air_c = chamber.read_temperature_c()  # recorded in the air history by the runner's chamber
        devices = [d for d in predict(cycle) if math.isfinite(d)]
        worst = max(devices, key=lambda d: abs(d - target_c)) if devices else target_c
        if abs(worst - target_c) <= settle.device_tolerance_c:
            in_band_since = cycle if in_band_since is None else in_band_since
            if cycle - in_band_since >= settle.device_hold_s and (still is None or still(cycle)):
                break
        else:
            in_band_since = None
        if cycle - begin >= settle.temperature_timeout_s:
            break
        if planner is not None and settle.boost == "plan":
            wanted = planner.setpoint_c(cycle, air_c, target_c, settle, limits, window)
        else:
            ahead = [d for d in predict(cycle + settle.boost_lead_s) if math.isfinite(d)]  # the air held as it is
            mean_error = sum(target_c - d for d in ahead) / len(ahead) if ahead else 0.0
            wanted = target_c + max(-settle.boost_max_c, min(settle.boost_max_c, settle.boost_gain * mean_error))
        new = bounded_setpoint(wanted, setpoint, settle.poll_s, limits, window)
        if abs(new - setpoint) > 1e-3:
            chamber.set_setpoint_c(new)  # the driver walks it at the ramp limit: at most one poll's time
            setpoint = new
        control.wait(settle.poll_s - (clock.now() - cycle))
    if setpoint != target_c:
        chamber.set_setpoint_c(target_c)
    if in_band_since is not None and clock.now() - in_band_since >= settle.device_hold_s:
        return []
    return [
        f"device temperature not settled: predicted {worst:.3f} °C after {clock.now() - begin:.0f} s "
        f"(target {target_c:g} °C)"
    ]


def still_ahead(
    loop: AirLoop, states: list[tuple[float, float, float]], time_s: float, target_c: float, settle: Settle
) -> bool:
    """Will every device stay within `device_tolerance_c` of `target_c`, its f0 slower than `RATE_MARGIN` ×
    `drift_ppm_per_min`, over the next `STILL_AHEAD_S` (the drift check's pair of ring-downs), the set
    point left at the target? `states`: per device (predicted temperature, lag τ, |d ln f0/dT| per K).

    The air is forecast from the air loop's own state, not the last reading: the bench's sensor reads
    0.1 °C (the Watlow F4's one decimal), and ±0.05 K of air is ±10 mK/min of a 300 s package's rate, more
    than the 16 mK/min that 0.5 ppm/min is at -31 ppm/K."""
    start_air = loop.state_c(time_s)
    if not math.isfinite(start_air):
        return True  # no air read yet: nothing to forecast with
    steps = max(1, round(STILL_AHEAD_S / PLAN_STEP_S))
    air = loop.forecast(time_s, math.nan, np.full((1, steps), target_c), PLAN_STEP_S)
    limit = RATE_MARGIN * settle.drift_ppm_per_min / 60e6  # relative f0 per second
    for device_c, tau_s, per_k in states:
        dev = device_forecast(device_c, tau_s, start_air, air, PLAN_STEP_S)[0]
        rate = np.abs(np.diff(dev, prepend=device_c)) / PLAN_STEP_S
        if np.any(np.abs(dev - target_c) > settle.device_tolerance_c) or np.any(rate * per_k > limit):
            return False
    return True


class SetpointPlanner:
    """The set point that settles every DUT's predicted device temperature soonest (see the module)."""

    def __init__(self, loop: AirLoop, devices: Callable[[float], list[tuple[float, float]]]) -> None:
        self.loop = loop
        self.devices = devices  # clock time -> [(predicted device temperature, lag τ)] per DUT

    def setpoint_c(
        self,
        time_s: float,
        air_c: float,
        target_c: float,
        settle: Settle,
        limits: Limits | None,
        window: tuple[float, float] | None,
    ) -> float:
        states = [(d, tau) for d, tau in self.devices(time_s) if math.isfinite(d) and tau > 0]
        if not states or not math.isfinite(air_c):
            return target_c
        levels = np.unique(
            [bounded_setpoint(target_c + b, math.nan, 0.0, limits, window) for b in
             np.linspace(-settle.boost_max_c, settle.boost_max_c, PLAN_LEVELS)]
        )  # fmt: skip
        steps = int(PLAN_HORIZON_S / PLAN_STEP_S)
        holds = np.arange(1, steps // 2)
        plans = np.full((1 + levels.size * holds.size, steps), target_c)
        first = np.full(plans.shape[0], target_c)
        row = 1
        for level in levels:
            for k in holds:
                plans[row, :k] = level
                first[row] = level
                row += 1
        air = self.loop.forecast(time_s, air_c, plans, PLAN_STEP_S)
        band = PLAN_TOLERANCE * settle.device_tolerance_c
        score = np.zeros(plans.shape[0])
        for device_c, tau_s in states:
            dev = device_forecast(device_c, tau_s, air_c, air, PLAN_STEP_S)
            error = np.abs(dev - target_c)
            bad = error > band
            last_bad = np.where(bad.any(axis=1), steps - np.argmax(bad[:, ::-1], axis=1), 0)
            never = bad[:, -1]  # not settled within the horizon: ranked behind, by how far off it ends
            late = np.where(never, steps + error[:, -1] / band, last_bad)
            score = np.maximum(score, late)
        score = score + 1e-3 * np.abs(first - target_c) / max(settle.boost_max_c, 1e-9)  # ties: less boost
        return float(first[int(np.argmin(score))])


def soak(chamber: TemperatureChamber, target_c: float, settle: Settle, control: Control) -> list[str]:
    """Wait for the air to enter the tolerance band, then `soak_s` (the careful engineer's fixed soak)."""
    held = hold_in_band(
        lambda: (control.clock.now(), chamber.read_temperature_c()),
        lambda reading: abs(reading - target_c) <= settle.temperature_tolerance_c,
        clock=control.clock,
        hold_s=0.0,
        timeout_s=settle.temperature_timeout_s,
        poll_s=settle.poll_s,
        wait=control.wait,
    )
    _wait_polling(chamber, settle.soak_s, settle.poll_s, control)
    if held.ok:
        return []
    return [f"temperature not reached: {held.reading:.3f} °C after {held.elapsed_s:.0f} s (target {target_c:g} °C)"]


def _wait_polling(chamber: TemperatureChamber, seconds: float, poll_s: float, control: Control) -> None:
    """Wait, reading the chamber every `poll_s` (so the air history stays complete)."""
    end = control.clock.now() + seconds
    while (left := end - control.clock.now()) > 0:
        control.wait(min(poll_s, left))
        chamber.read_temperature_c()

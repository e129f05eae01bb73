"""Settling strategies beyond today's air hold: a fixed soak, and device-aware settling with a boosted set point.

`settle = "device"`: every `poll_s` the chamber set point is driven ahead of the target by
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

from labq.limits import Limits
from labq.protocol import Settle
from labq.roles import TemperatureChamber
from labq.runner.control import Control
from labq.settling import hold_in_band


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
) -> list[str]:
    """Drive the set point ahead until every predicted device temperature holds near `target_c`; flags if not.

    `predict(t)` gives each DUT's predicted device temperature at clock time `t`. The chamber is left at
    the target itself (the boost removed) when this returns.
    """
    clock = control.clock
    setpoint = chamber.read_setpoint_c()
    begin = clock.now()
    in_band_since: float | None = None
    worst = math.nan
    while True:
        cycle = clock.now()
        chamber.read_temperature_c()  # recorded in the air history by the runner's chamber
        devices = [d for d in predict(cycle) if math.isfinite(d)]
        worst = max(devices, key=lambda d: abs(d - target_c)) if devices else target_c
        if abs(worst - target_c) <= settle.device_tolerance_c:
            in_band_since = cycle if in_band_since is None else in_band_since
            if cycle - in_band_since >= settle.device_hold_s:
                break
        else:
            in_band_since = None
        if cycle - begin >= settle.temperature_timeout_s:
            break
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

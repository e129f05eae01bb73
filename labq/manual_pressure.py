"""A `PressureController` for a bench whose leak valve is turned by hand: it asks the operator, then waits
on the gauge until the pressure is within tolerance and has stayed there, on the clock, for a bounded time.

    controller = ManualPressureController(gauge, clock, prompt=print, tolerance_fraction=0.05, stable_s=60)
    controller.set_target_pa(10.0)    # "Set the leak valve for 10 Pa ..." then returns once settled

`prompt` is any callable taking the message (print, a GUI dialog, a test's simulated operator); it is
called again every `reprompt_s` while the pressure is off target, with the present reading. After
`timeout_s` without settling, `InstrumentTimeout` names the target and the last reading. A gauge that
keeps reporting a sensor error raises `InstrumentAlarm` rather than waiting out the timeout.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from labq.clock import Clock
from labq.errors import InstrumentAlarm, InstrumentTimeout, LimitError
from labq.limits import Limits
from labq.roles import GaugeReading, GaugeStatus, PressureGauge
from labq.settling import hold_in_band


class ManualPressureController:
    """The operator is the actuator, the gauge the judge."""

    fault_count = 0  # no link of its own, so no retried fault (the gauge's are counted by the gauge)

    def __init__(
        self,
        gauge: PressureGauge,
        clock: Clock,
        *,
        prompt: Callable[[str], object] = print,
        name: str = "manual pressure",
        limits: Mapping[str, Limits] | None = None,
        tolerance_fraction: float = 0.05,
        tolerance_pa: float = 0.0,
        stable_s: float = 60.0,
        poll_s: float = 5.0,
        timeout_s: float = 1800.0,
        reprompt_s: float = 300.0,
        error_polls: int = 3,
    ) -> None:
        if not (tolerance_fraction >= 0 and tolerance_pa >= 0 and tolerance_fraction + tolerance_pa > 0):
            raise ValueError("a tolerance (fraction or pa) must be positive")
        if not (poll_s > 0 and stable_s >= 0 and timeout_s > 0 and reprompt_s > 0 and error_polls >= 1):
            raise ValueError("poll_s, timeout_s and reprompt_s must be positive, stable_s >= 0")
        self.gauge, self.clock, self.prompt, self.name = gauge, clock, prompt, name
        self.limits = dict(limits or {})
        self.tolerance_fraction, self.tolerance_pa = tolerance_fraction, tolerance_pa
        self.stable_s, self.poll_s, self.timeout_s, self.reprompt_s = stable_s, poll_s, timeout_s, reprompt_s
        self.error_polls = error_polls
        self.target_pa: float | None = None
        self.last: GaugeReading | None = None

    def tolerance_at(self, target_pa: float) -> float:
        """The allowed |reading - target|, Pa."""
        return max(self.tolerance_fraction * target_pa, self.tolerance_pa)

    def within(self, reading: GaugeReading, target_pa: float) -> bool:
        return reading.ok and abs(reading.pressure_pa - target_pa) <= self.tolerance_at(target_pa)

    def set_target_pa(self, pressure_pa: float) -> None:
        """Ask for `pressure_pa`, then return once the gauge has held it for `stable_s`."""
        if isinstance(pressure_pa, bool) or not isinstance(pressure_pa, int | float) or not pressure_pa > 0:
            raise LimitError(f"{self.name}: target {pressure_pa!r} must be a positive pressure in Pa")
        if "pressure_pa" in self.limits:
            self.limits["pressure_pa"].check(pressure_pa, self.name)
        target = float(pressure_pa)
        self.target_pa = target
        start, last_prompt, errors = self.clock.now(), None, 0

        def poll() -> tuple[float, GaugeReading]:
            reading = self._read()
            return self.clock.now(), reading

        def on_miss(now: float, reading: GaugeReading, inside: bool) -> None:
            nonlocal last_prompt, errors
            if last_prompt is None or (not inside and now - last_prompt >= self.reprompt_s):
                self.prompt(self._message(target, reading, first=last_prompt is None))
                last_prompt = start if last_prompt is None else now
            errors = errors + 1 if reading.status is GaugeStatus.ERROR else 0
            if errors >= self.error_polls:
                raise InstrumentAlarm(
                    self.name,
                    f"gauge {getattr(self.gauge, 'name', '')!s} reports a sensor "
                    f"error ({errors} readings in a row) while waiting for {target:g} Pa",
                )

        held = hold_in_band(
            poll,
            lambda reading: self.within(reading, target),
            clock=self.clock,
            hold_s=self.stable_s,
            timeout_s=self.timeout_s,
            poll_s=self.poll_s,
            wait=self.clock.sleep,
            on_miss=on_miss,
        )
        if not held.ok:
            raise InstrumentTimeout(
                self.name,
                f"pressure did not settle at {target:g} Pa "
                f"± {self.tolerance_at(target):.3g} Pa within {self.timeout_s:g} s "
                f"(last reading {_describe(held.reading)})",
            )

    def _read(self) -> GaugeReading:
        self.last = self.gauge.read_pressure_pa()
        return self.last

    def _message(self, target: float, reading: GaugeReading, *, first: bool) -> str:
        lead = "Set the leak valve for" if first else "Still waiting: adjust the leak valve for"
        return (
            f"{self.name}: {lead} {target:.4g} Pa (± {self.tolerance_at(target):.3g} Pa); the gauge reads "
            f"{_describe(reading)}. Waiting until it holds for {self.stable_s:g} s."
        )

    # --- Instrument ---------------------------------------------------------------------------------
    def identify(self) -> str:
        return f"manual (operator), judged by {getattr(self.gauge, 'name', 'the gauge')}"

    def snapshot(self) -> dict[str, Any]:
        return {
            "driver": "manual_pressure",
            "name": self.name,
            "idn": self.identify(),
            "target_pa": self.target_pa,
            "tolerance_fraction": self.tolerance_fraction,
            "tolerance_pa": self.tolerance_pa,
            "stable_s": self.stable_s,
            "poll_s": self.poll_s,
            "timeout_s": self.timeout_s,
        }

    def safe_state(self) -> None:
        """Nothing to do: the operator's valve stays where it is."""

    def close(self) -> None:
        """The gauge belongs to the bench, which closes it."""


def _describe(reading: GaugeReading) -> str:
    if math.isnan(reading.pressure_pa):
        return f"nothing ({reading.status})"
    return f"{reading.pressure_pa:.4g} Pa ({reading.status})"

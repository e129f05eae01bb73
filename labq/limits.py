"""Setpoint limits from the bench file: a request outside them is refused before anything is written."""

from __future__ import annotations

import math
from dataclasses import dataclass

from labq.errors import LimitError


@dataclass(frozen=True)
class Limits:
    """An allowed closed range for one quantity, with its unit in `name` (e.g. `temperature_c`)."""

    name: str
    minimum: float
    maximum: float
    max_rate_per_min: float | None = None  # ramp-rate limit in units per minute, None if unlimited

    def check(self, value: float, instrument: str = "") -> float:
        """Return `value` if allowed, else raise `LimitError` (NaN is never allowed)."""
        who = f"{instrument}: " if instrument else ""
        if not isinstance(value, int | float) or math.isnan(value):
            raise LimitError(f"{who}{self.name} {value!r} is not a number")
        if not self.minimum <= value <= self.maximum:
            raise LimitError(f"{who}{self.name} {value:g} is outside the limits [{self.minimum:g}, {self.maximum:g}]")
        return float(value)

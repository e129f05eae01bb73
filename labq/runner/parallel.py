"""Measuring the DUTs of one temperature at once (`[measure] parallel`): which points go together, and
the shared instruments' exchanges kept whole.

Each point of a group runs as its own task on the clock (`labq.clock.run_concurrently`): the tasks'
waits (excitation, record, sweep steps) overlap, and only one task talks to an instrument at a time. A
task's own probe is its alone; the chamber and the gauge are shared, so each call on them runs as one
`atomic` section (a task's exchange is never cut into by another's, which would mix their replies).
"""

from __future__ import annotations

import contextlib
import math
from typing import Any

from labq.protocol import PlannedPoint
from labq.runner.tracking import Wiring


def parallel_groups(points: list[PlannedPoint], wiring: dict[str, Wiring]) -> list[list[PlannedPoint]]:
    """The plan cut into runs of consecutive points that can be measured at once: the same temperature
    and pressure setpoints, each on a probe no other point of the run uses (a DUT on a shared probe, a
    second mode or repeat of one DUT, starts a new run: it waits its turn)."""
    groups: list[list[PlannedPoint]] = []
    for point in points:
        last = groups[-1] if groups else None
        same = last is not None and _same_conditions(last[0], point)
        if last is not None and same and wiring[point.dut].probe not in {wiring[p.dut].probe for p in last}:
            last.append(point)
        else:
            groups.append([point])
    return groups


def _same_conditions(a: PlannedPoint, b: PlannedPoint) -> bool:
    def same(x: float, y: float) -> bool:
        return (math.isnan(x) and math.isnan(y)) or x == y

    return same(a.temperature_c_set, b.temperature_c_set) and same(a.pressure_pa_set, b.pressure_pa_set)


class Exclusive:
    """An instrument shared by concurrent tasks: every method call is one `clock.atomic()` section."""

    def __init__(self, instrument: Any, clock: Any) -> None:
        self._instrument = instrument
        self._atomic = getattr(clock, "atomic", contextlib.nullcontext)

    def __getattr__(self, name: str) -> Any:
        value = getattr(self._instrument, name)
        if not callable(value):
            return value

        def call(*args: Any, **kwargs: Any) -> Any:
            with self._atomic():
                return value(*args, **kwargs)

        return call

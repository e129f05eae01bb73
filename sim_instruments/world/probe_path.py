"""Lazy probes: the world's recent path, and each probe advanced along it only when it is looked at.

Given the chamber's and the vacuum's trajectory, each probe's state is independent of every other
probe's, so the lab steps only chamber and vacuum and records, per exact step, its end and the device
temperature and pressure at its start and end (`WorldPath`). A probe is brought to the lab's time
(`catch_up`) when an emulator reads it or changes its drive or filter: it replays the recorded steps
exactly as an eager lab would have stepped it (same steps, same parameters, its own random stream), so
with `forget_memories = inf` the result is bit-identical to stepping every probe at every world step.

What a probe has not looked at for many of its memory times τ_mem it has forgotten: the part of the
path older than `forget_memories`·τ_mem is crossed in one exact step with the parameters at its end,
and only the rest is replayed. The state's dependence on what came before that step is a factor
≤ e^{−forget_memories} (e^{−30} ≈ 1e-13: the eager lab's own rounding over ~1e3 steps, 7 orders below
the readout noise of the largest signal) for the envelope and filter; its noise is the exact noise of
the jump (a fresh realisation of the same statistics). The analyser's
integrator does not forget, but it is read only as a difference within a sweep, while its probe is
being sampled and so replayed step by step (docs/simulation.md#lazy-probes).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from typing import TYPE_CHECKING

from labq.sim_instruments.world.step_rule import remembered_lag

if TYPE_CHECKING:
    from labq.sim_instruments.world.resonator import Probe

FORGET_MEMORIES = 30.0  # a probe unread for longer than this many memory times jumps the older part
PRUNE_AT = 8192  # entries kept before the path drops what no probe needs any more


class WorldPath:
    """Per exact world step: its end time, and (device temperature °C, chamber pressure Pa) at its
    start and at its end. Entry 0 is a zero-length step at the lab's start (or the oldest kept)."""

    __slots__ = ("c0", "c1", "p0", "p1", "t")

    def __init__(self, t: float, temperature_c: float, pressure_pa: float) -> None:
        self.t = [t]
        self.c0, self.c1 = [temperature_c], [temperature_c]
        self.p0, self.p1 = [pressure_pa], [pressure_pa]

    def append(self, t_end: float, c0: float, p0: float, c1: float, p1: float) -> None:
        self.t.append(t_end)
        self.c0.append(c0)
        self.p0.append(p0)
        self.c1.append(c1)
        self.p1.append(p1)

    def prune(self, keep_from_s: float) -> None:
        """Drop the entries before the last one at or before `keep_from_s` (it stays as entry 0)."""
        i = bisect_right(self.t, keep_from_s) - 1
        if i > 0:
            for seq in (self.t, self.c0, self.c1, self.p0, self.p1):
                del seq[:i]


def forget_window_s(probe: Probe, forget_memories: float) -> float:
    """How far back from now a probe's state still depends on the path (inf: all of it)."""
    if not math.isfinite(forget_memories):
        return math.inf
    return forget_memories * max(probe.memory_s(), probe.rule_memory_s())


def catch_up(probe: Probe, path: WorldPath, forget_memories: float = FORGET_MEMORIES) -> None:
    """Advance `probe` exactly along `path` to its last entry (the lab's time)."""
    times = path.t
    t_now = times[-1]
    if probe.t >= t_now:
        return
    i = bisect_right(times, probe.t)  # the first step ending after the probe's time
    j = -1
    if i < len(times) - 1:  # more than one step behind: has it forgotten the older part?
        window = forget_window_s(probe, forget_memories)
        j = bisect_right(times, t_now - window) - 1 if math.isfinite(window) else -1
    if i == 0:  # the probe is older than the kept path: it jumps to the path's start
        j = max(j, 0)
    if j >= i:  # cross the forgotten part in one exact step, with the parameters at its end
        _advance(probe, times[j], path.c1[j], path.p1[j], path.c1[j])
        i = j + 1
    for m in range(i, len(times)):
        end = times[m]
        h = end - probe.t
        c0, c1, p0, p1 = path.c0[m], path.c1[m], path.p0[m], path.p1[m]
        if probe.dut is None or h <= 0.0:
            _advance(probe, end, c1, p1, c1)
            continue
        back = remembered_lag(h, probe.memory_s()) / h
        _advance(probe, end, c1 - (c1 - c0) * back, p1 - (p1 - p0) * back, c1)


def _advance(probe: Probe, end: float, param_c: float, param_pa: float, temperature_c: float) -> None:
    """One exact step of `probe` to `end`, its DUT's parameters at (`param_c`, `param_pa`); the
    thermomechanical noise at the device temperature `temperature_c` at the step's end."""
    dut = probe.dut
    if dut is None:
        probe.advance(end, temperature_c, 0)
        return
    dut.update(param_c, param_pa)
    probe.advance(end, temperature_c, dut.version)

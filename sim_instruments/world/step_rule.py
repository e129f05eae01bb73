"""The world's step rule: how long one exact step may be while the DUTs' f0 and Q drift
(docs/simulation.md#the-step-rule), and at which instant of a step a probe's parameters are taken.

The rule reads the chamber's and the vacuum's rate bounds and each DUT's sensitivities and memory as
`SimDut.step_rates` caches them (refreshed past 1 K or 20 % of pressure), never a probe's lazily
advanced state: the world's step pattern, and so every random draw of chamber and vacuum, is the same
however often the probes are looked at.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from labq.sim_instruments.world.chamber import Chamber
    from labq.sim_instruments.world.resonator import Probe
    from labq.sim_instruments.world.vacuum import Vacuum

MAX_STEP_S = math.inf  # an upper bound on a step (bench `[simulation] max_step_s`); the rule sets it
F0_TOLERANCE_LINEWIDTHS = 0.1  # f0 may move this fraction of its linewidth within a step (or memory)
MIN_STEP_S = 1e-6  # the rule's floor
Q_TOLERANCE = 1e-2  # ... and Q this fraction of itself


def step_limit_s(probes: Iterable[Probe], chamber: Chamber, vacuum: Vacuum, sampling: bool) -> float:
    """The longest step from now within which no probe's DUT parameters move by more than their
    tolerance, in the part of the past the probe remembers."""
    limit = math.inf
    rate_t = rate_p = None
    for probe in probes:
        dut = probe.dut
        if dut is None or not dut.modes:
            continue
        if rate_t is None:
            rate_t = chamber.temperature_rate_bound_k_per_s()
            rate_p = vacuum.log_rate_bound_per_s()
        f0_lw_per_k, lnq_per_k, lnq_per_lnp = dut.step_rates(chamber.peek()[1], vacuum._p)
        # Fractions of each tolerance used per second; the Q fractions add (both move Q).
        used = max(
            rate_t * f0_lw_per_k / F0_TOLERANCE_LINEWIDTHS,
            (rate_t * lnq_per_k + rate_p * lnq_per_lnp) / Q_TOLERANCE,
        )
        if used <= 0.0:
            continue
        memory = math.inf if (probe.integrator and sampling) else probe.rule_memory_s()
        if used * memory <= 1.0:
            continue  # a quiet world: whatever the step, the remembered drift is within tolerance
        limit = min(limit, 1.0 / used)
    return limit


def remembered_lag(h_s: float, memory_s: float) -> float:
    """How far before a step's end lie the parameters a probe's state remembers, for a linear drift:
    the mean age under the kernel e^{−age/τ} cut at the step's length, τ − h/(e^{h/τ} − 1); h/2 (the
    midpoint) for a short step, τ for a long one."""
    if memory_s <= 0.0 or h_s <= 0.0:
        return 0.5 * max(h_s, 0.0)
    x = h_s / memory_s
    if x < 1e-6:
        return 0.5 * h_s
    if x > 700.0:
        return memory_s
    return memory_s - h_s / math.expm1(x)

"""Device-aware settling (issue 17, mode c): a device still moving is not settled, the drift check's
retry waits only as long as the lag model says, and the drift check's pair of ring-downs is pooled."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labq.clock import VirtualClock
from labq.protocol import Settle
from labq.results import FitResult
from labq.runner.air_loop import AirLoop
from labq.runner.campaign import pooled_ringdowns
from labq.runner.control import Control
from labq.runner.device_settle import SetpointPlanner, settle_device, still_ahead
from labq.runner.measurement import Measurement


def ringdown(q: float, q_sigma: float, f0_hz: float = 4000.0, flags: tuple[str, ...] = ()) -> Measurement:
    fit = FitResult("ringdown", f0_hz, 1e-4, q, q_sigma, 1.0, 100, flags, {"tau_s": 3.0})
    return Measurement("ringdown", fits=[fit])


def test_two_still_ringdowns_are_pooled_by_their_weights():
    first, second = ringdown(40000.0, 40.0, 4000.001), ringdown(40050.0, 80.0)  # within their σ
    pooled = pooled_ringdowns(first, second).primary
    w1, w2 = 1 / 40.0**2, 1 / 80.0**2
    assert pooled.q == pytest.approx((w1 * 40000.0 + w2 * 40050.0) / (w1 + w2))
    assert pooled.q_sigma == pytest.approx((w1 + w2) ** -0.5)
    assert pooled.f0_hz == 4000.0 and pooled.n == 200  # f0 is the latest ring-down's
    assert list(pooled.extra["pooled_q"]) == [40000.0, 40050.0]
    assert pooled.extra["tau_s"] == 3.0  # the latest fit's other values are kept


def test_two_ringdowns_that_disagree_widen_the_pooled_sigma():
    """3σ apart: the pooled σ is the mean's scaled by the Birge ratio (3), not σ/√2."""
    first, second = ringdown(40000.0, 40.0), ringdown(40000.0 + 3 * math.hypot(40.0, 40.0), 40.0)
    pooled = pooled_ringdowns(first, second).primary
    assert pooled.q_sigma == pytest.approx(3.0 * 40.0 / math.sqrt(2.0))


@pytest.mark.parametrize(
    "first, second",
    [
        (ringdown(40000.0, 40.0, flags=("poor_fit",)), ringdown(40100.0, 40.0)),
        (ringdown(40000.0, 40.0), ringdown(40100.0, math.nan)),
        (Measurement("sweep", fits=ringdown(40000.0, 40.0).fits), ringdown(40100.0, 40.0)),
        (Measurement("ringdown"), ringdown(40100.0, 40.0)),
    ],
)
def test_anything_but_two_good_ringdown_fits_is_not_pooled(first, second):
    assert pooled_ringdowns(first, second) is second


class StillAir:
    """A chamber at the target whose air reads the target; the set point is recorded."""

    def __init__(self, target_c: float) -> None:
        self.target_c, self.setpoints = target_c, []

    def read_setpoint_c(self) -> float:
        return self.target_c

    def read_temperature_c(self) -> float:
        return self.target_c

    def set_setpoint_c(self, value: float) -> None:
        self.setpoints.append(value)


def test_a_device_in_the_band_but_still_moving_is_not_settled():
    """In the band from the start, but the forecast says it stays still only from 300 s on: settled then,
    not when the 60 s hold is done."""
    clock = VirtualClock()
    control = Control(clock)
    settle = Settle(drift_ppm_per_min=0.5, device_tolerance_c=0.05, device_hold_s=60.0, poll_s=10.0)

    flags = settle_device(StillAir(20.0), 20.0, settle, control, lambda t: [20.01], still=lambda t: t >= 300.0)
    assert flags == []
    assert clock.now() == pytest.approx(300.0, abs=settle.poll_s)
    clock2 = VirtualClock()  # without the drift, the hold alone
    settle_device(StillAir(20.0), 20.0, settle, Control(clock2), lambda t: [20.01])
    assert clock2.now() == pytest.approx(60.0, abs=settle.poll_s)


class SimChamber:
    """The simulated world's chamber (air loop, fluctuation, 300 s package) on a virtual clock, read and
    set to 0.1 °C as through the sim bench's Watlow F4."""

    def __init__(self, clock: VirtualClock, seed: int, initial_c: float = 22.0) -> None:
        from labq.sim_instruments.world.chamber import Chamber, ChamberParameters

        self.clock = clock
        self.world = Chamber(ChamberParameters(initial_c=initial_c), np.random.default_rng(seed))

    def _sync(self) -> None:
        if self.clock.now() > self.world.t:
            self.world.advance(self.clock.now())

    def read_setpoint_c(self) -> float:
        return self.world.setpoint_c

    def read_temperature_c(self) -> float:
        self._sync()
        return round(self.world.air_temperature_c(), 1)  # the Watlow F4's one decimal (register 606)

    def set_setpoint_c(self, value: float) -> None:
        self._sync()
        self.world.set_setpoint_c(round(value, 1))

    def device_rate_c_per_min(self) -> float:
        self._sync()
        before = self.world.device_temperature_c()
        self.world.advance(self.clock.now() + 15.0)  # over one ring-down
        return (self.world.device_temperature_c() - before) / 0.25


@pytest.mark.parametrize("seed", [1])
def test_a_planned_step_lands_the_device_still_enough_for_the_drift_check(seed):
    """22 -> 32 °C through the simulated chamber with the learned air loop and a 300 s lag: when the
    device settle ends, the true device is in the band and moves slower than the drift limit
    (0.5 ppm/min at -31 ppm/K: 16 mK/min), so the f0 drift check passes at its first pair. (A guard: this
    single step landed still enough before the look-ahead too; in the campaign it did not, 4-6 times in
    10 steps, see docs/campaigns.md.)"""
    from labq.runner.thermal_lag import AirHistory, LagModel, RecordingChamber

    clock = VirtualClock()
    control = Control(clock)
    settle = Settle(drift_ppm_per_min=0.5, device_tolerance_c=0.05, device_hold_s=60.0, poll_s=10.0)
    air, loop = AirHistory(), AirLoop(3.0 / 60.0)
    sim = SimChamber(clock, seed)
    chamber = RecordingChamber(sim, air, clock.now, loop)
    lag = LagModel(air, lambda t: 4000.0 * (1.0 - 31e-6 * (np.asarray(t) - 20.0)), prior_s=300.0)
    chamber.read_temperature_c()

    def still(t: float) -> bool:
        return still_ahead(loop, [(lag.predict_c(t), lag.tau_s, 31e-6)], t, 32.0, settle)

    planner = SetpointPlanner(loop, lambda t: [(lag.predict_c(t), lag.tau_s)])
    flags = settle_device(chamber, 32.0, settle, control, lambda t: [lag.predict_c(t)], planner=planner, still=still)
    assert flags == []
    assert abs(sim.world.device_temperature_c() - 32.0) <= settle.device_tolerance_c + 0.03
    limit_c_per_min = settle.drift_ppm_per_min / 31.0
    assert abs(sim.device_rate_c_per_min()) < limit_c_per_min, clock.now()

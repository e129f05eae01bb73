"""The lag model's look-ahead (labq/runner/thermal_lag.py): the air extrapolated at its last readings'
slope past the last reading, for the device's rate a few seconds later (a ramp's ring-down record)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labq.runner.thermal_lag import TAU_GRID_S, AirHistory, LagModel

RATE_C_PER_S = 0.8 / 60.0  # the shipped ramp: 0.8 °C/min
LAG_S = float(TAU_GRID_S[np.argmin(np.abs(np.log(TAU_GRID_S / 300.0)))])  # a lag on the model's grid


def exact_device_c(time_s: float) -> float:
    """A package at rest at 0 °C when the air starts ramping at t = 0: T_d = r·(t − τ(1 − e^{−t/τ}))."""
    return RATE_C_PER_S * (time_s - LAG_S * (1.0 - math.exp(-time_s / LAG_S)))


def exact_rate_c_per_s(time_s: float) -> float:
    return RATE_C_PER_S * (1.0 - math.exp(-time_s / LAG_S))


def ramp_history(last_s: float) -> AirHistory:
    air = AirHistory()
    air.add(-600.0, 0.0)
    for t in np.arange(0.0, last_s + 1e-9, 20.0):  # a reading every 20 s while the air ramps
        air.add(float(t), RATE_C_PER_S * float(t))
    return air


@pytest.mark.parametrize("last_s", [100.0, 2000.0])  # where the ramp starts (the rate growing) and later
def test_the_rate_ahead_extrapolates_the_air_the_held_rate_lags(last_s):
    air = ramp_history(last_s)
    lag = LagModel(air, lambda temp: 4000.0 * (1 - 31e-6 * (np.asarray(temp) - 20.0)), prior_s=LAG_S)
    at = last_s + 18.0  # a ring-down record's middle, 18 s after the chamber was read
    ahead = lag.rate_ahead_c_per_s(at, horizon_s=60.0)
    held = lag.rate_c_per_s(at)
    truth = exact_rate_c_per_s(at)
    assert ahead == pytest.approx(truth, rel=1e-6)
    assert held < truth * (1 - 0.04)  # the air held at its last reading: the rate ~18 s/300 s low
    device, air_c = air.device_ahead_c(at, 60.0)
    assert air_c == pytest.approx(RATE_C_PER_S * at)
    assert device[lag._tau_index()] == pytest.approx(exact_device_c(at), abs=1e-6)
    assert np.array_equal(air.device_c(at), lag.air.device_c(at))  # device_c itself still holds the air


def test_the_look_ahead_holds_the_air_past_its_horizon_and_changes_nothing_within_the_readings():
    air = ramp_history(400.0)
    within = 390.0
    device, air_c = air.device_ahead_c(within, 60.0)
    assert np.array_equal(device, air.device_c(within))
    assert air_c == pytest.approx(RATE_C_PER_S * within)
    far, air_far = air.device_ahead_c(400.0 + 500.0, 60.0)
    assert air_far == pytest.approx(RATE_C_PER_S * 460.0)  # extrapolated 60 s, then held
    assert np.all(far <= air_far + 1e-9)
    assert air.air_slope_c_per_s() == pytest.approx(RATE_C_PER_S)
    assert AirHistory().air_slope_c_per_s() == 0.0

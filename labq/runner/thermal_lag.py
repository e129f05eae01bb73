"""The package's thermal lag, learned online: the chamber sensor's history through a first-order lag,
checked against each resonator's own f0 (the resonator is its own thermometer).

    air = AirHistory(); air.add(t, chamber.read_temperature_c())     # every chamber reading
    lag = LagModel(air, f0_of_t, prior_s=600.0)                      # one per DUT and mode
    lag.predict_c(clock.now())                                       # the device temperature now
    lag.rate_ahead_c_per_s(t, horizon_s=60.0)                        # its rate, the air extrapolated
    lag.observe(t, f0_hz, f0_sigma_hz); lag.infer_c(f0_hz, f0_sigma_hz)  # -> (T, σ_T)

The device follows the air as dT_d/dt = (T_air - T_d)/τ (a package behind the air; docs/campaigns.md).
The air is known only at its readings: between two it is taken as linear, after the last as constant.
τ is chosen on a log grid (`TAU_GRID_S`) by the least-squares misfit of the observed f0 against the
model's f0(T) at the predicted device temperature, with a log-normal prior around `prior_s`; for each τ
the device's own f0 is fitted as the model's times (1 + c0 + c1·(T - T_ref)): c0 its fabrication offset
(flat prior), c1 a correction of the model's temperature coefficient (prior σ `SLOPE_PRIOR_PER_K`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

TAU_GRID_S = np.geomspace(20.0, 4000.0, 48)  # candidate lags: a bare die in air to a massive fixture
TAU_PRIOR_WIDTH = math.log(3.0)  # the prior on ln τ: a factor 3 either way is one σ
SLOPE_PRIOR_PER_K = 0.5e-6  # the model's df/f per K may be off by ~0.5 ppm/K (of ~-31 ppm/K: 1.6 %)
OFFSET_PRIOR = 1e-2  # a fabrication offset of f0 up to ~1 % (flat in practice)
AIR_NOISE_K = 0.02  # what the chamber sensor's sampling cannot follow (its slow fluctuation)
SLOPE_WINDOW_S = 150.0  # the air's slope, for a look-ahead, from its readings over this long (a chamber reads in
# 0.05 °C steps: over 30 s that is 12 % of a 0.8 °C/min slope)
REFERENCE_C = 20.0


class AirHistory:
    """The chamber sensor's readings, and the device temperature each candidate lag predicts from them.

    The device state for every τ of `TAU_GRID_S` is kept at every reading (one exact step per reading,
    for air linear between readings), so a prediction at any time costs one more step.
    """

    def __init__(self) -> None:
        self.times_s: list[float] = []
        self.air_c: list[float] = []
        self._device: list[np.ndarray] = []  # per reading: the device temperature for each τ

    def __len__(self) -> int:
        return len(self.times_s)

    def add(self, time_s: float, air_c: float) -> None:
        """One chamber reading (non-finite readings and readings back in time are ignored)."""
        if not (math.isfinite(time_s) and math.isfinite(air_c)):
            return
        if self.times_s and time_s <= self.times_s[-1]:
            if time_s == self.times_s[-1]:
                self.air_c[-1] = air_c
            return
        if not self.times_s:
            self._device.append(np.full(TAU_GRID_S.shape, air_c))  # at rest with the air at the first reading
        else:
            self._device.append(_step(self._device[-1], self.air_c[-1], air_c, time_s - self.times_s[-1]))
        self.times_s.append(time_s)
        self.air_c.append(air_c)

    def device_c(self, time_s: float) -> np.ndarray:
        """The predicted device temperature at `time_s` for every τ of the grid (NaN before any reading)."""
        if not self.times_s:
            return np.full(TAU_GRID_S.shape, math.nan)
        k = int(np.searchsorted(self.times_s, time_s, side="right")) - 1
        if k < 0:
            return np.full(TAU_GRID_S.shape, self.air_c[0])
        if k == len(self.times_s) - 1:  # after the last reading: the air held at its last value
            return _step(self._device[k], self.air_c[k], self.air_c[k], time_s - self.times_s[k])
        h = self.times_s[k + 1] - self.times_s[k]
        frac = (time_s - self.times_s[k]) / h
        air_then = self.air_c[k] + frac * (self.air_c[k + 1] - self.air_c[k])
        return _step(self._device[k], self.air_c[k], air_then, time_s - self.times_s[k])

    def air_slope_c_per_s(self, window_s: float = SLOPE_WINDOW_S) -> float:
        """The air's slope over its last readings: a least-squares line through those of the last
        `window_s` (at least the last two), 0 with fewer than two readings."""
        if len(self.times_s) < 2:
            return 0.0
        start = min(int(np.searchsorted(self.times_s, self.times_s[-1] - window_s, side="left")), len(self.times_s) - 2)
        t = np.asarray(self.times_s[start:]) - self.times_s[-1]
        a = np.asarray(self.air_c[start:])
        return float(np.polyfit(t, a, 1)[0])

    def device_ahead_c(self, time_s: float, horizon_s: float) -> tuple[np.ndarray, float]:
        """(the device temperature for every τ, the air) at `time_s`, the air after its last reading not
        held but extrapolated at its last readings' slope for up to `horizon_s` (then held).

        `device_c` holds the air at its last reading: asked a few seconds later while the air ramps, it
        lags the air by those seconds and under-predicts the device's rate by their share of τ (a ramp's
        ring-down, read ~15 s after the chamber: ~5 % at a 300 s lag). Within the readings, as `device_c`."""
        if not self.times_s or time_s <= self.times_s[-1] or horizon_s <= 0:
            device = self.device_c(time_s)
            if not self.times_s:
                return device, math.nan
            return device, self._air_at(time_s)
        last_s, last_c = self.times_s[-1], self.air_c[-1]
        ahead = min(time_s - last_s, horizon_s)
        air_end = last_c + self.air_slope_c_per_s() * ahead
        device = _step(self._device[-1], last_c, air_end, ahead)
        return _step(device, air_end, air_end, time_s - last_s - ahead), air_end

    def _air_at(self, time_s: float) -> float:
        """The air at `time_s`: linear between readings, held outside them."""
        return float(np.interp(time_s, self.times_s, self.air_c))


def _step(device: np.ndarray, air0: float, air1: float, h: float) -> np.ndarray:
    """Exact first-order step over `h` for every τ, the air linear from `air0` to `air1`."""
    if h <= 0:
        return device.copy()
    k = (air1 - air0) / h
    decay = np.exp(-h / TAU_GRID_S)
    return air1 - k * TAU_GRID_S + (device - air0 + k * TAU_GRID_S) * decay


@dataclass(frozen=True)
class Calibration:
    """The device's f0(T) as learned: model × (1 + c0 + c1·(T - T_ref)), its covariance, and the lag."""

    tau_s: float
    c0: float
    c1: float
    cov: np.ndarray  # 2×2 of (c0, c1), scaled by the misfit when it exceeds the noise
    n: int


class LagModel:
    """One DUT's thermal lag and f0(T), learned from its f0 readings against the air history."""

    def __init__(self, air: AirHistory, f0_model: Callable[[np.ndarray], np.ndarray], prior_s: float = 600.0) -> None:
        self.air, self.f0_model, self.prior_s = air, f0_model, float(prior_s)
        self._obs: list[tuple[float, float, float]] = []  # (time, f0, σ)
        self.calibration: Calibration | None = None

    @property
    def tau_s(self) -> float:
        return self.calibration.tau_s if self.calibration is not None else self.prior_s

    def _tau_index(self) -> int:
        return int(np.argmin(np.abs(np.log(TAU_GRID_S / self.tau_s))))

    def predict_c(self, time_s: float) -> float:
        """The device temperature at `time_s` predicted from the air through the present lag estimate
        (on the chamber sensor's scale)."""
        return float(self.air.device_c(time_s)[self._tau_index()])

    def rate_c_per_s(self, time_s: float) -> float:
        """How fast the device temperature moves at `time_s`: (air - device)/τ, the air as last read."""
        if not len(self.air):
            return math.nan
        k = max(int(np.searchsorted(self.air.times_s, time_s, side="right")) - 1, 0)
        return (self.air.air_c[k] - self.predict_c(time_s)) / self.tau_s

    def rate_ahead_c_per_s(self, time_s: float, horizon_s: float) -> float:
        """The device's rate at `time_s`, (air − device)/τ, the air after its last reading extrapolated at
        its slope for up to `horizon_s` (`AirHistory.device_ahead_c`); `rate_c_per_s` holds it."""
        if not len(self.air):
            return math.nan
        device, air = self.air.device_ahead_c(time_s, horizon_s)
        j = self._tau_index()
        return (air - float(device[j])) / float(TAU_GRID_S[j])  # the lag the device temperature was stepped with

    def slope_hz_per_k(self, temperature_c: float) -> float:
        """df0/dT of the device's learned f0(T) at `temperature_c`."""
        cal = self.calibration or Calibration(self.tau_s, 0.0, 0.0, np.zeros((2, 2)), 0)
        return (self._curve(temperature_c + 0.01, cal) - self._curve(temperature_c - 0.01, cal)) / 0.02

    def observe(self, time_s: float, f0_hz: float, f0_sigma_hz: float) -> None:
        """One measured f0 (at the record's weighted time); refits τ, c0 and c1."""
        if not (math.isfinite(time_s) and math.isfinite(f0_hz) and f0_hz > 0) or not len(self.air):
            return
        sigma = f0_sigma_hz if math.isfinite(f0_sigma_hz) and f0_sigma_hz > 0 else 1e-7 * f0_hz
        self._obs.append((time_s, f0_hz, sigma))
        self.calibration = self._fit()

    def _fit(self) -> Calibration:
        t, f0, sigma = (np.array(c) for c in zip(*self._obs, strict=True))
        pred = np.array([self.air.device_c(ti) for ti in t])  # (n, τ grid)
        best: tuple[float, Calibration] | None = None
        prior = np.diag([1.0 / OFFSET_PRIOR**2, 1.0 / SLOPE_PRIOR_PER_K**2])
        for j, tau in enumerate(TAU_GRID_S):
            temp = pred[:, j]
            model = np.asarray(self.f0_model(temp), dtype=float)
            slope = np.abs(np.gradient(np.asarray(self.f0_model(np.array([-0.5, 0.5]) + REFERENCE_C))).mean())
            slope_rel = slope / model.mean()  # |d ln f0 / dT| at the reference
            r = f0 / model - 1.0
            var = (sigma / f0) ** 2 + (slope_rel * AIR_NOISE_K) ** 2
            design = np.column_stack([np.ones_like(temp), temp - REFERENCE_C])
            w = 1.0 / var
            normal = design.T @ (design * w[:, None]) + prior
            coef = np.linalg.solve(normal, design.T @ (w * r))
            resid = r - design @ coef
            chi2 = float(np.sum(w * resid**2) + coef @ prior @ coef)
            score = chi2 + (math.log(tau / self.prior_s) / TAU_PRIOR_WIDTH) ** 2
            if best is None or score < best[0]:
                cov = np.linalg.inv(normal)
                dof = len(r) - 2
                if dof > 0:
                    cov = cov * max(1.0, float(np.sum(w * resid**2)) / dof)
                best = (score, Calibration(float(tau), float(coef[0]), float(coef[1]), cov, len(r)))
        assert best is not None
        return best[1]

    def infer_c(self, f0_hz: float, f0_sigma_hz: float, guess_c: float) -> tuple[float, float]:
        """The device temperature this f0 says, and its σ (f0's noise and the calibration's), or NaN."""
        cal = self.calibration
        if cal is None or not math.isfinite(f0_hz) or not math.isfinite(guess_c):
            return math.nan, math.nan
        temp = float(guess_c)
        for _ in range(4):  # Newton on g(T) = f0_model(T)·(1 + c0 + c1·ΔT) - f0
            g0 = self._curve(temp, cal) - f0_hz
            dg = (self._curve(temp + 0.01, cal) - self._curve(temp - 0.01, cal)) / 0.02
            if dg == 0 or not math.isfinite(dg):
                return math.nan, math.nan
            temp -= g0 / dg
        dg = (self._curve(temp + 0.01, cal) - self._curve(temp - 0.01, cal)) / 0.02
        base = float(self.f0_model(np.array([temp]))[0])
        grad = np.array([1.0, temp - REFERENCE_C]) * base  # ∂f/∂(c0, c1)
        var_f = (f0_sigma_hz if math.isfinite(f0_sigma_hz) else 0.0) ** 2 + float(grad @ cal.cov @ grad)
        return temp, math.sqrt(var_f) / abs(dg)

    def _curve(self, temperature_c: float, cal: Calibration) -> float:
        base = float(self.f0_model(np.array([temperature_c]))[0])
        return base * (1.0 + cal.c0 + cal.c1 * (temperature_c - REFERENCE_C))


class RecordingChamber:
    """A chamber whose every temperature reading is also added to an `AirHistory`, and every reading and
    set point to the air loop's model if one is given (`labq.runner.air_loop`); all else passes through."""

    def __init__(self, chamber: object, air: AirHistory, now: Callable[[], float], loop: Any = None) -> None:
        self._chamber, self._air, self._now, self._loop = chamber, air, now, loop

    def read_temperature_c(self) -> float:
        value = self._chamber.read_temperature_c()  # type: ignore[attr-defined]
        self._air.add(self._now(), value)
        if self._loop is not None:
            self._loop.reading(self._now(), value)
        return value

    def set_setpoint_c(self, temperature_c: float) -> None:
        if self._loop is not None:
            self._loop.command(self._now(), temperature_c)  # the controller ramps from here
        self._chamber.set_setpoint_c(temperature_c)  # type: ignore[attr-defined]

    def __getattr__(self, name: str) -> object:
        return getattr(self._chamber, name)

"""The chamber's air loop, learned online from the set points the runner sends and the air it reads back.

The controller ramps its working reference toward the set point at the bench's ramp rate r; the air
follows the reference as a closed loop of second order (docs/campaigns.md#air-loop):

    ref' = ±r toward the set point (0 once there),   x'' + 2ζω x' + ω² x = ω² ref

(a first-order loop is the ζ → ∞ end; an overshooting one ζ < 1). `AirLoop` keeps the state of every
(1/ω, ζ) of a grid (`RESPONSE_GRID_S` × `DAMPING_GRID`) from the first reading on, and the squared misfit
of each against the readings; `forecast` runs the best one ahead under candidate set-point plans.
"""

from __future__ import annotations

import math

import numpy as np

RESPONSE_GRID_S = np.geomspace(15.0, 240.0, 9)  # 1/ω: a small chamber's fast loop to a large one's
DAMPING_GRID = np.array([0.4, 0.55, 0.7, 0.85, 1.0])
STEP_S = 2.0  # integration step (ω·h ≤ 0.14 on the grid: semi-implicit Euler is accurate to < 1 %)
PRIOR = (60.0, 0.7)  # before any reading has moved: a typical chamber loop


class AirLoop:
    """Every grid loop's state (reference, air, air rate), advanced through the runner's set points."""

    def __init__(self, rate_c_per_s: float | None) -> None:
        self.rate = rate_c_per_s if rate_c_per_s and math.isfinite(rate_c_per_s) else math.inf
        w, z = np.meshgrid(1.0 / RESPONSE_GRID_S, DAMPING_GRID, indexing="ij")
        self.omega, self.zeta = w.ravel(), z.ravel()
        self.t = math.nan
        self.setpoint = math.nan
        self.ref = self.x = self.v = np.zeros(0)
        self.sse = np.zeros(self.omega.shape)
        self.moved = 0.0  # how far the air has moved since the first reading (nothing to learn at rest)
        self._first = math.nan

    def command(self, time_s: float, setpoint_c: float) -> None:
        """The runner sent a set point at `time_s`."""
        if math.isfinite(self.t):
            self._advance(time_s)
        self.setpoint = float(setpoint_c)

    def reading(self, time_s: float, air_c: float) -> None:
        """The air read at `time_s`: scores every grid loop."""
        if not (math.isfinite(time_s) and math.isfinite(air_c)):
            return
        if not math.isfinite(self.t):  # at rest with the air at the first reading
            n = self.omega.size
            self.ref, self.x, self.v = np.full(n, air_c), np.full(n, air_c), np.zeros(n)
            self.t, self._first = float(time_s), float(air_c)
            self.setpoint = air_c if not math.isfinite(self.setpoint) else self.setpoint
            return
        self._advance(time_s)
        self.sse += (self.x - air_c) ** 2
        self.moved = max(self.moved, abs(air_c - self._first))

    def best(self) -> int:
        """The grid loop that fits the readings best (the prior until the air has moved)."""
        if self.moved < 1.0:
            return int(np.argmin(np.abs(np.log(self.omega * PRIOR[0])) + np.abs(self.zeta - PRIOR[1])))
        return int(np.argmin(self.sse))

    def _advance(self, time_s: float) -> None:
        h_total = time_s - self.t
        if not h_total > 0:
            return
        self.ref, self.x, self.v = _integrate(
            self.ref, self.x, self.v, self.setpoint, h_total, self.rate, self.omega, self.zeta
        )
        self.t = float(time_s)

    def state_c(self, time_s: float) -> float:
        """The air at `time_s` by the best loop's own state (no reading's noise or resolution in it); NaN
        before the first reading."""
        if not math.isfinite(self.t):
            return math.nan
        k = self.best()
        _, x, _ = _integrate(
            self.ref[k : k + 1], self.x[k : k + 1], self.v[k : k + 1], self.setpoint, time_s - self.t, self.rate,
            self.omega[k : k + 1], self.zeta[k : k + 1],
        )  # fmt: skip
        return float(x[0])

    def forecast(self, time_s: float, air_c: float, plans: np.ndarray, dt_s: float) -> np.ndarray:
        """The air (candidates × steps) under each plan's set points (one per `dt_s` from `time_s`), by the
        best loop, its air started at the reading `air_c` (NaN: at the loop's own state)."""
        k = self.best()
        ref, x, v = _integrate(
            self.ref[k : k + 1], self.x[k : k + 1], self.v[k : k + 1], self.setpoint, time_s - self.t, self.rate,
            self.omega[k : k + 1], self.zeta[k : k + 1],
        )  # fmt: skip
        n = plans.shape[0]
        ref, x, v = np.full(n, ref[0]), np.full(n, air_c if math.isfinite(air_c) else x[0]), np.full(n, v[0])
        out = np.empty(plans.shape)
        w, z = np.full(n, self.omega[k]), np.full(n, self.zeta[k])
        for i in range(plans.shape[1]):
            ref, x, v = _integrate(ref, x, v, plans[:, i], dt_s, self.rate, w, z)
            out[:, i] = x
        return out


def _integrate(
    ref: np.ndarray,
    x: np.ndarray,
    v: np.ndarray,
    setpoint: float | np.ndarray,
    h_total: float,
    rate: float,
    omega: np.ndarray,
    zeta: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Advance (ref, x, v) by `h_total` with the set point held (semi-implicit Euler, steps ≤ STEP_S)."""
    if not h_total > 0:
        return ref, x, v
    steps = max(1, math.ceil(h_total / STEP_S))
    h = h_total / steps
    for _ in range(steps):
        ref = np.minimum(np.maximum(setpoint, ref - rate * h), ref + rate * h)
        v = v + h * (omega * omega * (ref - x) - 2.0 * zeta * omega * v)
        x = x + h * v
    return ref, x, v


def device_forecast(device_c: float, tau_s: float, air_now_c: float, air: np.ndarray, dt_s: float) -> np.ndarray:
    """The device temperature (candidates × steps) behind the forecast `air` through a first-order lag
    `tau_s` (exact for air linear over each step), from `device_c` with the air at `air_now_c` now."""
    out = np.empty(air.shape)
    e = math.exp(-dt_s / tau_s)
    dev = np.full(air.shape[0], device_c)
    a0 = np.full(air.shape[0], air_now_c)
    for i in range(air.shape[1]):
        a1 = air[:, i]
        k = (a1 - a0) / dt_s
        dev = a1 - k * tau_s + (dev - a0 + k * tau_s) * e
        out[:, i] = dev
        a0 = a1
    return out

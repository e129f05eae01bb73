"""The thermal chamber: a ramp-limited, slightly underdamped air loop, slow fluctuation, the device behind.

State, advanced exactly between events (setpoint, mode, alarm, end of a ramp) by one matrix exponential:

    r' = ramp rate (toward the setpoint, then 0)          the controller's ramping reference
    x'' + 2ζω x' + ω² x = ω² r   (CONSTANT)               the air, overshoot e^{-πζ/√(1-ζ²)} of a step
    x'' + 2ω_o x' + ω_o² x = ω_o² T_ambient  (STANDBY/OFF)  control off: the air relaxes to ambient
    f' = -f/τ_f + √(2σ²/τ_f)·ξ                            Ornstein–Uhlenbeck fluctuation of the air
    d' = (x + f - d)/τ_d                                   the device, first order behind the air

The air temperature the controller reads is x + f; f0 and Q follow the device temperature d.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from labq.sim_instruments.world.noise import LinearStepper

from labq.errors import InputError

MODES = ("CONSTANT", "STANDBY", "OFF")
# State indices.
_X, _V, _R, _F, _D = range(5)


@dataclass(frozen=True)
class ChamberParameters:
    """The chamber's dynamics (bench file `[simulation.chamber]`)."""

    initial_c: float = 22.0
    ambient_c: float = 22.0
    response_time_s: float = 60.0  # 1/ω of the closed air loop
    damping_ratio: float = 0.7  # ζ: a 0.7 loop overshoots a step by 4.6 %
    ramp_c_per_min: float | None = 3.0  # the controller's setpoint ramp; None steps the reference
    fluctuation_k: float = 0.02  # σ of the air's slow fluctuation (tens of mK)
    fluctuation_time_s: float = 60.0
    device_time_constant_s: float = 300.0  # the package behind the air
    off_time_constant_s: float = 1800.0  # control off: relaxation to ambient
    min_reachable_c: float = -70.0  # the chamber's capacity (a narrower range: "setpoint not reached")
    max_reachable_c: float = 180.0

    def check(self, source: str = "chamber") -> None:
        for name in (
            "response_time_s",
            "damping_ratio",
            "fluctuation_time_s",
            "device_time_constant_s",
            "off_time_constant_s",
        ):
            if not getattr(self, name) > 0:
                raise InputError(source, "must be > 0", field=name)
        if self.fluctuation_k < 0:
            raise InputError(source, "must be >= 0", field="fluctuation_k")
        if self.ramp_c_per_min is not None and self.ramp_c_per_min <= 0:
            raise InputError(source, "must be > 0", field="ramp_c_per_min")
        if self.min_reachable_c >= self.max_reachable_c:
            raise InputError(source, "must be below max_reachable_c", field="min_reachable_c")


class Chamber:
    """The chamber's air and the device temperature, exactly on the lab's clock.

    Public getters bring the whole lab to `clock.now()` first (`sync`), so every part agrees on time.
    """

    def __init__(self, params: ChamberParameters, rng: np.random.Generator, sync: object = None) -> None:
        params.check()
        self.params = params
        self._rng = rng
        self._sync = sync  # callable bringing the lab to now; None: standalone (tests)
        self.t = 0.0
        self._setpoint_c = params.initial_c
        self._mode = "CONSTANT"
        self._alarms: list[str] = []
        self._scheduled: list[tuple[float, str, bool]] = []  # (time_s, alarm text, shutdown)
        sigma = params.fluctuation_k
        f0 = float(rng.normal(0.0, sigma)) if sigma > 0 else 0.0
        t0 = params.initial_c
        self._s = np.array([t0, 0.0, t0, f0, t0 + f0])
        self._reach_min, self._reach_max = params.min_reachable_c, params.max_reachable_c
        self._steppers: dict[tuple, LinearStepper] = {}

    # -- the interface emulators use -------------------------------------------------------------
    @property
    def setpoint_c(self) -> float:
        return self._setpoint_c

    @property
    def mode(self) -> str:
        """CONSTANT, STANDBY or OFF, at now (a scheduled alarm may have shut control off)."""
        self._now()
        return self._mode

    @property
    def alarms(self) -> list[str]:
        """The active alarm texts at now."""
        self._now()
        return self._alarms

    def set_setpoint_c(self, temperature_c: float) -> None:
        """A new setpoint at the clock's now; the reference ramps toward it at the ramp rate."""
        self._now()
        if not math.isfinite(temperature_c):
            raise InputError("chamber", f"setpoint must be finite, not {temperature_c!r}")
        self._setpoint_c = float(temperature_c)

    def set_mode(self, mode: str) -> None:
        """CONSTANT (control on), STANDBY or OFF (control off: the air drifts to ambient)."""
        self._now()
        mode = mode.upper()
        if mode not in MODES:
            raise InputError("chamber", f"mode must be one of {', '.join(MODES)}, not {mode!r}")
        if mode == "CONSTANT" and self._mode != "CONSTANT":
            self._s[_R] = self._s[_X]  # the ramp restarts from the present air temperature
        self._mode = mode

    def air_temperature_c(self) -> float:
        """The air temperature at now, as the controller's sensor sees it (with its fluctuation)."""
        self._now()
        return float(self._s[_X] + self._s[_F])

    def device_temperature_c(self) -> float:
        """The device (package) temperature at now: what f0 and Q follow."""
        self._now()
        return float(self._s[_D])

    def peek(self) -> tuple[float, float]:
        """(air, device) temperature at the chamber's own time, without syncing the lab (for the lab)."""
        return float(self._s[_X] + self._s[_F]), float(self._s[_D])

    def reference_c(self) -> float:
        """The controller's ramping working setpoint at now."""
        self._now()
        return float(self._s[_R])

    # -- faults --------------------------------------------------------------------------------
    def raise_alarm(self, text: str, *, shutdown: bool = True) -> None:
        """An alarm now; `shutdown` turns control off as a tripped limit does."""
        self._now()
        self._alarm(text, shutdown)

    def schedule_alarm(self, at_s: float, text: str, *, shutdown: bool = True) -> None:
        """An alarm at clock time `at_s` (a seeded fault from the bench file)."""
        self._scheduled.append((float(at_s), text, shutdown))
        self._scheduled.sort()

    def clear_alarms(self) -> None:
        self._now()
        self._alarms.clear()

    def limit_reach(self, min_c: float | None = None, max_c: float | None = None) -> None:
        """The chamber cannot go beyond [min_c, max_c] (a weak heater or cooler: setpoint not reached)."""
        self._now()
        if min_c is not None:
            self._reach_min = float(min_c)
        if max_c is not None:
            self._reach_max = float(max_c)

    def _alarm(self, text: str, shutdown: bool) -> None:
        if text not in self._alarms:
            self._alarms.append(text)
        if shutdown:
            self._mode = "OFF"

    # -- dynamics ------------------------------------------------------------------------------
    def _now(self) -> None:
        if self._sync is not None:
            self._sync()

    def _target(self) -> float:
        return min(max(self._setpoint_c, self._reach_min), self._reach_max)

    def _stepper(self, rate_k_per_s: float) -> LinearStepper:
        key = (self._mode, rate_k_per_s)
        st = self._steppers.get(key)
        if st is None:
            p = self.params
            m = np.zeros((5, 5))
            b = np.zeros(5)
            m[_X, _V] = 1.0
            if self._mode == "CONSTANT":
                w, z = 1.0 / p.response_time_s, p.damping_ratio
                m[_V, _X], m[_V, _V], m[_V, _R] = -w * w, -2 * z * w, w * w
                b[_R] = rate_k_per_s
            else:
                w = 1.0 / p.off_time_constant_s
                m[_V, _X], m[_V, _V] = -w * w, -2 * w
                b[_V] = w * w * p.ambient_c
            m[_F, _F] = -1.0 / p.fluctuation_time_s
            m[_D, _X] = m[_D, _F] = 1.0 / p.device_time_constant_s
            m[_D, _D] = -1.0 / p.device_time_constant_s
            qc = np.zeros((5, 5))
            qc[_F, _F] = 2 * p.fluctuation_k**2 / p.fluctuation_time_s
            st = self._steppers[key] = LinearStepper(m, b, qc)
        return st

    def advance(self, t: float) -> None:
        """Advance the state exactly to clock time `t`, splitting at ramp ends and scheduled alarms."""
        while t > self.t:
            if self._scheduled and self._scheduled[0][0] <= self.t:
                _, text, shutdown = self._scheduled.pop(0)
                self._alarm(text, shutdown)
                continue
            end = t
            if self._scheduled:
                end = min(end, self._scheduled[0][0])
            rate = 0.0
            if self._mode == "CONSTANT":
                gap = self._target() - self._s[_R]
                ramp = self.params.ramp_c_per_min
                if gap != 0.0:
                    if ramp is None:
                        self._s[_R] = self._target()
                    else:
                        rate = math.copysign(ramp / 60.0, gap)
                        end = min(end, self.t + abs(gap) / (ramp / 60.0))
            h = end - self.t
            self._s = self._stepper(rate).step(self._s, h, self._rng)
            self.t = end
            if rate != 0.0 and abs(self._target() - self._s[_R]) < 1e-6:
                self._s[_R] = self._target()
        if self._scheduled and self._scheduled[0][0] <= self.t:
            _, text, shutdown = self._scheduled.pop(0)
            self._alarm(text, shutdown)

    def temperature_rate_bound_k_per_s(self) -> float:
        """A bound on |d'|, the device temperature's rate, from now until the next event (lab stepping).

        The device lags the air at first order, so |d'| never exceeds the larger of its present rate and
        the air's rate bound; the air moves at most at the ramp rate while ramping, at its present speed,
        or (settling toward a reference or ambient) as a 2nd-order loop does: ≤ ω·|offset|/2. The
        fluctuation adds 3σ/τ_d (a 3σ bound of the part of d' it drives)."""
        p = self.params
        x, v, r, f, d = (float(c) for c in self._s)
        tau_d = p.device_time_constant_s
        air = abs(v)
        if self._mode == "CONSTANT":
            ref = r
            if p.ramp_c_per_min is None:
                ref = self._target()
            elif self._target() != r:
                air = max(air, p.ramp_c_per_min / 60.0)
            air = max(air, 0.5 * abs(ref - x) / p.response_time_s)
        else:
            air = max(air, abs(x - p.ambient_c) / p.off_time_constant_s)
        return max(abs(x + f - d) / tau_d, air) + 3.0 * p.fluctuation_k / tau_d

    def next_event_s(self) -> float:
        """The next instant the dynamics change by themselves (a ramp's end, a scheduled alarm), or inf."""
        due = self._scheduled[0][0] if self._scheduled else math.inf
        if self._mode == "CONSTANT" and self.params.ramp_c_per_min is not None and self._target() != self._s[_R]:
            due = min(due, self.ramp_finished_at_s())
        return due

    def ramp_finished_at_s(self) -> float:
        """When the reference reaches the (reachable) setpoint, at the present ramp rate."""
        gap = abs(self._target() - self._s[_R])
        ramp = self.params.ramp_c_per_min
        return self.t if ramp is None or gap == 0 else self.t + gap / (ramp / 60.0)

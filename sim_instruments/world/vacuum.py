"""The vacuum system: pump-down and a leak valve, and the sealed package whose gas density is fixed.

    V dP/dt = C·(P_atm − P) + q_base − S·P          C: leak-valve conductance, S: pump speed (0 if off)

is first order with τ = V/(C + S) and P_eq = (C·P_atm + q_base)/(C + S); it is stepped in closed form.
Setting a target pressure opens the valve to the conductance whose equilibrium is that target (clamped
to the valve's range), so the chamber approaches it with the system's own time constant. A target below
the base pressure q_base/S closes the valve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from labq.errors import InputError

KELVIN = 273.15


@dataclass(frozen=True)
class VacuumParameters:
    """The vacuum system (bench file `[simulation.vacuum]`)."""

    volume_m3: float = 0.02
    pump_speed_m3_per_s: float = 1e-3  # effective, at the chamber: τ = V/S = 20 s
    base_pressure_pa: float = 1e-3
    atmosphere_pa: float = 101325.0
    initial_pa: float = 101325.0
    max_valve_conductance_m3_per_s: float = 1e-2  # fully open: P_eq ≈ 0.91 atm with the pump running

    def check(self, source: str = "vacuum") -> None:
        for name in (
            "volume_m3",
            "pump_speed_m3_per_s",
            "base_pressure_pa",
            "atmosphere_pa",
            "max_valve_conductance_m3_per_s",
        ):
            if not getattr(self, name) > 0:
                raise InputError(source, "must be > 0", field=name)
        if not 0 <= self.initial_pa <= self.atmosphere_pa:
            raise InputError(source, "must be between 0 and atmosphere_pa", field="initial_pa")


class Vacuum:
    """Chamber pressure on the lab's clock; `set_target_pa` is the leak valve."""

    def __init__(self, params: VacuumParameters, sync: object = None) -> None:
        params.check()
        self.params = params
        self._sync = sync
        self.t = 0.0
        self._p = params.initial_pa
        self.pump_on = True
        self.conductance_m3_per_s = 0.0
        self._target_pa = params.base_pressure_pa

    @property
    def target_pa(self) -> float:
        return self._target_pa

    def pressure_pa(self) -> float:
        """The true chamber pressure at now."""
        self._now()
        return self._p

    def set_target_pa(self, pressure_pa: float) -> None:
        """Open the leak valve to the conductance whose equilibrium pressure is `pressure_pa`."""
        self._now()
        if not math.isfinite(pressure_pa) or pressure_pa < 0:
            raise InputError("vacuum", f"target pressure must be >= 0, not {pressure_pa!r}")
        self._target_pa = float(pressure_pa)
        self._set_valve()

    def set_pump(self, on: bool) -> None:
        """Pump on or off (off: the chamber leaks up toward atmosphere)."""
        self._now()
        self.pump_on = bool(on)
        self._set_valve()

    def equilibrium_pa(self) -> float:
        c, s = self.conductance_m3_per_s, self._speed()
        p = self.params
        return (c * p.atmosphere_pa + self._q_base()) / (c + s) if c + s > 0 else math.inf

    def time_constant_s(self) -> float:
        c, s = self.conductance_m3_per_s, self._speed()
        return self.params.volume_m3 / (c + s) if c + s > 0 else math.inf

    def log_rate_bound_per_s(self) -> float:
        """A bound on |d ln P/dt| from now on (lab stepping): the first-order approach to equilibrium
        only slows down, |P − P_eq|/(P·τ); with nothing pumping, the base load's q/(V·P)."""
        c, s = self.conductance_m3_per_s, self._speed()
        if self._p <= 0:
            return math.inf
        if c + s > 0:
            p_eq = (c * self.params.atmosphere_pa + self._q_base()) / (c + s)
            return abs(self._p - p_eq) * (c + s) / (self.params.volume_m3 * self._p)
        return self._q_base() / (self.params.volume_m3 * self._p)

    def _speed(self) -> float:
        return self.params.pump_speed_m3_per_s if self.pump_on else 0.0

    def _q_base(self) -> float:
        return self.params.pump_speed_m3_per_s * self.params.base_pressure_pa

    def _set_valve(self) -> None:
        p = self.params
        target = min(self._target_pa, p.atmosphere_pa)
        if not self.pump_on or target >= p.atmosphere_pa:
            self.conductance_m3_per_s = p.max_valve_conductance_m3_per_s if target > p.base_pressure_pa else 0.0
            return
        c = (self._speed() * target - self._q_base()) / (p.atmosphere_pa - target)
        self.conductance_m3_per_s = min(max(c, 0.0), p.max_valve_conductance_m3_per_s)

    def _now(self) -> None:
        if self._sync is not None:
            self._sync()

    def advance(self, t: float) -> None:
        """Exact first-order step to clock time `t`."""
        h = t - self.t
        if h <= 0:
            return
        c, s, p = self.conductance_m3_per_s, self._speed(), self.params
        if c + s > 0:
            p_eq = (c * p.atmosphere_pa + self._q_base()) / (c + s)
            self._p = p_eq + (self._p - p_eq) * math.exp(-h * (c + s) / p.volume_m3)
        else:
            self._p += self._q_base() / p.volume_m3 * h
        self.t = t


def sealed_gas_pressure_pa(sealing_pressure_pa: float, sealing_temperature_c: float, temperature_c: float) -> float:
    """The pressure inside a sealed package at `temperature_c`: the gas density stays that of sealing."""
    return sealing_pressure_pa * (temperature_c + KELVIN) / (sealing_temperature_c + KELVIN)

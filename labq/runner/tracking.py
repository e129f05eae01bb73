"""Where each DUT's resonance should be: the model at the first point, then the last measurement moved
by the model's temperature and pressure dependence (so a device's own deviation from the model carries
over, and only the model's *ratios* are trusted)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from labq.model import Device, budget, resonance_frequency_hz
from labq.runner.measurement import Estimate


@dataclass(frozen=True)
class Wiring:
    """A DUT as the runner needs it: its device model and how it is packaged."""

    device: Device
    package: str  # "sealed" | "open"
    sealing_pressure_pa: float
    probe: str  # the bench instrument wired to it


@dataclass
class _Last:
    f0_hz: float
    q: float
    temperature_c: float
    pressure_pa: float


class Tracker:
    def __init__(self, wiring: dict[str, Wiring]) -> None:
        self.wiring = wiring
        self._last: dict[tuple[str, str], _Last] = {}

    def _model(self, dut: str, mode: str, temperature_c: float, pressure_pa: float) -> tuple[float, float]:
        w = self.wiring[dut]
        if w.package == "sealed":
            q = budget(w.device, mode, temperature_c, w.sealing_pressure_pa, "sealed").q["total"]
        else:
            q = budget(w.device, mode, temperature_c, pressure_pa, "open").q["total"]
        return float(resonance_frequency_hz(w.device, mode, temperature_c)), float(q)

    def q_per_f0(self, dut: str, mode: str, temperature_c: float, pressure_pa: float) -> float:
        """d ln Q / d ln f0 as the temperature moves (the model's, ±0.5 K): how much Q changes while a
        measurement watches f0 drift (0 where f0 does not follow temperature)."""
        f_lo, q_lo = self._model(dut, mode, temperature_c - 0.5, pressure_pa)
        f_hi, q_hi = self._model(dut, mode, temperature_c + 0.5, pressure_pa)
        if not (f_lo > 0 and f_hi > 0 and q_lo > 0 and q_hi > 0) or f_hi == f_lo:
            return 0.0
        value = math.log(q_hi / q_lo) / math.log(f_hi / f_lo)
        return value if math.isfinite(value) else 0.0

    def model_estimate(self, dut: str, mode: str, temperature_c: float, pressure_pa: float) -> Estimate:
        f0, q = self._model(dut, mode, temperature_c, pressure_pa)
        return Estimate(f0, q, self.q_per_f0(dut, mode, temperature_c, pressure_pa))

    def known(self, dut: str, mode: str) -> bool:
        return (dut, mode) in self._last

    def predict(self, dut: str, mode: str, temperature_c: float, pressure_pa: float) -> Estimate:
        """The expected f0 and Q at these conditions (the model itself if never measured)."""
        last = self._last.get((dut, mode))
        if last is None:
            return self.model_estimate(dut, mode, temperature_c, pressure_pa)
        f0_then, q_then = self._model(dut, mode, last.temperature_c, last.pressure_pa)
        f0_now, q_now = self._model(dut, mode, temperature_c, pressure_pa)
        sensitivity = self.q_per_f0(dut, mode, temperature_c, pressure_pa)
        return Estimate(last.f0_hz * f0_now / f0_then, last.q * q_now / q_then, sensitivity)

    def update(self, dut: str, mode: str, f0_hz: float, q: float, temperature_c: float, pressure_pa: float) -> None:
        if math.isfinite(f0_hz) and math.isfinite(q) and q > 0:
            self._last[(dut, mode)] = _Last(f0_hz, q, temperature_c, pressure_pa)

    def forget(self, dut: str, mode: str) -> None:
        """The resonance was lost: search for it again at the next point."""
        self._last.pop((dut, mode), None)

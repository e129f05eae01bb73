"""Model-form deviations: ways a simulated device's truth differs from the *form* of the model.

The calibration of a report fits an extra loss x and a gas-damping scale s (labq.report.calibrate); the
hidden deviations of labq.sim_instruments.world.dut draw exactly those. The deviations here are the ones
no (x, s) can absorb, each switched on in the bench file's `[simulation.model_form]` (all off by default:
then a device's truth is bit-for-bit today's) and drawn per device from the lab's seed, or set per device
in `[duts.NAME.hidden]` (docs/simulation_deviations.md gives the formulas and the reasoning):

    temperature_loss  an extra loss depending on temperature, 1/Q_T(T) = a·exp(−E_a/k_B·(1/T − 1/T_20))
                      ("activated") or a·(1 + b·(T − 20 °C)) ("linear"); a at 20 °C
    squeeze_film      squeeze-film plates (labq.model.films, motion "squeeze") added to every mode's gas
                      surfaces: a film the device file ignores
    gas_shape         "stokes": an open face (a Stokes layer, motion "open") added to every mode;
                      "transition": every film's gap × g, the free-molecular damping unchanged and the
                      transition to the continuum g× lower in pressure (a different transition Kn)
    duffing           the amplitude A at the drive's steady state sets f0·(1 + κ·A²) and 1/Q + η·A²
                      (Duffing stiffness, nonlinear damping), quasi-statically: see `steady_amplitude_um`
    gas_density       a sealed package's gas density n(T) = n_seal·(1 + α·(T − T_seal)) (α > 0:
                      outgassing, α < 0: a getter), the model's n is fixed at n_seal

A switched-on deviation's magnitude is the bench's nominal value times a factor drawn uniformly in
[1 − spread, 1 + spread] per device (for the gap factor: 1 + (g − 1)·factor), from a random stream of its
own, so the draws of labq.sim_instruments.world.dut (f0 offset, x, s) do not change.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from labq.config import Fields
from labq.errors import InputError
from labq.model import Device

BOLTZMANN_EV = 8.617333262e-5  # eV/K
KELVIN = 273.15
REFERENCE_C = 20.0  # where a temperature-dependent loss has its stated magnitude
TEMPERATURE_LOSS_FORMS = ("off", "activated", "linear")
GAS_SHAPES = ("off", "stokes", "transition")
SQRT2 = math.sqrt(2.0)

# The per-device magnitudes, their [duts.NAME.hidden] keys (a value there sets the device's own
# magnitude, 0 switches it off for that device) and the value that means "no deviation".
MAGNITUDES = {
    "temperature_loss_inverse_q": 0.0,
    "squeeze_film_plates": 0.0,
    "gas_shape_stokes_area_m2": 0.0,
    "gas_shape_gap_factor": 1.0,
    "duffing_ppm_per_um2": 0.0,
    "nonlinear_inverse_q_per_um2": 0.0,
    "gas_density_per_k": 0.0,
}
# Bounds on what a bench may ask for (|value| ≤): beyond them the world is no MEMS resonator.
MAXIMA = {
    "temperature_loss_inverse_q": 1e-2,
    "temperature_loss_activation_ev": 5.0,
    "temperature_loss_per_k": 1.0,
    "squeeze_film_plates": 1e7,
    "squeeze_film_length_m": 1e-2,
    "squeeze_film_width_m": 1e-2,
    "squeeze_film_gap_m": 1e-3,
    "gas_shape_stokes_area_m2": 1e-3,
    "gas_shape_gap_factor": 100.0,
    "duffing_ppm_per_um2": 1e4,
    "nonlinear_inverse_q_per_um2": 1e-2,
    "gas_density_per_k": 0.1,
}


@dataclass(frozen=True)
class ModelForm:
    """`[simulation.model_form]`: which deviations the devices have, and their nominal magnitudes."""

    temperature_loss: str = "off"  # "off", "activated" or "linear"
    temperature_loss_inverse_q: float = 1.5e-6  # at 20 °C (the sealed 10 Pa Q ≈ 4.5e4 has 1/Q ≈ 2.2e-5)
    temperature_loss_activation_ev: float = 0.15  # activated: ×9 from −40 to 60 °C
    temperature_loss_per_k: float = 0.015  # linear: relative slope (1/Q_T > 0 down to −47 °C)
    squeeze_film: bool = False
    squeeze_film_plates: float = 400.0
    squeeze_film_length_m: float = 100e-6
    squeeze_film_width_m: float = 20e-6
    squeeze_film_gap_m: float = 2e-6
    gas_shape: str = "off"  # "off", "stokes" or "transition"
    gas_shape_stokes_area_m2: float = 22.4e-6  # the paper device's top faces once more (e.g. etch holes)
    gas_shape_gap_factor: float = 1.6
    duffing: bool = False
    duffing_ppm_per_um2: float = 2.0  # f0 shift per µm² of amplitude (3/8·k3/k1 in ppm·µm⁻²)
    nonlinear_inverse_q_per_um2: float = 1e-6  # added 1/Q per µm² of amplitude
    gas_density: bool = False
    gas_density_per_k: float = 3e-3  # relative change of the sealed gas density per K
    spread: float = 0.5  # each device draws its magnitude × U[1 − spread, 1 + spread]

    @classmethod
    def from_table(cls, table: Fields) -> ModelForm:
        """Read `[simulation.model_form]` (every field optional), one error naming the field."""
        names = [f.name for f in fields(cls)]
        table.reject_unknown(names)
        kwargs: dict[str, Any] = {}
        for f in fields(cls):
            if not table.has(f.name):
                continue
            if f.name == "temperature_loss":
                kwargs[f.name] = table.string(f.name, choices=TEMPERATURE_LOSS_FORMS)
            elif f.name == "gas_shape":
                kwargs[f.name] = table.string(f.name, choices=GAS_SHAPES)
            elif f.type in (bool, "bool"):
                kwargs[f.name] = table.boolean(f.name)
            elif f.name == "spread":
                kwargs[f.name] = table.number(f.name, nonnegative=True, maximum=1.0)
            elif f.name in ("duffing_ppm_per_um2", "gas_density_per_k"):  # either sign: stiffening/softening,
                top = MAXIMA[f.name]  # outgassing/getter
                kwargs[f.name] = table.number(f.name, minimum=-top, maximum=top)
            else:
                kwargs[f.name] = table.number(f.name, positive=True, maximum=MAXIMA[f.name])
        return cls(**kwargs)


@dataclass(frozen=True)
class FormDeviations:
    """One device's model-form deviations (hidden from the measuring side); the defaults are none."""

    temperature_loss_form: str = "activated"
    temperature_loss_inverse_q: float = 0.0
    temperature_loss_activation_ev: float = 0.15
    temperature_loss_per_k: float = 0.015
    squeeze_film_plates: float = 0.0
    squeeze_film_length_m: float = 100e-6
    squeeze_film_width_m: float = 20e-6
    squeeze_film_gap_m: float = 2e-6
    gas_shape_stokes_area_m2: float = 0.0
    gas_shape_gap_factor: float = 1.0
    duffing_ppm_per_um2: float = 0.0
    nonlinear_inverse_q_per_um2: float = 0.0
    gas_density_per_k: float = 0.0
    _devices: dict[int, Device] = field(default_factory=dict, init=False, compare=False, repr=False)  # per instance

    @classmethod
    def draw(cls, form: ModelForm, rng: np.random.Generator) -> FormDeviations:
        """A device's own magnitudes: the nominal ones of the switched-on deviations × U[1 ± spread]."""
        factor = {k: float(rng.uniform(1.0 - form.spread, 1.0 + form.spread)) for k in MAGNITUDES}  # fixed order
        on = {
            "temperature_loss_inverse_q": form.temperature_loss != "off",
            "squeeze_film_plates": form.squeeze_film,
            "gas_shape_stokes_area_m2": form.gas_shape == "stokes",
            "gas_shape_gap_factor": form.gas_shape == "transition",
            "duffing_ppm_per_um2": form.duffing,
            "nonlinear_inverse_q_per_um2": form.duffing,
            "gas_density_per_k": form.gas_density,
        }
        values: dict[str, Any] = {}
        for key, off in MAGNITUDES.items():
            if not on[key]:
                values[key] = off
            elif key == "gas_shape_gap_factor":
                values[key] = 1.0 + (form.gas_shape_gap_factor - 1.0) * factor[key]
            else:
                values[key] = getattr(form, key) * factor[key]
        return cls(
            temperature_loss_form="activated" if form.temperature_loss == "off" else form.temperature_loss,
            temperature_loss_activation_ev=form.temperature_loss_activation_ev,
            temperature_loss_per_k=form.temperature_loss_per_k,
            squeeze_film_length_m=form.squeeze_film_length_m,
            squeeze_film_width_m=form.squeeze_film_width_m,
            squeeze_film_gap_m=form.squeeze_film_gap_m,
            **values,
        )

    def with_overrides(self, given: Mapping[str, Any], source: str) -> FormDeviations:
        """These deviations with a device's own magnitudes from its `[duts.NAME.hidden]` table."""
        out: dict[str, float] = {}
        for key in MAGNITUDES:
            if key in given:
                v = given[key]
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise InputError(source, f"must be a number, not {v!r}", field=f"hidden.{key}")
                signed = key in ("duffing_ppm_per_um2", "gas_density_per_k")
                if (key == "gas_shape_gap_factor" and v <= 0) or (not signed and v < 0):
                    raise InputError(
                        source, f"must be {'> 0' if key == 'gas_shape_gap_factor' else '>= 0'}", field=f"hidden.{key}"
                    )
                if abs(v) > MAXIMA[key]:
                    raise InputError(source, f"must be at most {MAXIMA[key]:g} in size", field=f"hidden.{key}")
                out[key] = float(v)
        return replace(self, **out) if out else self

    # -- which parts are on ----------------------------------------------------------------------
    @property
    def active(self) -> bool:
        return any(getattr(self, k) != off for k, off in MAGNITUDES.items())

    @property
    def films_changed(self) -> bool:
        return self.squeeze_film_plates > 0 or self.gas_shape_stokes_area_m2 > 0 or self.gas_shape_gap_factor != 1.0

    @property
    def amplitude_dependent(self) -> bool:
        return self.duffing_ppm_per_um2 != 0.0 or self.nonlinear_inverse_q_per_um2 > 0.0

    # -- the truth's ingredients -----------------------------------------------------------------
    def true_device(self, device: Device) -> Device:
        """The device whose films the truth has: the model's own unless a film deviation is on."""
        if not self.films_changed:
            return device
        cached = self._devices.get(id(device))
        if cached is None:
            cached = self._devices[id(device)] = _with_films(device, self)
        return cached

    def temperature_inverse_q(self, temperature_c: float) -> float:
        """The temperature-dependent extra 1/Q (0 when off)."""
        a = self.temperature_loss_inverse_q
        if a <= 0:
            return 0.0
        if self.temperature_loss_form == "linear":
            return a * max(0.0, 1.0 + self.temperature_loss_per_k * (temperature_c - REFERENCE_C))
        e_over_k = self.temperature_loss_activation_ev / BOLTZMANN_EV
        return a * math.exp(-e_over_k * (1.0 / (temperature_c + KELVIN) - 1.0 / (REFERENCE_C + KELVIN)))

    def sealing_pressure_pa(self, sealing_pressure_pa: float, sealing_c: float, temperature_c: float) -> float:
        """The sealing pressure that gives the package's true gas density at `temperature_c` (budget's sealed
        package has n = P_seal/(k_B·T_seal), so scaling P_seal scales n)."""
        alpha = self.gas_density_per_k
        if alpha == 0.0:
            return sealing_pressure_pa
        return sealing_pressure_pa * max(0.0, 1.0 + alpha * (temperature_c - sealing_c))

    def steady_amplitude_um(self, q_linear: float, f0_hz: float, force_n: float, mass_kg: float) -> float:
        """The peak amplitude (µm) at resonance for a peak force `force_n` with the nonlinear damping in:
        A = F·Q/(m·ω0²) with 1/Q = 1/Q_lin + η·A², i.e. the positive root u of u³ − u0·u² − η·c² = 0
        (u = 1/Q, u0 = 1/Q_lin, c = F/(m·ω0²) in µm), by Newton's method from above."""
        w0 = 2.0 * math.pi * f0_hz
        c = 1e6 * force_n / (mass_kg * w0 * w0)
        u0, eta = 1.0 / q_linear, self.nonlinear_inverse_q_per_um2
        if c <= 0.0:
            return 0.0
        if eta <= 0.0:
            return c / u0
        u = max(u0, (eta * c * c) ** (1.0 / 3.0)) * 1.5  # above the root: Newton descends monotonically
        for _ in range(60):
            f = u * u * u - u0 * u * u - eta * c * c
            step = f / (3.0 * u * u - 2.0 * u0 * u)
            u -= step
            if abs(step) < 1e-12 * u:
                break
        return c / u

    def amplitude_inverse_q(self, amplitude_um: float) -> float:
        return self.nonlinear_inverse_q_per_um2 * amplitude_um * amplitude_um

    def f0_factor(self, amplitude_um: float) -> float:
        return 1.0 + 1e-6 * self.duffing_ppm_per_um2 * amplitude_um * amplitude_um

    def as_dict(self) -> dict[str, Any]:
        """The magnitudes (for the truth record and tests)."""
        out: dict[str, Any] = {k: getattr(self, k) for k in MAGNITUDES}
        out["temperature_loss_form"] = self.temperature_loss_form
        return out


def drive_force_n(coupling: float, drive_force_n_per_v: float, drive_v_rms: float) -> float:
    """The mode's peak force for a drive of `drive_v_rms` (as labq.sim_instruments.world.resonator)."""
    return coupling * drive_force_n_per_v * SQRT2 * drive_v_rms


def _with_films(device: Device, dev: FormDeviations) -> Device:
    """`device` with the film deviations applied to every mode's gas surfaces (its file data changed)."""
    from labq.model.device import device_from_data

    data = copy.deepcopy(device.data)
    data.pop("tolerances", None)  # a tolerance names a surface by index; the truth has no tolerances
    for mode in data["modes"].values():
        surfaces = mode.setdefault("gas_surfaces", [])
        if dev.gas_shape_gap_factor != 1.0:
            for s in surfaces:
                if "gap_m" in s:
                    s["gap_m"] = s["gap_m"] * dev.gas_shape_gap_factor
        if dev.squeeze_film_plates > 0:
            surfaces.append(
                {
                    "name": "hidden squeeze-film plates",
                    "motion": "squeeze",
                    "length_m": dev.squeeze_film_length_m,
                    "width_m": dev.squeeze_film_width_m,
                    "gap_m": dev.squeeze_film_gap_m,
                    "count": dev.squeeze_film_plates,
                }
            )
        if dev.gas_shape_stokes_area_m2 > 0:
            surfaces.append({"name": "hidden open face", "motion": "open", "area_m2": dev.gas_shape_stokes_area_m2})
    return device_from_data(data, f"{device.path} (simulated truth)", device.source_text)

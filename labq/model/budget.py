"""The loss budget, eq. 1: 1/Q_tot = Σ 1/Q_i, each mechanism's share of 1/Q, and the dominant one."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from labq.errors import InputError
from labq.model.akhiezer import akhiezer_q
from labq.model.device import ABSOLUTE_ZERO_C, Device, Mode
from labq.model.films import film_damping_n_s_m, film_knudsen
from labq.model.gas import KELVIN, number_density_per_m3

MECHANISMS = ("thermoelastic", "anchor", "surface", "akhiezer", "air")
PACKAGES = ("open", "sealed")


@dataclass(frozen=True)
class Budget:
    """Each mechanism's Q (None: off), total, shares of 1/Q in percent, dominant mechanism.

    Arrays broadcast from the inputs; 0-d inputs give numpy float64 values and a str `dominant`.
    `frequency_hz` is f0 at the temperature; `gas_pressure_pa` the pressure the device sees (in a sealed
    package it follows T at fixed density); `air_by_surface` and `knudsen` name each gas surface.
    """

    temperature_c: np.ndarray
    pressure_pa: np.ndarray
    package: str
    q: dict[str, np.ndarray | None]
    share_percent: dict[str, np.ndarray | None]
    dominant: np.ndarray | str
    frequency_hz: np.ndarray
    gas_pressure_pa: np.ndarray
    air_by_surface: dict[str, np.ndarray] = field(default_factory=dict)  # Q_air of each gas surface alone
    knudsen: dict[str, np.ndarray] = field(default_factory=dict)  # λ over each surface's gap (open: δ)


def _mode(device: Device, mode: str | Mode) -> Mode:
    if isinstance(mode, Mode):
        return mode
    try:
        return device.modes[mode]
    except KeyError:
        known = ", ".join(device.modes)
        raise InputError(device.path, f"no mode {mode!r} (modes: {known})") from None


def _temperature(temperature_c: np.ndarray | float) -> np.ndarray:
    t = np.asarray(temperature_c, dtype=float)
    if not np.all(np.isfinite(t)):
        raise InputError("temperature_c", "must be finite")
    if np.any(t <= ABSOLUTE_ZERO_C):
        raise InputError("temperature_c", f"must be above absolute zero (-273.15 °C), not {t.min():g}")
    return t


_F0_CACHE_SIZE = 65536
_f0_cache: dict[tuple[object, ...], tuple[Device, str | Mode, np.ndarray]] = {}


def resonance_frequency_hz(device: Device, mode: str | Mode, temperature_c: np.ndarray | float) -> np.ndarray:
    """f0(T) = f0·(1 + TCf·ΔT + TCf2·ΔT²) about the mode's reference temperature.

    A scalar temperature's f0 is memoised per (device, mode) object: the simulated lab's DUTs of one
    device ask for it at the same grid temperatures many times. The value is the one computed afresh."""
    if type(temperature_c) is not float:
        return _out(_f0_hz(_mode(device, mode), _temperature(temperature_c)))
    key = (id(device), mode if isinstance(mode, str) else id(mode), temperature_c, math.copysign(1.0, temperature_c))
    hit = _f0_cache.get(key)
    if hit is not None and hit[0] is device and (isinstance(mode, str) or hit[1] is mode):
        return hit[2]
    f0 = _out(_f0_hz(_mode(device, mode), _temperature(temperature_c)))
    if len(_f0_cache) >= _F0_CACHE_SIZE:
        _f0_cache.clear()
    _f0_cache[key] = (device, mode, f0)  # holding the objects keeps their ids from being reused
    return f0


def _f0_hz(m: Mode, temperature_c: np.ndarray) -> np.ndarray:
    dt = temperature_c - m.reference_temperature_c
    return m.f0_hz * (1.0 + m.tcf_ppm_per_k * 1e-6 * dt + m.tcf2_ppb_per_k2 * 1e-9 * dt * dt)


def budget(
    device: Device,
    mode: str | Mode,
    temperature_c: np.ndarray | float,
    pressure_pa: np.ndarray | float | None,
    package: str = "open",
    *,
    extra_inverse_q: np.ndarray | float = 0.0,
    air_scale: np.ndarray | float = 1.0,
) -> Budget:
    """The loss budget of `mode` at `temperature_c` (°C) and `pressure_pa` (Pa), broadcast.

    `package="open"`: gas at `pressure_pa` and `temperature_c`. `package="sealed"`: `pressure_pa` (None:
    the device's) is the sealing pressure at the device's sealing temperature; the gas density is fixed.
    `extra_inverse_q` adds an unmodelled 1/Q; `air_scale` multiplies the gas damping.
    """
    m = _mode(device, mode)
    if package not in PACKAGES:
        raise InputError("package", f"must be one of {', '.join(PACKAGES)}, not {package!r}")
    if pressure_pa is None:
        if package != "sealed":
            raise InputError("pressure_pa", "is needed for an open package")
        pressure_pa = device.sealing_pressure_pa
    t_c = _temperature(temperature_c)
    p = np.asarray(pressure_pa, dtype=float)
    if not np.all(np.isfinite(p)) or np.any(p < 0):
        raise InputError("pressure_pa", f"must be finite and >= 0, not {p.min():g}")
    extra = np.asarray(extra_inverse_q, dtype=float)
    if np.any(extra < 0):
        raise InputError("extra_inverse_q", "must be >= 0")
    t_c, p = np.broadcast_arrays(t_c, p)
    t_k = t_c + KELVIN
    f = _f0_hz(m, t_c)
    props = device.material.properties(t_c)

    if package == "sealed":
        n = number_density_per_m3(p, device.sealing_temperature_c + KELVIN)
    else:
        n = number_density_per_m3(p, t_k)
    gas_pressure = n * 1.380649e-23 * t_k

    q: dict[str, np.ndarray | None] = dict.fromkeys(MECHANISMS)
    if m.thermoelastic is not None:
        q["thermoelastic"] = np.broadcast_to(m.thermoelastic.q(props, t_c, f), t_c.shape)
    if m.anchor is not None:
        q["anchor"] = m.anchor.q(t_c)
    if m.surface is not None:
        q["surface"] = m.surface.q(t_c)
    if m.akhiezer_form is not None:
        mat = device.material
        q["akhiezer"] = akhiezer_q(
            mat.density_kg_m3,
            mat.sound_speed_m_s,
            mat.grueneisen,
            props.thermal_conductivity_w_mk,
            f,
            t_k,
            m.akhiezer_form,
        )
    air_by_surface: dict[str, np.ndarray] = {}
    knudsen: dict[str, np.ndarray] = {}
    if m.gas_surfaces:
        omega = 2.0 * np.pi * f
        gas = device.gas.state(n, t_k, omega)
        c = np.zeros(t_c.shape)
        with np.errstate(divide="ignore"):
            for s in m.gas_surfaces:
                c_s = film_damping_n_s_m(s, gas) * air_scale
                c = c + c_s
                air_by_surface[s.name] = _out(m.effective_mass_kg * omega / c_s)
                knudsen[s.name] = _out(np.broadcast_to(film_knudsen(s, gas), t_c.shape))
            q["air"] = m.effective_mass_kg * omega / c

    inverse = {k: 1.0 / v for k, v in q.items() if v is not None}
    if np.any(extra > 0):
        inverse["extra"] = np.broadcast_to(extra, t_c.shape)
    total_inverse = sum(inverse.values(), np.zeros(t_c.shape))
    with np.errstate(divide="ignore", invalid="ignore"):
        q_total = 1.0 / total_inverse
        shares = {k: 100.0 * v / total_inverse for k, v in inverse.items()}
    names = list(inverse)
    if names:
        stacked = np.stack([np.broadcast_to(inverse[k], t_c.shape) for k in names])
        dominant = np.asarray(names)[np.argmax(stacked, axis=0)]
    else:
        dominant = np.full(t_c.shape, "none")
    share_percent: dict[str, np.ndarray | None] = {k: None for k in MECHANISMS}
    share_percent.update(shares)
    q["total"] = q_total
    return Budget(
        temperature_c=_out(t_c),
        pressure_pa=_out(p),
        package=package,
        q={k: (None if v is None else _out(v)) for k, v in q.items()},
        share_percent={k: (None if v is None else _out(v)) for k, v in share_percent.items()},
        dominant=str(dominant) if dominant.ndim == 0 else dominant,
        frequency_hz=_out(f),
        gas_pressure_pa=_out(gas_pressure),
        air_by_surface=air_by_surface,
        knudsen=knudsen,
    )


def _out(a: np.ndarray) -> np.ndarray:
    """0-d arrays become numpy float64 scalars (a float subclass); others are returned as they are."""
    a = np.asarray(a, dtype=float)
    return a[()] if a.ndim == 0 else a

"""Synthetic measured tables: the model, a device's hidden extra loss, gas scale and gauge error, and at
most one model-form deviation the calibration cannot absorb; for testing the findings on a known truth.

    table, truth = synthetic_table(device, deviation="gas_density", seed=3)
    findings, _ = diagnose(*calibrated(table, device))

Deviations (`DEVIATIONS`; the kind a report should name is `EXPECTED_KIND`):
    temperature_trend     an activated extra loss, 1/Q_x(T) ∝ exp(−E_a/(k_B T)), E_a = 0.15 eV
    pressure_shape        the true gaps wider than the device file's (5 -> 8 µm, 2 -> 3 µm): same
                          free-molecular damping, an earlier transition
    squeeze_film          400 squeeze-film plates (100 × 20 µm at 2 µm) the device file does not list
    amplitude_dependence  nonlinear damping, 1/Q × (1 + 0.02·(drive/1 V)²), and a Duffing f0 shift
    gas_density           a sealed package whose gas density grows 0.3 %/K (outgassing)
The default design has the paper's two tests (a sealed temperature sweep at 10 Pa, an open pressure sweep
at 20 °C) and an open temperature sweep on the vacuum plateau, every point at two drive levels.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np

from labq.report.inputs import MeasuredTable, concat, table_from_columns

DEVIATIONS = (None, "temperature_trend", "pressure_shape", "squeeze_film", "amplitude_dependence", "gas_density")
EXPECTED_KIND = {
    None: None,
    "temperature_trend": "temperature_trend",
    "pressure_shape": "pressure_shape",
    "squeeze_film": "pressure_shape",
    "amplitude_dependence": "amplitude_dependence",
    "gas_density": "gas_density",
}
BOLTZMANN_EV = 8.617333e-5


@dataclass(frozen=True)
class Sweep:
    package: str
    temperatures_c: tuple[float, ...]
    pressures_pa: tuple[float, ...]
    repeats: int = 2


PAPER_PRESSURES_PA = (0.017, 0.05, 0.1, 0.3, 1.0, 3.0, 5.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0)
DEFAULT_DESIGN = (
    Sweep("sealed", tuple(float(t) for t in range(-40, 61, 10)), (10.0,), 3),
    Sweep("open", (20.0,), PAPER_PRESSURES_PA, 2),
    Sweep("open", (-40.0, -20.0, 0.0, 20.0, 40.0, 60.0), (0.05,), 2),
)
SEALED_ONLY_DESIGN = DEFAULT_DESIGN[:1]
DRIVE_LEVELS_V = (0.25, 1.0)


def _with_surfaces(device: Any, mode: str, change: Any) -> Any:
    """The device with `change(surfaces list)` applied to `mode`'s gas surfaces in its file data."""
    from labq.model.device import device_from_data

    data = copy.deepcopy(device.data)
    change(data["modes"][mode]["gas_surfaces"])
    data.pop("tolerances", None)
    return device_from_data(data, f"{device.path} (synthetic truth)", device.source_text)


def true_device(device: Any, deviation: str | None, mode: str = "drive") -> Any:
    """The device the synthetic truth is computed with (the model's own unless the gas form deviates)."""
    if deviation == "pressure_shape":

        def widen(surfaces: list[dict[str, Any]]) -> None:
            for s in surfaces:
                if "gap_m" in s:
                    s["gap_m"] = s["gap_m"] * (1.6 if s["gap_m"] >= 4e-6 else 1.5)

        return _with_surfaces(device, mode, widen)
    if deviation == "squeeze_film":

        def add(surfaces: list[dict[str, Any]]) -> None:
            surfaces.append(
                {
                    "name": "stoppers",
                    "motion": "squeeze",
                    "length_m": 100e-6,
                    "width_m": 20e-6,
                    "gap_m": 2e-6,
                    "count": 400,
                }
            )

        return _with_surfaces(device, mode, add)
    return device


def synthetic_table(
    device: Any,
    *,
    deviation: str | None = None,
    seed: int = 0,
    design: tuple[Sweep, ...] = DEFAULT_DESIGN,
    drive_levels_v: tuple[float, ...] = DRIVE_LEVELS_V,
    noise: float = 0.01,
    strength: float = 1.0,
    mode: str = "drive",
    name: str = "synthetic",
) -> tuple[MeasuredTable, dict[str, float]]:
    """Measured points of one device under test, and its hidden truth (x, s, gauge factor, f0 offset)."""
    from labq.model import budget, resonance_frequency_hz

    if deviation not in DEVIATIONS:
        raise ValueError(f"deviation must be one of {DEVIATIONS}, not {deviation!r}")
    rng = np.random.default_rng(seed)
    truth = {
        "extra_inverse_q": float(rng.uniform(0.0, 3e-6)),
        "air_scale": float(max(0.5, rng.normal(1.0, 0.05))),
        "gauge_factor": float(rng.normal(1.0, 0.02)),
        "f0_offset_ppm": float(rng.normal(0.0, 300.0)),
    }
    dev = true_device(device, deviation, mode)
    parts = []
    for sweep in design:
        t_set, p_set, drive = (
            np.array(g, dtype=float).ravel()
            for g in np.meshgrid(sweep.temperatures_c, sweep.pressures_pa, drive_levels_v, indexing="ij")
        )
        t_set, p_set, drive = (np.repeat(a, sweep.repeats) for a in (t_set, p_set, drive))
        t_true = t_set + rng.normal(0.0, 0.05, t_set.shape)
        p_true = p_set * np.exp(rng.normal(0.0, 0.005, p_set.shape))  # the valve holds P to 0.5 %
        if sweep.package == "sealed":  # a sealed package's gas does not change from point to point
            p_true = np.full(p_set.shape, float(np.exp(np.mean(np.log(p_true)))))
        extra = np.full(t_true.shape, truth["extra_inverse_q"])
        if deviation == "temperature_trend":
            t_k = t_true + 273.15
            extra = extra + strength * 1.5e-6 * np.exp(-(0.15 / BOLTZMANN_EV) * (1.0 / t_k - 1.0 / 293.15))
        p_model = p_true
        if deviation == "gas_density" and sweep.package == "sealed":
            p_model = p_true * (1.0 + strength * 3e-3 * (t_true - device.sealing_temperature_c))
        b = budget(dev, mode, t_true, p_model, sweep.package, extra_inverse_q=extra, air_scale=truth["air_scale"])
        inverse = 1.0 / np.asarray(b.q["total"])
        f0 = resonance_frequency_hz(device, mode, t_true) * (1.0 + 1e-6 * truth["f0_offset_ppm"])
        if deviation == "amplitude_dependence":
            inverse = inverse * (1.0 + strength * 0.02 * drive**2)
            f0 = f0 + strength * 5e-3 * drive**2
        q = np.exp(rng.normal(0.0, noise, t_true.shape)) / inverse
        reading = p_true * (truth["gauge_factor"] if sweep.package == "open" else 1.0)
        parts.append(
            table_from_columns(
                len(q),
                device=name,
                mode=mode,
                temperature_c=t_true + rng.normal(0.0, 0.02, t_true.shape),
                temperature_c_set=t_set,
                pressure_pa=reading if sweep.package == "open" else p_set,
                package=sweep.package,
                q=q,
                q_sigma=noise * q,
                source=f"synthetic (seed {seed}, deviation {deviation})",
                drive_v=drive,
                f0_hz=f0 + rng.normal(0.0, 2e-3, f0.shape),
            )
        )
    return concat(parts), truth


def diagnose_synthetic(device: Any, deviation: str | None, seed: int, **kwargs: Any) -> list[Any]:
    """The findings of a report on one synthetic table (compare, calibrate, diagnose; no figures)."""
    from labq.report.calibrate import calibrate
    from labq.report.compare import compare
    from labq.report.findings import diagnose

    table, _ = synthetic_table(device, deviation=deviation, seed=seed, **kwargs)
    models = {"": device}
    cmp = compare(table, models)
    findings, _ = diagnose(cmp, calibrate(cmp, models), models)
    return findings

"""Gas damping of one surface by its kind of motion: slide film, squeeze film, open face.

    slide    c = μ_eff·A/D,  μ_eff = μ/(1 + 2Kn + 0.2·Kn^0.788·e^(−Kn/10)),  Kn = λ/D
             (Couette film; Veijola & Turowski, JMEMS 10, 263 (2001))
    squeeze  c = max(c_Reynolds, c_Bao) for a plate L × W (W ≤ L) moving normal to a gap d0:
             c_Reynolds = μ_eff·L·W³/d0³·G(σ, W/L),  μ_eff = μ/(1 + 9.638·Kn^1.159),  Kn = λ/d0
             (Veijola et al., Sens. Actuators A 48, 239 (1995); ∝ 1/Kn past its fitted Kn ≤ 880), G
             Blech's series (J. Lubr. Technol. 105, 615 (1983)) at the squeeze number
             σ = 12·μ_eff·ω·W²/(P·d0²);
             c_Bao = A·P·sqrt(M/(2πRT))·ℓ/d0, the free-molecular energy-transfer model (Bao et al., JMM 12,
             341 (2002)) with the escape length ℓ = L·W/(L + W) (= W for a long strip)
    open     c = μ_eff·A/δ, the Stokes layer δ = sqrt(2μ/(ρω)) of a face with no wall nearby, with the
             slide film's slip correction at Kn = λ/δ: μ/δ in the continuum, the kinetic free-molecular
             limit P·sqrt(M/(2πRT)) per area when λ ≫ δ (with the kinetic λ)

The model choices (the crossover rule, the escape length, the tabulated Blech series) are explained in
docs/model.md#gas-damping.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

MOTIONS = ("slide", "squeeze", "open")
VEIJOLA_MAX_KNUDSEN = 880.0  # the range of Veijola's squeeze-film fit
GAS_CONSTANT = 8.314462618

# Blech's G(σ) is tabulated per aspect ratio on a log grid and interpolated linearly in log–log
# (error < 1e-4); below the grid G is its σ → 0 value, above it G follows the grid's end slope (→ −3/2,
# the edge-flow limit of a trapped film).
_SIGMA_GRID = np.geomspace(1e-4, 1e5, 800)
_SERIES_TERMS = 500  # odd n = 1 … 999: the tail is below 1e-4 of G across the grid


@dataclass(frozen=True)
class Surface:
    """`count` identical gas films of one kind of motion.

    slide: `area_m2` across the gap `gap_m`; squeeze: a `length_m` × `width_m` plate at `gap_m`;
    open: `area_m2` facing open gas.
    """

    name: str
    area_m2: float
    gap_m: float = 0.0
    count: float = 1.0
    motion: str = "slide"
    length_m: float = 0.0
    width_m: float = 0.0


def slide_film_viscosity_pa_s(viscosity_pa_s: np.ndarray | float, knudsen: np.ndarray | float) -> np.ndarray:
    """Veijola–Turowski slip viscosity of a Couette film; → μ/(2Kn) for Kn ≫ 1."""
    kn = np.asarray(knudsen, dtype=float)
    tail = 0.2 * np.minimum(kn, 1e6) ** 0.788 * np.exp(-np.minimum(kn, 1e6) / 10.0)
    return viscosity_pa_s / (1.0 + 2.0 * kn + tail)


def squeeze_film_viscosity_pa_s(viscosity_pa_s: np.ndarray | float, knudsen: np.ndarray | float) -> np.ndarray:
    """Veijola's rarefied squeeze-film viscosity μ/(1 + 9.638·Kn^1.159), fitted for 0 ≤ Kn ≤ 880; past the
    fit it continues ∝ 1/Kn (damping ∝ P, as in every free-molecular model) instead of Kn^-1.159."""
    kn = np.asarray(knudsen, dtype=float)
    fitted = np.minimum(kn, VEIJOLA_MAX_KNUDSEN)
    with np.errstate(invalid="ignore"):
        beyond = np.maximum(kn / VEIJOLA_MAX_KNUDSEN, 1.0)
    return viscosity_pa_s / (1.0 + 9.638 * fitted**1.159 * beyond)


def free_molecular_shear_per_area(
    pressure_pa: np.ndarray | float, temperature_k: np.ndarray | float, molar_mass_kg_mol: float
) -> np.ndarray:
    """Kinetic free-molecular tangential damping per face, c/A = P·sqrt(M/(2πRT)) (σ_t = 1)."""
    return np.asarray(pressure_pa) * np.sqrt(molar_mass_kg_mol / (2.0 * np.pi * GAS_CONSTANT * temperature_k))


def stokes_depth_m(viscosity_pa_s: np.ndarray, density_kg_m3: np.ndarray, omega_rad_s: np.ndarray) -> np.ndarray:
    """δ = sqrt(2μ/(ρω)): 3.47 mm in air at 10 Pa, 20 °C, 4 kHz (inf in vacuum)."""
    with np.errstate(divide="ignore"):
        return np.sqrt(2.0 * viscosity_pa_s / (np.asarray(density_kg_m3) * omega_rad_s))


def _blech_series(sigma: np.ndarray, aspect: float) -> np.ndarray:
    """G(σ, β) = 12·(64/π⁶)·Σ_{m,n odd} X/(m²n²(X² + (σ/π²)²)), X = β²m² + n², summed over m in closed form.

    Σ_m odd 1/(m²(β²m² + z)) = (1/z)·(π²/8 − (πβ/(4√z))·tanh(π√z/(2β))), z = n² − iσ/π².
    """
    s = np.asarray(sigma, dtype=float)[..., None] / np.pi**2
    n = (2.0 * np.arange(_SERIES_TERMS) + 1.0)[None, :]
    z = n * n - 1j * s
    root = np.sqrt(z)
    w = np.pi * root / (2.0 * aspect)
    e = np.exp(-2.0 * w)  # Re w > 0: the stable form of tanh
    tanh = (1.0 - e) / (1.0 + e)
    inner = (np.pi**2 / 8.0 - np.pi * aspect / (4.0 * root) * tanh) / z
    return 12.0 * 64.0 / np.pi**6 * np.sum(np.real(inner) / (n * n), axis=-1)


@lru_cache(maxsize=64)
def _blech_table(aspect: float) -> tuple[np.ndarray, np.ndarray, float]:
    log_g = np.log(_blech_series(_SIGMA_GRID, aspect))
    log_s = np.log(_SIGMA_GRID)
    end_slope = float((log_g[-1] - log_g[-2]) / (log_s[-1] - log_s[-2]))
    return log_s, log_g, end_slope


def blech_factor(squeeze_number: np.ndarray | float, aspect: float) -> np.ndarray:
    """G of c = μ_eff·L·W³/d0³·G: 1 for a long strip (aspect W/L → 0) and 0.4217 for a square at σ → 0."""
    log_s, log_g, end_slope = _blech_table(float(aspect))
    x = np.log(np.maximum(np.asarray(squeeze_number, dtype=float), 1e-300))
    inside = np.interp(x, log_s, log_g)
    above = log_g[-1] + end_slope * (x - log_s[-1])
    return np.exp(np.where(x > log_s[-1], above, inside))


@dataclass(frozen=True)
class GasState:
    """The gas at each point: what every film formula needs."""

    viscosity_pa_s: np.ndarray
    mean_free_path_m: np.ndarray
    pressure_pa: np.ndarray
    density_kg_m3: np.ndarray
    temperature_k: np.ndarray
    molar_mass_kg_mol: float
    omega_rad_s: np.ndarray | None


def film_damping_n_s_m(surface: Surface, gas: GasState) -> np.ndarray:
    """Damping coefficient c (N·s/m) of all `count` films of `surface`."""
    mu, lam, p = gas.viscosity_pa_s, gas.mean_free_path_m, gas.pressure_pa
    if surface.motion == "slide":
        per = surface.area_m2 / surface.gap_m * slide_film_viscosity_pa_s(mu, lam / surface.gap_m)
        return surface.count * per
    if gas.omega_rad_s is None:
        raise ValueError(f"{surface.motion} film {surface.name!r} needs the angular frequency")
    with np.errstate(divide="ignore", invalid="ignore"):
        if surface.motion == "open":
            delta = stokes_depth_m(mu, gas.density_kg_m3, gas.omega_rad_s)
            per = surface.area_m2 / delta * slide_film_viscosity_pa_s(mu, lam / delta)
            return surface.count * np.where(gas.density_kg_m3 > 0, per, 0.0)
        return surface.count * np.where(p > 0, _squeeze(surface, gas), 0.0)


def _squeeze(surface: Surface, gas: GasState) -> np.ndarray:
    long_m, short_m = max(surface.length_m, surface.width_m), min(surface.length_m, surface.width_m)
    d0 = surface.gap_m
    mu_eff = squeeze_film_viscosity_pa_s(gas.viscosity_pa_s, gas.mean_free_path_m / d0)
    sigma = 12.0 * mu_eff * gas.omega_rad_s * short_m**2 / (gas.pressure_pa * d0**2)
    reynolds = mu_eff * long_m * short_m**3 / d0**3 * blech_factor(sigma, short_m / long_m)
    escape_m = long_m * short_m / (long_m + short_m)
    area = long_m * short_m
    bao = (
        area
        * free_molecular_shear_per_area(gas.pressure_pa, gas.temperature_k, gas.molar_mass_kg_mol)
        * (escape_m / d0)
    )
    return np.maximum(reynolds, bao)


def film_knudsen(surface: Surface, gas: GasState) -> np.ndarray:
    """Kn of the film: λ over its gap, or over the Stokes depth for an open face."""
    with np.errstate(divide="ignore", invalid="ignore"):
        if surface.motion == "open":
            if gas.omega_rad_s is None:
                raise ValueError(f"open face {surface.name!r} needs the angular frequency")
            return gas.mean_free_path_m / stokes_depth_m(gas.viscosity_pa_s, gas.density_kg_m3, gas.omega_rad_s)
        return gas.mean_free_path_m / surface.gap_m

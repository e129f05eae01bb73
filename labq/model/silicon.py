"""Single-crystal silicon properties versus temperature, and the material a device declares.

Fits (docs/model.md#silicon-properties): E(T) from first- and second-order temperature coefficients; α(T) after
Okada & Tokumaru, JAP 56, 314 (1984); K(T) the device-simulator fit to Glassbrenner & Slack, Phys. Rev.
134, A1058 (1964); c_p(T) NIST-JANAF Shomate above 298.15 K, Debye (θ_D = 645 K) below, the Debye
branch scaled to meet Shomate at 298.15 K.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

KELVIN = 273.15
SI_MOLAR_MASS_KG_MOL = 28.0855e-3
GAS_CONSTANT = 8.314462618
DEBYE_TEMPERATURE_K = 645.0

_SHOMATE = (22.81719, 3.899510, -0.082885, 0.042111, -0.354063)
_GL_X, _GL_W = np.polynomial.legendre.leggauss(48)


def thermal_expansion_per_k(temperature_k: np.ndarray | float) -> np.ndarray:
    """Okada–Tokumaru α(T) (valid 120–1500 K): 2.510 ppm/K at 20 °C."""
    t = np.asarray(temperature_k, dtype=float)
    return (3.725 * (1.0 - np.exp(-5.88e-3 * (t - 124.0))) + 5.548e-4 * t) * 1e-6


def thermal_conductivity_w_mk(temperature_k: np.ndarray | float) -> np.ndarray:
    """K(T) = 1/(0.03 + 1.56e-3 T + 1.65e-6 T²) W/(cm K), in W/(m K): 159 at 20 °C."""
    t = np.asarray(temperature_k, dtype=float)
    return 100.0 / (0.03 + 1.56e-3 * t + 1.65e-6 * t * t)


def _shomate_j_kgk(t: np.ndarray) -> np.ndarray:
    a, b, c, d, e = _SHOMATE
    s = t / 1000.0
    return (a + b * s + c * s * s + d * s**3 + e / (s * s)) / SI_MOLAR_MASS_KG_MOL


def _debye_j_kgk(t: np.ndarray) -> np.ndarray:
    """Debye heat capacity 9R (T/θ)³ ∫₀^{θ/T} x⁴eˣ/(eˣ−1)² dx, by 48-point Gauss–Legendre quadrature."""
    upper = DEBYE_TEMPERATURE_K / t
    x = 0.5 * upper[..., None] * (_GL_X + 1.0)
    ex = np.exp(-x)
    integrand = x**4 * ex / (1.0 - ex) ** 2
    integral = 0.5 * upper * np.sum(_GL_W * integrand, axis=-1)
    return 9.0 * GAS_CONSTANT * integral / upper**3 / SI_MOLAR_MASS_KG_MOL


_JOIN_K = 298.15
_DEBYE_SCALE = float(_shomate_j_kgk(np.array(_JOIN_K)) / _debye_j_kgk(np.array([_JOIN_K]))[0])
# The Debye branch is tabulated once (600 log-spaced points, 10–298.15 K, interpolation error < 1e-4) so
# that large arrays cost an interpolation, not a quadrature each; below 10 K c_p follows the T³ law.
_GRID_K = np.geomspace(10.0, _JOIN_K, 600)
_GRID_CP = _DEBYE_SCALE * _debye_j_kgk(_GRID_K)


def specific_heat_j_kgk(temperature_k: np.ndarray | float) -> np.ndarray:
    """c_p(T) of silicon: 711.8 J/(kg K) at 298 K, about 623 at −40 °C."""
    t = np.asarray(temperature_k, dtype=float)
    debye = np.interp(t, _GRID_K, _GRID_CP)
    debye = np.where(t < _GRID_K[0], _GRID_CP[0] * (t / _GRID_K[0]) ** 3, debye)
    return np.where(t < _JOIN_K, debye, _shomate_j_kgk(np.maximum(t, _JOIN_K)))


@dataclass(frozen=True)
class Properties:
    """Material properties at one or many temperatures (floats or arrays that broadcast)."""

    density_kg_m3: float
    youngs_modulus_pa: np.ndarray | float
    thermal_expansion_per_k: np.ndarray | float
    thermal_conductivity_w_mk: np.ndarray | float
    specific_heat_j_kgk: np.ndarray | float


@dataclass(frozen=True)
class Material:
    """A device's structural material: stated values at `reference_temperature_c` (the paper's Table 1).

    With `temperature_dependent`, E, α, K and c_p follow the fits above, each scaled so that it equals
    the stated value at the reference temperature (doping and thin layers shift the absolute values,
    e.g. the paper's K = 130 W/(m K) against 159 for pure bulk silicon, but not much the shape).
    """

    density_kg_m3: float
    youngs_modulus_pa: float
    thermal_expansion_per_k: float
    thermal_conductivity_w_mk: float
    specific_heat_j_kgk: float
    sound_speed_m_s: float
    grueneisen: float
    tce_ppm_per_k: float
    tce2_ppb_per_k2: float = 0.0
    temperature_dependent: bool = False
    reference_temperature_c: float = 20.0

    def properties(self, temperature_c: np.ndarray | float) -> Properties:
        """The properties at `temperature_c` (constant Table-1 values unless temperature-dependent)."""
        if not self.temperature_dependent:
            return Properties(
                self.density_kg_m3,
                self.youngs_modulus_pa,
                self.thermal_expansion_per_k,
                self.thermal_conductivity_w_mk,
                self.specific_heat_j_kgk,
            )
        t_k = np.asarray(temperature_c, dtype=float) + KELVIN
        ref_k = np.asarray(self.reference_temperature_c + KELVIN)
        dt = t_k - ref_k
        e_ratio = 1.0 + self.tce_ppm_per_k * 1e-6 * dt + self.tce2_ppb_per_k2 * 1e-9 * dt**2
        return Properties(
            self.density_kg_m3,
            self.youngs_modulus_pa * e_ratio,
            self.thermal_expansion_per_k * (thermal_expansion_per_k(t_k) / thermal_expansion_per_k(ref_k)),
            self.thermal_conductivity_w_mk * (thermal_conductivity_w_mk(t_k) / thermal_conductivity_w_mk(ref_k)),
            self.specific_heat_j_kgk * (specific_heat_j_kgk(t_k) / specific_heat_j_kgk(ref_k)),
        )

    def frequency_tc_ppm_per_k(self) -> float:
        """TCf of a flexure–mass resonator, (TCE + α)/2, at the reference temperature (≈ −31 ppm/K)."""
        return 0.5 * (self.tce_ppm_per_k + self.thermal_expansion_per_k * 1e6)

    def frequency_tc2_ppb_per_k2(self) -> float:
        """Second-order TCf of a flexure–mass resonator: f ∝ sqrt(E(T)·(1 + αΔT)) (k ∝ E·w³t/L³ grows
        with the dimensions, the mass does not), so TCf2 = (TCE2 + α·TCE)/2 − (TCE + α)²/8."""
        tce, tce2, alpha = self.tce_ppm_per_k * 1e-6, self.tce2_ppb_per_k2 * 1e-9, self.thermal_expansion_per_k
        return 1e9 * (0.5 * (tce2 + alpha * tce) - (tce + alpha) ** 2 / 8.0)

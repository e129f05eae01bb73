"""Phase versus frequency: the arctan fit of Petersan & Anlage (JAP 84, 3392, 1998), a cross-check.

    φ(f) = φ0 − s·atan(2(f − f0)/Γ),   Q = f0/Γ

fitted to the phase of the response after the complex background is removed (the background of the
complex Lorentzian fit: a phase fit cannot absorb it). Each point is weighted by the resonance's modulus
there, since the phase noise is σ/|H|; wrapped differences avoid unwrapping through noisy tails.
"""

from __future__ import annotations

import math

import numpy as np

from labq.fit import checks
from labq.fit.flags import POOR_FIT, FitError
from labq.fit.lorentzian import require_resonance, solve_lorentzian, sweep_flags
from labq.results import FitResult


def _wrap(x: np.ndarray) -> np.ndarray:
    return (x + np.pi) % (2 * np.pi) - np.pi


def fit_phase(frequency_hz: object, response: object, *, settle_s: float | None = None) -> FitResult:
    """Q from the phase of the background-free response (a full arctan fit, not a slope)."""
    from scipy.optimize import least_squares

    f, z = checks.axis_and_response(frequency_hz, response, "frequency_hz", checks.MIN_SWEEP_POINTS)
    sol = solve_lorentzian(f, z)
    require_resonance(f, z, sol)
    zr = z - sol.background_at(f)
    weight = np.abs(sol.resonance_at(f))
    phase = np.angle(zr)
    fc, h = sol.centre_hz, 0.5 * (f[-1] - f[0])
    u = (f - fc) / h
    s = sol.sense

    def width_of(p: np.ndarray) -> float:
        # clamped: a trial step of LM may try a width of e^800 (OverflowError), or 0
        return math.exp(min(max(float(p[2]), -700.0), 700.0))

    def model(p: np.ndarray) -> np.ndarray:
        return p[0] - s * np.arctan(2 * (u - p[1]) / width_of(p))

    def residual(p: np.ndarray) -> np.ndarray:
        return weight * _wrap(phase - model(p))

    def jacobian(p: np.ndarray) -> np.ndarray:
        g = width_of(p)
        x = 2 * (u - p[1]) / g
        dx = s / (1 + x * x)
        # ∂r/∂p = −w ∂model/∂p
        return -weight[:, None] * np.stack([np.ones_like(u), dx * 2 / g, dx * x], axis=1)

    p0 = np.array([float(np.angle(sol.amplitude)), (sol.f0_hz - fc) / h, math.log(sol.linewidth_hz / h)])
    fit = least_squares(residual, p0, jac=jacobian, method="lm", xtol=1e-12, ftol=1e-12)
    if not fit.success or not np.all(np.isfinite(fit.x)):
        raise FitError(f"the phase fit did not converge: {fit.message}")
    j = fit.jac
    dof = f.size - 3
    cost = float(fit.fun @ fit.fun)
    s2 = cost / dof
    try:
        cov = np.linalg.inv(j.T @ j) * s2
    except np.linalg.LinAlgError:
        raise FitError("the phase fit is degenerate (singular Jacobian)") from None
    u0, gamma = float(fit.x[1]), math.exp(float(fit.x[2]))
    f0, width = fc + h * u0, h * gamma
    q = f0 / width
    # ln Q = ln f0 − ln Γ; ∂/∂u0 = h/f0, ∂/∂ln γ = −1
    grad = np.array([0.0, h / f0, -1.0])
    q_sigma = q * math.sqrt(max(float(grad @ cov @ grad), 0.0))
    d = np.diff(fit.fun)
    sigma_t = float(np.sqrt(np.mean(d * d) / 2)) if d.size else float("nan")
    chi2 = checks.reduced_chi2(s2, sigma_t)
    snr = abs(sol.amplitude) / sigma_t if sigma_t > 0 else math.inf
    flags = sweep_flags(f, f0, width, q, q_sigma, snr, settle_s)
    if checks.poor_fit(chi2, dof):
        flags.append(POOR_FIT)
    return FitResult(
        "phase",
        f0,
        h * math.sqrt(max(cov[1, 1], 0.0)),
        q,
        q_sigma,
        chi2,
        int(f.size),
        tuple(flags),
        {
            "linewidth_hz": width,
            "phase_rad": float(fit.x[0]),
            "noise_sigma": sigma_t,
            "snr": snr,
            "q_lorentzian": sol.q,
        },
    )

"""A ring-down fit for a resonance moving at a known rate (a ramp): the model of `labq.fit.fit_ringdown`
with the phase's chirp π·β·t² fixed to a predicted β.

    fit = fit_ringdown_chirped(t, z, demod_hz, beta_hz_per_s, time_constant_s=T, filter_order=4)

The envelope is de-chirped (× e^{−iπβt²}) and fitted by variable projection with the same decay basis;
what does not move with f0 — the constant the envelope decays toward (an SR830's 4 mV drive floor) and
the lock-in filter's transient — is de-chirped with it, so it enters as the chirped rows it has become
instead of a constant (a constant there biases Q by ~0.5 % at 0.8 °C/min). The fit's f0 is f0 at the
drive cut. An interim wrapper of the fit's own pieces for the ramp, until `fit_ringdown` fits the chirp
itself (issue 17's drift-aware ring-down).
"""

from __future__ import annotations

import math

import numpy as np

from labq.fit import FitError, checks, varpro
from labq.fit.ringdown import POOR_FIT, _basis, _start, filter_transient_rows, transient_s
from labq.results import FitResult


def fit_ringdown_chirped(
    time_s: object,
    envelope: object,
    demod_hz: float,
    beta_hz_per_s: float,
    *,
    time_constant_s: float | None = None,
    filter_order: int | None = None,
) -> FitResult:
    """Q and f0 (at t = 0, the drive cut) from a ring-down whose f0 moves at `beta_hz_per_s`."""
    t, z = checks.axis_and_response(time_s, envelope, "time_s", checks.MIN_RINGDOWN_SAMPLES)
    drop = transient_s(time_constant_s, filter_order)
    keep = t >= t[0] + drop if drop else np.ones(t.size, dtype=bool)
    if np.count_nonzero(keep) < checks.MIN_RINGDOWN_SAMPLES:
        raise FitError(f"only {np.count_nonzero(keep)} sample(s) left after the lock-in transient ({drop:.3g} s)")
    t, z = t[keep], z[keep]
    turn = np.exp(-1j * math.pi * beta_hz_per_s * t * t)
    z = z * turn
    t0, span = float(t[0]), float(t[-1] - t[0])
    v = (t - t0) / span
    transient = filter_transient_rows(t, time_constant_s, filter_order) if drop else None
    still = turn[None, :] if transient is None else np.vstack([turn[None, :], transient * turn[None, :]])
    basis = _basis(v, still, constant=False)
    cands = _start(v, z)
    sol = varpro.solve(
        z,
        basis,
        min(cands, key=lambda th: varpro.cost_at(z, basis, th)),
        bounds=lambda th: bool(-50.0 < th[0] < 5000.0),
    )
    k, w = float(sol.theta[0]), float(sol.theta[1])
    if not (sol.converged and k > 0):
        raise FitError("the de-chirped envelope does not decay: not a ring-down")
    rows, drows = basis(sol.theta)
    a = sol.coef[0]
    n_lin = rows.shape[0]
    jac = np.empty((2 * n_lin + 2, v.size), dtype=complex)
    jac[: 2 * n_lin] = varpro.complex_rows(rows)
    jac[2 * n_lin :] = a * drows[:, 0]
    cov, s2 = varpro.covariance(jac, sol.cost, v.size)
    g, rho1 = checks.filtered_noise_correlation(float(np.median(np.diff(t))), time_constant_s, filter_order)
    if not checks.neighbour_correlation(sol.residual) > 0.5 * rho1:
        g, rho1 = 1.0, 0.0
    cov = cov[2 * n_lin :, 2 * n_lin :] * g
    tau = span / k
    detuning = w / (2 * math.pi * span)  # at the drive cut: the chirp was removed about t = 0
    f0 = float(demod_hz) + detuning
    q = math.pi * f0 * tau
    grad = np.array([-1.0 / k, 1.0 / (2 * math.pi * span * f0)])
    q_sigma = q * math.sqrt(max(float(grad @ cov @ grad), 0.0))
    f0_sigma = math.sqrt(max(cov[1, 1], 0.0)) / (2 * math.pi * span)
    sigma_n = checks.difference_noise_sigma(sol.residual) / math.sqrt(max(1.0 - rho1, 1e-12))
    chi2 = checks.reduced_chi2(s2, sigma_n)
    flags = [POOR_FIT] if checks.poor_fit(chi2, int((2 * v.size - jac.shape[0]) / g)) else []
    return FitResult(
        method="ringdown",
        f0_hz=f0,
        f0_sigma_hz=f0_sigma,
        q=q,
        q_sigma=q_sigma,
        chi2_red=chi2,
        n=int(v.size),
        flags=tuple(flags),
        extra={
            "tau_s": tau,
            "detuning_hz": detuning,
            "demod_hz": float(demod_hz),
            "amplitude": abs(a),
            "dechirp_hz_per_s": float(beta_hz_per_s),
            "start_s": t0,
            "dropped_s": drop,
            "record_s": span,
            "noise_sigma": sigma_n,
            "noise_correlation": g,
        },
    )

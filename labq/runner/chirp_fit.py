"""A ring-down fit for a resonance moving at a known rate (a ramp): the model of `labq.fit.fit_ringdown`
with the phase's chirp π·β·t² fixed to a predicted β, and the drive floor's response at the moving detuning.

    fit = fit_ringdown_chirped(t, z, demod_hz, beta_hz_per_s, time_constant_s=T, filter_order=4)

The envelope A obeys dA/dt = −(γ/2 − iΔ(t))·A + u (docs/campaigns.md#the-drive-floor): after the cut the
drive is not off but an SR830's 4 mV floor u, while the detuning Δ(t) = Δ0 + 2πβt moves (0.2 linewidth
over a 3τ record at 0.8 °C/min). The solution is a free decay plus the floor's response

    A(t) = a·e^{−γt/2 + iΔ0·t + iπβt²} + u·S(t),   S(t) = ∫_0^∞ exp(−(γ/2 − iΔ(t))s − iπβs²) ds,

S exact (a Faddeeva function), with a and u complex and linear. S is neither a constant nor the
quasi-static 1/(γ/2 − iΔ(t)) (off by ~13 % of the floor here: 2πβ/(γ/2)² ≈ 0.13); the lock-in filter
delays it by n·T. The lock-in's own transient enters as the rows it is, and the fit's f0 is f0 at the
drive cut. An interim fit for the ramp, until `fit_ringdown` fits the chirp with the floor itself.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import erfcx

from labq.fit import FitError, checks, varpro
from labq.fit.ringdown import filter_transient_rows, ringdown_flags, start_candidates, transient_s
from labq.results import FitResult

SERIES_LIMIT = 1e-3  # |q/p²| below this: the asymptotic series of S (4 terms, error < 1e-9 relative)
SETTLE_TIME_CONSTANTS = 2.0  # samples dropped after the cut, in filter time constants (see `dropped_s`)


def chirped_response(p: np.ndarray, chirp: float) -> tuple[np.ndarray, np.ndarray]:
    """S(p) = ∫_0^∞ e^{−p·s − i·chirp·s²} ds and dS/dp, for Re p > 0 and a real `chirp` (π·β in the
    time unit of p): the steady response of dA/dt = −p(t)·A + 1 while p moves as −2i·chirp per unit time.

    Closed form √π/(2√q)·erfcx(p/(2√q)) with q = i·chirp (Abramowitz & Stegun 7.4.2, continued to
    imaginary q), and dS/dp = −(1 − p·S)/(2q) (from integrating d/ds e^{−ps−qs²}); for a small chirp the
    asymptotic series S = (1 − 2r + 12r² − 120r³)/p, r = q/p², which avoids the cancellation."""
    p = np.asarray(p, dtype=complex)
    q = 1j * float(chirp)
    r = q / (p * p)
    if chirp == 0 or float(np.max(np.abs(r))) < SERIES_LIMIT:
        s = (1.0 - 2.0 * r + 12.0 * r * r - 120.0 * r**3) / p
        ds = -(1.0 - 6.0 * r + 60.0 * r * r - 840.0 * r**3) / (p * p)
        return s, ds
    root = np.sqrt(q)
    s = math.sqrt(math.pi) / (2.0 * root) * erfcx(p / (2.0 * root))
    return s, -(1.0 - p * s) / (2.0 * q)


def floor_response(time_s: np.ndarray, decay_per_s: float, detuning_rad_s: float, beta_hz_per_s: float) -> np.ndarray:
    """The envelope's exact steady response S(t) (in seconds) to a unit drive at the demodulation
    frequency while the detuning moves as Δ0 + 2πβt: `decay_per_s` = γ/2 = 1/τ."""
    t = np.asarray(time_s, dtype=float)
    p = decay_per_s - 1j * (detuning_rad_s + 2.0 * math.pi * beta_hz_per_s * t)
    return chirped_response(p, math.pi * beta_hz_per_s)[0]


def _basis(
    v: np.ndarray,
    span: float,
    t: np.ndarray,
    beta_hz_per_s: float,
    filter_s: float,
    order: int,
    extra: np.ndarray | None,
    free_chirp: bool,
):
    """Rows [e^{(−k+iw)v + i·c·(t/span)²}·G(t), S(t − n·T)·e^{−iπβt²}, extra...] of the envelope
    de-chirped by `beta_hz_per_s`, with the derivatives of the first two by θ = (k, w[, c]): k = span·γ/2,
    w = span·Δ0 (Δ0 at the cut), c = π·δβ·span² the chirp's correction when `free_chirp` (else 0).

    The lock-in's n-pole filter (T = `filter_s`) passes the decay e^{∫s}, s(t) = −γ/2 + iΔ(t), with the
    gain G(t) = (1 + s(t)·T)^−n at its moving detuning (adiabatically: the next term is T²·2πβ, a
    constant here), which is the n·T delay of its phase and a magnitude that moves with Δ (~5e-4 in Q at
    0.6 linewidth if left out); the floor's slow response it only delays by n·T."""
    turn = np.exp(-1j * math.pi * beta_hz_per_s * t * t)
    u2 = (t / span) ** 2
    n_extra = 0 if extra is None else extra.shape[0]
    fixed = np.empty((2 + n_extra, v.size), dtype=complex)
    if n_extra:
        fixed[2:] = extra

    def floor_row(k: float, w: float, beta: float) -> tuple[np.ndarray, np.ndarray]:
        sweep = 2.0 * math.pi * beta * span  # the detuning's motion per second, in units of 1/span
        s, ds = chirped_response((k - 1j * w) - 1j * sweep * (t - order * filter_s), math.pi * beta * span * span)
        return s * turn, ds * turn

    def basis(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k, w = float(theta[0]), float(theta[1])
        c = float(theta[2]) if free_chirp else 0.0
        beta = beta_hz_per_s + c / (math.pi * span * span)
        rows = fixed.copy()
        rows[0] = np.exp(np.maximum(-k * v, -300.0) + 1j * (w * v + c * u2))
        d = np.empty((3 if free_chirp else 2, 2, v.size), dtype=complex)
        d[0, 0] = -v
        d[1, 0] = 1j * v
        if free_chirp:
            d[2, 0] = 1j * u2
        if filter_s:
            sT = (-k + 1j * (w + 2.0 * math.pi * beta * span * t)) * (filter_s / span)
            rows[0] *= (1.0 + sT) ** -order
            dlog = order * (filter_s / span) / (1.0 + sT)  # ∂ ln G/∂k; ∂/∂w = −i·that, ∂/∂c = −2i·t/span·that
            d[0, 0] += dlog
            d[1, 0] -= 1j * dlog
            if free_chirp:
                d[2, 0] -= 2j * (t / span) * dlog
        d[:, 0] *= rows[0]
        rows[1], ds = floor_row(k, w, beta)
        d[0, 1] = ds
        d[1, 1] = -1j * ds
        if free_chirp:  # the floor's dependence on the chirp, by a central difference
            h = 1e-4 * max(abs(beta), 1e-6)
            up, down = floor_row(k, w, beta + h)[0], floor_row(k, w, beta - h)[0]
            d[2, 1] = (up - down) / (2.0 * h * math.pi * span * span)
        return rows, d

    return basis


def dropped_s(time_s: np.ndarray, time_constant_s: float | None, filter_order: int | None) -> float:
    """How much of the record after the cut the fit leaves out: `SETTLE_TIME_CONSTANTS`·T where the
    filter's transient rows are fitted, else the full settling time of `transient_s` (10 T for 4 poles).

    The rows t^j·e^{−t/T} span every state the n-pole filter can be in, so whatever it held at the cut
    (the driven envelope, still rising) is fitted, not waited out; 2 T keeps a sample's timing
    uncertainty at the cut out of the record. The ring-down's best samples are its first: dropping 10 T
    (0.3 τ at T = τ/30) cost ~20 % of σ_Q on the ramp's records (benchmarks/campaign_time.py --modes d)."""
    full = transient_s(time_constant_s, filter_order)
    t = np.asarray(time_s, dtype=float)
    if not full or filter_transient_rows(t, time_constant_s, filter_order) is None:
        return full
    return min(full, SETTLE_TIME_CONSTANTS * float(time_constant_s))


def fit_ringdown_chirped(
    time_s: object,
    envelope: object,
    demod_hz: float,
    beta_hz_per_s: float,
    *,
    time_constant_s: float | None = None,
    filter_order: int | None = None,
    rate_sigma_hz_per_s: float | None = None,
) -> FitResult:
    """Q and f0 (at t = 0, the drive cut) from a ring-down whose f0 moves at about `beta_hz_per_s`,
    decaying toward the drive floor's response at the moving detuning.

    Q follows an error of the rate through the floor (~0.05 % of Q per 1 % of β at 0.5 linewidth of
    detuning), so the rate is fitted too, with `beta_hz_per_s` ± `rate_sigma_hz_per_s` as a Gaussian
    prior (the linearised update of the free fit: θ − C·c/(C_cc + σ_c²), C − C·Cᵀ/(C_cc + σ_c²)); Q's σ
    includes what the rate's remaining uncertainty contributes. `rate_sigma_hz_per_s` 0: the rate held
    at `beta_hz_per_s`; None: fitted freely."""
    t, z = checks.axis_and_response(time_s, envelope, "time_s", checks.MIN_RINGDOWN_SAMPLES)
    drop = dropped_s(t, time_constant_s, filter_order)
    keep = t >= t[0] + drop if drop else np.ones(t.size, dtype=bool)
    if np.count_nonzero(keep) < checks.MIN_RINGDOWN_SAMPLES:
        raise FitError(f"only {np.count_nonzero(keep)} sample(s) left after the lock-in transient ({drop:.3g} s)")
    t, z = t[keep], z[keep]
    turn = np.exp(-1j * math.pi * beta_hz_per_s * t * t)
    z = z * turn
    t0, span = float(t[0]), float(t[-1] - t[0])
    v = (t - t0) / span
    order = int(filter_order or 1)
    filter_s = float(time_constant_s or 0.0)
    transient = filter_transient_rows(t, time_constant_s, filter_order) if drop else None
    extra = None if transient is None else transient * turn[None, :]
    fixed_basis = _basis(v, span, t, beta_hz_per_s, filter_s, order, extra, False)
    cands = [th for th in start_candidates(v, z) if th[0] > 0] or [np.array([3.0, 0.0])]
    sol = varpro.solve(
        z,
        fixed_basis,
        min(cands, key=lambda th: varpro.cost_at(z, fixed_basis, th)),
        bounds=lambda th: bool(0.0 < th[0] < 5000.0),
    )
    basis = fixed_basis
    if rate_sigma_hz_per_s != 0 and sol.converged and sol.theta[0] > 0:
        basis = _basis(v, span, t, beta_hz_per_s, filter_s, order, extra, True)
        sol = varpro.solve(z, basis, np.r_[sol.theta, 0.0], bounds=lambda th: bool(0.0 < th[0] < 5000.0))
    if not (sol.converged and sol.theta[0] > 0):
        raise FitError("the de-chirped envelope does not decay: not a ring-down")
    rows, drows = basis(sol.theta)
    n_lin = rows.shape[0]
    jac = np.empty((2 * n_lin + drows.shape[0], v.size), dtype=complex)
    jac[: 2 * n_lin] = varpro.complex_rows(rows)
    jac[2 * n_lin :] = np.tensordot(sol.coef[:2], drows, axes=([0], [1]))
    n = v.size
    a_mat = varpro.real_gram(jac)
    try:
        a_inv = np.linalg.inv(a_mat)
    except np.linalg.LinAlgError as exc:
        raise FitError("the ring-down model is degenerate on this record") from exc
    dt_s = float(np.median(np.diff(t)))
    g, rho1 = checks.filtered_noise_correlation(dt_s, time_constant_s, filter_order)
    if checks.neighbour_correlation(sol.residual) > 0.5 * rho1 and rho1 > 0:
        rho = checks.filtered_noise_autocorrelation(dt_s, time_constant_s, filter_order)
        flat = np.ascontiguousarray(jac)
        b_mat = flat.view(float) @ np.ascontiguousarray(checks.correlate_rows(flat, rho)).view(float).T
    else:
        g, rho1, rho, b_mat = 1.0, 0.0, np.ones(1), a_mat
    trace_pr = float(np.trace(a_inv @ b_mat))
    dof = 2 * n - trace_pr
    s2 = sol.cost / dof if dof > 0 else math.nan
    cov = (a_inv @ b_mat @ a_inv * s2)[2 * n_lin :, 2 * n_lin :]  # the sandwich: least squares on correlated noise
    theta = np.array(sol.theta, dtype=float)
    scale = math.pi * span * span  # c = π·δβ·span²
    if theta.size > 2 and rate_sigma_hz_per_s is not None:  # the prior on the rate: c ~ N(0, σ_c²)
        gain = cov[:, 2] / (cov[2, 2] + (rate_sigma_hz_per_s * scale) ** 2)
        theta = theta - gain * theta[2]
        cov = cov - np.outer(gain, cov[2, :])
    k, w = float(theta[0]), float(theta[1])
    if not k > 0:
        raise FitError("the de-chirped envelope does not decay: not a ring-down")
    tau = span / k
    detuning = w / (2 * math.pi * span)  # at the cut: the filter's delay is in the model (G)
    f0 = float(demod_hz) + detuning
    q = math.pi * f0 * tau
    grad = np.zeros(cov.shape[0])
    grad[:2] = -1.0 / k, 1.0 / (2 * math.pi * span * f0)
    q_sigma = q * math.sqrt(max(float(grad @ cov @ grad), 0.0))
    f0_sigma = math.sqrt(max(cov[1, 1], 0.0)) / (2 * math.pi * span)
    sigma_n = checks.difference_noise_sigma(sol.residual) / math.sqrt(max(1.0 - rho1, 1e-12))
    chi2 = checks.reduced_chi2(s2, sigma_n)
    dof_eff = dof**2 / (2 * n * (1 + 2 * float(np.sum(rho[1:] ** 2))))
    snr = abs(sol.coef[0]) / sigma_n if sigma_n > 0 else math.inf
    flags = ringdown_flags(tau, span, time_constant_s, snr, q, q_sigma, chi2, dof_eff)
    chirp_hz_per_s = float(beta_hz_per_s) + (float(theta[2]) / scale if theta.size > 2 else 0.0)
    chirp_sigma = math.sqrt(max(cov[2, 2], 0.0)) / scale if theta.size > 2 else 0.0
    floor = complex(sol.coef[1]) / span  # the floor's drive u, in envelope units per second
    return FitResult(
        method="ringdown",
        f0_hz=f0,
        f0_sigma_hz=f0_sigma,
        q=q,
        q_sigma=q_sigma,
        chi2_red=chi2,
        n=int(n),
        flags=tuple(flags),
        extra={
            "tau_s": tau,
            "detuning_hz": detuning,
            "demod_hz": float(demod_hz),
            "amplitude": abs(sol.coef[0]),
            "dechirp_hz_per_s": float(beta_hz_per_s),
            "chirp_hz_per_s": chirp_hz_per_s,
            "chirp_sigma_hz_per_s": chirp_sigma,
            "floor_drive_re": floor.real,  # u: the floor response is u·S(t), S in seconds
            "floor_drive_im": floor.imag,
            "start_s": t0,
            "dropped_s": drop,
            "record_s": span,
            "noise_sigma": sigma_n,
            "noise_correlation": g,
            "dof_effective": dof_eff,
        },
    )

"""Input checks shared by the estimators, and the residual diagnostics (noise level, reduced χ²)."""

from __future__ import annotations

import math

import numpy as np

from labq.fit.flags import FitError

MIN_SWEEP_POINTS = 6  # 8 real parameters need 2n > 8 residuals and some to spare
MIN_RINGDOWN_SAMPLES = 5  # 6 real parameters


def _finite_1d(values: object, name: str, *, complex_ok: bool) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=complex if complex_ok else float)
    except (TypeError, ValueError):
        raise FitError(f"{name} is not numeric") from None
    if arr.ndim != 1:
        raise FitError(f"{name} must be one-dimensional, got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        raise FitError(
            f"{name} has {int(bad.sum())} non-finite value(s) (NaN or inf), first at index {int(np.argmax(bad))}"
        )
    return arr


def axis_and_response(axis: object, response: object, axis_name: str, minimum: int) -> tuple[np.ndarray, np.ndarray]:
    """Check a real axis and a complex response: same length, finite, enough points, not flat; sorted."""
    x = _finite_1d(axis, axis_name, complex_ok=False)
    z = _finite_1d(response, "response", complex_ok=True)
    if x.shape != z.shape:
        raise FitError(f"{axis_name} has {x.size} values but the response has {z.size}")
    if x.size < minimum:
        raise FitError(f"{x.size} point(s): at least {minimum} are needed")
    if np.ptp(x) <= 0:
        raise FitError(f"{axis_name} does not vary: all points at {x[0]:g}")
    if axis_name.endswith("_hz") and x.min() <= 0:  # a negative frequency gives a negative "Q"
        raise FitError(f"{axis_name} must be > 0 Hz, not {x.min():g} (first at index {int(np.argmin(x))})")
    if np.ptp(z.real) == 0 and np.ptp(z.imag) == 0:
        raise FitError("the response is flat (every point equal): nothing to fit")
    order = np.argsort(x, kind="stable")
    return x[order], z[order]


def difference_noise_sigma(residual: np.ndarray) -> float:
    """Noise per quadrature from successive differences of the residuals (independent of s²)."""
    d = np.diff(residual)
    return float(np.sqrt(np.mean(np.abs(d) ** 2) / 4.0)) if d.size else float("nan")


def reduced_chi2(s2: float, noise_sigma: float) -> float:
    """Residual variance per quadrature over the independent noise variance."""
    return float(s2 / noise_sigma**2) if noise_sigma > 0 else float("nan")


def poor_fit(chi2_red: float, dof: int) -> bool:
    """χ²_red beyond what noise explains: over 1.5 and 5 standard deviations of its null spread."""
    return bool(np.isfinite(chi2_red) and chi2_red > 1.0 + max(0.5, 5.0 * np.sqrt(2.0 / max(dof, 1))))


def neighbour_correlation(residual: np.ndarray) -> float:
    """The lag-1 correlation coefficient of complex residuals (≈ 0 for white noise)."""
    r = residual - residual.mean()
    power = float(np.vdot(r, r).real)
    return float(np.vdot(r[:-1], r[1:]).real / power) if power > 0 and r.size > 2 else 0.0


def filtered_noise_autocorrelation(dt_s: float, time_constant_s: float | None, filter_order: int | None) -> np.ndarray:
    """ρ(k·dt) for k = 0, 1, ... until it falls under 1e-9: the output autocorrelation of white noise
    behind an n-stage RC filter (the Matérn form in `filtered_noise_correlation`); [1.0] with no filter."""
    if not time_constant_s or not dt_s > 0:
        return np.ones(1)
    p = max(1, int(filter_order or 1)) - 1
    coef = [math.factorial(p + i) / (math.factorial(i) * math.factorial(p - i)) for i in range(p + 1)]
    norm = math.factorial(p) / math.factorial(2 * p)
    step = dt_s / float(time_constant_s)
    out = [1.0]
    k = 1
    while k < 1_000_000:
        x = k * step
        r = math.exp(-x) * norm * sum(c * (2 * x) ** (p - i) for i, c in enumerate(coef))
        if r < 1e-9:
            break
        out.append(r)
        k += 1
    return np.asarray(out)


def correlate_rows(rows: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """R·row for each row, R the symmetric Toeplitz correlation matrix of `rho` (rows of length n)."""
    if rho.size == 1:
        return rows.copy()
    # One FFT convolution with the two-sided kernel (numpy's FFT: scipy.signal's import costs more than
    # the ring-down fits that call this).
    kernel = np.r_[rho[:0:-1], rho]
    m, n = rho.size - 1, rows.shape[1]
    size = 1 << (n + 2 * m - 1).bit_length()
    spectrum = np.fft.rfft(kernel, size)
    if np.iscomplexobj(rows):
        full = np.fft.ifft(np.fft.fft(rows, size, axis=1) * np.r_[spectrum, spectrum[-2:0:-1].conj()], axis=1)
    else:
        full = np.fft.irfft(np.fft.rfft(rows, size, axis=1) * spectrum, size, axis=1)
    return full[:, m : m + n]


def filtered_noise_correlation(
    dt_s: float, time_constant_s: float | None, filter_order: int | None
) -> tuple[float, float]:
    """White noise behind an n-stage RC filter (a lock-in's output), sampled every `dt_s`.

    Returns (g, ρ1): g = 1 + 2 Σ_k ρ(k·dt), the factor by which correlated samples inflate the variance of
    a least-squares estimate over independent ones (the number of samples per independent one), and ρ1 =
    ρ(dt), the correlation of neighbours (successive differences see only 2σ²(1 − ρ1)). ρ is the
    filter's output autocorrelation, the Matérn form of half-integer order n − 1/2:
    ρ(x) = e^(−x) · p!/(2p)! · Σ_{i=0..p} (p+i)!/(i!(p−i)!) · (2x)^(p−i), x = |τ|/T, p = n − 1.
    With no filter known, the samples are taken as independent: (1, 0).
    """
    if not time_constant_s or not dt_s > 0:
        return 1.0, 0.0
    p = max(1, int(filter_order or 1)) - 1
    coef = [math.factorial(p + i) / (math.factorial(i) * math.factorial(p - i)) for i in range(p + 1)]
    norm = math.factorial(p) / math.factorial(2 * p)

    def rho(x: float) -> float:
        return math.exp(-x) * norm * sum(c * (2 * x) ** (p - i) for i, c in enumerate(coef))

    step = dt_s / float(time_constant_s)
    rho1 = rho(step)
    total, k = 0.0, 1
    while k < 1_000_000:
        r = rho(k * step)
        total += r
        if r < 1e-9:
            break
        k += 1
    return 1.0 + 2.0 * total, rho1

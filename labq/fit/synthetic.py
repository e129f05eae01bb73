"""Synthetic sweeps and ring-downs with known truth, vectorised over trials, and their Cramér–Rao bounds.

Noise is white and circular: independent Gaussian noise of standard deviation σ on X and on Y. SNR is
the peak amplitude (sweep) or the initial envelope (ring-down) over that σ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SweepTruth:
    f0_hz: float
    q: float
    amplitude: complex
    background: complex
    slope_per_hz: float | complex
    sigma: float

    @property
    def linewidth_hz(self) -> float:
        return self.f0_hz / self.q


@dataclass(frozen=True)
class RingdownTruth:
    f0_hz: float
    q: float
    demod_hz: float
    amplitude: complex
    residual: complex  # the constant the envelope decays toward (residual drive)
    sigma: float
    time_constant_s: float | None
    filter_order: int | None

    @property
    def tau_s(self) -> float:
        return self.q / (math.pi * self.f0_hz)


def lorentzian(frequency_hz: np.ndarray, truth: SweepTruth) -> np.ndarray:
    """The noiseless complex response a/(1 + 2i(f − f0)/Γ) + b0 + b1 (f − f0)."""
    f = np.asarray(frequency_hz, dtype=float)
    x = 2j * (f - truth.f0_hz) / truth.linewidth_hz
    return truth.amplitude / (1 + x) + truth.background + truth.slope_per_hz * (f - truth.f0_hz)


def circular_noise(rng: np.random.Generator, shape: tuple[int, ...], sigma: float) -> np.ndarray:
    return sigma * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))


def sweep(
    *,
    q: float,
    snr: float,
    points: int,
    span_linewidths: float,
    feedthrough: float = 0.0,
    trials: int = 1,
    f0_hz: float = 4000.0,
    offset_linewidths: float = 0.0,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray, SweepTruth]:
    """`trials` noisy sweeps over f0 ± span_linewidths·Γ (shifted by offset_linewidths·Γ).

    The background has modulus `feedthrough`·|a| at f0, at 60° to the peak, and a slope that changes it by
    a further 10 % of that over the span. Returns (frequency_hz (n,), response (trials, n), truth).
    """
    rng = rng or np.random.default_rng()
    gamma = f0_hz / q
    centre = f0_hz + offset_linewidths * gamma
    f = centre + np.linspace(-span_linewidths, span_linewidths, points) * gamma
    a = 1.0 * np.exp(0.3j)
    b0 = feedthrough * abs(a) * np.exp(0.3j + 1j * math.pi / 3)
    b1 = 0.1 * b0 / (span_linewidths * gamma) if feedthrough else 0.0
    truth = SweepTruth(f0_hz, q, complex(a), complex(b0), b1, abs(a) / snr)
    clean = lorentzian(f, truth)
    return f, clean[None, :] + circular_noise(rng, (trials, points), truth.sigma), truth


def sweep_order(points: int, order: str) -> np.ndarray:
    """The grid indices in the order they are read: `up` (0..n−1), or `updown` (the even indices up, then
    the odd ones down: two interleaved passes, as `labq.runner.measurement.measure_sweep` steps)."""
    idx = np.arange(points)
    if order == "up":
        return idx
    if order == "updown":
        return np.r_[idx[0::2], idx[1::2][::-1]]
    raise ValueError(f"order must be 'up' or 'updown', not {order!r}")


def drifting_sweep(
    *,
    q: float,
    snr: float,
    points: int,
    span_linewidths: float,
    drift_linewidths: float,
    order: str = "updown",
    dwell_s: float = 1.0,
    trials: int = 1,
    f0_hz: float = 4000.0,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, SweepTruth]:
    """A stepped sweep (each point read settled, `dwell_s` apart) while f0 moves linearly by
    `drift_linewidths`·Γ from the first read to the last; truth.f0_hz is the centre at the mid time.

    Returns (frequency_hz (n,) in read order, time_s (n,), response (trials, n), truth)."""
    rng = rng or np.random.default_rng()
    gamma = f0_hz / q
    grid = f0_hz + np.linspace(-span_linewidths, span_linewidths, points) * gamma
    f = grid[sweep_order(points, order)]
    t = np.arange(points) * dwell_s
    rate = drift_linewidths * gamma / max(t[-1], 1e-300)
    centre = f0_hz + rate * (t - 0.5 * t[-1])
    a = 1.0 * np.exp(0.3j)
    truth = SweepTruth(f0_hz, q, complex(a), 0j, 0.0, abs(a) / snr)
    clean = a / (1 + 2j * (f - centre) / gamma)
    return f, t, clean[None, :] + circular_noise(rng, (trials, points), truth.sigma), truth


def lorentzian_crlb_q(frequency_hz: np.ndarray, truth: SweepTruth) -> float:
    """σ_Q bound for the 8-parameter complex Lorentzian at the truth (white noise σ per quadrature)."""
    f = np.asarray(frequency_hz, dtype=float)
    g = truth.linewidth_hz
    lor = 1.0 / (1 + 2j * (f - truth.f0_hz) / g)
    cols = [lor, 1j * lor, np.ones_like(lor), 1j * np.ones_like(lor), f - truth.f0_hz, 1j * (f - truth.f0_hz)]
    d_f0 = truth.amplitude * lor**2 * (2j / g)
    d_g = truth.amplitude * lor**2 * (2j * (f - truth.f0_hz) / g**2)
    jac = np.stack([*cols, d_f0, d_g], axis=1)
    cov = np.linalg.inv((jac.conj().T @ jac).real) * truth.sigma**2
    grad = np.zeros(8)
    grad[6], grad[7] = 1.0 / g, -truth.f0_hz / g**2  # Q = f0/Γ
    return float(math.sqrt(grad @ cov @ grad))


# Lock-in output filter: n identical RC stages. Exact response to the resonator envelope: in closed form
# (partial fractions), or, when the filter pole is near the decay (|1 − λT| small, where the closed form
# cancels), by the matrix exponential of the stacked linear system (docs/simulation.md).
def _lockin_filtered(
    time_s: np.ndarray, a0: complex, residual: complex, lam: complex, time_constant_s: float | None, order: int | None
) -> np.ndarray:
    """Envelope A(t) = residual + (a0 − residual) e^{−λt} after the drive cut at t = 0, seen through the
    filter whose stages were settled on A(0⁻) = a0."""
    t = np.asarray(time_s, dtype=float)
    if not time_constant_s:
        return residual + (a0 - residual) * np.exp(-lam * t)
    n = int(order or 1)
    k = time_constant_s
    if abs(1.0 - lam * k) >= _CLOSED_FORM_MIN_GAP:
        return _lockin_closed_form(t, a0, residual, lam, k, n)
    from scipy.linalg import expm

    # state s = [A, y1..yn, 1]: dA/dt = −λ(A − residual), dy1/dt = (A − y1)/k, dyj/dt = (y(j−1) − yj)/k
    m = np.zeros((n + 2, n + 2), dtype=complex)
    m[0, 0], m[0, n + 1] = -lam, lam * residual
    for j in range(1, n + 1):
        m[j, j - 1], m[j, j] = 1 / k, -1 / k
    state = np.full(n + 2, a0, dtype=complex)
    state[n + 1] = 1.0
    out = np.empty(t.size, dtype=complex)
    prev = 0.0
    cache: dict[float, np.ndarray] = {}
    for i, ti in enumerate(t):
        h = float(ti - prev)
        if h:
            key = round(h, 15)
            e = cache.get(key)
            if e is None:
                e = cache[key] = expm(m * h)
            state = e @ state
        prev = ti
        out[i] = state[n]
    return out


_CLOSED_FORM_MIN_GAP = 0.25  # |1 − λT| below this (filter pole near the decay): the closed form cancels


def _lockin_closed_form(t: np.ndarray, a0: complex, residual: complex, lam: complex, k: float, n: int) -> np.ndarray:
    """_lockin_filtered's exact solution in closed form, d = a0 − residual, x = t/T, z = (1 − λT)·x:
    y_n = residual + d·e^{−x}·Σ_{j<n} x^j/j! + d·G·(e^{−λt} − e^{−x}·Σ_{j<n} z^j/j!), G = (1 − λT)^−n
    (the stages' own relaxation from a0, and the n-pole response to d·e^{−λt}, by partial fractions)."""
    d = a0 - residual
    x = t / k
    z = (1.0 - lam * k) * x
    sum_x = np.ones(t.shape)
    sum_z = np.ones(t.shape, dtype=complex)
    term_x, term_z = sum_x.copy(), sum_z.copy()
    for j in range(1, n):
        term_x = term_x * x / j
        term_z = term_z * z / j
        sum_x, sum_z = sum_x + term_x, sum_z + term_z
    decay = np.exp(-x)
    gain = (1.0 - lam * k) ** -n
    return residual + d * decay * sum_x + d * gain * (np.exp(-lam * t) - decay * sum_z)


def lockin_noise(
    rng: np.random.Generator,
    shape: tuple[int, int],
    sigma: float,
    dt_s: float,
    time_constant_s: float,
    order: int,
    substeps: int = 8,
) -> np.ndarray:
    """Circular noise of std `sigma` per quadrature as a lock-in outputs it: white noise behind `order` RC
    stages of time constant `time_constant_s`, sampled every `dt_s` (correlated between samples)."""
    from scipy.signal import lfilter

    trials, n = shape
    h = dt_s / substeps
    a = math.exp(-h / time_constant_s)
    warm = math.ceil(20 * time_constant_s / h)  # start in the filter's stationary state
    x = circular_noise(rng, (trials, warm + n * substeps), 1.0)
    for _ in range(order):
        x = lfilter([1.0 - a], [1.0, -a], x, axis=1)
    y = x[:, warm::substeps][:, :n]
    return y * (sigma / np.sqrt(np.mean(np.abs(y) ** 2) / 2.0))


def ringdown(
    *,
    q: float,
    snr: float,
    samples: int,
    record_taus: float = 5.0,
    residual_fraction: float = 0.0,
    detuning_taus: float = 0.3,
    time_constant_taus: float | None = None,
    filter_order: int | None = None,
    trials: int = 1,
    f0_hz: float = 4000.0,
    rng: np.random.Generator | None = None,
    filtered_noise: bool = False,
    chirp_linewidths: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, RingdownTruth]:
    """`trials` noisy complex envelopes over record_taus·τ, demodulated at f0 − detuning.

    `chirp_linewidths`: f0 moves linearly by this many linewidths Γ over the record (a device whose
    temperature moves), f0 being the value at the cut; the chirp's phase π·ḟ·t² is applied after the
    filter (exact without one, and within ~T/τ of exact with a filter T ≪ τ).

    The detuning is `detuning_taus`/(2π τ) (radians per τ); the envelope decays toward a constant of
    modulus `residual_fraction`·|a|; `time_constant_taus`·τ is the lock-in filter (None: no filter).
    `filtered_noise`: the noise passes through that filter too, as on a lock-in (correlated samples).
    Returns (time_s (n,), envelope (trials, n), truth).
    """
    rng = rng or np.random.default_rng()
    tau = q / (math.pi * f0_hz)
    detuning = detuning_taus / (2 * math.pi * tau)
    demod = f0_hz - detuning
    a = 1.0 * np.exp(0.7j)
    c0 = residual_fraction * abs(a) * np.exp(-0.4j)
    tc = time_constant_taus * tau if time_constant_taus else None
    t = np.linspace(0.0, record_taus * tau, samples)
    lam = 1.0 / tau - 2j * math.pi * detuning
    clean = _lockin_filtered(t, complex(a + c0), complex(c0), lam, tc, filter_order)
    if chirp_linewidths:
        rate = chirp_linewidths * (f0_hz / q) / (record_taus * tau)
        clean = c0 + (clean - c0) * np.exp(1j * math.pi * rate * t * t)
    truth = RingdownTruth(f0_hz, q, demod, complex(a), complex(c0), abs(a) / snr, tc, filter_order)
    if filtered_noise and tc:
        noise = lockin_noise(rng, (trials, samples), truth.sigma, float(t[1] - t[0]), tc, int(filter_order or 1))
    else:
        noise = circular_noise(rng, (trials, samples), truth.sigma)
    return t, clean[None, :] + noise, truth


def ringdown_crlb_q(time_s: np.ndarray, truth: RingdownTruth, *, residual: bool = True) -> float:
    """σ_Q bound for the 6-parameter ring-down z = a e^{−t/τ + 2πiΔf t} + c (white noise σ per quadrature)
    over the given samples, at the truth (no filter); 4 parameters (c = 0 known) if not `residual`."""
    t = np.asarray(time_s, dtype=float)
    tau = truth.tau_s
    e = np.exp(-t / tau + 2j * math.pi * (truth.f0_hz - truth.demod_hz) * t)
    one = np.ones_like(e)
    d_tau = truth.amplitude * e * t / tau**2
    d_df = truth.amplitude * e * 2j * math.pi * t
    cols = [e, 1j * e, one, 1j * one] if residual else [e, 1j * e]
    jac = np.stack([*cols, d_tau, d_df], axis=1)
    cov = np.linalg.inv((jac.conj().T @ jac).real) * truth.sigma**2
    # Q = π (demod + Δf) τ
    grad = np.zeros(jac.shape[1])
    grad[-2], grad[-1] = math.pi * truth.f0_hz, math.pi * tau
    return float(math.sqrt(grad @ cov @ grad))


def ringdown_crlb_closed_form_q(time_s: np.ndarray, truth: RingdownTruth) -> float:
    """docs/measurement.md#ring-down-bound: σ_τ/τ ≥ 2·sqrt(S_q/(A²τ)), S_q = 2σ²Δt (record ≥ 3τ, no background)."""
    t = np.asarray(time_s, dtype=float)
    dt = float(np.median(np.diff(t)))
    s_q = 2 * truth.sigma**2 * dt
    return float(truth.q * 2 * math.sqrt(s_q / (abs(truth.amplitude) ** 2 * truth.tau_s)))

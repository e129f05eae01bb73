"""The ramp's ring-down fit (labq/runner/chirp_fit.py) on ring-downs simulated the way the lab is: the
envelope dA/dt = −(γ/2 − iΔ(t))A + u stepped exactly (a matrix exponential per short step) with f0 moving
linearly, 0.5 V of drive for 2.5τ and then the SR830's 4 mV floor, seen through a 4-pole lock-in filter."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.linalg import expm

from labq.fit.ringdown import transient_s
from labq.fit.synthetic import lockin_noise
from labq.runner import chirp_fit
from labq.runner.chirp_fit import chirped_response, dropped_s, fit_ringdown_chirped

F0_HZ, Q = 4004.25, 4.88e4
TAU_S = Q / (math.pi * F0_HZ)
BETA_HZ_PER_S = -1.55e-3  # 0.8 °C/min × −31 ppm/K × 4 kHz: 0.2 linewidth over a 3τ record
T_S, ORDER, RATE_HZ = 0.1, 4, 64.0
DRIVE, FLOOR = 0.5, 0.004
SUBSTEPS = 2  # steps per sample, λ at each step's middle


@lru_cache(maxsize=8)
def simulated(detuning_linewidths: float, record_taus: float = 4.0, beta: float = BETA_HZ_PER_S):
    """(t, envelope, demod_hz) of one noiseless ring-down; f0 at the cut is F0_HZ."""
    demod = F0_HZ - detuning_linewidths * F0_HZ / Q
    half_gamma = 1.0 / TAU_S
    n = ORDER + 2  # [A, y1..yn, 1]

    def step(t_mid: float, u: float, h: float) -> np.ndarray:
        m = np.zeros((n, n), dtype=complex)
        m[0, 0] = -(half_gamma - 2j * math.pi * (F0_HZ + beta * t_mid - demod))
        m[0, n - 1] = u
        for j in range(1, ORDER + 1):
            m[j, j - 1], m[j, j] = 1 / T_S, -1 / T_S
        return expm(m * h)

    dt = 1.0 / RATE_HZ
    h = dt / SUBSTEPS
    excite = round(2.5 * TAU_S / dt) * dt
    # at rest on the floor's response (the filter settled on it) when the drive comes on, 2.5τ before the cut
    p0 = half_gamma - 2j * math.pi * (F0_HZ - beta * excite - demod)
    state = np.full(n, FLOOR * complex(chirped_response(np.array([p0]), math.pi * beta)[0][0]), dtype=complex)
    state[-1] = 1.0
    for k in range(round(excite / h)):
        state = step(-excite + (k + 0.5) * h, DRIVE, h) @ state
    times = np.arange(0.0, record_taus * TAU_S, dt)
    out = np.empty(times.size, dtype=complex)
    for i in range(times.size):
        out[i] = state[ORDER]
        for k in range(SUBSTEPS):
            state = step(times[i] + (k + 0.5) * h, FLOOR, h) @ state
    return times, out, demod


def test_the_floor_response_is_the_integral_it_stands_for():
    p = np.array([0.26 - 0.3j, 0.26 + 0.1j])
    for chirp in (-4.9e-3, 1e-7, 0.0):
        s, ds = chirped_response(p, chirp)
        for pk, sk, dk in zip(p, s, ds, strict=True):

            def integrand(x, part, pk=pk, chirp=chirp, power=0):
                value = x**power * np.exp(-pk * x - 1j * chirp * x * x)
                return value.real if part == 0 else value.imag

            exact = complex(*(quad(integrand, 0, 400, args=(part,), limit=400)[0] for part in (0, 1)))
            moment = complex(*(quad(integrand, 0, 400, args=(part, pk, chirp, 1), limit=400)[0] for part in (0, 1)))
            assert sk == pytest.approx(exact, rel=1e-7)
            assert dk == pytest.approx(-moment, rel=1e-6)


@pytest.mark.parametrize("detuning", [-0.5, 0.5])
def test_q_under_a_chirp_with_the_drive_floor_is_unbiased(detuning):
    """A constant (or chirped constant) floor biases Q by ~0.3 % here; the floor's response at the moving
    detuning and the filter's gain at it leave < 0.01 %, the rate held (prior 0) or fitted."""
    t, z, demod = simulated(detuning)
    for sigma in (0.0, None):
        fit = fit_ringdown_chirped(
            t, z, demod, BETA_HZ_PER_S, time_constant_s=T_S, filter_order=ORDER, rate_sigma_hz_per_s=sigma
        )
        assert fit.q / Q - 1 == pytest.approx(0.0, abs=1e-4)
        assert fit.f0_hz == pytest.approx(F0_HZ, abs=2e-4)  # f0 at the cut (the filter's n·T delay removed)
    assert fit.extra["chirp_hz_per_s"] == pytest.approx(BETA_HZ_PER_S, rel=1e-3)


def test_the_fit_keeps_the_record_from_two_filter_time_constants_after_the_cut(monkeypatch):
    """The filter's transient is fitted (its rows span any state the filter held at the cut), so only 2 T
    are left out, not the 10 T of its settling: the first, strongest samples stay, Q stays unbiased and
    σ_Q shrinks (by ~20 % here, where 10 T is 0.26 τ)."""
    t, clean, demod = simulated(0.5)
    assert dropped_s(t, T_S, ORDER) == pytest.approx(2 * T_S)
    sparse = np.arange(0.0, 20.0, 5 * T_S)  # a sample every 5 T: no transient rows, the full settling
    assert dropped_s(sparse, T_S, ORDER) == pytest.approx(transient_s(T_S, ORDER))
    row = lockin_noise(np.random.default_rng(5), (1, t.size), abs(clean[0]) / 2800.0, 1.0 / RATE_HZ, T_S, ORDER)[0]

    def fit():
        return fit_ringdown_chirped(
            t, clean + row, demod, BETA_HZ_PER_S, time_constant_s=T_S, filter_order=ORDER, rate_sigma_hz_per_s=3e-5
        )

    near = fit()
    assert near.extra["dropped_s"] == pytest.approx(2 * T_S)
    assert abs(near.q / Q - 1) < 3 * near.q_sigma / Q
    monkeypatch.setattr(chirp_fit, "SETTLE_TIME_CONSTANTS", 10.0)
    late = fit()
    assert late.extra["dropped_s"] == pytest.approx(10 * T_S)
    assert near.q_sigma < 0.9 * late.q_sigma, (near.q_sigma, late.q_sigma)


def test_sigma_covers_the_error_with_noise_and_a_wrong_predicted_rate():
    """With lock-in noise (SNR 2800, as the simulated gyroscopes) and the rate predicted 4 % low with a
    ±2 % prior, Q's error stays within its σ: over 18 seeds the z scores have an RMS near 1 and no bias."""
    rng = np.random.default_rng(17)
    z_scores = []
    for detuning in (-0.5, 0.0, 0.5):
        t, clean, demod = simulated(detuning)
        sigma_n = abs(clean[0]) / 2800.0
        noise = lockin_noise(rng, (6, t.size), sigma_n, 1.0 / RATE_HZ, T_S, ORDER)
        for row in noise:
            fit = fit_ringdown_chirped(
                t,
                clean + row,
                demod,
                0.96 * BETA_HZ_PER_S,
                time_constant_s=T_S,
                filter_order=ORDER,
                rate_sigma_hz_per_s=0.02 * abs(BETA_HZ_PER_S),
            )
            z_scores.append((fit.q - Q) / fit.q_sigma)
    z = np.array(z_scores)
    assert 0.6 < math.sqrt(np.mean(z**2)) < 1.5, z
    assert abs(np.mean(z)) < 0.8, z


def test_a_ramp_ring_down_is_timing_checked_and_asks_the_rate_at_the_record_s_middle():
    """The ramp's ring-down goes through `measure_ringdown` (its copy in ramp.py lacked the clock check):
    a record whose lock-in timing disagrees with the client's is flagged `clock_mismatch`, and the lag
    model's rate is asked at the record's middle (where the ramp starts the rate grows during it)."""
    from labq.protocol import Measure
    from labq.roles import Ringdown
    from labq.runner.measurement import Estimate
    from labq.runner.ramp import measure_ringdown_chirped

    t, z, demod = simulated(0.3)
    asked = []

    class Probe:
        def ringdown(self, drive_hz: float, **kw: float) -> Ringdown:
            settings = {"sample_rate_hz": RATE_HZ, "excite_s": 9.7, "cut_lag_s": 0.5, "buffer_count_error_s": 0.0}
            return Ringdown(t, z, demod, T_S, ORDER, 1000.0, settings)

    def rate(time_s: float) -> float:
        asked.append(time_s)
        return BETA_HZ_PER_S

    out = measure_ringdown_chirped(Probe(), Estimate(F0_HZ, Q, 0.5), Measure(), rate)  # type: ignore[arg-type]
    assert "clock_mismatch" in out.flags
    assert asked == [pytest.approx(1000.0 + t[-1] / 2)]
    assert out.primary is not None and out.primary.q == pytest.approx(Q, rel=1e-4)
    assert out.primary.extra["q_sigma_drift"] > 0  # Q's own change during the record is in its σ

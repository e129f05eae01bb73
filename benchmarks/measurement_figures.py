"""The figures of docs/measurement.md, recomputed: estimator biases, precision bounds, sweep and lock-in
timing (prints figures; asserts nothing).

    .venv/bin/python benchmarks/measurement_figures.py [--trials 300] [--quick]

Everything is in units of the linewidth Γ = f0/Q and the amplitude decay time τ = Q/(π f0). Noise is white
and circular, σ per quadrature (labq.fit.synthetic). Sweeps are 41 points over ±3Γ unless stated.
"""

from __future__ import annotations

import argparse
import math
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from scipy.optimize import brentq, least_squares

from labq.fit import fit_bandwidth, fit_lorentzian, fit_phase, fit_ringdown
from labq.fit import synthetic as syn
from labq.fit.bandwidth import half_power_points

F0, Q = 4000.0, 1e5
GAMMA, TAU = F0 / Q, Q / (math.pi * F0)
GRID = np.linspace(-3.0, 3.0, 41)  # in linewidths


def width_3db(u: np.ndarray, z: np.ndarray) -> float:
    lo, hi = half_power_points(u, np.abs(z) ** 2)
    return float(hi[0] - lo[0])


def chirp(rate: float, steps: int = 40000) -> tuple[float, float]:
    """Peak shift and FWHM of |A|² (in Γ) for a linear sweep over ±6Γ at `rate`·πΓ² (Γ = 1, τ = 1/π)."""
    r = rate * math.pi
    h = 12.0 / r / steps
    u = -6.0 + r * h * (np.arange(steps) + 0.5)
    lam = math.pi * (1.0 + 2j * u)  # dA/dt = −λA + π: steady state 1/(1 + 2iu)
    target, decay = math.pi / lam, np.exp(-lam * h)
    a, out = target[0], np.empty(steps, dtype=complex)
    for i in range(steps):
        out[i] = a = target[i] + (a - target[i]) * decay[i]
    k = int(np.argmax(np.abs(out)))
    return float(u[k]), width_3db(u, out)


def stepped(wait_taus: float, averaged: bool) -> np.ndarray:
    """A stepped sweep (upward, settled at its first point) read `wait_taus`·τ after each step: the value
    then, or its mean over the next τ. Envelope per step: A(t) = A∞ + (A(0) − A∞)·e^{−λt}."""
    lam = math.pi * GAMMA * (1.0 + 2j * GRID)
    target = math.pi * GAMMA / lam
    a, out = target[0], []
    for lam_k, a_inf in zip(lam, target, strict=True):
        at_read = a_inf + (a - a_inf) * np.exp(-lam_k * wait_taus * TAU)
        if averaged:
            out.append(a_inf + (at_read - a_inf) * (1 - np.exp(-lam_k * TAU)) / (lam_k * TAU))
            a = a_inf + (at_read - a_inf) * np.exp(-lam_k * TAU)
        else:
            out.append(at_read)
            a = at_read
    return np.array(out)


def fisher_sigma_q(model, params: np.ndarray, sigma: float, index_gamma: int) -> float:
    """σ_Q/Q from the Fisher matrix of a complex model (numerical Jacobian), Q = f0/Γ, for the Γ parameter."""
    cols = []
    for j in range(params.size):
        step = np.zeros_like(params)
        step[j] = 1e-6 * max(abs(params[j]), 1.0)
        cols.append((model(params + step) - model(params - step)) / (2 * step[j]))
    jac = np.stack(cols, axis=1)
    cov = np.linalg.inv((jac.conj().T @ jac).real) * sigma**2
    return float(math.sqrt(cov[index_gamma, index_gamma]) / params[index_gamma])


def lorentzian_bound(half_span: float, points: int, background: bool, sigma: float = 0.01) -> float:
    u = np.linspace(-half_span, half_span, points)

    def model(p: np.ndarray) -> np.ndarray:
        z = (p[0] + 1j * p[1]) / (1 + 2j * (u - p[2]) / p[3])
        return z + (p[4] + 1j * p[5] + (p[6] + 1j * p[7]) * u if background else 0)

    return fisher_sigma_q(model, np.array([1.0, 0, 0, 1.0, 0, 0, 0, 0][: 8 if background else 4]), sigma, 3)


def erlang_tail(x: float, stages: int) -> float:
    """What an n-stage RC filter still lags a unit step by, x time constants after it."""
    return math.exp(-x) * sum(x**k / math.factorial(k) for k in range(stages))


def section(title: str) -> None:
    print(f"\n== {title}")


def main(trials: int, quick: bool) -> None:
    rng = np.random.default_rng(11)
    section("continuous sweep (chirp) over ±6Γ: rate in πΓ², shift and width in Γ")
    for rate in (0.025, 0.05, 0.1, 0.2, 0.5, 1.0):
        shift, width = chirp(rate)
        print(f"r = {rate:5.3f} πΓ²  shift {shift:+.3f} Γ (2rτ = {2 * rate:.3f})  width {100 * (width - 1):+6.2f} %")

    section("stepped sweep, 41 points over ±3Γ: width bias against the wait after each step")
    for wait in (1, 2, 3, 5):
        cells = []
        for averaged in (False, True):
            z = stepped(wait, averaged) + syn.circular_noise(rng, (41,), 1e-7)
            fit = fit_lorentzian(F0 + GRID * GAMMA, z)
            settled = width_3db(GRID, stepped(60, averaged))
            read = "mean over 1τ" if averaged else "read at once"
            cells.append(
                f"{read}: Lorentzian {100 * (Q / fit.q - 1):+.3f} %, "
                f"3 dB {100 * (width_3db(GRID, z) / settled - 1):+.2f} %"
            )
        print(f"wait {wait}τ  " + "  |  ".join(cells))

    section("lock-in filter: n RC stages of time constant T")
    for n in (1, 2, 3, 4):
        x = np.linspace(0, 2000, 2_000_001)
        enbw = np.trapezoid((1 + x**2) ** -n, x) / (2 * math.pi)  # ∫|H|² df in units of 1/T
        settle = brentq(lambda t, n=n: erlang_tail(t, n) - 0.01, 0.1, 50)
        print(f"{n} stage(s): ENBW {enbw:.5f}/T ({4 * enbw:.4f}/(4T)), 1 % settling {settle:.2f} T")
    print(f"4 stages lag a step by {erlang_tail(10, 4):.4f} after 10 T, {erlang_tail(15, 4):.2e} after 15 T")
    for tl in (0.1, 1.0):
        t, z, truth = syn.ringdown(
            q=1e4, snr=1e6, samples=4000, record_taus=5.0, time_constant_taus=tl, filter_order=1, rng=rng
        )
        free = fit_ringdown(t, z[0], truth.demod_hz)
        bare = fit_ringdown(t, z[0], truth.demod_hz, residual=False)
        print(
            f"ring-down, 1-pole τ_LI = {tl}τ, 5τ record, fitted from t = 0: Q {100 * (bare.q / 1e4 - 1):+.2f} % "
            f"(constant also fitted: {100 * (free.q / 1e4 - 1):+.2f} %)"
        )

    section("ring-down: precision bound against record length (no constant; closed form 2·sqrt(S_q/(A²τ)))")
    for record in (10, 5, 3, 2, 1, 0.5):
        t = np.linspace(0, record * TAU, 20000)
        truth = syn.RingdownTruth(F0, Q, F0, 1 + 0j, 0j, 1e-3, None, None)
        ratio = syn.ringdown_crlb_q(t, truth, residual=False) / syn.ringdown_crlb_closed_form_q(t, truth)
        print(f"record {record:4}τ: bound / closed form {ratio:.3f}")

    section("Lorentzian: σ_Q/Q bound (%) for 41 points, σ/A = 0.01 per quadrature")
    for half in (0.5, 1, 2, 3, 6, 10):
        print(
            f"±{half:4}Γ: {100 * lorentzian_bound(half, 41, False):.3f} without background, "
            f"{100 * lorentzian_bound(half, 41, True):.3f} with b0 + b1·(f − f0)"
        )
    n, half = 20001, 50.0
    k = lorentzian_bound(half, n, False, 1.0) ** 2 * (n - 1) / (2 * half)
    print(f"dense: var(Γ)/Γ² = K·σ²/(n_f A² Γ) with K = {k:.3f} (8/π = {8 / math.pi:.3f})")

    section("3 dB bandwidth: Q bias (%) from a constant background b·e^{iθ} (noiseless, 41 points)")
    for b in (0.2, 0.5):
        cells = []
        for theta in range(0, 181, 30):
            z = 1 / (1 + 2j * GRID) + b * np.exp(1j * math.radians(theta))
            cells.append(f"{theta}°: {100 * (1 / width_3db(GRID, z) - 1):+.0f}")
        print(f"b = {b}: " + "  ".join(cells))
    clean = 100 * (1 / width_3db(GRID, 1 / (1 + 2j * GRID)) - 1)
    print(f"no background: {clean:+.2f} % (linear interpolation at 0.15Γ spacing)")

    section(f"estimators on {trials} noisy sweeps (41 points ±3Γ, σ = 0.0071 A per quadrature: complex rms 1 %)")
    f = F0 + GRID * GAMMA
    qs: dict[str, list[float]] = {"lorentzian": [], "phase": [], "bandwidth": []}
    for _ in range(trials):
        z = 1 / (1 + 2j * GRID) + syn.circular_noise(rng, (41,), 0.01 / math.sqrt(2))
        for name, fit in (("lorentzian", fit_lorentzian), ("phase", fit_phase), ("bandwidth", fit_bandwidth)):
            qs[name].append(fit(f, z).q / Q)
    for name, v in qs.items():
        print(f"{name:10}: scatter {100 * np.std(v):.2f} %, median bias {100 * (np.median(v) - 1):+.2f} %")
    print(
        f"bound: {100 * lorentzian_bound(3, 41, True, 0.01 / math.sqrt(2)):.2f} % with the background, "
        f"{100 * lorentzian_bound(3, 41, False, 0.01 / math.sqrt(2)):.2f} % without"
    )
    for half in (0.25, 0.2, 0.125):
        x = np.linspace(-2 * half, 2 * half, 21)
        print(f"phase, linear slope over ±{half}Γ: Q {100 * (np.polyfit(x, np.arctan(x), 1)[0] - 1):+.2f} %")

    section(f"ring-down magnitude |z| fitted into the noise floor (5τ, 2000 samples, {trials} trials)")
    t = np.linspace(0, 5.0, 2000)
    for sigma in (0.05 / math.sqrt(2), 0.05):
        taus, taus_power = [], []
        for _ in range(trials):
            m = np.abs(np.exp(-t) + syn.circular_noise(rng, t.shape, sigma))
            taus.append(least_squares(lambda p, m=m: p[0] * np.exp(-t / p[1]) - m, [1, 1]).x[1])
            power = m**2 - 2 * sigma**2
            taus_power.append(least_squares(lambda p, w=power: p[0] * np.exp(-2 * t / p[1]) - w, [1, 1]).x[1])
        print(
            f"σ = {sigma:.4f} A0 per quadrature: |z| fit τ {100 * (np.mean(taus) - 1):+.2f} %, "
            f"|z|² − 2σ² fit {100 * (np.mean(taus_power) - 1):+.2f} ± "
            f"{100 * np.std(taus_power) / math.sqrt(trials):.2f} %"
        )

    low_trials = 1000 if quick else 10000
    section(f"bias of the complex Lorentzian at low SNR ({low_trials} trials)")
    for sigma in (0.0614, 0.123):
        v = []
        for _ in range(low_trials):
            z = 1 / (1 + 2j * GRID) + syn.circular_noise(rng, (41,), sigma)
            v.append(fit_lorentzian(f, z).q / Q)
        s = float(np.std(v))
        print(
            f"σ_Q/Q {100 * s:5.2f} %: median bias {100 * (np.median(v) - 1):+.3f} ± "
            f"{100 * 1.25 * s / math.sqrt(low_trials):.3f} %, mean {100 * (np.mean(v) - 1):+.3f} % "
            f"((σ_Q/Q)² = {100 * s**2:.3f} %)"
        )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=300)
    parser.add_argument("--quick", action="store_true", help="fewer trials for the low-SNR median")
    args = parser.parse_args()
    main(args.trials, args.quick)

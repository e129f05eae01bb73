"""Fit speed: labq's complex Lorentzian (1601 points) and ring-down (10,000 samples) beside lmfit
fitting the same model to the same data in the same run.

    .venv/bin/python benchmarks/fit_speed.py [--repeats 50]

Goal (labq issue #3): ≤ 2 ms for the Lorentzian, and ≥ 5× faster than lmfit. lmfit is a benchmark-only
extra (`pip install labq[bench]`), never imported by labq. lmfit fits the same 8 (or 6) real parameters twice:
from the guess one would give it by hand (peak, half-power count, no background; 1/e time, no
detuning), and from labq's own closed-form start, computed outside lmfit's timing (labq's time includes
finding it) — the second times the solver alone.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # same setting for both; threads only add contention

import numpy as np

from labq.fit import fit_lorentzian, fit_ringdown, lorentzian, ringdown
from labq.fit import synthetic as syn


def _median_ms(fn, datasets) -> tuple[float, list]:
    times, out = [], []
    for d in datasets:
        t0 = time.perf_counter()
        out.append(fn(d))
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times)), out


def lmfit_lorentzian(f: np.ndarray, z: np.ndarray, start: dict[str, float]):
    import lmfit

    fc = 0.5 * (f[0] + f[-1])

    def residual(p):
        v = p.valuesdict()
        a, b0, b1 = complex(v["a_re"], v["a_im"]), complex(v["b0_re"], v["b0_im"]), complex(v["b1_re"], v["b1_im"])
        m = a / (1 + 2j * (f - v["f0"]) / v["gamma"]) + b0 + b1 * (f - fc)
        r = z - m
        return np.concatenate([r.real, r.imag])

    p = lmfit.Parameters()
    for k, v in start.items():
        p.add(k, value=v)
    p["gamma"].min = 0
    return lmfit.minimize(residual, p, method="leastsq")


def lmfit_ringdown(t: np.ndarray, z: np.ndarray, start: dict[str, float]):
    import lmfit

    def residual(p):
        v = p.valuesdict()
        m = complex(v["a_re"], v["a_im"]) * np.exp(-t / v["tau"] + 2j * math.pi * v["df"] * t)
        r = z - m - complex(v["c_re"], v["c_im"])
        return np.concatenate([r.real, r.imag])

    p = lmfit.Parameters()
    for k, v in start.items():
        p.add(k, value=v)
    p["tau"].min = 0
    return lmfit.minimize(residual, p, method="leastsq")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=50)
    a = ap.parse_args(argv)
    try:
        import lmfit  # noqa: F401
    except ImportError:
        print("lmfit is not installed: pip install 'labq[bench]'")
        return 1
    rng = np.random.default_rng(0)
    n = a.repeats

    # --- complex Lorentzian, 1601 points, ±5Γ, 20 % feedthrough, SNR 100
    f, zs, _truth = syn.sweep(q=5e4, snr=100, points=1601, span_linewidths=5, feedthrough=0.2, trials=n, rng=rng)
    fit_lorentzian(f, zs[0])  # warm up imports
    ms_labq, res_labq = _median_ms(lambda z: fit_lorentzian(f, z), zs)

    def lm_start(z):
        s = lorentzian.start_estimate(f, z)
        if s["sense"] < 0:
            raise SystemExit("benchmark data circles the other way")
        return {k: s[k] for k in ("a_re", "a_im", "b0_re", "b0_im", "b1_re", "b1_im")} | {
            "f0": s["f0_hz"],
            "gamma": s["linewidth_hz"],
        }

    def guess(z):  # what one passes lmfit by hand: the |H| peak, its half-power count, no background
        d = np.abs(z - np.median(z))
        i = int(np.argmax(d))
        width = max(np.count_nonzero(d**2 >= d[i] ** 2 / 2), 1) * (f[1] - f[0])
        return {
            "a_re": float(d[i]),
            "a_im": 0.0,
            "b0_re": 0.0,
            "b0_im": 0.0,
            "b1_re": 0.0,
            "b1_im": 0.0,
            "f0": float(f[i]),
            "gamma": float(width),
        }

    starts = [lm_start(z) for z in zs]  # labq's own closed-form start, computed outside lmfit's timing
    guesses = [guess(z) for z in zs]
    lmfit_lorentzian(f, zs[0], starts[0])
    ms_lm, _res_lm = _median_ms(lambda i: lmfit_lorentzian(f, zs[i], starts[i]), range(n))
    ms_lg, res_lg = _median_ms(lambda i: lmfit_lorentzian(f, zs[i], guesses[i]), range(n))
    dq = np.median(
        [
            abs(r.q - rl.params["f0"].value / rl.params["gamma"].value) / r.q_sigma
            for r, rl in zip(res_labq, res_lg, strict=True)
        ]
    )
    print(
        f"complex Lorentzian, 1601 points: labq {ms_labq:.2f} ms; lmfit from a hand guess {ms_lg:.2f} ms "
        f"({ms_lg / ms_labq:.1f}x), from labq's start {ms_lm:.2f} ms ({ms_lm / ms_labq:.1f}x); "
        f"median |ΔQ| {dq:.2g} σ"
    )

    # --- ring-down, 10,000 samples, 5τ, 5 % residual, SNR 100
    t, es, rt = syn.ringdown(q=5e4, snr=100, samples=10_000, record_taus=5, residual_fraction=0.05, trials=n, rng=rng)
    fit_ringdown(t, es[0], rt.demod_hz)
    ms_labq_r, res_r = _median_ms(lambda e: fit_ringdown(t, e, rt.demod_hz), es)

    def lm_start_r(e):
        s = ringdown.start_estimate(t, e)
        return {k: s[k] for k in ("a_re", "a_im", "c_re", "c_im")} | {"tau": s["tau_s"], "df": s["detuning_hz"]}

    def guess_r(e):  # by hand: the 1/e time of |z − last|, no detuning, the last sample as the residual
        m = np.abs(e - e[-1])
        below = np.nonzero(m < m[0] / math.e)[0]
        tau = float(t[below[0]]) if below.size else float(t[-1])
        return {
            "a_re": float(e[0].real),
            "a_im": float(e[0].imag),
            "c_re": float(e[-1].real),
            "c_im": float(e[-1].imag),
            "tau": max(tau, t[1]),
            "df": 0.0,
        }

    starts_r = [lm_start_r(e) for e in es]
    guesses_r = [guess_r(e) for e in es]
    lmfit_ringdown(t, es[0], starts_r[0])
    ms_lm_r, _res_lm_r = _median_ms(lambda i: lmfit_ringdown(t, es[i], starts_r[i]), range(n))
    ms_lg_r, res_lg_r = _median_ms(lambda i: lmfit_ringdown(t, es[i], guesses_r[i]), range(n))
    dq = np.median(
        [
            abs(r.q - math.pi * (rt.demod_hz + rl.params["df"].value) * rl.params["tau"].value) / r.q_sigma
            for r, rl in zip(res_r, res_lg_r, strict=True)
        ]
    )
    print(
        f"ring-down, 10000 samples:        labq {ms_labq_r:.2f} ms; lmfit from a hand guess {ms_lg_r:.2f} ms "
        f"({ms_lg_r / ms_labq_r:.1f}x), from labq's start {ms_lm_r:.2f} ms ({ms_lm_r / ms_labq_r:.1f}x); "
        f"median |ΔQ| {dq:.2g} σ"
    )
    ok = ms_labq <= 2.0 and ms_lg / ms_labq >= 5 and ms_lg_r / ms_labq_r >= 5
    print("goal (≤ 2 ms Lorentzian, ≥ 5x lmfit from a hand guess):", "met" if ok else "NOT met on this run")
    print(f"load average now: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (timings rise with it)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Drift-aware fits on synthetic data with known truth (labq issue 17): is σ honest while f0 moves?

    .venv/bin/python benchmarks/drift_fits.py [--trials 200] [--seed 0]

(1) Stepped sweeps (Q 1e5, SNR 300, 31 points over ±3 Γ) with f0 drifting 0, 0.5 and 1 linewidth from the
    first read to the last: one pass upward against the interleaved up/down pair that
    `labq.runner.measurement.measure_sweep` reads, both fitted with the read times.
(2) Ring-downs through a lock-in (noise behind the filter, 10 samples per time constant τ/30, 5τ record,
    SNR 300 and 1e4) for 1, 2 and 4 poles: χ²_red with the residual dof 2n − tr(P R), and how often the
    filter's leftover terms were fitted (where leaving them out would bias Q).
(3) Ring-downs (4 poles, 3τ, SNR 1000) with f0 moving 0, 0.5 and 2 linewidths during the record, without
    the chirp term and with it where significant.

Per case: median bias of Q, median σ_Q/Q, coverage of ±1σ (68 % when honest; ± 6.6 % is 2 binomial σ
at 200 trials), sd/σ, median χ²_red, and the share flagged `drift_bias` or using the extra term.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small products: threads only add contention

import numpy as np

from labq.fit import fit_lorentzian, fit_ringdown
from labq.fit import synthetic as syn
from labq.results import FitResult


def stats(label: str, fits: list[FitResult], q_true: float, extra: str) -> str:
    q = np.array([r.q for r in fits])
    s = np.array([r.q_sigma for r in fits])
    chi2 = np.array([r.chi2_red for r in fits])
    return (
        f"{label:44s} bias {100 * (np.median(q) / q_true - 1):+8.3f} %  σ/Q {100 * np.median(s) / q_true:6.3f} %  "
        f"cover {100 * np.mean(np.abs(q - q_true) <= s):5.1f} %  sd/σ {np.std(q, ddof=1) / np.median(s):5.2f}  "
        f"χ²_red {np.median(chi2):5.2f} (mean {np.mean(chi2):5.2f})  {extra}"
    )


def sweeps(trials: int, seed: int) -> None:
    print("(1) stepped sweep, Q 1e5, SNR 300, 31 points over ±3Γ")
    for drift in (0.0, 0.5, 1.0):
        for order in ("up", "updown"):
            rng = np.random.default_rng([seed, int(drift * 10), order == "up"])
            f, t, z, truth = syn.drifting_sweep(
                q=1e5,
                snr=300,
                points=31,
                span_linewidths=3.0,
                drift_linewidths=drift,
                order=order,
                trials=trials,
                rng=rng,
            )
            fits = [fit_lorentzian(f, row, time_s=t) for row in z]
            flagged = np.mean(["drift_bias" in r.flags for r in fits])
            print(stats(f"  drift {drift:3.1f} Γ, {order:6s}", fits, truth.q, f"drift_bias {100 * flagged:5.1f} %"))


def lockin(trials: int, seed: int) -> None:
    print("(2) ring-down through the lock-in filter, τ_LI = τ/30, 10 samples per τ_LI, 5τ, Q 4e4")
    for order in (1, 2, 4):
        for snr in (300.0, 1e4):
            rng = np.random.default_rng([seed, order, int(snr)])
            t, zs, truth = syn.ringdown(
                q=4e4,
                snr=snr,
                samples=1500,
                record_taus=5.0,
                time_constant_taus=1 / 30,
                filter_order=order,
                residual_fraction=0.01,
                trials=trials,
                rng=rng,
                filtered_noise=True,
            )
            fits = [
                fit_ringdown(t, z, truth.demod_hz, time_constant_s=truth.time_constant_s, filter_order=order)
                for z in zs
            ]
            kept = np.mean([r.extra["filter_terms"] > 0 for r in fits])
            g = fits[0].extra["noise_correlation"]
            extra = f"filter terms kept {100 * kept:5.1f} %  g {g:5.1f}  N_eff {fits[0].extra['effective_samples']:.0f}"
            print(stats(f"  {order} pole(s), SNR {snr:7.0f}", fits, truth.q, extra))


def chirps(trials: int, seed: int) -> None:
    print("(3) ring-down with f0 moving during the record: 4 poles, 3τ, SNR 1000, Q 1e5")
    for chirp in (0.0, 0.5, 2.0):
        rng = np.random.default_rng([seed, int(chirp * 10)])
        t, zs, truth = syn.ringdown(
            q=1e5,
            snr=1000,
            samples=1500,
            record_taus=3.0,
            time_constant_taus=1 / 30,
            filter_order=4,
            residual_fraction=0.01,
            trials=trials,
            rng=rng,
            filtered_noise=True,
            chirp_linewidths=chirp,
        )
        for mode, name in ((False, "no chirp term"), (None, "chirp where significant")):
            fits = [
                fit_ringdown(t, z, truth.demod_hz, time_constant_s=truth.time_constant_s, filter_order=4, chirp=mode)
                for z in zs
            ]
            used = np.mean([math.isfinite(r.extra["chirp_sigma_hz_per_s"]) for r in fits])
            f0_z = np.median([abs(r.f0_hz - truth.f0_hz) / r.f0_sigma_hz for r in fits])
            print(
                stats(
                    f"  chirp {chirp:3.1f} Γ, {name}",
                    fits,
                    truth.q,
                    f"chirp used {100 * used:5.1f} %  median |f0 err|/σ {f0_z:6.2f}",
                )
            )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    sweeps(a.trials, a.seed)
    lockin(a.trials, a.seed)
    chirps(a.trials, a.seed)
    print(f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

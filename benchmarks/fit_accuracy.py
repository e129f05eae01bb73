"""The acceptance grid of labq issue #3: median bias, σ_Q coverage and σ/CRLB for the complex
Lorentzian and the ring-down on synthetic data with known truth (200 trials a case).

    .venv/bin/python benchmarks/fit_accuracy.py [--trials 200] [--only lorentzian|ringdown] [--quick]

Targets: |median bias| < 0.3 % of Q, coverage 68 ± 7 %, ring-down σ_Q within 1.5× of the Cramér–Rao
bound. "trusted" marks a case where the estimator raised no flag (nor refused) on ≥ 95 % of trials; the
summary counts the targets over all cases and over the trusted ones.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
import zlib

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small products: threads only add contention

from labq.fit.montecarlo import CaseStats, ringdown_case, sweep_case

NO_CONSTANT: list[CaseStats] = []  # ring-down fits without the residual constant (truth has none)
BIAS_MAX, COVERAGE, COVERAGE_TOL, CRLB_MAX = 0.003, 0.68, 0.07, 1.5


def seed(*key: object) -> int:
    """A reproducible seed per case (hash() of a tuple holding None changes between runs on 3.11)."""
    return zlib.crc32(repr(key).encode())


def passes(s: CaseStats, crlb: bool) -> bool:
    ok = abs(s.median_bias) < BIAS_MAX and abs(s.coverage - COVERAGE) <= COVERAGE_TOL
    return ok and (not crlb or s.sigma_over_crlb <= CRLB_MAX)


def row(label: str, s: CaseStats, extra: str = "") -> str:
    mark = "trusted" if s.trusted else "flagged"
    return (
        f"{label}  bias {100 * s.median_bias:+7.3f}% ± {100 * s.bias_se:5.3f}  "
        f"σ/Q {100 * s.rel_sigma:6.3f}%  cover {100 * s.coverage:5.1f}%  "
        f"σ/CRLB {s.sigma_over_crlb:5.2f}  sd/CRLB {s.std_over_crlb:5.2f}{extra}  "
        f"flag {100 * s.flagged:5.1f}%  err {100 * s.errors:5.1f}%  {mark} {','.join(s.flags)}"
    )


def chance_misses(trials: int) -> float:
    """P(coverage outside 68 ± 7 %) for an exact 68 % interval, from the binomial spread alone."""
    from math import comb

    lo, hi = round((COVERAGE - COVERAGE_TOL) * trials), round((COVERAGE + COVERAGE_TOL) * trials)
    inside = sum(comb(trials, k) * COVERAGE**k * (1 - COVERAGE) ** (trials - k) for k in range(lo, hi + 1))
    return 1 - inside


def summary(name: str, cases: list[CaseStats], crlb: bool) -> None:
    trusted = [s for s in cases if s.trusted]
    for label, group in (("all", cases), ("trusted", trusted)):
        good = [s for s in group if s.errors < 1.0]
        n_bias = sum(abs(s.median_bias) < BIAS_MAX for s in good)
        # a bias is resolved above 0.3 % only if it exceeds it by two standard errors of the median
        n_resolved = sum(abs(s.median_bias) > BIAS_MAX + 2 * s.bias_se for s in good)
        n_cov = sum(abs(s.coverage - COVERAGE) <= COVERAGE_TOL for s in good)
        line = (
            f"{name} {label:>7}: {len(group)} cases; bias < 0.3 %: {n_bias} "
            f"(resolved above 0.3 %: {n_resolved}); "
            f"coverage 61-75 %: {n_cov}"
        )
        if crlb:
            line += f"; σ ≤ 1.5 CRLB: {sum(s.sigma_over_crlb <= CRLB_MAX for s in good)}"
        line += f"; all targets: {sum(passes(s, crlb) for s in good)}"
        if good:
            worst_bias = max(good, key=lambda s: abs(s.median_bias))
            covs = [s.coverage for s in good]
            line += (
                f"; worst |bias| {100 * abs(worst_bias.median_bias):.3f} %"
                f"; coverage {100 * min(covs):.1f}-{100 * max(covs):.1f} %"
            )
            if crlb:
                line += f"; σ/CRLB max {max(s.sigma_over_crlb for s in good):.2f}"
        print(line)


def lorentzian_grid(trials: int, quick: bool) -> list[CaseStats]:
    qs = (1e2, 1e4, 1e6)
    snrs = (10, 100, 1e4)
    feeds = (0.0, 0.5) if quick else (0.0, 0.2, 0.5)
    points = (11, 101, 1601)
    spans = (1, 3, 20) if quick else (1, 3, 8, 20)
    cases = []
    print("complex Lorentzian: Q, SNR, feedthrough, points, ±span/Γ")
    for q, snr, ft, n, span in itertools.product(qs, snrs, feeds, points, spans):
        s = sweep_case(
            q=q, snr=snr, points=n, span_linewidths=span, feedthrough=ft, trials=trials, seed=seed(q, snr, ft, n, span)
        )
        cases.append(s)
        print(row(f"Q {q:7.0e} SNR {snr:7.0e} ft {ft:3.1f} n {n:5d} ±{span:2d}Γ", s), flush=True)
    return cases


def ringdown_grid(trials: int, quick: bool) -> list[CaseStats]:
    qs = (1e2, 1e4, 1e6)
    snrs = (10, 100, 1e4)
    samples = (11, 101, 1601, 10000)
    records = (3.0, 5.0)
    residuals = (0.0, 0.05)
    filters = ((None, None), (1 / 30, 2))
    if quick:
        qs, samples = (1e2, 1e6), (11, 1601)
    cases = []
    no_constant = NO_CONSTANT
    print("ring-down: Q, SNR, samples, record/τ, residual, lock-in τ_LI/τ (order)")
    for q, snr, n, rec, res, (tc, order) in itertools.product(qs, snrs, samples, records, residuals, filters):
        s, closed = ringdown_case(
            q=q,
            snr=snr,
            samples=n,
            record_taus=rec,
            residual_fraction=res,
            time_constant_taus=tc,
            filter_order=order,
            trials=trials,
            seed=seed(q, snr, n, rec, res, tc),
        )
        cases.append(s)
        filt = f"{tc:.3f}({order})" if tc else "none    "
        label = f"Q {q:7.0e} SNR {snr:7.0e} n {n:5d} {rec:.0f}τ res {res:4.2f} LI {filt}"
        print(row(label, s, f"  σ/closed {closed:5.2f}"), flush=True)
        if res == 0.0:  # the drive truly off: the fit without the constant, against the same bounds
            s0, closed0 = ringdown_case(
                q=q,
                snr=snr,
                samples=n,
                record_taus=rec,
                residual_fraction=res,
                time_constant_taus=tc,
                filter_order=order,
                residual=False,
                trials=trials,
                seed=seed(q, snr, n, rec, res, tc),
            )
            no_constant.append(s0)
            print(row(label.replace("res 0.00", "no const"), s0, f"  σ/closed {closed0:5.2f}"), flush=True)
    return cases


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=200)
    p.add_argument("--only", choices=("lorentzian", "ringdown"))
    p.add_argument("--quick", action="store_true", help="a smaller grid")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    lor = lorentzian_grid(a.trials, a.quick) if a.only in (None, "lorentzian") else []
    rd = ringdown_grid(a.trials, a.quick) if a.only in (None, "ringdown") else []
    print()
    if lor:
        summary("lorentzian", lor, crlb=False)
    if rd:
        summary("ringdown  ", rd, crlb=True)
        summary("ringdown, no constant", NO_CONSTANT, crlb=True)
    print(
        f"an exact 68 % interval misses 68 ± 7 % by chance in {100 * chance_misses(a.trials):.1f} % of "
        f"cases at {a.trials} trials"
    )
    print(f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

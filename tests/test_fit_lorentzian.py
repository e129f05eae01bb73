"""The complex Lorentzian: accuracy and honest σ on synthetic data with known truth, flags, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from labq.fit import FitError, fit_lorentzian
from labq.fit import synthetic as syn
from labq.fit.montecarlo import sweep_case

# Corners of the acceptance grid (benchmarks/fit_accuracy.py runs all of it), 200 trials each.
# Coverage tolerance: 68 ± 7 % is ±2.1 binomial sigma at 200 trials; the bias limit is the 0.3 %,
# for cases whose σ_Q/Q is small enough (≤ 1 %) that the median of 200 trials resolves it.
CORNERS = [
    dict(q=1e2, snr=1e4, points=11, span_linewidths=1, feedthrough=0.5),
    dict(q=1e6, snr=100, points=1601, span_linewidths=20, feedthrough=0.5),
    dict(q=1e4, snr=100, points=101, span_linewidths=3, feedthrough=0.2),
    dict(q=1e6, snr=1e4, points=101, span_linewidths=20, feedthrough=0.0),
    dict(q=1e2, snr=10, points=1601, span_linewidths=3, feedthrough=0.5),
]


@pytest.mark.parametrize("case", CORNERS, ids=lambda c: "Q{q:g}-snr{snr:g}-n{points}-span{span_linewidths}".format(**c))
def test_unbiased_and_covering_at_grid_corners(case):
    s = sweep_case(**case, trials=200, seed=7)
    assert s.errors == 0 and s.flagged == 0
    assert abs(s.median_bias) < 0.003
    assert 0.61 <= s.coverage <= 0.75
    assert 0.85 < s.sigma_over_crlb < 1.15  # efficient: σ_Q at the Cramér–Rao bound of the same model


def test_low_snr_case_is_flagged_not_silent():
    # 11 points at SNR 10: σ_Q/Q ≈ 15 %, the median is biased by several %; the result must say so.
    s = sweep_case(q=1e4, snr=10, points=11, span_linewidths=3, feedthrough=0.0, trials=200, seed=3)
    assert s.flagged > 0.95 and "low_snr" in s.flags
    assert 0.55 <= s.coverage <= 0.8  # the error bar still roughly covers


def test_recovers_truth_and_background():
    f, z, truth = syn.sweep(
        q=5e4, snr=1e3, points=201, span_linewidths=4, feedthrough=0.3, rng=np.random.default_rng(1)
    )
    r = fit_lorentzian(f, z[0])
    assert r.method == "lorentzian" and r.n == 201 and r.flags == ()
    assert abs(r.q - 5e4) < 4 * r.q_sigma
    assert abs(r.f0_hz - truth.f0_hz) < 4 * r.f0_sigma_hz
    assert r.extra["feedthrough_ratio"] == pytest.approx(0.3, rel=0.05)
    assert 0.7 < r.chi2_red < 1.3


def test_conjugate_convention_gives_the_same_q():
    f, z, _ = syn.sweep(q=1e4, snr=300, points=81, span_linewidths=3, rng=np.random.default_rng(2))
    a, b = fit_lorentzian(f, z[0]), fit_lorentzian(f, np.conj(z[0]))
    assert a.q == pytest.approx(b.q, rel=1e-9) and a.extra["sense"] == -b.extra["sense"]


def test_unsorted_frequencies_are_accepted():
    f, z, _ = syn.sweep(q=1e4, snr=300, points=81, span_linewidths=3, rng=np.random.default_rng(2))
    order = np.random.default_rng(0).permutation(f.size)
    assert fit_lorentzian(f[order], z[0][order]).q == pytest.approx(fit_lorentzian(f, z[0]).q, rel=1e-9)


def test_flags_few_points_and_peak_at_edge():
    f, z, _ = syn.sweep(q=1e4, snr=1e3, points=11, span_linewidths=20, rng=np.random.default_rng(4))
    assert "few_points_in_linewidth" in fit_lorentzian(f, z[0]).flags
    f, z, _ = syn.sweep(
        q=1e4, snr=1e3, points=101, span_linewidths=3, offset_linewidths=3.2, rng=np.random.default_rng(5)
    )
    assert "peak_at_edge" in fit_lorentzian(f, z[0]).flags


def test_flags_a_sweep_faster_than_the_resonator_settles():
    f, z, _ = syn.sweep(q=1e4, snr=1e3, points=101, span_linewidths=3, rng=np.random.default_rng(6))
    tau_s = 1e4 / (np.pi * 4000.0)  # 0.8 s
    assert "swept_too_fast" in fit_lorentzian(f, z[0], settle_s=1.0 * tau_s).flags
    assert "swept_too_fast" not in fit_lorentzian(f, z[0], settle_s=5.0 * tau_s).flags


def test_poor_fit_on_two_modes():
    f = np.linspace(3999.0, 4001.0, 401)
    z = 1 / (1 + 2j * (f - 3999.8) / 0.1) + 0.8 / (1 + 2j * (f - 4000.3) / 0.1)
    z = z + 1e-3 * np.random.default_rng(0).standard_normal(f.size)
    r = fit_lorentzian(f, z)
    assert "poor_fit" in r.flags and r.chi2_red > 10


@pytest.mark.parametrize(
    ("frequency", "response", "message"),
    [
        (np.linspace(1, 2, 50), np.ones(50), "flat"),
        (np.linspace(1, 2, 1), np.ones(1), "at least"),
        (np.linspace(1, 2, 50), np.r_[np.nan, np.ones(49)], "non-finite"),
        (np.ones(50), np.arange(50.0), "does not vary"),
        (np.linspace(1, 2, 50), np.ones(49), "has 50 values"),
        ([[1.0, 2.0]], [[1.0, 2.0]], "one-dimensional"),
    ],
)
def test_degenerate_input_is_a_clear_error(frequency, response, message):
    with pytest.raises(FitError, match=message):
        fit_lorentzian(frequency, response)


def test_pure_noise_is_no_resonance():
    rng = np.random.default_rng(11)
    refused = 0
    for _ in range(50):
        z = rng.standard_normal(101) + 1j * rng.standard_normal(101)
        try:
            fit_lorentzian(np.linspace(3999, 4001, 101), z)
        except FitError as exc:
            assert "no resonance" in str(exc)
            refused += 1
    assert refused >= 45  # Δχ² > 25 for 4 parameters: rare false alarms even after the search over f0, Γ

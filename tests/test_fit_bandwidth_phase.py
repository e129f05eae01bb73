"""The 3 dB method (its feedthrough bias measured and flagged) and the phase cross-check."""

from __future__ import annotations

import numpy as np
import pytest

from labq.fit import FitError, fit_bandwidth, fit_lorentzian, fit_phase
from labq.fit import synthetic as syn
from labq.fit.bandwidth import half_power_points


def test_half_power_points_of_an_exact_lorentzian():
    f = np.linspace(-5, 5, 2001)
    p = 1 / (1 + (2 * f / 1.0) ** 2)
    lo, hi = half_power_points(f, p)
    assert lo[0] == pytest.approx(-0.5, abs=1e-5) and hi[0] == pytest.approx(0.5, abs=1e-5)


def test_3db_agrees_with_the_lorentzian_without_feedthrough():
    f, z, _ = syn.sweep(q=2e4, snr=1e3, points=201, span_linewidths=3, rng=np.random.default_rng(1))
    r = fit_bandwidth(f, z[0])
    assert r.method == "bandwidth" and "feedthrough_bias" not in r.flags
    assert abs(r.q / 2e4 - 1) < 4 * r.q_sigma / 2e4 + 0.002  # + the interpolation bias at 0.03 Γ spacing


@pytest.mark.parametrize("feedthrough", [0.2, 0.5])
def test_3db_feedthrough_bias_is_measured_and_flagged(feedthrough):
    f, z, _ = syn.sweep(
        q=2e4, snr=1e3, points=201, span_linewidths=3, feedthrough=feedthrough, rng=np.random.default_rng(2)
    )
    r = fit_bandwidth(f, z[0])
    assert "feedthrough_bias" in r.flags
    measured = r.q / 2e4 - 1
    assert abs(measured) > 0.03  # docs/measurement.md#3-db-bandwidth: tens of % at |B|/A = 0.2-0.5
    # the bias the method reports is the bias it has (same data, noiseless model)
    assert r.extra["feedthrough_bias"] == pytest.approx(measured, abs=0.01)
    assert abs(fit_lorentzian(f, z[0]).q / 2e4 - 1) < 0.01  # the complex Lorentzian is not fooled


def test_3db_sigma_is_honest():
    f, z, _ = syn.sweep(q=1e4, snr=100, points=61, span_linewidths=3, trials=200, rng=np.random.default_rng(3))
    q = np.array([fit_bandwidth(f, row).q for row in z])
    sig = np.array([fit_bandwidth(f, row).q_sigma for row in z[:40]])
    assert np.median(sig) == pytest.approx(np.std(q), rel=0.25)


def test_3db_span_too_narrow_is_an_error():
    f, z, _ = syn.sweep(q=1e4, snr=1e3, points=41, span_linewidths=0.3, rng=np.random.default_rng(4))
    with pytest.raises(FitError, match="span too narrow"):
        fit_bandwidth(f, z[0])


def test_phase_cross_check_agrees_with_the_lorentzian():
    f, z, _ = syn.sweep(
        q=5e4, snr=300, points=101, span_linewidths=3, feedthrough=0.4, trials=100, rng=np.random.default_rng(5)
    )
    rs = [fit_phase(f, row) for row in z]
    q = np.array([r.q for r in rs])
    assert abs(np.median(q) / 5e4 - 1) < 0.003  # background removed first: unbiased
    cover = np.mean(np.abs(q - 5e4) <= np.array([r.q_sigma for r in rs]))
    assert 0.5 < cover < 0.85  # σ ignores the background's own uncertainty: roughly, not exactly, 68 %
    assert all(r.method == "phase" for r in rs)


@pytest.mark.parametrize("fit", [fit_bandwidth, fit_phase])
def test_pure_noise_is_no_resonance_for_the_cross_checks(fit):
    rng = np.random.default_rng(12)
    z = rng.standard_normal(101) + 1j * rng.standard_normal(101)
    with pytest.raises(FitError, match="no resonance"):
        fit(np.linspace(3999, 4001, 101), z)

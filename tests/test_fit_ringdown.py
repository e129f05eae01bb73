"""The ring-down fit: accuracy, σ at the Cramér–Rao bound, the lock-in transient, flags, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labq.fit import FitError, fit_ringdown
from labq.fit import synthetic as syn
from labq.fit.montecarlo import ringdown_case
from labq.fit.ringdown import transient_s

CORNERS = [
    dict(q=1e2, snr=1e4, samples=11, record_taus=3.0, residual_fraction=0.05),
    dict(
        q=1e6, snr=100, samples=1601, record_taus=5.0, residual_fraction=0.05, time_constant_taus=1 / 30, filter_order=2
    ),
    dict(
        q=1e4, snr=1e4, samples=101, record_taus=3.0, residual_fraction=0.0, time_constant_taus=1 / 30, filter_order=1
    ),
    dict(q=1e4, snr=100, samples=10000, record_taus=5.0, residual_fraction=0.05),
]


@pytest.mark.parametrize("case", CORNERS, ids=lambda c: "Q{q:g}-snr{snr:g}-n{samples}".format(**c))
def test_unbiased_covering_and_near_the_bound(case):
    s, _ = ringdown_case(**case, trials=200, seed=5)
    assert s.errors == 0 and s.flagged == 0
    assert abs(s.median_bias) < 0.003
    assert 0.61 <= s.coverage <= 0.75  # 68 ± 7 %: ±2.1 binomial sigma at 200 trials
    assert s.sigma_over_crlb < 1.5  # the bound of the same 6-parameter model (with the constant)


def test_without_the_constant_sigma_meets_the_closed_form_bound():
    # docs/measurement.md#ring-down-bound: σ_τ/τ ≥ 2 sqrt(S_q/(A²τ)) for a record ≥ 3τ and no background.
    s, over_closed = ringdown_case(
        q=1e4, snr=100, samples=1601, record_taus=5.0, residual_fraction=0.0, residual=False, trials=200, seed=9
    )
    assert 0.61 <= s.coverage <= 0.75
    assert 0.8 < over_closed < 1.2


def test_recovers_detuning_and_residual():
    t, z, truth = syn.ringdown(
        q=3e4, snr=500, samples=2000, residual_fraction=0.05, detuning_taus=2.0, rng=np.random.default_rng(1)
    )
    r = fit_ringdown(t, z[0], truth.demod_hz)
    assert r.flags == () and r.method == "ringdown"
    assert abs(r.f0_hz - truth.f0_hz) < 4 * r.f0_sigma_hz
    assert abs(r.q - 3e4) < 4 * r.q_sigma
    assert r.extra["detuning_hz"] == pytest.approx(truth.f0_hz - truth.demod_hz, rel=0.01)
    assert complex(r.extra["residual_re"], r.extra["residual_im"]) == pytest.approx(truth.residual, abs=0.005)
    assert r.extra["tau_s"] == pytest.approx(truth.tau_s, rel=0.01)


def test_dropping_the_lock_in_transient_removes_its_bias():
    # τ_LI = τ/10: fitting from t = 0 biases τ by ≈ +3 % (docs/measurement.md#lock-in-filter); dropping it does not.
    t, z, truth = syn.ringdown(
        q=1e4, snr=3e3, samples=2000, time_constant_taus=0.1, filter_order=1, rng=np.random.default_rng(2)
    )
    blind = fit_ringdown(t, z[0], truth.demod_hz)
    known = fit_ringdown(t, z[0], truth.demod_hz, time_constant_s=truth.time_constant_s, filter_order=1)
    assert blind.q / 1e4 - 1 > 0.01
    assert abs(known.q / 1e4 - 1) < 3 * known.q_sigma / 1e4
    assert known.extra["dropped_s"] == pytest.approx(5 * truth.time_constant_s)


def test_settling_multiples_follow_the_filter_order():
    assert [transient_s(1.0, n) for n in (1, 2, 3, 4)] == [5.0, 7.0, 9.0, 10.0]
    assert transient_s(None, 2) == 0.0


def test_flags_a_time_constant_too_long_and_a_short_record():
    t, z, truth = syn.ringdown(
        q=1e4, snr=1e3, samples=500, time_constant_taus=0.3, filter_order=1, rng=np.random.default_rng(3)
    )
    r = fit_ringdown(t, z[0], truth.demod_hz, time_constant_s=truth.time_constant_s, filter_order=1)
    assert "time_constant_too_long" in r.flags
    t, z, truth = syn.ringdown(q=1e4, snr=1e3, samples=500, record_taus=0.5, rng=np.random.default_rng(4))
    assert "short_record" in fit_ringdown(t, z[0], truth.demod_hz).flags


def test_a_growing_envelope_is_refused():
    t = np.linspace(0, 1, 200)
    z = np.exp(t / 0.3) * np.exp(2j * math.pi * 3 * t)
    with pytest.raises(FitError, match="does not decay"):
        fit_ringdown(t, z, 4000.0)


def test_pure_noise_is_no_decay():
    rng = np.random.default_rng(5)
    z = rng.standard_normal(300) + 1j * rng.standard_normal(300)
    with pytest.raises(FitError, match="no decay|does not decay"):
        fit_ringdown(np.linspace(0, 1, 300), z, 4000.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(demod_hz=float("nan")), "demod_hz"),
        (dict(demod_hz=-1.0), "demod_hz"),
        (dict(demod_hz=4000.0, time_constant_s=0.5), "left after dropping"),
        (dict(demod_hz=4000.0, time_constant_s=1e-3, filter_order=0), "filter_order"),
    ],
)
def test_bad_settings_are_clear_errors(kwargs, message):
    t = np.linspace(0, 1, 100)
    with pytest.raises(FitError, match=message):
        fit_ringdown(t, np.exp(-t / 0.2 + 0j), **kwargs)


def test_flat_and_nan_envelopes_are_clear_errors():
    t = np.linspace(0, 1, 100)
    with pytest.raises(FitError, match="flat"):
        fit_ringdown(t, np.ones(100), 4000.0)
    with pytest.raises(FitError, match="non-finite"):
        fit_ringdown(t, np.r_[np.ones(99), np.nan], 4000.0)


@pytest.mark.parametrize("order", [1, 4])
def test_sigma_is_honest_for_lockin_filtered_noise(order):
    """A lock-in sampled faster than its filter forgets gives correlated samples: σ_Q must still cover the
    true error 68 ± 7 % of the time, and χ²_red stay near 1 (no false poor_fit)."""
    rng = np.random.default_rng(order)
    t, zs, truth = syn.ringdown(
        q=4e4,
        snr=300,
        samples=1500,
        record_taus=5.0,
        time_constant_taus=1 / 30,
        filter_order=order,
        residual_fraction=0.01,
        trials=200,
        rng=rng,
        filtered_noise=True,
    )
    results = [
        fit_ringdown(t, z, truth.demod_hz, time_constant_s=truth.time_constant_s, filter_order=order) for z in zs
    ]
    q = np.array([r.q for r in results])
    sigma = np.array([r.q_sigma for r in results])
    coverage = np.mean(np.abs(q - truth.q) <= sigma)
    assert 0.61 <= coverage <= 0.75, coverage
    assert np.median([r.chi2_red for r in results]) == pytest.approx(1.0, abs=0.35)
    assert sum("poor_fit" in r.flags for r in results) <= 10
    assert abs(np.median(q) / truth.q - 1) < 0.003


def _lockin_fits(trials, seed, **kwargs):
    case = dict(q=1e5, snr=1000, samples=1500, record_taus=3.0, time_constant_taus=1 / 30, filter_order=4)
    case.update(kwargs)
    t, zs, truth = syn.ringdown(
        **case, residual_fraction=0.01, trials=trials, rng=np.random.default_rng(seed), filtered_noise=True
    )
    return t, zs, truth


def test_a_chirp_is_fitted_where_the_device_drifts():
    """f0 moving 0.5 Γ during a 3τ record biases a fit without the chirp by +16 %; the significance test
    adds the chirp term and Q and f0 (at the cut) come back within their σ."""
    t, zs, truth = _lockin_fits(60, 11, chirp_linewidths=0.5)
    opts = dict(time_constant_s=truth.time_constant_s, filter_order=4)
    blind = [fit_ringdown(t, z, truth.demod_hz, chirp=False, **opts) for z in zs[:10]]
    assert np.median([r.q for r in blind]) / truth.q - 1 > 0.05
    fits = [fit_ringdown(t, z, truth.demod_hz, **opts) for z in zs]
    q = np.array([r.q for r in fits])
    sigma = np.array([r.q_sigma for r in fits])
    assert all(math.isfinite(r.extra["chirp_sigma_hz_per_s"]) for r in fits)
    assert abs(np.median(q) / truth.q - 1) < 0.003
    assert 0.5 <= np.mean(np.abs(q - truth.q) <= sigma) <= 0.85
    rate = 0.5 * truth.f0_hz / truth.q / (3.0 * truth.tau_s)
    assert np.median([r.extra["chirp_hz_per_s"] for r in fits]) == pytest.approx(rate, rel=0.1)
    assert np.median([abs(r.f0_hz - truth.f0_hz) / r.f0_sigma_hz for r in fits]) < 1.0


@pytest.mark.parametrize("order", [1, 4])
def test_chi2_counts_the_correlated_samples_and_filter_terms_only_where_significant(order):
    """Residual dof 2n − tr(P R) (R the filter's noise correlation): χ²_red ≈ 1, not 0.72 (4 poles at 8
    samples per time constant); the filter's leftover transient, which at SNR 300 would shift Q by under
    0.25 σ, is left out instead of inflating σ."""
    t, zs, truth = _lockin_fits(60, 12 + order, snr=300, filter_order=order, record_taus=5.0)
    fits = [fit_ringdown(t, z, truth.demod_hz, time_constant_s=truth.time_constant_s, filter_order=order) for z in zs]
    assert np.median([r.chi2_red for r in fits]) == pytest.approx(1.0, abs=0.1)
    assert np.mean([r.extra["filter_terms"] == 0 for r in fits]) >= 0.85
    assert np.median([r.extra["effective_samples"] for r in fits]) < 0.2 * fits[0].n


def test_filter_terms_are_fitted_where_leaving_them_out_would_bias_q():
    """4 poles at SNR 1e4: the leftover transient matters, so its terms are fitted (σ honest); a test on
    the data would drop them where the noise happens to hide them and σ would under-cover."""
    t, zs, truth = _lockin_fits(40, 21, snr=1e4, filter_order=4, record_taus=5.0, q=4e4)
    fits = [fit_ringdown(t, z, truth.demod_hz, time_constant_s=truth.time_constant_s, filter_order=4) for z in zs]
    assert all(r.extra["filter_terms"] == 4 for r in fits)
    q = np.array([r.q for r in fits])
    assert abs(np.median(q) / truth.q - 1) < np.median([r.q_sigma for r in fits]) / truth.q

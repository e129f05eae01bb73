"""Guards of the measurement procedure against numbers that would stall a bench: the settle wait of a
stepped sweep where resonator and lock-in filter are equally fast, and a retry after a poor fit."""

from __future__ import annotations

import math

import pytest
from scipy.integrate import quad

from labq.results import FitResult
from labq.runner.measurement import Estimate, recentred, step_residual


def _convolved(t_s: float, tau_s: float, time_constant_s: float, stages: int = 4) -> float:
    """The resonator's transient e^(−t/τ) through `stages` RC stages, by quadrature (the definition)."""
    b = 1.0 / time_constant_s

    def integrand(s: float) -> float:
        return (
            b**stages * s ** (stages - 1) * math.exp(-b * s) / math.factorial(stages - 1) * math.exp(-(t_s - s) / tau_s)
        )

    return quad(integrand, 0.0, t_s, epsabs=0.0, epsrel=1e-12, limit=200)[0]


@pytest.mark.parametrize("relative", [0.0, 1e-9, 1e-6, -1e-6, 1e-4, 0.3, -0.5])
def test_the_step_residual_is_exact_where_resonator_and_filter_are_equally_fast(relative):
    time_constant_s = 1.0
    tau_s = time_constant_s * (1.0 + relative)
    for t_s in (5.0, 20.0, 40.0):
        filter_tail = math.exp(-t_s) * sum(t_s**k / math.factorial(k) for k in range(4))
        expected = filter_tail + _convolved(t_s, tau_s, time_constant_s)
        assert step_residual(t_s, tau_s, time_constant_s) == pytest.approx(expected, rel=1e-7)


def test_a_retry_after_a_poor_fit_keeps_the_estimated_q():
    estimate = Estimate(4000.0, 1e5)
    wild = FitResult("sweep", 4000.3, 0.01, 1e13, 1e12, 1.0, 31, ("poor_fit",))
    fair = FitResult("sweep", 4000.3, 0.01, 2.5e5, 1e3, 1.0, 31)
    assert recentred(estimate, wild) == Estimate(4000.3, 1e5)
    assert recentred(estimate, fair) == Estimate(4000.3, 2.5e5)

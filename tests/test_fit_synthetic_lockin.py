"""The synthetic lock-in model's closed form against the stacked linear system stepped by expm."""

from __future__ import annotations

import numpy as np
import pytest

from labq.fit import synthetic


@pytest.mark.parametrize("order", [1, 2, 3, 4])
@pytest.mark.parametrize("time_constant_taus", [0.01, 0.3, 3.0])
def test_closed_form_matches_the_stepped_system(order, time_constant_taus, monkeypatch):
    tau = 0.05
    lam = complex(1.0 / tau, -0.4 / tau)
    k = time_constant_taus * tau
    t = np.r_[np.linspace(0.0, 6 * tau, 400), 6.5 * tau, 9 * tau]  # uneven steps at the end
    a0, residual = 0.8 + 0.3j, -0.05 + 0.02j
    closed = synthetic._lockin_filtered(t, a0, residual, lam, k, order)
    monkeypatch.setattr(synthetic, "_CLOSED_FORM_MIN_GAP", np.inf)  # force the expm stepping
    stepped = synthetic._lockin_filtered(t, a0, residual, lam, k, order)
    assert closed[0] == pytest.approx(a0, abs=1e-15)
    np.testing.assert_allclose(closed, stepped, rtol=0, atol=1e-12)
    assert np.max(np.abs(closed - residual)) > 1e-3  # not trivially at the residual


def test_filter_pole_at_the_decay_uses_the_stepped_system():
    tau = 0.05
    lam = complex(1.0 / tau, 0.0)
    out = synthetic._lockin_filtered(np.linspace(0.0, 0.3, 50), 1.0 + 0j, 0j, lam, tau, 2)  # λT = 1
    assert np.all(np.isfinite(out)) and out[0] == pytest.approx(1.0)

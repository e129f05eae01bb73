"""`labq.fit.checks.correlate_rows`: R·row with R the Toeplitz correlation matrix, against the matrix itself."""

import numpy as np
import pytest

from labq.fit.checks import correlate_rows


@pytest.mark.parametrize(("n", "lags"), [(1, 0), (7, 1), (50, 12), (40, 39), (30, 45)])
@pytest.mark.parametrize("complex_rows", [False, True])
def test_correlate_rows_is_the_toeplitz_product(n, lags, complex_rows):
    rng = np.random.default_rng(n + lags)
    rho = np.r_[1.0, rng.uniform(-0.5, 0.9, lags)]
    rows = rng.normal(size=(3, n))
    if complex_rows:
        rows = rows + 1j * rng.normal(size=(3, n))
    lag = np.abs(np.subtract.outer(np.arange(n), np.arange(n)))
    matrix = np.where(lag < rho.size, rho[np.minimum(lag, rho.size - 1)], 0.0)
    out = correlate_rows(rows, rho)
    assert out.shape == rows.shape and np.iscomplexobj(out) == complex_rows
    np.testing.assert_allclose(out, rows @ matrix.T, rtol=0, atol=1e-12 * np.abs(rows).sum())

"""Variable projection for complex models that are linear in all but a few real parameters.

The model is y ≈ Φ(θ) c: the columns of Φ depend on the nonlinear θ (f0 and width, or decay rate and
detuning), the complex coefficients c (amplitude, background) enter linearly. For each θ the best c is a
small complex least-squares solve, so Levenberg–Marquardt runs on θ alone (Golub & Pereyra 1973, with
Kaufman's Jacobian, whose gradient is exact). Uncertainties come from the full-model Jacobian.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

# basis(θ) -> (Φ as rows (k, n): one row per basis function, dΦ (p, m, n): ∂/∂θ_j of the first m rows,
# the only ones that depend on θ); complex. Rows, not columns: skinny complex products are fastest as
# contiguous dot products.
Basis = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Projection:
    theta: np.ndarray  # nonlinear parameters
    coef: np.ndarray  # complex linear coefficients
    residual: np.ndarray  # y - Φ c
    cost: float  # sum |residual|^2
    iterations: int
    converged: bool


# Skinny products as dot products of contiguous rows (BLAS level 1, single-threaded at these sizes) and
# ufunc sums: a threaded matrix product on a busy machine turns these microseconds into milliseconds.
def gram(rows: np.ndarray, other: np.ndarray | None = None) -> np.ndarray:
    """Aᴴ B for row stacks A (k, n) and B (l, n); Hermitian symmetry when B is A."""
    k = rows.shape[0]
    if other is None:
        out = np.empty((k, k), dtype=complex)
        for i in range(k):
            for j in range(i, k):
                out[i, j] = np.vdot(rows[i], rows[j])
                out[j, i] = out[i, j].conjugate()
        return out
    out = np.empty((k, other.shape[0]), dtype=complex)
    for i in range(k):
        for j in range(other.shape[0]):
            out[i, j] = np.vdot(rows[i], other[j])
    return out


def real_gram(rows: np.ndarray) -> np.ndarray:
    """Re(Aᴴ A) for a row stack A (k, n): the real dot products of the interleaved (re, im) rows."""
    v = np.ascontiguousarray(rows).view(float)
    return v @ v.T


def combine(coef: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Σ_k c_k row_k."""
    out = coef[0] * rows[0]
    tmp = np.empty_like(out)
    for k in range(1, rows.shape[0]):
        np.multiply(rows[k], coef[k], out=tmp)
        out += tmp
    return out


def dots(rows: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(row_kᴴ y)_k."""
    return np.array([np.vdot(r, y) for r in rows])


def project(y: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(G⁻¹ of the basis' Gram matrix, the coefficients, the residual, its squared norm) by the normal
    equations of the small, well-scaled basis."""
    g = gram(rows)
    try:
        ginv = np.linalg.inv(g)
    except np.linalg.LinAlgError:
        ginv = np.linalg.pinv(g)
    coef = ginv @ dots(rows, y)
    res = combine(coef, rows)
    np.subtract(y, res, out=res)
    return ginv, coef, res, float(np.vdot(res, res).real)


def cost_at(y: np.ndarray, basis: Basis, theta: np.ndarray) -> float:
    """The projected cost ‖y − Φ(θ)c(θ)‖² at θ (inf where the basis is not finite)."""
    rows, _ = basis(np.asarray(theta, dtype=float))
    if not np.all(np.isfinite(rows)):
        return np.inf
    return project(y, rows)[3]


def solve(
    y: np.ndarray,
    basis: Basis,
    theta0: np.ndarray,
    *,
    max_iter: int = 60,
    rtol: float = 1e-10,
    bounds: Callable[[np.ndarray], bool] | None = None,
) -> Projection:
    """Levenberg–Marquardt on the (two or three) nonlinear parameters of a separable complex least squares.

    `bounds(θ)` may reject a trial step (returns False) to keep θ in its valid domain.
    """
    theta = np.asarray(theta0, dtype=float).copy()
    rows, drows = basis(theta)
    ginv, coef, res, cost = project(y, rows)
    mu = 1e-3
    converged = False
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - the count is reported
        m = drows.shape[1]
        # (p, n): ∂(Φc)/∂θ_j at fixed c
        d = coef[0] * drows[:, 0] if m == 1 else np.tensordot(coef[:m], drows, axes=([0], [1]))
        proj = ginv @ gram(rows, d)  # (k, p)
        jac = np.empty_like(d)  # Kaufman: −P⊥ ∂Φ c, the residual's Jacobian
        for j in range(d.shape[0]):
            jac[j] = combine(proj[:, j], rows)
        jac -= d
        a = gram(jac).real
        g = dots(jac, res).real
        diag = np.maximum(np.diag(a), 1e-300)
        try:  # Gauss–Newton's predicted decrease: below rtol of the cost, θ is converged
            if float(g @ np.linalg.solve(a, g)) <= rtol * cost:
                converged = True
                break
        except np.linalg.LinAlgError:
            pass
        improved = False
        for _ in range(12):
            try:
                step = np.linalg.solve(a + mu * np.diag(diag), -g)
            except np.linalg.LinAlgError:
                mu *= 10.0
                continue
            trial = theta + step
            if bounds is not None and not bounds(trial):
                mu *= 10.0
                continue
            rows_t, drows_t = basis(trial)
            if not np.all(np.isfinite(rows_t)):
                mu *= 10.0
                continue
            ginv_t, coef_t, res_t, cost_t = project(y, rows_t)
            if cost_t <= cost:
                small = abs(cost - cost_t) <= rtol * cost and bool(np.all(np.abs(step) <= 1e-6 * (1 + np.abs(theta))))
                theta, rows, drows, ginv, coef, res = trial, rows_t, drows_t, ginv_t, coef_t, res_t
                cost = cost_t
                mu = max(mu / 10.0, 1e-12)
                improved = True
                converged = small or cost == 0.0
                break
            mu *= 10.0
        if not improved:
            # No downhill step at any damping: θ is at a minimum to numerical precision.
            converged = True
            break
        if converged:
            break
    return Projection(theta, coef, res, cost, it, converged)


def covariance(jac: np.ndarray, cost: float, n_points: int) -> tuple[np.ndarray, float]:
    """Parameter covariance from the full complex Jacobian (one row per real parameter), scaled by the
    residual variance per quadrature s² = cost / (2n − p); returns (cov, s²)."""
    p = jac.shape[0]
    dof = 2 * n_points - p
    s2 = cost / dof if dof > 0 else np.nan
    a = real_gram(jac)
    try:
        cov = np.linalg.inv(a) * s2
    except np.linalg.LinAlgError:
        cov = np.full((p, p), np.nan)
    return cov, s2


def complex_rows(rows: np.ndarray) -> np.ndarray:
    """Jacobian rows of Φc with respect to Re c_k and Im c_k: Φ_k and iΦ_k, interleaved."""
    k, n = rows.shape
    out = np.empty((2 * k, n), dtype=complex)
    out[0::2] = rows
    out[1::2] = 1j * rows
    return out

"""Complex Lorentzian with a complex background: the default estimator for a frequency sweep.

    H(f) = a / (1 + 2i·s·(f − f0)/Γ) + b0 + b1·(f − fc),   Q = f0/Γ

a, b0, b1 complex (amplitude with phase, feedthrough offset and slope), s = ±1 the sense in which the
response circles (fixed from the data, so X + iY and X − iY conventions both fit). Solved by variable
projection on (f0, ln Γ) in span-scaled units; σ from the full 8-parameter Jacobian scaled by the residuals.

With the read time of each point (`time_s`) and a sweep whose time order is not its frequency order (an
up/down pair, `labq.runner.measurement.measure_sweep`), the centre may move linearly in time,
f0(t) = f0 + ḟ·(t − t_mid), fitted as a third nonlinear parameter (docs/fitting.md#drift): Q and f0 are
then those at the sweep's mid time, and their σ include the drift's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from labq.fit import checks, varpro
from labq.fit.flags import (
    DRIFT_BIAS,
    FEW_POINTS_IN_LINEWIDTH,
    LOW_SNR,
    LOW_SNR_REL_SIGMA,
    PEAK_AT_EDGE,
    POOR_FIT,
    SWEPT_TOO_FAST,
    FitError,
)
from labq.results import FitResult

N_PARAMS = 8
DRIFT_MAX_TIME_CORRELATION = 0.9  # |corr(f, t)| above this: drift and width cannot be told apart
DRIFT_BIAS_LINEWIDTHS = 0.1  # drift_bias: f0 moved more than this many Γ during the sweep (significantly)
DRIFT_SIGNIFICANCE = 3.0  # ... and by more than this many σ of the fitted rate
_LN_GAMMA_RANGE = (-18.0, 8.0)  # Γ between 1e-8 and 3e3 half-spans


@dataclass(frozen=True)
class LorentzianSolution:
    """The fitted complex Lorentzian in physical units, with the covariance of (f0, Γ)."""

    f0_hz: float
    linewidth_hz: float
    amplitude: complex
    background: complex  # b0 at fc
    slope_per_hz: complex  # b1
    centre_hz: float  # fc
    sense: int  # s
    cov_f0_gamma: np.ndarray  # 2x2, Hz²
    amplitude_sigma: float
    s2: float  # residual variance per quadrature
    residual: np.ndarray
    n: int
    converged: bool
    iterations: int
    drift_hz_per_s: float = 0.0  # ḟ, when fitted (f0 is the centre at time_centre_s)
    drift_sigma_hz_per_s: float = math.nan  # nan: not fitted
    time_centre_s: float = math.nan
    duration_s: float = math.nan  # first to last read

    @property
    def drift_fitted(self) -> bool:
        return math.isfinite(self.drift_sigma_hz_per_s)

    @property
    def drift_linewidths(self) -> float:
        """How far f0 moved during the sweep, in linewidths (0 when the drift was not fitted)."""
        if not self.drift_fitted:
            return 0.0
        return abs(self.drift_hz_per_s) * self.duration_s / self.linewidth_hz

    @property
    def q(self) -> float:
        return self.f0_hz / self.linewidth_hz

    @property
    def q_sigma(self) -> float:
        c = self.cov_f0_gamma
        rel2 = c[0, 0] / self.f0_hz**2 + c[1, 1] / self.linewidth_hz**2 - 2 * c[0, 1] / (self.f0_hz * self.linewidth_hz)
        return float(self.q * math.sqrt(max(rel2, 0.0)))

    def background_at(self, frequency_hz: np.ndarray | float) -> np.ndarray | complex:
        return self.background + self.slope_per_hz * (np.asarray(frequency_hz) - self.centre_hz)

    def resonance_at(self, frequency_hz: np.ndarray) -> np.ndarray:
        x = 2j * self.sense * (np.asarray(frequency_hz) - self.f0_hz) / self.linewidth_hz
        return self.amplitude / (1.0 + x)


def _basis(u: np.ndarray, sense: int, v: np.ndarray | None = None):
    """θ = (u0, ln γ), or (u0, ln γ, β) with the centre u0 + β·v moving in the scaled time v."""
    fixed = np.empty((3, u.size), dtype=complex)
    fixed[1] = 1.0
    fixed[2] = u

    def basis(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u0, gamma = theta[0], math.exp(theta[1])
        centre = u0 if v is None else u0 + theta[2] * v
        w = (2j * sense / gamma) * (u - centre)
        lor = 1.0 / (1.0 + w)
        rows = fixed.copy()
        rows[0] = lor
        lor2 = lor * lor
        d = np.empty((2 if v is None else 3, 1, u.size), dtype=complex)
        d[0, 0] = lor2 * (2j * sense / gamma)
        d[1, 0] = lor2 * w
        if v is not None:
            d[2, 0] = d[0, 0] * v
        return rows, d

    return basis


def _pole_start(u: np.ndarray, z: np.ndarray) -> tuple[float, float, int] | None:
    """(u0, γ, s) from the pole of Levy's linearised rational fit H (1 + q1 u) = p0 + p1 u + p2 u², with
    one Sanathanan–Koerner reweighting; None if it has no usable pole."""
    w = np.ones_like(u)
    pole = None
    for _ in range(2):
        m = np.stack([np.ones_like(u), u, u * u, -u * z]) * w
        try:
            sol = np.linalg.solve(varpro.gram(m), varpro.dots(m, z * w))
        except np.linalg.LinAlgError:
            return None
        q1 = sol[3]
        if q1 == 0 or not np.isfinite(q1):
            return None
        pole = -1.0 / q1
        w = 1.0 / np.maximum(np.abs(1.0 + q1 * u), 1e-12)
    if pole is None or not np.isfinite(pole) or pole.imag == 0:
        return None
    return float(pole.real), float(2 * abs(pole.imag)), 1 if pole.imag > 0 else -1


def _peak_starts(u: np.ndarray, z: np.ndarray) -> list[tuple[float, float, int]]:
    """(u0, γ, ±1) at the peak of |H − median|, the width from the count of points above half power."""
    du = float(np.median(np.diff(u))) if u.size > 1 else 1.0
    du = du if du > 0 else 2.0 / u.size
    d = np.abs(z - np.median(z.real) - 1j * np.median(z.imag))
    i = int(np.argmax(d))
    half = max(int(np.count_nonzero(d**2 >= d[i] ** 2 / 2)), 1)
    gamma = max(half * du, du)
    return [(float(u[i]), gamma, sense) for sense in (1, -1)]


def _start_candidates(u: np.ndarray, z: np.ndarray) -> list[tuple[float, float, int]]:
    """Closed-form starts (u0, γ, s): the rational fit's pole, then the |H| peak in both senses."""
    pole = _pole_start(u, z)
    return ([pole] if pole else []) + _peak_starts(u, z)


MULTISTART_POINTS = 400  # up to this many points every closed-form start is tried


def _best_start(u: np.ndarray, z: np.ndarray, multistart: bool | None = None) -> tuple[np.ndarray, int]:
    """The closed-form start (θ = (u0, ln γ), sense): the lowest projected cost among the candidates, or,
    on long sweeps, the rational fit's pole alone when it lies in the span with a sensible width."""
    lo, hi = _LN_GAMMA_RANGE

    def theta(u0: float, gamma: float) -> np.ndarray:
        return np.array([u0, math.log(min(max(gamma, math.exp(lo)), math.exp(hi)))])

    if not (u.size <= MULTISTART_POINTS if multistart is None else multistart):
        pole = _pole_start(u, z)
        if pole is not None and abs(pole[0]) < 1.0 and 0.5 * (u[1] - u[0]) < pole[1] < 20.0:
            return theta(pole[0], pole[1]), pole[2]
    best = None
    for u0, gamma, sense in _start_candidates(u, z):
        th = theta(u0, gamma)
        c = varpro.cost_at(z, _basis(u, sense), th)
        if best is None or c < best[0]:
            best = (c, th, sense)
    assert best is not None
    return best[1], best[2]


def start_estimate(frequency_hz: object, response: object) -> dict[str, float]:
    """The closed-form starting point the fit uses: f0_hz, linewidth_hz, sense, and the linear
    coefficients there (amplitude, background at the span centre, slope per Hz) as re/im floats."""
    f, z = checks.axis_and_response(frequency_hz, response, "frequency_hz", checks.MIN_SWEEP_POINTS)
    fc, h = 0.5 * (f[0] + f[-1]), 0.5 * (f[-1] - f[0])
    u = (f - fc) / h
    theta, sense = _best_start(u, z)
    coef = varpro.project(z, _basis(u, sense)(theta)[0])[1]
    return {
        "f0_hz": fc + h * theta[0],
        "linewidth_hz": h * math.exp(theta[1]),
        "sense": float(sense),
        "a_re": coef[0].real,
        "a_im": coef[0].imag,
        "b0_re": coef[1].real,
        "b0_im": coef[1].imag,
        "b1_re": coef[2].real / h,
        "b1_im": coef[2].imag / h,
    }


def _read_times(frequency_hz: object, time_s: object | None) -> np.ndarray | None:
    """The read times in the frequency order `axis_and_response` sorts to, or None when the drift cannot
    be told from the width (no times, times not finite, or time order ≈ frequency order)."""
    if time_s is None:
        return None
    f = np.asarray(frequency_hz, dtype=float)
    t = np.asarray(time_s, dtype=float)
    if t.shape != f.shape or t.size < checks.MIN_SWEEP_POINTS + 1 or not np.all(np.isfinite(t)) or np.ptp(t) <= 0:
        return None
    t = t[np.argsort(f, kind="stable")]
    f = np.sort(f, kind="stable")
    if abs(float(np.corrcoef(f, t)[0, 1])) > DRIFT_MAX_TIME_CORRELATION:
        return None
    return t


def solve_lorentzian(frequency_hz: object, response: object, time_s: object | None = None) -> LorentzianSolution:
    """Fit the complex Lorentzian with background; raises `FitError` on degenerate data.

    `time_s`: the read time of each point; when the time order differs enough from the frequency order
    (|corr| ≤ 0.9, an up/down pair), f0 is fitted linear in time as well."""
    t = _read_times(frequency_hz, time_s)
    f, z = checks.axis_and_response(frequency_hz, response, "frequency_hz", checks.MIN_SWEEP_POINTS)
    fc = 0.5 * (f[0] + f[-1])
    h = 0.5 * (f[-1] - f[0])
    u = (f - fc) / h
    lo, hi = _LN_GAMMA_RANGE

    theta0, sense = _best_start(u, z)
    basis = _basis(u, sense)

    def inside(theta: np.ndarray) -> bool:
        return bool(lo < theta[1] < hi and abs(theta[0]) < 50.0)

    sol = varpro.solve(z, basis, theta0, bounds=inside)
    if not sol.converged and u.size > MULTISTART_POINTS:  # the pole alone led nowhere: try every start
        theta0, sense = _best_start(u, z, multistart=True)
        basis = _basis(u, sense)
        sol = varpro.solve(z, basis, theta0, bounds=inside)
    drift: dict[str, float] = {}
    if t is not None:  # from the static fit, the centre free to move in time
        tc, ht = 0.5 * float(t.min() + t.max()), 0.5 * float(np.ptp(t))
        v = (t - tc) / ht
        basis_d = _basis(u, sense, v)
        sol_d = varpro.solve(z, basis_d, np.r_[sol.theta, 0.0], bounds=lambda th: inside(th) and abs(th[2]) < 50.0)
        if sol_d.cost <= sol.cost:
            sol, basis = sol_d, basis_d
            drift = {"time_centre_s": tc, "duration_s": 2 * ht, "scale": h / ht}
    rows, drows = basis(sol.theta)
    a = sol.coef[0]
    u0, gamma = float(sol.theta[0]), math.exp(float(sol.theta[1]))
    n_nl = drows.shape[0]
    jac = np.empty((6 + n_nl, u.size), dtype=complex)
    jac[:6] = varpro.complex_rows(rows)
    jac[6:] = a * drows[:, 0]  # ∂/∂u0, ∂/∂ln γ (, ∂/∂β)
    cov, s2 = varpro.covariance(jac, sol.cost, u.size)
    if t is not None:
        cov = _with_correlated_residuals(cov, jac, sol.residual, t)
    if drift:
        drift["rate"] = float(sol.theta[2]) * drift["scale"]
        drift["sigma"] = math.sqrt(max(cov[8, 8], 0.0)) * drift["scale"]
    # (u0, ln γ) -> (f0, Γ): f0 = fc + h u0, Γ = h γ
    g = np.array([[h, 0.0], [0.0, h * gamma]])
    cov_fg = g @ cov[6:8, 6:8] @ g.T
    unit = a / abs(a) if abs(a) > 0 else 1.0
    ca = cov[0:2, 0:2]
    dirv = np.array([unit.real, unit.imag])
    amp_sigma = float(math.sqrt(max(dirv @ ca @ dirv, 0.0)))
    return LorentzianSolution(
        f0_hz=float(fc + h * u0),
        linewidth_hz=float(h * gamma),
        amplitude=complex(a),
        background=complex(sol.coef[1]),
        slope_per_hz=complex(sol.coef[2] / h),
        centre_hz=float(fc),
        sense=sense,
        cov_f0_gamma=cov_fg,
        amplitude_sigma=amp_sigma,
        s2=float(s2),
        residual=sol.residual,
        n=int(u.size),
        converged=sol.converged,
        iterations=sol.iterations,
        drift_hz_per_s=drift.get("rate", 0.0),
        drift_sigma_hz_per_s=drift.get("sigma", math.nan),
        time_centre_s=drift.get("time_centre_s", math.nan),
        duration_s=drift.get("duration_s", math.nan),
    )


CORRELATED_LAG_FRACTION = 0.125  # Bartlett window: residuals this fraction of the points apart in time
CORRELATED_EXCESS = 2.0  # take the time-correlated variance of Q only when it exceeds the white one this much


def _q_variance(cov: np.ndarray) -> float:
    """Var(ln Q) = Var(ln Γ) + … in the scaled parameters (u0 ≈ 0 relative to f0: Q ∝ 1/γ)."""
    return float(cov[7, 7])


def _with_correlated_residuals(cov: np.ndarray, jac: np.ndarray, residual: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The covariance with residuals correlated in read time: Newey–West (Bartlett-weighted) sandwich
    A⁻¹ B A⁻¹ over the score contributions Re(conj(J_t)·r_t) in time order, when its Var(ln Γ) exceeds
    the white estimate by `CORRELATED_EXCESS` (below that the white one, whose own spread is smaller).

    An f0 that wanders (the device temperature follows the chamber air's fluctuation; 20 mK moves f0 by
    2.5 mHz at 4 kHz, 1 % of a linewidth at Q = 1.6e4) is slow against the reads, so neighbouring reads
    err together; the white σ then covers a third to a fifth of the scatter of Q (measured on the
    simulated lab, docs/fitting.md#correlated-residuals). The linear part of the drift is fitted."""
    n = residual.size
    order = np.argsort(t, kind="stable")
    score = (np.conj(jac[:, order]) * residual[order]).real  # (p, n)
    lag = max(1, round(CORRELATED_LAG_FRACTION * n))
    b = score @ score.T
    for k in range(1, lag + 1):
        c = score[:, k:] @ score[:, :-k].T
        b += (1.0 - k / (lag + 1)) * (c + c.T)
    b *= n / max(n - jac.shape[0] / 2, 1.0)  # p real parameters over 2n quadratures
    try:
        a_inv = np.linalg.inv(varpro.real_gram(jac))
    except np.linalg.LinAlgError:
        return cov
    sandwich = a_inv @ b @ a_inv
    if _q_variance(sandwich) > CORRELATED_EXCESS * _q_variance(cov):
        return sandwich
    return cov


def require_resonance(frequency_hz: object, response: object, sol: LorentzianSolution) -> None:
    """Raise `FitError` unless the resonance explains significantly more than a straight background:
    Δχ² over 25 for the 4 extra parameters (false alarm ≈ 5e-5 on pure noise)."""
    f = np.asarray(frequency_hz, dtype=float)
    z = np.asarray(response, dtype=complex)
    rows = np.stack([np.ones_like(f), f - sol.centre_hz]).astype(complex)
    cost_bg = varpro.project(z, rows)[3]
    delta = (cost_bg - float(np.vdot(sol.residual, sol.residual).real)) / sol.s2 if sol.s2 > 0 else np.inf
    if not delta > 25.0:
        raise FitError(
            f"no resonance found: a peak explains the data no better than a straight background (Δχ² = {delta:.3g})"
        )


def sweep_flags(
    frequency_hz: np.ndarray,
    f0_hz: float,
    linewidth_hz: float,
    q: float,
    q_sigma: float,
    snr: float,
    settle_s: float | None,
) -> list[str]:
    """Flags common to the sweep estimators."""
    f = np.asarray(frequency_hz, dtype=float)
    flags = []
    if np.count_nonzero(np.abs(f - f0_hz) <= linewidth_hz / 2) < 3:
        flags.append(FEW_POINTS_IN_LINEWIDTH)
    if f0_hz - linewidth_hz / 2 < f.min() or f0_hz + linewidth_hz / 2 > f.max():
        flags.append(PEAK_AT_EDGE)
    if not (snr >= 3.0) or not (q_sigma <= LOW_SNR_REL_SIGMA * abs(q)):
        flags.append(LOW_SNR)
    if settle_s is not None:
        tau_s = q / (math.pi * f0_hz)
        if settle_s < 3.0 * tau_s:
            flags.append(SWEPT_TOO_FAST)
    return flags


def drift_flags(sol: LorentzianSolution) -> list[str]:
    """`drift_bias`: f0 moved significantly (over 3σ of the fitted rate) and by more than 0.1 Γ during the
    sweep. Q is corrected for a linear drift, but a device that drifts that much is not settled, and a
    drift that is not linear in time is only partly corrected (docs/fitting.md#drift)."""
    if not sol.drift_fitted:
        return []
    significant = abs(sol.drift_hz_per_s) > DRIFT_SIGNIFICANCE * sol.drift_sigma_hz_per_s
    return [DRIFT_BIAS] if significant and sol.drift_linewidths > DRIFT_BIAS_LINEWIDTHS else []


def fit_lorentzian(
    frequency_hz: object,
    response: object,
    *,
    settle_s: float | None = None,
    noise_sigma: float | None = None,
    time_s: object | None = None,
) -> FitResult:
    """Q from a complex sweep (response = X + iY) by the complex Lorentzian with complex background.

    `settle_s`: the wait per frequency step, to flag a sweep faster than the resonator settles.
    `noise_sigma`: the noise per quadrature if known (else estimated from the residuals), for χ²_red.
    `time_s`: the read time of each point; on an up/down sweep the drift of f0 is fitted and Q corrected.
    """
    sol = solve_lorentzian(frequency_hz, response, time_s)
    sigma_n = float(noise_sigma) if noise_sigma else checks.difference_noise_sigma(sol.residual)
    require_resonance(frequency_hz, response, sol)
    chi2 = checks.reduced_chi2(sol.s2, sigma_n)
    q, q_sigma = sol.q, sol.q_sigma
    snr = abs(sol.amplitude) / sigma_n if sigma_n > 0 else math.inf
    flags = sweep_flags(np.asarray(frequency_hz, dtype=float), sol.f0_hz, sol.linewidth_hz, q, q_sigma, snr, settle_s)
    flags += drift_flags(sol)
    if not sol.converged or checks.poor_fit(chi2, 2 * sol.n - N_PARAMS):
        flags.append(POOR_FIT)
    bg = sol.background_at(sol.f0_hz)
    return FitResult(
        method="lorentzian",
        f0_hz=sol.f0_hz,
        f0_sigma_hz=float(math.sqrt(max(sol.cov_f0_gamma[0, 0], 0.0))),
        q=float(q),
        q_sigma=q_sigma,
        chi2_red=chi2,
        n=sol.n,
        flags=tuple(flags),
        extra={
            "linewidth_hz": sol.linewidth_hz,
            "linewidth_sigma_hz": math.sqrt(max(sol.cov_f0_gamma[1, 1], 0.0)),
            "tau_s": q / (math.pi * sol.f0_hz),
            "amplitude": abs(sol.amplitude),
            "phase_rad": float(np.angle(sol.amplitude)),
            "background_re": sol.background.real,
            "background_im": sol.background.imag,
            "slope_re_per_hz": sol.slope_per_hz.real,
            "slope_im_per_hz": sol.slope_per_hz.imag,
            "feedthrough_ratio": abs(bg) / abs(sol.amplitude),
            "noise_sigma": sigma_n,
            "snr": snr,
            "sense": float(sol.sense),
            "iterations": float(sol.iterations),
            **(
                {
                    "drift_hz_per_s": sol.drift_hz_per_s,
                    "drift_sigma_hz_per_s": sol.drift_sigma_hz_per_s,
                    "drift_linewidths": sol.drift_linewidths,
                    "time_centre_s": sol.time_centre_s,
                }
                if sol.drift_fitted
                else {}
            ),
        },
    )

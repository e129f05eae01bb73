"""Ring-down: the complex envelope of a free decay, demodulated by a lock-in at a known frequency.

    z(t) = a·exp(−t/τ)·exp(2πi·Δf·t) + c,   f0 = demod_hz + Δf,   Q = π f0 τ

a and c complex (c: the residual steady state an SR830 leaves, since its drive cannot go below 4 mV),
(1/τ, Δf) fitted by variable projection. The complex fit is unbiased down into the noise floor (a fit of
|z| there is not, docs/measurement.md#ring-down), so the whole record after the filter transient is used. When the
lock-in time constant is known its transient is dropped: 5, 7, 9, 10 time constants for 6, 12, 18,
24 dB/oct (the n-pole 1 % settling times of the SR830 manual).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from labq.fit import checks, varpro
from labq.fit.flags import LOW_SNR, LOW_SNR_REL_SIGMA, POOR_FIT, SHORT_RECORD, TIME_CONSTANT_TOO_LONG, FitError
from labq.results import FitResult

MULTISTART_SAMPLES = 2000  # up to this record length every closed-form start is tried
SETTLING_TIME_CONSTANTS = {1: 5.0, 2: 7.0, 3: 9.0, 4: 10.0}  # per filter order (6 dB/oct per pole)


def transient_s(time_constant_s: float | None, filter_order: int | None) -> float:
    """How long the lock-in output filter takes to forget the driven state (0 if the filter is unknown)."""
    if not time_constant_s:
        return 0.0
    order = 1 if filter_order is None else int(filter_order)
    if order < 1:
        raise FitError(f"filter_order must be 1 to 4 (6 dB/oct per pole), got {filter_order}")
    return SETTLING_TIME_CONSTANTS.get(order, 10.0 + 1.5 * (order - 4)) * float(time_constant_s)


def _basis(v: np.ndarray, extra_rows: np.ndarray | None = None, *, constant: bool = True, chirp: bool = False):
    """Rows [e^{(−k + iw)v (+ iβv²)}, 1 (if `constant`), extra...] and the derivatives of the first by
    (k, w) or, with `chirp`, (k, w, β)."""
    n_extra = 0 if extra_rows is None else extra_rows.shape[0]
    fixed = np.empty((1 + int(constant) + n_extra, v.size), dtype=complex)
    if constant:
        fixed[1] = 1.0
    if n_extra:
        fixed[1 + int(constant) :] = extra_rows
    n = v.size
    block = max(1, int(math.sqrt(n)))
    uniform = n > 64 and np.allclose(v, np.linspace(v[0], v[-1], n), rtol=0, atol=1e-9 * abs(v[-1] - v[0]))
    if uniform:
        nb = -(-n // block)
        dv = (v[-1] - v[0]) / (n - 1)
        inner = np.arange(block) * dv
        outer = np.arange(nb) * block * dv

    def exponential(k: float, w: float) -> np.ndarray:
        # Exponents are floored (at −150 per factor, −300 in all): a decayed sample stays a tiny normal
        # number instead of a subnormal, whose arithmetic is a hundred times slower; at e^{−150} of the
        # initial amplitude the difference is nothing a fit can see.
        if uniform:
            # e^{λ(v0 + (bm + j)dv)} = e^{λ(v0 + bm·dv)} · e^{λ j dv}: two short complex exps and an outer
            # product instead of n complex exps (the slowest step otherwise).
            x = v[0] + outer
            a = np.exp(np.maximum(-k * x, -150.0) + 1j * w * x)
            b = np.exp(np.maximum(-k * inner, -150.0) + 1j * w * inner)
            return np.multiply.outer(a, b).ravel()[:n]
        out = np.empty(n, dtype=complex)
        mag = np.exp(np.maximum(-k * v, -300.0))
        out.real = mag * np.cos(w * v)
        out.imag = mag * np.sin(w * v)
        return out

    def basis(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k, w = float(theta[0]), float(theta[1])  # decay rate and angular detuning per scaled time unit
        rows = fixed.copy()
        if chirp:  # the phase iβv²: f0 moving linearly during the record
            rows[0] = np.exp(np.maximum(-k * v, -300.0) + 1j * (w * v + float(theta[2]) * v * v))
        else:
            rows[0] = exponential(k, w)
        d = np.empty((3 if chirp else 2, 1, n), dtype=complex)  # in place: large temporaries cost page faults
        np.multiply(rows[0], v, out=d[1, 0])
        np.negative(d[1, 0], out=d[0, 0])
        d[1, 0] *= 1j
        if chirp:
            np.multiply(d[1, 0], v, out=d[2, 0])
        return rows, d

    return basis


def ringdown_flags(
    tau_s: float,
    span_s: float,
    time_constant_s: float | None,
    snr: float,
    q: float,
    q_sigma: float,
    chi2_red: float,
    dof_eff: float,
    *,
    converged: bool = True,
) -> list[str]:
    """The trust flags of a ring-down fit (any of its models): filter too slow for the decay, record
    shorter than τ, too little signal, or a fit that did not converge or does not fit its noise."""
    flags = []
    if time_constant_s and time_constant_s > tau_s / 10:
        flags.append(TIME_CONSTANT_TOO_LONG)
    if span_s < tau_s:
        flags.append(SHORT_RECORD)
    if not (snr >= 3.0) or not (q_sigma <= LOW_SNR_REL_SIGMA * q):
        flags.append(LOW_SNR)
    if not converged or checks.poor_fit(chi2_red, int(dof_eff)):
        flags.append(POOR_FIT)
    return flags


def filter_transient_rows(
    time_s: np.ndarray, time_constant_s: float | None, filter_order: int | None
) -> np.ndarray | None:
    """The lock-in filter's own transient, t^j e^{−t/T} (j < order), as rows scaled to a maximum of 1.

    An n-pole RC filter settled on the driven state answers the decay with these terms on top of the
    (scaled) exponential; after the dropped settling time they are small but, at high SNR, not below
    the noise, so they are fitted (linearly, T being known) rather than left to bias τ. None when the
    samples are too sparse for a term to span more than one of them.
    """
    if not time_constant_s or time_s.size < 2:
        return None
    dt = float(np.median(np.diff(time_s)))
    if dt > 4.6 * time_constant_s:  # e^{−Δt/T} < 1 %: the transient cannot reach a second sample
        return None
    x = time_s / time_constant_s
    rows = []
    for j in range(int(filter_order or 1)):
        r = x**j * np.exp(-x)
        peak = float(np.max(np.abs(r)))
        if peak > 0:
            rows.append(r / peak)
    return np.array(rows, dtype=complex) if rows else None


def start_candidates(v: np.ndarray, z: np.ndarray) -> list[np.ndarray]:
    """Closed-form starts: detuning from the lag-1 phase (pulse pair), decay from a lag-m linear
    prediction z[j+m] = ρ z[j] + κ (Prony with a constant), on a uniform resampling."""
    n = v.size
    grid = np.linspace(v[0], v[-1], n)
    if not np.allclose(np.diff(v), grid[1] - grid[0], rtol=1e-3, atol=0):
        z = np.interp(grid, v, z.real) + 1j * np.interp(grid, v, z.imag)
    dv = grid[1] - grid[0]
    starts = []
    w = float(np.angle(np.vdot(z[:-1], z[1:]))) / dv  # lag-1 phase: unambiguous up to Nyquist
    for m in sorted({max(1, n // 3), max(1, n // 8)}, reverse=True):  # the longer lag first: less noise
        x0, x1 = z[:-m], z[m:]
        mat = np.stack([x0, np.ones_like(x0)])
        try:
            rho = np.linalg.solve(varpro.gram(mat), varpro.dots(mat, x1))[0]
        except np.linalg.LinAlgError:
            continue
        if rho != 0 and np.isfinite(rho):
            k = -math.log(abs(rho)) / (m * dv)
            turn = float(np.angle(rho))  # the lag-m phase, unwrapped against the lag-1 estimate
            turn += 2 * math.pi * round((w * m * dv - turn) / (2 * math.pi))
            w = turn / (m * dv)
            starts.append(np.array([k, w]))
    # Energy decay of the first against the second half (robust when the prediction fails).
    half = n // 2
    e1 = float(np.mean(np.abs(z[:half] - z[-1]) ** 2))
    e2 = float(np.mean(np.abs(z[half:] - z[-1]) ** 2))
    if e1 > 0 and e2 > 0:
        starts.append(np.array([max(math.log(e1 / e2) / (grid[half] - grid[0]) / 2, 0.1), w]))
    if not starts:
        starts.append(np.array([3.0, w]))
    return starts


def start_estimate(time_s: object, envelope: object) -> dict[str, float]:
    """The closed-form start of the fit (no lock-in transient dropped): tau_s, detuning_hz, and the
    linear coefficients there (amplitude at t = 0, residual) as re/im floats."""
    t, z = checks.axis_and_response(time_s, envelope, "time_s", checks.MIN_RINGDOWN_SAMPLES)
    span = float(t[-1] - t[0])
    v = (t - t[0]) / span
    basis = _basis(v)
    theta = start_candidates(v, z)[0]
    coef = varpro.project(z, basis(theta)[0])[1]
    a0 = coef[0] * np.exp((theta[0] - 1j * theta[1]) * t[0] / span)  # referred back to t = 0
    return {
        "tau_s": span / theta[0],
        "detuning_hz": theta[1] / (2 * math.pi * span),
        "a_re": a0.real,
        "a_im": a0.imag,
        "c_re": coef[1].real,
        "c_im": coef[1].imag,
    }


SIGNIFICANCE = 0.01  # false-alarm probability of the nested-model F-test for the chirp


@dataclass(frozen=True)
class _Model:
    """One fitted variant of the ring-down model and what its noise-weighted statistics need."""

    sol: varpro.Projection
    rows: np.ndarray
    jac: np.ndarray  # one row per real parameter: 2 per complex coefficient, then (k, w[, β])
    n_lin: int
    n_transient: int
    chirp: bool
    a_inv: np.ndarray  # (JᵀJ)⁻¹
    b: np.ndarray  # Jᵀ R J: R the noise correlation of the samples
    trace_pr: float  # tr(P R): the noise the fit absorbs, in samples (= parameters for white noise)

    @property
    def cost(self) -> float:
        return self.sol.cost

    def s2(self, n: int) -> float:
        """Noise variance per quadrature: E[cost] = σ²·(2n − tr(P R)) for correlated samples too."""
        dof = 2 * n - self.trace_pr
        return self.cost / dof if dof > 0 else math.nan

    def covariance(self, n: int) -> np.ndarray:
        """The sandwich (JᵀJ)⁻¹ JᵀRJ (JᵀJ)⁻¹ σ² of least squares on correlated noise."""
        return self.a_inv @ self.b @ self.a_inv * self.s2(n)


def _fit_model(
    v: np.ndarray,
    z: np.ndarray,
    transient: np.ndarray | None,
    n_transient: int,
    residual: bool,
    chirp: bool,
    starts: list[np.ndarray],
    rho: np.ndarray,
) -> _Model:
    """Fit one variant (the `n_transient` slowest filter terms, chirp or not) from the best of `starts`."""
    extra = None if transient is None or n_transient == 0 else transient[transient.shape[0] - n_transient :]
    basis = _basis(v, extra, constant=residual, chirp=chirp)
    starts = [np.r_[th[:2], th[2] if th.size > 2 else 0.0] if chirp else th[:2] for th in starts]

    def inside(theta: np.ndarray) -> bool:
        return bool(-50.0 < theta[0] < 5000.0 and (not chirp or abs(theta[2]) < 1e4))

    if v.size <= MULTISTART_SAMPLES or len(starts) == 1:
        sol = varpro.solve(z, basis, min(starts, key=lambda th: varpro.cost_at(z, basis, th)), bounds=inside)
    else:  # long records: the first estimate, the others only if it fails
        sol = varpro.solve(z, basis, starts[0], bounds=inside)
        if not (sol.converged and sol.theta[0] > 0):
            for th in starts[1:]:
                other = varpro.solve(z, basis, th, bounds=inside)
                if other.cost < sol.cost:
                    sol = other
    rows, drows = basis(sol.theta)
    n_lin = rows.shape[0]
    jac = np.empty((2 * n_lin + drows.shape[0], v.size), dtype=complex)
    jac[: 2 * n_lin] = varpro.complex_rows(rows)
    jac[2 * n_lin :] = sol.coef[0] * drows[:, 0]
    a = varpro.real_gram(jac)
    try:
        a_inv = np.linalg.inv(a)
    except np.linalg.LinAlgError:
        a_inv = np.full(a.shape, np.nan)
    return _with_noise(_Model(sol, rows, jac, n_lin, n_transient, chirp, a_inv, a, float(a.shape[0])), rho)


def _with_noise(model: _Model, rho: np.ndarray) -> _Model:
    """The model's statistics for samples of noise correlation `rho` (the fit itself does not change)."""
    if rho.size == 1:
        return replace(model, b=varpro.real_gram(model.jac), trace_pr=float(model.jac.shape[0]))
    jac = np.ascontiguousarray(model.jac)
    b = jac.view(float) @ np.ascontiguousarray(checks.correlate_rows(jac, rho)).view(float).T
    return replace(model, b=b, trace_pr=float(np.trace(model.a_inv @ b)))


TRANSIENT_BIAS_SIGMA = 0.25  # fit the filter's terms when omitting them would bias Q by more σ than this


def _transient_bias(
    model: _Model, t: np.ndarray, t0: float, span: float, time_constant_s: float | None, order: int | None, n: int
) -> float:
    """|bias of ln Q| / σ(ln Q) that the lock-in filter's leftover transient would cause in `model` (fitted
    without the filter's terms), predicted from the fit itself: the n-pole filter, settled on the driven
    envelope c + a_cut before the cut, answers c + a_cut·e^{−λt} with G·a_cut·e^{−λt} (G = (1 − λT)^−n)
    plus its own transient; that transient, projected on the model's Jacobian, is the bias. A prediction,
    not a test on the data: a pretest would drop the terms exactly when the noise hides them and leave
    σ too small there (docs/fitting.md#ring-down)."""
    from labq.fit.synthetic import _lockin_filtered

    if not time_constant_s:
        return 0.0
    k, w = float(model.sol.theta[0]), float(model.sol.theta[1])
    lam = complex(k, -w) / span
    gain = (1.0 - lam * time_constant_s) ** -int(order or 1)
    a = complex(model.sol.coef[0])
    c = complex(model.sol.coef[1]) if model.n_lin > 1 else 0j
    a_cut = a * np.exp(lam * t0) / gain
    steady = c + a * np.exp(-lam * (t - t0))
    transient = _lockin_filtered(t, a_cut + c, c, lam, time_constant_s, order) - steady
    shift = model.a_inv @ np.array([np.vdot(row, transient).real for row in model.jac])
    cov = model.covariance(n)
    i = 2 * model.n_lin
    grad = np.zeros(model.jac.shape[0])
    grad[i] = -1.0 / k  # ln Q = ln π f0 span − ln k; the detuning's share (Δf/f0) is nothing here
    sigma = math.sqrt(max(float(grad @ cov @ grad), 0.0))
    return abs(float(grad @ shift)) / sigma if sigma > 0 else math.inf


def _significant(small: _Model, big: _Model, n: int) -> bool:
    """Nested-model F-test: does `big` lower the cost more than noise would (false alarm `SIGNIFICANCE`)?
    The expected drop under the null is σ²·(tr(P_big R) − tr(P_small R)), so correlated samples count
    as what they are worth; the test's degrees of freedom are the extra real parameters."""
    from scipy.special import fdtri  # the F quantile scipy.stats' f.ppf calls; scipy.stats costs ~1 s to import

    extra = big.jac.shape[0] - small.jac.shape[0]
    absorbed = big.trace_pr - small.trace_pr
    s2 = big.s2(n)
    if not (extra > 0 and absorbed > 0 and s2 > 0):
        return True
    ratio = (small.cost - big.cost) / absorbed / s2
    dof = max(2 * n - big.trace_pr, 1.0)
    return bool(ratio > fdtri(extra, dof, 1.0 - SIGNIFICANCE))


def fit_ringdown(
    time_s: object,
    envelope: object,
    demod_hz: float,
    *,
    time_constant_s: float | None = None,
    filter_order: int | None = None,
    residual: bool = True,
    noise_sigma: float | None = None,
    chirp: bool | None = None,
) -> FitResult:
    """Q from a ring-down's complex envelope X + iY (time from the drive cut), demodulated at demod_hz.

    `time_constant_s`, `filter_order`: the lock-in output filter; its transient is dropped (and its
    remaining terms fitted where significant) and a filter too slow for the decay is flagged. `residual`:
    fit the constant the envelope decays toward (an SR830's 4 mV floor); pass False only when the drive
    is truly off (SR86x at 0 V, a gated generator): the constant costs precision, ≈ 2× in σ_Q on a 3τ
    record, 1.25× on 5τ. `noise_sigma`: noise per quadrature if known, for χ²_red. `chirp`: fit f0
    moving linearly during the record (True), never (False), or where significant (None).
    """
    if not (demod_hz is not None and math.isfinite(demod_hz) and demod_hz > 0):
        raise FitError(f"demod_hz must be a positive frequency, got {demod_hz}")
    t, z = checks.axis_and_response(time_s, envelope, "time_s", checks.MIN_RINGDOWN_SAMPLES)
    drop = transient_s(time_constant_s, filter_order)
    keep = t >= t[0] + drop if drop else np.ones(t.size, dtype=bool)
    if np.count_nonzero(keep) < checks.MIN_RINGDOWN_SAMPLES:
        raise FitError(
            f"only {np.count_nonzero(keep)} sample(s) left after dropping the lock-in transient "
            f"({drop:.3g} s): at least {checks.MIN_RINGDOWN_SAMPLES} are needed"
        )
    t, z = t[keep], z[keep]
    if np.ptp(z.real) == 0 and np.ptp(z.imag) == 0:
        raise FitError("the envelope is flat after the lock-in transient: nothing decays")
    t0, span = float(t[0]), float(t[-1] - t[0])
    v = (t - t0) / span
    n = v.size
    transient = filter_transient_rows(t, time_constant_s, filter_order) if drop else None
    n_terms = 0 if transient is None else transient.shape[0]
    white = np.ones(1)

    def fit(n_transient: int, with_chirp: bool, starts: list[np.ndarray], rho: np.ndarray) -> _Model:
        return _fit_model(v, z, transient, n_transient, residual, with_chirp, starts, rho)

    full = fit(n_terms, bool(chirp), start_candidates(v, z), white)
    # Lock-in samples taken faster than the filter forgets are correlated: each carries less than one
    # sample's information. Applied when the residuals show the filter's correlation (noise added after
    # the filter, as in some synthetic data, does not).
    dt_s = float(np.median(np.diff(t)))
    g, rho1 = checks.filtered_noise_correlation(dt_s, time_constant_s, filter_order)
    if checks.neighbour_correlation(full.sol.residual) > 0.5 * rho1 and rho1 > 0:
        rho = checks.filtered_noise_autocorrelation(dt_s, time_constant_s, filter_order)
        full = _with_noise(full, rho)
    else:
        g, rho1, rho = 1.0, 0.0, white
    model = full
    if chirp is None:  # the chirp where it lowers the cost beyond the noise
        chirped = fit(n_terms, True, [full.sol.theta], rho)
        if chirped.sol.theta[0] > 0 and _significant(full, chirped, n):
            model = full = chirped
    if n_terms:  # the filter's terms only where leaving them out would bias Q (predicted, not tested)
        bare = fit(0, model.chirp, [model.sol.theta], rho)
        if bare.sol.theta[0] > 0 and _transient_bias(bare, t, t0, span, time_constant_s, filter_order, n) < (
            TRANSIENT_BIAS_SIGMA
        ):
            model = bare
    sol = model.sol
    k = float(sol.theta[0])
    if not k > 0:
        raise FitError("the envelope does not decay (it grows or stays level): not a ring-down")
    a = sol.coef[0]
    n_lin = model.n_lin
    s2 = model.s2(n)
    cov = model.covariance(n)[2 * n_lin :, 2 * n_lin :]
    tau = span / k
    # The detuning at the drive cut (t = 0): the phase is w·v + β·v² from the first kept sample, so the
    # angular rate is w + 2βv, at v = −t0/span for the cut.
    dw = np.zeros(cov.shape[0])
    dw[1] = 1.0
    if model.chirp:
        dw[2] = -2.0 * t0 / span
    detuning = float(dw[1:] @ sol.theta[1:]) / (2 * math.pi * span)
    f0 = float(demod_hz) + detuning
    q = math.pi * f0 * tau
    # ln Q = ln π + ln f0 + ln span − ln k
    grad = dw / (2 * math.pi * span * f0)
    grad[0] = -1.0 / k
    var_lnq = float(grad @ cov @ grad)
    q_sigma = q * math.sqrt(max(var_lnq, 0.0))
    f0_sigma = math.sqrt(max(float(dw @ cov @ dw), 0.0)) / (2 * math.pi * span)
    sigma_n = (
        float(noise_sigma)
        if noise_sigma
        else checks.difference_noise_sigma(sol.residual) / math.sqrt(max(1.0 - rho1, 1e-12))
    )
    chi2 = checks.reduced_chi2(s2, sigma_n)
    a0 = abs(a)
    snr = a0 / sigma_n if sigma_n > 0 else math.inf
    # The decay must stand out of a constant: Δχ² against z = c alone, for the 4 extra parameters, in
    # units of what noise would give (correlated samples absorb tr(P R)/p each).
    resid_const = z - z.mean()
    per_param = model.trace_pr / model.jac.shape[0]
    delta = (float(np.vdot(resid_const, resid_const).real) - sol.cost) / (s2 * per_param) if s2 > 0 else math.inf
    if not delta > 25.0:
        raise FitError(
            f"no decay found: an exponential explains the envelope no better than a constant (Δχ² = {delta:.3g})"
        )
    # Effective residual degrees of freedom (Satterthwaite): the residual sum of squares of correlated
    # noise spreads like χ² with (2n − tr PR)² / tr(R²) degrees of freedom, tr(R²) = 2n (1 + 2 Σ ρ_k²).
    dof_eff = (2 * n - model.trace_pr) ** 2 / (2 * n * (1 + 2 * float(np.sum(rho[1:] ** 2))))
    flags = ringdown_flags(tau, span, time_constant_s, snr, q, q_sigma, chi2, dof_eff, converged=sol.converged)
    chirp_hz_per_s = float(sol.theta[2]) / (math.pi * span * span) if model.chirp else 0.0
    chirp_sigma = math.sqrt(max(cov[2, 2], 0.0)) / (math.pi * span * span) if model.chirp else math.nan
    return FitResult(
        method="ringdown",
        f0_hz=f0,
        f0_sigma_hz=f0_sigma,
        q=q,
        q_sigma=q_sigma,
        chi2_red=chi2,
        n=int(n),
        flags=tuple(flags),
        extra={
            "tau_s": tau,
            "tau_sigma_s": tau * math.sqrt(max(cov[0, 0], 0.0)) / k,
            "detuning_hz": detuning,
            "demod_hz": float(demod_hz),
            "amplitude": a0,
            "phase_rad": float(np.angle(a)),
            "residual_re": sol.coef[1].real if residual else 0.0,
            "residual_im": sol.coef[1].imag if residual else 0.0,
            "start_s": t0,
            "dropped_s": drop,
            "record_s": span,
            "noise_sigma": sigma_n,
            "noise_correlation": g,
            "effective_samples": n / g,
            "dof_effective": dof_eff,
            "filter_terms": float(model.n_transient),
            "chirp_hz_per_s": chirp_hz_per_s,
            "chirp_sigma_hz_per_s": chirp_sigma,
            "snr": snr,
            "iterations": float(sol.iterations),
        },
    )

"""Calibrating the model per device: an extra loss 1/Q_x and/or a gas-damping scale s, by least squares
in log Q, with uncertainties, and what the fitted values imply.

The calibrated model is 1/Q = 1/Q_intrinsic + s/Q_air + x: the model's own `extra_inverse_q` and
`air_scale`. Residuals are weighted by σ(log Q) = q_sigma/q where known; where no point of a device has
a σ, the parameter uncertainties come from the scatter of the residuals. Where σ is known but the fit is
worse than it allows (χ²_red > 1), the uncertainties are inflated by sqrt(χ²_red): the deviation is then
the model's, and the stated σ would be too optimistic.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labq.report.compare import MECHANISMS, Comparison

FIT_CHOICES = ("auto", "none", "extra", "air", "extra+air")
_MAX_CORRELATION = 0.95  # above this the two parameters are not separable by the data: fit one
_MIN_AIR_SHARE_PERCENT = 1.0  # below this everywhere, the data say nothing about the gas damping
# The model's gas damping is trusted to ±5 % (1σ): sheared area, effective gap and gas-surface
# accommodation; in the free-molecular regime also the gauge's calibration, which scales it the same way.
AIR_PRIOR_SIGMA = 0.05


@dataclass(frozen=True)
class Calibration:
    """The calibration of one device (one device under test and mode)."""

    device: str
    model: str
    mode: str
    parameters: tuple[str, ...]  # fitted: "extra_inverse_q", "air_scale"
    extra_inverse_q: float
    extra_inverse_q_sigma: float
    air_scale: float
    air_scale_sigma: float
    correlation: float  # between the two parameters (NaN unless both fitted)
    n: int
    chi2_red: float  # of the calibrated fit, with the stated σ (NaN where σ unknown)
    sigma_from: str  # "q_sigma", "q_sigma, inflated by sqrt(chi2_red)" or "scatter"
    p_value: float  # F test: chance that the calibration's improvement is noise
    systematic: bool
    rms_before_percent: float
    rms_after_percent: float
    index: np.ndarray = field(repr=False)  # rows of the comparison
    q_calibrated: np.ndarray = field(repr=False)
    error_after_percent: np.ndarray = field(repr=False)
    diagnosis: tuple[str, ...] = ()
    # where x and s were fitted together but are nearly degenerate: each fitted alone, (value, σ)
    alone: dict[str, tuple[float, float]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no per-point arrays)."""
        return {
            "device": self.device,
            "model": self.model,
            "mode": self.mode,
            "parameters": list(self.parameters),
            "extra_inverse_q": self.extra_inverse_q,
            "extra_inverse_q_sigma": self.extra_inverse_q_sigma,
            "air_scale": self.air_scale,
            "air_scale_sigma": self.air_scale_sigma,
            "correlation": self.correlation,
            "n": self.n,
            "chi2_red": self.chi2_red,
            "sigma_from": self.sigma_from,
            "p_value": self.p_value,
            "systematic": self.systematic,
            "rms_error_percent_before": self.rms_before_percent,
            "rms_error_percent_after": self.rms_after_percent,
            "diagnosis": list(self.diagnosis),
        }


@dataclass(frozen=True)
class LogQFit:
    """A least-squares fit in log Q of (x, s), with the covariance already scaled."""

    parameters: tuple[str, ...]
    values: dict[str, float]
    sigmas: dict[str, float]
    correlation: float
    rss: float  # sum of squared weighted residuals
    chi2_red: float
    sigma_from: str
    ok: bool
    covariance: np.ndarray | None = None  # of the parameters in `parameters` order, scaled like `sigmas`


def calibrated_q(
    model: Any,
    mode: str,
    temperature_c: np.ndarray,
    pressure_pa: np.ndarray,
    package: str,
    extra_inverse_q: float,
    air_scale: float,
) -> np.ndarray:
    """Q of the calibrated model. The model's own `air_scale` scales the gas damping; the extra loss is
    added here, since a fit may find it negative (the model's intrinsic loss too large), which the
    model's `extra_inverse_q` refuses."""
    from labq.model import budget

    b = budget(model, mode, temperature_c, pressure_pa, package, air_scale=air_scale)
    q_total = np.broadcast_to(np.asarray(b.q["total"], dtype=float), np.shape(temperature_c))
    return 1.0 / (1.0 / q_total + extra_inverse_q)


def fit_log_q(
    q: np.ndarray,
    sigma_log: np.ndarray | None,
    inverse_intrinsic: np.ndarray,
    inverse_air: np.ndarray,
    parameters: Sequence[str],
    air_prior_sigma: float | None = None,
    terms: Mapping[str, np.ndarray] | None = None,
) -> LogQFit:
    """Fit log q = −log(inverse_intrinsic + s·inverse_air + x + Σ θ_k·terms[k]) for the named parameters
    (others at 0, 1; a named `terms` parameter starts at 0).

    `sigma_log` None: unit weights and uncertainties from the scatter. `air_prior_sigma`: a Gaussian
    prior s = 1 ± air_prior_sigma (the model's gas damping is known to that tolerance), one pseudo-point
    that keeps x and s apart where the data alone cannot (every point air-dominated). `terms`: further
    losses linear in their parameter, e.g. a temperature coefficient of the extra loss, `T − T_ref`.
    """
    from scipy.optimize import least_squares

    params = tuple(parameters)
    terms = {k: v for k, v in (terms or {}).items() if k in params}
    prior = air_prior_sigma if (air_prior_sigma and "air_scale" in params and sigma_log is not None) else None
    weights = np.ones_like(q) if sigma_log is None else 1.0 / sigma_log
    scale = float(np.median(inverse_intrinsic + inverse_air))  # x in units of the typical 1/Q

    def unpack(p: np.ndarray) -> tuple[float, float, np.ndarray | float]:
        values = dict(zip(params, p, strict=True))
        more = sum((values[k] * scale * column for k, column in terms.items()), 0.0)
        return values.get("extra_inverse_q", 0.0) * scale, values.get("air_scale", 1.0), more

    def total_of(p: np.ndarray) -> tuple[float, np.ndarray]:
        x, s, more = unpack(p)
        return s, np.maximum(inverse_intrinsic + s * inverse_air + x + more, 1e-300)

    def residual(p: np.ndarray) -> np.ndarray:
        s, total = total_of(p)
        r = (np.log(q) + np.log(total)) * weights
        return r if prior is None else np.append(r, (s - 1.0) / prior)

    def jacobian(p: np.ndarray) -> np.ndarray:
        _, total = total_of(p)
        cols = {"extra_inverse_q": scale / total, "air_scale": inverse_air / total}
        cols.update({k: scale * column / total for k, column in terms.items()})
        jac = np.column_stack([cols[name] * weights for name in params])
        if prior is None:
            return jac
        return np.vstack([jac, [[1.0 / prior if name == "air_scale" else 0.0 for name in params]]])

    start = np.array([1.0 if name == "air_scale" else 0.0 for name in params])
    result = least_squares(residual, start, jac=jacobian, method="lm", x_scale=1.0)
    n, k = len(q), len(params)
    rss = float(np.sum(result.fun**2))
    dof = n - k + (prior is not None)
    try:
        cov = np.linalg.inv(result.jac.T @ result.jac)
    except np.linalg.LinAlgError:
        cov = np.full((k, k), math.nan)
    chi2_red = rss / dof if dof > 0 else math.nan
    if sigma_log is None:
        cov, sigma_from, chi2_report = cov * chi2_red, "scatter", math.nan
    elif chi2_red > 1:
        cov, sigma_from, chi2_report = cov * chi2_red, "q_sigma, inflated by sqrt(chi2_red)", chi2_red
    else:
        sigma_from, chi2_report = "q_sigma", chi2_red
    if prior is not None:
        sigma_from += f"; prior air scale 1 ± {prior:g}"
    units = np.array([1.0 if name == "air_scale" else scale for name in params])
    values = dict(zip(params, result.x * units, strict=True))
    sig = np.sqrt(np.diag(cov)) * units
    corr = float(cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1])) if k == 2 and np.all(np.diag(cov) > 0) else math.nan
    ok = bool(result.success) and dof > 0 and bool(np.all(np.isfinite(sig)))
    sigmas = dict(zip(params, sig.tolist(), strict=True))
    return LogQFit(params, values, sigmas, corr, rss, chi2_report, sigma_from, ok, cov * np.outer(units, units))


def calibrate(
    cmp: Comparison, models: Mapping[str, Any], fit: str = "auto", air_prior_sigma: float | None = AIR_PRIOR_SIGMA
) -> list[Calibration]:
    """One calibration per device under test and mode (with at least two points).

    `air_prior_sigma` (None or 0: none) applies where the points state their σ: see `fit_log_q`.
    """
    if fit == "none":
        return []
    table = cmp.table
    out = []
    seen: dict[tuple[str, str, str], None] = {}
    for combo in zip(table.device, table.model_key, cmp.mode, strict=True):
        seen.setdefault(combo, None)
    inverse_total = sum(cmp.inverse_q.values())
    for device, key, mode in seen:
        index = np.flatnonzero((table.device == device) & (table.model_key == key) & (cmp.mode == mode))
        q = table.q[index]
        inv_air = cmp.inverse_q["air"][index]
        inv_intrinsic = inverse_total[index] - inv_air
        sig = table.q_sigma[index] / q
        known = np.isfinite(sig)
        sigma_log = None if not known.any() else np.where(known, sig, np.median(sig[known]))
        chosen = _choose(q, sigma_log, inv_intrinsic, inv_air, cmp.share_percent["air"][index], fit, air_prior_sigma)
        if chosen is None:
            continue
        alone = {}
        if len(chosen.parameters) == 2 and abs(chosen.correlation) > 0.9:
            for name in chosen.parameters:
                single = fit_log_q(q, sigma_log, inv_intrinsic, inv_air, (name,))
                if single.ok:
                    alone[name] = (single.values[name], single.sigmas[name])
        x = chosen.values.get("extra_inverse_q", 0.0)
        s = chosen.values.get("air_scale", 1.0)
        model = models[key]
        q_cal = np.empty(len(index))
        for package in np.unique(table.package[index]):
            sub = table.package[index] == package
            rows = index[sub]
            q_cal[sub] = calibrated_q(model, mode, table.temperature_c[rows], table.pressure_pa[rows], package, x, s)
        err_after = 100.0 * (q - q_cal) / q_cal
        w = np.ones_like(q) if sigma_log is None else 1.0 / sigma_log
        rss0 = float(np.sum(((np.log(q) + np.log(inv_intrinsic + inv_air)) * w) ** 2))
        prior_point = int("prior" in chosen.sigma_from)
        p_value = _f_test(rss0, chosen.rss, len(q) + prior_point, len(chosen.parameters))
        before = cmp.error_percent[index]
        cal = Calibration(
            device=str(device),
            model=str(cmp.model_name[index[0]]),
            mode=str(mode),
            parameters=chosen.parameters,
            extra_inverse_q=x,
            extra_inverse_q_sigma=chosen.sigmas.get("extra_inverse_q", 0.0),
            air_scale=s,
            air_scale_sigma=chosen.sigmas.get("air_scale", 0.0),
            correlation=chosen.correlation,
            n=len(q),
            chi2_red=chosen.chi2_red,
            sigma_from=chosen.sigma_from,
            p_value=p_value,
            systematic=p_value < 0.05,
            rms_before_percent=float(np.sqrt(np.mean(before**2))),
            rms_after_percent=float(np.sqrt(np.mean(err_after**2))),
            alone=alone,
            index=index,
            q_calibrated=q_cal,
            error_after_percent=err_after,
        )
        out.append(_with_diagnosis(cal, cmp))
    return out


def _choose(
    q: np.ndarray,
    sigma_log: np.ndarray | None,
    inv_intrinsic: np.ndarray,
    inv_air: np.ndarray,
    air_share: np.ndarray,
    fit: str,
    air_prior_sigma: float | None,
) -> LogQFit | None:
    """The fit asked for, or under "auto": both parameters where the data (or, with known σ, the prior on
    the air scale) separate them; else the single parameter that fits better."""
    air_informative = bool(np.max(air_share, initial=0.0) >= _MIN_AIR_SHARE_PERCENT)
    prior = air_prior_sigma if sigma_log is not None else None
    if fit != "auto":
        params = (
            ("extra_inverse_q", "air_scale")
            if fit == "extra+air"
            else (("extra_inverse_q",) if fit == "extra" else ("air_scale",))
        )
        if len(q) + bool(prior and "air_scale" in params) <= len(params):
            return None
        if "air_scale" in params and not air_informative:
            return None
        return fit_log_q(q, sigma_log, inv_intrinsic, inv_air, params, prior)
    if len(q) < 2:
        return None
    if air_informative and prior:
        both = fit_log_q(q, sigma_log, inv_intrinsic, inv_air, ("extra_inverse_q", "air_scale"), prior)
        if both.ok:
            return both
    if air_informative and len(q) > 2:
        both = fit_log_q(q, sigma_log, inv_intrinsic, inv_air, ("extra_inverse_q", "air_scale"))
        if both.ok and abs(both.correlation) < _MAX_CORRELATION:
            return both
    singles = [fit_log_q(q, sigma_log, inv_intrinsic, inv_air, ("extra_inverse_q",))]
    if air_informative:
        singles.append(fit_log_q(q, sigma_log, inv_intrinsic, inv_air, ("air_scale",)))
    good = [f for f in singles if f.ok] or singles
    return min(good, key=lambda f: f.rss)


def _f_test(rss0: float, rss1: float, n: int, k: int) -> float:
    """p-value of the improvement rss0 -> rss1 by k parameters over n points (F test)."""
    from scipy.special import fdtrc  # F survival function; scipy.stats costs 0.8 s to import

    dof = n - k
    if dof <= 0 or rss1 <= 0:
        return 0.0 if rss1 < rss0 else 1.0
    stat = ((rss0 - rss1) / k) / (rss1 / dof)
    return float(fdtrc(k, dof, stat)) if stat > 0 else 1.0


def _with_diagnosis(cal: Calibration, cmp: Comparison) -> Calibration:
    """Name what the calibration implies: an unmodelled loss, too much or too little gas damping."""
    notes = []
    idx = cal.index
    table = cmp.table
    x, sx = cal.extra_inverse_q, cal.extra_inverse_q_sigma
    if "extra_inverse_q" in cal.parameters:
        if x > 2 * sx and x > 0:
            inverse_cal = 1.0 / cal.q_calibrated
            share = 100.0 * x / inverse_cal
            k = int(np.argmax(share))
            if cmp.share_percent["air"][idx[k]] < 25.0:
                where = "the low-pressure plateau"
            else:
                where = "no point free of gas damping: told apart from it by the temperature trend" + (
                    " and the prior on the gas damping" if "prior" in cal.sigma_from else ""
                )
            notes.append(
                f"unmodelled loss 1/Q = {x:.3g} ± {sx:.2g} (Q ≈ {1 / x:,.0f}): {share[k]:.0f} % of the loss at "
                f"{table.temperature_c[idx[k]]:.0f} °C, {table.pressure_pa[idx[k]]:.3g} Pa ({where}); "
                "candidates: surface loss, electrical damping, underestimated TED or anchor loss"
            )
        elif x < -2 * sx:
            notes.append(
                f"the model's loss is too large by 1/Q = {-x:.3g} ± {sx:.2g}: intrinsic loss (TED, anchor) "
                "overestimated"
            )
    s, ss = cal.air_scale, cal.air_scale_sigma
    if "air_scale" in cal.parameters and abs(s - 1.0) > 2 * ss:
        word = "more" if s > 1 else "less"
        notes.append(
            f"gas damping {s:.3g} ± {ss:.2g} × the model's ({abs(s - 1) * 100:.0f} % {word}): effective gap or "
            "sheared area, gas-surface accommodation, or the pressure reading (a gauge reading k·P scales it by 1/k)"
        )
    if not notes and cal.systematic and cal.alone:
        mean_error = float(np.mean(cmp.error_percent[idx]))
        side = "below" if mean_error < 0 else "above"
        parts = []
        if "extra_inverse_q" in cal.alone:
            v, sv = cal.alone["extra_inverse_q"]
            parts.append(f"an extra loss alone 1/Q = {v:.3g} ± {sv:.2g}")
        if "air_scale" in cal.alone:
            v, sv = cal.alone["air_scale"]
            parts.append(f"the gas damping alone × {v:.3g} ± {sv:.2g}")
        notes.append(
            f"the points lie systematically {side} the model (mean {mean_error:+.1f} %), but an extra loss and "
            f"the gas damping explain them alike here (correlation {cal.correlation:+.2f}): "
            + " or ".join(parts)
            + "; a pressure sweep down to the intrinsic plateau would tell them apart"
        )
    if not notes:
        notes.append("no significant deviation from the model at these points")
    if not cal.systematic:
        notes.append(f"the calibration's improvement is not significant (F test p = {cal.p_value:.2g})")
    from dataclasses import replace

    return replace(cal, diagnosis=tuple(notes))


def mechanisms_with_extra(cmp: Comparison, cal: Calibration) -> dict[str, np.ndarray]:
    """Shares (%) of each mechanism and of the fitted extra loss under the calibrated model."""
    idx = cal.index
    inv = {m: cmp.inverse_q[m][idx] * (cal.air_scale if m == "air" else 1.0) for m in MECHANISMS}
    inv["extra"] = np.full(len(idx), max(cal.extra_inverse_q, 0.0))
    total = sum(inv.values())
    return {m: 100.0 * v / total for m, v in inv.items()}

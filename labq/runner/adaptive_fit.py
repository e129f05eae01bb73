"""What the adaptive chooser knows of the stored points: observations, each device's calibration now (the
calibration's own least squares, optionally without its most influential point), and the noise to expect."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from labq.adaptive import design
from labq.adaptive.spec import REFERENCE_TEMPERATURE_C, AdaptiveSpec
from labq.runner.tracking import Wiring


@dataclass(frozen=True)
class Observation:
    """A stored point as the chooser needs it."""

    index: int
    dut: str
    mode: str
    temperature_c: float
    pressure_pa: float
    q: float
    q_sigma: float
    method: str
    duration_s: float
    time_s: float = math.nan  # lab clock at the end of the point (NaN: unknown, taken as independent)


def observation_of(record: Any) -> Observation:
    """From a `PointRecord` (or a row of `Run.points`): the measured conditions, Q ± σ and lab time."""
    fit = record.primary_fit if hasattr(record, "primary_fit") else None
    q = fit.q if fit is not None else getattr(record, "q", math.nan)
    q_sigma = fit.q_sigma if fit is not None else getattr(record, "q_sigma", math.nan)
    if getattr(record, "status", "ok") == "failed":
        q = math.nan
    t = record.temperature_c if math.isfinite(record.temperature_c) else record.temperature_c_set
    return Observation(
        int(record.index),
        str(record.device),
        str(record.mode),
        float(t),
        float(record.pressure_pa),
        float(q),
        float(q_sigma),
        str(record.method),
        float(record.time_end_s - record.time_start_s),
        float(record.time_end_s),
    )


@dataclass
class Fitted:
    """One device's calibration now: values, σ, the design covariance and the noise inflation."""

    values: dict[str, float]
    sigmas: dict[str, float]
    covariance: np.ndarray
    inflation: float  # χ²_red where above 1: future points are that much noisier than stated
    n: int
    ok: bool  # a fit with a point to spare beyond its parameters, even without its most influential one
    full_sigmas: dict[str, float]  # the calibration's own σ (with every point)


def effective_count(n: int, span_s: float, correlation_s: float) -> float:
    """How many independent measurements `n` points taken over `span_s` are worth when their errors are
    correlated over `correlation_s`: 1 + span/correlation, at most n (NaN span: n)."""
    if n <= 1 or not math.isfinite(span_s) or not correlation_s > 0:
        return float(n)
    return float(min(n, 1.0 + max(span_s, 0.0) / correlation_s))


def near_temperature(a: float, b: float) -> bool:
    """The same temperature setpoint (within 0.5 K; both NaN: none)."""
    return (math.isnan(a) and math.isnan(b)) or abs(a - b) < 0.5


def near_pressure(a: float, b: float) -> bool:
    """The same pressure setpoint (within 5 %; both NaN: none)."""
    return (math.isnan(a) and math.isnan(b)) or (a > 0 and b > 0 and abs(math.log(a / b)) < 0.05)


def _same_conditions(a: Observation, b: Observation) -> bool:
    return near_temperature(a.temperature_c, b.temperature_c) and near_pressure(a.pressure_pa, b.pressure_pa)


def repeat_inflation(observations: list[Observation], correlation_s: float) -> np.ndarray:
    """Per point, the factor on its σ that makes a run of back-to-back repeats (consecutive points at the
    same conditions) worth `effective_count` points, not n: σ·√(n / n_eff).

    The die's temperature wanders with the chamber air, low-passed by the package (its thermal lag), and
    a ring-down's error follows that wander through the lock-in's residual drive (docs/adaptive.md): on the
    simulated lab the mean of 3-6 repeats 15 s apart was off by 2× its standard error (RMS over 18 runs
    of repeats), as one point's σ would say. Points apart by more than the lag are independent."""
    order = sorted(range(len(observations)), key=lambda i: (observations[i].time_s, observations[i].index))
    out = np.ones(len(observations))
    start = 0
    while start < len(order):
        end = start + 1
        while end < len(order) and _same_conditions(observations[order[end - 1]], observations[order[end]]):
            end += 1
        group = [observations[i] for i in order[start:end]]
        span = group[-1].time_s - group[0].time_s
        n = len(group)
        factor = math.sqrt(n / effective_count(n, span, correlation_s))
        for i in order[start:end]:
            out[i] = factor
        start = end
    return out


def fit_device(
    spec: AdaptiveSpec, wiring: Wiring, mode: str, observations: list[Observation], correlation_s: float = 0.0
) -> Fitted:
    """The calibration of one device and mode on its stored points (the calibration's own fit);
    `observations` are that device's and mode's; back-to-back repeats within `correlation_s` count as
    fewer points (`repeat_inflation`; 0: every point independent)."""
    from labq.report.calibrate import fit_log_q

    names = list(spec.parameters)
    obs = [o for o in observations if math.isfinite(o.q) and o.q > 0]
    prior = np.array([spec.prior_sigma[p] for p in names])
    nominal = {"extra_inverse_q": 0.0, "air_scale": 1.0, "extra_inverse_q_per_k": 0.0}
    if obs:
        q = np.array([o.q for o in obs])
        t = np.array([o.temperature_c for o in obs])
        p = np.array([o.pressure_pa for o in obs])
        inv_i, inv_a = loss_terms(wiring, mode, t, p)
        sig = np.array([o.q_sigma / o.q for o in obs])
        sig = np.where(np.isfinite(sig) & (sig > 0), sig, spec.q_sigma_relative)
        sig = sig * repeat_inflation(obs, correlation_s)
        air_prior = spec.prior_sigma["air_scale"] if "air_scale" in names else None
        if len(obs) + (air_prior is not None) > len(names):
            fit = fit_log_q(
                q, sig, inv_i, inv_a, names, air_prior, terms={"extra_inverse_q_per_k": t - REFERENCE_TEMPERATURE_C}
            )
            if fit.ok and fit.covariance is not None:
                inflation = fit.chi2_red if "inflated" in fit.sigma_from else 1.0
                if spec.without_one:
                    return without_one(spec, fit, inv_i, inv_a, t, sig, prior, inflation, len(obs))
                ok = len(obs) > len(names)  # a point to spare: χ² can judge the model
                return Fitted(
                    dict(fit.values), dict(fit.sigmas), fit.covariance, inflation, len(obs), ok, dict(fit.sigmas)
                )
        rows = np.array([design.sensitivity(names, nominal, a, b, c) for a, b, c in zip(inv_i, inv_a, t, strict=True)])
        info = design.information(rows, sig, prior)
    else:
        info = design.information(np.zeros((0, len(names))), np.zeros(0), prior)
    cov = np.linalg.inv(info)
    infinite = {k: math.inf for k in names}
    return Fitted({k: nominal[k] for k in names}, infinite, cov, 1.0, len(obs), False, dict(infinite))


def without_one(
    spec: AdaptiveSpec,
    fit: Any,
    inv_i: np.ndarray,
    inv_a: np.ndarray,
    t: np.ndarray,
    sig: np.ndarray,
    prior: np.ndarray,
    inflation: float,
    n: int,
) -> Fitted:
    """The fit, with the σ and covariance it would have without its most influential point.

    No parameter counts as pinned by one measurement: the σ compared with the targets, and the
    covariance the choice works from, are those of the linearised fit without the point whose removal
    hurts the targets most (for each point i, the information less rᵢrᵢᵀ/σᵢ²). A repeat where a single
    point carries a parameter is then what teaches the most."""
    names = list(spec.parameters)
    values = dict(fit.values)
    rows = np.array([design.sensitivity(names, values, a, b, c) for a, b, c in zip(inv_i, inv_a, t, strict=True)])
    scale = max(inflation, 1.0)
    info = design.information(rows, sig, prior)
    limits = np.array(
        [(target.limit(values[name]) if (target := spec.target_of(name)) is not None else math.inf) for name in names]
    )
    worst, worst_cov = -1.0, None
    for i in range(len(rows)):
        less = info - np.outer(rows[i], rows[i]) / sig[i] ** 2
        try:
            cov = np.linalg.inv(less) * scale
        except np.linalg.LinAlgError:
            continue
        badness = float(np.max(np.sqrt(np.clip(np.diag(cov), 0, None)) / limits))
        if badness > worst:
            worst, worst_cov = badness, cov
    if worst_cov is None or n <= len(names) + 1:
        worst_cov = np.linalg.inv(info) * scale if worst_cov is None else worst_cov
        ok = False
    else:
        ok = True
    sigmas = {k: float(math.sqrt(max(worst_cov[j, j], 0.0))) for j, k in enumerate(names)}
    sigmas = {k: max(v, fit.sigmas[k]) for k, v in sigmas.items()}
    return Fitted(values, sigmas, worst_cov, inflation, n, ok, dict(fit.sigmas))


def expected_noise(spec: AdaptiveSpec, observations: list[Observation], method: str, fitted: Fitted) -> float:
    """σ(ln Q) expected of a new point of one device and mode (`observations` are its): the stated σ by
    this method (median), else by any method, else the spec's; inflated by the fit's χ²_red."""
    mine = [o.q_sigma / o.q for o in observations if math.isfinite(o.q_sigma / o.q) and o.q_sigma > 0]
    same = [
        o.q_sigma / o.q for o in observations if o.method == method and math.isfinite(o.q_sigma / o.q) and o.q_sigma > 0
    ]
    base = float(np.median(same)) if same else (float(np.median(mine)) if mine else spec.q_sigma_relative)
    return base * math.sqrt(max(fitted.inflation, 1.0))


def loss_terms(
    wiring: Wiring, mode: str, temperature_c: np.ndarray, pressure_pa: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The model's intrinsic 1/Q and gas 1/Q at these conditions (a sealed package: its own gas)."""
    from labq.model import budget

    t = np.asarray(temperature_c, dtype=float)
    if wiring.package == "sealed":
        b = budget(wiring.device, mode, t, wiring.sealing_pressure_pa, "sealed")
    else:
        b = budget(wiring.device, mode, t, np.asarray(pressure_pa, dtype=float), "open")
    total = np.broadcast_to(1.0 / np.asarray(b.q["total"], dtype=float), t.shape)
    air = b.q.get("air")
    inv_air = np.zeros(t.shape) if air is None else np.broadcast_to(1.0 / np.asarray(air, dtype=float), t.shape)
    return np.array(total - inv_air), np.array(inv_air)

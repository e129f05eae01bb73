"""The choice rule: expected information about the unpinned parameters per lab second.

The calibrated model (`labq.report.calibrate`) is ln Q = −ln(1/Q_intrinsic + s/Q_air + x + x_T·(T − 20 °C)).
Linearised at the current estimate θ̂, a point measured with σ(ln Q) = σ has the sensitivity row
j = ∂ln Q/∂θ = −(1, 1/Q_air, T − 20 °C)/(1/Q) over the fitted parameters, and adds j jᵀ/σ² to the
information matrix. With the current covariance C, the expected information gain about the unpinned
parameters U (those whose σ is above target) is the Ds-optimal criterion

    gain = ½ ln det C_UU − ½ ln det C'_UU = −½ ln(1 − uᵀ C_UU⁻¹ u / (σ² + jᵀ C j)),   u = (C j)_U

(a rank-one update, exact for a linear-Gaussian model). It is zero exactly when the point leaves the
marginal posterior of U unchanged, so a point that cannot inform a parameter is never chosen for it.
Each candidate is scored by its gain per lab second (ramp, settling and measurement) and the best wins;
ties go to the first candidate in the protocol's order, so the choice is a function of the stored points.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from labq.adaptive.spec import REFERENCE_TEMPERATURE_C

GAIN_MIN = 1e-9  # nats: below this a candidate teaches nothing about the unpinned parameters
BATCHES = (1, 2, 4, 8, 16, 32, 64)  # repeats at one setpoint the look-ahead weighs (m points: σ²/m)


def sensitivity(
    parameters: Sequence[str],
    values: dict[str, float],
    inverse_intrinsic: float,
    inverse_air: float,
    temperature_c: float,
) -> np.ndarray:
    """∂ln Q/∂θ at one point, for `parameters` in order (see the module docstring)."""
    dt = temperature_c - REFERENCE_TEMPERATURE_C
    total = (
        inverse_intrinsic
        + values.get("air_scale", 1.0) * inverse_air
        + values.get("extra_inverse_q", 0.0)
        + values.get("extra_inverse_q_per_k", 0.0) * dt
    )
    total = max(total, 1e-300)
    column = {"extra_inverse_q": 1.0, "air_scale": inverse_air, "extra_inverse_q_per_k": dt}
    return np.array([-column[p] / total for p in parameters])


def information(rows: np.ndarray, sigma_log: np.ndarray, prior_sigma: np.ndarray) -> np.ndarray:
    """The information matrix of points (`rows`: n×k sensitivities) and an independent Gaussian prior."""
    rows = np.atleast_2d(rows).reshape(-1, len(prior_sigma))
    weighted = rows / np.asarray(sigma_log, dtype=float)[:, None]
    return weighted.T @ weighted + np.diag(1.0 / np.asarray(prior_sigma, dtype=float) ** 2)


@dataclass(frozen=True)
class Gain:
    """What one measurement at a candidate would teach about one device's parameters."""

    joint: float  # nats about the unpinned parameters together (the Ds criterion)
    per_parameter: dict[str, float]  # ln(σ_before/σ_after) of each parameter alone


def gain(
    covariance: np.ndarray, row: np.ndarray, sigma_log: float, parameters: Sequence[str], unpinned: Sequence[str]
) -> Gain:
    """The expected information of one point `row` (∂ln Q/∂θ) measured with σ(ln Q) = `sigma_log`."""
    cj = covariance @ row
    denominator = sigma_log**2 + float(row @ cj)
    per = {}
    for i, name in enumerate(parameters):
        var = covariance[i, i]
        drop = cj[i] ** 2 / denominator / var if var > 0 else 0.0
        per[name] = _nats(drop)
    index = [parameters.index(p) for p in unpinned]
    if not index:
        return Gain(0.0, per)
    u = cj[index]
    sub = covariance[np.ix_(index, index)]
    try:
        drop = float(u @ np.linalg.solve(sub, u)) / denominator
    except np.linalg.LinAlgError:
        drop = 0.0
    return Gain(_nats(drop), per)


def gains_batch(
    covariance: np.ndarray,
    rows: np.ndarray,
    sigma_log: np.ndarray,
    batches: np.ndarray,
    parameters: Sequence[str],
    unpinned: Sequence[str],
) -> np.ndarray:
    """`gain(...).joint` of m points at each of n candidates (`rows` n×k), for each m of `batches`: n×b.
    `batches` (b, or n×b per candidate) counts independent points: σ² / m."""
    index = [parameters.index(p) for p in unpinned]
    none = np.zeros((len(rows), _counts(batches).shape[1]))
    if not index:
        return none
    cj = rows @ covariance  # covariance is symmetric: each row's C j
    sub = covariance[np.ix_(index, index)]
    try:
        solved = np.linalg.solve(sub, cj[:, index].T).T
    except np.linalg.LinAlgError:
        return none
    quad = np.sum(cj[:, index] * solved, axis=1)
    denominator = (sigma_log**2)[:, None] / _counts(batches) + np.sum(rows * cj, axis=1)[:, None]
    drop = np.clip(quad[:, None] / denominator, 0.0, 1.0 - 1e-15)
    return -0.5 * np.log1p(-drop)


def reaches_batch(
    covariance: np.ndarray, rows: np.ndarray, sigma_log: np.ndarray, batches: np.ndarray, limits: dict[int, float]
) -> np.ndarray:
    """n×b: whether m points at each candidate bring every parameter i of `limits` to σ² ≤ limits[i]."""
    cj = rows @ covariance
    denominator = (sigma_log**2)[:, None] / _counts(batches) + np.sum(rows * cj, axis=1)[:, None]
    ok = np.ones(denominator.shape, dtype=bool)
    for i, limit in limits.items():
        ok &= covariance[i, i] - (cj[:, i] ** 2)[:, None] / denominator <= limit
    return ok


def _counts(batches: np.ndarray) -> np.ndarray:
    """Independent points per batch: a row of batch sizes for every candidate, or one row per candidate."""
    batches = np.asarray(batches, dtype=float)
    return batches if batches.ndim == 2 else batches[None, :]


def _nats(drop: float) -> float:
    """−½ ln(1 − drop), for a variance drop fraction in [0, 1)."""
    drop = min(max(drop, 0.0), 1.0 - 1e-15)
    return -0.5 * math.log1p(-drop)


def updated(covariance: np.ndarray, row: np.ndarray, sigma_log: float) -> np.ndarray:
    """The covariance after one more point (`row`, `sigma_log`): the rank-one update of the information."""
    cj = covariance @ row
    return covariance - np.outer(cj, cj) / (sigma_log**2 + float(row @ cj))


@dataclass(frozen=True)
class Score:
    """One candidate: its lab-time cost, what it teaches and their ratio."""

    candidate: int
    cost_s: float
    gain: float  # nats, summed over devices
    per_parameter: dict[str, float]  # "device:parameter" -> ln σ reduction
    score: float  # nats per lab hour (of the best look-ahead plan that starts here)
    plan: tuple[int, int, int] = (1, -1, 0)  # m points here, then m2 points at candidate j (-1: none)
    reach_s: float = math.inf  # lab seconds of the cheapest such plan that meets every target (inf: none)

    def as_dict(self) -> dict[str, object]:
        return {
            "candidate": self.candidate,
            "cost_s": round(self.cost_s, 3),
            "gain_nats": self.gain,
            "per_parameter": self.per_parameter,
            "score_nats_per_h": self.score,
            "plan": list(self.plan),
            "reach_s": self.reach_s if math.isfinite(self.reach_s) else None,
        }


def best(scores: Sequence[Score]) -> Score | None:
    """Among candidates that teach something: the start of the cheapest plan that meets every target, else
    the highest rate (first in order on a tie); None if no candidate teaches anything."""
    useful = [s for s in scores if s.gain > GAIN_MIN and math.isfinite(s.score)]
    if not useful:
        return None
    reaching = [s for s in useful if math.isfinite(s.reach_s)]
    if reaching:
        return min(reaching, key=lambda s: s.reach_s)  # min keeps the first of equals
    return max(useful, key=lambda s: s.score)

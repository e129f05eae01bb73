"""Measuring one point with a resonance probe: finding the peak, a ring-down, or a stepped sweep, and its fits.

Every measurement is sized from an `Estimate` of f0 and Q (the last measured values, moved by the model's
temperature and pressure dependence, or the model itself at the first point): times scale with the
amplitude decay time τ = Q/(π f0), spans with the linewidth Γ = f0/Q (docs/measurement.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from labq.errors import LimitError
from labq.fit import FitError, FitResult, fit_bandwidth, fit_lorentzian, fit_phase, fit_ringdown_trace
from labq.protocol import Measure, Search
from labq.roles import FrequencyResponse, ResonanceProbe, Ringdown
from labq.runner.timing import ringdown_timing_flags

SR830_MAX_BUFFER = 16383  # points per channel (SR830 manual, data buffer)
MAX_SAMPLE_RATE_HZ = 512.0


@dataclass(frozen=True)
class Estimate:
    """What the runner expects before measuring: sizes the spans and waits."""

    f0_hz: float
    q: float
    q_per_f0: float = 0.0  # d ln Q / d ln f0 along temperature (the model's), 0 if unknown

    @property
    def tau_s(self) -> float:
        return self.q / (math.pi * self.f0_hz)

    @property
    def linewidth_hz(self) -> float:
        return self.f0_hz / self.q


@dataclass
class Measurement:
    method: str
    frequency_response: FrequencyResponse | None = None
    ringdown: Ringdown | None = None
    fits: list[FitResult] = field(default_factory=list)  # the chosen one first
    flags: list[str] = field(default_factory=list)

    @property
    def primary(self) -> FitResult | None:
        return self.fits[0] if self.fits else None


def choose_method(requested: str, estimate: Estimate, measure: Measure, probe: ResonanceProbe) -> str:
    """`auto`: a ring-down for a high predicted Q on a probe that can record one, else a stepped sweep."""
    if requested != "auto":
        if requested in ("ringdown", "both") and not probe.supports_ringdown:
            return "sweep"
        return requested
    if probe.supports_ringdown and estimate.q >= measure.ringdown_min_q:
        return "ringdown"
    return "sweep"


def search_peak(probe: ResonanceProbe, center_hz: float, search: Search) -> float:
    """A wide, fast, coarse sweep; the peak is the point farthest from a straight complex background."""
    response = probe.frequency_response(
        center_hz - search.span_hz / 2,
        center_hz + search.span_hz / 2,
        search.points,
        settle_s=search.dwell_s,
        integration_s=search.dwell_s / 5,
    )
    f, z = np.asarray(response.frequency_hz), np.asarray(response.response)
    design = np.column_stack([np.ones_like(f), f - f.mean()])
    coef, *_ = np.linalg.lstsq(design, z, rcond=None)
    residual = np.abs(z - design @ coef)
    return float(f[int(np.argmax(residual))])


def ringdown_settings(estimate: Estimate, measure: Measure) -> dict[str, float]:
    """Lock-in time constant τ/30, ≥ 8 samples per time constant, within the SR830's buffer."""
    tau = estimate.tau_s
    record_s = measure.ringdown_record_tau * tau
    time_constant_s = max(tau / 30.0, 1e-4)
    rate = min(8.0 / time_constant_s, MAX_SAMPLE_RATE_HZ, 0.95 * SR830_MAX_BUFFER / max(record_s, 1e-9))
    return {
        "excite_s": measure.ringdown_excite_tau * tau,
        "record_s": record_s,
        "time_constant_s": time_constant_s,
        "sample_rate_hz": max(rate, 1.0),
    }


def measure_ringdown(
    probe: ResonanceProbe,
    estimate: Estimate,
    measure: Measure,
    fit: Callable[[Ringdown], FitResult] | None = None,
) -> Measurement:
    """Excite at the expected f0, cut the drive, fit the complex envelope (free detuning gives f0).

    `fit`: the fit of a trace (default `fit_ringdown_trace`: with the trace's filter), e.g. the ramp's chirped one."""
    fit_trace = fit or fit_ringdown_trace
    out = Measurement("ringdown")
    for attempt in range(2):
        s = ringdown_settings(estimate, measure)
        trace = probe.ringdown(
            estimate.f0_hz,
            excite_s=s["excite_s"],
            record_s=s["record_s"],
            time_constant_s=s["time_constant_s"],
            sample_rate_hz=s["sample_rate_hz"],
        )
        out.ringdown = trace
        try:
            result = fit_trace(trace)
        except FitError as exc:  # no fit is a failed point, not a crashed run
            out.fits, out.flags = [], [*out.flags, str(exc)]
            break
        out.fits = [result]
        detuning = abs(result.f0_hz - estimate.f0_hz)
        # Driven more than a linewidth off resonance: too little amplitude. Drive again at the fitted f0.
        if attempt == 0 and math.isfinite(result.q) and result.q > 0 and detuning > result.f0_hz / result.q:
            estimate = recentred(estimate, result)
            continue
        break
    out.flags += ringdown_timing_flags(out.ringdown.settings, estimate.tau_s)  # labq/runner/timing.py
    return out


RECENTRE_Q_FACTOR = 10.0  # a retry trusts a fitted Q within this factor of the estimate's


def recentred(estimate: Estimate, fit: FitResult) -> Estimate:
    """The estimate for a second try at the fitted f0, with the fitted Q where it is plausible: a poor
    fit's Q (1e13 from a sweep that missed the line) would set the next waits and records to years."""
    plausible = estimate.q / RECENTRE_Q_FACTOR <= fit.q <= estimate.q * RECENTRE_Q_FACTOR
    return replace(estimate, f0_hz=fit.f0_hz, q=fit.q if plausible else estimate.q)


def sweep_grid(estimate: Estimate, span_linewidths: float) -> tuple[float, float]:
    span = span_linewidths * estimate.linewidth_hz
    return estimate.f0_hz - span / 2, estimate.f0_hz + span / 2


def measure_sweep(probe: ResonanceProbe, estimate: Estimate, measure: Measure, method: str = "sweep") -> Measurement:
    """A stepped sweep over ±span/2, waiting `sweep_settle_tau`·τ per step; re-centred once if the peak is off.

    `method="sweep"` fits the complex Lorentzian (with phase and 3 dB cross-checks); `"bandwidth"` is the
    paper's 3 dB method, kept for comparison (its biases: docs/fitting.md).
    """
    points = measure.bandwidth_points if method == "bandwidth" else measure.sweep_points
    span_lw = measure.bandwidth_span_linewidths if method == "bandwidth" else measure.sweep_span_linewidths
    out = Measurement(method)
    for attempt in range(2):
        start, stop = sweep_grid(estimate, span_lw)
        settle_s, integration_s = sweep_timing(estimate, measure)
        trace = paired_sweep(probe, start, stop, points, settle_s=settle_s, integration_s=integration_s)
        fits = sweep_fits(trace, settle_s, method)
        out.frequency_response, out.fits = trace, fits
        primary = fits[0] if fits else None
        if primary is None:
            out.flags.append("no fit converged")
            break
        off_centre = abs(primary.f0_hz - estimate.f0_hz) > (stop - start) / 6
        if attempt == 0 and math.isfinite(primary.q) and primary.q > 0 and off_centre:
            estimate = recentred(estimate, primary)
            continue
        break
    return out


def paired_sweep(
    probe: ResonanceProbe, start_hz: float, stop_hz: float, points: int, *, settle_s: float, integration_s: float
) -> FrequencyResponse:
    """The grid of `points` read in two interleaved passes, the even points up and the odd ones down, so
    that read time is not frequency order and a drift of f0 shows apart from the width (a one-way sweep
    turns a drift of δ linewidths into a width error of ≈ δ/span; docs/fitting.md#drift). The same
    points, waits and lab time as one pass. An instrument that sweeps only upward (a network analyser)
    reads the second pass upward too, which still separates the drift. Fewer than 8 points: one pass."""
    if points < 8:
        return probe.frequency_response(start_hz, stop_hz, points, settle_s=settle_s, integration_s=integration_s)
    step = (stop_hz - start_hz) / (points - 1)
    n_up, n_down = (points + 1) // 2, points // 2
    up = probe.frequency_response(start_hz, stop_hz, n_up, settle_s=settle_s, integration_s=integration_s)
    odd_lo, odd_hi = start_hz + step, start_hz + step * (2 * n_down - 1)
    try:
        down = probe.frequency_response(odd_hi, odd_lo, n_down, settle_s=settle_s, integration_s=integration_s)
    except LimitError:  # sweeps upward only
        down = probe.frequency_response(odd_lo, odd_hi, n_down, settle_s=settle_s, integration_s=integration_s)
    settings = dict(up.settings)
    settings["passes"] = ["up", "down" if down.frequency_hz[0] > down.frequency_hz[-1] else "up"]
    return FrequencyResponse(
        np.concatenate([np.asarray(up.frequency_hz), np.asarray(down.frequency_hz)]),
        np.concatenate([np.asarray(up.response), np.asarray(down.response)]),
        np.concatenate([np.asarray(up.time_s), np.asarray(down.time_s)]),
        settings,
    )


FILTER_SETTLE_TIME_CONSTANTS = 15.0  # the time constant is at least the resonator's wait / 15 ...
FILTER_STAGES = 4  # ... of a 24 dB/oct filter (the drivers' default slope; fewer stages settle sooner)
SETTLE_RESIDUAL = 3e-5  # the wait per step leaves at most this fraction of the step unsettled


def step_residual(t_s: float, tau_s: float, time_constant_s: float, stages: int = FILTER_STAGES) -> float:
    """What is left of a step of the drive frequency after `t_s`, as a fraction of the response's change:
    the resonator's envelope (decay time τ) behind `stages` RC stages (time constant T).

    The reading after a step is the filter's response to the resonator's: the filter's own Erlang tail
    e^(−t/T)·Σ_{k<n}(t/T)^k/k! plus the resonator's transient e^(−t/τ) passed through the filter,
    (b/c)^n·[e^(−t/τ) − e^(−t/T)·Σ_{k<n}(ct)^k/k!] with b = 1/T, c = b − 1/τ. On resonance (no beat
    between the old free oscillation and the new drive) this bounds the leftover; off resonance the
    filter also attenuates the beat. The leftover is largest where the complex response moves fastest
    along its circle, at f0, so it broadens the fitted line: Q reads low by about a quarter of it
    (measured on the simulated lab, docs/measurement.md#stepped-sweep).
    """
    a, b = 1.0 / tau_s, 1.0 / time_constant_s
    x = b * t_s
    filter_tail = math.exp(-x) * sum(x**k / math.factorial(k) for k in range(stages))
    ct = (b - a) * t_s
    if abs(ct) < 1.0:  # resonator and filter nearly as fast: the closed form below would cancel to noise
        # (b t)^n/(n−1)! ∫0^1 u^(n−1) e^(−ct·u) du, the integral as its series Σ (−ct)^k / (k! (n + k))
        integral, term, k = 0.0, 1.0, 0
        while k < 40 and abs(term) > 1e-18:
            integral += term / (stages + k)
            k += 1
            term *= -ct / k
        passed = math.exp(-a * t_s) * x**stages / math.factorial(stages - 1) * integral
    else:
        series = sum(ct**k / math.factorial(k) for k in range(stages))
        passed = (x / ct) ** stages * (math.exp(-a * t_s) - math.exp(-x) * series)
    return filter_tail + abs(passed)


def settle_wait_s(tau_s: float, time_constant_s: float, residual: float = SETTLE_RESIDUAL) -> float:
    """The shortest wait after a step whose `step_residual` is below `residual` (bisection)."""
    low, high = 0.0, 10.0 * (tau_s + time_constant_s)
    while step_residual(high, tau_s, time_constant_s) > residual:
        low, high = high, 2.0 * high
    for _ in range(40):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if step_residual(mid, tau_s, time_constant_s) > residual else (low, mid)
    return high


def sweep_timing(estimate: Estimate, measure: Measure) -> tuple[float, float]:
    """Wait per step and lock-in time constant. The time constant is at least `sweep_integration_s`
    (noise bandwidth) and the resonator's `sweep_settle_tau`·τ / 15; the wait is at least
    `sweep_settle_tau`·τ and 15 time constants, and long enough that resonator and filter together have
    settled to `SETTLE_RESIDUAL` of the step (`settle_wait_s`). Waiting only max(5τ, 15 T) left 1.8e-3
    of each step at τ = 1.3 s, T = 1 s and read Q 4e-4 low; at τ = 2 s, 1e-2 (docs/measurement.md)."""
    resonator_s = measure.sweep_settle_tau * estimate.tau_s
    integration_s = max(measure.sweep_integration_s, resonator_s / FILTER_SETTLE_TIME_CONSTANTS)
    wait_s = max(resonator_s, FILTER_SETTLE_TIME_CONSTANTS * integration_s)
    return max(wait_s, settle_wait_s(estimate.tau_s, integration_s)), integration_s


def sweep_fits(trace: FrequencyResponse, settle_s: float, method: str) -> list[FitResult]:
    """Every estimator that applies to a stepped sweep; the one the method asks for first."""
    f, z, t = trace.frequency_hz, trace.response, trace.time_s
    candidates = [
        ("lorentzian", lambda: fit_lorentzian(f, z, settle_s=settle_s, time_s=t)),
        ("phase", lambda: fit_phase(f, z, settle_s=settle_s)),
        ("bandwidth", lambda: fit_bandwidth(f, z, settle_s=settle_s)),
    ]
    if method == "bandwidth":
        candidates.insert(0, candidates.pop(2))
    fits = []
    for _name, run in candidates:
        try:
            fits.append(run())
        except FitError:
            continue
    return fits


def drift_during(fit: FitResult, duration_s: float, q_per_f0: float) -> FitResult:
    """The fit with σ_Q widened by what the drift during the measurement contributes.

    The fits correct Q for f0 moving linearly (the sweep's drift, the ring-down's chirp) and their σ
    include that; but if the temperature moves, Q itself changes during the measurement, by ΔQ/Q =
    q_per_f0 · Δf0/f0 with Δf0 the fitted drift over the measurement. The point stands for the mean;
    the spread is added as ΔQ/√12 (a uniform ramp's standard deviation), `extra["q_sigma_drift"]`."""
    rate = fit.extra.get("drift_hz_per_s", fit.extra.get("chirp_hz_per_s", 0.0))
    if not (q_per_f0 and rate and math.isfinite(rate) and duration_s > 0 and fit.f0_hz > 0):
        return fit
    spread = abs(fit.q * q_per_f0 * rate * duration_s / fit.f0_hz) / math.sqrt(12.0)
    return replace(fit, q_sigma=math.hypot(fit.q_sigma, spread), extra={**fit.extra, "q_sigma_drift": spread})


def _with_drift(m: Measurement, q_per_f0: float) -> Measurement:
    """Every fit of the measurement with the drift's contribution to σ (`drift_during`)."""
    if not q_per_f0:
        return m
    fits = []
    for fit in m.fits:
        if fit.method == "ringdown" and m.ringdown is not None:
            duration = float(fit.extra.get("record_s", 0.0))
        elif m.frequency_response is not None and len(m.frequency_response.time_s) > 1:
            duration = float(np.ptp(np.asarray(m.frequency_response.time_s, dtype=float)))
        else:
            duration = 0.0
        fits.append(drift_during(fit, duration, q_per_f0))
    m.fits = fits
    return m


def measure_point(probe: ResonanceProbe, method: str, estimate: Estimate, measure: Measure) -> Measurement:
    """Dispatch on the chosen method (`ringdown`, `sweep`, `bandwidth`, `both`); σ_Q includes the drift
    during the measurement where the estimate knows how Q follows f0 (`drift_during`)."""
    return _with_drift(_measure(probe, method, estimate, measure), estimate.q_per_f0)


def _measure(probe: ResonanceProbe, method: str, estimate: Estimate, measure: Measure) -> Measurement:
    if method == "ringdown":
        return measure_ringdown(probe, estimate, measure)
    if method in ("sweep", "bandwidth"):
        return measure_sweep(probe, estimate, measure, method)
    if method == "both":
        ring = measure_ringdown(probe, estimate, measure)
        first = ring.primary
        if first is not None and math.isfinite(first.q) and first.q > 0:
            estimate = replace(estimate, f0_hz=first.f0_hz, q=first.q)
        sweep = measure_sweep(probe, estimate, measure, "sweep")
        return Measurement(
            "both",
            frequency_response=sweep.frequency_response,
            ringdown=ring.ringdown,
            fits=ring.fits + sweep.fits,
            flags=ring.flags + sweep.flags,
        )
    raise ValueError(f"unknown method {method!r}")


def expected_duration_s(method: str, estimate: Estimate, measure: Measure) -> float:
    """Lab seconds one measurement should take (for the dry-run estimate)."""
    if method == "ringdown":
        return (measure.ringdown_excite_tau + measure.ringdown_record_tau) * estimate.tau_s + 2.0
    if method in ("sweep", "bandwidth"):
        points = measure.bandwidth_points if method == "bandwidth" else measure.sweep_points
        return points * sweep_timing(estimate, measure)[0] * 1.1 + 1.0
    if method == "both":
        return expected_duration_s("ringdown", estimate, measure) + expected_duration_s("sweep", estimate, measure)
    return 0.0

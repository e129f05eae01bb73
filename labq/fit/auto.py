"""Choosing the estimator: by the kind of data (`fit_auto`) or by name (`fit_method`, for the CLI)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from labq.fit.bandwidth import fit_bandwidth
from labq.fit.flags import FitError
from labq.fit.lorentzian import fit_lorentzian
from labq.fit.phase import fit_phase
from labq.fit.ringdown import fit_ringdown
from labq.results import FitResult
from labq.roles import FrequencyResponse, Ringdown

SWEEP_METHODS: dict[str, Callable[..., FitResult]] = {
    "lorentzian": fit_lorentzian,
    "bandwidth": fit_bandwidth,
    "phase": fit_phase,
}
METHODS = ("auto", *SWEEP_METHODS, "ringdown")


def settle_time_s(sweep: FrequencyResponse) -> float | None:
    """The wait per step: `settings["settle_s"]`, else the median spacing of the read times."""
    value = sweep.settings.get("settle_s") if sweep.settings else None
    if value is not None:
        return float(value)
    t = np.asarray(sweep.time_s, dtype=float)
    if t.size > 1 and np.all(np.isfinite(t)):
        dt = float(np.median(np.diff(np.sort(t))))
        return dt if dt > 0 else None
    return None


def fit_ringdown_trace(trace: Ringdown) -> FitResult:
    """`fit_ringdown` of a recorded trace, with the lock-in filter it was recorded through."""
    return fit_ringdown(
        trace.time_s,
        trace.envelope,
        trace.demod_hz,
        time_constant_s=trace.time_constant_s,
        filter_order=trace.filter_order,
    )


def fit_method(name: str, data: FrequencyResponse | Ringdown) -> FitResult:
    """Fit `data` with the method called `name` (one of METHODS)."""
    if name == "auto":
        return fit_auto(data)
    if isinstance(data, Ringdown):
        if name != "ringdown":
            raise FitError(f"method {name!r} fits a frequency sweep, but this is a ring-down")
        if not (data.demod_hz and math.isfinite(data.demod_hz)):
            raise FitError("a ring-down needs its demodulation frequency (--demod-hz)")
        return fit_ringdown_trace(data)
    if isinstance(data, FrequencyResponse):
        if name == "ringdown":
            raise FitError("method 'ringdown' fits a decay in time, but this is a frequency sweep")
        try:
            method = SWEEP_METHODS[name]
        except KeyError:
            raise FitError(f"unknown method {name!r}: choose from {', '.join(METHODS)}") from None
        if name == "lorentzian":  # the read times: an up/down sweep's drift is fitted
            return fit_lorentzian(data.frequency_hz, data.response, settle_s=settle_time_s(data), time_s=data.time_s)
        return method(data.frequency_hz, data.response, settle_s=settle_time_s(data))
    raise FitError(f"cannot fit a {type(data).__name__}: expected a FrequencyResponse or a Ringdown")


def fit_auto(
    data: FrequencyResponse | Ringdown | object,
    response: object = None,
    *,
    demod_hz: float | None = None,
    **options: object,
) -> FitResult:
    """The default estimator for the kind of data: the ring-down fit for a decay, the complex
    Lorentzian for a sweep.

    `data` is a `FrequencyResponse` or a `Ringdown`, or an axis array with `response` beside it: a time
    axis when `demod_hz` is given (ring-down), else a frequency axis. `options` go to the estimator
    (settle_s; time_constant_s, filter_order, residual).
    """
    if isinstance(data, Ringdown | FrequencyResponse):
        if response is not None or demod_hz is not None or options:
            raise FitError("fit_auto: pass either a FrequencyResponse/Ringdown or arrays, not both")
        return fit_method("ringdown" if isinstance(data, Ringdown) else "lorentzian", data)
    if response is None:
        raise FitError(f"fit_auto: cannot fit a {type(data).__name__} without a response")
    if demod_hz is not None:
        return fit_ringdown(data, response, demod_hz, **options)  # type: ignore[arg-type]
    return fit_lorentzian(data, response, **options)  # type: ignore[arg-type]

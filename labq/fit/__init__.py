"""Q estimators with honest uncertainties: complex Lorentzian, 3 dB bandwidth, phase, ring-down.

    from labq.fit import fit_lorentzian, fit_ringdown
    r = fit_lorentzian(frequency_hz, x + 1j * y)       # -> FitResult(method, f0_hz, q, q_sigma, flags, ...)
    r = fit_ringdown(time_s, x + 1j * y, demod_hz=4000.0, time_constant_s=0.1, filter_order=2)
    r = fit_auto(frequency_response_or_ringdown)       # labq.roles types; fit_method("phase", data)

Degenerate data raises `FitError` (an `InputError`); results not to be trusted carry `flags`.
"""

from labq.fit.auto import METHODS, fit_auto, fit_method, fit_ringdown_trace
from labq.fit.bandwidth import fit_bandwidth
from labq.fit.flags import FLAGS, FitError
from labq.fit.lorentzian import fit_lorentzian
from labq.fit.phase import fit_phase
from labq.fit.ringdown import fit_ringdown
from labq.results import FitResult

__all__ = [
    "FLAGS",
    "METHODS",
    "FitError",
    "FitResult",
    "fit_auto",
    "fit_bandwidth",
    "fit_lorentzian",
    "fit_method",
    "fit_phase",
    "fit_ringdown",
    "fit_ringdown_trace",
]

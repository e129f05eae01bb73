"""What an estimator says besides its numbers: the flags that say why not to trust a `FitResult`
(`labq.results`), and `FitError` when there is nothing to fit."""

from __future__ import annotations

from labq.errors import InputError

# Flags: short strings naming why a result should not be trusted (docs/fitting.md explains each).
FEW_POINTS_IN_LINEWIDTH = "few_points_in_linewidth"  # fewer than 3 points within the half-power width
PEAK_AT_EDGE = "peak_at_edge"  # f0 ± Γ/2 not inside the swept span
LOW_SNR = "low_snr"  # amplitude under 3 noise sigma, or σ_Q/Q over 5 %: nonlinear bias, skewed errors
SWEPT_TOO_FAST = "swept_too_fast"  # settle time per step under 3 τ (width biased > 0.06 %)
TIME_CONSTANT_TOO_LONG = "time_constant_too_long"  # lock-in τ_LI > τ/10: too little decay left
SHORT_RECORD = "short_record"  # ring-down record after the dropped transient under 1 τ
FEEDTHROUGH_BIAS = "feedthrough_bias"  # 3 dB width biased by a complex background (> 1 %)
POOR_FIT = "poor_fit"  # reduced χ² well above 1: the model does not describe the data
NO_BACKGROUND_CHECK = "no_background_check"  # 3 dB: the background could not be estimated
DRIFT_BIAS = "drift_bias"  # f0 moved (significantly) over 0.1 Γ during an up/down sweep: not settled
CLOCK_MISMATCH = "clock_mismatch"  # ring-down: the lock-in's timing and the client's clock disagree

FLAGS = (
    FEW_POINTS_IN_LINEWIDTH,
    PEAK_AT_EDGE,
    LOW_SNR,
    SWEPT_TOO_FAST,
    TIME_CONSTANT_TOO_LONG,
    SHORT_RECORD,
    FEEDTHROUGH_BIAS,
    POOR_FIT,
    NO_BACKGROUND_CHECK,
    DRIFT_BIAS,
    CLOCK_MISMATCH,
)


LOW_SNR_REL_SIGMA = 0.05  # σ_Q/Q above which the median bias (≈ (σ_Q/Q)², docs/fitting.md#low-snr-bias) nears 0.3 %


class FitError(InputError):
    """Data that no estimator can fit (flat, NaN, too short, no peak, a growing ring-down)."""

    def __init__(self, problem: str, source: str = "fit") -> None:
        super().__init__(source, problem)

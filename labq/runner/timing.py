"""Whether a ring-down's timing can be trusted: the client's clock against the lock-in's own.

A ring-down's samples are timed by the lock-in (its buffer runs at its sample rate on the lab clock),
but where the drive was cut and how long the record ran are known from the client's clock. When the
two disagree — a client too slow for a scaled lab clock (`labq sim serve --time-scale 1000`), a host
that stalls mid-record — the samples the client takes as the free decay may hold some still driven,
and the fit reads a Q that is wrong yet looks fine (docs/measurement.md#timing). The driver records
what the lock-in says (`cut_lag_s`: how far the lock-in's buffer count at the cut was ahead of the
client's; `buffer_count_error_s`: the buffer's length against the client's elapsed time); a point
whose disagreement is more than `TOLERANCE_TAU` of the decay time, or two samples, is flagged
`clock_mismatch`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from labq.fit.flags import CLOCK_MISMATCH

TOLERANCE_TAU = 0.02  # a timing disagreement over 2 % of τ is flagged
TOLERANCE_SAMPLES = 2.0  # ... or over two sample periods, whichever is longer


def ringdown_timing_flags(settings: Mapping[str, Any], tau_s: float) -> list[str]:
    """`[CLOCK_MISMATCH]` if the lock-in's timing and the client's disagree by more than the tolerance
    (a record without the lock-in's timing, e.g. from another probe, is not judged): else `[]`."""
    rate_hz = float(settings.get("sample_rate_hz") or 0.0)
    errors_s = [float(settings.get(key, 0.0)) for key in ("cut_lag_s", "buffer_count_error_s")]
    if not all(math.isfinite(e) for e in errors_s):
        return [CLOCK_MISMATCH]
    if rate_hz <= 0:
        return []
    tolerance_s = max(TOLERANCE_TAU * tau_s, TOLERANCE_SAMPLES / rate_hz)
    return [CLOCK_MISMATCH] if max(abs(e) for e in errors_s) > tolerance_s else []

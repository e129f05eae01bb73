"""What a run file holds, as plain records: the run's metadata, one record per point, its fits.

The runner builds these; `RunWriter` stores them; `open_run` gives them back. A point's fits are
`labq.results.FitResult`s; any object with the same attributes (`method, f0_hz, f0_sigma_hz, q,
q_sigma, chi2_red, n, flags`, optionally `extra`) is turned into one (`FitResult.of`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from labq import __version__
from labq.results import FitResult
from labq.roles import FrequencyResponse, Ringdown

SCHEMA_VERSION = 2  # 2: a checksum over each point's summary row, fits and truth (labq.store.integrity)

STATUSES = ("ok", "flagged", "failed")
PACKAGES = ("sealed", "open")

NAN = math.nan


def utc_now() -> str:
    """The current time as an ISO 8601 UTC string with microseconds, e.g. `2026-12-13T21:15:28.123456Z`."""
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


@dataclass(frozen=True)
class RunMetadata:
    """Everything a reader needs to know what was done, written once when the run file is created.

    `device_texts` maps each DUT name to the full text of its device file (a run may hold several);
    `sources` maps a role (`protocol`, `bench`, `device:NAME`) to the path the text was read from.
    `instrument_identities` maps instrument name to its `*IDN?`-like identity, `instrument_settings`
    to its settings snapshot. `plan` is the list of planned points (JSON-able dicts) so a resumed run
    needs nothing else.
    """

    protocol_name: str
    protocol_text: str = ""
    bench_text: str = ""
    device_texts: dict[str, str] = field(default_factory=dict)
    seed: int | None = None
    simulation: bool = False
    operator_note: str = ""
    instrument_identities: dict[str, str] = field(default_factory=dict)
    instrument_settings: dict[str, dict[str, Any]] = field(default_factory=dict)
    plan: list[dict[str, Any]] = field(default_factory=list)
    sources: dict[str, str] = field(default_factory=dict)
    labq_version: str = __version__
    schema_version: int = SCHEMA_VERSION
    created_utc: str = field(default_factory=utc_now)


@dataclass(frozen=True)
class PointRecord:
    """One measurement point: setpoints, measured conditions, raw traces, fits and status.

    `index` is the point's index in the plan (unique in a run: a resumed run skips stored ones).
    `pressure_pa_set` and any unknown measurement are NaN. `time_start_s`/`time_end_s` are clock
    seconds (the run's clock); `started_utc` the wall time at the start, if known. `fits` lists the
    fit results, the chosen one first (it is the point's summary `f0_hz`/`q` in tables). `status` is
    `ok`, `flagged` (with `reasons`) or `failed` (with `error`). `truth` is set only in simulation:
    the hidden values the simulated world used, stored apart and marked as simulation truth.
    `conditions` holds any further measured condition (name with unit -> float).
    """

    index: int
    device: str
    mode: str
    repeat: int = 0
    temperature_c_set: float = NAN
    pressure_pa_set: float = NAN
    package: str = "open"
    temperature_c: float = NAN
    device_temperature_c: float = NAN
    pressure_pa: float = NAN
    gauge_status: str = ""
    time_start_s: float = NAN
    time_end_s: float = NAN
    drive_v: float = NAN
    started_utc: str = ""
    method: str = ""
    frequency_response: FrequencyResponse | None = None
    ringdown: Ringdown | None = None
    fits: tuple[FitResult, ...] = ()
    status: str = "ok"
    reasons: tuple[str, ...] = ()
    error: str = ""
    truth: dict[str, float] | None = None
    conditions: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "fits", tuple(FitResult.of(f) for f in self.fits))
        object.__setattr__(self, "reasons", tuple(str(r) for r in self.reasons))
        object.__setattr__(self, "gauge_status", str(self.gauge_status))  # a GaugeStatus becomes its value

    @property
    def primary_fit(self) -> FitResult | None:
        """The chosen fit (the first), or None if the point has no fit."""
        return self.fits[0] if self.fits else None


@dataclass(frozen=True)
class PointTraces:
    """The raw traces of one point, as the roles return them (None where not measured)."""

    frequency_response: FrequencyResponse | None
    ringdown: Ringdown | None

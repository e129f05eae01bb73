"""The run file's layout (schema version 2), in one place: names, dtypes, chunking, JSON encoding.

`docs/dataset.md` describes the same layout for readers without labq. In short::

    /                       attrs labq_format="labq-run", schema_version, labq_version, created_utc
    /committed              int64[2]: committed points, committed sessions (trust nothing beyond)
    /run                    attrs protocol_name, simulation, seed, operator_note, metadata_crc32; texts, JSON
    /points                 one row per point (POINT_DTYPE, two checksums); rows >= committed[0] are not data
    /fits                   one row per fit result (FIT_DTYPE), a point's rows at fit_offset/fit_count
    /simulation_truth       (point_index, quantity, value) rows: simulation truth, not measurements
    /sessions               one row per writer session (create, resume, repair)
    /text                   uint8: UTF-8 JSON documents of points and fits (text_offset/text_length)
    /traces/frequency_response/{frequency_hz, response, time_s}   flat, a point's at fr_offset/fr_length
    /traces/ringdown/{time_s, envelope}                            flat, a point's at rd_offset/rd_length

Every appended dataset is chunked, resizable and allocated early (grown in large steps), so storing a
point only writes raw data into space that already exists, then the committed count: a process killed
at any moment leaves the file's structure untouched and at most the point in flight unreferenced.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import h5py
import numpy as np

from labq.store.records import SCHEMA_VERSION

FORMAT_NAME = "labq-run"

COMMITTED = "committed"
COMMITTED_FIELDS = ("points", "sessions")
RUN_GROUP = "run"
POINTS = "points"
FITS = "fits"
TRUTH = "simulation_truth"
SESSIONS = "sessions"
TEXT = "text"
FR_FREQUENCY = "traces/frequency_response/frequency_hz"
FR_RESPONSE = "traces/frequency_response/response"
FR_TIME = "traces/frequency_response/time_s"
RD_TIME = "traces/ringdown/time_s"
RD_ENVELOPE = "traces/ringdown/envelope"


def _text(length: int) -> np.dtype:
    return h5py.string_dtype("utf-8", length)


POINT_DTYPE = np.dtype(
    [
        ("index", "<i8"),
        ("device", _text(64)),
        ("mode", _text(32)),
        ("repeat", "<i4"),
        ("temperature_c_set", "<f8"),
        ("pressure_pa_set", "<f8"),
        ("package", _text(8)),
        ("temperature_c", "<f8"),
        ("device_temperature_c", "<f8"),
        ("pressure_pa", "<f8"),
        ("gauge_status", _text(16)),
        ("time_start_s", "<f8"),
        ("time_end_s", "<f8"),
        ("drive_v", "<f8"),
        ("started_utc", _text(32)),
        ("stored_utc", _text(32)),
        ("method", _text(32)),
        ("status", _text(8)),
        ("f0_hz", "<f8"),
        ("f0_sigma_hz", "<f8"),
        ("q", "<f8"),
        ("q_sigma", "<f8"),
        ("chi2_red", "<f8"),
        ("fr_offset", "<i8"),
        ("fr_length", "<i8"),
        ("rd_offset", "<i8"),
        ("rd_length", "<i8"),
        ("rd_demod_hz", "<f8"),
        ("rd_time_constant_s", "<f8"),
        ("rd_filter_order", "<i4"),
        ("rd_drive_off_time_s", "<f8"),
        ("fit_offset", "<i8"),
        ("fit_count", "<i4"),
        ("truth_offset", "<i8"),
        ("truth_count", "<i4"),
        ("text_offset", "<i8"),
        ("text_length", "<i8"),
        ("crc32", "<u4"),
        ("summary_crc32", "<u4"),  # schema 2: the row, its text, fits and truth (`labq.store.integrity`)
    ]
)

FIT_DTYPE = np.dtype(
    [
        ("point_index", "<i8"),
        ("method", _text(32)),
        ("f0_hz", "<f8"),
        ("f0_sigma_hz", "<f8"),
        ("q", "<f8"),
        ("q_sigma", "<f8"),
        ("chi2_red", "<f8"),
        ("n", "<i8"),
        ("text_offset", "<i8"),
        ("text_length", "<i8"),
    ]
)

TRUTH_DTYPE = np.dtype([("point_index", "<i8"), ("quantity", _text(64)), ("value", "<f8")])

SESSION_DTYPE = np.dtype(
    [("kind", _text(8)), ("utc", _text(32)), ("labq_version", _text(16)), ("points_at_start", "<i8")]
)

# Fixed-length text columns and their byte limits (UTF-8), checked before anything is written.
TEXT_LIMITS = {name: POINT_DTYPE[name].itemsize for name in POINT_DTYPE.names if POINT_DTYPE[name].kind == "S"}


@dataclass(frozen=True)
class Store:
    """One growable 1-D dataset: its path, dtype, chunk length and fill value (unwritten space)."""

    path: str
    dtype: np.dtype
    chunk: int
    fill: Any
    description: str


def _fill_row(dtype: np.dtype, **values: Any) -> np.ndarray:
    row = np.zeros((), dtype=dtype)
    for name in dtype.names:
        if dtype[name].kind == "f":
            row[name] = math.nan
    for name, value in values.items():
        row[name] = value
    return row


STORES = (
    Store(POINTS, POINT_DTYPE, 256, _fill_row(POINT_DTYPE, index=-1), "one row per point"),
    Store(FITS, FIT_DTYPE, 1024, _fill_row(FIT_DTYPE, point_index=-1), "one row per fit result"),
    Store(
        TRUTH,
        TRUTH_DTYPE,
        1024,
        _fill_row(TRUTH_DTYPE, point_index=-1),
        "simulation truth: the hidden values the simulated world used, not measurements",
    ),
    Store(SESSIONS, SESSION_DTYPE, 64, _fill_row(SESSION_DTYPE), "one row per writer session"),
    Store(TEXT, np.dtype("u1"), 1 << 16, 0, "UTF-8 JSON documents of points and fits"),
    Store(FR_FREQUENCY, np.dtype("<f8"), 1 << 16, math.nan, "frequency, Hz"),
    Store(FR_RESPONSE, np.dtype("<c16"), 1 << 16, complex(math.nan, math.nan), "complex response"),
    Store(FR_TIME, np.dtype("<f8"), 1 << 16, math.nan, "clock time of each point, s"),
    Store(RD_TIME, np.dtype("<f8"), 1 << 16, math.nan, "time since the drive was cut, s"),
    Store(RD_ENVELOPE, np.dtype("<c16"), 1 << 16, complex(math.nan, math.nan), "complex envelope X+iY, V"),
)
STORE_BY_PATH = {s.path: s for s in STORES}
REQUIRED = (COMMITTED, RUN_GROUP, *STORE_BY_PATH)

SUPPORTED_SCHEMA = SCHEMA_VERSION  # schema 1 (no `summary_crc32`) is read, and resumed, as it is


def to_json(value: Any) -> str:
    """Compact JSON of plain values, numpy scalars and arrays (NaN written as `NaN`, as Python does)."""
    return json.dumps(value, default=_plain, separators=(",", ":"), ensure_ascii=False)


def from_json(text: str) -> Any:
    return json.loads(text) if text else None


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, set | frozenset):
        return sorted(value)
    if isinstance(value, complex):
        return [value.real, value.imag]
    return str(value)  # Path, enum and the like: their text

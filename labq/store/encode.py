"""A point, checked and turned into what the run file stores, before anything is written: its trace
arrays, its JSON text and its fits' texts, the fit and truth rows, the points row, the checksum."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from labq.errors import InputError
from labq.store import schema as S
from labq.store.records import PACKAGES, STATUSES, PointRecord
from labq.store.runfile import checksum


@dataclass(frozen=True)
class EncodedPoint:
    """The bytes of one point: `arrays` by trace dataset, `text` (its JSON), one text per fit."""

    arrays: dict[str, np.ndarray]
    text: bytes
    fit_texts: list[bytes]
    crc: int

    @property
    def text_length(self) -> int:
        return len(self.text) + sum(len(t) for t in self.fit_texts)


def encode_point(p: PointRecord, where: str, *, stored: set[int], simulation: bool) -> EncodedPoint:
    """Check a point against the run (`stored` indices, a `simulation` run or not) and encode it."""
    if isinstance(p.index, bool) or not isinstance(p.index, int | np.integer) or p.index < 0:
        raise InputError(where, f"point index must be a whole number >= 0, not {p.index!r}")
    if p.index in stored:
        raise InputError(where, f"point {p.index} is already stored")
    if p.status not in STATUSES:
        raise InputError(where, f"point {p.index}: status must be one of {', '.join(STATUSES)}")
    if p.package not in PACKAGES:
        raise InputError(where, f"point {p.index}: package must be one of {', '.join(PACKAGES)}")
    if p.truth is not None and not simulation:
        raise InputError(where, f"point {p.index}: truth given, but this run is not a simulation")
    for name, limit in S.TEXT_LIMITS.items():
        value = getattr(p, name, "")
        if len(str(value).encode()) > limit:
            raise InputError(where, f"point {p.index}: {name} longer than {limit} bytes: {value!r}")
    for fit in p.fits:
        if len(fit.method.encode()) > S.FIT_DTYPE["method"].itemsize:
            raise InputError(where, f"point {p.index}: fit method name too long: {fit.method!r}")
    for name in p.truth or {}:
        if len(str(name).encode()) > S.TRUTH_DTYPE["quantity"].itemsize:
            raise InputError(where, f"point {p.index}: truth quantity name too long: {name!r}")

    arrays: dict[str, np.ndarray] = {}
    fr, rd = p.frequency_response, p.ringdown
    if fr is not None:
        arrays[S.FR_FREQUENCY] = _vector(fr.frequency_hz, "<f8", where, p.index, "frequency_hz")
        arrays[S.FR_RESPONSE] = _vector(fr.response, "<c16", where, p.index, "response")
        arrays[S.FR_TIME] = _vector(fr.time_s, "<f8", where, p.index, "frequency response time_s")
        _same_length(arrays, (S.FR_FREQUENCY, S.FR_RESPONSE, S.FR_TIME), where, p.index)
    if rd is not None:
        arrays[S.RD_TIME] = _vector(rd.time_s, "<f8", where, p.index, "ring-down time_s")
        arrays[S.RD_ENVELOPE] = _vector(rd.envelope, "<c16", where, p.index, "envelope")
        _same_length(arrays, (S.RD_TIME, S.RD_ENVELOPE), where, p.index)
    doc = {
        "reasons": list(p.reasons),
        "error": p.error,
        "conditions": p.conditions,
        "frequency_response_settings": fr.settings if fr is not None else None,
        "ringdown_settings": rd.settings if rd is not None else None,
    }
    text = S.to_json(doc).encode()
    fit_texts = [S.to_json({"flags": list(f.flags), "extra": dict(f.extra)}).encode() for f in p.fits]
    return EncodedPoint(arrays, text, fit_texts, checksum(arrays, text))


def fit_rows(p: PointRecord, fit_texts: list[bytes], text_at: int) -> np.ndarray:
    """The point's `/fits` rows; their texts follow one another from `text_at` in `/text`."""
    rows = np.zeros(len(p.fits), dtype=S.FIT_DTYPE)
    for i, (fit, ft) in enumerate(zip(p.fits, fit_texts, strict=True)):
        rows[i] = (
            p.index,
            fit.method.encode(),
            fit.f0_hz,
            fit.f0_sigma_hz,
            fit.q,
            fit.q_sigma,
            fit.chi2_red,
            fit.n,
            text_at,
            len(ft),
        )
        text_at += len(ft)
    return rows


def truth_rows(p: PointRecord) -> np.ndarray:
    """The point's `/simulation_truth` rows (none when it has no truth)."""
    rows = np.zeros(len(p.truth or {}), dtype=S.TRUTH_DTYPE)
    for i, (name, value) in enumerate((p.truth or {}).items()):
        rows[i] = (p.index, str(name).encode(), float(value))
    return rows


def point_row(
    p: PointRecord, at: dict[str, int], lengths: dict[str, int], crc: int, stored_utc: str, dtype: np.dtype
) -> np.ndarray:
    """The point's `/points` row in the file's `dtype`: `at` says where its data starts in each ragged
    store (fr, rd, fits, truth, text), `lengths` how long its traces (fr, rd: -1 if none) and its own text
    are. Its `summary_crc32` (schema 2) is left for the caller, who has the fit and truth rows."""
    fit, rd = p.primary_fit, p.ringdown
    row = np.zeros((), dtype=dtype)
    values: dict[str, Any] = {
        "index": p.index,
        "device": p.device,
        "mode": p.mode,
        "repeat": p.repeat,
        "temperature_c_set": p.temperature_c_set,
        "pressure_pa_set": p.pressure_pa_set,
        "package": p.package,
        "temperature_c": p.temperature_c,
        "device_temperature_c": p.device_temperature_c,
        "pressure_pa": p.pressure_pa,
        "gauge_status": p.gauge_status,
        "time_start_s": p.time_start_s,
        "time_end_s": p.time_end_s,
        "drive_v": p.drive_v,
        "started_utc": p.started_utc,
        "stored_utc": stored_utc,
        "method": p.method,
        "status": p.status,
        "f0_hz": fit.f0_hz if fit else math.nan,
        "f0_sigma_hz": fit.f0_sigma_hz if fit else math.nan,
        "q": fit.q if fit else math.nan,
        "q_sigma": fit.q_sigma if fit else math.nan,
        "chi2_red": fit.chi2_red if fit else math.nan,
        "fr_offset": at["fr"],
        "fr_length": lengths["fr"],
        "rd_offset": at["rd"],
        "rd_length": lengths["rd"],
        "rd_demod_hz": rd.demod_hz if rd else math.nan,
        "rd_time_constant_s": _nan_if_none(rd.time_constant_s) if rd else math.nan,
        "rd_filter_order": (-1 if rd.filter_order is None else rd.filter_order) if rd else -1,
        "rd_drive_off_time_s": rd.drive_off_time_s if rd else math.nan,
        "fit_offset": at["fits"],
        "fit_count": len(p.fits),
        "truth_offset": at["truth"],
        "truth_count": -1 if p.truth is None else len(p.truth),
        "text_offset": at["text"],
        "text_length": lengths["text"],
        "crc32": crc,
    }
    for name, value in values.items():
        row[name] = value.encode() if isinstance(value, str) else value
    return row


def _vector(values: Any, dtype: str, where: str, index: int, name: str) -> np.ndarray:
    arr = np.ascontiguousarray(np.asarray(values), dtype=dtype)
    if arr.ndim != 1:
        raise InputError(where, f"point {index}: {name} must be one-dimensional, not shape {arr.shape}")
    return arr


def _same_length(arrays: dict[str, np.ndarray], keys: tuple[str, ...], where: str, index: int) -> None:
    lengths = {len(arrays[k]) for k in keys}
    if len(lengths) != 1:
        names = ", ".join(k.rsplit("/", 1)[-1] for k in keys)
        raise InputError(where, f"point {index}: {names} differ in length")


def _nan_if_none(value: float | None) -> float:
    return math.nan if value is None else float(value)

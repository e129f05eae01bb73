"""A run as plain data: CSV tables and traces, Touchstone files of frequency responses, and the
`labq show` summary.

CSV (`export_csv`): `points.csv`, `fits.csv`, `simulation_truth.csv` (simulation only), `sessions.csv`,
`run.json` (the metadata, with the protocol, bench and device texts, and each trace's settings), and
per point `traces/point_NNNNN_frequency_response.csv` (frequency_hz, response_re, response_im, time_s)
and `traces/point_NNNNN_ringdown.csv` (time_s, envelope_re, envelope_im).

Touchstone (`export_touchstone`): one `point_NNNNN_<device>_<mode>.s1p` per non-empty frequency response, the
complex response as a one-port parameter in real/imaginary form (`# Hz S RI R 50`), sorted by frequency.
It is the measured ratio (analyser S21 or T/R) or the lock-in's X+iY in volts, as the header says.

Summary (`run_summary`): the `labq show --json` document, the run's head and one row per point.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from labq.errors import InputError
from labq.store.integrity import trace_damage
from labq.store.reader import Run


def export_csv(run: Run, directory: str | Path, *, skip: frozenset[int] = frozenset()) -> list[Path]:
    """Write the run's tables and every trace as CSV under `directory`; returns the files written.

    Points in `skip` (those `run.verify()` found damaged) are left out of every file; a damaged point
    not skipped raises `DataFileError` when its traces are read."""
    out = _directory(directory)
    traces_dir = _directory(out / "traces")
    written = []
    points = run.points
    points = points[~points["index"].isin(skip)]
    points["reasons"] = ["; ".join(r) for r in points["reasons"]]
    written.append(_frame_csv(points, out / "points.csv"))
    fits = run.fits_table
    fits = fits[~fits["point_index"].isin(skip)]
    fits["flags"] = ["; ".join(f) for f in fits["flags"]]
    fits["extra"] = [json.dumps(e, ensure_ascii=False) for e in fits["extra"]]
    written.append(_frame_csv(fits, out / "fits.csv"))
    if run.metadata.simulation:
        truth = run.truth_table
        written.append(_frame_csv(truth[~truth["point_index"].isin(skip)], out / "simulation_truth.csv"))
    written.append(_frame_csv(run.sessions, out / "sessions.csv"))

    settings: dict[str, Any] = {}
    for index in points["index"]:
        traces = run.trace(int(index))
        entry: dict[str, Any] = {}
        fr, rd = traces.frequency_response, traces.ringdown
        if fr is not None:
            path = traces_dir / f"point_{int(index):05d}_frequency_response.csv"
            cols = np.column_stack([fr.frequency_hz, fr.response.real, fr.response.imag, fr.time_s])
            written.append(_array_csv(cols, "frequency_hz,response_re,response_im,time_s", path))
            entry["frequency_response"] = {"file": path.name, "settings": fr.settings}
        if rd is not None:
            path = traces_dir / f"point_{int(index):05d}_ringdown.csv"
            cols = np.column_stack([rd.time_s, rd.envelope.real, rd.envelope.imag])
            written.append(_array_csv(cols, "time_s,envelope_re,envelope_im", path))
            entry["ringdown"] = {
                "file": path.name,
                "demod_hz": rd.demod_hz,
                "time_constant_s": rd.time_constant_s,
                "filter_order": rd.filter_order,
                "drive_off_time_s": rd.drive_off_time_s,
                "settings": rd.settings,
            }
        if entry:
            settings[str(int(index))] = entry
    doc = {"metadata": asdict(run.metadata), "traces": settings}
    meta_path = out / "run.json"
    meta_path.write_text(json.dumps(doc, indent=2, ensure_ascii=False, default=_jsonable) + "\n", encoding="utf-8")
    written.append(meta_path)
    return written


def export_touchstone(run: Run, directory: str | Path, *, skip: frozenset[int] = frozenset()) -> list[Path]:
    """Write each frequency response as a Touchstone `.s1p` under `directory`; returns the files.
    Points in `skip` (found damaged) are left out."""
    out = _directory(directory)
    written = []
    points = run.points
    for rec in points[points["has_frequency_response"] & ~points["index"].isin(skip)].to_dict("records"):
        index = int(rec["index"])
        fr = run.trace(index).frequency_response
        if fr is None or not len(fr.frequency_hz):
            continue  # an empty sweep has nothing to write (Touchstone needs at least one frequency)
        order = np.argsort(fr.frequency_hz, kind="stable")
        name = f"point_{index:05d}_{_safe(rec['device'])}_{_safe(rec['mode'])}.s1p"
        lines = [
            f"! labq run {run.path.name}, protocol {run.metadata.protocol_name}, point {index}",
            f"! device {rec['device']}, mode {rec['mode']}, package {rec['package']}, status {rec['status']}",
            f"! temperature_c_set {_g(rec['temperature_c_set'])}, temperature_c {_g(rec['temperature_c'])}, "
            f"pressure_pa {_g(rec['pressure_pa'])} ({rec['gauge_status'] or 'no gauge status'})",
            "! the measured complex response (analyser S21 or T/R, or lock-in X+iY in volts) as one parameter",
            "! settings " + json.dumps(fr.settings, ensure_ascii=False, default=_jsonable),
            "# Hz S RI R 50",
        ]
        f, z = fr.frequency_hz[order], fr.response[order]
        lines += [f"{fi:.17g} {zi.real:.17g} {zi.imag:.17g}" for fi, zi in zip(f, z, strict=True)]
        path = out / name
        path.write_text("\n".join(lines) + "\n", encoding="ascii", errors="replace")
        written.append(path)
    return written


def run_summary(run: Run, *, verify: bool = False) -> dict[str, Any]:
    """The `labq show --json` document: `{"run": {...}, "points": [{index, device, ...}, ...]}`.

    Every point's summary was checked when the run was opened; `verify` also checks every trace, and a
    point that fails is shown with status `damaged`. `run.integrity` says what was checked and found."""
    m = run.metadata
    pts = run.points
    bad = set(run.verify()) if verify else set()
    pts.loc[pts["index"].isin(bad), "status"] = "damaged"
    counts = {s: int((pts["status"] == s).sum()) for s in ("ok", "flagged", "failed")}
    damaged = [{"index": d.index, "problem": d.problem} for d in run.damaged + trace_damage(bad)]
    if damaged:
        counts["damaged"] = len(damaged)
    head = {
        "path": str(run.path),
        "labq_version": m.labq_version,
        "schema_version": m.schema_version,
        "created_utc": m.created_utc,
        "protocol_name": m.protocol_name,
        "seed": m.seed,
        "simulation": m.simulation,
        "operator_note": m.operator_note,
        "devices": list(m.device_texts),
        "instruments": dict(m.instrument_identities),
        "points_planned": len(m.plan),
        "points_stored": len(pts),
        "status_counts": counts,
        "sessions": len(run.sessions),
        "lab_time_s": _json_value(lab_time_s(pts)),
        "integrity": {
            "summaries_checked": run.summaries_checked,  # False: a schema-1 file (no summary checksum)
            "traces_checked": verify,
            "missing_bytes": run.missing_bytes,  # a file cut short, read with the missing bytes as zeros
            "damaged": damaged,  # left out of the points (summary) or shown as damaged (traces)
        },
    }
    keys = (
        "index",
        "device",
        "mode",
        "temperature_c_set",
        "temperature_c",
        "device_temperature_c",
        "pressure_pa",
        "package",
        "method",
        "f0_hz",
        "q",
        "q_sigma",
        "status",
    )
    points = [{k: _json_value(rec[k]) for k in keys} for rec in pts.to_dict("records")]
    return {"run": head, "points": points}


def lab_time_s(points: Any) -> float:
    """Lab seconds from the first command to the last point stored, summed over the run's sessions.

    Points are taken in the order stored; a point that starts before the one stored before it began
    (the clock of a resumed session starts again) opens a new session. NaN without a timed point."""
    total, first, last, previous_start = 0.0, math.nan, math.nan, -math.inf
    for start, end in zip(points["time_start_s"].tolist(), points["time_end_s"].tolist(), strict=True):
        if not (math.isfinite(start) and math.isfinite(end)):
            continue
        if start < previous_start:  # a new session: close the one before
            total += last - first
            first = last = math.nan
        first = start if math.isnan(first) else first
        last = end if math.isnan(last) else max(last, end)
        previous_start = start
    if math.isnan(first):
        return total if total else math.nan
    return total + (last - first)


def _json_value(value: Any) -> Any:
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _directory(directory: str | Path) -> Path:
    path = Path(directory)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(str(path), f"cannot create the directory: {exc.strerror or exc}") from None
    return path


def _frame_csv(frame: Any, path: Path) -> Path:
    frame.to_csv(path, index=False)
    return path


def _array_csv(cols: np.ndarray, header: str, path: Path) -> Path:
    np.savetxt(path, cols, delimiter=",", header=header, comments="", fmt="%.17g")
    return path


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-") or "x"


def _g(value: float) -> str:
    return "nan" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:g}"


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)

"""A report's inputs: measured-Q CSV files and run files, read into one column table, and the device
models that predict its rows.

    inputs = load_inputs(run_paths, csv_paths, device_path)   # .table, .models, .truth, .skipped
    table = read_measured_csv("data/reference/mcvg_2018_measured.csv")

A `MeasuredTable` holds one numpy array per column. `model_key` says which device model predicts a row:
"" is the device file given on the command line (`--device`, which then models every point); without
it, a run's rows name the device file recorded in the run (one model per distinct file text), and CSV
points need `--device`.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from labq.bounds import DRIVE_V, FREQUENCY_HZ, PRESSURE_PA, Q_MAX, TEMPERATURE_C
from labq.config import read_text
from labq.errors import DataFileError, InputError

if TYPE_CHECKING:
    from labq.model import Device

PACKAGES = ("open", "sealed")
CSV_REQUIRED = ("device", "temperature_c", "pressure_pa", "package", "q")
CSV_OPTIONAL = ("q_sigma", "mode", "sweep", "drive_v", "f0_hz")
_ABSOLUTE_ZERO_C = -273.15


@dataclass(frozen=True)
class MeasuredTable:
    """Measured points, one entry per point in every column (strings are object arrays)."""

    device: np.ndarray  # the device under test (one physical gyroscope)
    mode: np.ndarray  # "" = the default mode of its device file
    temperature_c: np.ndarray  # measured temperature, not the setpoint
    temperature_c_set: np.ndarray  # the setpoint where known, else NaN (only used to group conditions)
    pressure_pa: np.ndarray  # measured pressure; the sealing pressure for a sealed package
    package: np.ndarray  # "open" or "sealed"
    q: np.ndarray
    q_sigma: np.ndarray  # NaN = unknown
    sweep: np.ndarray  # "" = derive from the conditions
    source: np.ndarray  # the file the point came from
    model_key: np.ndarray  # "" = the command line's device file
    note: np.ndarray  # why a condition is not the plain measurement, e.g. "pressure: setpoint (gauge underrange)"
    drive_v: np.ndarray  # the drive amplitude (V rms), NaN = unknown: repeats at two levels test amplitude
    f0_hz: np.ndarray  # the measured resonance frequency, NaN = unknown

    def __len__(self) -> int:
        return len(self.q)

    def take(self, index: np.ndarray) -> MeasuredTable:
        """The rows selected by a boolean mask or an index array."""
        return MeasuredTable(**{f.name: getattr(self, f.name)[index] for f in fields(self)})


def table_from_columns(n: int, **columns: object) -> MeasuredTable:
    """A table of `n` rows; a scalar column is broadcast, missing optional columns get their default."""
    defaults: dict[str, object] = {
        "mode": "",
        "temperature_c_set": math.nan,
        "q_sigma": math.nan,
        "sweep": "",
        "model_key": "",
        "note": "",
        "drive_v": math.nan,
        "f0_hz": math.nan,
    }
    out = {}
    for f in fields(MeasuredTable):
        value = columns.get(f.name, defaults.get(f.name))
        if value is None:
            raise TypeError(f"column {f.name} missing")
        is_text = f.name in ("device", "mode", "package", "sweep", "source", "model_key", "note")
        dtype = object if is_text else float
        arr = np.asarray(value, dtype=dtype)
        out[f.name] = np.full(n, value, dtype=dtype) if arr.ndim == 0 else arr
        if len(out[f.name]) != n:
            raise ValueError(f"column {f.name} has {len(out[f.name])} rows, expected {n}")
    return MeasuredTable(**out)


def concat(tables: Sequence[MeasuredTable]) -> MeasuredTable:
    """All rows of `tables`, in order."""
    if not tables:
        return table_from_columns(0, device=[], temperature_c=[], pressure_pa=[], package=[], q=[], source=[])
    return MeasuredTable(
        **{f.name: np.concatenate([getattr(t, f.name) for t in tables]) for f in fields(MeasuredTable)}
    )


def read_measured_csv(path: str | Path) -> MeasuredTable:
    """Read a measured-Q CSV: `device,temperature_c,pressure_pa,package,q[,q_sigma][,mode][,sweep][,drive_v][,f0_hz]`.

    Lines starting with `#` and blank lines are skipped. A missing file, a missing column or a bad value
    raises `InputError` naming the file, the column and the line.
    """
    source = str(path)
    text = read_text(path, DataFileError, encoding="utf-8-sig", kind="reference")
    numbered = [
        (i + 1, line) for i, line in enumerate(text.splitlines()) if line.strip() and not line.lstrip().startswith("#")
    ]
    if not numbered:
        raise DataFileError(source, "no header line (expected: " + ",".join(CSV_REQUIRED) + ")")
    rows = list(csv.reader(line for _, line in numbered))
    line_numbers = [n for n, _ in numbered]
    header = [h.strip() for h in rows[0]]
    for name in CSV_REQUIRED:
        if name not in header:
            raise InputError(source, f"missing column (header: {','.join(header)})", field=name)
    for name in header:
        if name not in CSV_REQUIRED + CSV_OPTIONAL:
            raise InputError(source, f"unknown column (expected {','.join(CSV_REQUIRED + CSV_OPTIONAL)})", field=name)
    body, body_lines = rows[1:], line_numbers[1:]
    if not body:
        raise DataFileError(source, "no data rows")
    for row, line in zip(body, body_lines, strict=True):
        if len(row) != len(header):
            raise InputError(source, f"line {line}: {len(row)} values, header has {len(header)}")
    col = {name: [row[i].strip() for row in body] for i, name in enumerate(header)}

    def numbers(name: str, *, positive: bool = False, optional: bool = False, maximum: float) -> np.ndarray:
        values = col[name]
        out = np.empty(len(values))
        for k, (raw, line) in enumerate(zip(values, body_lines, strict=True)):
            if raw == "" and optional:
                out[k] = math.nan
                continue
            try:
                v = float(raw)
            except ValueError:
                raise InputError(source, f"line {line}: must be a number, not {raw!r}", field=name) from None
            if not math.isfinite(v):
                raise InputError(source, f"line {line}: must be finite, not {raw!r}", field=name)
            if positive and v <= 0:
                raise InputError(source, f"line {line}: must be > 0, not {raw}", field=name)
            if v > maximum:  # labq.bounds: beyond it the value is not a measurement
                raise InputError(source, f"line {line}: must be <= {maximum:g}, not {raw}", field=name)
            out[k] = v
        return out

    temperature_c = numbers("temperature_c", maximum=TEMPERATURE_C[1])
    bad = np.flatnonzero(temperature_c <= _ABSOLUTE_ZERO_C)
    if bad.size:
        line = body_lines[bad[0]]
        raise InputError(source, f"line {line}: below absolute zero", field="temperature_c")
    package = col["package"]
    for raw, line in zip(package, body_lines, strict=True):
        if raw not in PACKAGES:
            raise InputError(source, f"line {line}: must be open or sealed, not {raw!r}", field="package")
    for raw, line in zip(col["device"], body_lines, strict=True):
        if not raw:
            raise InputError(source, f"line {line}: empty", field="device")
    n = len(body)
    return table_from_columns(
        n,
        device=np.array(col["device"], dtype=object),
        mode=np.array(col.get("mode", [""] * n), dtype=object),
        temperature_c=temperature_c,
        pressure_pa=numbers("pressure_pa", positive=True, maximum=PRESSURE_PA[1]),
        package=np.array(package, dtype=object),
        q=numbers("q", positive=True, maximum=Q_MAX),
        q_sigma=numbers("q_sigma", positive=True, optional=True, maximum=Q_MAX) if "q_sigma" in col else math.nan,
        sweep=np.array(col.get("sweep", [""] * n), dtype=object),
        source=source,
        drive_v=numbers("drive_v", positive=True, optional=True, maximum=DRIVE_V[1]) if "drive_v" in col else math.nan,
        f0_hz=numbers("f0_hz", positive=True, optional=True, maximum=FREQUENCY_HZ[1]) if "f0_hz" in col else math.nan,
    )


@dataclass(frozen=True)
class Inputs:
    """Everything a report is made from."""

    table: MeasuredTable
    models: dict[str, Device]  # model key -> device model
    truth: dict[str, dict[str, float]] = field(default_factory=dict)  # simulation truth per device under test
    skipped: int = 0  # run-file points without a usable Q (failed)


def load_inputs(
    run_paths: Sequence[str | Path], csv_paths: Sequence[str | Path], device_path: str | Path | None
) -> Inputs:
    """All measured points, the models that predict them, and any simulation truth."""
    from labq.model import load_device

    device = load_device(device_path) if device_path is not None else None
    parts = [read_measured_csv(p) for p in csv_paths]
    if parts and device is None:
        raise InputError(str(csv_paths[0]), "measured CSV points need a device file: give --device")
    runs = [read_run(p, device=device) for p in run_paths]
    models: dict[str, Device] = {"": device} if device is not None else {}
    truth: dict[str, dict[str, float]] = {}
    for run in runs:
        parts.append(run.table)
        for key, model in run.models.items():
            models.setdefault(key, model)
        truth.update(run.truth)
    table = concat(parts)
    if not len(table):
        raise InputError(", ".join(str(p) for p in [*csv_paths, *run_paths]), "no measured points with a Q")
    return Inputs(table, models, truth, sum(r.skipped for r in runs))


@dataclass(frozen=True)
class RunPoints:
    """The measured points of one run file and the device models that predict them."""

    table: MeasuredTable
    models: dict[str, Device]  # model key -> device model
    truth: dict[str, dict[str, float]]  # device under test -> simulation truth (median per quantity)
    skipped: int  # points not used: failed, or without a Q


def model_key_for_text(text: str) -> str:
    """One key per distinct device-file text, so devices sharing a file share a model and conditions."""
    import hashlib

    return "recorded:" + hashlib.sha1(text.encode("utf-8")).hexdigest()[:12]


def read_run(path: str | Path, *, device: Device | None = None, include_flagged: bool = True) -> RunPoints:
    """The measured points of a run file (`labq.store.open_run`), one row per point with a Q.

    `device` models every point (key ""); without it each device under test is modelled with the device
    file recorded in the run. `q_sigma` is the fit's (already scaled by its residual variance). The
    prediction uses the device temperature where the run inferred it (a ramp's `device_temperature_c`),
    else the measured chamber temperature (`temperature_c`), and the gauge's pressure (the
    setpoint where the gauge was underrange, noted on the point); a sealed device's gas is its package's,
    at `labq.model.sealing_pressure_pa` (the recorded bench's, else the device file's). Failed points,
    points without a Q and points without a measured temperature (or, open, pressure) are skipped
    (counted in `skipped`); flagged ones are kept unless `include_flagged` is False.
    """
    from labq.model import parse_device, sealing_pressure_pa
    from labq.store import open_run

    source = str(path)
    run = open_run(path)
    columns = run.point_columns()
    meta = run.metadata
    n_all = len(columns["index"])
    status = columns["status"]
    q = columns["q"].astype(float)
    all_package = columns["package"]
    all_pressure = columns["pressure_pa"].astype(float)
    # below the gauge's range the reading is only a bound: the setpoint is the best value there is
    gauge = columns["gauge_status"]
    setpoint = columns["pressure_pa_set"].astype(float)
    underrange = (all_package == "open") & ~(all_pressure > 0) & (gauge == "underrange") & (setpoint > 0)
    all_pressure[underrange] = setpoint[underrange]
    all_note = np.where(underrange, "pressure: setpoint (gauge underrange)", "").astype(object)
    measured = np.isfinite(columns["temperature_c"].astype(float)) & ((all_package == "sealed") | (all_pressure > 0))
    keep = np.isfinite(q) & (q > 0) & (status != "failed") & measured
    if not include_flagged:
        keep &= status == "ok"
    df = {name: column[keep] for name, column in columns.items()}
    devices = df["device"]
    n_kept = int(keep.sum())
    pressure_pa = all_pressure[keep]
    package = all_package[keep]
    keys = np.full(n_kept, "", dtype=object)
    models: dict[str, Device] = {}
    bench_sealing = _bench_sealing_pressures(meta.bench_text, source)
    for dut in dict.fromkeys(devices.tolist()):
        rows = devices == dut
        model = device
        if model is None:
            text = meta.device_texts.get(dut)
            if text is None:
                raise DataFileError(source, f"no device file recorded for {dut!r}: give --device")
            key = model_key_for_text(text)
            if key not in models:
                models[key] = parse_device(text, f"{source}: recorded device file")
            model = models[key]
            keys[rows] = key
        pressure_pa[rows & (package == "sealed")] = sealing_pressure_pa(model, bench_sealing.get(dut))
    table = table_from_columns(
        n_kept,
        device=devices,
        mode=df["mode"],
        temperature_c=_device_or_chamber_c(df),
        temperature_c_set=df["temperature_c_set"].astype(float),
        pressure_pa=pressure_pa,
        package=package,
        q=df["q"].astype(float),
        q_sigma=df["q_sigma"].astype(float),  # already scaled by the fit's residual variance
        source=source,
        model_key=keys,
        note=all_note[keep],
        drive_v=df["drive_v"].astype(float) if "drive_v" in df else math.nan,
        f0_hz=df["f0_hz"].astype(float) if "f0_hz" in df else math.nan,
    )
    truth = _truth_by_device(run.truth_columns(), df)
    return RunPoints(table, models, truth, int(n_all - n_kept) + len(run.damaged))  # damaged: left out


def _device_or_chamber_c(points: dict[str, np.ndarray]) -> np.ndarray:
    """The device temperature where the run knows it (a ramp's, from the point's own f0), else the chamber's."""
    chamber = points["temperature_c"].astype(float)
    if "device_temperature_c" not in points:
        return chamber
    device = points["device_temperature_c"].astype(float)
    return np.where(np.isfinite(device), device, chamber)


def _bench_sealing_pressures(bench_text: str, source: str) -> dict[str, float | None]:
    """`[duts.NAME] sealing_pressure_pa` of the bench recorded in the run (read by the bench parser)."""
    from labq.bench import parse_bench

    if not bench_text:
        return {}
    spec = parse_bench(bench_text, f"{source}: recorded bench", recorded=True)
    return {name: dut.sealing_pressure_pa for name, dut in spec.duts.items()}


def _truth_by_device(truth: dict[str, np.ndarray], points: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Median of each simulation-truth quantity per device under test (empty for a real bench); both
    tables as numpy columns (`Run.truth_columns`, `Run.point_columns`)."""
    if not len(truth["point_index"]):
        return {}
    device_of = dict(zip(points["index"].tolist(), points["device"].astype(str).tolist(), strict=True))
    out: dict[str, dict[str, list[float]]] = {}
    for i, name, v in zip(
        truth["point_index"].tolist(), truth["quantity"].tolist(), truth["value"].tolist(), strict=True
    ):
        dut = device_of.get(i)
        if dut is not None:
            out.setdefault(dut, {}).setdefault(str(name), []).append(float(v))
    result = {d: {k: float(np.median(v)) for k, v in qs.items()} for d, qs in out.items()}
    for dut, factor in _gauge_factors(truth, points).items():
        result[dut]["gauge_factor"] = factor
    return result


def _gauge_factors(truth: dict[str, np.ndarray], points: dict[str, np.ndarray]) -> dict[str, float]:
    """Per open device: the median over its points of the gauge's reading over the true pressure (the
    gauge's hidden calibration factor k, which the fitted air scale absorbs as 1/k)."""
    true_p = {
        int(i): float(v)
        for i, q, v in zip(truth["point_index"], truth["quantity"], truth["value"], strict=True)
        if q == "pressure_pa"
    }
    ratios: dict[str, list[float]] = {}
    for i, dut, package, read in zip(
        points["index"], points["device"].astype(str), points["package"].astype(str), points["pressure_pa"], strict=True
    ):
        p = true_p.get(int(i), math.nan)
        if package == "open" and read > 0 and p > 0:
            ratios.setdefault(dut, []).append(float(read) / p)
    return {d: float(np.median(r)) for d, r in ratios.items()}

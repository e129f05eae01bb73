"""Round trips: every field of the metadata and of a point comes back as it was written; resume works."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
from store_kill_writer import sample_metadata, sample_point

from labq.errors import DataFileError, InputError
from labq.results import FitResult
from labq.roles import FrequencyResponse, GaugeStatus, Ringdown
from labq.store import SCHEMA_VERSION, PointRecord, RunMetadata, RunWriter, open_run

WRITER = Path(__file__).with_name("store_kill_writer.py")


def assert_same(a, b, where="") -> None:
    """Deep equality that treats NaN as equal to NaN and compares arrays element by element."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), where
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, list | tuple):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), where
    else:
        assert a == b and type(a) is type(b), f"{where}: {a!r} != {b!r}"


def small_point(index: int) -> PointRecord:
    return sample_point(index, fr_points=41, rd_samples=97)


def bare_point(index: int) -> PointRecord:
    """A failed point: no traces, no fits, defaults everywhere."""
    return PointRecord(
        index=index, device="gyro2", mode="sense", status="failed", error="chamber alarm: door", truth={}
    )


def odd_point(index: int) -> PointRecord:
    """Empty frequency response, a ring-down without filter data, a fit with neither flags nor extra."""
    fr = FrequencyResponse(np.zeros(0), np.zeros(0, complex), np.zeros(0), settings={})
    rd = Ringdown(
        np.linspace(0, 1, 5),
        np.ones(5, complex) * (1 - 2j),
        demod_hz=9999.5,
        time_constant_s=None,
        filter_order=None,
        drive_off_time_s=12.0,
        settings={"nested": {"a": [1, 2, {"b": None}]}},
    )
    fit = SimpleNamespace(
        method="phase", f0_hz=1.0, f0_sigma_hz=None, q=2.0, q_sigma=math.inf, chi2_red=math.nan, n=None, flags=["x"]
    )
    return PointRecord(
        index=index,
        device="ω-dut",
        mode="drive",
        package="sealed",
        frequency_response=fr,
        ringdown=rd,
        fits=(fit,),
        gauge_status=GaugeStatus.ERROR,
        status="flagged",
        reasons=("gauge error",),
    )


@pytest.fixture
def written(tmp_path):
    path = tmp_path / "run.h5"
    points = [small_point(0), small_point(1), small_point(2), bare_point(3), odd_point(4), sample_point(5)]
    with RunWriter.create(path, sample_metadata()) as w:
        for p in points:
            w.append(p)
    return path, points


def test_metadata_round_trips_every_field(written):
    path, _ = written
    assert_same(
        open_run(path).metadata,
        RunMetadata(**{**dataclasses.asdict(sample_metadata()), "created_utc": open_run(path).metadata.created_utc}),
    )
    m = open_run(path).metadata
    assert m.created_utc.endswith("Z") and m.schema_version == SCHEMA_VERSION and m.simulation is True and m.seed == 7


def test_every_point_field_round_trips(written):
    path, points = written
    run = open_run(path)
    for p in points:
        got = run.point(p.index)
        want = dataclasses.replace(p, gauge_status=str(p.gauge_status))
        assert_same(got, want, f"point {p.index}")
    assert run.verify() == []


def test_fit_objects_become_plain_records(written):
    run = open_run(written[0])
    (fit,) = run.fits(4)
    assert_same(fit, FitResult("phase", 1.0, math.nan, 2.0, math.inf, math.nan, 0, ("x",), {}))
    assert run.fits(3) == ()


def test_points_table_has_the_show_columns_and_summary_fit(written):
    run = open_run(written[0])
    df = run.points
    assert list(df["index"]) == [0, 1, 2, 3, 4, 5]
    row = df.iloc[0]
    assert row["f0_hz"] == pytest.approx(10_000.01) and row["q"] == pytest.approx(5005.0)  # the first fit
    assert row["device"] == "gyro1" and row["package"] == "sealed" and row["gauge_status"] == "underrange"
    assert math.isnan(df.iloc[3]["q"]) and df.iloc[3]["error"] == "chamber alarm: door"
    assert df.iloc[1]["reasons"] == ("q_sigma above 1 %", "drift")
    assert list(df["has_frequency_response"]) == [True, True, True, False, True, True]
    assert df.iloc[4]["device"] == "ω-dut"


def test_truth_is_stored_apart_and_marked(written):
    path, _ = written
    run = open_run(path)
    assert run.truth(0) == {"f0_hz": 10_000.0, "q": 5000.0, "temperature_c": 20.0, "pressure_pa": 10.0}
    assert run.truth(3) == {} and run.truth(4) is None
    with h5py.File(path, "r") as f:
        assert "simulation truth" in f["simulation_truth"].attrs["description"]
    assert set(run.truth_table["point_index"]) == {0, 1, 2, 5}


def test_resume_skips_nothing_and_appends_after(written):
    path, points = written
    w = RunWriter.resume(path)
    assert w.completed == {p.index for p in points}
    assert_same(w.metadata, open_run(path).metadata)
    with pytest.raises(InputError, match="point 2 is already stored"):
        w.append(small_point(2))
    for i in range(6, 16):  # enough full-size points to grow the trace datasets after resuming
        w.append(sample_point(i))
    w.close()
    run = open_run(path)
    assert sorted(run.completed) == list(range(16))
    assert list(run.sessions["kind"]) == ["create", "resume"]
    assert list(run.sessions["points_at_start"]) == [0, 6]
    for i in (5, 6, 15):
        assert_same(run.point(i).ringdown, sample_point(i).ringdown)
    assert run.verify() == []


def test_create_refuses_an_existing_file(written):
    with pytest.raises(InputError, match="already exists"):
        RunWriter.create(written[0], sample_metadata())


def test_resume_of_a_missing_file_is_a_data_file_error(tmp_path):
    with pytest.raises(DataFileError, match="no such file"):
        RunWriter.resume(tmp_path / "none.h5")


def test_a_second_writer_is_refused_while_one_is_open(written):
    w = RunWriter.resume(written[0])
    try:
        with pytest.raises(DataFileError, match="in use by another writer"):
            RunWriter.resume(written[0])
        assert len(open_run(written[0]).completed) == 6  # a reader still reads while the writer is open
    finally:
        w.close()
    RunWriter.resume(written[0]).close()  # closed: free again


def test_a_writer_in_another_process_locks_the_file(tmp_path):
    path = tmp_path / "live.h5"
    proc = subprocess.Popen([sys.executable, str(WRITER), str(path), "1000"], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "start"
        assert proc.stdout.readline().strip() == "ready"
        proc.stdout.readline()  # one point committed
        with pytest.raises(DataFileError, match="in use by another process"):
            RunWriter.resume(path)
        assert len(open_run(path).completed) >= 1  # while it writes, a reader sees the committed points
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"status": "good"}, "status must be one of"),
        ({"package": "vented"}, "package must be one of"),
        ({"device": "d" * 65}, "device longer than 64 bytes"),
        ({"index": -1}, "whole number >= 0"),
        ({"frequency_response": FrequencyResponse(np.ones(3), np.ones(2), np.ones(3))}, "differ in length"),
        ({"ringdown": Ringdown(np.ones((2, 2)), np.ones((2, 2)), 1.0, None, None, 0.0)}, "one-dimensional"),
    ],
)
def test_bad_points_are_refused_before_anything_is_written(tmp_path, change, message):
    path = tmp_path / "run.h5"
    with RunWriter.create(path, sample_metadata()) as w:
        w.append(small_point(0))
        with pytest.raises(InputError, match=message):
            w.append(dataclasses.replace(small_point(1), **change))
        w.append(small_point(1))  # the writer is still usable, and the refused point left no trace
    assert sorted(open_run(path).completed) == [0, 1] and open_run(path).verify() == []


def test_truth_is_refused_in_a_measurement_run(tmp_path):
    with RunWriter.create(tmp_path / "run.h5", sample_metadata(simulation=False)) as w:
        with pytest.raises(InputError, match="not a simulation"):
            w.append(small_point(0))
        w.append(dataclasses.replace(small_point(0), truth=None))
    run = open_run(tmp_path / "run.h5")
    assert run.truth(0) is None and len(run.truth_table) == 0 and run.metadata.simulation is False


def test_instruments_with_only_an_identity_or_only_settings(tmp_path):
    meta = RunMetadata(protocol_name="p", instrument_identities={"a": "A,1"}, instrument_settings={"b": {"x": 1}})
    RunWriter.create(tmp_path / "r.h5", meta).close()
    assert_same(open_run(tmp_path / "r.h5").metadata, meta)


def test_empty_run_and_minimal_metadata(tmp_path):
    path = tmp_path / "empty.h5"
    RunWriter.create(path, RunMetadata(protocol_name="p")).close()
    run = open_run(path)
    assert len(run.points) == 0 and run.metadata.seed is None and run.metadata.device_texts == {}
    assert list(run.points.columns)[:3] == ["index", "device", "mode"]

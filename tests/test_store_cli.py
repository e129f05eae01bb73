"""`labq show` and `labq export`, in process; the Touchstone files are read back with scikit-rf."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
import skrf
from store_kill_writer import sample_metadata, sample_point

from labq.store import RunWriter

SHOW_KEYS = [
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
]


@pytest.fixture
def run_file(tmp_path):
    path = tmp_path / "run.h5"
    with RunWriter.create(path, sample_metadata(n_plan=5)) as w:
        for i in range(3):
            w.append(sample_point(i, fr_points=201, rd_samples=500))
    return path


def test_show_json_has_exactly_the_documented_shape(run_file, run_cli):
    code, out, err = run_cli("show", run_file, "--json")
    assert code == 0, err
    doc = json.loads(out, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert set(doc) == {"run", "points"}
    assert doc["run"]["protocol_name"] == "t-sweep" and doc["run"]["simulation"] is True
    assert doc["run"]["points_planned"] == 5 and doc["run"]["points_stored"] == 3
    assert [list(p) for p in doc["points"]] == [SHOW_KEYS] * 3
    p0 = doc["points"][0]
    assert p0["index"] == 0 and p0["device"] == "gyro1" and p0["package"] == "sealed" and p0["status"] == "ok"
    assert p0["f0_hz"] == pytest.approx(10_000.01) and p0["q"] == pytest.approx(5005.0)
    assert [p["status"] for p in doc["points"]] == ["ok", "flagged", "failed"]


def test_show_json_writes_nan_as_null(tmp_path, run_cli):
    path = tmp_path / "bare.h5"
    from labq.store import PointRecord

    with RunWriter.create(path, sample_metadata()) as w:
        w.append(PointRecord(index=0, device="gyro1", mode="drive", status="failed", error="no lock"))
    code, out, _ = run_cli("show", path, "--json")
    assert code == 0
    point = json.loads(out)["points"][0]
    assert point["f0_hz"] is None and point["temperature_c"] is None and point["method"] == ""


def test_show_text_summarises_the_run(run_file, run_cli):
    code, out, _ = run_cli("show", run_file)
    assert code == 0
    assert "protocol t-sweep" in out and "3 stored of 5 planned (1 ok, 1 flagged, 1 failed)" in out
    assert "lockin: Stanford_Research_Systems,SR830" in out
    assert len([line for line in out.splitlines() if line.strip().startswith(("0 ", "1 ", "2 "))]) == 3


def test_export_csv_writes_the_tables_and_every_trace(run_file, tmp_path, run_cli):
    out_dir = tmp_path / "csv"
    code, _, err = run_cli("export", run_file, "--csv", out_dir)
    assert code == 0, err
    points = pd.read_csv(out_dir / "points.csv")
    assert list(points["index"]) == [0, 1, 2] and points.loc[1, "reasons"] == "q_sigma above 1 %; drift"
    fits = pd.read_csv(out_dir / "fits.csv")
    assert len(fits) == 6 and json.loads(fits.loc[0, "extra"]) == {"background": [1e-7, -2e-8]}
    truth = pd.read_csv(out_dir / "simulation_truth.csv")
    assert truth.query("point_index == 2 and quantity == 'q'")["value"].item() == 5020.0
    want = sample_point(1, fr_points=201, rd_samples=500)
    fr = pd.read_csv(out_dir / "traces" / "point_00001_frequency_response.csv")
    np.testing.assert_array_equal(fr["frequency_hz"], want.frequency_response.frequency_hz)  # %.17g: exact
    np.testing.assert_array_equal(fr["response_re"] + 1j * fr["response_im"], want.frequency_response.response)
    rd = pd.read_csv(out_dir / "traces" / "point_00001_ringdown.csv")
    np.testing.assert_array_equal(rd["envelope_re"] + 1j * rd["envelope_im"], want.ringdown.envelope)
    meta = json.loads((out_dir / "run.json").read_text())
    assert meta["metadata"]["device_texts"]["gyro2"].endswith("# Ω\n")
    assert meta["traces"]["1"]["ringdown"]["filter_order"] == 4


def test_export_touchstone_is_read_by_scikit_rf(run_file, tmp_path, run_cli):
    out_dir = tmp_path / "ts"
    code, _, err = run_cli("export", run_file, "--touchstone", out_dir)
    assert code == 0, err
    files = sorted(out_dir.glob("*.s1p"))
    assert [f.name for f in files] == [f"point_0000{i}_gyro{1 + i % 2}_drive.s1p" for i in range(3)]
    net = skrf.Network(str(files[2]))
    want = sample_point(2, fr_points=201, rd_samples=500).frequency_response
    np.testing.assert_allclose(net.f, want.frequency_hz, rtol=1e-15)
    np.testing.assert_array_equal(net.s[:, 0, 0], want.response)


def test_export_needs_a_target(run_file, run_cli):
    code, out, err = run_cli("export", run_file)
    assert code == 2 and out == "" and "--csv" in err and err.count("\n") == 1


def test_export_into_a_path_that_is_a_file_is_one_line(run_file, tmp_path, run_cli):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = run_cli("export", run_file, "--csv", blocker / "sub")
    assert code == 2 and "cannot create the directory" in err and err.count("\n") == 1


def test_plain_h5py_and_pandas_read_a_run_as_docs_dataset_md_says(run_file):
    # The recipe of docs/dataset.md, without labq.
    import h5py

    with h5py.File(run_file, "r") as f:
        n = int(f["committed"][0])
        points = pd.DataFrame(f["points"][:n])
        for col in points.columns:
            if points[col].dtype == object:
                points[col] = points[col].str.decode("utf-8")
        row = points.iloc[2]
        a, k = row["rd_offset"], row["rd_length"]
        envelope = f["traces/ringdown/envelope"][a : a + k]
        doc = json.loads(bytes(f["text"][row["text_offset"] : row["text_offset"] + row["text_length"]]))
        protocol = f["run/protocol_text"][()].decode()
        plan = json.loads(f["run/plan"][()])
    assert list(points["index"]) == [0, 1, 2] and points.loc[0, "device"] == "gyro1"
    np.testing.assert_array_equal(envelope, sample_point(2, fr_points=201, rd_samples=500).ringdown.envelope)
    assert doc["error"] == "E5061B: timeout" and protocol.startswith("[protocol]") and len(plan) == 5
    assert math.isnan(points.loc[0, "device_temperature_c"])

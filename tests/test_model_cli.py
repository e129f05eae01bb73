"""`labq model budget` and `labq model curve`, in process."""

from __future__ import annotations

import csv
import itertools
import json

import pytest

from labq.resources import locate

DEVICE = "data/devices/mcvg_2018.toml"


def test_budget_json_has_the_issues_shape(run_cli):
    code, out, err = run_cli("model", "budget", "--device", DEVICE, "--temperature", 20, "--pressure", 10, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert set(doc) == {"temperature_c", "pressure_pa", "package", "q", "share_percent", "dominant", "air_surfaces"}
    assert set(doc["q"]) == {"thermoelastic", "anchor", "surface", "akhiezer", "air", "total"}
    assert set(doc["share_percent"]) == {"thermoelastic", "anchor", "surface", "akhiezer", "air"}
    assert doc["temperature_c"] == 20.0 and doc["pressure_pa"] == 10.0 and doc["package"] == "open"
    assert doc["q"]["surface"] is None and doc["share_percent"]["surface"] is None
    assert doc["q"]["total"] == pytest.approx(42405, rel=0.01)
    assert doc["share_percent"]["air"] == pytest.approx(75.26, abs=0.1)
    assert doc["dominant"] == "air"


def test_budget_table_is_the_readme_main_job(run_cli):
    code, out, _ = run_cli("model", "budget", "--device", DEVICE, "--temperature", 20, "--pressure", 10)
    assert code == 0
    assert "75.26 %" in out and "17.60 %" in out and "7.14 %" in out and "dominant: air" in out
    assert "surface" in out and "off" in out


def test_budget_sealed_at_minus_40(run_cli):
    code, out, _ = run_cli(
        "model", "budget", "--device", DEVICE, "--temperature", -40, "--pressure", 10, "--package", "sealed", "--json"
    )
    assert code == 0
    assert json.loads(out)["q"]["total"] == pytest.approx(52978, rel=0.03)


def test_curve_over_temperature_writes_csv_and_plot(run_cli, tmp_path):
    csv_path, png = tmp_path / "t.csv", tmp_path / "t.png"
    code, out, err = run_cli(
        "model",
        "curve",
        "--device",
        DEVICE,
        "--temperature",
        "-40:60:5",
        "--pressure",
        10,
        "--package",
        "sealed",
        "--csv",
        csv_path,
        "--plot",
        png,
    )
    assert code == 0, err
    rows = list(csv.DictReader(csv_path.open()))
    assert len(rows) == 21
    assert float(rows[0]["temperature_c"]) == -40 and float(rows[-1]["temperature_c"]) == 60
    assert rows[0]["q_surface"] == ""
    assert float(rows[0]["q_total"]) == pytest.approx(52978, rel=0.03)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "thermoelastic" in out and len(out.strip().splitlines()) == 2 + 21


def test_curve_over_a_log_pressure_range(run_cli, tmp_path):
    csv_path = tmp_path / "p.csv"
    code, _, err = run_cli(
        "model", "curve", "--device", DEVICE, "--pressure", "0.01:3000:log50", "--temperature", 20, "--csv", csv_path
    )
    assert code == 0, err
    rows = list(csv.DictReader(csv_path.open()))
    assert len(rows) == 50
    assert float(rows[0]["pressure_pa"]) == pytest.approx(0.01) and float(rows[-1]["pressure_pa"]) == 3000
    q_air = [float(r["q_air"]) for r in rows]
    assert all(a > b for a, b in itertools.pairwise(q_air))


def test_curve_over_a_pressure_list(run_cli):
    code, out, _ = run_cli("model", "curve", "--device", DEVICE, "--pressure", "0.017,1,10")
    assert code == 0 and len(out.strip().splitlines()) == 2 + 3


def test_curve_with_a_band_writes_its_edges_and_plot(run_cli, tmp_path):
    csv_path, png = tmp_path / "b.csv", tmp_path / "b.png"
    code, out, err = run_cli(
        "model",
        "curve",
        "--device",
        DEVICE,
        "--pressure",
        "0.01:3000:log20",
        "--band",
        95,
        "--csv",
        csv_path,
        "--plot",
        png,
    )
    assert code == 0, err
    rows = list(csv.DictReader(csv_path.open()))
    assert all(float(r["q_total_low"]) < float(r["q_total"]) < float(r["q_total_high"]) for r in rows)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "band 95 %: 6 input tolerances" in out and "total_low" in out


def test_budget_band_json_and_table(run_cli):
    code, out, _ = run_cli("model", "budget", "--device", DEVICE, "--pressure", 10, "--band", 95, "--json")
    assert code == 0
    band = json.loads(out)["band"]
    assert band["level_percent"] == 95 and band["q_low"] < 42406 < band["q_high"]
    assert "modes.drive.effective_mass_kg ± 3 %" in band["contributions"]
    code, out, _ = run_cli("model", "budget", "--device", DEVICE, "--pressure", 3000, "--band", 68)
    assert code == 0 and "largest inputs: modes.drive.effective_mass_kg" in out and "drive comb gaps: Q_air" in out


def _bad_device(tmp_path):
    text = locate(DEVICE, "device").read_text(encoding="utf-8")
    text = text.replace("density_kg_m3 = 2329.0", "density_kg_m3 = -1.0")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("budget", "--device", "no/such.toml", "--pressure", 10), ["no/such.toml", "no such file"]),
        (("budget", "--device", "BAD", "--pressure", 10), ["bad.toml", "material.density_kg_m3", "> 0"]),
        (("budget", "--device", DEVICE, "--temperature", -300, "--pressure", 10), ["--temperature", "absolute zero"]),
        (("budget", "--device", DEVICE, "--pressure", -5), ["--pressure", "negative"]),
        (("budget", "--device", DEVICE), ["--pressure", "required"]),
        (("budget", "--device", DEVICE, "--pressure", 1, "--package", "vented"), ["--package"]),
        (("budget", "--device", DEVICE, "--pressure", 1, "--mode", "twist"), ["no mode 'twist'"]),
        (("curve", "--device", DEVICE, "--temperature", "-40:60", "--pressure", 10), ["--temperature", "malformed"]),
        (("curve", "--device", DEVICE, "--pressure", "1:10:logx"), ["--pressure", "malformed"]),
        (("curve", "--device", DEVICE, "--pressure", "0:10:log5"), ["--pressure", "> 0"]),
        (("curve", "--device", DEVICE, "--pressure", "-1,2"), ["--pressure", "negative"]),
        (("curve", "--device", DEVICE, "--temperature", "-300:0:100", "--pressure", 1), ["--temperature"]),
        (("curve", "--device", DEVICE, "--temperature", "0:10:5", "--pressure", "1,2"), ["either"]),
        (("curve", "--device", DEVICE, "--pressure", "1,2", "--band", 100), ["--band", "between 0 and 100"]),
        (("budget", "--device", DEVICE, "--pressure", 1, "--band", -5), ["--band"]),
    ],
)
def test_bad_input_is_one_line_and_exit_2(run_cli, tmp_path, args, words):
    args = tuple(_bad_device(tmp_path) if a == "BAD" else a for a in args)
    code, _out, err = run_cli("model", *args)
    assert code == 2
    assert err.strip().count("\n") == 0 and "Traceback" not in err
    for word in words:
        assert word in err

"""Device files: the paper's loads; every bad field is an InputError naming the file and the field."""

from __future__ import annotations

from pathlib import Path

import pytest

from labq.errors import InputError
from labq.model import load_device, parse_device, sealing_pressure_pa
from labq.resources import locate

DEVICE = "data/devices/mcvg_2018.toml"
TEXT = locate(DEVICE, "device").read_text(encoding="utf-8")


def test_the_papers_device_loads():
    dev = load_device(DEVICE)
    assert dev.name == "mcvg_2018" and dev.path == DEVICE
    assert dev.source_text == TEXT
    assert set(dev.modes) >= {"drive", "sense"}
    assert dev.sealing_pressure_pa == 10.0 and dev.sealing_temperature_c == 20.0
    drive = dev.modes["drive"]
    assert drive.name == "drive" and drive.f0_hz == 4000.0 and drive.reference_temperature_c == 20.0
    assert drive.tcf_ppm_per_k == pytest.approx(-31.0)
    assert drive.effective_mass_kg == pytest.approx(1.0111e-6)


def test_a_device_text_parses_as_its_file_does_and_errors_name_the_source():
    from labq.model import budget

    dev, ref = parse_device(TEXT, "run.h5: recorded device file"), load_device(DEVICE)
    assert dev.path == "run.h5: recorded device file" and dev.source_text == TEXT
    assert (dev.name, dev.material, dev.gas, set(dev.modes)) == (ref.name, ref.material, ref.gas, set(ref.modes))
    for mode in dev.modes:
        assert budget(dev, mode, -40.0, 10.0).q == budget(ref, mode, -40.0, 10.0).q
    with pytest.raises(InputError) as info:
        parse_device(TEXT.replace("f0_hz = 4000.0", "f0_hz = -4000.0", 1), "run.h5: recorded device file")
    assert str(info.value).startswith("run.h5: recorded device file: modes.drive.f0_hz")


def test_the_benchs_sealing_pressure_else_the_device_files():
    dev = load_device(DEVICE)
    assert sealing_pressure_pa(dev, 5.0) == 5.0
    assert sealing_pressure_pa(dev, None) == dev.sealing_pressure_pa == 10.0


def _write(tmp_path: Path, text: str) -> str:
    path = tmp_path / "dev.toml"
    path.write_text(text, encoding="utf-8")
    return str(path)


@pytest.mark.parametrize(
    ("old", "new", "field", "problem"),
    [
        ("f0_hz = 4000.0                      # Table 1: resonance frequency f\n", "", "modes.drive.f0_hz", "missing"),
        ("f0_hz = 4000.0                      # Table 1", "f0_hz = -4000.0 #", "modes.drive.f0_hz", "> 0"),
        ("density_kg_m3 = 2329.0", 'density_kg_m3 = "heavy"', "material.density_kg_m3", "number"),
        ("effective_mass_kg = 1.0111e-6\n", "effective_mass_kg = 0\n", "modes.drive.effective_mass_kg", "> 0"),
        ("gap_m = 2e-6  ", "gap_m = -2e-6  ", "modes.drive.gas_surfaces[1].gap_m", "> 0"),
        ("q = [433900.0, 241000.0, 178000.0]", "q = [433900.0, 241000.0]", "modes.drive.thermoelastic.q", "one value"),
        ("q = [433900.0, 241000.0, 178000.0]", "q = [433900.0, 0.0, 1.0]", "modes.drive.thermoelastic.q[1]", "> 0"),
        (
            "temperature_c = [-40.0, 20.0, 60.0]",
            "temperature_c = [-40.0, 60.0, 20.0]",
            "modes.drive.thermoelastic.temperature_c[2]",
            "increasing",
        ),
        ('model = "table"', 'model = "fem"', "modes.drive.thermoelastic.model", "one of"),
        ('mean_free_path = "hard_sphere"', 'mean_free_path = "soft"', "gas.mean_free_path", "one of"),
        ("sealing_temperature_c = 20.0", "sealing_temperature_c = -300.0", "device.sealing_temperature_c", ">="),
        ("grueneisen = 0.51", "grueneisen = 0.51\ngrueneisen_typo = 1", "material.grueneisen_typo", "unknown field"),
        ('tcf_ppm_per_k = "silicon"', 'tcf_ppm_per_k = "quartz"', "modes.drive.tcf_ppm_per_k", "number"),
    ],
)
def test_bad_fields_name_file_and_field(tmp_path, old, new, field, problem):
    assert old in TEXT
    path = _write(tmp_path, TEXT.replace(old, new, 1))
    with pytest.raises(InputError) as info:
        load_device(path)
    err = info.value
    assert err.source == path and err.field == field and problem in err.problem
    assert "\n" not in str(err)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_device(tmp_path / "absent.toml")
    with pytest.raises(InputError, match="not valid TOML"):
        load_device(_write(tmp_path, "[device\nname = 1"))
    with pytest.raises(InputError, match="modes"):
        load_device(_write(tmp_path, TEXT.split("[modes.drive]")[0]))


def test_gas_surfaces_by_motion():
    dev = load_device(DEVICE)
    drive, sense = dev.modes["drive"].gas_surfaces, dev.modes["sense"].gas_surfaces
    assert [s.motion for s in drive] == ["slide", "slide", "open"]
    assert [s.motion for s in sense] == ["slide", "squeeze", "open"]
    plates = sense[1]
    assert (plates.length_m, plates.width_m, plates.gap_m) == (30e-6, 10e-6, 2e-6)
    assert plates.area_m2 == pytest.approx(3e-10)


@pytest.mark.parametrize(
    ("old", "new", "field", "problem"),
    [
        (
            'motion = "squeeze"                  # parallel',
            'motion = "flap" #',
            "modes.sense.gas_surfaces[1].motion",
            "one of",
        ),
        ("width_m = 10e-6\n", "\n", "modes.sense.gas_surfaces[1].width_m", "missing"),
        (
            'motion = "open"                     # no wall above',
            'motion = "open"\ngap_m = 1e-6 #',
            "modes.drive.gas_surfaces[2].gap_m",
            "unknown field",
        ),
        (
            'name = "drive comb gaps"',
            'name = "proof mass + 2 drive frames, bottom faces"',
            "modes.drive.gas_surfaces[1].name",
            "repeats",
        ),
        ('mean_free_path = "hard_sphere" ', "# ", "gas.mean_free_path", "missing"),
    ],
)
def test_bad_gas_surfaces_and_an_unstated_mean_free_path(tmp_path, old, new, field, problem):
    assert old in TEXT
    path = _write(tmp_path, TEXT.replace(old, new, 1))
    with pytest.raises(InputError) as info:
        load_device(path)
    assert info.value.field == field and problem in info.value.problem


def test_silicon_tcf2_follows_the_materials_tce2():
    dev = load_device(DEVICE)
    assert dev.modes["drive"].tcf2_ppb_per_k2 == pytest.approx(dev.material.frequency_tc2_ppb_per_k2())
    assert dev.modes["drive"].tcf2_ppb_per_k2 == pytest.approx(-0.564, abs=1e-3)  # TCE2 = 0: −(TCE + α)²/8 + α·TCE/2
    text = TEXT.replace('tcf_ppm_per_k = "silicon"', 'tcf_ppm_per_k = "silicon"\ntcf2_ppb_per_k2 = -20', 1)
    assert parse_device(text, "d").modes["drive"].tcf2_ppb_per_k2 == -20.0

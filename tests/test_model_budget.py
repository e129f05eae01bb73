"""The loss budget's behaviour: packages, broadcasting, the calibration knobs, bad input (the paper's
figures are in test_model_paper.py)."""

from __future__ import annotations

import numpy as np
import pytest

from labq.errors import InputError
from labq.model import budget, load_device, resonance_frequency_hz

DEVICE = "data/devices/mcvg_2018.toml"


@pytest.fixture(scope="module")
def mcvg():
    return load_device(DEVICE)


def test_sealed_at_the_sealing_temperature_equals_open(mcvg):
    a = budget(mcvg, "drive", 20.0, np.array([0.1, 10.0, 1000.0]), "sealed")
    b = budget(mcvg, "drive", 20.0, np.array([0.1, 10.0, 1000.0]), "open")
    assert a.q["total"] == pytest.approx(b.q["total"])
    assert budget(mcvg, "drive", 20.0, None, "sealed").q["total"] == pytest.approx(b.q["total"][1])


def test_broadcasting_and_scalar_outputs(mcvg):
    b = budget(mcvg, "sense", np.linspace(-40, 60, 5)[:, None], np.geomspace(0.1, 100, 7)[None, :])
    assert b.q["total"].shape == (5, 7) and b.dominant.shape == (5, 7)
    assert b.q["anchor"].shape == (5, 7) and b.temperature_c.shape == (5, 7)
    assert set(np.unique(b.dominant)) <= {"thermoelastic", "anchor", "air"}
    s = budget(mcvg, "drive", 20.0, 10.0)
    assert isinstance(s.q["total"], float) and isinstance(s.dominant, str)


def test_air_scale_and_extra_loss(mcvg):
    base = budget(mcvg, "drive", 20.0, 10.0)
    scaled = budget(mcvg, "drive", 20.0, 10.0, air_scale=2.0)
    assert scaled.q["air"] == pytest.approx(base.q["air"] / 2)
    extra = budget(mcvg, "drive", 20.0, 10.0, extra_inverse_q=1 / 217500)
    assert 1 / extra.q["total"] == pytest.approx(1 / base.q["total"] + 1 / 217500)
    assert extra.share_percent["extra"] == pytest.approx(100 * extra.q["total"] / 217500)
    assert "extra" not in base.share_percent


def test_vacuum_removes_gas_damping(mcvg):
    b = budget(mcvg, "drive", 20.0, 0.0)
    assert b.q["air"] == np.inf and b.share_percent["air"] == 0.0
    assert b.q["total"] == pytest.approx(1 / (1 / 241000 + 1 / 593700 + 1 / b.q["akhiezer"]))


def test_resonance_frequency_follows_silicon_tcf(mcvg):
    f = resonance_frequency_hz(mcvg, "drive", np.array([20.0, 21.0, -40.0]))
    assert f[0] == pytest.approx(4000.0)
    assert f[1] - f[0] == pytest.approx(-0.124, rel=0.01)  # docs/model.md#silicon-properties: -124 mHz/K at 4 kHz
    assert isinstance(resonance_frequency_hz(mcvg, "drive", 20.0), float)


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"temperature_c": -300.0, "pressure_pa": 10.0}, "absolute zero"),
        ({"temperature_c": 20.0, "pressure_pa": -1.0}, ">= 0"),
        ({"temperature_c": np.nan, "pressure_pa": 1.0}, "finite"),
        ({"temperature_c": 20.0, "pressure_pa": 1.0, "package": "vented"}, "open, sealed"),
        ({"temperature_c": 20.0, "pressure_pa": None}, "open package"),
    ],
)
def test_bad_conditions_raise_input_error(mcvg, kwargs, word):
    with pytest.raises(InputError, match=word):
        budget(mcvg, "drive", **kwargs)


def test_unknown_mode(mcvg):
    with pytest.raises(InputError, match="no mode 'twist'"):
        budget(mcvg, "twist", 20.0, 10.0)


def test_analytical_options_on_the_paper_device(mcvg, tmp_path):
    # Zener flexures with temperature-dependent silicon, Hao anchor, kinetic λ, surface loss on.
    text = mcvg.source_text.replace(
        'model = "table"\ntemperature_c = [-40.0, 20.0, 60.0]\nq = [433900.0, 241000.0, 178000.0]',
        'model = "zener"\nflexures = [{ width_m = 12e-6, energy_fraction = 0.6 },'
        " { width_m = 8e-6, energy_fraction = 0.4 }]",
        1,
    )
    text = text.split("\n[tolerances]")[0]  # they name the table inputs replaced here
    text = text.replace("temperature_dependent = false", "temperature_dependent = true")
    text = text.replace('mean_free_path = "hard_sphere"', 'mean_free_path = "kinetic"')
    text = text.replace('model = "constant"\nq = 593700.0', 'model = "hao"\nlength_m = 440e-6\nwidth_m = 12e-6', 1)
    text = text.replace(
        "enabled = false                     # §2.1.3",
        "enabled = true\nwidth_m = 12e-6\nthickness_m = 20e-6\nloss_parameter_m = 0.5e-12\n#",
        1,
    )
    path = tmp_path / "variant.toml"
    path.write_text(text)
    dev = load_device(path)
    b = budget(dev, "drive", np.array([-40.0, 20.0, 60.0]), 1.0)
    assert b.q["surface"] == pytest.approx(np.full(3, 3.333e6), rel=1e-3)
    assert b.q["anchor"] == pytest.approx(np.full(3, 1.0258e5), rel=1e-3)
    q1 = 1.0586e6  # 12 µm beam at 20 °C (Table 1 values hold at the reference temperature)
    q2 = q1 * (12 / 8) ** 2
    assert b.q["thermoelastic"][1] == pytest.approx(1 / (0.6 / q1 + 0.4 / q2), rel=3e-3)
    assert np.all(np.diff(b.q["thermoelastic"]) < 0)  # TED grows with T (α², T, 1/K all rise)
    # the kinetic λ is shorter, so more gas damping than with the hard-sphere one
    assert b.q["air"][1] < budget(mcvg, "drive", 20.0, 1.0).q["air"]


def test_f0_memo_gives_the_fresh_value_per_device_object(mcvg):
    import dataclasses

    from labq.model import Mode

    fresh = float(resonance_frequency_hz(mcvg, "drive", np.array(33.25)))  # arrays are never memoised
    assert resonance_frequency_hz(mcvg, "drive", 33.25) == fresh
    assert resonance_frequency_hz(mcvg, "drive", 33.25) == fresh  # from the memo
    shifted = dataclasses.replace(mcvg.modes["drive"], f0_hz=2 * mcvg.modes["drive"].f0_hz)
    assert isinstance(shifted, Mode)
    other = dataclasses.replace(mcvg, modes={**mcvg.modes, "drive": shifted})
    assert resonance_frequency_hz(other, "drive", 33.25) == pytest.approx(2 * fresh, rel=1e-12)
    assert resonance_frequency_hz(mcvg, shifted, 33.25) == pytest.approx(2 * fresh, rel=1e-12)

"""Model-form deviations of the simulated world: off is today's truth, each one changes the truth as
docs/simulation_deviations.md states, the bench file switches them, and a short measured run is named."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from labq.sim_instruments.world.deviations import BOLTZMANN_EV, FormDeviations, ModelForm
from labq.sim_instruments.world.lab import Lab
from labq.sim_instruments.world.vacuum import sealed_gas_pressure_pa

from labq.clock import VirtualClock
from labq.config import Fields, parse_toml
from labq.errors import InputError
from labq.model import budget, resonance_frequency_hz
from labq.model.device import device_from_data

DEVICE = "data/devices/mcvg_2018.toml"
TEMPS_C = (-40.0, 20.0, 60.0)
PRESSURES_PA = (0.05, 1.0, 10.0, 100.0, 3000.0)


def _lab(model_form=None, hidden=None, package="open", seed=3):
    spec = {"probe": "lockin1", "package": package}
    if hidden is not None:
        spec["hidden"] = hidden
    return Lab.for_tests(VirtualClock(), seed=seed, duts={"g": spec}, model_form=model_form)


def _today_q(dut, t, p):
    """The truth as it was before model-form deviations: the model with the hidden x and s."""
    pressure, package = (dut.sealing_pressure_pa, "sealed") if dut.package == "sealed" else (p, "open")
    return float(
        budget(
            dut.device,
            "drive",
            t,
            pressure,
            package,
            extra_inverse_q=dut.hidden.extra_inverse_q["drive"],
            air_scale=dut.hidden.air_scale,
        ).q["total"]
    )


@pytest.mark.parametrize("package", ["open", "sealed"])
def test_all_off_is_todays_truth(package):
    off, default = _lab({}, package=package), _lab(None, package=package)
    for lab in (off, default):
        lab.probe("lockin1").set_drive(4000.0, 1.0)
    a, b = off.duts["g"], default.duts["g"]
    assert not a.form.active and a.hidden == b.hidden
    for t in TEMPS_C:
        for p in PRESSURES_PA:
            assert a.true_q("drive", t, p) == _today_q(a, t, p) == b.true_q("drive", t, p)
        f0 = float(resonance_frequency_hz(a.device, "drive", t)) * (1 + 1e-6 * a.hidden.f0_offset_ppm["drive"])
        assert a.true_f0_hz("drive", t) == f0
    assert a.gas_pressure_pa(5.0, -40.0) == b.gas_pressure_pa(5.0, -40.0)
    assert "model_form" not in off.truth()["duts"]["g"]


def test_switching_a_deviation_on_leaves_the_other_hidden_draws_alone():
    off = _lab({}).duts["g"]
    for form in ({"duffing": True}, {"gas_density": True, "squeeze_film": True}):
        on = _lab(form).duts["g"]
        assert on.hidden == off.hidden and on.form.active


def test_magnitudes_are_seeded_per_device_within_the_spread():
    form = {"temperature_loss": "linear", "spread": 0.5}
    duts = {n: {"probe": None} for n in ("a", "b")}
    lab1 = Lab.for_tests(VirtualClock(), seed=5, duts=duts, model_form=form)
    lab2 = Lab.for_tests(VirtualClock(), seed=5, duts=duts, model_form=form)
    x = [lab1.duts[n].form.temperature_loss_inverse_q for n in ("a", "b")]
    assert x == [lab2.duts[n].form.temperature_loss_inverse_q for n in ("a", "b")]
    assert x[0] != x[1]
    assert all(0.5 * 1.5e-6 <= v <= 1.5 * 1.5e-6 for v in x)
    assert lab1.duts["a"].form.temperature_loss_form == "linear"


@pytest.mark.parametrize("form", ["activated", "linear"])
def test_temperature_loss_adds_its_stated_inverse_q(form):
    a = 2e-6
    dut = _lab({"temperature_loss": form}, hidden={"temperature_loss_inverse_q": a}).duts["g"]
    for t in TEMPS_C:
        added = 1 / dut.true_q("drive", t, 0.05) - 1 / _today_q(dut, t, 0.05)
        if form == "activated":
            want = a * math.exp(-0.15 / BOLTZMANN_EV * (1 / (t + 273.15) - 1 / 293.15))
        else:
            want = a * (1 + 0.015 * (t - 20.0))
        assert added == pytest.approx(want, rel=1e-6)
    assert 1 / dut.true_q("drive", 60.0, 0.05) - 1 / _today_q(dut, 60.0, 0.05) > 1.5 * a  # rises with T


def _with_surfaces(device, change):
    data = copy.deepcopy(device.data)
    data.pop("tolerances")
    for mode in data["modes"].values():
        change(mode["gas_surfaces"])
    return device_from_data(data, "test", "")


def _q(device, dut, t, p):
    return float(
        budget(
            device,
            "drive",
            t,
            p,
            "open",
            extra_inverse_q=dut.hidden.extra_inverse_q["drive"],
            air_scale=dut.hidden.air_scale,
        ).q["total"]
    )


def test_squeeze_film_is_the_films_model_of_the_added_plates():
    dut = _lab({"squeeze_film": True}, hidden={"squeeze_film_plates": 300}).duts["g"]
    plates = {"name": "p", "motion": "squeeze", "length_m": 100e-6, "width_m": 20e-6, "gap_m": 2e-6, "count": 300}
    truth = _with_surfaces(dut.device, lambda s: s.append(plates))
    ratio = []
    for p in PRESSURES_PA:
        assert dut.true_q("drive", 20.0, p) == pytest.approx(_q(truth, dut, 20.0, p), rel=1e-12)
        ratio.append(dut.true_q("drive", 20.0, p) / _today_q(dut, 20.0, p))
    assert ratio[-1] < ratio[2] < 1.0  # more damping, and more so in the continuum: a shape, not a scale


def test_gas_shape_stokes_adds_an_open_face_and_transition_moves_the_knee():
    stokes = _lab({"gas_shape": "stokes"}, hidden={"gas_shape_stokes_area_m2": 22.4e-6}).duts["g"]
    face = {"name": "f", "motion": "open", "area_m2": 22.4e-6}
    truth = _with_surfaces(stokes.device, lambda s: s.append(face))
    assert stokes.true_q("drive", 20.0, 100.0) == pytest.approx(_q(truth, stokes, 20.0, 100.0), rel=1e-12)
    wide = _lab({"gas_shape": "transition"}, hidden={"gas_shape_gap_factor": 1.6}).duts["g"]
    low, high = (wide.true_q("drive", 20.0, p) / _today_q(wide, 20.0, p) for p in (0.05, 3000.0))
    assert low == pytest.approx(1.0, abs=1e-3)  # free-molecular: a gap does not matter
    assert high > 1.1  # continuum: c = μA/D, the gaps 1.6× wider


def test_duffing_and_nonlinear_damping_follow_the_steady_state_amplitude():
    eta, kappa = 1e-6, 2.0
    hidden = {"nonlinear_inverse_q_per_um2": eta, "duffing_ppm_per_um2": kappa}
    lab = _lab({"duffing": True}, hidden=hidden, package="sealed")  # Q ≈ 4e4 whatever the chamber's pressure
    dut, probe = lab.duts["g"], lab.probe("lockin1")
    t = dut._f0_at  # the device temperature of the last f0 evaluation (Q's is on a coarser grid)
    t_q = dut._at[0]
    q_lin = _today_q(dut, t_q, 0.0)
    m = dut.device.modes["drive"]
    w0 = 2 * math.pi * float(resonance_frequency_hz(dut.device, "drive", t_q))
    qs, f0s = [], []
    for drive in (0.25, 1.0):
        probe.set_drive(4000.0, drive)
        t, t_q = dut._f0_at, dut._at[0]  # (setting the drive may bring the world, and its temperature, to now)
        q_lin = _today_q(dut, t_q, 0.0)
        w0 = 2 * math.pi * float(resonance_frequency_hz(dut.device, "drive", t_q))
        q, f0 = dut.modes["drive"].q, dut.modes["drive"].f0_hz
        a_um = dut._amplitude_um["drive"]
        force = dut.drive_force_n_per_v * math.sqrt(2) * drive  # coupling 1 on the drive mode
        assert a_um == pytest.approx(1e6 * force * q / (m.effective_mass_kg * w0**2), rel=1e-9)  # self-consistent
        assert 1 / q == pytest.approx(1 / q_lin + eta * a_um**2, rel=1e-9)
        f0_lin = float(resonance_frequency_hz(dut.device, "drive", t)) * (1 + 1e-6 * dut.hidden.f0_offset_ppm["drive"])
        assert f0 == pytest.approx(f0_lin * (1 + 1e-6 * kappa * a_um**2), rel=1e-12)
        qs.append(q)
        f0s.append(f0)
    assert 0.1 < a_um < 10.0  # µm at 1 V: the effect is percent-level, as stated
    assert qs[1] < qs[0] < q_lin and f0s[1] > f0s[0]
    for cut in (0.004, 0.0):  # a ring-down's record (an SR830 cuts to 4 mV) keeps the excitation's Q
        probe.set_drive(4000.0, cut)
        assert dut.modes["drive"].q == qs[1]
    probe.set_drive(4000.0, 0.25)
    assert dut.modes["drive"].q == pytest.approx(qs[0], rel=1e-3)  # (the device temperature moved a little)


def test_sealed_gas_density_changes_with_temperature():
    alpha = 4e-3
    dut = _lab({"gas_density": True}, hidden={"gas_density_per_k": alpha}, package="sealed").duts["g"]
    seal_c = dut.device.sealing_temperature_c
    assert dut.true_q("drive", seal_c, 0.0) == pytest.approx(_today_q(dut, seal_c, 0.0), rel=1e-12)
    for t in (-40.0, 60.0):
        p_seal = dut.sealing_pressure_pa * (1 + alpha * (t - seal_c))
        assert dut.gas_pressure_pa(0.0, t) == pytest.approx(sealed_gas_pressure_pa(p_seal, seal_c, t))
        want = budget(
            dut.device,
            "drive",
            t,
            p_seal,
            "sealed",
            extra_inverse_q=dut.hidden.extra_inverse_q["drive"],
            air_scale=dut.hidden.air_scale,
        ).q["total"]
        assert dut.true_q("drive", t, 0.0) == pytest.approx(float(want), rel=1e-12)
    assert dut.true_q("drive", 60.0, 0.0) < _today_q(dut, 60.0, 0.0)  # outgassing: more gas when hot
    open_ = _lab({"gas_density": True}, hidden={"gas_density_per_k": alpha}).duts["g"]
    assert open_.true_q("drive", 60.0, 10.0) == _today_q(open_, 60.0, 10.0)  # an open device has the chamber's gas


BENCH = """
[simulation]
seed = 4
[simulation.model_form]
{form}
[duts.g]
device = "data/devices/mcvg_2018.toml"
{hidden}
"""


def _from_bench(form="", hidden=""):
    text = BENCH.format(form=form, hidden=hidden)
    return Lab.from_config(Fields(parse_toml(text, "b.toml"), "b.toml"), VirtualClock())


def test_bench_file_switches_and_overrides():
    lab = _from_bench('gas_shape = "transition"\ngas_shape_gap_factor = 2.0\nspread = 0.0')
    assert lab.duts["g"].form.gas_shape_gap_factor == 2.0
    lab = _from_bench("duffing = true", "[duts.g.hidden]\nduffing_ppm_per_um2 = -3.0\nnonlinear_inverse_q_per_um2 = 0")
    assert lab.duts["g"].form.duffing_ppm_per_um2 == -3.0 and lab.duts["g"].form.nonlinear_inverse_q_per_um2 == 0
    lab = _from_bench("", "[duts.g.hidden]\ngas_density_per_k = 1e-3")  # a device of its own, the bench all off
    assert lab.duts["g"].form.gas_density_per_k == 1e-3


@pytest.mark.parametrize(
    ("form", "hidden", "field"),
    [
        ("duffin = true", "", "model_form.duffin"),
        ('gas_shape = "wavy"', "", "model_form.gas_shape"),
        ("squeeze_film = 1", "", "model_form.squeeze_film"),
        ("spread = 2.0", "", "model_form.spread"),
        ("", "[duts.g.hidden]\nsqueeze_film_plates = -5", "hidden.squeeze_film_plates"),
        ("", "[duts.g.hidden]\ngas_shape_gap_factor = 0", "hidden.gas_shape_gap_factor"),
        ("temperature_loss_inverse_q = 1e308", "", "model_form.temperature_loss_inverse_q"),
        ("gas_density_per_k = -1e308", "", "model_form.gas_density_per_k"),
        ("", "[duts.g.hidden]\nnonlinear_inverse_q_per_um2 = 1e308", "hidden.nonlinear_inverse_q_per_um2"),
    ],
)
def test_bad_model_form_fields_are_named(form, hidden, field):
    with pytest.raises(InputError) as err:
        _from_bench(form, hidden)
    assert field in str(err.value)


def test_model_form_defaults_are_all_off():
    assert not FormDeviations.draw(ModelForm(), np.random.default_rng(0)).active


SHORT_BENCH = """
[bench]
name = "world-deviations test"
clock = "virtual"
seed = 11
[simulation]
seed = 11
[simulation.chamber]
initial_c = 20.0
[instruments.chamber]
driver = "watlow_f4"
port = "labqsim://chamber"
[instruments.gauge]
driver = "tpg36x"
port = "labqsim://gauge"
channel = [1, 2]
[instruments.valve]
driver = "leak_valve"
resource = "TCPIP0::leakvalve.sim::5025::SOCKET"
visa_library = "@labq"
[instruments.lockin1]
driver = "sr830"
resource = "GPIB0::8::INSTR"
visa_library = "@labq"
[instruments.lockin2]
driver = "sr830"
resource = "GPIB0::9::INSTR"
visa_library = "@labq"
[duts.nonlinear]
device = "data/devices/mcvg_2018.toml"
probe = "lockin1"
package = "open"
[duts.nonlinear.hidden]
nonlinear_inverse_q_per_um2 = 1e-6
duffing_ppm_per_um2 = 2.0
[duts.linear]
device = "data/devices/mcvg_2018.toml"
probe = "lockin2"
package = "open"
"""
SHORT_PROTOCOL = """
[protocol]
name = "short_pressure_two_drives"
duts = ["nonlinear", "linear"]
package = "open"
[setpoints]
temperature_c = [20.0]
pressure_pa = [0.05, 1.0, 10.0, 100.0, 1000.0]
[measure]
drive_v = [0.25, 1.0]
[limits]
pressure_pa = [0.01, 5000.0]
"""


@pytest.mark.slow
def test_a_short_measured_run_names_amplitude_dependence_on_the_nonlinear_device_only(tmp_path):
    """Two open DUTs on one bench, one with Duffing stiffness and nonlinear damping: a pressure sweep at two
    drive levels, the report's findings from the run file."""
    from labq.protocol import parse_protocol
    from labq.report.scoring import findings_of, named_kinds
    from labq.runner.session import execute, prepare

    bench = tmp_path / "bench.toml"
    bench.write_text(SHORT_BENCH, encoding="utf-8")
    run = tmp_path / "run.h5"
    summary = execute(prepare(parse_protocol(SHORT_PROTOCOL, "p.toml"), bench), run, handle_signals=False)
    assert not summary.stopped
    findings = findings_of([run])
    assert "amplitude_dependence" in named_kinds(findings, device="nonlinear")
    assert named_kinds(findings, device="linear") <= {"extra_loss", "gas_scale"}

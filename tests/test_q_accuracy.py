"""Measured Q against the simulated lab's hidden truth: no bias that the stated σ does not cover.

Two systematics were found this way (docs/measurement.md#stepped-sweep, docs/simulation.md):
the world stepped Q on a grid of model nodes (0.1 K, 1e-3 in ln P) while its truth was the exact Q, up
to ±3e-4 apart; and a stepped sweep waited max(5τ, 15 T) per step, which leaves 1e-3..1e-2 of each
step in the reading near the ring-down threshold and reads Q 4e-4..2e-3 low.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from labq.sim_instruments.world import Lab

from labq.bench import open_bench
from labq.protocol import Measure
from labq.runner.measurement import Estimate, measure_point, step_residual, sweep_timing


@pytest.mark.parametrize("temperature_c", [-17.33, 19.96, 20.04, 58.71])
def test_the_stepped_q_is_the_true_q_between_model_nodes(temperature_c):
    lab = Lab.for_tests(seed=3, duts={"o": {"package": "open"}, "s": {"package": "sealed"}})
    for name, pressures in (("o", [0.0171, 3.3, 10.02, 17.99, 29.97, 101.3, 2987.0]), ("s", [0.0])):
        dut = lab.duts[name]
        for p in pressures:
            dut.update(temperature_c, p)
            for mode in dut.device.modes:
                assert dut.modes[mode].q == pytest.approx(dut.true_q(mode, temperature_c, p), rel=2e-5)


def test_the_sweep_wait_leaves_less_than_its_residual_of_a_step():
    for q in (400.0, 6e3, 1.6e4, 2.6e4, 5e4):
        estimate = Estimate(4000.0, q)
        wait_s, time_constant_s = sweep_timing(estimate, Measure())
        assert step_residual(wait_s, estimate.tau_s, time_constant_s) <= 3.1e-5
        assert wait_s >= max(5 * estimate.tau_s, 15 * time_constant_s)
    # the old wait, max(5τ, 15 T), left 1.8e-3 of the step at τ = 1.3 s, T = 1 s
    assert step_residual(15.0, 1.3, 1.0) > 1e-3


BENCH = """
[bench]
name = "q accuracy"
clock = "virtual"
seed = 11

[simulation]
seed = 11
[simulation.chamber]
initial_c = 20.0
fluctuation_k = 0.0          # no f0 wander: the bias of the procedure alone

[instruments.chamber]
driver = "watlow_f4"
port = "labqsim://chamber"

[instruments.lockin1]
driver = "sr830"
resource = "GPIB0::8::INSTR"
visa_library = "@labq"

[duts.gyro1]
device = "data/devices/mcvg_2018.toml"
probe = "lockin1"
package = "sealed"
sealing_pressure_pa = 18.0  # Q ≈ 2.5e4 at 20 °C (τ ≈ 2 s): a sweep just below the ring-down threshold
"""


def test_repeated_stepped_sweeps_read_the_true_q_within_their_standard_error():
    """Six sweeps at Q ≈ 2.5e4 (real SR830 driver, emulator, readout and thermomechanical noise): the
    mean error within 3 standard errors (+2e-5) of the truth. Waiting max(5τ, 15 T) read ≈ 0.2 % low."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.toml"
        path.write_text(BENCH.replace("data/devices", str(Path(__file__).parent.parent / "data" / "devices")))
        bench = open_bench(path)
    try:
        lab, clock, probe = bench.lab, bench.clock, bench.probes["lockin1"]
        bench.chamber.set_setpoint_c(20.0)
        clock.sleep(3 * 3600)
        truth = lab.truth()["duts"]["gyro1"]["modes"]["drive"]
        estimate = Estimate(truth["f0_hz"], truth["q"] * 1.003)
        probe.set_drive_v(1.0)
        errors = []
        for _ in range(6):
            before = lab.truth()["duts"]["gyro1"]["modes"]["drive"]["q"]
            fit = measure_point(probe, "sweep", estimate, Measure(sweep_points=41)).primary
            q_true = 0.5 * (before + lab.truth()["duts"]["gyro1"]["modes"]["drive"]["q"])
            errors.append(fit.q / q_true - 1.0)
        e = np.array(errors)
        standard_error = e.std(ddof=1) / math.sqrt(e.size)
        assert abs(e.mean()) <= 3 * standard_error + 2e-5, (e.mean(), standard_error)
    finally:
        bench.close()


def test_a_settled_pressure_is_steady_not_only_within_tolerance():
    """From 10 Pa to 30 Pa on the simulated lab (the chamber approaches with V/S = 20 s): settled means
    the true pressure is within 2e-4 of where it is going, not 0.2 % short of it as after ±5 % for 60 s
    (which stored a pressure 0.1 % low with every point and biased the gas scale 4–6σ)."""
    from labq.protocol import Settle
    from labq.runner.conditions import settle_pressure
    from labq.runner.control import Control

    bench = open_bench(Path(__file__).parent.parent / "data" / "benches" / "sim.toml")
    try:
        lab, clock = bench.lab, bench.clock
        bench.pressure_controller.set_target_pa(10.0)
        clock.sleep(1800.0)
        flags = settle_pressure(bench.pressure_controller, bench.gauge, 30.0, Settle(), Control(clock))
        assert flags == []
        settled = lab.truth()["pressure_pa"]
        clock.sleep(600.0)
        assert settled == pytest.approx(lab.truth()["pressure_pa"], rel=2e-4)
    finally:
        bench.close()


def test_the_reports_truth_of_the_air_scale_is_what_a_gauge_reading_k_p_lets_the_fit_see():
    """A gauge reading k·P scales the fitted air scale by 1/k: the truth check compares with s/k."""
    from types import SimpleNamespace

    from labq.report.document import truth_check

    truth = {"open1": {"air_scale": 1.04, "extra_inverse_q": 2e-6, "gauge_factor": 1.014}}
    cal = SimpleNamespace(
        device="open1",
        parameters=("extra_inverse_q", "air_scale"),
        extra_inverse_q=2e-6,
        extra_inverse_q_sigma=1e-9,
        air_scale=1.04 / 1.014 + 1e-4,
        air_scale_sigma=5e-4,
    )
    check = truth_check(SimpleNamespace(truth=truth), cal)
    assert check["truth"]["air_scale_seen"] == pytest.approx(1.04 / 1.014)
    assert check["air_scale_z"] == pytest.approx(0.2)  # against the device's own 1.04 it would be −28σ

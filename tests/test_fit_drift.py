"""Drift-aware sweeps: a stepped sweep read up and down, f0 fitted linear in time with the resonance.

A one-way sweep cannot tell a drifting f0 from a wider (or narrower) line: 0.5 Γ of drift over a ±3 Γ
sweep biases Q by ≈ −8 % with χ²_red = 1 and no flag. Read as two interleaved passes (up, then down) the
drift is fitted and Q corrected, and `drift_bias` says the device was not settled.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from labq.bench import open_bench
from labq.fit import fit_lorentzian
from labq.fit import synthetic as syn
from labq.protocol import Measure
from labq.runner.measurement import Estimate, measure_point, paired_sweep

DRIFT = dict(q=1e5, snr=300, points=31, span_linewidths=3.0, drift_linewidths=0.5, trials=100)


def _fits(order: str, seed: int, **kwargs):
    f, t, z, truth = syn.drifting_sweep(**{**DRIFT, **kwargs}, order=order, rng=np.random.default_rng(seed))
    return [fit_lorentzian(f, row, time_s=t) for row in z], truth


def test_a_one_way_sweep_hides_the_drift_in_the_width():
    # The failure the up/down pair exists for: biased by many σ, χ²_red ≈ 1, no flag.
    fits, truth = _fits("up", 1)
    q = np.array([r.q for r in fits])
    assert np.median(q) / truth.q - 1 < -0.05
    assert np.median([r.chi2_red for r in fits]) == pytest.approx(1.0, abs=0.2)
    assert not any("drift_bias" in r.flags for r in fits)
    assert "drift_hz_per_s" not in fits[0].extra  # time order = frequency order: not identifiable


def test_an_up_down_sweep_corrects_a_drift_of_half_a_linewidth_and_flags_it():
    fits, truth = _fits("updown", 2)
    q = np.array([r.q for r in fits])
    sigma = np.array([r.q_sigma for r in fits])
    assert abs(np.median(q) / truth.q - 1) < np.median(sigma) / truth.q / 3
    assert 0.58 <= np.mean(np.abs(q - truth.q) <= sigma) <= 0.78  # 68 % ± 2 binomial σ at 100 trials
    assert all("drift_bias" in r.flags for r in fits)
    rate = truth.linewidth_hz * DRIFT["drift_linewidths"] / (DRIFT["points"] - 1)
    assert np.median([r.extra["drift_hz_per_s"] for r in fits]) == pytest.approx(rate, rel=0.05)
    assert np.median([r.chi2_red for r in fits]) == pytest.approx(1.0, abs=0.2)


def test_no_drift_no_flag_and_no_bias():
    fits, truth = _fits("updown", 3, drift_linewidths=0.0)
    q = np.array([r.q for r in fits])
    assert abs(np.median(q) / truth.q - 1) < 0.003
    assert sum("drift_bias" in r.flags for r in fits) <= 3  # a 3σ test: ~0.3 % false alarms
    assert all(r.flags == () or r.flags == ("drift_bias",) for r in fits)


def test_the_pair_reads_every_grid_point_once_even_down_odd_up():
    class Probe:
        def __init__(self):
            self.calls = []

        def frequency_response(self, start_hz, stop_hz, points, *, settle_s, integration_s):
            from labq.roles import FrequencyResponse

            self.calls.append((start_hz, stop_hz, points))
            f = np.linspace(start_hz, stop_hz, points)
            return FrequencyResponse(f, np.ones(points, complex), np.arange(points, dtype=float), {})

    probe = Probe()
    trace = paired_sweep(probe, 100.0, 130.0, 31, settle_s=1.0, integration_s=0.1)
    assert np.allclose(np.sort(trace.frequency_hz), np.linspace(100.0, 130.0, 31))
    assert probe.calls == [(100.0, 130.0, 16), (129.0, 101.0, 15)]
    assert trace.settings["passes"] == ["up", "down"]


BENCH = """
[bench]
clock = "virtual"
seed = 3
[simulation]
seed = 3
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
sealing_pressure_pa = 26.0  # model Q ≈ 2e4 at 20 °C (τ ≈ 1.6 s)
"""


def test_a_sweep_during_a_chamber_ramp_is_flagged_on_the_simulated_lab():
    """End to end: real SR830 driver and emulator; the chamber steps +1.5 °C just before the sweep, so
    the device's f0 drifts ≈ 0.5 Γ while it is read. Today's one-way sweep: Q +8 %, no flag."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.toml"
        path.write_text(BENCH)
        bench = open_bench(path)
    try:
        lab, clock, probe = bench.lab, bench.clock, bench.probes["lockin1"]
        bench.chamber.set_setpoint_c(20.0)
        clock.sleep(3 * 3600)
        before = lab.truth()["duts"]["gyro1"]["modes"]["drive"]
        bench.chamber.set_setpoint_c(21.5)
        clock.sleep(200.0)
        m = measure_point(probe, "sweep", Estimate(before["f0_hz"], before["q"], 100.0), Measure())
        after = lab.truth()["duts"]["gyro1"]["modes"]["drive"]
        moved = abs(after["f0_hz"] - before["f0_hz"]) / (after["f0_hz"] / after["q"])
        assert moved > 0.4
        r = m.primary
        assert r.method == "lorentzian"
        q_true = 0.5 * (before["q"] + after["q"])
        assert "drift_bias" in r.flags or abs(r.q - q_true) < r.q_sigma
        assert math.isfinite(r.extra["drift_hz_per_s"])
        assert r.extra["q_sigma_drift"] > 0  # Q moved with the temperature while it was read
    finally:
        bench.close()


def test_sigma_includes_q_changing_while_f0_drifts():
    from labq.results import FitResult
    from labq.runner.measurement import drift_during

    fit = FitResult("lorentzian", 4000.0, 1e-4, 2e4, 2.0, 1.0, 31, (), {"drift_hz_per_s": -2e-4})
    # f0 moves 0.1 Hz (25 ppm) in 500 s; Q follows it 100 times as steeply: 0.25 % over the sweep
    wider = drift_during(fit, 500.0, 100.0)
    spread = 2e4 * 100.0 * 2e-4 * 500.0 / 4000.0 / math.sqrt(12.0)
    assert wider.extra["q_sigma_drift"] == pytest.approx(spread)
    assert wider.q_sigma == pytest.approx(math.hypot(2.0, spread))
    assert wider.q == fit.q
    assert drift_during(fit, 500.0, 0.0) is fit  # the sensitivity unknown: σ as fitted
    still = FitResult("ringdown", 4000.0, 1e-4, 2e4, 2.0, 1.0, 31, (), {"chirp_hz_per_s": 0.0})
    assert drift_during(still, 30.0, 100.0) is still


def test_the_tracker_knows_how_q_follows_f0():
    from labq.model import load_device
    from labq.runner.tracking import Tracker, Wiring

    tracker = Tracker({"g": Wiring(load_device("data/devices/mcvg_2018.toml"), "sealed", 26.0, "lockin1")})
    estimate = tracker.model_estimate("g", "drive", 20.0, 1e5)
    # the paper's gyroscope: f0 falls and Q (thermoelastic/gas) falls with temperature: same sign, steep
    assert 10.0 < estimate.q_per_f0 < 1000.0
    tracker.update("g", "drive", 4001.0, 2.1e4, 20.0, 1e5)
    assert tracker.predict("g", "drive", 21.0, 1e5).q_per_f0 == pytest.approx(tracker.q_per_f0("g", "drive", 21.0, 1e5))

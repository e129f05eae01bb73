"""The world's step rule: a coarse adaptive step and a fine fixed step are the same physics.

During a 3 °C/min ramp of the device temperature, one lab steps as the rule allows (about a second at
a time) and the other at a fixed 20 ms; a ring-down and a stepped lock-in sweep recorded on both must
agree within their noise: the same Q and f0 drift (fitted, and against the simulated truth), the same
readout-noise variance, the same swept response point by point. A quiet world takes long steps.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from labq.sim_instruments.world import Lab

from labq.clock import VirtualClock

FINE_STEP_S = 0.02
TC_S = 0.01  # lock-in time constant (1 stage): flat to 1 % out to 1.6 Hz of detuning


def _lab(seed: int, noise_v_per_rt_hz: float = 1e-6) -> Lab:
    lab = Lab.for_tests(
        VirtualClock(),
        seed=seed,
        duts={"g": {"probe": "li", "package": "open", "noise_v_per_rt_hz": noise_v_per_rt_hz}},
        # The device follows the ramp within a minute or two; no air fluctuation, whose draws differ
        # with the step pattern: the two labs see the same temperature path, the readout noise differs.
        chamber={"device_time_constant_s": 30.0, "fluctuation_k": 0.0},
        vacuum={"initial_pa": 1.0, "base_pressure_pa": 1.0},  # Q ≈ 1.2e5, τ ≈ 9 s, linewidth 34 mHz
    )
    probe = lab.probe("li")
    probe.configure(time_constant_s=TC_S, stages=1)
    lab.chamber.set_setpoint_c(60.0)
    lab.clock.sleep(150.0)  # into the ramp: the device now moves at ~3 °C/min
    lab.sync()
    return lab


def _record(lab: Lab, fine: bool) -> dict[str, object]:
    """A ring-down, its noise floor and a stepped sweep, all during the ramp."""
    if fine:
        lab.max_step_s = FINE_STEP_S
    probe, clock = lab.probe("li"), lab.clock
    mode = lambda: lab.truth()["duts"]["g"]["modes"]["drive"]  # noqa: E731
    # f0 falls at ~6 mHz/s: 0.17 Hz during the drive, so the ring-down starts ~0.05 Hz (1.5 linewidths)
    # below the drive, where the response is strong, and rotates ever faster as f0 falls on.
    f_drive = mode()["f0_hz"] - 0.12
    probe.set_drive(f_drive, 1.0)
    clock.sleep(30.0)
    probe.set_drive(None, 0.0)
    t0, start = clock.now(), mode()
    ring = []
    for _ in range(60):
        clock.sleep(0.5)
        ring.append((clock.now() - t0, probe.output()))
    end = mode()
    clock.sleep(120.0)  # the ring-down has decayed ~5e-6: noise only
    noise = []
    for _ in range(150):
        clock.sleep(5 * TC_S)
        noise.append(probe.output())
    f0 = mode()["f0_hz"]
    probe.set_drive(f0, 1.0)
    sweep = []
    for k in range(11):
        probe.set_drive(f0 + 0.1 * (k - 5))
        clock.sleep(3.0)
        sweep.append(probe.output())
    return {"ring": ring, "noise": np.array(noise), "sweep": np.array(sweep), "start": start, "end": end}


def _fit_ringdown(ring: list[tuple[float, complex]]) -> tuple[float, float]:
    """(amplitude decay time τ, drift of the detuning in Hz/s) from log|z| (line) and phase (parabola)."""
    t = np.array([r[0] for r in ring])
    z = np.array([r[1] for r in ring])
    sigma = math.sqrt(1e-6**2 / (4 * TC_S))
    keep = (t > 5 * TC_S) & (np.abs(z) > 30 * sigma)  # past the filter's transient, no Rician bias
    t, z = t[keep], z[keep]
    slope = np.polyfit(t, np.log(np.abs(z)), 1)[0]
    phase = np.unwrap(np.angle(z))
    curvature = np.polyfit(t, phase, 2)[0]
    return -1.0 / slope, curvature / math.pi  # phase = 2π∫(f0 − f) dt: ½·2π·ḟ0·t²


@pytest.fixture(scope="module")
def recordings() -> dict[str, dict[str, object]]:
    return {"coarse": _record(_lab(11), fine=False), "fine": _record(_lab(11), fine=True)}


@pytest.fixture(scope="module")
def quiet() -> dict[str, dict[str, object]]:
    """The same without readout noise: what is left is the stepping's own error."""
    return {"coarse": _record(_lab(11, 0.0), fine=False), "fine": _record(_lab(11, 0.0), fine=True)}


def test_without_noise_the_steps_agree_to_1e3(quiet: dict[str, dict[str, object]]) -> None:
    (tau_c, drift_c), (tau_f, drift_f) = (_fit_ringdown(quiet[k]["ring"]) for k in ("coarse", "fine"))
    assert tau_c == pytest.approx(tau_f, rel=1e-3) and drift_c == pytest.approx(drift_f, rel=1e-3)
    truth = quiet["fine"]
    q_true = 0.5 * (truth["start"]["q"] + truth["end"]["q"])
    assert math.pi * truth["start"]["f0_hz"] * tau_c == pytest.approx(q_true, rel=2e-3)
    coarse, fine = quiet["coarse"]["sweep"], quiet["fine"]["sweep"]
    assert np.max(np.abs(coarse - fine)) < 1e-3 * np.max(np.abs(fine))


def test_coarse_steps_are_coarse(recordings: dict[str, dict[str, object]]) -> None:
    """The rule really steps coarsely in the ramp: over a second, not the fine 20 ms."""
    lab = _lab(11)
    steps = []
    original = lab._step
    lab._step = lambda end: (steps.append(end - lab.t), original(end))  # type: ignore[method-assign]
    lab.clock.sleep(60.0)
    lab.sync()
    assert 5 <= len(steps) <= 200 and np.median(steps) > 10 * FINE_STEP_S


def test_ringdown_same_q_and_f0_drift(recordings: dict[str, dict[str, object]]) -> None:
    fits = {k: _fit_ringdown(r["ring"]) for k, r in recordings.items()}
    truth = recordings["fine"]
    q_true = 0.5 * (truth["start"]["q"] + truth["end"]["q"])
    f0_true = 0.5 * (truth["start"]["f0_hz"] + truth["end"]["f0_hz"])
    drift_true = (truth["end"]["f0_hz"] - truth["start"]["f0_hz"]) / 30.0
    assert drift_true < -3e-3  # the device really is in a ramp (−0.124 Hz/K × 0.05 K/s)
    for tau, drift in fits.values():
        assert math.pi * f0_true * tau == pytest.approx(q_true, rel=5e-3)  # ~3σ of this fit's noise
        assert drift == pytest.approx(drift_true, rel=0.02)
    (tau_c, drift_c), (tau_f, drift_f) = fits["coarse"], fits["fine"]
    assert tau_c == pytest.approx(tau_f, rel=7e-3) and drift_c == pytest.approx(drift_f, rel=0.02)


def test_same_noise_variance(recordings: dict[str, dict[str, object]]) -> None:
    """Both variances agree with each other and with the readout noise through one RC stage
    (ENBW 1/(4T)): within their sampling error (150 nearly independent samples: ±12 % at 1σ per
    quadrature, so ±35 % is 3σ)."""
    e_n = 1e-6  # the DUT's readout noise density per quadrature, V/√Hz
    expected = e_n**2 / (4 * TC_S)
    for rec in recordings.values():
        noise = rec["noise"]
        for part in (noise.real, noise.imag):
            assert np.var(part) == pytest.approx(expected, rel=0.35)
    vc = np.var(recordings["coarse"]["noise"].real) + np.var(recordings["coarse"]["noise"].imag)
    vf = np.var(recordings["fine"]["noise"].real) + np.var(recordings["fine"]["noise"].imag)
    assert vc / vf == pytest.approx(1.0, abs=0.35)


def test_same_sweep_within_noise(recordings: dict[str, dict[str, object]]) -> None:
    """The stepped sweep across the moving resonance: point by point the same within 5σ of the
    difference of two independent noise draws."""
    sigma = math.sqrt(1e-6**2 / (4 * TC_S))  # per quadrature
    coarse, fine = recordings["coarse"]["sweep"], recordings["fine"]["sweep"]
    assert np.max(np.abs(fine)) > 300 * sigma  # a real resonance, far above the noise
    diff = coarse - fine
    assert np.max(np.abs(diff.real)) < 5 * math.sqrt(2) * sigma
    assert np.max(np.abs(diff.imag)) < 5 * math.sqrt(2) * sigma


def test_quiet_hour_takes_a_handful_of_steps() -> None:
    """A soaked device in a steady chamber: an hour in a few exact steps, whatever the probe shows."""
    lab = Lab.for_tests(VirtualClock(), seed=2, duts={"g": {"probe": "li", "package": "sealed"}})
    probe = lab.probe("li")
    probe.configure(time_constant_s=1.0, stages=2)
    probe.set_drive(lab.truth()["duts"]["g"]["modes"]["drive"]["f0_hz"], 1.0)
    lab.clock.sleep(7200.0)
    lab.sync()
    steps = []
    original = lab._step
    lab._step = lambda end: (steps.append(end), original(end))  # type: ignore[method-assign]
    lab.clock.sleep(3600.0)
    probe.output()
    assert 1 <= len(steps) <= 5

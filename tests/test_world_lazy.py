"""Lazy probes (world.probe_path) are the eager lab's physics: a probe advanced only when it is looked at
gives the same bytes as one stepped at every world step when it replays every step, and the same
statistics when it crosses what it has forgotten in one exact step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from labq.sim_instruments.emulators.sr830 import SR830Emulator
from labq.sim_instruments.world import Lab, resonator
from labq.sim_instruments.world.probe_path import FORGET_MEMORIES

from labq.clock import VirtualClock

TC_S = 0.01  # lock-in time constant (1 stage)


def _lab(seed: int, *, lazy: bool, forget: float, noise_v_per_rt_hz: float = 1e-6) -> Lab:
    spec = {"package": "sealed", "noise_v_per_rt_hz": noise_v_per_rt_hz}
    lab = Lab.for_tests(VirtualClock(), seed=seed, duts={"a": {"probe": "la", **spec}, "b": {"probe": "lb", **spec}})
    lab.lazy_probes, lab.forget_memories = lazy, forget
    for name in ("la", "lb"):
        lab.probe(name).configure(time_constant_s=TC_S, stages=1)
    return lab


def _f0(lab: Lab, dut: str) -> float:
    return lab.truth()["duts"][dut]["modes"]["drive"]["f0_hz"]


def _script(lab: Lab) -> dict[str, object]:
    """A ramp with one probe read often and the other rarely, then a ring-down on the rare one and a
    buffer recorded through the SR830 emulator on the often-read one."""
    clock, la, lb = lab.clock, lab.probe("la"), lab.probe("lb")
    la.set_drive(_f0(lab, "a"), 1.0)
    lb.set_drive(_f0(lab, "b") + 0.05, 1.0)
    lab.chamber.set_setpoint_c(35.0)
    often = []
    for _ in range(400):  # 10 minutes of ramp and settling: lb is not looked at
        clock.sleep(1.5)
        often.append(la.output())
    lb.set_drive(None, 0.0)  # the first look at lb in 10 minutes; then it rings down
    ring = []
    for _ in range(40):
        clock.sleep(0.25)
        ring.append(lb.output())
    emulator = SR830Emulator(lab, "la")
    for command in ("SRAT 10", "SEND 0", "REST", "STRT"):
        emulator.respond(command)
    clock.sleep(4.0)
    lab.sync()
    buffer = [p[0] for p in emulator.buffer.points]
    assert len(buffer) > 200
    return {
        "often": np.array(often),
        "ring": np.array(ring),
        "buffer": np.array(buffer),
        "chamber": lab.truth()["chamber"]["device_temperature_c"],
        "outputs": [lab.probe(n).output() for n in ("la", "lb")],
        "states": [lab.probe(n)._s.copy() for n in ("la", "lb")],
    }


@pytest.fixture(scope="module")
def runs() -> dict[str, dict[str, object]]:
    return {
        "eager": _script(_lab(5, lazy=False, forget=math.inf)),
        "replay": _script(_lab(5, lazy=True, forget=math.inf)),
        "lazy": _script(_lab(5, lazy=True, forget=FORGET_MEMORIES)),
    }


def test_replaying_every_step_is_bit_identical_to_eager(runs: dict[str, dict[str, object]]) -> None:
    eager, replay = runs["eager"], runs["replay"]
    for key in ("often", "ring", "buffer"):
        assert eager[key].size > 0 and np.array_equal(eager[key], replay[key]), key
    assert eager["chamber"] == replay["chamber"]
    for a, b in zip(eager["states"], replay["states"], strict=True):
        assert np.array_equal(a, b)


def test_forgetting_changes_nothing_but_the_noise_realisation(runs: dict[str, dict[str, object]]) -> None:
    """The chamber is the eager one; the often-read probe is the eager one until the other's first
    reading (nothing to forget); the rarely read one's ring-down after its jump agrees with the eager
    lab's within its readout noise, point by point."""
    eager, lazy = runs["eager"], runs["lazy"]
    assert lazy["chamber"] == eager["chamber"]  # the step pattern does not depend on the probes' laziness
    sigma = math.sqrt(1e-6**2 / (4 * TC_S))  # readout noise per quadrature through one RC stage
    assert np.max(np.abs(eager["ring"])) > 30 * sigma  # a real ring-down, far above the noise
    assert np.array_equal(eager["often"], lazy["often"])  # read every 1.5 s: it never jumps
    assert not np.array_equal(eager["ring"], lazy["ring"])  # it did jump: a different realisation
    diff = eager["ring"] - lazy["ring"]
    assert np.max(np.abs(diff.real)) < 5 * math.sqrt(2) * sigma
    assert np.max(np.abs(diff.imag)) < 5 * math.sqrt(2) * sigma


def test_forgetting_without_readout_noise_is_the_same_signal() -> None:
    """Without readout noise what is left is thermomechanical noise (~1e-4 of this drive's response, f0
    having moved ~1.5 linewidths/K off the drive in the ramp):
    a probe unread through a ramp and soak comes out as the eagerly stepped one, and it took far fewer
    steps to get there."""
    steps = {"eager": 0, "lazy": 0}
    original = resonator.Probe.advance
    out = {}
    for kind in ("eager", "lazy"):
        lab = _lab(
            8, lazy=kind == "lazy", forget=math.inf if kind == "eager" else FORGET_MEMORIES, noise_v_per_rt_hz=0.0
        )
        lb = lab.probe("lb")
        lb.set_drive(_f0(lab, "b") - 0.03, 1.0)
        lab.chamber.set_setpoint_c(10.0)

        def counted(self, *args, _kind=kind, **kwargs):
            if self.name == "lb":
                steps[_kind] += 1
            return original(self, *args, **kwargs)

        resonator.Probe.advance = counted
        try:
            lab.clock.sleep(1800.0)
            lab.sync()
            lab.chamber.air_temperature_c()
            out[kind] = lb.output()
        finally:
            resonator.Probe.advance = original
    assert abs(out["eager"]) > 1e-4
    assert out["lazy"] == pytest.approx(out["eager"], rel=2e-3)
    assert steps["lazy"] < steps["eager"] / 3


def test_noise_after_jumps_has_the_eager_variance() -> None:
    """An undriven probe read after gaps longer than its forgetting window (every reading follows a
    jump): the readout-noise variance of one RC stage, e_n²/(4T), as the eager lab gives it (200
    independent samples: ±10 % at 1σ per quadrature, ±35 % is 3.5σ)."""
    expected = 1e-6**2 / (4 * TC_S)
    variances = {}
    for kind in ("eager", "lazy"):
        lab = _lab(3, lazy=kind == "lazy", forget=math.inf if kind == "eager" else FORGET_MEMORIES)
        la = lab.probe("la")
        gap = 2.0 * FORGET_MEMORIES * la.memory_s()
        z = []
        for _ in range(200):
            lab.clock.sleep(gap)
            z.append(la.output())
        z = np.array(z)
        for part in (z.real, z.imag):
            assert np.var(part) == pytest.approx(expected, rel=0.35), kind
        variances[kind] = np.var(z.real) + np.var(z.imag)
    assert variances["lazy"] / variances["eager"] == pytest.approx(1.0, abs=0.35)

"""A third-party SR830 driver (QCoDeS's, test-only) against the SR830 emulator: in process through the
"@labq" VISA backend (GPIB), and against `labq sim serve` through pyvisa-py (a raw socket). It reads and
sets the reference, reads X, Y, R, θ and SNAP? across the simulated resonance, and fills and reads the
data buffer (`TRCL?`, QCoDeS's binary read-out).

QCoDeS installs in about 30 s on top of the test extras (measured for issue 14); it is skipped only when
it is not installed, and then says so.
"""

from __future__ import annotations

import itertools
import math
import time
from typing import Any

import numpy as np
import pytest
from support import one_probe_bench, sim_serve

pytest.importorskip("qcodes", reason="QCoDeS is not installed (pip install -e '.[test]' brings it)")

_NAMES = itertools.count()
TIME_SCALE = 20.0  # lab seconds per wall second against the server
BENCH = one_probe_bench("sr830", "lockin1", time_scale=TIME_SCALE, seed=7, sealing_pressure_pa=100.0)


def qcodes_sr830(address: str, visalib: str, **options: Any) -> Any:
    from qcodes.instrument_drivers.stanford_research import SR830

    return SR830(f"qcodes_lockin_{next(_NAMES)}", address, visalib=visalib, **options)


def lorentzian(f: float, f0: float, fwhm: float) -> float:
    return 1.0 / math.sqrt(1.0 + (2.0 * (f - f0) / fwhm) ** 2)


def exercise(li: Any, truth: dict[str, float], wait: Any, late_s: float = 0.0, binary: bool = True) -> None:
    """Set up, trace the resonance at f0 and one linewidth either side, fill and read the buffer
    (`late_s`: how much later than asked a command may land on a scaled clock; `binary`: read the
    buffer with `TRCL?`, which needs GPIB's END to frame it)."""
    f0, fwhm, tau = truth["f0_hz"], truth["linewidth_hz"], truth["ringdown_tau_s"]
    assert li.reference_source() == "internal"
    li.amplitude(0.1)
    li.time_constant(0.03)
    li.sensitivity(1e-3)
    assert (li.amplitude(), li.time_constant(), li.sensitivity()) == (0.1, 0.03, 1e-3)
    r, held = {}, {}
    for offset in (-1.0, 0.0, 1.0):
        li.frequency(f0 + offset * fwhm)
        held[offset] = li.frequency()  # 5 digits: the SR830 rounds FREQ (manual p. 5-4)
        assert held[offset] == pytest.approx(f0 + offset * fwhm, abs=0.05)
        wait(12 * tau)
        assert all(math.isfinite(v) for v in (li.X(), li.Y(), li.R(), li.P()))  # OUTP? 1..4
        x, y, r[offset], theta = li.snap("x", "y", "r", "phase")  # SNAP?: one instant
        assert r[offset] == pytest.approx(math.hypot(x, y), rel=1e-4)
        assert theta == pytest.approx(math.degrees(math.atan2(y, x)), abs=0.01)
    for side in (-1.0, 1.0):
        want = lorentzian(held[side], f0, fwhm) / lorentzian(held[0.0], f0, fwhm)
        assert r[side] / r[0.0] == pytest.approx(want, abs=0.1)
    assert li.snap("freq", "x")[0] == held[1.0]
    li.buffer_SR(64)
    li.buffer_reset()
    li.buffer_start()
    wait(1.0)
    li.buffer_pause()
    n = li.buffer_npts()
    # 64 Hz for 1 s (and the first point at the start). On a scaled clock STRT may land late as well as
    # PAUS, shortening the record: a quarter of `late_s` is allowed for that (a 32 Hz buffer still fails).
    assert 64 * (1 - late_s / 4) <= n <= 65 + 64 * late_s
    if not binary:
        return
    li.ch1_databuffer.prepare_buffer_readout()
    trace = np.asarray(li.ch1_databuffer.get())  # TRCL?: int16 mantissa and exponent pairs
    assert trace.shape == (n,) and np.all(np.isfinite(trace))
    assert np.median(trace) == pytest.approx(li.X(), rel=0.15)  # CH1 shows X (DDEF 1,0,0 at power-on)


def test_qcodes_sr830_in_process_over_gpib() -> None:
    from labq.sim_instruments.emulators.sr830 import SR830Emulator
    from labq.sim_instruments.transports import registry
    from labq.sim_instruments.world import Lab

    from labq.clock import VirtualClock

    clock = VirtualClock()
    dut = {"probe": "li", "package": "sealed", "sealing_pressure_pa": 100.0}
    lab = Lab.for_tests(clock, seed=3, duts={"gyro": dut})
    endpoint = registry.register_visa("GPIB0::18::INSTR", SR830Emulator(lab, "li"))
    li = qcodes_sr830("GPIB0::18::INSTR", "@labq")  # QCoDeS's own terminator, CR LF: GPIB ends on EOI
    try:
        # QCoDeS maps OUTX?'s raw reply "1\n": it relies on GPIB's END, its CR LF never being met.
        assert li.output_interface() == "GPIB"
        exercise(li, lab.truth()["duts"]["gyro"]["modes"]["drive"], clock.sleep)
    finally:
        li.close()
        registry.unregister(endpoint)


def test_qcodes_sr830_against_labq_sim_serve(tmp_path: Any) -> None:
    from labq.bench import build_emulators, parse_bench
    from labq.clock import VirtualClock

    bench = tmp_path / "lockin.toml"
    lab, _ = build_emulators(parse_bench(BENCH, str(bench)), VirtualClock())  # the same seeded world
    truth = lab.truth()["duts"]["gyro1"]["modes"]["drive"]
    with sim_serve(bench, BENCH) as served:  # SIGTERM on leaving, checks exit 0
        # A raw socket has no END: the read must end at the SR830's LF (and OUTX? then reads "1").
        li = qcodes_sr830(served["instruments"]["lockin1"]["visa"], "@py", terminator="\n")
        try:
            # TRCL? is binary without a terminator: on a socket its bytes may hold LF, so only GPIB's
            # END frames it (as on a LAN-GPIB bridge); the buffer is checked by its count here.
            exercise(li, truth, lambda lab_s: time.sleep(lab_s / TIME_SCALE), late_s=1.0, binary=False)
        finally:
            li.close()

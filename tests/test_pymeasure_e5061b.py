"""A third-party network analyser driver (PyMeasure's `AgilentE5062A`, test-only) against the E5061B
emulator served by `labq sim serve` (a raw SCPI socket, pyvisa-py): its start-up queries, a triggered
sweep across the simulated resonance read as REAL/SWAPped blocks, and a compound query answered as one
response message. PyMeasure's frequency validators stop at the E5062A's 300 kHz, so the 4 kHz
frequencies are set with the very SCPI it sends (`SENSe{ch}:FREQuency:STARt %g`). The same driver in
process (the "@labq" backend) is in tests/test_emulator_e5061b.py.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pytest
from support import one_probe_bench, sim_serve

pytest.importorskip("pymeasure")

TIME_SCALE = 100.0  # lab seconds per wall second
BENCH = one_probe_bench("e5061b", "vna1", time_scale=TIME_SCALE, seed=11, sealing_pressure_pa=100.0)


def test_pymeasure_e5062a_sweeps_the_resonance_over_labq_sim_serve(tmp_path: Any) -> None:
    import pyvisa
    from pymeasure.instruments.agilent.agilentE5062A import AgilentE5062A

    from labq.bench import build_emulators, parse_bench
    from labq.clock import VirtualClock

    bench = tmp_path / "vna.toml"
    lab, _ = build_emulators(parse_bench(BENCH, str(bench)), VirtualClock())  # the same seeded world
    truth = lab.truth()["duts"]["gyro1"]["modes"]["drive"]
    f0, fwhm, tau = truth["f0_hz"], truth["linewidth_hz"], truth["ringdown_tau_s"]
    with sim_serve(bench, BENCH) as served:  # SIGTERM on leaving, checks exit 0
        address = served["instruments"]["vna1"]["visa"]
        # Bus trigger first, as a bench script would: the power-on free-running sweeps are simulated
        # exactly, which on a clock 100 times faster than wall time costs more CPU than the test needs.
        raw = pyvisa.ResourceManager("@py").open_resource(address, read_termination="\n", write_termination="\n")
        raw.write(":TRIG:SOUR BUS")
        assert raw.query("TRIG:SOUR?") == "BUS"
        raw.close()
        vna = AgilentE5062A(address, visa_library="@py", read_termination="\n", write_termination="\n", timeout=20_000)
        try:
            ch = vna.channels[1]
            assert ch.attenuation == 0  # asked at start-up: the E5061B's ATT does nothing, reads 0
            vna.trigger_source = "BUS"
            ch.traces[1].parameter = "S21"
            assert ch.traces[1].parameter == "S21"
            ch.write(f"SENSe{{ch}}:FREQuency:STARt {f0 - 5 * fwhm:.6f}")  # the header start_frequency sends
            ch.write(f"SENSe{{ch}}:FREQuency:STOP {f0 + 5 * fwhm:.6f}")
            ch.scan_points = 41
            ch.IF_bandwidth = 100
            ch.sweep_time_auto_enabled = False
            ch.sweep_time = 41 * 5 * tau  # five resonator time constants a point: a settled response
            assert ch.start_frequency == pytest.approx(f0 - 5 * fwhm, abs=1e-6)
            assert ch.sweep_time == pytest.approx(41 * 5 * tau)
            start, stop = (float(v) for v in vna.ask("SENS1:FREQ:STAR?;STOP?").split(";"))  # one message
            assert (start, stop) == pytest.approx((ch.start_frequency, ch.stop_frequency))
            ch.display_layout = "D1_2"
            assert ch.display_layout == "D1_2"
            vna.trigger_single()
            time.sleep(ch.sweep_time / TIME_SCALE)
            vna.wait_for_complete()  # *OPC?
            frequency = ch.frequencies
            magnitude_db, _zero = ch.data  # FDAT? in MLOG: dB, and 0
            assert frequency == pytest.approx(np.linspace(f0 - 5 * fwhm, f0 + 5 * fwhm, 41))
            peak = frequency[int(np.argmax(magnitude_db))]
            assert abs(peak - f0) <= 2 * (frequency[1] - frequency[0])  # the resonance, on the grid
            assert magnitude_db.max() - magnitude_db[[0, -1]].max() > 10.0  # 5 linewidths off: > 14 dB down
            assert vna.ask("SYST:ERR?").startswith("+0,")
        finally:
            vna.adapter.close()

"""Lab seconds per Q point and Q error against the simulated truth, for three ways of measuring Q.

On the in-process simulated lab (real SR830 driver, emulated SR830, the resonator's exact envelope, the
readout's noise, ±20 mK chamber fluctuation), one gyroscope sealed at the pressure that gives the model
Q = 1e5 at 20 °C (f0 = 4 kHz, τ = Q/(π f0) ≈ 8 s):

  (a) the paper's 3 dB bandwidth from a stepped magnitude sweep (41 points over ±3Γ, 5τ per step);
  (b) a stepped complex-Lorentzian sweep (31 points over ±3Γ, 5τ per step);
  (c) a ring-down with the protocol defaults (excite 5τ, record 5τ, lock-in time constant τ/30);
  (d) the short ring-down the physics allows (excite 2τ, record 3τ, same filter): see below.

Each is repeated; the table gives the lab seconds per point, the mean signed error, the RMS error, the
median reported σ_Q/Q and the RMS of error/σ (z; 1 when σ is honest), and for the ring-downs where the lab
time goes (excitation, record, the rest: set-up, buffer transfer, the retry when detuned).

Why (d) loses nothing that matters: the excitation only sets the amplitude at the cut (1 − e^(−t/τ) of the
steady state from rest: 86 % after 2τ, 99.3 % after 5τ), so 2τ costs 14 % in SNR; the decay after the cut
is free whatever the state at the cut, and the lock-in filter's leftover is dropped or fitted. A 3τ record
holds 95 % of the decay's information on τ (the rest of the record is noise floor), and the complex fit
is unbiased into the floor. At this SNR σ_Q/Q is a few 0.01 %, far inside the 0.1 % goal.

Run: `.venv/bin/python benchmarks/measurement_time.py [--repeats N] [--only ringdown]`.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from labq.bench import open_bench
from labq.model import budget, load_device
from labq.protocol import Measure
from labq.runner.measurement import Estimate, measure_point

DEVICE = "data/devices/mcvg_2018.toml"
TARGET_Q = 1e5

BENCH = """
[bench]
name = "measurement-time benchmark"
clock = "virtual"
seed = {seed}

[simulation]
seed = {seed}
[simulation.chamber]
initial_c = 20.0
fluctuation_k = 0.02        # ±20 mK slow fluctuation of the air

[instruments.chamber]
driver = "watlow_f4"
port = "labqsim://chamber"
[instruments.chamber.limits]
temperature_c = [-45.0, 90.0]

[instruments.lockin1]
driver = "sr830"
resource = "GPIB0::8::INSTR"
visa_library = "@labq"

[duts.gyro1]
device = "{device}"
probe = "lockin1"
package = "sealed"
sealing_pressure_pa = {sealing_pa}
"""


def sealing_pressure_for(q_target: float) -> float:
    """The sealing pressure at which the model gives Q = q_target at 20 °C (bisection in log P)."""
    device = load_device(DEVICE)
    lo, hi = 1e-3, 1e4
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        q = float(budget(device, "drive", 20.0, mid, "sealed").q["total"])
        lo, hi = (mid, hi) if q > q_target else (lo, mid)
    return math.sqrt(lo * hi)


def run(repeats: int, seed: int, ringdown_repeats: int, only: str | None) -> None:
    sealing_pa = sealing_pressure_for(TARGET_Q)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.toml"
        path.write_text(BENCH.format(seed=seed, device=DEVICE, sealing_pa=sealing_pa))
        bench = open_bench(path)
    try:
        lab, clock, probe = bench.lab, bench.clock, bench.probes["lockin1"]
        bench.chamber.set_setpoint_c(20.0)
        clock.sleep(3 * 3600)  # soak: air and package at 20 °C
        truth = lab.truth()["duts"]["gyro1"]["modes"]["drive"]
        print(
            f"DUT sealed at {sealing_pa:.3f} Pa: true f0 {truth['f0_hz']:.3f} Hz, true Q {truth['q']:.0f} "
            f"(model {TARGET_Q:.0f}), tau {truth['ringdown_tau_s']:.2f} s"
        )
        # The runner's estimate before measuring: last known f0 and Q (here the truth moved by 0.3 %).
        estimate = Estimate(truth["f0_hz"], truth["q"] * 1.003)
        probe.set_drive_v(0.5)
        cases = [
            ("(a) 3 dB stepped sweep", "bandwidth", Measure(bandwidth_points=41, bandwidth_span_linewidths=6.0)),
            ("(b) complex Lorentzian", "sweep", Measure(sweep_points=31, sweep_span_linewidths=6.0)),
            ("(c) ring-down 5τ + 5τ", "ringdown", Measure(ringdown_excite_tau=5.0, ringdown_record_tau=5.0)),
            ("(d) ring-down, defaults", "ringdown", Measure()),
        ]
        if only == "ringdown":
            cases = cases[2:]
        rows, where, failed = [], [], {}
        for label, method, measure in cases:
            lab_s, errors, sigmas, wall = [], [], [], time.perf_counter()
            for _ in range(repeats if method != "ringdown" else ringdown_repeats):
                q_true_0 = lab.truth()["duts"]["gyro1"]["modes"]["drive"]["q"]
                t0 = clock.now()
                m = measure_point(probe, method, estimate, measure)
                lab_s.append(clock.now() - t0)
                q_true = (q_true_0 + lab.truth()["duts"]["gyro1"]["modes"]["drive"]["q"]) / 2
                fit = m.primary
                if fit is None:  # no fit converged: a failed point, counted, never a value
                    failed[label] = failed.get(label, 0) + 1
                    continue
                errors.append(100 * (fit.q / q_true - 1))
                sigmas.append(100 * fit.q_sigma / fit.q)
                if m.ringdown is not None:
                    st = m.ringdown.settings
                    where.append((label, st["excite_s"], st["record_s"], lab_s[-1] - st["excite_s"] - st["record_s"]))
            wall = (time.perf_counter() - wall) / len(lab_s)
            if not errors:
                continue
            z = np.array(errors) / np.array(sigmas)
            rows.append(
                (
                    label,
                    np.mean(lab_s),
                    np.mean(errors),
                    math.sqrt(np.mean(np.square(errors))),
                    np.median(sigmas),
                    math.sqrt(np.mean(z * z)),
                    len(lab_s),
                    wall,
                )
            )
        print(
            f"{'method':26s} {'lab s/point':>12s} {'mean err %':>11s} {'RMS err %':>10s} "
            f"{'median σ %':>11s} {'RMS z':>6s} {'n':>3s} {'wall s':>7s}"
        )
        for label, lab_mean, err, rms, sigma, zrms, n, wall in rows:
            print(f"{label:26s} {lab_mean:12.1f} {err:11.3f} {rms:10.3f} {sigma:11.3f} {zrms:6.2f} {n:3d} {wall:7.2f}")
        for label, n in failed.items():
            print(f"{label}: {n} point(s) without a fit (failed)")
        for label in dict.fromkeys(w[0] for w in where):
            ws = np.array([w[1:] for w in where if w[0] == label])
            ex, rec, rest = ws.mean(axis=0)
            print(f"{label}: excitation {ex:.1f} s + record {rec:.1f} s + the rest {rest:.1f} s")
        by = {r[0]: r for r in rows}
        fast, slow = by["(d) ring-down, defaults"], by["(c) ring-down 5τ + 5τ"]
        print(
            f"per point: {slow[1]:.1f} s -> {fast[1]:.1f} s ({slow[1] / fast[1]:.1f}x), "
            f"RMS error {slow[3]:.3f} % -> {fast[3]:.3f} %"
        )
        if "(a) 3 dB stepped sweep" in by:
            print(f"the short ring-down is {by['(a) 3 dB stepped sweep'][1] / fast[1]:.0f}x faster than the 3 dB sweep")
    finally:
        bench.close()


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--ringdown-repeats", type=int, default=12, help="repeats of each ring-down case")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--only", choices=("ringdown",), help="skip the (slow) sweeps")
    args = parser.parse_args()
    run(args.repeats, args.seed, args.ringdown_repeats, args.only)

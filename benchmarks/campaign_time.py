"""The paper's temperature campaign (-40..60 °C, three sealed gyroscopes) four ways on the simulated lab
(labq issue #17): (a) a fixed 30-minute soak, (b) today's drift settle, (c) device-aware settling,
(d) a continuous ramp.

    python benchmarks/campaign_time.py                      # all four, hidden seeds, the full campaign
    python benchmarks/campaign_time.py --modes b c --seeds 2 --temperatures 6

For each run: lab time (first command to last point, `labq show --json`'s `lab_time_s`), points per
device, the RMS and worst relative error of Q against the simulation's truth *at the temperature the point
is assigned* (the setpoint of a stepped point; the device temperature inferred from f0 of a ramp point),
the share of points within 0.3 % of it, and the σ coverage (|Q - truth| <= σ, σ including the assigned
temperature's σ times dQ/dT on a ramp point). The truth at the assigned temperature is the model's loss
budget with the device's hidden deviations as the run file stores them (`simulation_truth`).

Goals: (c) <= 0.5x the lab time of (b) at equal or better RMS error; (d) >= 50 points per device in
<= 0.5x (b)'s lab time, each within 0.3 %; coverage 68 ± 10 % in every mode. Runs in process on the
virtual clock (a full ramp takes a few minutes of wall time: its devices never stand still).
"""

from __future__ import annotations

import argparse
import hashlib
import math
import re
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from labq.model import budget, parse_device
from labq.protocol import parse_protocol
from labq.resources import builtin
from labq.runner import execute, prepare
from labq.store import open_run, run_summary

MODES = {
    "a": "fixed 30-min soak",
    "b": "drift settle (today)",
    "c": "device-aware settle",
    "d": "continuous ramp",
}
PARALLEL = {"default": None, "on": True, "off": False}  # --parallel
SEALING_PA = 10.0  # the bench's [duts.gyro*] sealing_pressure_pa


def hidden_seeds(n: int, first: int = 0) -> list[int]:
    """Seeds nobody tuned for: from a hash, not the demo's 2018."""
    return [int(hashlib.sha256(f"campaign-{k}".encode()).hexdigest()[:6], 16) for k in range(first, first + n)]


def protocol_text(mode: str, temperatures: int, parallel: bool | None = None, ramp_stop_c: float = 60.0) -> str:
    """The shipped protocol for `mode`, with `temperatures` stepped setpoints across -40..60 °C (a ramp:
    its slots from -40 °C to `ramp_stop_c`, a shorter run for iteration).

    `parallel` (`[measure] parallel`, the three DUTs of a temperature at once): None = on for (c) only,
    so (a) and (b) stay the sequential campaigns they were."""
    name = "paper_2018_temperature_ramp" if mode == "d" else "paper_2018_temperature"
    text = builtin("protocol", name).read_text(encoding="utf-8")
    if mode == "d" and ramp_stop_c != 60.0:
        text = text.replace("stop = 60,", f"stop = {ramp_stop_c:g},")
    if mode != "d" and temperatures != 11:
        step = 100.0 / (temperatures - 1)
        text = re.sub(
            r"temperature_c = \{[^}]*\}", f"temperature_c = {{ start = -40, stop = 60, step = {step:g} }}", text
        )
    if mode == "a":
        text = text.replace('on_fault = "continue"', 'on_fault = "continue"\nsettle = "soak"')
        text = text.replace("[settle]", "[settle]\nsoak_s = 1800")
    if mode == "c":
        text = text.replace('on_fault = "continue"', 'on_fault = "continue"\nsettle = "device"')
        text = text.replace("[settle]", "[settle]\ndevice_tolerance_c = 0.05\ndevice_hold_s = 60\ndevice_lag_s = 300")
    if (mode == "c") if parallel is None else parallel:
        text = text.replace("[measure]", "[measure]\nparallel = true")
    return text


@dataclass
class Outcome:
    mode: str
    seed: int
    lab_time_s: float
    points_per_device: float
    rms_error: float  # relative
    worst_error: float
    within_0p3: float
    coverage: float
    wall_s: float


def evaluate(path: Path, mode: str, seed: int, wall_s: float) -> Outcome:
    run = open_run(path)
    summary = run_summary(run)
    pts = run.points
    truth = {
        int(i): dict(zip(g["quantity"], g["value"], strict=True)) for i, g in run.truth_table.groupby("point_index")
    }
    device = parse_device(next(iter(run.metadata.device_texts.values())), str(path))
    errors, z = [], []
    for rec in pts.to_dict("records"):
        t = truth.get(int(rec["index"]))
        if rec["status"] == "failed" or t is None or not math.isfinite(rec["q"]):
            continue
        ramp = math.isfinite(rec["device_temperature_c"])
        assigned = rec["device_temperature_c"] if ramp else rec["temperature_c_set"]

        def q_true(temperature_c: float, t: dict = t, mode_name: str = rec["mode"]) -> float:
            b = budget(
                device,
                mode_name,
                temperature_c,
                SEALING_PA,
                "sealed",
                extra_inverse_q=t["extra_inverse_q"],
                air_scale=t["air_scale"],
            )
            return float(b.q["total"])

        q_assigned = q_true(assigned)
        sigma = rec["q_sigma"]
        if ramp:
            sigma_t = run.point(int(rec["index"])).conditions.get("device_temperature_sigma_c", 0.0)
            dq_dt = (q_true(assigned + 0.05) - q_true(assigned - 0.05)) / 0.1
            sigma = math.hypot(sigma, dq_dt * sigma_t)
        errors.append(rec["q"] / q_assigned - 1.0)
        z.append((rec["q"] - q_assigned) / sigma)
    e, zz = np.array(errors), np.array(z)
    per_device = pts[pts["status"] != "failed"].groupby("device").size().mean()
    return Outcome(
        mode,
        seed,
        float(summary["run"]["lab_time_s"] or math.nan),
        float(per_device),
        float(np.sqrt(np.mean(e**2))),
        float(np.max(np.abs(e))),
        float(np.mean(np.abs(e) <= 3e-3)),
        float(np.mean(np.abs(zz) <= 1.0)),
        wall_s,
    )


def run_one(
    mode: str, seed: int, temperatures: int, folder: Path, parallel: bool | None = None, ramp_stop_c: float = 60.0
) -> Outcome:
    protocol = parse_protocol(protocol_text(mode, temperatures, parallel, ramp_stop_c), f"campaign_time:{mode}")
    prepared = prepare(protocol, builtin("bench", "sim"), seed=seed)
    out = folder / f"{mode}_{seed}.h5"
    started = time.perf_counter()
    execute(prepared, out, handle_signals=False)
    return evaluate(out, mode, seed, time.perf_counter() - started)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES))
    parser.add_argument("--seeds", type=int, default=1, help="how many hidden seeds")
    parser.add_argument("--first-seed", type=int, default=0, help="start at this hidden seed (campaign-K)")
    parser.add_argument("--temperatures", type=int, default=11, help="stepped setpoints across -40..60 °C")
    parser.add_argument("--keep", type=Path, help="keep the run files in this folder")
    parser.add_argument("--ramp-stop", type=float, default=60.0, help="(d): ramp from -40 °C to this only")
    parser.add_argument(
        "--parallel",
        choices=["default", "on", "off"],
        default="default",
        help="[measure] parallel: default = on for (c) only; on/off for every stepped mode",
    )
    args = parser.parse_args(argv)
    folder = args.keep or Path(tempfile.mkdtemp(prefix="campaign_time_"))
    folder.mkdir(parents=True, exist_ok=True)
    outcomes = []
    print(
        f"{'mode':<24} {'seed':>8} {'lab time':>10} {'pts/dev':>7} {'RMS err':>8} {'worst':>7} {'<0.3%':>6} "
        f"{'cover':>6} {'wall':>6}"
    )
    for seed in hidden_seeds(args.seeds, args.first_seed):
        for mode in args.modes:
            o = run_one(mode, seed, args.temperatures, folder, PARALLEL[args.parallel], args.ramp_stop)
            outcomes.append(o)
            print(
                f"({mode}) {MODES[mode]:<20} {seed:>8} {o.lab_time_s / 3600:8.2f} h {o.points_per_device:7.1f} "
                f"{100 * o.rms_error:7.3f}% {100 * o.worst_error:6.3f}% {100 * o.within_0p3:5.0f}% "
                f"{100 * o.coverage:5.0f}% {o.wall_s:5.0f}s",
                flush=True,
            )
    by_mode = {m: [o for o in outcomes if o.mode == m] for m in args.modes}
    if "b" in by_mode:
        base = np.mean([o.lab_time_s for o in by_mode["b"]])
        base_rms = np.mean([o.rms_error for o in by_mode["b"]])
        for m in ("a", "c", "d"):
            if m in by_mode:
                ratio = np.mean([o.lab_time_s for o in by_mode[m]]) / base
                rms = np.mean([o.rms_error for o in by_mode[m]])
                print(f"({m}) lab time {ratio:.2f}x (b); RMS error {100 * rms:.3f}% vs {100 * base_rms:.3f}%")
    print(f"run files in {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

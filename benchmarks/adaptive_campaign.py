"""Adaptive campaigns versus the paper's fixed grids (labq issue 19), on the simulated lab's hidden truth.

    .venv/bin/python benchmarks/adaptive_campaign.py [--seeds 5] [--only pressure|temperature] [--out DIR]

Per hidden seed and test: run the paper's fixed grid (`paper_2018_pressure` / `paper_2018_temperature`),
calibrate its points (extra loss x and gas scale s, the calibration's fit with its prior on s), then run
the adaptive protocol with the fixed grid's σ of each parameter as its absolute targets and the fixed
grid's lab time as its budget. Reported: lab time and points of each, the ratio, whether the targets were
met, and whether the truth lies within 2σ. Everything runs in process on the virtual clock.

The truth of s is the one the calibration can see: the hidden gas scale times what the gauge's hidden
error does to the model's gas damping (at each point, its value at the true pressure over that at the
reading — 1/k in the free-molecular regime for a gauge reading k·P, see labq/report/calibrate.py — averaged
with the point's weight in the fit of s); a sealed package has no gauge: there it is the hidden scale.
Goal (issue 19): the fixed grid's precision in ≤ 1/3 of its lab time, truth within 2σ in ≥ 90 % of seeds.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from labq.protocol import load_protocol, parse_protocol
from labq.resources import builtin
from labq.runner import execute, prepare
from labq.runner.adaptive import AdaptiveChooser, loss_terms, observation_of
from labq.store import open_run

PARAMETERS = ("extra_inverse_q", "air_scale")
TESTS = {"pressure": "paper_2018_pressure", "temperature": "paper_2018_temperature"}
REPEAT_CORRELATION_S: float | None = None  # --repeat-correlation-s: override the shipped protocol's


def run(protocol, seed: int, out: Path):
    prepared = prepare(protocol, builtin("bench", "sim"), seed=seed)
    summary = execute(prepared, out, handle_signals=False)
    return prepared, summary


def calibration(run_path: Path, adaptive_protocol, prepared):
    """Per DUT: (values, σ) of x and s from the run's points, and the truth the calibration can see."""
    r = open_run(run_path)
    observations = [observation_of(row) for row in r.points.itertuples()]
    chooser = AdaptiveChooser(adaptive_protocol, prepared.bench_spec, prepared.wiring, observations=observations)
    truth = r.truth_table
    points = r.points
    out = {}
    for dut in adaptive_protocol.duts:
        f = chooser.fit(dut, "drive")
        idx = set(points[points.device == dut]["index"])
        mine = truth[truth.point_index.isin(idx)]
        value = {q: float(mine[mine.quantity == q].value.mean()) for q in ("extra_inverse_q", "air_scale")}
        if prepared.wiring[dut].package == "open":
            value["air_scale"] *= gauge_factor(mine, points[points.device == dut], prepared.wiring[dut])
        out[dut] = (f.values, f.full_sigmas, value)
    return out, sum(o.duration_s for o in observations), len(observations)


def gauge_factor(truth, points, wiring) -> float:
    """How the gauge's error scales the gas damping the calibration sees: per point the model's gas damping
    at the true pressure over that at the reading, averaged with each point's weight in the fit of s."""
    p_true = truth[truth.quantity == "pressure_pa"].set_index("point_index").value
    rows = points.set_index("index").loc[p_true.index]
    ok = np.isfinite(rows.q.to_numpy()) & (rows.q.to_numpy() > 0)
    t = rows.temperature_c.to_numpy()[ok]
    _, air_true = loss_terms(wiring, "drive", t, p_true.to_numpy()[ok])
    inv_i, air_read = loss_terms(wiring, "drive", t, rows.pressure_pa.to_numpy()[ok])
    sigma = (rows.q_sigma / rows.q).to_numpy()[ok]
    weight = (air_read / (inv_i + air_read) / sigma) ** 2
    return float(np.sum(weight * air_true / air_read) / np.sum(weight))


def adaptive_text(name: str, targets: dict[str, float], budget_s: float) -> str:
    """The shipped adaptive protocol with the fixed grid's σ as absolute targets and its lab time as budget."""
    text = builtin("protocol", f"{name}_adaptive").read_text(encoding="utf-8")
    head = text[: text.index("[adaptive]")]
    shipped = load_protocol(builtin("protocol", f"{name}_adaptive")).adaptive
    correlation_s = REPEAT_CORRELATION_S if REPEAT_CORRELATION_S is not None else shipped.repeat_correlation_s
    lines = [
        "[adaptive]",
        'parameters = ["extra_inverse_q", "air_scale"]',
        f"budget_s = {budget_s:.1f}",
        f"repeat_correlation_s = {correlation_s:g}",
        "[adaptive.target]",
    ] + [f"{k} = {v:.6g}" for k, v in targets.items()]
    return head + "\n".join(lines) + "\n"


def one(test: str, seed: int, folder: Path) -> dict:
    name = TESTS[test]
    fixed_protocol = load_protocol(builtin("protocol", name))
    shipped = load_protocol(builtin("protocol", f"{name}_adaptive"))
    if REPEAT_CORRELATION_S is not None:  # calibrate as the campaign judged its σ
        spec = dataclasses.replace(shipped.adaptive, repeat_correlation_s=REPEAT_CORRELATION_S)
        shipped = dataclasses.replace(shipped, adaptive=spec)
    t0 = time.perf_counter()
    prepared, _ = run(fixed_protocol, seed, folder / f"{test}-{seed}-fixed.h5")
    fixed, fixed_s, fixed_n = calibration(folder / f"{test}-{seed}-fixed.h5", shipped, prepared)
    # the adaptive targets: the worst (largest) σ of the fixed grid over the DUTs, per parameter
    targets = {p: max(fixed[d][1][p] for d in fixed) for p in PARAMETERS}
    text = adaptive_text(name, targets, fixed_s)
    protocol = parse_protocol(text, f"{name}_adaptive (targets from the fixed grid, seed {seed})")
    path = folder / f"{test}-{seed}-adaptive.h5"
    prepared_a, summary = run(protocol, seed, path)
    adaptive, adaptive_s, adaptive_n = calibration(path, shipped, prepared_a)

    def within(result: dict) -> bool:
        return all(abs(v[p] - tr[p]) <= 2 * s[p] for v, s, tr in result.values() for p in PARAMETERS)

    met = all(adaptive[d][1][p] <= targets[p] * (1 + 1e-9) for d in adaptive for p in PARAMETERS)
    return {
        "test": test,
        "seed": seed,
        "fixed_s": fixed_s,
        "fixed_n": fixed_n,
        "adaptive_s": adaptive_s,
        "adaptive_n": adaptive_n,
        "ratio": adaptive_s / fixed_s,
        "met": met,
        "stop": summary.adaptive_stop,
        "fixed_truth": within(fixed),
        "adaptive_truth": within(adaptive),
        "targets": targets,
        "wall_s": time.perf_counter() - t0,
        "fixed": fixed,
        "adaptive": adaptive,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--only", choices=sorted(TESTS))
    parser.add_argument("--out", type=Path, default=None, help="keep the run files here")
    parser.add_argument("--repeat-correlation-s", type=float, default=None, help="override [adaptive]'s")
    args = parser.parse_args()
    global REPEAT_CORRELATION_S
    REPEAT_CORRELATION_S = args.repeat_correlation_s
    folder = args.out or Path(tempfile.mkdtemp(prefix="labq-adaptive-"))
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    print(
        f"{'test':<12}{'seed':>5} {'fixed h':>8} {'pts':>4} {'adapt h':>8} {'pts':>4} {'ratio':>6} "
        f"{'met':>4} {'truth2σ fixed/adapt':>20} {'wall s':>7}  stop"
    )
    for test in [args.only] if args.only else list(TESTS):
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            r = one(test, seed, folder)
            rows.append(r)
            print(
                f"{test:<12}{seed:>5} {r['fixed_s'] / 3600:>8.2f} {r['fixed_n']:>4} {r['adaptive_s'] / 3600:>8.2f} "
                f"{r['adaptive_n']:>4} {r['ratio']:>6.2f} {'yes' if r['met'] else 'no':>4} "
                f"{str(r['fixed_truth']) + '/' + str(r['adaptive_truth']):>20} {r['wall_s']:>7.0f}  "
                f"{re.sub(r'[:(].*', '', r['stop'])}",
                flush=True,
            )
            for dut, (v, s, tr) in r["adaptive"].items():
                fv, fs, _ = r["fixed"][dut]
                print(
                    "      "
                    + dut
                    + "  "
                    + "  ".join(
                        f"{p}: fixed {fv[p]:.5g}±{fs[p]:.2g} adaptive {v[p]:.5g}±{s[p]:.2g} truth {tr[p]:.5g}"
                        for p in PARAMETERS
                    )
                )
    print()
    for test in dict.fromkeys(r["test"] for r in rows):
        mine = [r for r in rows if r["test"] == test]
        ratios = sorted(r["ratio"] for r in mine)
        median = ratios[len(ratios) // 2]
        print(
            f"{test}: {len(mine)} seeds; adaptive/fixed lab time median {median:.2f} (max {max(ratios):.2f}); "
            f"targets met {sum(r['met'] for r in mine)}/{len(mine)}; truth within 2σ: adaptive "
            f"{sum(r['adaptive_truth'] for r in mine)}/{len(mine)}, fixed {sum(r['fixed_truth'] for r in mine)}"
            f"/{len(mine)}"
        )
    print(f"run files in {folder}", file=sys.stderr)
    _ = math


if __name__ == "__main__":
    main()

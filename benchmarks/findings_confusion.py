"""Does `labq report` name the model-form deviation the simulated world has? A confusion table.

For each case (no deviation, then each deviation of labq.sim_instruments.world.deviations switched on
alone in `[simulation.model_form]`) and each seed, three short campaigns run in process on the simulated
lab (real drivers, emulators, virtual clock) with the same DUT names, so each device's runs form one
report group, as the paper's devices were measured sealed and then opened:

    sealed   the DUTs sealed (half at 10 Pa, half at 3 Pa), temperatures −40, −15, 10, 35, 60 °C
    plateau  the DUTs opened, on the vacuum plateau (0.05 Pa), at −40, 10, 60 °C
    pressure the DUTs opened at 20 °C, 0.05 … 3000 Pa (10 pressures)

every point at two drive levels (0.25 and 1 V), each temperature held 600 s and f0 drifting less than
0.1 ppm/min before the first point (`--hold-s`, `--drift-ppm-per-min`): with the protocols' default
1 ppm/min a ring-down at Q ≈ 1.5e5 (a 60 s record) is read while f0 still chirps by 15 % of a linewidth, and
its Q is off by up to 0.75 % with the sign of the drift, ~4× its stated σ, which the trend tests take for
a temperature dependence (two of four trials without a deviation named one at 300 s / 1 ppm/min).
Then the report's findings are read from the three run
files (`labq.report.scoring.findings_of`, what `labq report` lists) and each DUT is one trial: the
kinds it names with p < 0.01 are counted per injected case (`confusion_table`).

    .venv/bin/python benchmarks/findings_confusion.py [--seeds 1 2] [--duts 2] [--cases none duffing]
        [--jobs 2] [--keep DIR]
    .venv/bin/python benchmarks/findings_confusion.py --rescore DIR   # the findings of kept run files again
    .venv/bin/python benchmarks/findings_confusion.py --synthetic 200 [--noise 0.01]  # labq.report.synthetic

Prints the table, the expected kind per case, the hit rate and the wrong-kind rate; asserts nothing.
`--rescore` reads the `CASE-SEED/` directories a `--keep` run left and scores them with the report code
as it is now (the campaigns take minutes each; the findings seconds). `--synthetic N` scores N seeds
(1000 …) per deviation of the synthetic tables of docs/report.md instead of simulated campaigns.
"""

from __future__ import annotations

import argparse
import re
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

DEVICE = "data/devices/mcvg_2018.toml"
DRIVES_V = "[0.25, 1.0]"
# case -> ([simulation.model_form] lines, the kind the report should name)
CASES: dict[str, tuple[str, str | None]] = {
    "none": ("", None),
    "temperature_loss": ('temperature_loss = "activated"', "temperature_trend"),
    "squeeze_film": ("squeeze_film = true", "pressure_shape"),
    "gas_shape_stokes": ('gas_shape = "stokes"', "pressure_shape"),
    "gas_shape_transition": ('gas_shape = "transition"', "pressure_shape"),
    "duffing": ("duffing = true", "amplitude_dependence"),
    "gas_density": ("gas_density = true", "gas_density"),
}

BENCH_HEAD = """
[bench]
name = "findings benchmark ({package})"
clock = "virtual"
seed = {seed}

[simulation]
seed = {seed}
[simulation.chamber]
initial_c = 20.0
[simulation.model_form]
{form}

[instruments.chamber]
driver = "watlow_f4"
port = "labqsim://chamber"
baudrate = 9600
[instruments.chamber.limits]
temperature_c = [-45.0, 90.0]
"""
OPEN_INSTRUMENTS = """
[instruments.gauge]
driver = "tpg36x"
port = "labqsim://gauge"
baudrate = 9600
channel = [1, 2]

[instruments.valve]
driver = "leak_valve"
resource = "TCPIP0::leakvalve.sim::5025::SOCKET"
visa_library = "@labq"
[instruments.valve.limits]
pressure_pa = [0.01, 3000.0]
"""
LOCKIN = """
[instruments.lockin{i}]
driver = "sr830"
resource = "GPIB0::{address}::INSTR"
visa_library = "@labq"
[instruments.lockin{i}.limits]
drive_v = [0.004, 1.0]

[duts.{dut}]
device = "{device}"
probe = "lockin{i}"
package = "{package}"
{sealing}
"""

PROTOCOLS = {
    "sealed": """
[protocol]
name = "bench_sealed_temperature"
duts = {duts}
package = "sealed"
[setpoints]
temperature_c = [-40.0, -15.0, 10.0, 35.0, 60.0]
[settle]
{settle}
[measure]
drive_v = {drives}
""",
    "plateau": """
[protocol]
name = "bench_open_temperature"
duts = {duts}
package = "open"
[setpoints]
temperature_c = [-40.0, 10.0, 60.0]
pressure_pa = [0.05]
[settle]
{settle}
[measure]
drive_v = {drives}
""",
    "pressure": """
[protocol]
name = "bench_open_pressure"
duts = {duts}
package = "open"
[setpoints]
temperature_c = [20.0]
pressure_pa = [0.05, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0]
[measure]
drive_v = {drives}
sweep_points = 41
[limits]
pressure_pa = [0.01, 5000.0]
""",
}


def dut_names(n: int) -> list[str]:
    return [f"gyro{i + 1}" for i in range(n)]


def bench_text(package: str, seed: int, form: str, duts: list[str]) -> str:
    parts = [BENCH_HEAD.format(package=package, seed=seed, form=form)]
    if package == "open":
        parts.append(OPEN_INSTRUMENTS)
    for i, dut in enumerate(duts, start=1):
        sealing = f"sealing_pressure_pa = {10.0 if i % 2 else 3.0}" if package == "sealed" else ""
        parts.append(LOCKIN.format(i=i, address=7 + i, dut=dut, device=DEVICE, package=package, sealing=sealing))
    return "".join(parts)


def run_campaign(
    case: str, seed: int, n_duts: int, workdir: Path, settle: str = "", extra_form: str = ""
) -> dict[str, Any]:
    """The three runs of one case and seed, then the report's findings per DUT."""
    from labq.protocol import parse_protocol
    from labq.report.scoring import findings_of, named_kinds
    from labq.runner.session import execute, prepare

    form = CASES[case][0] + ("\n" + extra_form if extra_form else "")
    duts = dut_names(n_duts)
    workdir.mkdir(parents=True, exist_ok=True)
    runs, lab_s, wall = [], 0.0, time.perf_counter()
    for name, text in PROTOCOLS.items():
        package = "sealed" if name == "sealed" else "open"
        bench = workdir / f"bench_{package}.toml"
        bench.write_text(bench_text(package, seed, form, duts), encoding="utf-8")
        protocol = parse_protocol(text.format(duts=duts, drives=DRIVES_V, settle=settle), f"{name}.toml")
        out = workdir / f"{name}.h5"
        if out.exists():
            out.unlink()
        prepared = prepare(protocol, bench)
        summary = execute(prepared, out, handle_signals=False)
        lab_s += float(getattr(summary, "lab_time_s", 0.0) or 0.0)
        runs.append(out)
    findings = findings_of(runs)
    return {
        "case": case,
        "seed": seed,
        "named": {d: sorted(named_kinds(findings, device=d)) for d in duts},
        "findings": findings,
        "wall_s": time.perf_counter() - wall,
    }


def _job(args: tuple[str, int, int, str, str, str]) -> dict[str, Any]:
    case, seed, n_duts, root, settle, extra_form = args
    return run_campaign(case, seed, n_duts, Path(root) / f"{case}-{seed}", settle, extra_form)


def _wrong(kinds: list[str], expected: str | None) -> list[str]:
    return [k for k in kinds if k not in ("extra_loss", "gas_scale") and k != expected]


def _print_trials(r: dict[str, Any], details: bool) -> None:
    expected = CASES[r["case"]][1]
    for dut, kinds in r["named"].items():
        others = _wrong(kinds, expected)
        print(
            f"{r['case']:22s} seed {r['seed']} {dut}: named {', '.join(kinds) or '-'}"
            f"{'  WRONG: ' + ', '.join(others) if others else ''}  ({r['wall_s']:.0f} s)",
            flush=True,
        )
        if details:
            for f in r["findings"]:
                if f["device"] == dut and f["kind"] not in ("extra_loss", "gas_scale"):
                    print(f"    {f['kind']:22s} p = {f['p_value']}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--duts", type=int, default=2, help="DUTs per bench (each one trial)")
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--keep", type=Path, default=None, help="keep the run files under this directory")
    ap.add_argument("--details", action="store_true", help="print every finding's p-value")
    ap.add_argument("--hold-s", type=float, default=600.0, help="temperature hold before the first point")
    ap.add_argument("--drift-ppm-per-min", type=float, default=0.1, help="f0 drift allowed before measuring")
    ap.add_argument(
        "--form",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="more [simulation.model_form] lines, e.g. temperature_loss_inverse_q=5e-7",
    )
    ap.add_argument("--rescore", type=Path, default=None, help="score the CASE-SEED/ run files kept in DIR")
    ap.add_argument("--synthetic", type=int, default=0, metavar="N", help="score N synthetic tables per deviation")
    ap.add_argument("--noise", type=float, default=0.01, help="--synthetic: relative noise of Q")
    ap.add_argument("--sealed-only", action="store_true", help="--synthetic: the sealed sweep alone")
    args = ap.parse_args()

    if args.synthetic:
        synthetic(args.synthetic, args.noise, args.sealed_only)
        return
    if args.rescore is not None:
        rescore(args.rescore, args.cases, args.details)
        return

    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        root = str(args.keep or tmp)
        settle = f"temperature_hold_s = {args.hold_s}\ndrift_ppm_per_min = {args.drift_ppm_per_min}"
        extra_form = "\n".join(args.form)
        jobs = [(c, s, args.duts, root, settle, extra_form) for s in args.seeds for c in args.cases]  # cases first
        results = []
        with ProcessPoolExecutor(max(1, args.jobs)) as pool:
            for future in as_completed([pool.submit(_job, j) for j in jobs]):
                r = future.result()
                results.append(r)
                _print_trials(r, args.details)
    summarise(results, args.cases)
    print(f"wall time {time.perf_counter() - start:.0f} s ({len(results)} campaigns, --jobs {args.jobs})")


def rescore(root: Path, cases: list[str], details: bool) -> None:
    """The findings of the run files a `--keep` run left under `root`, with the report code as it is now."""
    from labq.report.scoring import findings_of, named_kinds

    results = []
    for d in sorted(root.iterdir()):
        case, _, seed = d.name.rpartition("-")
        runs = [d / f"{name}.h5" for name in PROTOCOLS]
        if case not in cases or not all(r.exists() for r in runs):
            continue
        findings = findings_of(runs)
        duts = re.findall(r"^\[duts\.(\w+)\]", (d / "bench_sealed.toml").read_text(encoding="utf-8"), re.M)
        named = {dut: sorted(named_kinds(findings, device=dut)) for dut in duts}
        r = {"case": case, "seed": int(seed), "named": named, "findings": findings, "wall_s": 0.0}
        results.append(r)
        _print_trials(r, details)
    summarise(results, cases)


def synthetic(n: int, noise: float, sealed_only: bool) -> None:
    """The confusion table of labq.report.synthetic's tables (seeds 1000 … 1000 + n − 1)."""
    from labq.model import load_device
    from labq.report.scoring import confusion_table, named_kinds
    from labq.report.synthetic import DEVIATIONS, EXPECTED_KIND, SEALED_ONLY_DESIGN, diagnose_synthetic

    device = load_device(DEVICE)
    kwargs: dict[str, Any] = {"noise": noise}
    if sealed_only:
        kwargs["design"] = SEALED_ONLY_DESIGN
    outcomes: dict[str | None, list[set[str]]] = {}
    start = time.perf_counter()
    for deviation in DEVIATIONS:
        label = deviation if deviation != "squeeze_film" else f"squeeze_film → {EXPECTED_KIND[deviation]}"
        outcomes[label] = [named_kinds(diagnose_synthetic(device, deviation, 1000 + s, **kwargs)) for s in range(n)]
    print(confusion_table(outcomes))
    print(
        f"{n} seeds per row, noise {noise:g}{', sealed sweep alone' if sealed_only else ''}; "
        f"{time.perf_counter() - start:.0f} s"
    )


def summarise(results: list[dict[str, Any]], cases: list[str]) -> None:
    from labq.report.scoring import confusion_table

    outcomes: dict[str | None, list[set[str]]] = {}
    hits = total = wrong = 0
    for r in sorted(results, key=lambda r: (list(CASES).index(r["case"]), r["seed"])):
        expected = CASES[r["case"]][1]
        for kinds in r["named"].values():
            outcomes.setdefault(r["case"], []).append(set(kinds))
            total += 1
            hits += expected is None or expected in kinds
            wrong += bool(_wrong(kinds, expected))
    print()
    print(confusion_table(outcomes))
    print()
    print("expected: " + "; ".join(f"{c} -> {CASES[c][1] or 'only extra_loss/gas_scale'}" for c in cases))
    print(f"trials {total}: right kind named {hits}/{total}; a wrong model-form kind named in {wrong}/{total}")


if __name__ == "__main__":
    main()

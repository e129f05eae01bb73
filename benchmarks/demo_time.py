"""Wall and CPU time of `labq demo` (the README's main job), run as a user runs it.

Each repeat runs `labq demo --quiet --out DIR` in a fresh temporary folder as its own process (with its
second process for the pressure test) and takes the wall time around it and the CPU time of the
processes it waited for (user + system, from the operating system's accounting of finished children).

Run: `.venv/bin/python benchmarks/demo_time.py [--repeats N]` (labq issue 13: goal ≤ 20 s wall on a 2-core
machine).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def one_demo(folder: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one `labq demo` into `folder`."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "labq", "demo", "--quiet", "--out", str(folder)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    walls, cpus = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            wall, cpu = one_demo(Path(tmp) / f"demo{k}")
            walls.append(wall)
            cpus.append(cpu)
            print(f"run {k + 1}: {wall:.1f} s wall, {cpu:.1f} s CPU", flush=True)
    print(
        f"labq demo on {os.cpu_count()} cores, {args.repeats} runs: wall median {statistics.median(walls):.1f} s "
        f"(min {min(walls):.1f}, max {max(walls):.1f}), CPU median {statistics.median(cpus):.1f} s"
    )


if __name__ == "__main__":
    main()

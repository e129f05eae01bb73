"""What it costs to store one point: a 1601-point frequency response plus a 10,000-sample ring-down,
two fits and simulation truth, flushes and commit included (goal: at most 5 ms a point).

    .venv/bin/python benchmarks/store_speed.py [POINTS [REPEATS]]

Prints, with fdatasync (`durable=True`, the default: survives a power cut) and without (survives a
killed process), the median, 95th percentile and worst per-point `append` time, the mean (growth included),
the throughput and the file size per point. The file is written on the repository's disk.

Then the same appends while someone watches the file from another process (the writer must not notice
beyond noise): a `labq.store.follow.Follower` polling every 0.2 s (the most `labq watch` reads, however
many pages ask), and
`labq watch` serving a page whose requests come 4 times a second (state.json, and both figures whenever
the points changed: drawing them takes CPU from the writer on a small machine).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from store_kill_writer import FR_POINTS, RD_SAMPLES, sample_metadata, sample_point

from labq.store import RunWriter, open_run

# A watcher in its own process: follows PATH until its stdin closes, then prints what it did.
FOLLOWER = """
import sys, threading, time
from labq.store.follow import Follower
follower, polls, done = Follower(sys.argv[1]), 0, threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
print("ready", flush=True)
while not done.is_set():
    snap = follower.poll(); polls += 1; time.sleep(0.2)
snap = follower.poll()
print(f"{polls} polls, {snap.torn_reads} torn reads retried, {snap.failed_polls} polls kept the last view")
"""
# A page's requests against `labq watch` at URL, 4 a second, until stdin closes.
PAGE = """
import json, sys, threading, time, urllib.request
url, polls, figures, seen, done = sys.argv[1], 0, 0, None, threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
ready = False
while not done.is_set():
    state = json.load(urllib.request.urlopen(url + "state.json")); polls += 1
    if state["figures"] != seen:
        seen = state["figures"]
        for name in ("conditions", "q"):
            urllib.request.urlopen(f"{url}figure/{name}.svg?v={seen}").read(); figures += 1
    if not ready:
        print("ready", flush=True); ready = True
    time.sleep(0.25)
print(f"{polls} state polls, {figures} figures drawn")
"""
WATCHERS = {
    "": "no watcher",
    "follower": "a Follower polling every 0.2 s",
    "page": "labq watch + a page asking 4x/s",
}


def main(n_points: int = 500, repeats: int = 3) -> None:
    points = [sample_point(i) for i in range(n_points)]  # built before timing: only storage is timed
    for durable in (True, False):
        measure(points, durable)
        medians: dict[str, list[float]] = {kind: [] for kind in WATCHERS}
        notes: dict[str, str] = {}
        for _ in range(repeats):  # interleaved, so the machine's own load falls on every case alike
            for kind in WATCHERS:
                ms, notes[kind] = measure(points, durable, kind, report=False)
                medians[kind].append(float(np.median(ms)))
        print(f"  median append over {repeats} interleaved runs each (min..max of the runs' medians):")
        base = float(np.median(medians[""]))
        for kind, label in WATCHERS.items():
            m = float(np.median(medians[kind]))
            note = f"; watcher: {notes[kind]}" if notes[kind] else ""
            print(
                f"    {label:<34} {m:6.2f} ms ({min(medians[kind]):.2f}..{max(medians[kind]):.2f}), "
                f"{m / base:.2f}x{note}"
            )


def measure(points: list, durable: bool, watcher: str = "", report: bool = True) -> tuple[np.ndarray, str]:
    n_points = len(points)
    with tempfile.TemporaryDirectory(dir=Path(__file__).resolve().parent) as tmp:  # on the repo's disk
        path = Path(tmp) / "bench.h5"
        t0 = time.perf_counter()
        writer = RunWriter.create(path, sample_metadata(n_plan=n_points), durable=durable)
        create_ms = (time.perf_counter() - t0) * 1e3
        watching = _start_watcher(watcher, path)
        times = np.empty(n_points)
        for i, point in enumerate(points):
            t = time.perf_counter()
            writer.append(point)
            times[i] = time.perf_counter() - t
        writer.close()
        note = _stop_watcher(watching)
        if not report:
            return times * 1e3, note
        size = path.stat().st_size
        t = time.perf_counter()
        run = open_run(path)
        open_ms = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        for i in range(min(n_points, 100)):
            run.trace(i)
        trace_ms = (time.perf_counter() - t) * 1e3 / min(n_points, 100)
    ms = times * 1e3
    payload = FR_POINTS * (8 + 16 + 8) + RD_SAMPLES * (8 + 16)
    sync = "flush + fdatasync (durable=True, the default)" if durable else "flush only (durable=False)"
    goal = "(the disk's sync time on top of the flush)" if durable else "(goal, flush included: <= 5 ms)"
    print(
        f"store_speed: {n_points} points, each {FR_POINTS}-point frequency response + {RD_SAMPLES}-sample "
        f"ring-down ({payload / 1e3:.0f} kB of traces), 2 fits, truth; commit with 2 x {sync}"
    )
    print(
        f"  append per point: median {np.median(ms):.2f} ms, p95 {np.percentile(ms, 95):.2f} ms, "
        f"max {ms.max():.2f} ms, mean {ms.mean():.2f} ms {goal}"
    )
    print(f"  throughput {n_points / times.sum():.0f} points/s, {payload * n_points / times.sum() / 1e6:.0f} MB/s")
    print(f"  create {create_ms:.1f} ms; file {size / 1e6:.1f} MB ({size / n_points / 1e3:.0f} kB/point)")
    print(f"  open_run {open_ms:.1f} ms; trace(i) {trace_ms:.2f} ms each (checksum verified)")
    return ms, ""


def _start_watcher(kind: str, path: Path) -> list[subprocess.Popen]:
    if not kind:
        return []
    pipes = {"stdin": subprocess.PIPE, "stdout": subprocess.PIPE, "text": True}
    if kind == "follower":
        procs = [subprocess.Popen([sys.executable, "-c", FOLLOWER, str(path)], **pipes)]
    else:
        server = subprocess.Popen([sys.executable, "-m", "labq", "watch", str(path), "--port", "0"], **pipes)
        url = server.stdout.readline().split(" on ", 1)[1].split()[0]
        procs = [subprocess.Popen([sys.executable, "-c", PAGE, url], **pipes), server]
    # the watcher's start-up (imports, the first read, matplotlib's first figures) is not the writer's cost
    assert procs[0].stdout.readline().strip() == "ready"
    return procs


def _stop_watcher(procs: list[subprocess.Popen]) -> str:
    if not procs:
        return ""
    note = procs[0].communicate(timeout=120)[0].strip()
    for proc in procs[1:]:
        proc.terminate()
        proc.wait(timeout=30)
    return note


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))

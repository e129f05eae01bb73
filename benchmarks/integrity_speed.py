"""What checking a run file's integrity costs: the summary checksums every open does, the full trace
verification of `labq show --verify`, and a resume (which verifies everything before it continues).

    .venv/bin/python benchmarks/integrity_speed.py [POINTS]        (default 300)

Each point is a 1601-point frequency response plus a 10,000-sample ring-down (0.29 MB of traces), two
fits and simulation truth, as in `store_speed.py`. Prints the time to open the file with and without the
summary checks (the difference is their cost), to verify every trace, and to reopen it for writing.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from store_kill_writer import sample_metadata, sample_point

import labq.store.reader as reader
from labq.store import RunWriter, open_run
from labq.store.integrity import Selection


def _best_of(repeat: int, action) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        action()
        best = min(best, time.perf_counter() - t)
    return best


def main(n_points: int = 300) -> None:
    with tempfile.TemporaryDirectory(dir=Path(__file__).resolve().parent) as tmp:  # on the repo's disk
        path = Path(tmp) / "bench.h5"
        with RunWriter.create(path, sample_metadata(n_plan=n_points + 1), durable=False) as w:
            for i in range(n_points):
                w.append(sample_point(i))
        size_mb = path.stat().st_size / 1e6
        checked = _best_of(5, lambda: open_run(path))
        real_select = reader.select
        reader.select = lambda rows, *_: Selection(rows, (), False)  # as before schema 2: no summary check
        try:
            unchecked = _best_of(5, lambda: open_run(path))
        finally:
            reader.select = real_select
        run = open_run(path)
        verify = _best_of(3, run.verify)
        resume = _best_of(3, lambda: RunWriter.resume(path, durable=False).close())
    per_point_us = (checked - unchecked) / n_points * 1e6
    print(f"integrity_speed: {n_points} points, {size_mb:.0f} MB file")
    print(
        f"  open (summary checks of every point): {checked * 1e3:.1f} ms; without the checks "
        f"{unchecked * 1e3:.1f} ms: {per_point_us:.1f} us a point"
    )
    print(
        f"  verify every trace (labq show --verify): {verify * 1e3:.0f} ms ({size_mb / verify:.0f} MB/s, "
        f"{verify / n_points * 1e3:.2f} ms a point)"
    )
    print(f"  reopen for writing (resume: summaries and traces verified): {resume * 1e3:.0f} ms")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:]))

"""How soon `labq watch` shows a newly stored point: from the writer's commit to the page showing it.

    .venv/bin/python benchmarks/watch_latency.py [POINTS [SPACING_S]]      (default 10 points, 4 s apart)

A writer in its own process stores a point every SPACING_S seconds (a real run stores one every minute
or more) and notes when each `append` returned. `labq watch` serves the file; the page, in headless
Chromium (Debian's `chromium`), is read every 20 ms for its point count and for its Q figure being
replaced. Without Chromium, only the state document is timed, asked for every 20 ms over HTTP.
Prints the median and worst delay for the count, for the figure, and for `state.json` alone.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from chromium import Chromium, chromium_binary

ROOT = Path(__file__).resolve().parent.parent

WRITER = """
import sys, time
sys.path.insert(0, sys.argv[4])
from store_kill_writer import sample_metadata, sample_point
from labq.store import RunWriter
path, n, spacing = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
writer = RunWriter.create(path, sample_metadata(n_plan=n))
print("ready", flush=True)
sys.stdin.readline()
for i in range(n):
    time.sleep(spacing)
    writer.append(sample_point(i))
    print(i + 1, time.time(), flush=True)
writer.close()
"""


def main(n_points: int = 10, spacing_s: float = 4.0) -> None:
    with tempfile.TemporaryDirectory(dir=ROOT / "benchmarks") as tmp:
        path = Path(tmp) / "watched.h5"
        writer = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(path), str(n_points), str(spacing_s), str(ROOT / "tests")],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert writer.stdout.readline().strip() == "ready"
        server = subprocess.Popen(
            [sys.executable, "-m", "labq", "watch", str(path), "--port", "0"],
            stdout=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        url = server.stdout.readline().split(" on ", 1)[1].split()[0]
        try:
            if chromium_binary():
                with Chromium.start(Path(tmp)) as browser:
                    page = browser.open(url)
                    time.sleep(3.0)  # loaded, first figures drawn
                    seen = follow_page(page, writer, n_points)
            else:
                print("watch_latency: no chromium (apt-get install -y chromium): timing state.json only")
                seen = follow_state(url, writer, n_points)
        finally:
            server.terminate()
            server.wait(timeout=30)
            if writer.poll() is None:
                writer.kill()
    commits, shown = seen
    print(f"watch_latency: {n_points} points stored {spacing_s:g} s apart, the page polling state.json every 1 s")
    for what, times in shown.items():
        delay = np.array([times[k] - commits[k] for k in commits if k in times])
        if len(delay):
            print(f"  {what:<34} median {np.median(delay):.2f} s, max {delay.max():.2f} s ({len(delay)} points)")


def follow_page(page, writer, n: int) -> tuple[dict[int, float], dict[str, dict[int, float]]]:
    """Commit times, and when the page first showed each count and replaced its Q figure after it."""
    commits, count_at, figure_at, state_at = {}, {}, {}, {}
    url = page.evaluate("location.href")
    writer.stdin.write("go\n")
    writer.stdin.flush()
    last_src, pending = page.evaluate("document.getElementById('fig-q').src"), []
    import selectors

    sel = selectors.DefaultSelector()
    sel.register(writer.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + 600
    while (len(commits) < n or n not in count_at or pending) and time.monotonic() < deadline:
        for _ in sel.select(timeout=0):
            line = writer.stdout.readline().split()
            if not line:  # the writer is done
                sel.unregister(writer.stdout)
                break
            commits[int(line[0])] = float(line[1])
            pending.append(int(line[0]))
        now = time.time()
        count = int(page.evaluate("Number(document.getElementById('stored').textContent)"))
        count_at.setdefault(count, now)
        state = json.load(urllib.request.urlopen(url + "state.json"))
        state_at.setdefault(state["progress"]["stored"], time.time())
        src = page.evaluate("(i => i.complete ? i.src : '')(document.getElementById('fig-q'))")
        if src and src != last_src:
            last_src = src
            for k in pending:
                figure_at[k] = now
            pending = []
        time.sleep(0.02)
    return commits, {"page count": count_at, "page Q figure": figure_at, "state.json (asked every 20 ms)": state_at}


def follow_state(url: str, writer, n: int) -> tuple[dict[int, float], dict[str, dict[int, float]]]:
    import selectors

    commits, state_at = {}, {}
    writer.stdin.write("go\n")
    writer.stdin.flush()
    sel = selectors.DefaultSelector()
    sel.register(writer.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + 600
    while n not in state_at and time.monotonic() < deadline:
        for _ in sel.select(timeout=0):
            line = writer.stdout.readline().split()
            if not line:
                sel.unregister(writer.stdout)
                break
            commits[int(line[0])] = float(line[1])
        state = json.load(urllib.request.urlopen(url + "state.json"))
        state_at.setdefault(state["progress"]["stored"], time.time())
        time.sleep(0.02)
    return commits, {"state.json (asked every 20 ms)": state_at}


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10, float(sys.argv[2]) if len(sys.argv) > 2 else 4.0)

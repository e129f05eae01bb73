"""`kill -9` at seeded random moments (start-up included), with HDF5's file locking off, then resume: every
planned point exactly once, every stored point intact, Q as an uninterrupted run measures it, and nothing
left beside the file once the run is done."""

from __future__ import annotations

import math
import os
import random
import signal
import subprocess
import sys
import time

from abuse_support import FULL, REPO, SIM

from labq.store import open_run

KILLS = 12 if FULL else 3


def _start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "labq", "run", *args, "--quiet"],
        cwd=REPO,
        env={**os.environ, "HDF5_USE_FILE_LOCKING": "FALSE"},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_kill_nine_at_random_moments_then_resume(tmp_path, tiny_protocol, pristine_run):
    out = tmp_path / "run.h5"
    fresh = [str(tiny_protocol), "--bench", str(SIM), "--out", str(out), "--seed", "5"]
    rng = random.Random(1815)
    kills = 0
    while kills < KILLS:
        proc = _start(["--resume", str(out)] if out.exists() else fresh)
        time.sleep(rng.uniform(0.2, 4.0))  # start-up is about a second: before, during and after points
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            kills += 1
        proc.wait(timeout=120)
        if out.exists():  # whatever the moment, what is stored is intact and unique
            run = open_run(out)
            assert run.verify() == [] and not run.damaged
            assert len(run.points) == len(set(run.points["index"]))
        if proc.returncode == 0:
            break
    for _ in range(3):
        if out.exists() and len(open_run(out).completed) == 2:
            break
        proc = _start(["--resume", str(out)] if out.exists() else fresh)
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
    run, reference = open_run(out), open_run(pristine_run)
    assert sorted(run.completed) == [0, 1] and run.verify() == []
    for index in (0, 1):
        q, q0 = run.fits(index)[0].q, reference.fits(index)[0].q
        assert math.isclose(q, q0, rel_tol=0.005), (index, q, q0)  # the audit's 0.5 %
    left = sorted(p.name for p in tmp_path.iterdir() if not p.name.endswith(".status.json"))  # the watchers' file
    assert left == ["run.h5"]  # no .creating, no lock left

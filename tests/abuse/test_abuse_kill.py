"""`kill -9` at seeded random moments (start-up included), with HDF5's file locking off, then resume: every
planned point exactly once, every stored point intact, Q as an uninterrupted run measures it, and nothing
left beside the file once the run is done.

A resumed session starts the simulated world afresh, so the protocol settles the package (its lag is
about 300 s) before measuring: after a 60 s hold the device is still moving, and its temperature, and so
its true Q, would depend on where the run was killed (0.4 % apart at 22 °C), not on the resume."""

from __future__ import annotations

import math
import os
import random
import signal
import subprocess
import sys
import time

from abuse_support import FULL, REPO, SIM, TINY_PROTOCOL

from labq.protocol import load_protocol
from labq.runner import execute, prepare
from labq.store import open_run

SETTLED = TINY_PROTOCOL.replace("temperature_hold_s = 60", "temperature_hold_s = 1800")  # 6 package lags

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


def test_kill_nine_at_random_moments_then_resume(tmp_path):
    protocol = tmp_path / "settled.toml"
    protocol.write_text(SETTLED)
    pristine_run = tmp_path / "reference" / "run.h5"
    pristine_run.parent.mkdir()
    execute(prepare(load_protocol(protocol), SIM, seed=5), pristine_run, handle_signals=False)
    out = tmp_path / "run.h5"
    fresh = [str(protocol), "--bench", str(SIM), "--out", str(out), "--seed", "5"]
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
        (fit,), (fit0,) = run.fits(index)[:1], reference.fits(index)[:1]
        # the audit's 0.5 %, or 5σ of the difference of two measurements where the noise is larger
        allowed = max(0.005 * fit0.q, 5.0 * math.hypot(fit.q_sigma, fit0.q_sigma))
        assert abs(fit.q - fit0.q) <= allowed, (index, fit.q, fit0.q, allowed)
    left = sorted(p.name for p in tmp_path.iterdir() if not p.name.endswith(".status.json"))  # the watchers' file
    assert left == ["reference", "run.h5", "settled.toml"]  # no .creating, no lock left

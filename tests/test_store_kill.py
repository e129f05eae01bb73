"""Crash safety: a writer killed with SIGKILL at random moments never loses a confirmed point.

20 kills over 5 run files (each created, then resumed and killed again three times), at a random moment
after the writer's imports (so also while it creates or resumes the file): after every kill the file
opens (or, killed before its creation finished, does not exist yet), every index the writer confirmed
before the kill is stored, and every stored point equals the one written, field by field and bit for
bit, and passes its checksum.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from store_kill_writer import sample_point

from labq.store import open_run

WRITER = Path(__file__).with_name("store_kill_writer.py")
KILLS = 20
ROUNDS_PER_FILE = 4


def _kill_at_random(path: Path, rng: random.Random) -> list[int]:
    """Start the writer, SIGKILL it at a random moment, return the indices it confirmed."""
    proc = subprocess.Popen(
        [sys.executable, str(WRITER), str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    try:
        start = proc.stdout.readline()
        time.sleep(rng.uniform(0.0, 0.25))  # while creating/resuming, or a few dozen points in, anywhere
    finally:
        os.kill(proc.pid, signal.SIGKILL)
    out, err = proc.communicate(timeout=30)
    assert start.strip() == "start", err
    assert proc.returncode == -signal.SIGKILL, err
    lines = out.splitlines()
    complete = lines if out.endswith("\n") else lines[:-1]  # a half-printed last line was not confirmed
    return [int(line) for line in complete if line != "ready"]


def _assert_same_point(run, index: int) -> None:
    got, want = run.point(index), sample_point(index)
    for name in (
        "index",
        "device",
        "mode",
        "repeat",
        "package",
        "gauge_status",
        "method",
        "status",
        "reasons",
        "error",
        "truth",
        "conditions",
        "started_utc",
        "fits",
    ):
        a, b = getattr(got, name), getattr(want, name)
        if name == "fits":
            assert [f.q for f in a] == [f.q for f in b]
        else:
            assert a == b, (index, name)
    for side in ("frequency_response", "ringdown"):
        a, b = getattr(got, side), getattr(want, side)
        for field in ("time_s", "frequency_hz", "response", "envelope"):
            if hasattr(b, field):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


@pytest.mark.slow
def test_sigkill_at_random_moments_loses_no_confirmed_point(tmp_path):
    rng = random.Random(20261213)
    intact = created_never = 0
    for kill in range(KILLS):
        path = tmp_path / f"run{kill // ROUNDS_PER_FILE}.h5"
        before = set(open_run(path).completed) if path.exists() else set()
        confirmed = _kill_at_random(path, rng)
        if not path.exists():  # killed while creating: the file was never renamed into place
            assert not before and not confirmed
            created_never += 1
            continue
        run = open_run(path)  # opens, every time
        stored = set(run.completed)
        assert before | set(confirmed) <= stored, f"kill {kill}: confirmed points missing"
        assert stored == set(range(len(stored))), f"kill {kill}: a gap in the stored points"
        assert run.verify() == [], f"kill {kill}: checksum failures"
        for index in stored - before:
            _assert_same_point(run, index)
        kinds = list(run.sessions["kind"])
        assert kinds[0] == "create" and set(kinds[1:]) <= {"resume"}
        intact += 1
    assert intact + created_never == KILLS

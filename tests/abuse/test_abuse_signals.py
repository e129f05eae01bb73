"""SIGINT and SIGTERM at every phase of a run (start-up, file creation, settling, measuring, storing a
point, making the bench safe, a long wait): the run stops, the bench is left safe (asserted on the
emulators: every SR830 at its 4 mV minimum, the chamber at its safe temperature), the file holds every
committed point intact, nothing half-made is left. And a driver whose safe step raises does not keep the
others from being made safe."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import pytest
from abuse_support import FULL, REPO, SIM, TINY_PROTOCOL

from labq.store import open_run

SIGNAL_RUN = Path(__file__).with_name("signal_run.py")
PHASES = ("open", "create", "settle", "measure", "store", "safe")
SR830_MIN_V = 0.004
SAFE_TEMPERATURE_C = 25.0  # data/benches/sim.toml

_rng = random.Random(2018)
_first = _rng.randrange(2)
CASES = [(p, s) for p in PHASES for s in ("INT", "TERM")] if FULL else [
    (p, ("INT", "TERM")[(i + _first) % 2]) for i, p in enumerate(PHASES)  # each phase once, both signals used
]  # fmt: skip


def _run(tmp_path: Path, phase: str, signal: str, *options: str, bench: Path = SIM, protocol: str = TINY_PROTOCOL):
    protocol_path = tmp_path / "protocol.toml"
    protocol_path.write_text(protocol)
    out, state = tmp_path / "run.h5", tmp_path / "state.json"
    cmd = [
        sys.executable,
        str(SIGNAL_RUN),
        phase,
        signal,
        str(state),
        *options,
        "--",
        "run",
        str(protocol_path),
        "--bench",
        str(bench),
        "--out",
        str(out),
        "--quiet",
        "--seed",
        "5",
    ]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    return proc, json.loads(state.read_text()), out


def _assert_left_behind(tmp_path: Path, out: Path) -> None:
    leftovers = sorted(p.name for p in tmp_path.iterdir() if p.suffix in (".creating", ".lock", ".repairing"))
    assert leftovers == [], leftovers
    if out.exists():
        run = open_run(out)
        assert run.verify() == [] and not run.damaged
        assert set(run.points["status"]) <= {"ok", "flagged", "failed"}


@pytest.mark.parametrize(("phase", "signal"), CASES)
def test_a_signal_at_any_phase_stops_the_run_and_leaves_the_bench_safe(tmp_path, phase, signal):
    proc, state, out = _run(tmp_path, phase, signal)
    assert state["signal_sent"], proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    if phase == "safe":  # the run was over: the signal only waits for the safe state to be reached
        assert proc.returncode == 0, proc.stderr
    else:
        assert proc.returncode == 1 and f"run stopped: stopped by SIG{signal}" in proc.stderr, proc.stderr
    if phase in ("open", "create"):
        assert not out.exists() and "no run file was made" in proc.stderr, proc.stderr
    if phase != "open":  # from opening on, every instrument of the bench ends in its safe state
        lockins = {n: s for n, s in state["instruments"].items() if "sine_amplitude_v" in s}
        assert len(lockins) == 4 and all(s["sine_amplitude_v"] == SR830_MIN_V for s in lockins.values()), lockins
        assert state["instruments"]["chamber"]["setpoint_c"] == SAFE_TEMPERATURE_C
        assert "WARNING" not in proc.stderr, proc.stderr
    _assert_left_behind(tmp_path, out)


@pytest.mark.parametrize("broken", ["chamber", "chamber,lockin2"])
def test_a_safe_step_that_raises_does_not_keep_the_others_unsafe(tmp_path, broken):
    proc, state, out = _run(tmp_path, "measure", "INT", f"raise={broken}")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    for name in broken.split(","):  # each failure reported
        assert f"not in its safe state: {name}: RuntimeError" in proc.stderr, proc.stderr
    assert "NOT in their safe state" in proc.stderr
    lockins = {n: s["sine_amplitude_v"] for n, s in state["instruments"].items() if "sine_amplitude_v" in s}
    # lockin1 was driving gyro1 at 0.5 V when the signal came: it is at its minimum all the same
    assert all(v == SR830_MIN_V for n, v in lockins.items() if n not in broken.split(",")), lockins
    assert lockins["lockin1"] == SR830_MIN_V
    _assert_left_behind(tmp_path, out)


def test_the_first_sigterm_stops_a_long_wait_at_once(tmp_path):
    wall = tmp_path / "wall.toml"  # the in-process lab on the wall clock, no ramp: the run soon waits for real
    wall.write_text(SIM.read_text().replace('clock = "virtual"', 'clock = "wall"').replace("ramp_c_per_min = 3.0", ""))
    slow = TINY_PROTOCOL.replace("temperature_hold_s = 60", "temperature_hold_s = 600\npoll_s = 30")
    proc, state, out = _run(tmp_path, "longwait", "TERM", bench=wall, protocol=slow)
    assert proc.returncode == 1 and "stopped by SIGTERM" in proc.stderr, proc.stderr
    assert state["seconds_to_stop"] < 5.0, state  # a 30 s wait, stopped within the control loop's 1 s slice
    assert state["instruments"]["chamber"]["setpoint_c"] == SAFE_TEMPERATURE_C
    _assert_left_behind(tmp_path, out)

"""`[measure] parallel`: the DUTs of one temperature measured at once, each on its own probe (issue 17).

The virtual clock runs the points as tasks of a discrete-event schedule (`VirtualClock.run_concurrently`),
so their waits overlap and the run stays deterministic; the run file is the same as a sequential run's.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
import pytest

from labq.clock import VirtualClock
from labq.protocol import PlannedPoint, parse_protocol
from labq.runner import execute, prepare
from labq.runner.parallel import parallel_groups
from labq.runner.status import StatusBoard
from labq.runner.tracking import Wiring
from labq.store import open_run

SIM = Path("data/benches/sim.toml")

PROTOCOL = """
[protocol]
name = "parallel"
duts = ["gyro1", "gyro2", "gyro3"]
method = "ringdown"

[setpoints]
temperature_c = {temperatures}

[settle]
temperature_hold_s = 300
drift_checks = 1
drift_ppm_per_min = 50.0

[search]
points = 101

[measure]
parallel = {parallel}
"""


# ---- the clock ------------------------------------------------------------------------------------------
def test_concurrent_waits_overlap_on_the_virtual_clock():
    clock = VirtualClock()
    log: list[tuple[str, float]] = []

    def task(name: str, waits: list[float]):
        def run():
            for w in waits:
                clock.sleep(w)
                log.append((name, clock.now()))
            return name

        return run

    results = clock.run_concurrently([task("a", [10.0, 10.0]), task("b", [5.0, 30.0]), task("c", [1.0])])
    assert results == ["a", "b", "c"]
    assert clock.now() == pytest.approx(35.0)  # the longest task, not the sum (56 s)
    # every task woke at its own time, in time order
    assert log == [("c", 1.0), ("b", 5.0), ("a", 10.0), ("a", 20.0), ("b", 35.0)]
    clock.sleep(1.0)  # outside a concurrent section: as before
    assert clock.now() == pytest.approx(36.0)


def test_a_task_that_raises_hands_back_its_exception_and_the_others_finish():
    clock = VirtualClock()

    def bad():
        clock.sleep(2.0)
        raise ValueError("boom")

    def good():
        clock.sleep(5.0)
        return 1

    out = clock.run_concurrently([bad, good])
    assert isinstance(out[0], ValueError) and out[1] == 1
    assert clock.now() == pytest.approx(5.0)


def test_an_atomic_section_is_not_cut_into_by_another_task():
    clock = VirtualClock()
    events: list[str] = []

    def exchange(name: str):
        def run():
            with clock.atomic():  # write, wait for the reply, read: one exchange
                events.append(f"{name} write")
                clock.sleep(0.5)
                events.append(f"{name} read")
            clock.sleep(0.1)

        return run

    clock.run_concurrently([exchange("a"), exchange("b")])
    assert events == ["a write", "a read", "b write", "b read"]


def test_the_schedule_is_the_same_every_time():
    def once() -> list[tuple[int, float]]:
        clock = VirtualClock()
        seen: list[tuple[int, float]] = []
        lock = threading.Lock()

        def task(k: int):
            def run():
                rng = np.random.default_rng(k)
                for _ in range(50):
                    clock.advance(float(rng.uniform(0.0, 1.0)))
                    with lock:
                        seen.append((k, clock.now()))

            return run

        clock.run_concurrently([task(k) for k in range(4)])
        return seen

    assert once() == once()


# ---- which points go together ---------------------------------------------------------------------------
def _point(index: int, dut: str, t: float, mode: str = "drive") -> PlannedPoint:
    return PlannedPoint(index, dut, mode, 0, t, math.nan, "ringdown", 0.5)


def test_points_go_together_only_at_one_temperature_each_on_its_own_probe():
    wiring = {
        name: Wiring(device=None, package="sealed", sealing_pressure_pa=10.0, probe=probe)  # type: ignore[arg-type]
        for name, probe in (("g1", "lockin1"), ("g2", "lockin2"), ("g3", "mux"), ("g4", "mux"))
    }
    plan = [
        _point(0, "g1", 20.0),
        _point(1, "g2", 20.0),
        _point(2, "g3", 20.0),
        _point(3, "g4", 20.0),  # shares the multiplexed probe with g3: waits its turn
        _point(4, "g1", 30.0),  # a new temperature
        _point(5, "g1", 30.0, "sense"),  # a second mode of one DUT: the same probe
        _point(6, "g2", 30.0),
    ]
    groups = [[p.index for p in g] for g in parallel_groups(plan, wiring)]
    assert groups == [[0, 1, 2], [3], [4], [5, 6]]


# ---- a run ----------------------------------------------------------------------------------------------
# The chamber starts at 22 °C with the packages settled: twice the three DUTs at 22 °C (two groups), so
# that sequential and parallel points see the same device temperature and Q can be compared.
SETTLED = "[22.0, 22.0]"


def _run(tmp_path: Path, parallel: bool, name: str, seed: int = 5, on_event=None):
    text = PROTOCOL.format(parallel=str(parallel).lower(), temperatures=SETTLED)
    proto = parse_protocol(text, f"{name}.toml")
    out = tmp_path / f"{name}.h5"
    summary = execute(prepare(proto, SIM, seed=seed), out, handle_signals=False, on_event=on_event)
    assert not summary.stopped and summary.failed == 0
    return open_run(out), summary


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("parallel")
    events: list = []
    sequential, s_summary = _run(tmp, False, "sequential")
    parallel, p_summary = _run(tmp, True, "parallel", on_event=events.append)
    again, _ = _run(tmp, True, "again")
    return sequential, parallel, again, s_summary, p_summary, events, tmp


def test_parallel_gives_the_same_q_as_sequential_in_less_lab_time(runs):
    sequential, parallel, _, s_summary, p_summary, _, _ = runs
    s = sequential.points.set_index("index")
    p = parallel.points.set_index("index")
    assert list(s.index) == list(p.index) == list(range(6))
    assert (p["status"] == "ok").all(), p["reasons"].tolist()  # no link fault from the overlap
    # each against the simulation's truth during its own measurement
    z = {}
    for name, run, points in (("sequential", sequential, s), ("parallel", parallel, p)):
        truth = np.array([run.truth(i)["q"] for i in points.index])
        z[name] = (points["q"].to_numpy() - truth) / points["q_sigma"].to_numpy()
        assert np.all(np.abs(z[name]) < 4.0), (name, z[name].tolist())
    assert abs(z["parallel"].mean()) < 2.0, z  # no bias
    assert np.sqrt(np.mean(z["parallel"] ** 2)) < 2.0 * max(np.sqrt(np.mean(z["sequential"] ** 2)), 1.0), z
    assert np.median(p["q_sigma"] / s["q_sigma"]) < 1.5  # no noisier
    assert p_summary.lab_time_s < 0.8 * s_summary.lab_time_s, (p_summary.lab_time_s, s_summary.lab_time_s)
    # the points of one temperature overlap in lab time
    assert p.loc[1, "time_start_s"] < p.loc[0, "time_end_s"]


def test_the_run_file_is_the_same_schema(runs):
    sequential, parallel, *_ = runs
    assert list(sequential.points.columns) == list(parallel.points.columns)
    assert dict(sequential.points.dtypes) == dict(parallel.points.dtypes)
    assert list(sequential.truth_table.columns) == list(parallel.truth_table.columns)
    for index in range(6):
        a, b = sequential.point(index), parallel.point(index)
        assert a.ringdown is not None and b.ringdown is not None
        assert set(a.ringdown.settings) == set(b.ringdown.settings)
        assert [f.method for f in sequential.fits(index)] == [f.method for f in parallel.fits(index)]


def test_same_seed_same_numbers(runs):
    _, parallel, again, *_ = runs
    a, b = parallel.points.set_index("index"), again.points.set_index("index")
    for column in ("q", "q_sigma", "f0_hz", "time_start_s", "time_end_s", "temperature_c"):
        assert a[column].tolist() == b[column].tolist(), column


def test_the_status_names_every_dut_in_flight(runs):
    *_, events, tmp = runs
    board = StatusBoard(tmp / "status_probe.h5", 6, 0, None)
    most = 0
    for event in events:
        board(event)
        most = max(most, len(board._doc["duts"]))
    assert most == 3  # the three DUTs of a temperature, each with its own phase
    phases = {e.point.dut for e in events if e.kind == "status" and e.phase == "ring-down" and e.point}
    assert phases == {"gyro1", "gyro2", "gyro3"}


# ---- resume after a kill ----------------------------------------------------------------------------
def test_kill_nine_then_resume_keeps_every_parallel_point_exactly_once(tmp_path):
    """As tests/test_runner_resume.py, with the points of a temperature measured together: a kill in the
    middle of a group stores none of it, and the resume measures the whole group again."""
    import os
    import random
    import signal
    import subprocess
    import sys
    import time

    repo = Path(__file__).resolve().parent.parent
    protocol = tmp_path / "resume.toml"
    protocol.write_text(PROTOCOL.format(parallel="true", temperatures="[22.0, 24.0]"))
    out = tmp_path / "run.h5"
    fresh = [str(protocol), "--out", str(out), "--seed", "5"]

    def start(args: list[str]) -> subprocess.Popen:
        command = [sys.executable, "-m", "labq", "run", *args, "--quiet"]
        return subprocess.Popen(command, cwd=repo, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    def stored() -> int:
        return len(open_run(out).points) if out.exists() else 0

    rng = random.Random(17)
    kills = 0
    while kills < 4 and stored() < 6:
        proc = start(["--resume", str(out)] if out.exists() else fresh)
        time.sleep(rng.uniform(1.0, 4.0))
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            kills += 1
        proc.wait(timeout=120)
    for _ in range(3):
        if stored() == 6:
            break
        proc = start(["--resume", str(out)] if out.exists() else fresh)
        _, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err
    run = open_run(out)
    indices = sorted(int(i) for i in run.points["index"])
    assert indices == list(range(6)), indices
    for index in indices:
        assert run.fits(index)[0].q > 0 and run.point(index).status in ("ok", "flagged")
    assert kills >= 1


def test_parallel_must_be_true_or_false(run_cli, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(PROTOCOL.format(parallel='"yes"', temperatures="[22.0]"))
    code, _, err = run_cli("run", path, "--dry-run")
    assert code == 2
    assert err.count("\n") == 1 and "measure.parallel" in err, err

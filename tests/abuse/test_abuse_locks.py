"""Two runs on one file or on one bench, with and without HDF5's own file locking: the second is refused
(naming the first's PID, host and start time), the first runs to the end with its history whole, a
reader never waits, and a lock left by a killed run is taken over."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from abuse_support import REPO, SIM, TINY_PROTOCOL, labq, one_line_error

from labq.store import open_run

LONGER = TINY_PROTOCOL.replace("[20.0, 22.0]", "[20.0, 21.0, 22.0, 23.0]")  # long enough to overlap


def _start_run(protocol: Path, out: Path, env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "labq",
            "run",
            str(protocol),
            "--bench",
            str(SIM),
            "--out",
            str(out),
            "--quiet",
            "--seed",
            "5",
        ],
        cwd=REPO,
        env={**os.environ, **env},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for(path: Path, proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the run never made its file"
        time.sleep(0.05)


@pytest.mark.parametrize("hdf5_locking", ["TRUE", "FALSE"])
def test_a_second_run_on_one_file_is_refused_and_a_reader_never_waits(tmp_path, hdf5_locking):
    env = {"HDF5_USE_FILE_LOCKING": hdf5_locking}
    protocol = tmp_path / "longer.toml"
    protocol.write_text(LONGER)
    out = tmp_path / "run.h5"
    first = _start_run(protocol, out, env)
    try:
        _wait_for(out, first)
        code, _, err = labq("run", "--resume", out, env=env)
        assert one_line_error(code, err), err
        assert f"in use by another process: PID {first.pid} on {socket.gethostname()}, started " in err, err
        code, _, err = labq("run", protocol, "--out", out, env=env)  # a fresh run onto the same file
        assert one_line_error(code, err), err
        if first.poll() is None:
            t = time.monotonic()
            code, out_text, err = labq("show", out, env=env)  # a reader, while the writer appends
            assert code == 0 and "protocol tiny" in out_text, err
            assert time.monotonic() - t < 30
        _, err = first.communicate(timeout=300)
        assert first.returncode == 0, err
    finally:
        if first.poll() is None:
            first.kill()
    run = open_run(out)
    assert sorted(run.completed) == [0, 1, 2, 3] and list(run.sessions["kind"]) == ["create"]  # history whole
    assert not out.with_name("run.h5.lock").exists()


def test_a_lock_left_by_a_killed_run_is_taken_over(tmp_path):
    protocol = tmp_path / "longer.toml"
    protocol.write_text(LONGER)
    out = tmp_path / "run.h5"
    first = _start_run(protocol, out, {"HDF5_USE_FILE_LOCKING": "FALSE"})
    _wait_for(out, first)
    os.kill(first.pid, signal.SIGKILL)
    first.wait()
    lock = out.with_name("run.h5.lock")
    assert lock.exists() and f'"pid": {first.pid}' in lock.read_text()  # stale: its holder is dead
    code, _, err = labq("run", "--resume", out, "--quiet")
    assert code == 0, err
    assert sorted(open_run(out).completed) == [0, 1, 2, 3] and not lock.exists()


def test_two_runs_never_drive_one_bench(tmp_path, tiny_protocol, monkeypatch):
    env = {"LABQ_LOCK_DIR": str(tmp_path / "locks")}
    bench = REPO / "data/benches/sim_tcp.toml"  # instruments on loopback ports: hardware others could share
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time\nfrom labq.bench import load_bench\n"
            "from labq.bench.live import lock_instruments\n"
            f"locks = lock_instruments(load_bench({str(bench)!r}))\nprint('held', flush=True)\ntime.sleep(120)",
        ],
        cwd=REPO,
        env={**os.environ, **env},
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        out = tmp_path / "run.h5"
        code, _, err = labq("run", tiny_protocol, "--bench", bench, "--out", out, "--quiet", env=env)
        assert one_line_error(code, err) and f"is in use by PID {holder.pid} on {socket.gethostname()}" in err, err
        assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["locks"]
        code, _, err = labq("bench", "check", bench, env=env)
        assert code == 2 and f"PID {holder.pid}" in err, err
    finally:
        holder.kill()
        holder.wait()
    from labq.bench import load_bench
    from labq.bench.live import lock_instruments

    monkeypatch.setenv("LABQ_LOCK_DIR", env["LABQ_LOCK_DIR"])
    locks = lock_instruments(load_bench(bench))  # the killed holder's locks are free at once
    assert len(locks) == len(load_bench(bench).instruments)
    for lock in locks:
        lock.release()


def test_two_writers_creating_one_file_at_once(tmp_path):
    """Both start before either has made the file: exactly one makes it, the other is refused."""
    out = tmp_path / "run.h5"
    script = (
        "import sys, time\nsys.path.insert(0, 'tests')\nfrom store_kill_writer import sample_metadata\n"
        "from labq.errors import LabqError\nfrom labq.store import RunWriter\n"
        "time.sleep(max(0.0, float(sys.argv[2]) - time.time()))\n"
        "try:\n    w = RunWriter.create(sys.argv[1], sample_metadata())\nexcept LabqError as exc:\n"
        "    print('refused', exc)\nelse:\n    print('made'); time.sleep(1); w.close()\n"
    )
    start = time.time() + 2.0
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", script, str(out), str(start)],
            cwd=REPO,
            text=True,
            stdout=subprocess.PIPE,
            env={**os.environ, "HDF5_USE_FILE_LOCKING": "FALSE"},
        )
        for _ in range(2)
    ]
    results = sorted(p.communicate(timeout=60)[0].split()[0] for p in procs)
    assert results == ["made", "refused"], results
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5"]

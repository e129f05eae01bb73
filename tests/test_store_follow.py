"""Following a run file while it is written: only whole committed points, torn reads retried, damaged
points named, and never a lock that the writer would wait on."""

from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
from store_kill_writer import sample_metadata, sample_point
from support import REPO

import labq.store.follow as follow
from labq.errors import DataFileError
from labq.store import RunWriter
from labq.store import schema as S
from labq.store.follow import Follower

WRITER = Path(__file__).with_name("store_kill_writer.py")


def small_file(path: Path, n: int = 3) -> Path:
    with RunWriter.create(path, sample_metadata(n_plan=n), durable=False) as writer:
        for i in range(n):
            writer.append(sample_point(i, fr_points=64, rd_samples=128))
    return path


def test_a_follower_polling_a_writer_sees_only_whole_committed_points(tmp_path):
    path, n = tmp_path / "run.h5", 300
    writer = subprocess.Popen(
        [sys.executable, str(WRITER), str(path), str(n)], cwd=REPO, stdout=subprocess.PIPE, text=True
    )
    try:
        assert writer.stdout.readline().strip() == "start"
        assert writer.stdout.readline().strip() == "ready"
        follower = Follower(path)
        counts, checked = [], 0
        deadline = time.monotonic() + 120
        while writer.poll() is None and time.monotonic() < deadline:
            snap = follower.poll()
            points = snap.run.points
            assert list(points["index"]) == list(range(len(points)))  # in order, none missing, none partial
            for index, q, t in points[["index", "q", "temperature_c"]].itertuples(index=False):
                if index >= checked:
                    expected = sample_point(int(index), fr_points=1, rd_samples=1)
                    assert (q, t) == (expected.fits[0].q, expected.temperature_c), index
            checked = len(points)
            counts.append(len(points))
        assert writer.wait(timeout=60) == 0
    finally:
        if writer.poll() is None:
            writer.kill()
            writer.wait()
    final = follower.poll()
    assert len(final.run) == n and final.damaged == ()
    assert counts == sorted(counts) and len(set(counts)) > 2, counts  # it grew while it was being written


def test_a_torn_read_is_retried_and_then_seen_whole(tmp_path, monkeypatch):
    path = small_file(tmp_path / "run.h5")
    follower = Follower(path)
    monkeypatch.setattr(follow, "RETRY_S", 0.0)
    real_open, failures = follow.open_file, [2]

    def torn_open(p):  # the first two reads meet a writer mid-flush
        if failures[0]:
            failures[0] -= 1
            raise OSError("addr overflow, addr = 945230024")
        return real_open(p)

    monkeypatch.setattr(follow, "open_file", torn_open)
    with RunWriter.resume(path, durable=False) as writer:
        writer.append(sample_point(3, fr_points=64, rd_samples=128))
    snap = follower.poll()
    assert len(snap.run) == 4 and snap.torn_reads == 2 and snap.failed_polls == 0 and snap.error == ""


def test_a_poll_that_stays_torn_keeps_the_last_whole_view(tmp_path, monkeypatch):
    path = small_file(tmp_path / "run.h5")
    follower = Follower(path)
    monkeypatch.setattr(follow, "RETRY_S", 0.0)
    monkeypatch.setattr(follow, "open_file", lambda p: (_ for _ in ()).throw(OSError("bad object header")))
    path.touch()  # changed: the follower reads again, and fails every time
    snap = follower.poll()
    assert len(snap.run) == 3 and snap.failed_polls == 1 and "bad object header" in snap.error


def test_a_damaged_point_is_named_and_left_out(tmp_path, monkeypatch):
    path = small_file(tmp_path / "run.h5")
    with h5py.File(path, "r+") as f:  # one ring-down sample of point 1 changed after it was committed
        row = f[S.POINTS][1]
        f[S.RD_ENVELOPE][int(row["rd_offset"]) + 5] = 1.0 + 0j
    monkeypatch.setattr(follow, "RETRY_S", 0.0)
    monkeypatch.setattr(follow, "VERIFY_BUDGET_S", 60.0)  # every point checked, however slow the machine
    follower = Follower(path)
    for _ in range(follow.DAMAGED_AFTER):
        snap = follower.poll()
    assert snap.damaged == (1,)
    assert list(snap.run.points["index"]) == [0, 2]


def test_a_follower_holds_no_lock_a_writer_would_wait_on(tmp_path):
    path = small_file(tmp_path / "run.h5")
    follower = Follower(path)
    follower.poll()
    # another process opens it for writing, with HDF5's file locking on: nothing of ours is in the way
    code = f"import h5py; h5py.File({str(path)!r}, 'r+', locking=True).close(); print('opened')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "opened", out.stderr


@pytest.mark.parametrize("content", [None, b"not a run file\n", "hdf5"])
def test_a_missing_or_foreign_file_is_refused(tmp_path, content):
    path = tmp_path / "x.h5"
    if content == "hdf5":
        with h5py.File(path, "w") as f:
            f["data"] = np.zeros(3)
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(DataFileError) as err:
        Follower(path)
    assert str(path) in str(err.value)


def test_the_follower_reads_nothing_while_the_file_is_unchanged(tmp_path, monkeypatch):
    path = small_file(tmp_path / "run.h5")
    follower = Follower(path)
    first = follower.poll()
    monkeypatch.setattr(follow, "open_file", lambda p: pytest.fail("read an unchanged file"))
    assert follower.poll() is first


def test_a_resumed_file_grows_the_snapshot_and_its_version(tmp_path):
    path = small_file(tmp_path / "run.h5")
    follower = Follower(path)
    before = follower.poll()
    with RunWriter.resume(path, durable=False) as writer:
        writer.append(
            replace(sample_point(3, fr_points=64, rd_samples=128), status="failed", error="lock-in: timeout", fits=())
        )
    after = follower.poll()
    assert len(after.run) == len(before.run) + 1 and after.version == before.version + 1
    assert after.run.points["status"].iloc[-1] == "failed"

"""Exclusive advisory locks held for a run's whole life: one on the run file, one per bench instrument.

    with hold("runs/night.h5.lock", "run file runs/night.h5"):   # LockedError naming the holder if taken
        ...

A lock is `flock(LOCK_EX | LOCK_NB)` on a small sidecar file that says who holds it (PID, host, start
time, command). The kernel drops the lock when its holder dies, even on `kill -9`, so a lock left by a
killed process is taken over at once; its stale text is simply rewritten. It is independent of HDF5's own
file locking, so it still holds with `HDF5_USE_FILE_LOCKING=FALSE`. Only writers take these locks:
readers (`labq show`, `labq watch`) never do, so a reader can never make a writer wait or fail.

The sidecar is removed on release, while still locked. A taker therefore checks, once locked, that the
path still names the file it locked (else another process removed it and may have made a new one), and
tries again. On a network file system, `flock` is as good as the server's lock support (NFS v4: yes).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import re
import socket
import sys
import tempfile
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

from labq.errors import LabqError


class LockedError(LabqError):
    """The lock is held by another run; `holder` says who (`pid`, `host`, `started_utc`, `command`)."""

    def __init__(self, message: str, holder: dict[str, object]) -> None:
        self.holder = holder
        super().__init__(message)


class FileLock:
    """One held lock; `release()` (or leaving `hold`) removes the sidecar and unlocks it."""

    def __init__(self, path: Path, fd: int) -> None:
        self.path, self._fd = path, fd

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(self._fd)  # closing the descriptor drops the flock
        self._fd = None  # type: ignore[assignment]


def acquire(path: str | Path, what: str) -> FileLock:
    """Take the lock at `path` for `what` (e.g. "run file a.h5"), or raise `LockedError` naming its holder."""
    path = Path(path)
    for _attempt in range(20):  # a holder releasing between our open and our check: try again
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except PermissionError:
            fd = os.open(path, os.O_RDONLY)  # another user's lock file: flock works on a read-only descriptor
        except OSError as exc:
            raise LabqError(f"{what}: cannot create the lock file {path}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = _read_holder(fd)
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise LockedError(f"{what} is in use by {holder_text(holder)} (lock {path})", holder) from None
            raise LabqError(f"{what}: cannot lock {path}: {exc.strerror or exc}") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            _write_holder(fd)
            return FileLock(path, fd)
        os.close(fd)
    raise LabqError(f"{what}: the lock file {path} keeps changing; is something removing it?")


def instrument_lock_path(key: str) -> Path:
    """Where the lock of the instrument named `key` lives: one directory per machine
    (`$LABQ_LOCK_DIR`, default `<tmp>/labq-locks`), shared by every user who drives the bench."""
    directory = Path(os.environ.get("LABQ_LOCK_DIR") or Path(tempfile.gettempdir()) / "labq-locks")
    if not directory.is_dir():
        with contextlib.suppress(OSError):
            directory.mkdir(parents=True, exist_ok=True)
            directory.chmod(0o1777)  # every user may lock, none may remove another's lock file
    readable = re.sub(r"[^A-Za-z0-9._-]+", "_", key)[:80]
    return directory / f"{readable}-{hashlib.sha1(key.encode()).hexdigest()[:8]}.lock"


@contextlib.contextmanager
def hold(path: str | Path, what: str) -> Iterator[FileLock]:
    lock = acquire(path, what)
    try:
        yield lock
    finally:
        lock.release()


def holder_text(info: dict[str, object]) -> str:
    """`PID 4242 on labpc, started 2026-12-15T10:00:00Z (labq run ...)`, or what is known of it."""
    if "pid" not in info:
        return "another process (it recorded no PID)"
    return f"PID {info['pid']} on {info.get('host', '?')}, started {info.get('started_utc', '?')}" + (
        f" ({info['command']})" if info.get("command") else ""
    )


def _read_holder(fd: int) -> dict[str, object]:
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode("utf-8", errors="replace"))
    except (OSError, ValueError):
        return {}
    return info if isinstance(info, dict) else {}


def _write_holder(fd: int) -> None:
    info = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "started_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "command": " ".join(Path(a).name if i == 0 else a for i, a in enumerate(sys.argv))[:200],
    }
    data = json.dumps(info).encode()
    with contextlib.suppress(OSError):  # a read-only lock file (another user's): locked, holder not recorded
        os.ftruncate(fd, 0)
        os.pwrite(fd, data, 0)

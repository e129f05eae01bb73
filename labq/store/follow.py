"""Following a run file while its writer appends to it: `Follower(path).poll() -> Snapshot`.

The writer is never disturbed and never waited on. The file is opened read-only without HDF5's file lock
(`open_file`), and only when it has changed since the last poll (size, modification time, inode); each
poll opens it anew, because an open HDF5 file keeps the metadata it read first and would not see the
datasets grow.

Only committed points are seen, and only whole ones. A reader that opens the file between two of the
writer's flushes can meet a torn view: HDF5 metadata from before a dataset grew beside data from after
(seen as "addr overflow" when reading a trace while the writer grew its store). Each read checks the
newest new point's traces and text against its checksum (the canary of a torn view), and as many more
new points, newest first, as fit in `VERIFY_BUDGET_S`, so a reader keeps up with any writer at a bounded
cost; every point's JSON text is parsed. A poll that cannot open or read the file, or whose canary fails,
is retried `RETRIES` times `RETRY_S` apart; if it still fails, the previous snapshot stands and the
failure is counted. A point that fails its checksum on `DAMAGED_AFTER` polls of an unchanged file is
damaged: named, and left out.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

from labq.errors import DataFileError
from labq.store.reader import Run
from labq.store.runfile import first_line, open_file

RETRIES = 5
RETRY_S = 0.05
DAMAGED_AFTER = 3
VERIFY_BUDGET_S = 0.02  # checksums checked per read, beyond the newest point's (a few ms a point)


@dataclass(frozen=True)
class Snapshot:
    """A consistent view of the run file: `run` holds the committed points that passed their checksum."""

    run: Run
    version: int  # changes whenever the points or the damaged ones change
    damaged: tuple[int, ...] = ()  # committed points whose checksum fails on an unchanged file
    torn_reads: int = 0  # reads retried since following began
    failed_polls: int = 0  # polls that kept the previous snapshot
    error: str = ""  # why the last poll kept the previous snapshot ("" when it did not)


class Follower:
    """Follows one run file; `poll()` gives its latest consistent `Snapshot`."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._stamp: tuple[int, int, int] | None = None
        self._verified: set[tuple[int, int]] = set()  # (point index, stored crc) whose checksum held
        self._suspect: dict[int, int] = {}  # point index -> polls of an unchanged file its checksum failed
        self._snapshot: Snapshot | None = None
        self.poll()  # a missing, foreign or unreadable file is refused here (DataFileError)

    def poll(self) -> Snapshot:
        """The run file as it is now; cheap (one `stat`) when it has not changed."""
        stamp = self._file_stamp()
        if self._snapshot is not None and stamp == self._stamp:
            return self._snapshot
        if self._stamp is not None and stamp[2] != self._stamp[2]:  # replaced (repaired): check everything anew
            self._verified.clear()
        error, last = "", None
        for attempt in range(RETRIES + 1):
            if attempt:
                time.sleep(RETRY_S)
                self._count("torn_reads")
            try:
                run, suspects = self._read()
            except DataFileError as exc:
                last = exc
                error = exc.problem
                continue
            if suspects and attempt < RETRIES:
                error = f"point {suspects[0]}: traces do not match their checksum yet"
                continue
            return self._accept(run, suspects, stamp)
        if self._snapshot is None:  # never read whole: missing, foreign, damaged, or torn on every try
            raise last or DataFileError(str(self.path), error)
        self._snapshot = replace(self._snapshot, failed_polls=self._snapshot.failed_polls + 1, error=error)
        return self._snapshot

    def _file_stamp(self) -> tuple[int, int, int]:
        try:
            st = self.path.stat()
        except FileNotFoundError:
            raise DataFileError(str(self.path), "no such file") from None
        except OSError as exc:
            raise DataFileError(str(self.path), f"cannot follow: {exc.strerror or exc}") from None
        return st.st_size, st.st_mtime_ns, st.st_ino

    def _read(self) -> tuple[Run, list[int]]:
        """Every committed point, and those new ones whose checksum fails (reads that fail raise)."""
        try:
            with open_file(self.path) as f:
                run = Run.read(self.path, f)
                suspects: list[int] = []
                start, checked = time.monotonic(), 0
                for row in run.rows[::-1]:  # the newest first: the one a torn view would have cut
                    key = (int(row["index"]), int(row["crc32"]))
                    if key in self._verified:
                        continue
                    if suspects or (checked and time.monotonic() - start > VERIFY_BUDGET_S):
                        break
                    checked += 1
                    try:
                        run.checked_traces(f, row)
                    except (OSError, ValueError):
                        suspects.append(key[0])
                    else:
                        self._verified.add(key)
        except (OSError, KeyError, ValueError, TypeError, UnicodeDecodeError) as exc:
            raise DataFileError(str(self.path), f"torn or damaged read: {first_line(exc)}") from None
        return run, suspects

    def _accept(self, run: Run, suspects: list[int], stamp: tuple[int, int, int]) -> Snapshot:
        unchanged = stamp == self._file_stamp()
        for index in suspects:
            if unchanged:
                self._suspect[index] = self._suspect.get(index, 0) + 1
        self._suspect = {i: n for i, n in self._suspect.items() if i in suspects}
        damaged = tuple(sorted(i for i, n in self._suspect.items() if n >= DAMAGED_AFTER))
        if suspects:
            run = run.without(suspects)
        before = self._snapshot
        changed = before is None or len(before.run) != len(run) or before.damaged != damaged
        self._snapshot = Snapshot(
            run=run,
            version=(0 if before is None else before.version) + changed,
            damaged=damaged,
            torn_reads=before.torn_reads if before else 0,
            failed_polls=before.failed_polls if before else 0,
        )
        # a suspect point is read again at the next poll, until it is judged damaged
        self._stamp = stamp if set(suspects) <= set(damaged) else None
        return self._snapshot

    def _count(self, name: str) -> None:
        if self._snapshot is not None:
            self._snapshot = replace(self._snapshot, **{name: getattr(self._snapshot, name) + 1})

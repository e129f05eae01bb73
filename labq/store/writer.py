"""The crash-safe run-file writer: create or resume a run, append one point at a time; repair a file.

    with RunWriter.create("runs/night.h5", metadata) as w:
        w.append(point)                      # returns once the point is flushed and committed

    w = RunWriter.resume("runs/night.h5")   # w.metadata, w.completed (plan indices already stored)

Storing a point writes its traces, fits, truth and JSON text into space that the datasets already have
(growing them first, in large steps, with a flush of its own), flushes, then writes the committed
count and flushes again. So a `kill -9` at any moment leaves a file whose structure was last changed by
a completed flush, holding every committed point intact; the point in flight is simply not counted.
A new file is built under a temporary name and renamed into place, so a run file never exists half-made.

`repair(path)` rebuilds a file that reads but can no longer be written: its intact committed points are
copied into a fresh file that takes the original's name (so readers and `--resume` need nothing new);
the original is kept beside it as `NAME.damaged-<UTC>.h5`. A point whose traces fail their checksum is
left out, so a resumed run measures it again. `RunWriter.resume` repairs when it must.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from labq.errors import DataFileError, InputError, LabqError
from labq.locks import FileLock, LockedError, acquire, holder_text
from labq.store import image
from labq.store import schema as S
from labq.store.encode import EncodedPoint, encode_point, fit_rows, point_row, truth_rows
from labq.store.integrity import SUMMARY_CRC, Damage, summary_checksum, trace_damage
from labq.store.reader import Run, open_run
from labq.store.records import PointRecord, RunMetadata, utc_now
from labq.store.runfile import check_format, committed_counts, first_line, load_metadata, open_file

_OPEN: set[Path] = set()  # run files open for writing in this process


class RunWriter:
    """Appends `PointRecord`s to one run file; build it with `create` or `resume`.

    A writer holds the run file's lock (`labq.locks`, the sidecar `NAME.h5.lock`) until it is closed, so a
    second writer is refused (naming the first) even where HDF5's own file locking is off.
    """

    def __init__(
        self, path: Path, file: h5py.File, metadata: RunMetadata, durable: bool = True, lock: FileLock | None = None
    ) -> None:
        self.path, self.metadata, self.durable = path, metadata, durable
        self._f, self._lock = file, lock
        self._ds = {s.path: file[s.path] for s in S.STORES}
        self._committed_ds = file[S.COMMITTED]
        counts = committed_counts(file)
        self._n_points, self._n_sessions = counts["points"], counts["sessions"]
        run = Run.read(path, file)  # the committed points that pass their summary checks
        bad = set(run.verify(file))  # ... and their traces: a damaged point is measured again
        self.damaged: tuple[Damage, ...] = run.damaged + trace_damage(bad)
        self.repaired: Path | None = None  # set by `resume` when it had to rebuild the file (the original)
        self._completed = set(run.completed) - bad
        self._next = _cursors(run.rows, self._ds[S.FITS])

    # ---- opening --------------------------------------------------------------------------------

    @classmethod
    def create(
        cls,
        path: str | Path,
        metadata: RunMetadata,
        *,
        overwrite: bool = False,
        durable: bool = True,
        lock: FileLock | None = None,
        _history: Any = None,
    ) -> RunWriter:
        """Create a new run file holding `metadata` (refuses an existing file unless `overwrite`).

        `durable`: fdatasync at every flush, so a committed point also survives a power cut or a kernel
        crash, not only a killed process (`False` saves that cost where the disk is slow). `lock`: the run
        file's lock, already taken by the caller (who then releases it); else the writer takes its own.

        The new file is built in memory and written out under a temporary name, then renamed into place:
        a full disk or a kill leaves no half-made file under the run's name.

        (`_history`: the session rows of a file being repaired, kept instead of a new "create" row.)
        """
        path = Path(path)
        own = lock is None
        lock = lock or lock_run_file(path)
        try:
            if path.exists() and not overwrite:
                raise InputError(str(path), "already exists (resume it, or choose another name)")
            if metadata.seed is not None and not -(2**63) <= metadata.seed < 2**63:
                raise InputError(str(path), f"seed {metadata.seed} does not fit in 64 bits", field="seed")
            file_image = image.new_file_image(metadata, [None] if _history is None else list(_history))
            tmp = path.with_name(path.name + ".creating")  # ours while we hold the lock: a stale one is replaced
            try:
                image.write_image(tmp, file_image, durable)
                os.replace(tmp, path)
            except BaseException as exc:  # a full disk, or a stop request: no half-made file is left
                with contextlib.suppress(OSError):
                    tmp.unlink()
                if isinstance(exc, OSError):
                    raise DataFileError(str(path), f"cannot create: {first_line(exc)}") from None
                raise
            if durable:
                with contextlib.suppress(OSError):
                    _fsync_path(path.parent)  # the rename itself (the file is complete either way)
            return cls._open(path, metadata, durable=durable, lock=lock, owns_lock=own)
        except BaseException:
            if own:
                lock.release()
            raise

    @classmethod
    def resume(cls, path: str | Path, *, durable: bool = True, lock: FileLock | None = None) -> RunWriter:
        """Reopen a run file to add points; `.metadata` and `.completed` say what it holds.

        A read-only file is refused: nothing is changed. A file that still reads but can no longer be
        opened for writing (damaged beyond what the format guards against, or cut short) is repaired first
        (`repair`): its committed, intact points are copied into a fresh file that takes its name, and the
        original is kept beside it; `.repaired` then names the original, for the caller to say so.
        """
        path = Path(path)
        if not path.exists():
            raise DataFileError(str(path), "no such file")
        if not path.is_file():
            raise DataFileError(str(path), "not a file")
        if not os.access(path, os.W_OK) or not path.stat().st_mode & 0o222:
            raise DataFileError(
                str(path),
                "read-only: resuming writes to it, so nothing was done (make it writable to resume it, e.g. chmod u+w)",
            )
        own = lock is None
        lock = lock or lock_run_file(path)
        try:
            try:
                return cls._open(path, None, session="resume", durable=durable, lock=lock, owns_lock=own)
            except _ReopenFailed:
                kept = repair(path)  # raises DataFileError with the reason if nothing can be read
                writer = cls._open(path, None, session="resume", durable=durable, lock=lock, owns_lock=own)
                writer.repaired = kept
                return writer
        except BaseException:
            if own:
                lock.release()
            raise

    @classmethod
    def _open(
        cls,
        path: Path,
        metadata: RunMetadata | None,
        session: str | None = None,
        durable: bool = True,
        lock: FileLock | None = None,
        owns_lock: bool = True,
    ) -> RunWriter:
        if not h5py.is_hdf5(path):
            raise DataFileError(str(path), "not an HDF5 file (or not readable)")
        if path.resolve() in _OPEN:  # HDF5 would share the open file within a process: refuse instead
            raise DataFileError(str(path), "in use by another writer in this process")
        try:
            f = h5py.File(path, "r+", rdcc_nbytes=0)  # no chunk cache: raw writes go straight to the file
        except OSError as exc:
            if "unable to lock" in str(exc).lower():
                raise DataFileError(str(path), "in use by another process (a run still writing it?)") from None
            raise _ReopenFailed(str(path), f"cannot open for writing: {first_line(exc)}") from None
        try:
            check_format(f, str(path))
            meta = metadata if metadata is not None else load_metadata(f, str(path))
            writer = cls(path, f, meta, durable, lock if owns_lock else None)
            if session is not None:
                writer._add_session(session)
        except (OSError, KeyError, ValueError) as exc:
            f.close()
            raise _ReopenFailed(str(path), f"damaged: {first_line(exc)}") from None
        except BaseException:
            f.close()
            raise
        _OPEN.add(path.resolve())
        return writer

    # ---- writing --------------------------------------------------------------------------------

    @property
    def completed(self) -> frozenset[int]:
        """Plan indices of the points stored and committed so far."""
        return frozenset(self._completed)

    def read_back(self) -> Run:
        """The committed points as a reader sees them, through this writer's own handle."""
        return Run.read(self.path, self._f)

    def append(self, point: PointRecord, *, _stored_utc: str | None = None) -> None:
        """Store one point; returns once it is flushed and counted as committed.

        A disk too full for the point is refused before anything is written (the file keeps every point
        before it); a write that fails anyway closes the writer, with the system's reason.

        (`_stored_utc`: the original commit time of a point copied by a repair.)
        """
        if self._f is None:
            raise DataFileError(str(self.path), "the writer is closed")
        encoded = encode_point(point, str(self.path), stored=self._completed, simulation=self.metadata.simulation)
        needed = sum(a.nbytes for a in encoded.arrays.values()) + encoded.text_length + image.SPACE_MARGIN_BYTES
        free = image.free_bytes(self.path.parent)
        if free < needed:
            self.close()
            raise DataFileError(
                str(self.path),
                f"writing point {point.index} failed: No space left on device "
                f"({free} bytes free, the point needs about {needed}); every point before it "
                "is stored: free some space and resume",
            )
        try:
            self._write(point, encoded, _stored_utc or utc_now())
        except (OSError, RuntimeError, ValueError) as exc:
            self.close()
            raise DataFileError(str(self.path), f"writing point {point.index} failed: {first_line(exc)}") from None
        self._completed.add(point.index)

    def _write(self, p: PointRecord, encoded: EncodedPoint, stored_utc: str) -> None:
        arrays, nx = encoded.arrays, self._next
        trace_at = {key: nx["fr" if key.startswith("traces/frequency") else "rd"] for key in arrays}
        needs = {
            S.POINTS: self._n_points + 1,
            S.FITS: nx["fits"] + len(p.fits),
            S.TRUTH: nx["truth"] + len(p.truth or {}),
            S.TEXT: nx["text"] + encoded.text_length,
            **{key: trace_at[key] + len(arr) for key, arr in arrays.items()},
        }
        self._reserve(needs)

        for key, arr in arrays.items():
            if len(arr):
                self._ds[key][trace_at[key] : trace_at[key] + len(arr)] = arr
        lengths = {
            "fr": len(arrays[S.FR_FREQUENCY]) if S.FR_FREQUENCY in arrays else -1,
            "rd": len(arrays[S.RD_TIME]) if S.RD_TIME in arrays else -1,
            "text": len(encoded.text),
        }
        fit_texts = b"".join(encoded.fit_texts)
        blob = encoded.text + fit_texts
        if blob:
            self._ds[S.TEXT][nx["text"] : nx["text"] + len(blob)] = np.frombuffer(blob, dtype="u1")
        fits = fit_rows(p, encoded.fit_texts, nx["text"] + len(encoded.text))
        if len(fits):
            self._ds[S.FITS][nx["fits"] : nx["fits"] + len(fits)] = fits
        truth = truth_rows(p)
        if len(truth):
            self._ds[S.TRUTH][nx["truth"] : nx["truth"] + len(truth)] = truth

        row = point_row(p, nx, lengths, encoded.crc, stored_utc, self._ds[S.POINTS].dtype)
        if SUMMARY_CRC in row.dtype.names:  # schema 2 (a schema-1 file is continued as it is)
            row[SUMMARY_CRC] = summary_checksum(row, encoded.text, fits, fit_texts, truth)
        self._ds[S.POINTS][self._n_points] = row
        self._sync()  # every byte of the point is in the file before it is counted
        self._committed_ds[0] = self._n_points + 1
        self._sync()

        self._n_points += 1
        nx["fr"] += max(lengths["fr"], 0)
        nx["rd"] += max(lengths["rd"], 0)
        nx["text"] += encoded.text_length
        nx["fits"] += len(p.fits)
        nx["truth"] += len(p.truth or {})

    def _reserve(self, needs: dict[str, int]) -> None:
        """Grow any dataset too short for `needs` (doubling, whole chunks), then flush the growth alone."""
        grew = False
        for key, end in needs.items():
            ds = self._ds[key]
            if end > ds.shape[0]:
                chunk = S.STORE_BY_PATH[key].chunk
                size = max(end, 2 * ds.shape[0])
                ds.resize((-(-size // chunk) * chunk,))
                grew = True
        if grew:
            self._sync()

    def _add_session(self, kind: str) -> None:
        image.write_session(self._f, self._n_sessions, kind, self._n_points)
        self._sync()
        self._n_sessions += 1
        self._committed_ds[1] = self._n_sessions
        self._sync()

    def _sync(self) -> None:
        """Flush HDF5's buffers to the file; with `durable`, also to the disk (fdatasync: data and size)."""
        self._f.flush()
        if self.durable:
            os.fdatasync(self._f.id.get_vfd_handle())

    def close(self) -> None:
        """Flush and close the file and release its lock (safe to call twice)."""
        if self._f is not None:
            try:
                self._f.close()
            finally:
                self._f = None  # type: ignore[assignment]
                _OPEN.discard(self.path.resolve())
                if self._lock is not None:
                    self._lock.release()

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---- building a new file ------------------------------------------------------------------------


class _ReopenFailed(DataFileError):
    """The file is a run file but cannot be reopened for writing: `resume` repairs it."""


def lock_run_file(path: str | Path) -> FileLock:
    """The run file's lock (`NAME.h5.lock` beside it); a `DataFileError` naming the writer that holds it."""
    path = Path(path)
    try:
        return acquire(path.with_name(path.name + ".lock"), f"run file {path}")
    except LockedError as exc:
        if exc.holder.get("pid") == os.getpid():
            raise DataFileError(str(path), "in use by another writer in this process") from None
        raise DataFileError(str(path), f"in use by another process: {holder_text(exc.holder)}") from None
    except LabqError as exc:
        raise DataFileError(str(path), str(exc)) from None


def _cursors(rows: np.ndarray, fits: h5py.Dataset) -> dict[str, int]:
    """Where the next point's data goes in each ragged store, from the committed points."""
    if len(rows) == 0:
        return {"fr": 0, "rd": 0, "text": 0, "fits": 0, "truth": 0}
    n_fits = int(np.max(rows["fit_offset"] + rows["fit_count"]))
    text_end = int(np.max(rows["text_offset"] + rows["text_length"]))
    if n_fits:
        f = fits[:n_fits]
        text_end = max(text_end, int(np.max(f["text_offset"] + f["text_length"])))
    return {
        "fr": int(np.max(rows["fr_offset"] + np.maximum(rows["fr_length"], 0))),
        "rd": int(np.max(rows["rd_offset"] + np.maximum(rows["rd_length"], 0))),
        "text": text_end,
        "fits": n_fits,
        "truth": int(np.max(rows["truth_offset"] + np.maximum(rows["truth_count"], 0))),
    }


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def repair(path: str | Path) -> Path:
    """Rebuild `path` from its intact committed points; returns where the original was kept."""
    path = Path(path)
    try:
        run = open_run(path)
        with open_file(path) as f:
            history = f[S.SESSIONS][: committed_counts(f)["sessions"]]
    except DataFileError as exc:
        raise DataFileError(str(path), f"cannot be repaired: {exc.problem}") from None
    tmp = path.with_name(path.name + ".repairing")
    kept = path.with_name(f"{path.stem}.damaged-{utc_now()[:19].replace(':', '')}Z{path.suffix}")
    writer = RunWriter.create(tmp, run.metadata, overwrite=True, _history=history)
    try:
        for index in run.points["index"]:
            try:
                point = run.point(int(index))
            except DataFileError:
                continue  # damaged: not copied, so a resumed run measures it again
            writer.append(point, _stored_utc=run.stored_utc(int(index)))
        writer._add_session("repair")
    finally:
        writer.close()
    os.link(path, kept)  # the original stays reachable under its new name before the swap
    os.replace(tmp, path)
    return kept

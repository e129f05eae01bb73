"""A run file on disk, the parts its reader, writer and repair share: opening one read-only after
checking it is a labq run file of a schema this labq reads, its committed counts, its metadata (written
once when the file is made, read back as `RunMetadata`), a point's traces and their checksum.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import signal
import time
import zlib
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from labq.errors import DataFileError
from labq.store import schema as S
from labq.store.records import RunMetadata

TRACE_KEYS = (S.FR_FREQUENCY, S.FR_RESPONSE, S.FR_TIME, S.RD_TIME, S.RD_ENVELOPE)  # the checksum's order


def open_file(path: Path) -> h5py.File:
    """Open a run file read-only, after checking it is one this labq can read."""
    if not path.exists():
        raise DataFileError(str(path), "no such file")
    if not path.is_file():
        raise DataFileError(str(path), "not a file")
    if not _has_hdf5_signature(path):  # (not h5py.is_hdf5: it opens the file, taking HDF5's lock if it may)
        raise DataFileError(str(path), "not an HDF5 file, so not a labq run file")
    missing = missing_bytes(path)
    cut = f"truncated or damaged HDF5 file ({missing} bytes missing)" if missing else "truncated or damaged HDF5 file"
    if missing and not _padded_reads_safely(path):
        raise DataFileError(str(path), f"{cut}: what is left cannot be read (HDF5 loops or fails on the gap)")
    try:
        # No lock: a reader may look at a run while its writer appends (the writer keeps its own lock).
        f = _open_unlocked(path) if not missing else h5py.File(_ZeroPadded(path), "r")
    except OSError as exc:
        raise DataFileError(str(path), f"{cut}: {first_line(exc)}") from None
    try:
        check_format(f, str(path))
    except (OSError, KeyError, RuntimeError, ValueError) as exc:
        f.close()
        raise DataFileError(str(path), f"{cut}: {first_line(exc)}") from None
    except BaseException:
        f.close()
        raise
    return f


def _has_hdf5_signature(path: Path) -> bool:
    """The HDF5 signature at 0, 512, 1024, 2048... (where the format allows a superblock to start)."""
    try:
        with open(path, "rb") as fh:
            size, at = os.fstat(fh.fileno()).st_size, 0
            while at + 8 <= size:
                fh.seek(at)
                if fh.read(8) == HDF5_SIGNATURE:
                    return True
                at = 512 if at == 0 else 2 * at
    except OSError:
        return False
    return False


def _open_unlocked(path: Path) -> h5py.File:
    if os.environ.get("HDF5_USE_FILE_LOCKING", "").upper() not in ("", "FALSE"):
        # HDF5 then locks on every open whatever h5py asks: read through Python's file instead (no lock),
        # so a reader neither fails on a writer's lock nor keeps a writer from opening the file
        return h5py.File(_ZeroPadded(path), "r")
    try:
        return h5py.File(path, "r", locking=False)
    except OSError as exc:
        if "locking flag" not in str(exc):
            raise
        return h5py.File(path, "r")  # already open in this process (by a writer): HDF5 shares that handle


HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def missing_bytes(path: Path) -> int:
    """How many bytes short `path` is of the size its HDF5 superblock records (0 if none, or unknown)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(64)
            size = os.fstat(fh.fileno()).st_size
    except OSError:
        return 0
    if head[:8] != HDF5_SIGNATURE or len(head) < 64:
        return 0
    version = head[8]
    if version in (0, 1):  # base, free space, end of file, driver addresses after 16 (v1: 20) bytes
        width, at = head[13], 24 + 4 * version
    elif version in (2, 3):  # base, extension, end of file, root addresses after 12 bytes
        width, at = head[9], 12
    else:
        return 0
    if width not in (2, 4, 8):
        return 0
    base, _, eof = (int.from_bytes(head[at + i * width : at + (i + 1) * width], "little") for i in range(3))
    return max(base + eof - size, 0) if base + eof < 1 << 48 else 0


class _ZeroPadded(io.RawIOBase):
    """A truncated file read as if the bytes cut off were zeros, up to the size its superblock records."""

    def __init__(self, path: Path) -> None:
        self._fh = open(path, "rb")  # noqa: SIM115 (h5py owns it until closed)
        self._size = os.fstat(self._fh.fileno()).st_size + missing_bytes(path)
        self._pos = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        self._pos = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: self._size}[whence] + offset
        return self._pos

    def tell(self) -> int:
        return self._pos

    def readinto(self, buffer: bytearray | memoryview) -> int:  # type: ignore[override]
        n = max(min(len(buffer), self._size - self._pos), 0)
        got = os.pread(self._fh.fileno(), n, self._pos)
        view = memoryview(buffer).cast("B")
        view[: len(got)] = got
        view[len(got) : n] = bytes(n - len(got))
        self._pos += n
        return n

    def close(self) -> None:
        self._fh.close()
        super().close()


PROBE_TIMEOUT_S = 10.0  # plus the time to read the file at 50 MB/s
_probed: dict[tuple[str, int, int], bool] = {}


def _padded_reads_safely(path: Path) -> bool:
    """Whether the HDF5 library reads a cut file, zero-padded, without looping or crashing: zeros where
    its own structures were can send it into an endless loop, so a forked child reads every part first,
    within `PROBE_TIMEOUT_S` and the file's reading time (once per file state)."""
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _probed:
        pid = os.fork()
        if pid == 0:  # the child: read everything a command could, then report by exit status
            code = 1
            try:
                with h5py.File(_ZeroPadded(path), "r") as f:
                    check_format(f, str(path))
                    load_metadata(f, str(path))
                    rows = f[S.POINTS][: committed_counts(f)["points"]]
                    referenced(f, rows)
                    for r in rows:
                        with contextlib.suppress(ValueError):
                            read_traces(f, r)
                code = 0
            finally:
                os._exit(code)
        deadline = time.monotonic() + PROBE_TIMEOUT_S + st.st_size / 50e6
        while (done := os.waitpid(pid, os.WNOHANG))[0] == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        if done[0] == 0:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        _probed[key] = done[0] != 0 and os.waitstatus_to_exitcode(done[1]) == 0
    return _probed[key]


def check_format(f: h5py.File, where: str) -> None:
    """Raise `DataFileError` unless `f` is a labq run file of a schema this labq reads, with every part."""
    try:
        fmt = f.attrs.get("labq_format")
        version = f.attrs.get("schema_version")
    except (OSError, KeyError) as exc:
        raise DataFileError(where, f"damaged HDF5 file: {first_line(exc)}") from None
    if isinstance(fmt, bytes):
        fmt = fmt.decode(errors="replace")
    if fmt != S.FORMAT_NAME:
        raise DataFileError(where, "an HDF5 file, but not a labq run file (no labq_format attribute)")
    try:
        version = int(version)
    except (TypeError, ValueError):
        raise DataFileError(where, f"labq run file with an unreadable schema_version {version!r}") from None
    if version > S.SUPPORTED_SCHEMA:
        from labq import __version__

        made_by = f.attrs.get("labq_version", "?")
        raise DataFileError(
            where,
            f"written with run-file schema {version} (labq {made_by}); this labq {__version__} reads up to "
            f"schema {S.SUPPORTED_SCHEMA}: upgrade labq",
        )
    if version < 1:
        raise DataFileError(where, f"labq run file with an invalid schema_version {version}")
    missing = [name for name in S.REQUIRED if name not in f]
    if missing:
        raise DataFileError(where, f"damaged labq run file: missing /{missing[0]}")


def referenced(f: h5py.File, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, bytes]:
    """The `/fits` and `/simulation_truth` rows and the `/text` bytes that `rows` point into, as far as
    the datasets reach (a damaged row may point anywhere: `labq.store.integrity` judges it)."""

    def end(ends: np.ndarray, name: str) -> int:
        return int(min(max(int(np.max(ends, initial=0)), 0), f[name].shape[0]))

    n_fits = end(rows["fit_offset"] + rows["fit_count"], S.FITS)
    n_truth = end(rows["truth_offset"] + np.maximum(rows["truth_count"], 0), S.TRUTH)
    fits = f[S.FITS][:n_fits]
    text_ends = [rows["text_offset"] + rows["text_length"], fits["text_offset"] + fits["text_length"]]
    n_text = end(np.concatenate(text_ends), S.TEXT)
    return fits, f[S.TRUTH][:n_truth], f[S.TEXT][:n_text].tobytes()


def committed_counts(f: h5py.File) -> dict[str, int]:
    """The committed points and sessions, capped by what the datasets can hold."""
    raw = np.asarray(f[S.COMMITTED][:], dtype=np.int64)
    points = int(min(max(raw[0], 0), f[S.POINTS].shape[0]))
    sessions = int(min(max(raw[1], 0), f[S.SESSIONS].shape[0]))
    return {"points": points, "sessions": sessions}


def metadata_checksum(m: RunMetadata) -> int:
    """CRC-32 of every field of the metadata (schema 2's `/run` attribute `metadata_crc32`): a bit flipped
    in a stored protocol, bench, device text or plan is found instead of read as what was run."""
    return zlib.crc32(json.dumps(asdict(m), sort_keys=True, default=str).encode())


def write_metadata(f: h5py.File, m: RunMetadata) -> None:
    """The file's attributes and the `/run` group of a new file (`load_metadata` reads them back)."""
    m = replace(m, schema_version=S.SCHEMA_VERSION)  # what the file says (a repaired old run: the new schema)
    f.attrs["labq_format"] = S.FORMAT_NAME
    f.attrs["schema_version"] = S.SCHEMA_VERSION
    f.attrs["labq_version"] = m.labq_version
    f.attrs["created_utc"] = m.created_utc
    run = f.create_group(S.RUN_GROUP)
    run.attrs["protocol_name"] = m.protocol_name
    run.attrs["simulation"] = bool(m.simulation)
    run.attrs["operator_note"] = m.operator_note
    if m.seed is not None:
        run.attrs["seed"] = np.int64(m.seed)
    text = h5py.string_dtype()
    run.create_dataset("protocol_text", data=m.protocol_text, dtype=text)
    run.create_dataset("bench_text", data=m.bench_text, dtype=text)
    names = list(m.device_texts)
    for key, values in (("device_names", names), ("device_texts", [m.device_texts[n] for n in names])):
        run.create_dataset(key, data=np.array(values, dtype=object), dtype=text, shape=(len(names),))
    instruments: dict[str, dict[str, Any]] = {}
    for name in sorted(set(m.instrument_identities) | set(m.instrument_settings)):
        entry = instruments[name] = {}
        if name in m.instrument_identities:
            entry["identity"] = m.instrument_identities[name]
        if name in m.instrument_settings:
            entry["settings"] = m.instrument_settings[name]
    run.create_dataset("instruments", data=S.to_json(instruments), dtype=text)
    run.create_dataset("plan", data=S.to_json(m.plan), dtype=text)
    run.create_dataset("sources", data=S.to_json(m.sources), dtype=text)
    run.attrs["metadata_crc32"] = np.uint32(metadata_checksum(m))


def load_metadata(f: h5py.File, where: str) -> RunMetadata:
    """The run's metadata as stored when the file was created."""
    run = f[S.RUN_GROUP]
    instruments = S.from_json(text_of(run["instruments"][()])) or {}
    names = [text_of(v) for v in run["device_names"][()]]
    texts = [text_of(v) for v in run["device_texts"][()]]
    seed = run.attrs.get("seed")
    meta = RunMetadata(
        protocol_name=text_of(run.attrs["protocol_name"]),
        protocol_text=text_of(run["protocol_text"][()]),
        bench_text=text_of(run["bench_text"][()]),
        device_texts=dict(zip(names, texts, strict=True)),
        seed=None if seed is None else int(seed),
        simulation=bool(run.attrs["simulation"]),
        operator_note=text_of(run.attrs["operator_note"]),
        instrument_identities={k: v["identity"] for k, v in instruments.items() if "identity" in v},
        instrument_settings={k: v["settings"] for k, v in instruments.items() if "settings" in v},
        plan=S.from_json(text_of(run["plan"][()])) or [],
        sources=S.from_json(text_of(run["sources"][()])) or {},
        labq_version=text_of(f.attrs["labq_version"]),
        schema_version=int(f.attrs["schema_version"]),
        created_utc=text_of(f.attrs["created_utc"]),
    )
    stored = run.attrs.get("metadata_crc32")  # schema 1 files have none
    if stored is not None and int(stored) != metadata_checksum(meta):
        raise DataFileError(
            where,
            "damaged: its metadata (protocol, bench, device texts, plan) does not match its "
            "checksum, so what was run is not known",
        )
    return meta


def read_traces(f: h5py.File, r: np.void) -> dict[str, np.ndarray]:
    """The trace arrays of the point in row `r` (only those it has); ValueError if a dataset is short."""
    out: dict[str, np.ndarray] = {}
    for keys, off, length in (
        ((S.FR_FREQUENCY, S.FR_RESPONSE, S.FR_TIME), r["fr_offset"], r["fr_length"]),
        ((S.RD_TIME, S.RD_ENVELOPE), r["rd_offset"], r["rd_length"]),
    ):
        if length < 0:
            continue
        for key in keys:
            try:
                ds = f[key]
                if off + length > ds.shape[0]:
                    raise ValueError(f"/{key} is shorter than point {int(r['index'])} says")
                out[key] = ds[int(off) : int(off + length)] if length else np.zeros(0, dtype=ds.dtype)
            except (KeyError, OSError, RuntimeError) as exc:  # HDF5's own structures damaged (or cut off)
                raise ValueError(f"/{key} unreadable: {first_line(exc)}") from None
    return out


def checksum(arrays: dict[str, np.ndarray], text: bytes) -> int:
    """CRC-32 of a point's trace arrays (in `TRACE_KEYS` order) and then its JSON text."""
    crc = 0
    for key in TRACE_KEYS:
        if key in arrays:
            crc = zlib.crc32(np.ascontiguousarray(arrays[key]).data, crc)
    return zlib.crc32(text, crc)


def text_of(value: Any) -> str:
    """A stored string (bytes, a 0-d array or str) as str."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray) and value.shape == ():
        return text_of(value[()])
    return str(value)


def first_line(exc: BaseException) -> str:
    """An exception's first line, for one-line errors, with the system's reason when HDF5 names an errno
    on a later line (`No space left on device`)."""
    text = str(exc).strip()
    line = (text.splitlines() or [type(exc).__name__])[0]
    found = re.search(r"errno = (\d+)", text)
    code = int(found.group(1)) if found else getattr(exc, "errno", None)
    if code:
        reason = os.strerror(code)
        if reason not in line:
            line = f"{line.split(' (', 1)[0]}: {reason}"
    return line

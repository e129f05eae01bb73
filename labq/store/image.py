"""A new run file's first bytes: built in memory, then written with its reserved space left as holes.

HDF5 never writes to a disk that may be full: the file is built in an in-memory image, the free space is
checked against what the image really needs, and only then is it written out (`RunWriter.create`).
"""

from __future__ import annotations

import errno
import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from labq import __version__
from labq.store import schema as S
from labq.store.records import RunMetadata, utc_now
from labq.store.runfile import write_metadata


def new_file_image(metadata: RunMetadata, history: list[Any]) -> bytes:
    """A new run file's bytes, built in memory: HDF5 never writes to a disk that may be full."""
    with h5py.File(f"labq-new-{id(metadata)}", "w", driver="core", backing_store=False) as f:
        build(f, metadata)
        for i, row in enumerate(history):
            write_session(f, i, "create", 0, row)
        f[S.COMMITTED][:] = [0, len(history)]
        f.flush()
        return f.id.get_file_image()


def write_image(path: Path, image: bytes, durable: bool) -> None:
    """Write `image` to `path`, leaving its runs of zeros as holes (the space reserved for traces)."""
    if free_bytes(path.parent) < nonzero_bytes(image) + SPACE_MARGIN_BYTES:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
    try:
        view = memoryview(image)
        for at in range(0, len(image), _BLOCK):
            block = view[at : at + _BLOCK]
            if block != _ZEROS[: len(block)]:
                os.pwrite(fd, block, at)
        os.ftruncate(fd, len(image))
        if durable:
            os.fsync(fd)
    finally:
        os.close(fd)


_BLOCK = 1 << 16
_ZEROS = bytes(_BLOCK)
SPACE_MARGIN_BYTES = 1 << 20  # room for HDF5's own growth (chunk index, grown datasets) beyond a point's data


def nonzero_bytes(image: bytes) -> int:
    return sum(_BLOCK for at in range(0, len(image), _BLOCK) if image[at : at + _BLOCK].strip(b"\0"))


def free_bytes(directory: Path) -> int:
    try:
        st = os.statvfs(directory)
    except OSError:
        return 1 << 62  # unknown: let the write itself say
    return st.f_bavail * st.f_frsize


def build(f: h5py.File, m: RunMetadata) -> None:
    write_metadata(f, m)
    f.create_dataset(S.COMMITTED, data=np.zeros(2, dtype="<i8"))
    f[S.COMMITTED].attrs["fields"] = list(S.COMMITTED_FIELDS)
    for store in S.STORES:
        dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
        dcpl.set_alloc_time(h5py.h5d.ALLOC_TIME_EARLY)  # space exists before any point is written
        if store.dtype.names is None:  # traces and text: growth only reserves space, no fill is written
            dcpl.set_fill_time(h5py.h5d.FILL_TIME_NEVER)
        ds = f.create_dataset(
            store.path,
            shape=(store.chunk,),
            maxshape=(None,),
            chunks=(store.chunk,),
            dtype=store.dtype,
            fillvalue=store.fill,
            dcpl=dcpl,
        )
        ds.attrs["description"] = store.description


def write_session(f: h5py.File, at: int, kind: str, points_at_start: int, row: Any = None) -> None:
    ds = f[S.SESSIONS]
    if at >= ds.shape[0]:
        ds.resize((ds.shape[0] + S.STORE_BY_PATH[S.SESSIONS].chunk,))
        f.flush()
    ds[at] = row if row is not None else (kind.encode(), utc_now().encode(), __version__.encode(), points_at_start)

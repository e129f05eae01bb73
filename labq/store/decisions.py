"""An adaptive run's decisions in its run file: every candidate scored, the choice, and why.

    /decisions/rows        (n, text_offset, text_length, crc32): one row per decision
    /decisions/text        uint8: each decision's JSON document (UTF-8)
    /decisions/committed   int64[1]: decisions committed (rows beyond are not data)

Written like the points (`labq.store.writer`): the JSON text and the row go into space that already
exists, the file is flushed, then the committed count is written and flushed again, so a `kill -9` leaves
every committed decision intact and the one in flight uncounted. The CRC-32 covers the decision's
number and its text; a decision that fails it is reported as damaged, never read as a choice.
"""

from __future__ import annotations

import json
import zlib
from pathlib import Path
from typing import Any

import h5py
import numpy as np

GROUP = "decisions"
ROWS, TEXT, COMMITTED = f"{GROUP}/rows", f"{GROUP}/text", f"{GROUP}/committed"
ROW_DTYPE = np.dtype([("n", "<i8"), ("text_offset", "<i8"), ("text_length", "<i8"), ("crc32", "<u4")])
_CHUNK = {ROWS: 256, TEXT: 1 << 16}


def decision_crc(n: int, text: bytes) -> int:
    return zlib.crc32(text, zlib.crc32(int(n).to_bytes(8, "little", signed=True)))


class DecisionLog:
    """Appends decisions to the run file a `RunWriter` holds open (its lock covers them too)."""

    def __init__(self, writer: Any) -> None:
        self._writer = writer
        f = writer._f  # the store's own writer: one file, one lock, one flush
        if GROUP not in f:
            group = f.create_group(GROUP)
            group.attrs["description"] = "adaptive decisions: candidates scored, the choice, why (JSON)"
            for path, dtype in ((ROWS, ROW_DTYPE), (TEXT, np.dtype("u1"))):
                f.create_dataset(path, shape=(_CHUNK[path],), maxshape=(None,), chunks=(_CHUNK[path],), dtype=dtype)
            f.create_dataset(COMMITTED, data=np.zeros(1, dtype="<i8"))
            writer._sync()
        self._f = f
        self.decisions, self.damaged = _read(f)
        n = _committed(f)
        rows = f[ROWS][:n]
        self._n = n
        self._text_end = int(np.max(rows["text_offset"] + rows["text_length"], initial=0))

    def append(self, decision: dict[str, Any]) -> None:
        """Store one decision (its `n` is set here: the count so far); returns once it is committed."""
        f = self._f
        decision = {**decision, "n": len(self.decisions)}
        text = json.dumps(decision, allow_nan=True, separators=(",", ":")).encode()
        rows, blob = f[ROWS], f[TEXT]
        grew = False
        for ds, end in ((rows, self._n + 1), (blob, self._text_end + len(text))):
            if end > ds.shape[0]:
                chunk = ds.chunks[0]
                ds.resize((-(-max(end, 2 * ds.shape[0]) // chunk) * chunk,))
                grew = True
        if grew:
            self._writer._sync()
        blob[self._text_end : self._text_end + len(text)] = np.frombuffer(text, dtype="u1")
        rows[self._n] = (decision["n"], self._text_end, len(text), decision_crc(decision["n"], text))
        self._writer._sync()
        f[COMMITTED][0] = self._n + 1
        self._writer._sync()
        self._n += 1
        self._text_end += len(text)
        self.decisions.append(decision)


def _committed(f: h5py.File) -> int:
    return int(min(max(int(f[COMMITTED][0]), 0), f[ROWS].shape[0]))


def _read(f: h5py.File) -> tuple[list[dict[str, Any]], list[str]]:
    if GROUP not in f:
        return [], []
    rows = f[ROWS][: _committed(f)]
    end = int(min(np.max(rows["text_offset"] + rows["text_length"], initial=0), f[TEXT].shape[0]))
    text = f[TEXT][:end].tobytes()
    out, damaged = [], []
    for pos, r in enumerate(rows):
        at, length = int(r["text_offset"]), int(r["text_length"])
        own = text[at : at + length]
        if at < 0 or length <= 0 or at + length > len(text) or decision_crc(int(r["n"]), own) != int(r["crc32"]):
            damaged.append(f"decision {pos}: does not match its checksum (damaged)")
            continue
        try:
            out.append(json.loads(own))
        except ValueError:
            damaged.append(f"decision {pos}: unreadable text (damaged)")
    return out, damaged


def read_decisions(path: str | Path) -> tuple[list[dict[str, Any]], list[str]]:
    """The committed decisions of a run file (read-only) and one line per damaged one."""
    from labq.store.runfile import open_file

    with open_file(Path(path)) as f:
        return _read(f)

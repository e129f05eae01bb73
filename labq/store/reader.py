"""Reading run files: `open_run(path) -> Run` with the metadata, a points table and every trace.

Only committed points are read (the first `committed[0]` rows): whatever a killed writer left beyond
them is ignored. Of those, a point whose summary fails its checksum (`labq.store.integrity`) is left out
and listed in `Run.damaged`; a point's traces are checked when read (`trace`, `verify`). A file cut short
is read with the missing bytes as zeros (`Run.missing_bytes`), so the checksums say what survived. A
file that is missing, not HDF5, damaged beyond that, foreign or of a newer schema raises
`DataFileError` with a one-line reason.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import h5py
import numpy as np

from labq.errors import DataFileError
from labq.results import FitResult
from labq.roles import FrequencyResponse, Ringdown
from labq.store import schema as S
from labq.store.integrity import Damage, select
from labq.store.records import PointRecord, PointTraces, RunMetadata
from labq.store.runfile import (
    checksum,
    committed_counts,
    first_line,
    load_metadata,
    missing_bytes,
    open_file,
    read_traces,
    referenced,
    text_of,
)

if TYPE_CHECKING:
    import pandas as pd

# The points table's columns as `Run.points` gives them: the stored summary columns (the layout columns
# after them are left out), the point's text fields after `status`, then what the layout tells.
_SUMMARY = S.POINT_DTYPE.names[: S.POINT_DTYPE.names.index("fr_offset")]
_AFTER_STATUS = _SUMMARY.index("status") + 1
POINT_COLUMNS = (
    *_SUMMARY[:_AFTER_STATUS],
    "reasons",
    "error",
    *_SUMMARY[_AFTER_STATUS:],
    "n_fits",
    "has_frequency_response",
    "has_ringdown",
    "has_truth",
)


def _objects(values: list[Any]) -> np.ndarray:
    """A 1-d object array of `values` (tuples stay elements, not rows)."""
    out = np.empty(len(values), dtype=object)
    for i, value in enumerate(values):
        out[i] = value
    return out


def open_run(path: str | Path) -> Run:
    """Read a run file's metadata and committed points (traces are read on demand)."""
    path = Path(path)
    with open_file(path) as f:
        try:
            return Run.read(path, f)
        except (OSError, KeyError, ValueError, TypeError, UnicodeDecodeError) as exc:
            raise DataFileError(str(path), f"damaged run file: {first_line(exc)}") from None


class Run:
    """A run file as read: `.metadata`, `.points` (DataFrame), `.trace(i)`, `.fits(i)`, `.truth(i)`."""

    def __init__(
        self,
        path: Path,
        metadata: RunMetadata,
        rows: np.ndarray,
        fit_rows: np.ndarray,
        truth_rows: np.ndarray,
        session_rows: np.ndarray,
        text: bytes,
    ) -> None:
        self.path, self.metadata = path, metadata
        self._rows, self._fit_rows, self._truth_rows, self._text = rows, fit_rows, truth_rows, text
        self._session_rows = session_rows
        self.damaged: tuple[Damage, ...] = ()  # committed points that fail a check, not read as data
        self.summaries_checked = True  # False for a schema-1 file: no checksum covers its summary rows
        self.missing_bytes = 0  # a truncated file: how many bytes short it is (read as zeros)
        docs, kept = [], []
        for k, r in enumerate(rows):
            try:
                docs.append(S.from_json(self._slice_text(r["text_offset"], r["text_length"])) or {})
                kept.append(k)
            except ValueError as exc:  # (UnicodeDecodeError is one) only a schema-1 file's rows get here
                self.damaged += (Damage(int(r["index"]), f"point {int(r['index'])}: unreadable text: {exc}"),)
        self._rows, self._docs = rows[kept], docs
        self._at = {int(i): k for k, i in enumerate(self._rows["index"])}
        self._columns: dict[str, np.ndarray] | None = None

    @classmethod
    def read(cls, path: Path, f: h5py.File) -> Run:
        """The committed points of the open file `f` that pass their summary checks."""
        metadata = load_metadata(f, str(path))
        counts = committed_counts(f)
        rows = f[S.POINTS][: counts["points"]]
        fit_rows, truth_rows, text = referenced(f, rows)
        chosen = select(rows, fit_rows, truth_rows, text)
        run = cls(path, metadata, chosen.rows, fit_rows, truth_rows, f[S.SESSIONS][: counts["sessions"]], text)
        run.damaged = chosen.damaged + run.damaged
        run.summaries_checked, run.missing_bytes = chosen.checked, missing_bytes(path)
        return run

    def without(self, indices: list[int]) -> Run:
        """This run with the points `indices` left out (a follower's points that are not yet proven)."""
        keep = ~np.isin(self._rows["index"], indices)
        run = Run(
            self.path, self.metadata, self._rows[keep], self._fit_rows, self._truth_rows, self._session_rows, self._text
        )
        run.damaged, run.summaries_checked, run.missing_bytes = self.damaged, self.summaries_checked, self.missing_bytes
        return run

    # ---- tables ---------------------------------------------------------------------------------

    @property
    def completed(self) -> frozenset[int]:
        """Plan indices of the stored points (those that passed their summary checks)."""
        return frozenset(self._at)

    @property
    def rows(self) -> np.ndarray:
        """The trusted `/points` rows as stored, one per index (the writer continues after them)."""
        return self._rows

    @property
    def points(self) -> pd.DataFrame:
        """One row per stored point, in the order stored; the summary fit is the point's first fit."""
        import pandas as pd

        return pd.DataFrame(self.point_columns(), columns=list(POINT_COLUMNS))

    def point_columns(self) -> dict[str, np.ndarray]:
        """`points` as numpy columns, by name in `POINT_COLUMNS` order (text as object arrays of str),
        for readers that do not need pandas (its import costs more than a report's reading)."""
        if self._columns is None:
            r = self._rows
            data: dict[str, np.ndarray] = {}
            for name in POINT_COLUMNS:
                if name == "reasons":
                    data[name] = _objects([tuple(d.get("reasons", ())) for d in self._docs])
                elif name == "error":
                    data[name] = _objects([d.get("error", "") for d in self._docs])
                elif name == "n_fits":
                    data[name] = r["fit_count"].astype(int)
                elif name == "has_frequency_response":
                    data[name] = r["fr_length"] >= 0
                elif name == "has_ringdown":
                    data[name] = r["rd_length"] >= 0
                elif name == "has_truth":
                    data[name] = r["truth_count"] >= 0
                elif r.dtype[name].kind == "S":
                    data[name] = _objects([text_of(v) for v in r[name]])
                else:
                    data[name] = np.array(r[name])
            self._columns = data
        return {name: column.copy() for name, column in self._columns.items()}

    @property
    def fits_table(self) -> pd.DataFrame:
        """Every fit result: `point_index`, `method`, `f0_hz` ... `n`, `flags`, `extra`."""
        import pandas as pd

        rows = _owned(self._fit_rows, self._rows["fit_offset"], self._rows["fit_count"], self._fit_rows.dtype)
        docs = [S.from_json(self._slice_text(r["text_offset"], r["text_length"])) or {} for r in rows]
        return pd.DataFrame(
            {
                "point_index": rows["point_index"],
                "method": [text_of(v) for v in rows["method"]],
                **{k: rows[k] for k in ("f0_hz", "f0_sigma_hz", "q", "q_sigma", "chi2_red", "n")},
                "flags": [tuple(d.get("flags", ())) for d in docs],
                "extra": [d.get("extra", {}) for d in docs],
            }
        )

    @property
    def truth_table(self) -> pd.DataFrame:
        """Simulation truth in long form: `point_index`, `quantity`, `value` (empty for a real run)."""
        import pandas as pd

        return pd.DataFrame(self.truth_columns())

    def truth_columns(self) -> dict[str, np.ndarray]:
        """`truth_table` as numpy columns (no pandas)."""
        counts = np.maximum(self._rows["truth_count"], 0)
        t = _owned(self._truth_rows, self._rows["truth_offset"], counts, self._truth_rows.dtype)
        return {
            "point_index": np.array(t["point_index"]),
            "quantity": _objects([text_of(v) for v in t["quantity"]]),
            "value": np.array(t["value"]),
        }

    @property
    def sessions(self) -> pd.DataFrame:
        """The writer sessions: `kind` (create, resume, repair), `utc`, `labq_version`, `points_at_start`."""
        import pandas as pd

        s = self._session_rows
        return pd.DataFrame(
            {
                "kind": [text_of(v) for v in s["kind"]],
                "utc": [text_of(v) for v in s["utc"]],
                "labq_version": [text_of(v) for v in s["labq_version"]],
                "points_at_start": s["points_at_start"],
            }
        )

    # ---- one point ------------------------------------------------------------------------------

    def _row(self, index: int) -> np.void:
        try:
            return self._rows[self._at[int(index)]]
        except KeyError:
            damage = next((d for d in self.damaged if d.index == int(index)), None)
            problem = damage.problem if damage is not None else f"no point {index} in this run"
            raise DataFileError(str(self.path), problem) from None

    def fits(self, index: int) -> tuple[FitResult, ...]:
        """The fit results of point `index`, the chosen one first."""
        r = self._row(index)
        out = []
        for fr in self._fit_rows[r["fit_offset"] : r["fit_offset"] + r["fit_count"]]:
            doc = S.from_json(self._slice_text(fr["text_offset"], fr["text_length"])) or {}
            out.append(
                FitResult(**_values(fr, _FIT_FIELDS), flags=tuple(doc.get("flags", ())), extra=doc.get("extra", {}))
            )
        return tuple(out)

    def truth(self, index: int) -> dict[str, float] | None:
        """Simulation truth of point `index` (None if none was recorded)."""
        r = self._row(index)
        if r["truth_count"] < 0:
            return None
        t = self._truth_rows[r["truth_offset"] : r["truth_offset"] + r["truth_count"]]
        return {text_of(q): float(v) for q, v in zip(t["quantity"], t["value"], strict=True)}

    def trace(self, index: int) -> PointTraces:
        """The raw traces of point `index`, checked against their stored checksum."""
        r = self._row(index)
        doc = self._docs[self._at[int(index)]]
        try:
            with open_file(self.path) as f:
                arrays = self.checked_traces(f, r)
        except _Damaged:
            problem = f"point {index}: traces do not match their checksum (damaged)"
            raise DataFileError(str(self.path), problem) from None
        except (OSError, ValueError) as exc:
            raise DataFileError(str(self.path), f"point {index}: traces unreadable: {first_line(exc)}") from None
        fr = rd = None
        if r["fr_length"] >= 0:
            fr = FrequencyResponse(
                frequency_hz=arrays[S.FR_FREQUENCY],
                response=arrays[S.FR_RESPONSE],
                time_s=arrays[S.FR_TIME],
                settings=doc.get("frequency_response_settings") or {},
            )
        if r["rd_length"] >= 0:
            rd = Ringdown(
                time_s=arrays[S.RD_TIME],
                envelope=arrays[S.RD_ENVELOPE],
                demod_hz=float(r["rd_demod_hz"]),
                time_constant_s=None if math.isnan(r["rd_time_constant_s"]) else float(r["rd_time_constant_s"]),
                filter_order=None if r["rd_filter_order"] < 0 else int(r["rd_filter_order"]),
                drive_off_time_s=float(r["rd_drive_off_time_s"]),
                settings=doc.get("ringdown_settings") or {},
            )
        return PointTraces(frequency_response=fr, ringdown=rd)

    def point(self, index: int) -> PointRecord:
        """Point `index` as the `PointRecord` that was stored."""
        r = self._row(index)
        doc = self._docs[self._at[int(index)]]
        traces = self.trace(index)
        return PointRecord(
            **_values(r, _POINT_FIELDS),
            frequency_response=traces.frequency_response,
            ringdown=traces.ringdown,
            fits=self.fits(index),
            reasons=tuple(doc.get("reasons", ())),
            error=doc.get("error", ""),
            truth=self.truth(index),
            conditions=doc.get("conditions", {}),
        )

    def stored_utc(self, index: int) -> str:
        """When point `index` was committed (UTC)."""
        return text_of(self._row(index)["stored_utc"])

    def verify(self, file: h5py.File | None = None) -> list[int]:
        """Check every point's traces (and JSON text) against their checksums; the indices that fail.

        The summaries were checked when the file was opened (`damaged`); this reads every trace."""
        bad = []
        with contextlib.nullcontext(file) if file is not None else open_file(self.path) as f:
            for r in self._rows:
                try:
                    self.checked_traces(f, r)
                except (OSError, ValueError):
                    bad.append(int(r["index"]))
        return bad

    def checked_traces(self, f: h5py.File, r: np.void) -> dict[str, np.ndarray]:
        """A point's trace arrays, checked against its stored checksum (`_Damaged` if they fail it)."""
        arrays = read_traces(f, r)
        if checksum(arrays, self._slice_text(r["text_offset"], r["text_length"]).encode()) != int(r["crc32"]):
            raise _Damaged
        return arrays

    def _slice_text(self, offset: int, length: int) -> str:
        return self._text[int(offset) : int(offset) + int(length)].decode("utf-8")

    def __len__(self) -> int:
        return len(self._rows)

    def __repr__(self) -> str:
        return f"Run({str(self.path)!r}, protocol={self.metadata.protocol_name!r}, points={len(self)})"


class _Damaged(ValueError):
    """A point's traces read, but do not match their checksum."""


# The stored row fields that are `FitResult` and `PointRecord` fields of the same name.
_FIT_FIELDS = tuple(f.name for f in fields(FitResult) if f.name in S.FIT_DTYPE.names)
_POINT_FIELDS = tuple(f.name for f in fields(PointRecord) if f.name in S.POINT_DTYPE.names)


def _owned(table: np.ndarray, offsets: np.ndarray, counts: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """The rows of `table` that the trusted points own (`offsets`/`counts` per point), in point order."""
    parts = [table[int(o) : int(o) + int(c)] for o, c in zip(offsets, counts, strict=True)]
    return np.concatenate(parts) if parts else np.zeros(0, dtype=dtype)


def _values(row: np.void, names: tuple[str, ...]) -> dict[str, Any]:
    """Fields of a stored row as Python values: text as str, integers as int, the rest as float."""
    out: dict[str, Any] = {}
    for name in names:
        kind = row.dtype[name].kind
        out[name] = text_of(row[name]) if kind == "S" else int(row[name]) if kind in "iu" else float(row[name])
    return out

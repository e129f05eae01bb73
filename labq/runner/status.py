"""A run's live status, published beside its run file for anyone watching: `RUN.h5.status.json`.

`execute` keeps it up to date: at every runner event it is rewritten whole (a temporary file renamed over
it, so a reader never sees half of it) with the phase and the point in flight, the lab time, the link
faults met so far and the last few things the runner said; at the end, how the run ended (`OUTCOMES`).
`duts` holds the phase of every DUT with a point in flight: several at once when the DUTs of one
temperature are measured together (`[measure] parallel`); `phase` and `point` are the latest event's.
A reader needs nothing from the run file's writer to read it, and the run file is complete without it:
it is advisory. A killed run leaves the last status it wrote ("running", with the pid and host of a
process that is gone), which `writer_alive` recognises.

    {"format": "labq-run-status", "version": 1, "state": "running", "phase": "settle",
     "message": "settling at 20 °C", "point": {"index": 3, "dut": "gyro1", ...}, "done": 3, "total": 12,
     "lab_time_s": 4200.0, "estimate_lab_time_s": 23000.0, "link_faults": 0, "pid": 4242, "host": "bench-pc",
     "duts": {"gyro1": {"phase": "ring-down", "message": "...", "index": 3}},
     "started_utc": "...", "updated_utc": "...",
     "recent": [{"utc": "...", "lab_time_s": 4100.0, "phase": "...", "message": "..."}, ...]}
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING, Any

from labq.atomic import replace_json
from labq.store.records import utc_now

if TYPE_CHECKING:
    from labq.runner.engine import Event, RunSummary

FORMAT = "labq-run-status"
SUFFIX = ".status.json"
# How a run ended: every planned point stored; stopped by a chamber alarm; stopped by a failed point (the
# protocol's on_fault = "stop"); stopped by Ctrl-C or SIGTERM; ended by an error (a file or the bench).
OUTCOMES = ("finished", "alarm", "fault", "interrupted", "error")
RECENT = 20  # runner messages kept


def status_path(run_file: str | Path) -> Path:
    """Where the status of `run_file` is published."""
    run_file = Path(run_file)
    return run_file.with_name(run_file.name + SUFFIX)


def outcome_of(summary: RunSummary, planned: int, stored: int) -> str:
    """One of `OUTCOMES` for a run that returned `summary` with `stored` of `planned` points in its file."""
    if summary.stop_kind:
        return summary.stop_kind
    return "finished" if stored >= planned else "interrupted"


class StatusBoard:
    """Publishes a run's status: call it with each runner `Event`, then `finish` once."""

    def __init__(self, run_file: str | Path, total: int, done: int, estimate_lab_time_s: float | None) -> None:
        self.path = status_path(run_file)
        self._recent: deque[dict[str, Any]] = deque(maxlen=RECENT)
        self._doc: dict[str, Any] = {
            "format": FORMAT,
            "version": 1,
            "state": "running",
            "phase": "",
            "message": "starting",
            "point": None,
            "done": done,
            "total": total,
            "lab_time_s": 0.0,
            "estimate_lab_time_s": _finite(estimate_lab_time_s),
            "link_faults": 0,
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started_utc": utc_now(),
            "updated_utc": "",
            "recent": [],
            "duts": {},
        }
        self._write()

    def __call__(self, event: Event) -> None:
        doc = self._doc
        doc["lab_time_s"], doc["link_faults"] = _finite(event.lab_time_s), event.link_faults
        if event.kind == "point" and event.record is not None:
            r = event.record
            doc.update(done=event.done, phase="", point=None, message=f"stored point {r.index} ({r.status})")
            doc["duts"].pop(r.device, None)
            self._note("stored", doc["message"])
        else:
            p = event.point
            point = (
                None
                if p is None
                else {
                    "index": p.index,
                    "dut": p.dut,
                    "mode": p.mode,
                    "repeat": p.repeat,
                    "temperature_c_set": _finite(p.temperature_c_set),
                    "pressure_pa_set": _finite(p.pressure_pa_set),
                    "method": p.method,
                }
            )
            doc.update(phase=event.phase, message=event.message, point=point)
            if p is not None:
                doc["duts"][p.dut] = {"phase": event.phase, "message": event.message, "index": p.index}
            self._note(event.phase, event.message)
        self._write()

    def finish(self, outcome: str, message: str = "") -> None:
        """The run has ended with `outcome` (one of `OUTCOMES`); `message` says why it stopped."""
        self._doc.update(state=outcome, phase="", point=None, message=message or outcome, duts={})
        self._note(outcome, message or outcome)
        self._write()

    def _note(self, phase: str, message: str) -> None:
        self._recent.append(
            {"utc": utc_now(), "lab_time_s": self._doc["lab_time_s"], "phase": phase, "message": message}
        )

    def _write(self) -> None:
        self._doc["updated_utc"] = utc_now()
        self._doc["recent"] = list(self._recent)
        # advisory: a status that cannot be written must not stop the run (its file is the record)
        with contextlib.suppress(OSError):
            replace_json(self.path, self._doc)


def read_status(run_file: str | Path) -> dict[str, Any] | None:
    """The published status of `run_file`, or None when there is none (or it is not one)."""
    try:
        doc = json.loads(status_path(run_file).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and doc.get("format") == FORMAT else None


def writer_alive(status: dict[str, Any]) -> bool | None:
    """Whether the process that wrote a "running" status still runs (None: it ran on another host)."""
    if status.get("host") != socket.gethostname():
        return None
    try:
        pid = int(status.get("pid", 0))
    except (TypeError, ValueError):
        return None
    if pid <= 0:
        return None
    try:
        os.kill(pid, 0)  # signal 0: only asks whether the process exists
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True  # exists, owned by someone else
    return True


def _finite(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)

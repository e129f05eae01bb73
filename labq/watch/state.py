"""What the watch page shows, as one JSON document built from a run file's snapshot and its live status.

    describe(run.metadata, models, path)          # once: protocol, bench, devices, instruments
    page_state(about, snapshot, status, path)     # at every poll: progress, ETA, point in flight, points, faults

`run_state` says whether the run is running, how it ended, or that its writer is gone (killed) — from the
status the runner publishes beside the file (`labq.runner.status`), else from the file alone.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from labq.runner.status import OUTCOMES, writer_alive
from labq.store.records import utc_now
from labq.watch.figures import RunModels, lab_hours, sweep_axis

if TYPE_CHECKING:
    from labq.store import RunMetadata
    from labq.store.follow import Snapshot

POINT_KEYS = (
    "index",
    "device",
    "mode",
    "repeat",
    "temperature_c_set",
    "pressure_pa_set",
    "temperature_c",
    "pressure_pa",
    "method",
    "f0_hz",
    "q",
    "q_sigma",
    "status",
    "reasons",
    "error",
)
RETRIED = "instrument fault"  # the runner's reason on a point whose link faults were retried


def describe(metadata: RunMetadata, models: RunModels, path: str | Path) -> dict[str, Any]:
    """The run's fixed facts: protocol, bench, devices, instruments, the axis of its sweep."""
    try:
        protocol = tomllib.loads(metadata.protocol_text).get("protocol", {})
    except tomllib.TOMLDecodeError:
        protocol = {}
    try:
        bench = tomllib.loads(metadata.bench_text).get("bench", {})
    except tomllib.TOMLDecodeError:
        bench = {}
    return {
        "file": str(path),
        "protocol": metadata.protocol_name,
        "description": str(protocol.get("description", "")),
        "protocol_source": metadata.sources.get("protocol", ""),
        "bench": str(bench.get("name", "")),
        "bench_source": metadata.sources.get("bench", ""),
        "simulation": metadata.simulation,
        "seed": metadata.seed,
        "created_utc": metadata.created_utc,
        "labq_version": metadata.labq_version,
        "note": metadata.operator_note,
        "devices": {
            name: {"device": d.device.name, "package": d.package, "sealing_pressure_pa": d.pressure_pa}
            for name, d in models.duts.items()
        },
        "model_problem": models.problem,
        "instruments": dict(metadata.instrument_identities),
        "axis": sweep_axis(metadata.plan),
    }


def page_state(about: dict[str, Any], snapshot: Snapshot, status: dict[str, Any] | None) -> dict[str, Any]:
    """Everything that changes: progress and lab-time ETA, the point in flight, every point, the faults."""
    run = snapshot.run
    pts = run.points
    plan = run.metadata.plan
    planned, stored = len(plan), len(pts)
    hours = lab_hours(pts)
    lab_time_s = float(hours[-1] * 3600.0) if stored else 0.0
    state, detail = run_state(status, stored, planned, about["file"])
    counts = {s: int((pts["status"] == s).sum()) for s in ("ok", "flagged", "failed")}
    in_flight = None
    if state == "running" and status is not None and status.get("point"):
        in_flight = {**status["point"], "phase": status.get("phase", ""), "message": status.get("message", "")}
    rows = [
        {**{k: _plain(rec[k]) for k in POINT_KEYS}, "lab_hours": float(h)}
        for rec, h in zip(pts.to_dict("records"), hours, strict=True)
    ]
    done = set(pts["index"].astype(int))
    for p in plan:
        if int(p.get("index", -1)) not in done:
            flying = in_flight is not None and in_flight.get("index") == p.get("index")
            rows.append(
                {
                    "index": p.get("index"),
                    "device": p.get("dut"),
                    "mode": p.get("mode"),
                    "repeat": p.get("repeat"),
                    "temperature_c_set": _plain(p.get("temperature_c_set")),
                    "pressure_pa_set": _plain(p.get("pressure_pa_set")),
                    "method": p.get("method"),
                    "status": "in flight" if flying else "planned",
                    "reasons": [],
                    "error": "",
                }
            )
    return _plain(
        {
            "updated_utc": utc_now(),
            "version": snapshot.version,
            "state": state,
            "state_detail": detail,
            "progress": {
                "stored": stored,
                "planned": planned,
                **counts,
                "lab_time_s": lab_time_s,
                "lab_eta_s": _eta_s(lab_time_s, stored, planned, status),
                "faults_retried_live": status.get("link_faults") if state == "running" and status else None,
            },
            "in_flight": in_flight,
            "recent": status.get("recent", []) if status else [],
            "points": rows,
            "faults": _faults(pts, snapshot, state, detail),
            "reader": {
                "torn_reads": snapshot.torn_reads,
                "failed_polls": snapshot.failed_polls,
                "error": snapshot.error,
                "damaged": list(snapshot.damaged),
            },
        }
    )


def run_state(status: dict[str, Any] | None, stored: int, planned: int, path: str) -> tuple[str, str]:
    """(state, detail): "running", one of the runner's `OUTCOMES`, "killed", or "idle" (no live status)."""
    resume = f"labq run --resume {path} continues it"
    if status is None:
        if stored >= planned:
            return "finished", "every planned point is stored"
        return "idle", f"no live status beside the file; {planned - stored} point(s) not stored yet: {resume}"
    state = str(status.get("state", ""))
    if state == "running":
        alive = writer_alive(status)
        if alive is False:
            return "killed", f"its writer (pid {status.get('pid')}) is gone without ending the run: {resume}"
        where = "" if alive else f" on {status.get('host')}"
        return "running", f"{status.get('message', '')}{where}"
    if state in OUTCOMES:
        if state == "finished":
            return state, "every planned point is stored"
        message = str(status.get("message", "")) or state
        return state, message + (f"; {resume}" if stored < planned else "")
    return "idle", f"unknown status {state!r}"


def _eta_s(lab_time_s: float, stored: int, planned: int, status: dict[str, Any] | None) -> float | None:
    """Lab time still to go: the stored points' mean lab time per point, or the runner's estimate at first."""
    left = planned - stored
    if left <= 0:
        return 0.0
    if stored:
        return lab_time_s / stored * left
    estimate = (status or {}).get("estimate_lab_time_s")
    return float(estimate) if isinstance(estimate, int | float) else None


def _faults(pts: Any, snapshot: Snapshot, state: str, detail: str) -> list[dict[str, Any]]:
    """Failed points, retried instrument faults, damaged points, and how the run stopped, in that order."""
    out: list[dict[str, Any]] = []
    for rec in pts.to_dict("records"):
        if rec["status"] == "failed":
            out.append({"index": int(rec["index"]), "kind": "failed", "text": rec["error"] or "failed"})
        for reason in rec["reasons"]:
            if RETRIED in reason:
                out.append({"index": int(rec["index"]), "kind": "retried", "text": reason})
    for index in snapshot.damaged:
        out.append({"index": index, "kind": "damaged", "text": "traces do not match their checksum"})
    if state in ("alarm", "fault", "error", "killed"):
        out.append({"index": None, "kind": state, "text": detail})
    return out


def _plain(value: Any) -> Any:
    """JSON-able: numpy scalars as Python, tuples as lists, NaN and infinities as null."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value

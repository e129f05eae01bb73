"""A run from files to a run file: check the protocol against the bench, plan, estimate, execute, resume.

Everything that can be wrong with the input is found by `prepare` before any instrument is touched:
unknown DUTs or probes, a package that does not match, setpoints outside the bench's limits, a pressure
sweep without a pressure controller, device files that do not load.
"""

from __future__ import annotations

import contextlib
import difflib
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from labq.errors import DataFileError, InputError, LabqError
from labq.protocol import PlannedPoint, Protocol, parse_protocol
from labq.resources import File
from labq.runner.control import Control, RunInterrupted
from labq.runner.engine import Event, Runner, RunSummary
from labq.runner.measurement import choose_method, expected_duration_s
from labq.runner.status import StatusBoard, outcome_of
from labq.runner.tracking import Tracker, Wiring


@dataclass
class Prepared:
    protocol: Protocol
    bench_spec: Any
    wiring: dict[str, Wiring]
    plan: list[PlannedPoint]
    seed: int | None


def role_instrument(spec: Any, role: str) -> str | None:
    """The name of the bench's instrument playing `role` (chamber, gauge, pressure_controller), if any."""
    return next((name for name, inst in spec.instruments.items() if inst.role == role), None)


def _limit(spec: Any, instrument: str | None, key: str) -> Any:
    if instrument is None:
        return None
    return (spec.instruments[instrument].limits or {}).get(key)


def check_against_bench(protocol: Protocol, spec: Any) -> dict[str, Wiring]:
    """Every protocol field checked against the bench; returns the DUTs' device models and packaging."""
    from labq.model import load_device, sealing_pressure_pa

    src = protocol.source
    wiring: dict[str, Wiring] = {}
    for dut in protocol.duts:
        if dut not in spec.duts:
            known = ", ".join(sorted(spec.duts)) or "none"
            raise InputError(src, f"DUT {dut!r} is not on the bench {spec.path} (it has: {known})", "protocol.duts")
        d = spec.duts[dut]
        if protocol.package != "any" and d.package != protocol.package:
            raise InputError(
                src, f"needs {protocol.package} packages but {dut} is {d.package} on {spec.path}", "protocol.package"
            )
        device = load_device(d.device if d.device_file is None else d.device_file)
        for mode in protocol.modes:
            if mode not in device.modes:
                raise InputError(src, f"{dut}'s device {d.device} has no mode {mode!r}", "protocol.modes")
        wiring[dut] = Wiring(device, d.package, sealing_pressure_pa(device, d.sealing_pressure_pa), d.probe)
    for level in protocol.measure.drive_v:  # refused here, before a run file exists
        for probe in dict.fromkeys(w.probe for w in wiring.values()):
            drive_limits = _limit(spec, probe, "drive_v")
            if drive_limits is not None:
                drive_limits.check(level, probe)
    chamber = role_instrument(spec, "chamber")
    if protocol.temperature_c is not None:
        if chamber is None:
            raise InputError(src, f"sets temperatures but {spec.path} has no chamber", "setpoints.temperature_c")
        limits = _limit(spec, chamber, "temperature_c")
        if limits is not None:
            for t in protocol.temperature_c:
                limits.check(t, chamber)
    if protocol.pressure_pa is not None:
        controller, gauge = role_instrument(spec, "pressure_controller"), role_instrument(spec, "gauge")
        if not spec.has_pressure_controller or gauge is None:
            raise InputError(
                src, f"sets pressures but {spec.path} has no pressure controller and gauge", "setpoints.pressure_pa"
            )
        limits = _limit(spec, controller, "pressure_pa")  # None for the manual controller: no bench limits
        if limits is not None:
            for p in protocol.pressure_pa:
                limits.check(p, controller)
    return wiring


def prepare(protocol: Protocol, bench_path: str | Path | File, seed: int | None = None) -> Prepared:
    """Parse the bench, check the protocol against it and plan — no instrument is touched."""
    from labq.bench import load_bench

    spec = load_bench(bench_path)
    if seed is not None:
        spec = with_seed(spec, seed)
    elif spec.simulated:  # record the seed the simulated world runs with, so the run can be repeated
        seed = int(spec.doc["simulation"].get("seed", spec.seed))
    wiring = check_against_bench(protocol, spec)
    return Prepared(protocol, spec, wiring, protocol.plan(), seed)


def with_seed(spec: Any, seed: int) -> Any:
    """The bench with its simulated world's seed replaced (`labq run --seed`)."""
    from dataclasses import replace

    doc = dict(spec.doc)
    if "simulation" in doc:
        doc["simulation"] = {**doc["simulation"], "seed": seed}
    return replace(spec, seed=seed, doc=doc)


def estimate_lab_time_s(prepared: Prepared) -> float:
    """Expected lab seconds: ramps, soaks, pressure settling, searches, measurements (from the model's Q)."""
    from labq.bench import probe_supports_ringdown

    protocol, spec = prepared.protocol, prepared.bench_spec
    tracker = Tracker(prepared.wiring)
    settle, measure = protocol.settle, protocol.measure
    limits = _limit(spec, role_instrument(spec, "chamber"), "temperature_c")
    rate = limits.max_rate_per_min if limits is not None else None
    total, last_t, last_p, searched = 0.0, 20.0, math.nan, set()

    class _Probe:  # what choose_method needs to know of a probe
        def __init__(self, supports: bool) -> None:
            self.supports_ringdown = supports

    for point in prepared.plan:
        t = point.temperature_c_set if math.isfinite(point.temperature_c_set) else last_t
        p = point.pressure_pa_set
        if t != last_t or total == 0.0:
            total += (abs(t - last_t) / rate * 60.0 if rate else 0.0) + settle.temperature_hold_s
        if math.isfinite(p) and p != last_p:
            total += settle.pressure_hold_s + 60.0
        last_t, last_p = t, p
        pressure = p if math.isfinite(p) else prepared.wiring[point.dut].sealing_pressure_pa
        estimate = tracker.model_estimate(point.dut, point.mode, t, pressure)
        if (point.dut, point.mode) not in searched:
            total += protocol.search.points * protocol.search.dwell_s
            searched.add((point.dut, point.mode))
        probe = _Probe(probe_supports_ringdown(spec, prepared.wiring[point.dut].probe))
        total += expected_duration_s(choose_method(point.method, estimate, measure, probe), estimate, measure)
    return total


def _metadata(prepared: Prepared, bench: Any, note: str) -> Any:
    from labq.store.records import RunMetadata

    protocol = prepared.protocol
    devices = {dut: w.device.source_text for dut, w in prepared.wiring.items()}
    sources = {"protocol": protocol.source, "bench": str(prepared.bench_spec.path)}
    sources.update({f"device:{dut}": str(w.device.path) for dut, w in prepared.wiring.items()})
    return RunMetadata(
        protocol_name=protocol.name,
        protocol_text=protocol.text,
        bench_text=prepared.bench_spec.text,
        device_texts=devices,
        seed=prepared.seed,
        simulation=prepared.bench_spec.in_process,  # an in-process world records its truth
        operator_note=note,
        instrument_identities={name: inst.identify() for name, inst in bench.instruments.items()},
        instrument_settings=bench.snapshot(),
        plan=[p.to_dict() for p in prepared.plan],
        sources=sources,
    )


def execute(
    prepared: Prepared,
    out: str | Path,
    *,
    writer: Any = None,
    note: str = "",
    on_event: Callable[[Event], None] | None = None,
    handle_signals: bool = True,
) -> RunSummary:
    """Open the bench, write (or continue) the run file, run every point not yet stored, leave it safe.

    The run file's lock is taken before anything is opened, the bench's (`open_bench`) before any
    instrument is: a second run on either is refused, naming the first. With `handle_signals`, SIGINT and
    SIGTERM stop the run from the first moment to the last (start-up included); once stopping, the bench
    is made safe whatever arrives, and every instrument is tried even if one fails (`summary.unsafe`).
    """
    from labq.bench import open_bench
    from labq.store import RunWriter
    from labq.store.writer import lock_run_file

    control = Control(prepared.bench_spec.make_clock())  # the bench's own clock once it is open
    summary = RunSummary()
    bench = runner = lock = None
    board: StatusBoard | None = None
    with control.signals() if handle_signals else contextlib.nullcontext():
        try:
            lock = lock_run_file(out) if writer is None else None  # a resumed writer holds its own
            bench = open_bench(prepared.bench_spec)
            control.clock = bench.clock
            if writer is None:
                writer = RunWriter.create(out, _metadata(prepared, bench, note), lock=lock)
            chooser = _chooser(prepared, writer)
            board = StatusBoard(out, len(prepared.plan), len(writer.completed), estimate_lab_time_s(prepared))
            runner = Runner(
                bench, prepared.protocol, writer, prepared.wiring, control=control, on_event=_both(board, on_event)
            )
            summary = runner.run(prepared.plan, writer.completed, chooser)
            if chooser is not None:
                summary.adaptive_stop = chooser.stop_reason
        except (RunInterrupted, KeyboardInterrupt) as exc:
            summary = runner.summary if runner is not None else summary
            summary.stopped, summary.stop_kind = str(exc) or "interrupted", "interrupted"
        except BaseException as exc:
            if board is not None:
                board.finish("error", str(exc) or type(exc).__name__)
            raise
        finally:
            control.stopping = True  # from here a signal only records: the bench is made safe regardless
            try:
                if bench is not None:
                    summary.unsafe = bench.safe_state()  # one line per instrument that could not be made safe
            finally:
                if bench is not None:
                    bench.close()
                if writer is not None:
                    writer.close()
                if lock is not None:
                    lock.release()
    if board is not None:
        board.finish(outcome_of(summary, len(prepared.plan), len(writer.completed)), summary.stopped)
    return summary


def _chooser(prepared: Prepared, writer: Any) -> Any:
    """An adaptive protocol's chooser over the run file's stored points and decisions (None for a fixed plan)."""
    if prepared.protocol.adaptive is None:
        return None
    from labq.runner.adaptive import AdaptiveChooser, observation_of
    from labq.store.decisions import DecisionLog

    stored = writer.read_back().points
    observations = [observation_of(row) for row in stored.itertuples() if row.index in writer.completed]
    return AdaptiveChooser(prepared.protocol, prepared.bench_spec, prepared.wiring, DecisionLog(writer), observations)


def _both(board: StatusBoard, on_event: Callable[[Event], None] | None) -> Callable[[Event], None]:
    def tell(event: Event) -> None:
        board(event)
        if on_event is not None:
            on_event(event)

    return tell


class RunComplete(LabqError):
    """`--resume` of a run whose every planned point is stored and intact: nothing to do, nothing touched."""


class BenchChanged(InputError):
    """The bench file given to `--resume` differs from the one stored in the run file; `diff` shows how."""

    def __init__(self, source: str, problem: str, diff: list[str]) -> None:
        self.diff = diff
        super().__init__(source, problem)


def prepare_resume(
    path: str | Path, bench_path: str | Path | None = None, *, use_new_bench: bool = False, open_writer: bool = True
) -> tuple[Prepared, Any]:
    """Reopen a run file: its protocol, bench and seed come from the file itself.

    Everything is checked before the file is opened for writing: a run already complete raises
    `RunComplete`; the stored bench is checked as any bench file is (a bench text edited in the file is
    refused like a bench file); `bench_path`, if given, must be the stored bench (`BenchChanged` shows the
    difference) unless `use_new_bench`, when the run goes on with it. Then the writer (which holds the
    run file's lock) is opened, unless `open_writer` is False (a dry run: the writer returned is None).
    """
    from labq.bench import load_bench, parse_bench
    from labq.store import RunWriter, open_run

    path = Path(path)
    run = open_run(path)  # read-only: no lock taken, nothing written
    meta = run.metadata
    protocol = parse_protocol(meta.protocol_text, meta.sources.get("protocol", f"{path}:protocol"))
    plan = [PlannedPoint.from_dict(d) for d in meta.plan] if meta.plan else protocol.plan()
    if protocol.adaptive is not None:  # the plan is what its stored decisions chose
        from labq.store.decisions import read_decisions

        decisions, _ = read_decisions(path)
        plan = [PlannedPoint.from_dict(p) for d in decisions for p in d.get("points", [])]
        stop = decisions[-1]["why"] if decisions and decisions[-1]["kind"] == "stop" else ""
        if stop and {p.index for p in plan} <= run.completed and not run.damaged and not run.verify():
            raise RunComplete(f"{path}: complete: the adaptive campaign stopped ({stop}); nothing to do")
    elif not plan:
        raise DataFileError(str(path), "the run file holds no plan to resume")
    if protocol.adaptive is None and {p.index for p in plan} <= run.completed and not run.damaged and not run.verify():
        raise RunComplete(f"{path}: complete: all {len(plan)} planned points are stored and intact; nothing to do")
    bench_source = meta.sources.get("bench", "")
    bench_file = Path(bench_source) if bench_source else None  # device references are looked for beside it
    folder = bench_file.parent if bench_file is not None and bench_file.is_file() else None
    spec = parse_bench(meta.bench_text, f"{path}: stored bench ({bench_source or 'no path recorded'})", folder=folder)
    if bench_path is not None:
        given = load_bench(bench_path)
        if given.text != meta.bench_text:
            if not use_new_bench:
                diff = list(
                    difflib.unified_diff(
                        meta.bench_text.splitlines(),
                        given.text.splitlines(),
                        f"{path} (stored bench)",
                        str(bench_path),
                        lineterm="",
                    )
                )
                problem = (
                    f"differs from the bench stored in {path} (shown above): resume without --bench, or "
                    "give --use-new-bench to go on with this one"
                )
                raise BenchChanged(str(bench_path), problem, diff)
            spec = given
    if meta.seed is not None:
        spec = with_seed(spec, meta.seed)
    wiring = check_against_bench(protocol, spec)
    writer = RunWriter.resume(path) if open_writer else None
    return Prepared(protocol, spec, wiring, plan, meta.seed), writer

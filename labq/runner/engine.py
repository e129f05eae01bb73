"""The runner: executes a plan against the bench's roles, point by point, and stores every point.

Per point: set the conditions (ramp-limited) → settle → find or track the resonance → measure → fit →
store → report progress. Instrument faults are retried inside the links; a fault that survives the
retries fails the point (stored as failed, never as a value) and the run goes on or stops as the
protocol's `on_fault` says. A chamber alarm stops the run with the bench in its safe state. A pressure
excursion during a measurement pauses until the pressure is back, then measures again.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from labq.clock import run_concurrently
from labq.errors import InstrumentAlarm, InstrumentError
from labq.protocol import PlannedPoint, Protocol
from labq.runner.campaign import Campaign
from labq.runner.conditions import (
    Conditions,
    check_chamber,
    read_conditions,
    settle_pressure,
    settle_temperature,
    wait_for_pressure,
    within,
)
from labq.runner.control import Control, RunStopped
from labq.runner.measurement import Estimate, Measurement, choose_method, search_peak
from labq.runner.parallel import Exclusive, parallel_groups
from labq.runner.tracking import Tracker, Wiring
from labq.store.records import PointRecord

if TYPE_CHECKING:
    from labq.bench import Bench
    from labq.roles import PressureGauge, ResonanceProbe, Truth

EXCURSION_RETRIES = 2


# What the runner is doing, as `Event.phase` names it (a status event's), for displays and `labq watch`.
MEASURING = {"ringdown": "ring-down", "sweep": "sweep", "bandwidth": "3 dB sweep", "both": "ring-down + sweep"}
PHASES = ("start", "ramp", "settle", "pressure", "search", *MEASURING.values(), "pressure excursion", "drift check")


@dataclass
class Event:
    """What the progress display is told after each point (and while waiting).

    A "status" event names its `phase` (one of `PHASES`) and the `point` in flight; `link_faults` counts the
    link faults met (and retried) since the bench was opened.
    """

    kind: str  # "status" | "point"
    done: int
    total: int
    message: str = ""
    record: PointRecord | None = None
    lab_time_s: float = 0.0
    phase: str = ""
    point: PlannedPoint | None = None
    link_faults: int = 0


@dataclass
class RunSummary:
    completed: int = 0
    failed: int = 0
    flagged: int = 0
    stopped: str = ""  # why the run stopped early, if it did
    stop_kind: str = ""  # "alarm", "fault" (on_fault = "stop") or "interrupted" when it did
    lab_time_s: float = 0.0
    unsafe: list[str] = field(default_factory=list)  # instruments that refused their safe state at the end
    adaptive_stop: str = ""  # an adaptive campaign: why it stopped (targets met, budget spent, ...)


class Runner:
    def __init__(
        self,
        bench: Bench,
        protocol: Protocol,
        writer: Any,
        wiring: dict[str, Wiring],
        *,
        control: Control,
        on_event: Callable[[Event], None] | None = None,
    ) -> None:
        self.bench, self.protocol, self.writer = bench, protocol, writer
        self.control = control
        self.tracker = Tracker(wiring)
        self.wiring = wiring
        self.on_event = on_event or (lambda _e: None)
        self.campaign = Campaign(bench, protocol, wiring, control)  # settling strategy, ramp, thermal lags
        self._temperature_set: float | None = None
        self._pressure_set: float | None = None
        self._temperature_flags: list[str] = []  # how the current temperature setpoint settled
        self._pressure_flags: list[str] = []  # how the current pressure setpoint settled
        self._drift_checked: set[float] = set()
        self.summary = RunSummary()
        self._stop_after_point = ""  # set when a point must be the run's last (a chamber alarm)
        self._in_flight: PlannedPoint | None = None
        self._task = threading.local()  # the point a parallel task measures (its status events name it)
        self._done, self._total, self._start = 0, 0, 0.0

    # ---- the loop -------------------------------------------------------------------------------------
    def run(self, plan: list[PlannedPoint], completed: frozenset[int] | set[int], chooser: Any = None) -> RunSummary:
        """Measure every planned point not in `completed`; `self.summary` is kept up to date even if interrupted.

        `chooser` (an adaptive protocol's, `labq.runner.adaptive`): once the plan is done, asked for each
        next point (`next_point()`, None to stop) and told of each point stored (`stored(record)`)."""
        summary = self.summary = RunSummary()
        todo = [p for p in plan if p.index not in completed]
        done = len(plan) - len(todo)
        start = self._start = self.control.clock.now()
        self._total = len(plan)
        groups = parallel_groups(todo, self.wiring) if self.protocol.measure.parallel else [[p] for p in todo]
        if chooser is not None:
            groups = itertools.chain(groups, ([p] for p in iter(chooser.next_point, None)))
        try:
            for group in groups:
                point = group[0]
                self._total = max(self._total, done + len(group))
                self._done, self._in_flight = done, point
                names = ", ".join(f"{p.index}: {p.dut}/{p.mode}" for p in group)
                self._status(f"point{'s' if len(group) > 1 else ''} {names}", "start")
                records = [self._point(point)] if len(group) == 1 else self._points_together(group)
                for point, record in zip(group, records, strict=True):
                    done += 1
                    self._store(point, record, done, chooser)
                for point, record in zip(group, records, strict=True):
                    if self._stop_after_point:
                        summary.stop_kind = "alarm"
                        raise RunStopped(self._stop_after_point)
                    if record.status == "failed" and self.protocol.on_fault == "stop":
                        summary.stop_kind = "fault"
                        raise RunStopped(
                            f"point {point.index} failed and the protocol says on_fault = 'stop': {record.error}"
                        )
        except RunStopped as exc:
            summary.stopped = str(exc)
        finally:
            summary.lab_time_s = self.control.clock.now() - start
        return summary

    def _store(self, point: PlannedPoint, record: PointRecord, done: int, chooser: Any) -> None:
        """Write one point's record, tell the chooser and the display."""
        summary = self.summary
        with self.control.critical():
            self.writer.append(record)
        if chooser is not None:
            chooser.stored(record)
        summary.completed += 1
        summary.failed += record.status == "failed"
        summary.flagged += record.status == "flagged"
        self.on_event(
            Event(
                "point",
                done,
                self._total,
                record=record,
                lab_time_s=self.control.clock.now() - self._start,
                link_faults=self.bench.fault_count(),
            )
        )
        self.control.check()  # a stop that arrived while the point was being stored

    def _status(self, message: str, phase: str) -> None:
        self.on_event(
            Event(
                "status",
                self._done,
                self._total,
                message=message,
                phase=phase,
                point=getattr(self._task, "point", None) or self._in_flight,
                lab_time_s=self.control.clock.now() - self._start,
                link_faults=self.bench.fault_count(),
            )
        )

    # ---- one point ------------------------------------------------------------------------------------
    def _base(self, point: PlannedPoint) -> dict[str, Any]:
        """The fields of a point's record known before it is measured (its start: now)."""
        return dict(
            index=point.index,
            device=point.dut,
            mode=point.mode,
            repeat=point.repeat,
            temperature_c_set=point.temperature_c_set,
            pressure_pa_set=point.pressure_pa_set,
            package=self.wiring[point.dut].package,
            drive_v=point.drive_v,
            time_start_s=self.control.clock.now(),
        )

    def _point(self, point: PlannedPoint) -> PointRecord:
        """Measure one planned point; an instrument fault gives a failed record (an alarm stops the run)."""
        base = self._base(point)
        faults_before = self.bench.fault_count()
        record = self._guarded(point, base, lambda: (self._set_conditions(point), self._measure(point, base))[1])
        return _flag_retried(record, self.bench.fault_count() - faults_before)

    def _guarded(self, point: PlannedPoint, base: dict[str, Any], work: Callable[[], Any]) -> Any:
        """`work()`'s result; an instrument fault gives a failed record (an alarm also ends the run after it)."""
        clock = self.control.clock
        try:
            return work()
        except InstrumentAlarm as exc:
            self._safe()
            self._stop_after_point = f"chamber alarm, bench made safe: {exc}"
            return PointRecord(**base, method=point.method, status="failed", error=str(exc), time_end_s=clock.now())
        except InstrumentError as exc:
            return PointRecord(**base, method=point.method, status="failed", error=str(exc), time_end_s=clock.now())

    def _points_together(self, group: list[PlannedPoint]) -> list[PointRecord]:
        """Points at one temperature and pressure, each DUT on its own probe, measured at once
        (`[measure] parallel`): the conditions are set once (the first point's record carries that time,
        as it would alone), then every point runs as its own task on the clock, so their waits overlap
        (`labq.clock`: deterministic on the virtual clock). Each DUT checks its own f0 drift after a new
        temperature. The records come back in plan order, each as the point would have stored alone."""
        first = self._base(group[0])
        failed = self._guarded(group[0], first, lambda: self._set_conditions(group[0]))
        if failed is not None:  # the conditions were not set: no point of the group is measured
            rest = [PointRecord(**{**self._base(p), **_failure(failed)}) for p in group[1:]]
            return [failed, *rest]
        key = group[0].temperature_c_set
        check_drift = not math.isnan(key) and key not in self._drift_checked
        probes = [self.bench.probes[self.wiring[p.dut].probe] for p in group]
        before = [getattr(p, "fault_count", 0) for p in probes]
        total_before = self.bench.fault_count()

        def task(point: PlannedPoint, base: dict[str, Any]) -> Callable[[], PointRecord]:
            def measure() -> PointRecord:
                self._task.point = point
                try:
                    return self._guarded(point, base, lambda: self._measure(point, base, check_drift))
                finally:
                    self._task.point = None

            return measure

        bases = [first, *(self._base(p) for p in group[1:])]
        tasks = [task(p, b) for p, b in zip(group, bases, strict=True)]
        with self.control.critical():  # a signal is only recorded: each task stops at its next wait
            results = run_concurrently(self.control.clock, tasks)
        for result in results:
            if isinstance(result, BaseException):
                raise result  # a stop request (or a bug): as it would have from one point
        own = [getattr(p, "fault_count", 0) - b for p, b in zip(probes, before, strict=True)]
        shared = self.bench.fault_count() - total_before - sum(own)
        return [_flag_retried(r, n + shared) for r, n in zip(results, own, strict=True)]

    def _safe(self) -> None:
        with contextlib.suppress(InstrumentError):
            self.bench.safe_state()

    def _set_conditions(self, point: PlannedPoint) -> None:
        settle = self.protocol.settle
        chamber, gauge = self.campaign.chamber, self.bench.gauge
        t, p = point.temperature_c_set, point.pressure_pa_set
        if not math.isnan(t) and t != self._temperature_set:
            if self.campaign.ramping:
                self._status(f"ramp at {self.protocol.ramp_c_per_min:g} °C/min: toward {t:g} °C", "ramp")
                self.campaign.follow_ramp(t)
                self._temperature_flags = []
            else:
                self._status(f"ramping chamber to {t:g} °C", "ramp")
                if self.campaign.active:
                    self.campaign.move_to(t)  # the same ramp, read at every step (the air history)
                else:
                    chamber.set_setpoint_c(t)  # the driver ramps at the bench's limit, refuses what is outside it
                self._status(f"settling at {t:g} °C ({self.protocol.settle_strategy})", "settle")
                if self.protocol.settle_strategy == "drift":
                    self._temperature_flags = settle_temperature(chamber, t, settle, self.control)
                else:
                    self._temperature_flags = self.campaign.settle(t)
                self.campaign.settled_at(t)
            self._temperature_set = t
        if not math.isnan(p) and p != self._pressure_set:
            self._status(f"setting pressure to {p:.4g} Pa", "pressure")
            self._pressure_flags = settle_pressure(self.bench.pressure_controller, gauge, p, settle, self.control)
            self._pressure_set = p
        check_chamber(chamber)

    def _conditions_pressure(self, point: PlannedPoint, conditions: Conditions) -> float:
        if math.isfinite(conditions.pressure_pa):
            return conditions.pressure_pa
        return point.pressure_pa_set if math.isfinite(point.pressure_pa_set) else math.nan

    def _measure(self, point: PlannedPoint, base: dict[str, Any], check_drift: bool | None = None) -> PointRecord:
        protocol, bench = self.protocol, self.bench
        probe = bench.probes[self.wiring[point.dut].probe]
        gauge = self._gauge_for(point)
        before = read_conditions(self._shared(self.campaign.chamber), gauge, self.control)
        temperature = before.temperature_c if math.isfinite(before.temperature_c) else point.temperature_c_set
        temperature = self.campaign.tracking_temperature_c(point, temperature)  # the device's, where predicted
        pressure = self._conditions_pressure(point, before)

        estimate = self.tracker.predict(point.dut, point.mode, temperature, pressure)
        flags = self._temperature_flags + self._pressure_flags + before.flags
        if not self.tracker.known(point.dut, point.mode):
            near = f"{point.dut}/{point.mode}: searching for the resonance near {estimate.f0_hz:.2f} Hz"
            self._status(near, "search")
            estimate = replace(estimate, f0_hz=search_peak(probe, estimate.f0_hz, protocol.search))
        method = choose_method(point.method, estimate, protocol.measure, probe)
        probe.set_drive_v(point.drive_v)

        measurement, after, drift_flags, truth = self._measure_settled(point, probe, method, estimate, check_drift)
        flags += drift_flags + measurement.flags + after.flags
        probe.drive_off()

        primary = measurement.primary
        if primary is None:
            self.tracker.forget(point.dut, point.mode)
            return PointRecord(
                **base,
                method=method,
                status="failed",
                error="no fit: " + "; ".join(measurement.flags),
                frequency_response=measurement.frequency_response,
                ringdown=measurement.ringdown,
                time_end_s=self.control.clock.now(),
            )
        flags += [f"fit: {f}" for f in primary.flags]
        lost = "peak_at_edge" in primary.flags or not (math.isfinite(primary.q) and primary.q > 0)
        device = self.campaign.device_reading(point, measurement, lost)  # ramp: T from the point's own f0
        if lost:
            self.tracker.forget(point.dut, point.mode)
        else:
            at = device.temperature_c if math.isfinite(device.temperature_c) else temperature
            self.tracker.update(point.dut, point.mode, primary.f0_hz, primary.q, at, pressure)
        temps = [c for c in (before.temperature_c, after.temperature_c) if math.isfinite(c)]
        pressures = [c for c in (before.pressure_pa, after.pressure_pa) if math.isfinite(c)]
        return PointRecord(
            **base,
            device_temperature_c=device.temperature_c,
            conditions=device.conditions,
            method=method,
            temperature_c=sum(temps) / len(temps) if temps else math.nan,
            pressure_pa=sum(pressures) / len(pressures) if pressures else math.nan,
            gauge_status=after.gauge_status or before.gauge_status,
            time_end_s=self.control.clock.now(),
            frequency_response=measurement.frequency_response,
            ringdown=measurement.ringdown,
            fits=tuple(measurement.fits),
            status="flagged" if flags else "ok",
            reasons=tuple(flags),
            truth=truth,
        )

    def _measure_settled(
        self,
        point: PlannedPoint,
        probe: ResonanceProbe,
        method: str,
        estimate: Estimate,
        fresh: bool | None = None,
    ) -> tuple[Measurement, Conditions, list[str], dict[str, float] | None]:
        """Measure; again while the pressure strayed during it, or while f0 still drifts after a new setpoint.

        `fresh`: whether this is the first measurement at a new temperature (None: the first point
        measured at it; points measured together each check their own drift)."""
        settle, bench = self.protocol.settle, self.bench
        flags: list[str] = []
        key = point.temperature_c_set  # f0 follows the temperature: check it after each new temperature
        fresh = key not in self._drift_checked if fresh is None else fresh
        check_drift = not math.isnan(key) and fresh and settle.drift_checks > 0
        check_drift = check_drift and self.campaign.drift_check_wanted()
        previous: FrequencyReading | None = None
        earlier: tuple[Measurement, dict[str, float] | None] | None = None  # what `previous` was read from
        excursions = 0
        drift_checks = 0
        while True:
            phase = MEASURING.get(method, method)
            self._status(f"{point.dut}/{point.mode}: {phase} at {point.drive_v:g} V drive", phase)
            t0 = self.control.clock.now()
            truth_before = self.bench.truth(point.dut, point.mode)
            measurement = self.campaign.measure(point, probe, method, estimate)  # on a ramp: de-chirped
            truth = _mean_truth(truth_before, self.bench.truth(point.dut, point.mode))  # during this measurement
            gauge = self._gauge_for(point)
            after = read_conditions(self._shared(self.campaign.chamber), gauge, self.control)
            check_chamber(self._shared(bench.chamber))
            self.campaign.saw(point, measurement)  # a drift check's reading teaches the lag model too
            target = point.pressure_pa_set
            if gauge is not None and math.isfinite(target) and not within(after, target, settle.pressure_tolerance):
                excursions += 1
                flags.append("pressure excursion during the measurement: paused and measured again")
                self._status("pressure excursion: waiting for the pressure to come back", "pressure excursion")
                flags += wait_for_pressure(gauge, target, settle, self.control, settle.pressure_hold_s)
                if excursions <= EXCURSION_RETRIES:
                    continue
            primary = measurement.primary
            if not check_drift or primary is None or not math.isfinite(primary.f0_hz):
                break
            current = FrequencyReading(primary.f0_hz, primary.f0_sigma_hz, (self.control.clock.now() + t0) / 2)
            if previous is not None:
                rate = current.drift_ppm_per_min(previous)
                if rate <= settle.drift_ppm_per_min:  # still: after a device settle, both readings count
                    pair = self.campaign.still_pair(earlier[0], measurement) if earlier else measurement
                    if earlier and pair is not measurement:
                        measurement, truth = pair, _mean_truth_dicts(earlier[1], truth)
                    break
                if drift_checks >= settle.drift_checks:
                    flags.append(f"f0 still drifting {rate:.2f} ppm/min after {drift_checks} checks")
                    break
                waiting = f"{point.dut}: f0 drifts {rate:.2f} ppm/min; waiting up to {settle.drift_wait_s:g} s"
                self._status(waiting, "drift check")
                self.campaign.wait_for_drift(point, self._shared(self.campaign.chamber))  # drift_wait_s, or less
            previous, earlier = current, (measurement, truth)
            drift_checks += 1
            if math.isfinite(primary.q) and primary.q > 0:  # keeps q_per_f0 (σ from the drift during a record)
                estimate = replace(estimate, f0_hz=primary.f0_hz, q=primary.q)
            self._status(f"{point.dut}: checking that f0 has stopped drifting", "drift check")
        self._drift_checked.add(key)
        return measurement, after, flags, truth

    def _gauge_for(self, point: PlannedPoint) -> PressureGauge | None:
        """The gauge, when it reads the gas around this DUT (an open package); a sealed one keeps its own."""
        return self._shared(self.bench.gauge) if self.wiring[point.dut].package == "open" else None

    def _shared(self, instrument: Any) -> Any:
        """An instrument every DUT uses (chamber, gauge): in a task of `_points_together`, each call on it
        is kept whole against the other tasks (`labq.runner.parallel.Exclusive`)."""
        if instrument is None or getattr(self._task, "point", None) is None:
            return instrument
        return Exclusive(instrument, self.control.clock)


def _flag_retried(record: PointRecord, retried: int) -> PointRecord:
    """A point that met (and retried) instrument faults is flagged, saying how many."""
    if retried and record.status != "failed":
        reasons = (*record.reasons, f"{retried} instrument fault(s) retried during the point")
        record = replace(record, status="flagged", reasons=reasons)
    return record


def _failure(record: PointRecord) -> dict[str, Any]:
    """The fields that make another point of a group fail as `record` did (conditions not set)."""
    return {"method": record.method, "status": "failed", "error": record.error, "time_end_s": record.time_end_s}


@dataclass(frozen=True)
class FrequencyReading:
    """One f0 measurement, for the resonator-as-thermometer settling check."""

    f0_hz: float
    sigma_hz: float
    time_s: float

    def drift_ppm_per_min(self, earlier: FrequencyReading) -> float:
        """The f0 drift since `earlier` that its uncertainty cannot explain (beyond 2σ of the difference)."""
        sigma = math.hypot(self.sigma_hz, earlier.sigma_hz) if math.isfinite(self.sigma_hz + earlier.sigma_hz) else 0
        excess = max(abs(self.f0_hz - earlier.f0_hz) - 2.0 * sigma, 0.0)
        minutes = max((self.time_s - earlier.time_s) / 60.0, 1e-9)
        return excess / earlier.f0_hz * 1e6 / minutes


def _mean_truth_dicts(a: dict[str, float] | None, b: dict[str, float] | None) -> dict[str, float] | None:
    """The truth over two measurements stored as one point (None on a real bench)."""
    if a is None or b is None:
        return a or b
    return {k: (v + b[k]) / 2 for k, v in a.items()}


def _mean_truth(a: Truth | None, b: Truth | None) -> dict[str, float] | None:
    """The truth midway through a measurement, as the run file stores it (None on a real bench)."""
    return _mean_truth_dicts(a.as_dict() if a is not None else None, b.as_dict() if b is not None else None)

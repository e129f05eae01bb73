"""An opened bench: the real drivers of a `BenchSpec`, by role, on one clock.

    with open_bench("data/benches/sim.toml") as bench:   # real drivers over pyvisa / pyserial
        bench.chamber.set_setpoint_c(40.0)
        bench.probes["lockin1"].frequency_response(...)
        bench.truth("gyro1", "drive")                     # None on a real bench

On an in-process bench (`BenchSpec.in_process`) `open_bench` first starts the simulated lab
(`labq.bench.simulation`), then opens the same drivers through the in-process transports exactly as on
hardware. Any other bench opens the resources it names (a real lab, or `labq sim serve` on loopback).
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from labq.bench.spec import BenchSpec, InstrumentSpec, load_bench
from labq.clock import Clock
from labq.errors import InputError, LabqError
from labq.locks import FileLock, acquire, instrument_lock_path
from labq.roles import (
    Instrument,
    PressureController,
    PressureGauge,
    ResonanceProbe,
    TemperatureChamber,
    Truth,
)

if TYPE_CHECKING:
    from labq.bench.simulation import InProcessLab, Lab, SimulatedInstrument
    from labq.manual_pressure import ManualPressureController


class Bench:
    """Open instruments by role, the clock they share, and (in process) the simulated lab behind them."""

    def __init__(self, spec: BenchSpec, clock: Clock, world: InProcessLab | None = None) -> None:
        self.spec, self.clock, self.world = spec, clock, world
        self.locks: list[FileLock] = []  # one per instrument of the bench, released by `close`
        self.instruments: dict[str, Instrument] = {}
        self.errors: dict[str, LabqError] = {}  # instruments that failed to open (non-strict opening)
        self._manual: ManualPressureController | None = None

    def _role(self, role: str) -> Instrument | None:
        for name, inst in self.spec.instruments.items():
            if inst.role == role:
                return self.instruments.get(name)
        return None

    @property
    def chamber(self) -> TemperatureChamber | None:
        return cast("TemperatureChamber | None", self._role("chamber"))

    @property
    def gauge(self) -> PressureGauge | None:
        return cast("PressureGauge | None", self._role("gauge"))

    @property
    def pressure_controller(self) -> PressureController | None:
        """The pressure-controller instrument, or the operator (`[manual_pressure]`) confirmed by the gauge."""
        controller = cast("PressureController | None", self._role("pressure_controller"))
        gauge = self.gauge
        if controller is None and self.spec.manual_pressure is not None and gauge is not None:
            if self._manual is None:
                import sys

                from labq.manual_pressure import ManualPressureController

                def ask(message: str) -> None:
                    print(f"labq: operator: {message}", file=sys.stderr, flush=True)

                self._manual = ManualPressureController(gauge, self.clock, prompt=ask, **self.spec.manual_pressure)
            controller = self._manual
        return controller

    @property
    def probes(self) -> dict[str, ResonanceProbe]:
        return {
            n: cast("ResonanceProbe", d)
            for n, d in self.instruments.items()
            if self.spec.instruments[n].role == "probe"
        }

    def truth(self, dut: str, mode: str) -> Truth | None:
        """What the simulated world really had for `dut`'s `mode` now (None on a real bench)."""
        return self.world.truth(dut, mode) if self.world is not None else None

    def fault_count(self) -> int:
        """Link faults met (and retried) by every instrument since it was opened."""
        return sum(driver.fault_count for driver in self.instruments.values())

    @property
    def lab(self) -> Lab | None:
        """The simulated world of an in-process bench, for tests and benchmarks (the runner uses `truth`)."""
        return self.world.lab if self.world is not None else None

    @property
    def emulators(self) -> dict[str, SimulatedInstrument]:
        """The in-process emulators by instrument name (empty on any other bench)."""
        return self.world.emulators if self.world is not None else {}

    def snapshot(self) -> dict[str, Any]:
        """The bench and every instrument's settings, for the run file."""
        snap: dict[str, Any] = {
            "bench": {
                "name": self.spec.name,
                "path": self.spec.path,
                "clock": self.spec.clock,
                "simulated": self.spec.simulated,
            }
        }
        instruments: dict[str, Any] = {}
        for name, driver in self.instruments.items():
            try:
                instruments[name] = driver.snapshot()
            except LabqError as exc:
                instruments[name] = {"error": str(exc)}
        snap["instruments"] = instruments
        return snap

    def safe_state(self) -> list[str]:
        """Every instrument to its safe state, drives first (cutting a drive is quick, a chamber may take a
        timeout to fail); one instrument's failure, of any kind, never stops the next. Returns the failures,
        one line each."""
        failures = []
        order = sorted(self.instruments.items(), key=lambda item: self.spec.instruments[item[0]].role != "probe")
        for name, driver in order:
            try:
                driver.safe_state()
            except LabqError as exc:
                failures.append(f"{name}: {exc}")
            except Exception as exc:  # a driver's bug must not leave the rest of the bench unsafe
                failures.append(f"{name}: {type(exc).__name__}: {exc}")
        return failures

    def close(self) -> None:
        for driver in self.instruments.values():
            with contextlib.suppress(Exception):
                driver.close()
        self.instruments.clear()
        if self.world is not None:
            self.world.close()
        for lock in self.locks:
            lock.release()
        self.locks = []

    def __enter__(self) -> Bench:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def lock_instruments(spec: BenchSpec) -> list[FileLock]:
    """Lock every instrument of the bench (`labq.locks`) or none: `LockedError` names the run holding one.
    In-process instruments share nothing and take no lock."""
    locks: list[FileLock] = []
    try:
        for inst in spec.instruments.values():
            key = inst.lock_key
            if key is not None:
                locks.append(acquire(instrument_lock_path(key), f"instrument {inst.name} ({key}) of {spec.path}"))
    except BaseException:
        for lock in locks:
            lock.release()
        raise
    return locks


def open_bench(path_or_spec: str | Path | BenchSpec, *, strict: bool = True) -> Bench:
    """Lock and open every instrument of a bench. `strict=False` records failures in `bench.errors` instead.
    The locks (`lock_instruments`) are held until `close()`: two runs never drive one instrument."""
    spec = path_or_spec if isinstance(path_or_spec, BenchSpec) else load_bench(path_or_spec)
    clock = spec.make_clock()
    errors: dict[str, LabqError] = {}
    locks = lock_instruments(spec)
    world = None
    try:
        if spec.in_process:
            from labq.bench.simulation import start_in_process

            world = start_in_process(spec, clock, None if strict else errors)
    except BaseException:
        for lock in locks:
            lock.release()
        raise
    bench = Bench(spec, clock, world)
    bench.locks, bench.errors = locks, errors
    for name, inst in spec.instruments.items():
        if name in errors:
            continue
        try:
            bench.instruments[name] = open_instrument(inst, clock, source=spec.path)
        except LabqError as exc:
            if strict:
                bench.close()
                raise
            bench.errors[name] = exc
    return bench


def open_instrument(inst: InstrumentSpec, clock: Clock, *, source: str = "bench") -> Instrument:
    """The link and the real driver of one instrument (`LabqError` if it cannot be opened)."""
    from labq.drivers import driver_class
    from labq.drivers.link import RetryPolicy, SerialLink, VisaLink

    try:
        cls = driver_class(inst.driver)
    except (ImportError, AttributeError) as exc:
        raise InputError(
            source, f"driver {inst.driver!r} is not available: {exc}", field=f"instruments.{inst.name}.driver"
        ) from None
    retry = RetryPolicy(attempts=inst.retry_attempts, backoff_s=inst.retry_backoff_s)
    timing = {"timeout_s": inst.timeout_s} if inst.timeout_s is not None else {}
    link: VisaLink | SerialLink
    if inst.resource is not None:
        terms = {
            k: v
            for k, v in (("read_termination", inst.read_termination), ("write_termination", inst.write_termination))
            if v is not None
        }
        link = VisaLink(
            inst.resource, name=inst.name, clock=clock, visa_library=inst.visa_library, retry=retry, **terms, **timing
        )
    else:
        if inst.in_process:
            from labq.bench.simulation import enable_in_process_serial

            enable_in_process_serial()
        link = SerialLink(str(inst.port), name=inst.name, clock=clock, baudrate=inst.baudrate, retry=retry, **timing)
    try:
        return cls(link, name=inst.name, clock=clock, limits=dict(inst.limits), **inst.options)
    except TypeError as exc:
        link.close()
        raise InputError(source, f"bad driver option: {exc}", field=f"instruments.{inst.name}") from None
    except BaseException:
        link.close()
        raise

"""The simulated lab behind a bench: the one module of `labq.bench` that imports `labq.sim_instruments`.

    lab, emulators = build_emulators(spec, clock)   # the world and one emulator per instrument
    world = start_in_process(spec, clock)           # ... registered for "@labq" and labqsim://
    world.truth("gyro1", "drive")                    # what the world really had, for the run file
    world.close()                                   # unregister the emulators

`build_emulators` serves `open_bench` in process and `labq sim serve` over TCP. Bench parsing calls
`parse_instrument_faults` and `check_world` so a bad `[simulation]` or `faults` table is refused before
anything is opened. The `labq.sim_instruments` imports stay inside the functions: parsing a real bench
does not load the world.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, TypeAlias

from labq import bounds as B
from labq.bench.spec import IN_PROCESS_SCHEME, BenchSpec, InstrumentSpec
from labq.clock import Clock, VirtualClock
from labq.config import Fields
from labq.errors import InputError, LabqError
from labq.roles import Truth

if TYPE_CHECKING:
    from labq.sim_instruments.emulators.base import Emulator
    from labq.sim_instruments.transports.faults import FaultSpec, FaultyEmulator
    from labq.sim_instruments.transports.registry import Endpoint
    from labq.sim_instruments.world import Lab

    SimulatedInstrument: TypeAlias = Emulator | FaultyEmulator  # an emulator, seen through its link faults


def parse_instrument_faults(table: Fields | None) -> tuple[FaultSpec, dict[str, Any]]:
    """`[instruments.NAME.faults]` split into the link's faults and the emulator's own (none if absent)."""
    from labq.sim_instruments.transports.faults import FaultSpec, parse_faults

    return parse_faults(table) if table is not None else (FaultSpec(), {})


def check_world(spec: BenchSpec) -> None:
    """Bound every number of `[simulation]` and of each `[instruments.NAME.faults]` (`labq.bounds`), then
    build the world once on a throw-away clock: its own fields are checked where they are read."""
    from labq.sim_instruments.world import Lab

    root = spec.fields()
    if root.has("simulation"):
        check_simulation_numbers(root.table("simulation"))
    for _name, inst in root.tables("instruments") if root.has("instruments") else []:
        if inst.has("faults"):
            check_simulation_numbers(inst.table("faults"))
    Lab.from_config(root, VirtualClock(), _devices(spec))


def simulation_bound(name: str) -> tuple[float, float]:
    """The bound of a `[simulation]` or `faults` number: by field name, else by unit suffix."""
    if name in B.SIMULATION:
        return B.SIMULATION[name]
    suffix = name.rsplit("_", 1)[-1]
    if name.endswith("_per_s") or name.endswith("_per_min"):
        return B.SIMULATION_OTHER
    return B.SIMULATION_UNITS.get(suffix, B.SIMULATION_OTHER)


def _show(bound: float) -> str:
    return f"{bound:g}" if isinstance(bound, float) else str(bound)


def check_simulation_numbers(table: Fields) -> None:
    """Every number in `table` and its sub-tables (lists element by element) within `simulation_bound`:
    an `InputError` naming the file and dotted field otherwise (`reply_delay_s = 1e308`, a probability
    of 2, a negative time, a seed beyond int64)."""
    for key, value in table.data.items():
        if isinstance(value, dict):
            check_simulation_numbers(table.table(key))
            continue
        items = value if isinstance(value, list) else [value]
        for i, item in enumerate(items):
            if isinstance(item, bool) or not isinstance(item, int | float):
                continue  # strings and switches are the reader's to check
            low, high = simulation_bound(key)
            field = key if not isinstance(value, list) else f"{key}[{i}]"
            finite = isinstance(item, int) or math.isfinite(item)  # an int may exceed any float
            if not (finite and low <= item <= high):
                raise table.error(field, f"must be within [{_show(low)}, {_show(high)}], not {item!r}")


def _devices(spec: BenchSpec) -> dict[str, Any]:
    """The DUTs' device models, from the files the bench parser found (beside the bench, or built in)."""
    from labq.model import load_device

    return {name: load_device(d.device_file) for name, d in spec.duts.items() if d.device_file is not None}


def build_emulators(
    spec: BenchSpec, clock: Clock, errors: dict[str, LabqError] | None = None
) -> tuple[Lab, dict[str, SimulatedInstrument]]:
    """The bench's simulated world on `clock` and one emulator per instrument, wrapped in its faults.

    Used in process by `open_bench` and over TCP by `labq sim serve`. With `errors` given, an instrument
    whose emulator cannot be built is recorded there and left out instead of raising.
    """
    from labq.sim_instruments.transports.faults import fault_seed, with_faults
    from labq.sim_instruments.world import Lab

    if not spec.simulated:
        raise InputError(spec.path, "missing: this bench has no [simulation] world", field="simulation")
    lab = Lab.from_config(spec.fields(), clock, _devices(spec))
    emulators: dict[str, SimulatedInstrument] = {}
    for name, inst in spec.instruments.items():
        try:
            emulator = _emulator(spec, inst, lab)
        except LabqError as exc:
            if errors is None:
                raise
            errors[name] = exc
            continue
        emulators[name] = with_faults(emulator, inst.faults, fault_seed(spec.seed, name))
    return lab, emulators


def _emulator(spec: BenchSpec, inst: InstrumentSpec, lab: Lab) -> Emulator:
    from labq.sim_instruments.emulators import emulator_class

    try:
        cls = emulator_class(inst.driver)
    except (ImportError, AttributeError) as exc:
        raise InputError(
            spec.path, f"no emulator for driver {inst.driver!r}: {exc}", field=f"instruments.{inst.name}.driver"
        ) from None
    options = dict(inst.sim_options)
    if inst.emulator_faults:
        options["faults"] = dict(inst.emulator_faults)
    try:
        return cls(lab, inst.name, **options)
    except TypeError as exc:
        raise InputError(spec.path, f"bad emulator option: {exc}", field=f"instruments.{inst.name}.sim") from None


class WorldKeeper:
    """Keeps a world on a real-time clock current in the background (`labq sim serve`), so a request
    finds it at most one period behind and its own catch-up is short.

    Every `period_s` (wall) the keeper advances the world toward now in slices of at most `slice_s` of
    wall time, releasing the world's lock between slices (an instrument's request waits at most one
    slice), then brings the lazily advanced probes along the recorded path. `lock`: the transport's own
    lock, held too, so that the world (and the samplers the emulators registered in it) moves only
    between two requests, never in the middle of one. A world that cannot keep up (a fast ramp at a high
    time scale) falls behind, and the next request catches up the rest.
    """

    def __init__(self, lab: Lab, *, lock: Any = None, period_s: float = 0.02, slice_s: float = 0.002) -> None:
        import contextlib
        import threading

        self.lab, self.period_s, self.slice_s = lab, float(period_s), float(slice_s)
        self._lock = lock if lock is not None else contextlib.nullcontext()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="labq-sim-keeper", daemon=True)

    def start(self) -> WorldKeeper:
        self._thread.start()
        return self

    def _run(self) -> None:
        lab = self.lab
        while not self._stop.wait(self.period_s):
            now = lab.clock.now()
            while lab.t < now and not self._stop.is_set():
                with self._lock:
                    lab.advance_to(now, budget_s=self.slice_s)
                if lab.t < now:
                    self._stop.wait(0.001)  # let a waiting request take the lock
            with self._lock:  # and the probes along, so that a request's own catch-up stays short
                lab.catch_up_probes(budget_s=self.slice_s)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)


class InProcessLab:
    """The world and its emulators, registered for the in-process transports until `close()`."""

    def __init__(self, lab: Lab, emulators: dict[str, SimulatedInstrument], endpoints: list[Endpoint]) -> None:
        self.lab, self.emulators, self._endpoints = lab, emulators, endpoints

    def truth(self, dut: str, mode: str) -> Truth:
        """What the world really had for `dut`'s `mode` now, hidden deviations included."""
        lab = self.lab
        if any(d.form.amplitude_dependent for d in lab.duts.values()):
            # Lab.truth() evaluates every DUT, and a Duffing DUT's true_q sets the amplitude its f0 uses.
            world = lab.truth()
            state = world["duts"][dut]
            air_c, pressure_pa = world["chamber"]["air_temperature_c"], world["pressure_pa"]
        else:  # only `dut`'s model: the same numbers as Lab.truth(), without evaluating the other DUTs
            lab.sync()
            air_c, device_c = lab.chamber.peek()
            pressure_pa = lab.vacuum.pressure_pa()
            state = lab.duts[dut].truth(device_c, pressure_pa)
        true_mode = state["modes"][mode]
        hidden = lab.duts[dut].hidden
        return Truth(
            f0_hz=float(true_mode["f0_hz"]),
            q=float(true_mode["q"]),
            device_temperature_c=float(state["device_temperature_c"]),
            air_temperature_c=float(air_c),
            pressure_pa=float(pressure_pa),
            gas_pressure_pa=float(state["gas_pressure_pa"]),
            extra_inverse_q=float(hidden.extra_inverse_q[mode]),
            air_scale=float(hidden.air_scale),
            f0_offset_ppm=float(hidden.f0_offset_ppm[mode]),
        )

    def close(self) -> None:
        from labq.sim_instruments.transports import registry

        for endpoint in self._endpoints:
            registry.unregister(endpoint)
        self._endpoints = []


def start_in_process(spec: BenchSpec, clock: Clock, errors: dict[str, LabqError] | None = None) -> InProcessLab:
    """Build the world and its emulators and register each under its instrument's resource or port."""
    from labq.sim_instruments.transports import registry

    lab, emulators = build_emulators(spec, clock, errors)
    endpoints = []
    for name, inst in spec.instruments.items():
        if name not in emulators:
            continue
        if inst.resource is not None:
            endpoints.append(registry.register_visa(inst.resource, emulators[name]))
        else:
            sim_name = str(inst.port)[len(IN_PROCESS_SCHEME) :].split("?", 1)[0].strip("/")
            endpoints.append(registry.register_serial(sim_name, emulators[name], baudrate=inst.baudrate))
    return InProcessLab(lab, emulators, endpoints)


def enable_in_process_serial() -> None:
    """Make the `labqsim://` URL scheme known to pyserial (importing the transports registers it)."""
    import labq.sim_instruments.transports  # noqa: F401

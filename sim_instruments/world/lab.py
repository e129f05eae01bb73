"""The simulated lab: chamber, vacuum, devices under test and their probe paths, on one clock.

    lab = Lab.for_tests(VirtualClock(), seed=1, duts={"gyro": {"probe": "lockin"}})
    lab.chamber.set_setpoint_c(40.0); lab.clock.sleep(600); lab.chamber.air_temperature_c()
    lab.probe("lockin").set_drive(4000.0, 0.5); lab.truth()

Every getter first brings the world to `clock.now()` (`sync`), advancing chamber and vacuum in exact
steps whose length the physics sets (world.step_rule): short while the device temperature or the
pressure moves the DUTs' f0 and Q appreciably within what a probe remembers, one step over a quiet hour
(docs/simulation.md#the-step-rule). Each probe follows lazily along the recorded steps when it is read
or commanded (world.probe_path; `lazy_probes = False` steps every probe at every step, to the same
bytes with `forget_memories = inf`). Emulators that sample at exact instants call `advance_to(t)` for
t ≤ now.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping
from dataclasses import fields
from typing import Any, Protocol

from labq.sim_instruments.world.chamber import Chamber, ChamberParameters
from labq.sim_instruments.world.deviations import MAGNITUDES, FormDeviations, ModelForm
from labq.sim_instruments.world.dut import DeviationSpread, HiddenDeviations, SimDut, default_coupling
from labq.sim_instruments.world.noise import seeded_rng
from labq.sim_instruments.world.probe_path import FORGET_MEMORIES, PRUNE_AT, WorldPath, catch_up, forget_window_s
from labq.sim_instruments.world.resonator import Probe
from labq.sim_instruments.world.step_rule import (  # noqa: F401 (the names the lab has always exported)
    F0_TOLERANCE_LINEWIDTHS,
    MAX_STEP_S,
    MIN_STEP_S,
    Q_TOLERANCE,
    remembered_lag,
    step_limit_s,
)
from labq.sim_instruments.world.vacuum import Vacuum, VacuumParameters

from labq.clock import Clock, VirtualClock
from labq.config import Fields
from labq.errors import InputError
from labq.model import Device, load_device

DEFAULT_DEVICE = "data/devices/mcvg_2018.toml"

_DUT_KEYS = (
    "device",
    "probe",
    "package",
    "sealing_pressure_pa",
    "hidden",
    "coupling",
    "drive_force_n_per_v",
    "readout_v_per_m",
    "feedthrough_v_per_v",
    "feedthrough_slope_per_hz",
    "noise_v_per_rt_hz",
)


class Sampler(Protocol):
    """Something that records the world at exact instants (a lock-in's buffer, an analyser's sweep)."""

    def next_sample_s(self) -> float | None: ...

    def take_sample(self, t: float) -> None: ...


class Lab:
    """The world behind the emulators. Build it with `from_config` (a bench file) or `for_tests`."""

    def __init__(
        self,
        clock: Clock,
        seed: int = 0,
        *,
        chamber: ChamberParameters | None = None,
        vacuum: VacuumParameters | None = None,
        duts: list[SimDut] | None = None,
        spread: DeviationSpread | None = None,
        gauge_factors: Mapping[str, float] | None = None,
        max_step_s: float = MAX_STEP_S,
    ) -> None:
        self.clock, self.seed = clock, int(seed)
        self.spread = spread or DeviationSpread()
        self.t = clock.now()
        self.chamber = Chamber(chamber or ChamberParameters(), seeded_rng(seed, "chamber"), sync=self.sync)
        self.vacuum = Vacuum(vacuum or VacuumParameters(), sync=self.sync)
        self.chamber.t = self.vacuum.t = self.t
        self.duts: dict[str, SimDut] = {}
        for d in duts or []:
            if d.name in self.duts:
                raise InputError("duts", f"two devices named {d.name!r}")
            self.duts[d.name] = d
        wired = [d.probe for d in self.duts.values() if d.probe]
        if len(wired) != len(set(wired)):
            raise InputError("duts", "each probe instrument can be wired to one device only")
        self._gauge_factors = dict(gauge_factors or {})
        self._probes: dict[str, Probe] = {}
        self._samplers: list[Sampler] = []
        self._lock = threading.RLock()  # transports on several threads share one world
        self.max_step_s = float(max_step_s)
        self.lazy_probes = True  # probes follow the recorded path when looked at (world.probe_path)
        self.forget_memories = FORGET_MEMORIES  # inf: a lazy probe replays every step (eager's bytes)
        self._update_duts()
        self.path = WorldPath(self.t, self.chamber.peek()[1], self.vacuum._p)
        self._prune_at = PRUNE_AT
        self._unwired = list(self.duts.values())  # DUTs no probe follows: updated at every step

    # -- construction ----------------------------------------------------------------------------
    @classmethod
    def for_tests(
        cls,
        clock: Clock | None = None,
        seed: int = 0,
        *,
        duts: Mapping[str, Mapping[str, Any]] | None = None,
        chamber: Mapping[str, Any] | None = None,
        vacuum: Mapping[str, Any] | None = None,
        deviations: Mapping[str, Any] | None = None,
        gauges: Mapping[str, float] | None = None,
        model_form: Mapping[str, Any] | None = None,
    ) -> Lab:
        """A lab without a bench file. `duts` maps a name to the keys of a bench file's `[duts.NAME]`
        table (all optional: the paper's device, open package, no probe); `chamber`, `vacuum`,
        `deviations` are the fields of the dataclasses they name; `gauges` fixes calibration factors;
        `model_form` the fields of `[simulation.model_form]` (labq.sim_instruments.world.deviations)."""
        clock = clock or VirtualClock()
        spread = DeviationSpread(**(deviations or {}))
        form = ModelForm.from_table(Fields(dict(model_form or {}), "model_form"))
        built = []
        for name, spec in (duts or {}).items():
            unknown = set(spec) - set(_DUT_KEYS)
            if unknown:
                raise InputError("duts", f"unknown keys {sorted(unknown)}", field=name)
            built.append(_make_dut(name, dict(spec), seed, spread, "duts", form))
        return cls(
            clock,
            seed,
            chamber=ChamberParameters(**(chamber or {})),
            vacuum=VacuumParameters(**(vacuum or {})),
            duts=built,
            spread=spread,
            gauge_factors=gauges,
        )

    @classmethod
    def from_config(cls, bench: Fields, clock: Clock, devices: Mapping[str, Device] | None = None) -> Lab:
        """The lab a bench file describes: `[simulation]` (seed, chamber, vacuum, deviations, gauges)
        and `[duts.*]` (device, probe, package, sealing pressure; optional hidden deviations).
        `devices` (DUT name -> Device) are the device files as the bench parser found them; a DUT not
        in it has its `device` file read here."""
        sim = bench.table("simulation", {})
        seed = sim.integer("seed", bench.table("bench", {}).integer("seed", 0))
        sim.reject_unknown(["seed", "chamber", "vacuum", "deviations", "model_form", "gauges", "max_step_s"])
        chamber = ChamberParameters(**_dataclass_fields(sim.table("chamber", {}), ChamberParameters))
        vacuum = VacuumParameters(**_dataclass_fields(sim.table("vacuum", {}), VacuumParameters))
        spread = DeviationSpread(**_dataclass_fields(sim.table("deviations", {}), DeviationSpread))
        form = ModelForm.from_table(sim.table("model_form", {}))
        gauges = {}
        for gname, g in sim.tables("gauges") if sim.has("gauges") else []:
            g.reject_unknown(["calibration_factor"])
            gauges[gname] = g.number("calibration_factor", positive=True)
        duts = []
        for dname, d in bench.tables("duts") if bench.has("duts") else []:
            d.reject_unknown([*_DUT_KEYS, "sealing_temperature_c"])
            spec: dict[str, Any] = {}
            for key in ("device", "probe", "package"):
                if d.has(key):
                    spec[key] = d.string(key, choices=("open", "sealed") if key == "package" else None)
            for key in ("sealing_pressure_pa", "drive_force_n_per_v", "readout_v_per_m", "noise_v_per_rt_hz"):
                if d.has(key):
                    spec[key] = d.number(key, nonnegative=True)
            for key in ("feedthrough_v_per_v", "feedthrough_slope_per_hz"):
                if d.has(key):
                    pair = d.numbers(key)
                    if len(pair) != 2:
                        raise d.error(key, "must be [real, imaginary]")
                    spec[key] = pair
            for key in ("hidden", "coupling"):
                if d.has(key):
                    spec[key] = d.table(key).data
            if devices is not None and dname in devices:
                spec["device"] = devices[dname]
            duts.append(_make_dut(dname, spec, seed, spread, f"{bench.source}: duts.{dname}", form))
        return cls(
            clock,
            seed,
            chamber=chamber,
            vacuum=vacuum,
            duts=duts,
            spread=spread,
            gauge_factors=gauges,
            max_step_s=sim.number("max_step_s", positive=True) if sim.has("max_step_s") else MAX_STEP_S,
        )

    # -- the interface emulators use -------------------------------------------------------------
    def sync(self) -> None:
        """Bring the whole world to `clock.now()`."""
        self.advance_to(self.clock.now())

    def add_sampler(self, sampler: Sampler) -> None:
        """Have `sampler.take_sample()` called with the world exactly at each of its sample instants."""
        if sampler not in self._samplers:
            self._samplers.append(sampler)

    def advance_to(self, t: float, budget_s: float | None = None) -> None:
        """Advance chamber, vacuum and every probe exactly to clock time `t` (never backwards),
        stopping at every sampler's instants on the way. `budget_s`: stop early, between two exact
        steps, once that much wall time is spent (a background keeper's slice; `self.t` says where)."""
        with self._lock:
            self._advance_to(t, budget_s)

    def _advance_to(self, t: float, budget_s: float | None = None) -> None:
        deadline = None if budget_s is None else time.perf_counter() + budget_s
        refresh_at: float | None = None
        limit, limit_sampling = math.inf, False
        self._run_due_samplers()
        while t > self.t:
            if deadline is not None and time.perf_counter() > deadline:
                return  # a keeper's slice of work is spent; the world is consistent at self.t
            stop = t
            event = self.chamber.next_event_s()
            if self.t < event < stop:  # an alarm already due is the chamber's own first act
                stop = event
            sampling = False
            for s in self._samplers:
                due = s.next_sample_s()
                if due is not None:
                    sampling = True
                    if self.t < due < stop:
                        stop = due
            # Equal pieces within the step rule's limit, so that one cached exact step serves them all.
            # The limit follows rates that change over many steps: it is re-evaluated at every call
            # (a command may have changed them) and after a quarter of itself (a sampler's many steps).
            if refresh_at is None or self.t >= refresh_at or sampling != limit_sampling:
                # Never below 1 µs, so that a rate bound of inf (a pressure of 0) still makes progress.
                limit = max(min(self._step_limit_s(sampling), self.max_step_s), MIN_STEP_S)
                limit_sampling = sampling
                refresh_at = self.t + 0.25 * limit
            remaining = stop - self.t
            end = stop if remaining <= limit else self.t + remaining / math.ceil(remaining / limit)
            self._step(end)
            self._run_due_samplers()

    def _step_limit_s(self, sampling: bool) -> float:
        """The longest step from now within which no probe's DUT parameters move by more than their
        tolerance, in the part of the past the probe remembers (docs/simulation.md#the-step-rule)."""
        return step_limit_s(self._probes.values(), self.chamber, self.vacuum, sampling)

    def _step(self, end: float) -> None:
        """One exact step of chamber and vacuum, recorded on the path the probes follow (each with its
        DUT's parameters at the temperature and pressure it remembers over the step)."""
        t0_c, p0 = self.chamber.peek()[1], self.vacuum._p
        self.chamber.advance(end)
        self.vacuum.advance(end)
        t1_c, p1 = self.chamber.peek()[1], self.vacuum._p
        self.path.append(end, t0_c, p0, t1_c, p1)
        self.t = end
        if not self.lazy_probes:
            for probe in self._probes.values():
                catch_up(probe, self.path, self.forget_memories)
        for d in self._unwired:
            d.update(t1_c, p1)
        if len(self.path.t) > self._prune_at:
            self._prune_path()
            self._prune_at = len(self.path.t) + PRUNE_AT

    def _prune_path(self) -> None:
        """Drop the path no probe can need: before every probe's time, or (a probe that forgets) before
        twice its forgetting window."""
        keep = self.t
        for p in self._probes.values():
            keep = min(keep, max(p.t, self.t - 2.0 * forget_window_s(p, self.forget_memories)))
        self.path.prune(keep)

    def catch_up_probes(self, budget_s: float | None = None) -> None:
        """Bring the lazily advanced probes to the world's time (a background keeper's work, so that a
        request does not pay for the path its probe has not followed yet). `budget_s`: stop after the
        probe that spends it."""
        deadline = None if budget_s is None else time.perf_counter() + budget_s
        with self._lock:
            for probe in self._probes.values():
                catch_up(probe, self.path, self.forget_memories)
                if deadline is not None and time.perf_counter() > deadline:
                    return

    def _probe_here(self, probe: Probe) -> None:
        """Bring a lazily advanced probe to the world's present time."""
        with self._lock:
            catch_up(probe, self.path, self.forget_memories)

    def _probe_now(self, probe: Probe) -> None:
        """Bring the world and a probe to `clock.now()`."""
        with self._lock:
            self._advance_to(self.clock.now())
            catch_up(probe, self.path, self.forget_memories)

    def _run_due_samplers(self) -> None:
        for s in self._samplers:
            while (due := s.next_sample_s()) is not None and due <= self.t + 1e-12:
                s.take_sample(self.t)

    def probe(self, instrument_name: str) -> Probe:
        """The electrical path of instrument `instrument_name` to the DUT wired to it (or open input)."""
        p = self._probes.get(instrument_name)
        if p is None:
            self.sync()
            dut = next((d for d in self.duts.values() if d.probe == instrument_name), None)
            p = Probe(instrument_name, dut, seeded_rng(self.seed, f"probe:{instrument_name}"))
            p._sync, p._here = (lambda: self._probe_now(p)), (lambda: self._probe_here(p))
            p.t = self.t
            self._probes[instrument_name] = p
            self._unwired = [d for d in self._unwired if d is not dut]
        return p

    def gauge_factor(self, gauge_name: str) -> float:
        """The hidden calibration factor of a gauge (seeded per gauge name unless the bench fixes it)."""
        f = self._gauge_factors.get(gauge_name)
        if f is None:
            rng = seeded_rng(self.seed, f"gauge:{gauge_name}")
            f = self._gauge_factors[gauge_name] = float(max(0.1, rng.normal(1.0, self.spread.gauge_error_sigma)))
        return f

    def gauge_pressure_pa(self, gauge_name: str) -> float:
        """What gauge `gauge_name` would read: the true pressure times its hidden calibration factor."""
        return self.vacuum.pressure_pa() * self.gauge_factor(gauge_name)

    def truth(self) -> dict[str, Any]:
        """The simulated truth at now (true f0, Q, temperatures, pressure), marked as such."""
        self.sync()
        air_c, device_c = self.chamber.peek()
        p = self.vacuum.pressure_pa()
        return {
            "simulation_truth": True,
            "time_s": self.t,
            "chamber": {
                "air_temperature_c": air_c,
                "device_temperature_c": device_c,
                "setpoint_c": self.chamber.setpoint_c,
                "mode": self.chamber._mode,
                "alarms": list(self.chamber._alarms),
            },
            "pressure_pa": p,
            "gauge_factors": dict(self._gauge_factors),
            "duts": {name: d.truth(device_c, p) for name, d in self.duts.items()},
        }

    def _update_duts(self) -> None:
        _, device_c = self.chamber.peek()
        p = self.vacuum._p
        for d in self.duts.values():
            d.update(device_c, p)


def _dataclass_fields(table: Fields, cls: type) -> dict[str, Any]:
    """A `[simulation.X]` table read against the fields of dataclass `cls` (numbers, or none)."""
    names = [f.name for f in fields(cls)]
    table.reject_unknown(names)
    return {n: table.number(n) for n in names if table.has(n)}


def _make_dut(
    name: str, spec: dict[str, Any], seed: int, spread: DeviationSpread, source: str, form: ModelForm | None = None
) -> SimDut:
    dev = spec.get("device", DEFAULT_DEVICE)
    device: Device = dev if isinstance(dev, Device) else load_device(dev)
    modes = list(device.modes)
    hidden = HiddenDeviations.draw(modes, spread, seeded_rng(seed, f"dut:{name}"))
    given = dict(spec.get("hidden", {}))
    unknown = set(given) - {"f0_offset_ppm", "extra_inverse_q", "air_scale", *MAGNITUDES}
    if unknown:
        raise InputError(source, f"unknown keys {sorted(unknown)}", field="hidden")
    hidden = HiddenDeviations(
        f0_offset_ppm=_per_mode(given.get("f0_offset_ppm"), hidden.f0_offset_ppm, source, "hidden.f0_offset_ppm"),
        extra_inverse_q=_per_mode(
            given.get("extra_inverse_q"), hidden.extra_inverse_q, source, "hidden.extra_inverse_q"
        ),
        air_scale=float(given.get("air_scale", hidden.air_scale)),
    )
    # the model-form deviations draw from a stream of their own: the draws above stay as they were
    shape = FormDeviations.draw(form or ModelForm(), seeded_rng(seed, f"form:{name}")).with_overrides(given, source)
    coupling = default_coupling(modes)
    coupling.update({k: float(v) for k, v in dict(spec.get("coupling", {})).items()})
    unknown_modes = set(coupling) - set(modes)
    if unknown_modes:
        raise InputError(source, f"no mode(s) {sorted(unknown_modes)} in {device.name}", field="coupling")
    package = spec.get("package", "open")
    sealing = spec.get("sealing_pressure_pa", device.sealing_pressure_pa)
    if not (isinstance(sealing, int | float) and math.isfinite(sealing) and sealing >= 0):
        raise InputError(source, "must be a pressure >= 0", field="sealing_pressure_pa")
    kwargs: dict[str, Any] = {}
    for key in ("drive_force_n_per_v", "readout_v_per_m", "noise_v_per_rt_hz"):
        if key in spec:
            kwargs[key] = float(spec[key])
    for key in ("feedthrough_v_per_v", "feedthrough_slope_per_hz"):
        if key in spec:
            v = spec[key]
            kwargs[key] = complex(v[0], v[1]) if isinstance(v, list | tuple) else complex(v)
    return SimDut(
        name=name,
        device=device,
        probe=spec.get("probe"),
        package=package,
        sealing_pressure_pa=float(sealing),
        hidden=hidden,
        coupling=coupling,
        form=shape,
        **kwargs,
    )


def _per_mode(value: Any, drawn: dict[str, float], source: str, field: str) -> dict[str, float]:
    """A hidden deviation given as one number for every mode, a {mode: number} table, or drawn."""
    if value is None:
        return drawn
    if isinstance(value, int | float) and not isinstance(value, bool):
        return dict.fromkeys(drawn, float(value))
    if isinstance(value, Mapping):
        out = dict(drawn)
        for k, v in value.items():
            if k not in out:
                raise InputError(source, f"no mode {k!r}", field=field)
            out[k] = float(v)
        return out
    raise InputError(source, f"must be a number or a table per mode, not {value!r}", field=field)

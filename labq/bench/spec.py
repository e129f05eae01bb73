"""Bench files -> `BenchSpec`: parse and check a bench file; touches no instrument.

    spec = load_bench("data/benches/sim.toml")   # every problem: one InputError naming file and field
    spec.instruments["chamber"].role             # "chamber" (the driver class's own `role` by default)

A bench whose instruments all use `visa_library = "@labq"` or `port = "labqsim://NAME"` is in process
(`BenchSpec.in_process`); its `[simulation]` world and `[instruments.NAME.faults]` are checked by
`labq.bench.simulation`, the one module of the bench that knows the simulated lab.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from labq import bounds as B
from labq.clock import Clock, ScaledClock, VirtualClock, WallClock
from labq.config import Fields, parse_toml, read_text
from labq.limits import Limits
from labq.resources import File, folder_of, locate, not_found

if TYPE_CHECKING:
    from labq.bench.simulation import FaultSpec

CLOCKS = ("virtual", "wall", "scaled")
ROLES = ("chamber", "gauge", "pressure_controller", "probe", "other")
SINGLE_ROLES = ("chamber", "gauge", "pressure_controller")
# Keys of `[instruments.NAME]` that are about the link; every other key is a driver option.
LINK_KEYS = (
    "driver", "role", "resource", "port", "visa_library", "timeout_s", "baudrate", "read_termination",
    "write_termination", "retry_attempts", "retry_backoff_s", "limits", "faults", "sim",
)  # fmt: skip
DUT_KEYS = ("device", "probe", "package", "sealing_pressure_pa", "sealing_temperature_c")
IN_PROCESS_VISA = "@labq"
IN_PROCESS_SCHEME = "labqsim://"
# The VISA libraries a bench may name: pyvisa reads `visa_library` as `[path]@backend` and loads the path
# (a native library, run on load) or imports `pyvisa_<backend>`, so a free text would let a bench file run
# any code. Allowed: "@py" (pyvisa-py), "@labq" (the in-process simulated lab), and the system's VISA found
# the way pyvisa finds it, never a path: "@ivi" (the IVI library from ~/.pyvisarc or the standard
# locations) and "" (pyvisa's default: $PYVISA_LIBRARY, else IVI if installed, else pyvisa-py).
VISA_LIBRARIES = ("@py", "@labq", "@ivi", "")
# The pyserial URL schemes a bench may name (besides device paths such as /dev/ttyUSB0 and COM3): not
# `spy://`, which writes a log to any file its URL names.
SERIAL_SCHEMES = ("socket", "rfc2217", "loop", "hwgrep", "alt", "cp2110", IN_PROCESS_SCHEME[: -len("://")])
# Physical bounds of a `[instruments.NAME.limits]` range and of a numeric driver option, by the unit its
# name ends in (anything else: finite and within ±1e12).
UNIT_BOUNDS = {
    "c": B.TEMPERATURE_C, "pa": B.PRESSURE_PA, "hz": B.FREQUENCY_HZ, "v": B.DRIVE_V, "s": (0.0, B.WAIT_MAX_S),
    "ohm": (0.0, 1e12),
}  # fmt: skip
OTHER_BOUND = (-1e12, 1e12)
OPTION_BOUNDS = {
    "slave": (1, 247),  # Modbus RTU unit addresses
    "address": (0, 255),  # an RS-485 address byte
    "ramp_step_s": (0.1, 3600.0),  # a ramp's set-point step: at most ten a second, at least one an hour
}


@dataclass(frozen=True)
class InstrumentSpec:
    """One `[instruments.NAME]` table, checked."""

    name: str
    driver: str
    role: str
    resource: str | None = None  # a VISA resource name, or
    port: str | None = None  # a pyserial URL
    visa_library: str = "@py"
    timeout_s: float | None = None
    baudrate: int = 9600
    read_termination: str | None = None
    write_termination: str | None = None
    retry_attempts: int = 3
    retry_backoff_s: float = 0.05
    options: dict[str, Any] = field(default_factory=dict)  # passed to the driver
    limits: dict[str, Limits] = field(default_factory=dict)
    faults: FaultSpec | None = None  # link faults to inject (simulation only)
    emulator_faults: dict[str, Any] = field(default_factory=dict)  # instrument-level faults
    sim_options: dict[str, Any] = field(default_factory=dict)  # `[instruments.NAME.sim]`: emulator options

    @property
    def in_process(self) -> bool:
        if self.resource is not None:
            return self.visa_library == IN_PROCESS_VISA
        return str(self.port).lower().startswith(IN_PROCESS_SCHEME)

    @property
    def lock_key(self) -> str | None:
        """What names this instrument's hardware for the bench lock (None in process: nothing shared)."""
        if self.in_process:
            return None
        if self.resource is not None:
            from pyvisa import rname

            return str(rname.parse_resource_name(self.resource))  # canonical: GPIB::8 is GPIB0::8::INSTR
        port = str(self.port)
        if "://" not in port:
            return str(Path(port).resolve()) if port.startswith("/") else port.upper()  # /dev/... or COM3
        return port.split("?", 1)[0].rstrip("/").lower()

    @property
    def tcp_address(self) -> tuple[str, int] | None:
        """(host, port) of a `TCPIP0::host::PORT::SOCKET` resource or a `socket://host:PORT` URL."""
        if self.resource is not None:
            parts = self.resource.split("::")
            if len(parts) == 4 and parts[0].upper().startswith("TCPIP") and parts[3].upper() == "SOCKET":
                return parts[1], int(parts[2])
            return None
        url = str(self.port)
        if url.lower().startswith("socket://"):
            host, _, port = url[len("socket://") :].split("?", 1)[0].rstrip("/").rpartition(":")
            return host, int(port)
        return None


@dataclass(frozen=True)
class DutSpec:
    """One `[duts.NAME]` table: which device is wired to which probe, and its package."""

    name: str
    device: str  # as the bench file writes it
    probe: str
    package: str = "open"
    sealing_pressure_pa: float | None = None
    sealing_temperature_c: float | None = None
    device_file: File | None = None  # where `device` was found (None for a recorded bench: not looked for)


@dataclass(frozen=True)
class BenchSpec:
    """A parsed, validated bench file."""

    path: str
    text: str
    name: str
    clock: str
    time_scale: float
    seed: int
    simulated: bool  # has a `[simulation]` world (in process, or served by `labq sim serve`)
    in_process: bool  # its instruments are the in-process emulators of that world
    instruments: dict[str, InstrumentSpec]
    duts: dict[str, DutSpec]
    doc: dict[str, Any]
    manual_pressure: dict[str, float] | None = None  # `[manual_pressure]`: the operator sets the pressure

    @property
    def has_pressure_controller(self) -> bool:
        return self.manual_pressure is not None or any(
            s.role == "pressure_controller" for s in self.instruments.values()
        )

    def fields(self) -> Fields:
        return Fields(self.doc, source=self.path)

    def make_clock(self) -> Clock:
        if self.clock == "virtual":
            return VirtualClock()
        if self.clock == "scaled":
            return ScaledClock(self.time_scale)
        return WallClock()


def load_bench(path: str | Path | File) -> BenchSpec:
    """Read and check a bench file (a path, or a built-in's name: `sim`); every problem is one
    `InputError` naming the file and dotted field."""
    file = locate(path, "bench")
    return parse_bench(read_text(file, kind="bench"), str(path), folder=folder_of(file))


def parse_bench(text: str, source: str, *, recorded: bool = False, folder: Path | None = None) -> BenchSpec:
    """Parse and check a bench text. Its device references are looked for in `folder` (the bench file's
    own) first, then as `labq.resources.locate` says. `recorded=True` reads the bench stored in a run
    file: the checks that depend on this machine (device files present, the simulated world buildable)
    are skipped, so a run file can be reported on a machine other than the one that measured it."""
    doc = parse_toml(text, source)
    root = Fields(doc, source)
    root.reject_unknown(["bench", "simulation", "instruments", "duts", "manual_pressure"])
    head = root.table("bench", {})
    head.reject_unknown(["name", "description", "clock", "time_scale", "seed"])
    name = head.string("name", Path(source).stem)
    head.string("description", "")
    clock = head.string("clock", "wall", choices=CLOCKS)
    time_scale = head.number("time_scale", 1.0, positive=True, maximum=B.TIME_SCALE_MAX)
    seed = head.integer("seed", 0, minimum=-(2**63), maximum=2**63 - 1)  # stored as int64 in the run file
    simulated = root.has("simulation")
    if simulated:
        root.table("simulation")

    if not root.has("instruments") or not root.table("instruments").keys():
        raise root.error("instruments", "a bench needs at least one [instruments.NAME] table")
    instruments = {n: _instrument(n, t, seed) for n, t in root.tables("instruments")}
    in_process = [s for s in instruments.values() if s.in_process]
    if in_process and len(in_process) != len(instruments):
        odd = next(s for s in instruments.values() if not s.in_process)
        raise root.error(
            f"instruments.{odd.name}",
            "mixes in-process simulated instruments (@labq, labqsim://) with external ones on one bench",
        )
    if in_process and not simulated:
        raise root.error(
            "simulation",
            f"missing: instrument {in_process[0].name!r} is in-process "
            "(@labq / labqsim://), which needs a [simulation] world",
        )
    if clock == "virtual" and not in_process:
        raise head.error("clock", "a virtual clock needs in-process simulated instruments (@labq, labqsim://)")
    for inst in instruments.values():
        if not simulated and ((inst.faults is not None and inst.faults.any) or inst.emulator_faults):
            raise root.error(f"instruments.{inst.name}.faults", "injected faults need a [simulation] bench")
    for role in SINGLE_ROLES:
        holders = [s.name for s in instruments.values() if s.role == role]
        if len(holders) > 1:
            raise root.error(f"instruments.{holders[1]}.role", f"a bench has one {role}; {holders[0]!r} already is")

    duts = (
        {n: _dut(n, t, instruments, simulated, recorded, folder) for n, t in root.tables("duts")}
        if root.has("duts")
        else {}
    )
    manual = _manual_pressure(root, instruments) if root.has("manual_pressure") else None
    spec = BenchSpec(
        source, text, name, clock, time_scale, seed, simulated, bool(in_process), instruments, duts, doc, manual
    )
    if simulated and not recorded:
        from labq.bench.simulation import check_world

        check_world(spec)
    return spec


MANUAL_PRESSURE_KEYS = ("tolerance_fraction", "tolerance_pa", "stable_s", "poll_s", "timeout_s", "reprompt_s")


def _manual_pressure(root: Fields, instruments: dict[str, InstrumentSpec]) -> dict[str, float]:
    """`[manual_pressure]`: the operator sets the pressure by hand and the gauge confirms it."""
    t = root.table("manual_pressure")
    t.reject_unknown(list(MANUAL_PRESSURE_KEYS))
    if any(s.role == "pressure_controller" for s in instruments.values()):
        raise t.error(None, "the bench already has a pressure-controller instrument")
    if not any(s.role == "gauge" for s in instruments.values()):
        raise t.error(None, "a manual pressure controller needs a gauge on the bench to confirm the pressure")
    maxima = {"tolerance_fraction": 1.0, "tolerance_pa": B.PRESSURE_PA[1], "poll_s": B.POLL_MAX_S}
    values = {
        k: t.number(k, positive=k != "tolerance_pa", nonnegative=True, maximum=maxima.get(k, B.WAIT_MAX_S))
        for k in MANUAL_PRESSURE_KEYS
        if t.has(k)
    }
    if values.get("tolerance_fraction", 0.05) + values.get("tolerance_pa", 0.0) <= 0:
        raise t.error("tolerance_fraction", "a tolerance (fraction or pa) must be positive")
    return values


def _instrument(name: str, t: Fields, seed: int) -> InstrumentSpec:
    from labq.drivers import DRIVERS, driver_class

    driver = t.string("driver", choices=sorted(DRIVERS))
    role = t.string("role", driver_class(driver).role, choices=ROLES)
    if t.has("resource") == t.has("port"):
        raise t.error(None, "needs exactly one of resource (a VISA resource) or port (a pyserial URL)")
    resource = port = None
    if t.has("resource"):
        resource = t.string("resource")
        try:
            from pyvisa import rname

            rname.parse_resource_name(resource)
        except Exception as exc:  # pyvisa raises InvalidResourceName and a few others
            raise t.error("resource", f"not a VISA resource name: {exc}") from None
    else:
        port = t.string("port")
        scheme = port.split("://", 1)[0].lower() if "://" in port else None
        if scheme is None and not port.startswith(("/dev/", "COM", "com")):
            raise t.error("port", f"not a serial port or pyserial URL: {port!r}")
        if scheme is not None and scheme not in SERIAL_SCHEMES:
            allowed = ", ".join(f"{s}://" for s in SERIAL_SCHEMES)
            raise t.error(
                "port",
                f"pyserial URL scheme {scheme!r} is not allowed (one of: {allowed}, or a device such as /dev/ttyUSB0)",
            )
    visa_library = t.string("visa_library", "@py")
    if port is not None and t.has("visa_library"):
        raise t.error("visa_library", "only for a VISA resource, not a serial port")
    if visa_library not in VISA_LIBRARIES:
        raise t.error(
            "visa_library",
            f"must be one of {', '.join(repr(v) for v in VISA_LIBRARIES)} (a path "
            "or another backend would load code named by the bench file), not "
            f"{visa_library!r}",
        )
    for key in ("read_termination", "write_termination"):
        if t.has(key) and resource is None:
            raise t.error(key, "only for a VISA resource (a serial driver frames its own commands)")
    timeout_s = t.number("timeout_s", None, positive=True, maximum=B.LINK_TIMEOUT_MAX_S)
    baudrate = t.integer("baudrate", 9600, minimum=B.BAUD_RATE[0], maximum=B.BAUD_RATE[1])
    attempts = t.integer("retry_attempts", 3, minimum=1, maximum=B.RETRY_ATTEMPTS_MAX)
    backoff_s = t.number("retry_backoff_s", 0.05, nonnegative=True, maximum=60.0)  # a minute between retries
    limits = _limits(t.table("limits", {}))
    faults, emulator_faults = _faults(t)
    sim_options = dict(t.table("sim", {}).data)
    options = {k: v for k, v in t.data.items() if k not in LINK_KEYS}
    _check_options(t, driver, options, limits)
    return InstrumentSpec(
        name,
        driver,
        role,
        resource,
        port,
        visa_library,
        timeout_s,
        baudrate,
        _opt_str(t, "read_termination"),
        _opt_str(t, "write_termination"),
        attempts,
        backoff_s,
        options,
        limits,
        faults,
        emulator_faults,
        sim_options,
    )


def _opt_str(t: Fields, key: str) -> str | None:
    return t.string(key) if t.has(key) else None


def _limits(t: Fields) -> dict[str, Limits]:
    """`quantity_unit = [lo, hi]` ranges, and `ramp_<unit>_per_min = r` on the range in that unit."""
    ranges: dict[str, tuple[float, float]] = {}
    ramps: dict[str, float] = {}
    for key in list(t.data):
        if key.startswith("ramp_") and key.endswith("_per_min"):
            lo, hi = B.TEMPERATURE_RATE_C_PER_MIN if key == "ramp_c_per_min" else B.RATE_PER_MIN
            ramps[key] = t.number(key, minimum=lo, maximum=hi)
            continue
        pair = t.numbers(key) if isinstance(t.raw(key), list) else None
        if pair is None or len(pair) != 2:
            raise t.error(key, "must be [low, high] (or ramp_<unit>_per_min = rate)")
        if not pair[0] < pair[1]:
            raise t.error(key, f"low must be below high, not {pair}")
        lo, hi = unit_bound(key)
        if not lo <= pair[0] < pair[1] <= hi:
            raise t.error(key, f"{pair} is outside what is physically meaningful, [{lo:g}, {hi:g}]")
        ranges[key] = (pair[0], pair[1])
    rates: dict[str, float] = {}
    for key, rate in ramps.items():
        unit = key[len("ramp_") : -len("_per_min")]
        targets = [name for name in ranges if name.endswith(f"_{unit}")]
        if len(targets) != 1:
            problem = "no range" if not targets else f"several ranges ({', '.join(targets)})"
            raise t.error(key, f"{problem} in unit {unit!r} to apply it to")
        rates[targets[0]] = rate
    return {k: Limits(k, lo, hi, rates.get(k)) for k, (lo, hi) in ranges.items()}


def _faults(t: Fields) -> tuple[FaultSpec, dict[str, Any]]:
    from labq.bench.simulation import parse_instrument_faults

    return parse_instrument_faults(t.table("faults") if t.has("faults") else None)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def unit_bound(name: str) -> tuple[float, float]:
    """The physical bounds of a quantity named with its unit (`temperature_c`, `drive_v`, `ramp_step_s`)."""
    return OPTION_BOUNDS.get(name) or UNIT_BOUNDS.get(name.rsplit("_", 1)[-1], OTHER_BOUND)


def _check_options(t: Fields, driver: str, options: dict[str, Any], limits: dict[str, Limits]) -> None:
    """Reject an option the driver does not take (a misspelt key must not be silently dropped), a number
    where the driver takes one that is not a finite number within its unit's bounds, and a safe-state
    value (`safe_temperature_c`, `safe_target_pa`, given or the driver's default) outside the
    instrument's own limit in that unit: the bench's safe state must be one the bench may reach."""
    from labq.drivers import driver_class

    try:
        cls = driver_class(driver)
    except ImportError:
        return  # the driver module is not available here; `open_bench` reports it
    params = inspect.signature(cls.__init__).parameters
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return
    accepted = [n for n, p in params.items() if p.kind is p.KEYWORD_ONLY and n not in ("name", "clock", "limits")]
    for key in options:
        if key not in accepted:
            expected = ", ".join([*accepted, *LINK_KEYS]) or "none"
            raise t.error(key, f"unknown field for driver {driver} (expected one of: {expected})")
    for key in accepted:
        default = params[key].default
        value = options.get(key, default)
        if key in options and (_is_number(value) or (_is_number(default) and not isinstance(value, list))):
            lo, hi = unit_bound(key)
            value = t.number(key, minimum=lo, maximum=hi)  # a text such as "nan" where a number goes: refused
        if key.startswith("safe_") and _is_number(value):
            unit = key.rsplit("_", 1)[-1]
            matching = [lim for name, lim in limits.items() if name.rsplit("_", 1)[-1] == unit]
            for lim in matching:
                if not lim.minimum <= value <= lim.maximum:
                    given = "" if key in options else f" (the driver's default; set {key})"
                    raise t.error(
                        key,
                        f"{value:g}{given} is outside this instrument's {lim.name} limits "
                        f"[{lim.minimum:g}, {lim.maximum:g}]: its safe state must lie within",
                    )
        if key == "safe_mode" and isinstance(value, str):
            modes = getattr(inspect.getmodule(cls), "SAFE_MODES", None)
            if modes is not None and value.upper() not in modes:
                raise t.error(key, f"must be one of {', '.join(modes)}, not {value!r}")


def _dut(
    name: str, t: Fields, instruments: dict[str, InstrumentSpec], simulated: bool, recorded: bool, folder: Path | None
) -> DutSpec:
    if not simulated:
        t.reject_unknown(DUT_KEYS)  # on a simulated bench the world checks its own extra keys
    device = t.string("device", "data/devices/mcvg_2018.toml")
    device_file = None if recorded else locate(device, "device", folder=folder)
    if device_file is not None and not device_file.is_file():
        raise t.error("device", f"{not_found('device')}: {device}")
    probe = t.string("probe")
    if probe not in instruments:
        raise t.error("probe", f"no instrument named {probe!r} on this bench")
    if instruments[probe].role != "probe":
        raise t.error("probe", f"{probe!r} is a {instruments[probe].role}, not a probe")
    package = t.string("package", "open", choices=("open", "sealed"))
    sealing_pa = t.number("sealing_pressure_pa", None, positive=True, maximum=B.PRESSURE_PA[1])
    if package == "sealed" and sealing_pa is None:
        raise t.error("sealing_pressure_pa", "missing: a sealed package needs its sealing pressure")
    sealing_c = t.number("sealing_temperature_c", None, minimum=B.TEMPERATURE_C[0], maximum=B.TEMPERATURE_C[1])
    return DutSpec(name, device, probe, package, sealing_pa, sealing_c, device_file)


def probe_supports_ringdown(spec: BenchSpec, name: str) -> bool:
    """Whether the probe instrument `name` can record a ring-down (for planning, without opening it)."""
    from labq.drivers import driver_class

    return bool(getattr(driver_class(spec.instruments[name].driver), "supports_ringdown", False))

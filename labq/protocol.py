"""Sweep protocols: a TOML file that says what to measure, turned into a checked plan of points.

A protocol names DUTs (from the bench's `[duts]`), modes, setpoints (temperature and/or pressure), how
to settle, how to measure and how to react to faults. `load_protocol` validates every field (one
`InputError` naming file and dotted field), and `Protocol.plan()` expands it into numbered
`PlannedPoint`s in execution order: setpoints outermost (one chamber change serves every DUT), then DUTs,
modes, drive levels and repeats. The plan is stored in the run file, so `--resume` needs nothing else.
See `protocols/*.toml` for commented examples.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from labq import bounds as B
from labq.adaptive.spec import AdaptiveSpec, parse_adaptive
from labq.config import Fields, parse_toml, read_text
from labq.ranges import RangeError, range_from_toml
from labq.resources import File

METHODS = ("auto", "ringdown", "sweep", "bandwidth", "both")  # both: a ring-down and a sweep
PACKAGES = ("sealed", "open", "any")
ON_FAULT = ("continue", "stop")
MODES = ("step", "ramp")  # step: settle at each setpoint; ramp: measure while the chamber ramps across the range
SETTLE_STRATEGIES = ("drift", "device", "soak")  # drift: today's air hold + f0 drift check (the default)


@dataclass(frozen=True)
class Settle:
    """When conditions count as reached and stable."""

    temperature_tolerance_c: float = 0.2  # chamber within ±this of the setpoint ...
    temperature_hold_s: float = 600.0  # ... for this long (the device lags the air by minutes)
    temperature_timeout_s: float = 10800.0  # give up (point flagged) after this
    drift_ppm_per_min: float = 1.0  # resonator as its own thermometer: f0 drift allowed
    drift_checks: int = 6  # most re-measurements while f0 still drifts ...
    drift_wait_s: float = 180.0  # ... waiting this long before each
    pressure_tolerance: float = 0.05  # gauge within ±this fraction of the target ...
    pressure_hold_s: float = 60.0  # ... for this long
    pressure_timeout_s: float = 3600.0
    poll_s: float = 10.0  # how often conditions are read while waiting
    # `settle = "soak"`: once the air is within tolerance, wait this long (no hold, no drift check)
    soak_s: float = 1800.0
    # `settle = "device"` (labq.runner.device_settle): the predicted device temperature within ±this ...
    device_tolerance_c: float = 0.05
    device_hold_s: float = 60.0  # ... for this long (then the f0 drift check as with "drift")
    device_lag_s: float = 300.0  # prior of the package's thermal lag; learned online from each DUT's f0
    boost_gain: float = 2.0  # chamber set point = target + gain x (target - predicted device temperature) ...
    boost_max_c: float = 15.0  # ... at most this far from the target (and within the bench's limits)
    boost_lead_s: float = 90.0  # ... the device temperature predicted this far ahead (the air loop's lag)
    # "plan" (default): the set point plan that settles the predicted devices soonest, from the learned air
    # loop and lags, re-planned every poll; "proportional": the boost law of the three keys above
    boost: str = "plan"


@dataclass(frozen=True)
class Measure:
    """How each point is measured (times in units of the resonator's amplitude decay time τ = Q/(π f0))."""

    drive_v: tuple[float, ...] = (0.5,)
    ringdown_min_q: float = 2e4  # `auto`: ring-down from this predicted Q (below it a sweep integrates longer)
    # 2τ + 3τ: 38 s a point at Q 1e5, 4 kHz, 0.027 % RMS, σ honest (5τ + 5τ: 75 s, 0.015 %);
    # benchmarks/measurement_time.py, docs/fitting.md
    ringdown_excite_tau: float = 2.0  # the amplitude at the cut: 1 − e^(−2) = 86 % of the steady state
    ringdown_record_tau: float = 3.0  # 95 % of the decay's information on τ; the rest is noise floor
    sweep_points: int = 31
    sweep_span_linewidths: float = 6.0  # full span in linewidths Γ = f0/Q (±3Γ)
    sweep_settle_tau: float = 5.0  # wait after each step ...
    sweep_integration_s: float = 1.0  # ... and at least 15 lock-in time constants of this (noise bandwidth)
    bandwidth_points: int = 41  # the paper's 3 dB method (stepped, magnitude)
    bandwidth_span_linewidths: float = 6.0
    # Measure the DUTs of one temperature and pressure at once where each has its own probe (their waits
    # overlap); off by default: drives on neighbouring DUTs at the same time can couple on a real bench.
    parallel: bool = False


@dataclass(frozen=True)
class Search:
    """Finding the resonance at the first point of each DUT and mode."""

    span_hz: float = 100.0  # coarse search: predicted f0 ± span/2
    points: int = 401
    dwell_s: float = 0.3


@dataclass(frozen=True)
class PlannedPoint:
    index: int
    dut: str
    mode: str
    repeat: int
    temperature_c_set: float  # NaN: not set by this protocol
    pressure_pa_set: float  # NaN: not set by this protocol
    drive_v: float
    method: str

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> PlannedPoint:
        return cls(**data)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Protocol:
    name: str
    description: str
    source: str
    text: str
    duts: tuple[str, ...]
    modes: tuple[str, ...]
    package: str
    repeats: int
    method: str
    on_fault: str
    temperature_c: tuple[float, ...] | None
    pressure_pa: tuple[float, ...] | None
    settle: Settle = field(default_factory=Settle)
    measure: Measure = field(default_factory=Measure)
    search: Search = field(default_factory=Search)
    temperature_limits_c: tuple[float, float] | None = None
    pressure_limits_pa: tuple[float, float] | None = None
    mode: str = "step"  # MODES
    settle_strategy: str = "drift"  # SETTLE_STRATEGIES
    ramp_c_per_min: float = math.nan  # mode = "ramp": the chamber's ramp across the setpoints
    adaptive: AdaptiveSpec | None = None  # `[adaptive]`: the setpoints are candidates, chosen as the run goes

    def plan(self) -> list[PlannedPoint]:
        if self.adaptive is not None:
            return []  # decided point by point during the run (labq.runner.adaptive)
        temps = self.temperature_c or (math.nan,)
        pressures = self.pressure_pa or (math.nan,)
        points: list[PlannedPoint] = []
        for t in temps:
            for p in pressures:
                for dut in self.duts:
                    for mode in self.modes:
                        for drive in self.measure.drive_v:
                            for repeat in range(self.repeats):
                                points.append(PlannedPoint(len(points), dut, mode, repeat, t, p, drive, self.method))
        return points


def plan_to_json(plan: list[PlannedPoint]) -> str:
    return json.dumps([p.to_dict() for p in plan])


def plan_from_json(text: str) -> list[PlannedPoint]:
    return [PlannedPoint.from_dict(d) for d in json.loads(text)]


def _setpoints(table: Fields, name: str) -> tuple[float, ...] | None:
    if not table.has(name):
        return None
    try:
        values = range_from_toml(table.raw(name))
    except RangeError as exc:
        raise table.error(name, str(exc)) from None
    return tuple(values)


def _pair(table: Fields, name: str) -> tuple[float, float] | None:
    if not table.has(name):
        return None
    values = table.numbers(name)
    if len(values) != 2 or values[0] >= values[1]:
        raise table.error(name, "must be [low, high] with low < high")
    return values[0], values[1]


def load_protocol(path: str | Path | File) -> Protocol:
    """Read and check a protocol file (a path, or a built-in's name: `quick_demo`)."""
    return parse_protocol(read_text(path, kind="protocol"), str(path))


def parse_protocol(text: str, source: str) -> Protocol:
    """Check a protocol's text; every problem raises one `InputError` naming `source` and the field."""
    root = Fields(parse_toml(text, source), source)
    root.reject_unknown(["protocol", "setpoints", "settle", "measure", "search", "limits", "adaptive"])
    head = root.table("protocol")
    head.reject_unknown(
        ["name", "description", "duts", "modes", "package", "repeats", "method", "on_fault", *CAMPAIGN_KEYS]
    )
    duts = head.strings("duts")
    if not duts:
        raise head.error("duts", "must name at least one DUT of the bench")
    if len(set(duts)) != len(duts):
        raise head.error("duts", "names a DUT twice")
    modes = head.strings("modes", ["drive"])
    if not modes:
        raise head.error("modes", "must name at least one mode")
    repeats = head.integer("repeats", 1, minimum=1, maximum=B.REPEATS_MAX)

    sp = root.table("setpoints")
    sp.reject_unknown(["temperature_c", "pressure_pa"])
    temperature_c = _setpoints(sp, "temperature_c")
    pressure_pa = _setpoints(sp, "pressure_pa")
    if temperature_c is None and pressure_pa is None:
        raise sp.error(None, "needs temperature_c and/or pressure_pa")
    if temperature_c is not None and min(temperature_c) < B.TEMPERATURE_C[0]:
        raise sp.error("temperature_c", "below absolute zero")
    if temperature_c is not None and max(temperature_c) > B.TEMPERATURE_C[1]:
        raise sp.error("temperature_c", f"{max(temperature_c):g} °C is above {B.TEMPERATURE_C[1]:g} °C")
    if pressure_pa is not None and min(pressure_pa) <= 0:
        raise sp.error("pressure_pa", "pressures must be > 0 Pa")
    if pressure_pa is not None and max(pressure_pa) > B.PRESSURE_PA[1]:
        raise sp.error("pressure_pa", f"{max(pressure_pa):g} Pa is above {B.PRESSURE_PA[1]:g} Pa")
    package = head.string("package", "any", choices=PACKAGES)
    if package == "sealed" and pressure_pa is not None:
        raise sp.error("pressure_pa", "a sealed package's gas cannot be set: remove it or use package = 'open'")

    st = root.table("settle", {})
    st.reject_unknown(list(Settle.__dataclass_fields__))
    campaign = _campaign(head, st, sp, temperature_c, pressure_pa)
    adaptive = parse_adaptive(root.table("adaptive")) if root.has("adaptive") else None
    if adaptive is not None and campaign["mode"] == "ramp":
        raise head.error("mode", "an [adaptive] campaign chooses its setpoints one by one: it cannot be a ramp")
    wait = {"nonnegative": True, "maximum": B.WAIT_MAX_S}  # a hold or a wait: 0 up to a week
    timeout = {"positive": True, "maximum": B.WAIT_MAX_S}
    settle = Settle(
        temperature_tolerance_c=st.number(
            "temperature_tolerance_c", Settle.temperature_tolerance_c, positive=True, maximum=100.0
        ),  # ±100 °C is no settling at all
        temperature_hold_s=st.number("temperature_hold_s", Settle.temperature_hold_s, **wait),
        temperature_timeout_s=st.number("temperature_timeout_s", Settle.temperature_timeout_s, **timeout),
        drift_ppm_per_min=st.number("drift_ppm_per_min", Settle.drift_ppm_per_min, positive=True, maximum=1e6),
        drift_checks=st.integer("drift_checks", Settle.drift_checks, minimum=0, maximum=1000),
        drift_wait_s=st.number("drift_wait_s", Settle.drift_wait_s, **wait),
        pressure_tolerance=st.number("pressure_tolerance", Settle.pressure_tolerance, positive=True, maximum=1.0),
        pressure_hold_s=st.number("pressure_hold_s", Settle.pressure_hold_s, **wait),
        pressure_timeout_s=st.number("pressure_timeout_s", Settle.pressure_timeout_s, **timeout),
        poll_s=st.number("poll_s", Settle.poll_s, positive=True, maximum=B.POLL_MAX_S),
        **_device_settle(st),
    )

    ms = root.table("measure", {})
    ms.reject_unknown(list(Measure.__dataclass_fields__))
    drive = ms.raw("drive_v", 0.5)
    drive_v = tuple(ms.numbers("drive_v")) if isinstance(drive, list) else (ms.number("drive_v", 0.5),)
    if min(drive_v) <= 0 or max(drive_v) > B.DRIVE_V[1]:
        raise ms.error("drive_v", f"drive levels must be > 0 V and <= {B.DRIVE_V[1]:g} V, not {list(drive_v)}")
    tau = {"maximum": B.TAU_MAX}  # in decay times τ
    points = {"minimum": 7, "maximum": B.SWEEP_POINTS_MAX}
    measure = Measure(
        drive_v=drive_v,
        ringdown_min_q=ms.number("ringdown_min_q", Measure.ringdown_min_q, positive=True, maximum=B.Q_MAX),
        ringdown_excite_tau=ms.number("ringdown_excite_tau", Measure.ringdown_excite_tau, positive=True, **tau),
        ringdown_record_tau=ms.number("ringdown_record_tau", Measure.ringdown_record_tau, minimum=1.0, **tau),
        sweep_points=ms.integer("sweep_points", Measure.sweep_points, **points),
        sweep_span_linewidths=ms.number(
            "sweep_span_linewidths", Measure.sweep_span_linewidths, minimum=1.0, maximum=B.SPAN_LINEWIDTHS_MAX
        ),
        sweep_settle_tau=ms.number("sweep_settle_tau", Measure.sweep_settle_tau, nonnegative=True, **tau),
        sweep_integration_s=ms.number(
            "sweep_integration_s", Measure.sweep_integration_s, positive=True, maximum=B.POLL_MAX_S
        ),  # an hour's integration per step: no lock-in filter is that slow
        bandwidth_points=ms.integer("bandwidth_points", Measure.bandwidth_points, **points),
        bandwidth_span_linewidths=ms.number(
            "bandwidth_span_linewidths", Measure.bandwidth_span_linewidths, minimum=2.0, maximum=B.SPAN_LINEWIDTHS_MAX
        ),
        parallel=ms.boolean("parallel", Measure.parallel),
    )

    se = root.table("search", {})
    se.reject_unknown(list(Search.__dataclass_fields__))
    search = Search(
        span_hz=se.number("span_hz", Search.span_hz, positive=True, maximum=B.FREQUENCY_HZ[1]),
        points=se.integer("points", Search.points, minimum=11, maximum=B.SEARCH_POINTS_MAX),
        dwell_s=se.number("dwell_s", Search.dwell_s, positive=True, maximum=B.POLL_MAX_S),
    )

    lim = root.table("limits", {})
    lim.reject_unknown(["temperature_c", "pressure_pa"])
    t_lim, p_lim = _pair(lim, "temperature_c"), _pair(lim, "pressure_pa")
    for values, limits, name in ((temperature_c, t_lim, "temperature_c"), (pressure_pa, p_lim, "pressure_pa")):
        if values is not None and limits is not None:
            bad = [v for v in values if not limits[0] <= v <= limits[1]]
            if bad:
                raise sp.error(name, f"{bad[0]:g} is outside the protocol's limits [{limits[0]:g}, {limits[1]:g}]")

    n_points = len(temperature_c or (0,)) * len(pressure_pa or (0,)) * len(duts) * len(modes) * len(drive_v) * repeats
    if n_points > B.PLAN_POINTS_MAX:
        raise root.error(None, f"the plan would have {n_points} points; at most {B.PLAN_POINTS_MAX}")
    return Protocol(
        name=head.string("name"),
        description=head.string("description", ""),
        source=source,
        text=text,
        duts=tuple(duts),
        modes=tuple(modes),
        package=package,
        repeats=repeats,
        method=head.string("method", "auto", choices=METHODS),
        on_fault=head.string("on_fault", "continue", choices=ON_FAULT),
        temperature_c=temperature_c,
        pressure_pa=pressure_pa,
        settle=settle,
        measure=measure,
        search=search,
        temperature_limits_c=t_lim,
        pressure_limits_pa=p_lim,
        **campaign,
        adaptive=adaptive,
    )


CAMPAIGN_KEYS = ("mode", "settle", "ramp_c_per_min")


def _campaign(
    head: Fields, st: Fields, sp: Fields, temperature_c: tuple[float, ...] | None, pressure_pa: tuple[float, ...] | None
) -> dict[str, object]:
    """`[protocol] mode`, `settle` and `ramp_c_per_min`: how a temperature campaign moves the chamber."""
    mode = head.string("mode", "step", choices=MODES)
    strategy = head.string("settle", "drift", choices=SETTLE_STRATEGIES)
    if strategy != "drift" and temperature_c is None:
        raise head.error("settle", f"{strategy!r} settles a temperature: the protocol sets none")
    rate = math.nan
    if mode == "ramp":
        if not head.has("ramp_c_per_min"):
            raise head.error("ramp_c_per_min", "mode = 'ramp' needs a ramp rate (°C/min), e.g. 0.5")
        rate = head.number(
            "ramp_c_per_min", minimum=B.TEMPERATURE_RATE_C_PER_MIN[0], maximum=B.TEMPERATURE_RATE_C_PER_MIN[1]
        )
        if temperature_c is None or len(temperature_c) < 2:
            raise sp.error("temperature_c", "mode = 'ramp' needs at least two temperatures (the ramp's points)")
        steps = [b - a for a, b in itertools.pairwise(temperature_c)]
        if not (all(d > 0 for d in steps) or all(d < 0 for d in steps)):
            raise sp.error("temperature_c", "mode = 'ramp' needs temperatures in one direction (a ramp)")
        if pressure_pa is not None and len(pressure_pa) > 1:
            raise sp.error("pressure_pa", "mode = 'ramp' ramps the temperature at one pressure")
    elif head.has("ramp_c_per_min"):
        raise head.error("ramp_c_per_min", "is for mode = 'ramp'")
    return {"mode": mode, "settle_strategy": strategy, "ramp_c_per_min": rate}


def _device_settle(st: Fields) -> dict[str, Any]:
    """The `[settle]` keys of the soak and device-aware strategies, each against its bound."""
    wait = {"nonnegative": True, "maximum": B.WAIT_MAX_S}
    return {
        "soak_s": st.number("soak_s", Settle.soak_s, **wait),
        "device_tolerance_c": st.number("device_tolerance_c", Settle.device_tolerance_c, positive=True, maximum=100.0),
        "device_hold_s": st.number("device_hold_s", Settle.device_hold_s, **wait),
        "device_lag_s": st.number("device_lag_s", Settle.device_lag_s, minimum=1.0, maximum=B.WAIT_MAX_S),
        "boost_gain": st.number("boost_gain", Settle.boost_gain, nonnegative=True, maximum=B.BOOST_GAIN_MAX),
        "boost_max_c": st.number("boost_max_c", Settle.boost_max_c, nonnegative=True, maximum=B.BOOST_MAX_C),
        "boost_lead_s": st.number("boost_lead_s", Settle.boost_lead_s, nonnegative=True, maximum=B.WAIT_MAX_S),
        "boost": st.string("boost", Settle.boost, choices=("plan", "proportional")),
    }

"""Keysight E5061B network analyser (ENA; option 005 gain-phase port), as a `ResonanceProbe`.

The command table is data, each command declared once (E5061B programming manual, SCPI reference; the
wire facts and their sources: docs/instruments/e5061b.md); the code of its own is the measurement
sequence: sweep set-up with a manual sweep time, `:SYST:ERR?` drained after configuring, a bus-triggered
single sweep waited for with `*OPC?` (the read timeout sized from `:SENS1:SWE:TIME?`), and the corrected
complex data `:CALC1:DATA:SDAT?` plus the stimulus `:SENS1:FREQ:DATA?`, both as little-endian float64
IEEE blocks (`:FORM:DATA REAL`, `:FORM:BORD SWAP`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np
from labq.drivers.instrument import (
    Driver,
    MalformedReply,
    choose_index,
    control,
    parse_float,
    parse_int,
)
from labq.drivers.link import Link

from labq.clock import Clock
from labq.errors import InputError, InstrumentError, LimitError, ProtocolError
from labq.roles import FrequencyResponse, Ringdown

MIN_FREQUENCY_HZ, MAX_FREQUENCY_HZ = 5.0, 3e9  # E5061B-3L5
MIN_POINTS, MAX_POINTS = 2, 1601
# The source power range: not found in a source (docs/instruments/e5061b.md#what-remains-uncertain).
MIN_POWER_DBM, MAX_POWER_DBM = -45.0, 10.0
# IF bandwidth settings, 1-1.5-2-3-4-5-7 steps from 1 Hz to 30 kHz (ENA convention, recalled).
IF_BANDWIDTHS_HZ = tuple(
    float(f"{m}e{e}") for e in range(5) for m in (1, 1.5, 2, 3, 4, 5, 7) if float(f"{m}e{e}") <= 30e3
)
PARAMETERS = ("TR", "S21")  # gain-phase T/R, or the S-parameter ports
MAX_ERRORS_DRAINED = 32

_SCPI_ERROR = re.compile(r'([+-]?\d+)\s*,\s*"([^"]*)"')


def parse_scpi_error(reply: str) -> tuple[int, str]:
    """`:SYST:ERR?` → (code, message), e.g. `+0,"No error"` → (0, "No error")."""
    match = _SCPI_ERROR.fullmatch(reply.strip())
    if not match:
        raise MalformedReply("not a SCPI error entry", reply)
    return int(match.group(1)), match.group(2)


def parse_opc(reply: str) -> int:
    """`*OPC?` answers `1` when every pending operation (the sweep) is complete."""
    if parse_int(reply) != 1:
        raise MalformedReply("*OPC? must answer 1", reply)
    return 1


def parse_parameter(reply: str) -> str:
    """`:CALC1:PAR1:DEF?` → the measured parameter name (`TR`, `S21`), quotes stripped."""
    text = reply.strip().strip('"').upper()
    if not re.fullmatch(r"[A-Z][A-Z0-9]{0,5}", text):
        raise MalformedReply("not a parameter name", reply)
    return text


def volts_rms_to_dbm(amplitude_v: float, impedance_ohm: float = 50.0) -> float:
    """Power of `amplitude_v` rms into `impedance_ohm`, in dBm."""
    return 10.0 * math.log10(amplitude_v**2 / impedance_ohm / 1e-3)


def dbm_to_volts_rms(power_dbm: float, impedance_ohm: float = 50.0) -> float:
    return math.sqrt(1e-3 * 10.0 ** (power_dbm / 10.0) * impedance_ohm)


class E5061B(Driver):
    """E5061B over LAN (raw socket 5025, VXI-11), USB-TMC or GPIB: a swept frequency response."""

    role = "probe"
    model = "E5061B"
    supports_ringdown = False
    write_termination = read_termination = "\n"

    freq = (MIN_FREQUENCY_HZ, MAX_FREQUENCY_HZ)
    start_hz = control(":SENS1:FREQ:STAR?", ":SENS1:FREQ:STAR {:.6f}", parse_float, freq, limit="frequency_hz")
    stop_hz = control(":SENS1:FREQ:STOP?", ":SENS1:FREQ:STOP {:.6f}", parse_float, freq, limit="frequency_hz")
    center_hz = control(":SENS1:FREQ:CENT?", ":SENS1:FREQ:CENT {:.6f}", parse_float, freq, limit="frequency_hz")
    span_hz = control(":SENS1:FREQ:SPAN?", ":SENS1:FREQ:SPAN {:.6f}", parse_float, (0.0, MAX_FREQUENCY_HZ))
    points = control(":SENS1:SWE:POIN?", ":SENS1:SWE:POIN {:d}", parse_int, (MIN_POINTS, MAX_POINTS))
    if_bandwidth_hz = control(":SENS1:BAND?", ":SENS1:BAND {:g}", parse_float, (1.0, 30e3))
    sweep_time_s = control(":SENS1:SWE:TIME?", ":SENS1:SWE:TIME {:.6g}", parse_float, (0.0, 1e5))
    gain_phase_power_dbm = control(
        ":SOUR1:POW:GPP?", ":SOUR1:POW:GPP {:.2f}", parse_float, (MIN_POWER_DBM, MAX_POWER_DBM)
    )
    port_power_dbm = control(":SOUR1:POW?", ":SOUR1:POW {:.2f}", parse_float, (MIN_POWER_DBM, MAX_POWER_DBM))
    parameter = control(":CALC1:PAR1:DEF?", ":CALC1:PAR1:DEF {}", parse_parameter)
    del freq
    snapshot_fields = (
        "parameter",
        "start_hz",
        "stop_hz",
        "points",
        "if_bandwidth_hz",
        "sweep_time_s",
        "source_power_dbm",
    )

    def __init__(
        self,
        link: Link,
        *,
        name: str,
        clock: Clock | None = None,
        limits: Mapping[str, Any] | None = None,
        parameter: str = "TR",
        impedance_ohm: float = 50.0,
    ) -> None:
        super().__init__(link, name=name, clock=clock, limits=limits)
        if parameter not in PARAMETERS:
            raise InputError(name, f"must be one of {', '.join(PARAMETERS)}, not {parameter!r}", field="parameter")
        if not impedance_ohm > 0:
            raise InputError(name, "must be > 0", field="impedance_ohm")
        self._parameter, self.impedance_ohm = parameter, float(impedance_ohm)
        self.on_connect()

    def on_connect(self) -> None:
        idn = self.identify()
        if ",E50" not in idn:
            raise InstrumentError(self.name, f"is not an ENA network analyser: *IDN? gave {idn!r}")
        self.write(":TRIG:SOUR BUS")  # first: no free-running sweeps while we configure
        self.drain_errors("connecting")  # stale errors from before us are not ours
        for command in (":FORM:DATA REAL", ":FORM:BORD SWAP", ":CALC1:PAR:COUN 1"):
            self.write(command)
        self.parameter = self._parameter
        for command in (":CALC1:PAR1:SEL", ":SENS1:SWE:TYPE LIN", ":INIT1:CONT ON"):
            self.write(command)
        self.check_errors("configuration")

    # -- errors -----------------------------------------------------------------------------------
    def drain_errors(self, during: str) -> list[tuple[int, str]]:
        """Read `:SYST:ERR?` until `+0,"No error"`; return what was queued."""
        found: list[tuple[int, str]] = []
        for _ in range(MAX_ERRORS_DRAINED):
            code, message = self.query(":SYST:ERR?", parse_scpi_error)
            if code == 0:
                return found
            found.append((code, message))
        raise InstrumentError(self.name, f"error queue does not empty during {during}: {found[-3:]}")

    def check_errors(self, after: str) -> None:
        """Drain the error queue; any entry raises `InstrumentError` naming it."""
        found = self.drain_errors(after)
        if found:
            listed = "; ".join(f'{code},"{message}"' for code, message in found)
            raise InstrumentError(self.name, f"after {after}: {listed}")

    # -- drive -----------------------------------------------------------------------------------
    @property
    def source_power_dbm(self) -> float:
        return self.gain_phase_power_dbm if self._parameter == "TR" else self.port_power_dbm

    def _set_power_dbm(self, power_dbm: float) -> None:
        if self._parameter == "TR":
            self.gain_phase_power_dbm = power_dbm
        else:
            self.port_power_dbm = power_dbm

    def set_drive_v(self, amplitude_v: float) -> None:
        """Source amplitude, volts rms into `impedance_ohm`, sent as dBm (`:SOUR1:POW:GPP` or `:SOUR1:POW`)."""
        self.check_limit("drive_v", amplitude_v)
        if not amplitude_v > 0:
            raise LimitError(f"{self.name}: drive {amplitude_v!r} V must be > 0")
        power_dbm = volts_rms_to_dbm(amplitude_v, self.impedance_ohm)
        if not MIN_POWER_DBM <= power_dbm <= MAX_POWER_DBM:
            lo, hi = (dbm_to_volts_rms(p, self.impedance_ohm) for p in (MIN_POWER_DBM, MAX_POWER_DBM))
            raise LimitError(
                f"{self.name}: drive {amplitude_v:g} V ({power_dbm:.1f} dBm) is outside the "
                f"source's [{lo:.4g}, {hi:.4g}] V"
            )
        self._set_power_dbm(round(power_dbm, 2))

    def drive_off(self) -> None:
        """The source's minimum power (the lowest drive; the sweep keeps running)."""
        self._set_power_dbm(MIN_POWER_DBM)

    def safe_state(self) -> None:
        self.drive_off()

    # -- measurements -------------------------------------------------------------------------------
    def reading(self) -> dict[str, Any]:
        return {"center_hz": self.center_hz, "source_power_dbm": self.source_power_dbm}

    def frequency_response(
        self, start_hz: float, stop_hz: float, points: int, *, settle_s: float, integration_s: float
    ) -> FrequencyResponse:
        """One bus-triggered linear sweep; IFBW = nearest setting to 1/integration_s, and a manual sweep
        time of points x (settle_s + 1/IFBW) so a high-Q resonator is swept slowly enough."""
        if isinstance(points, bool) or not isinstance(points, int) or not MIN_POINTS <= points <= MAX_POINTS:
            raise LimitError(f"{self.name}: points must be a whole number in {MIN_POINTS}..{MAX_POINTS}")
        if not settle_s >= 0 or not integration_s > 0:
            raise LimitError(f"{self.name}: settle_s must be >= 0 and integration_s > 0")
        start_hz, stop_hz = type(self).start_hz.check(self, start_hz), type(self).stop_hz.check(self, stop_hz)
        if not stop_hz > start_hz:
            raise LimitError(f"{self.name}: stop {stop_hz:g} Hz must be above start {start_hz:g} Hz")
        ifbw_hz = IF_BANDWIDTHS_HZ[choose_index(IF_BANDWIDTHS_HZ, 1.0 / integration_s, "nearest")]
        requested_sweep_s = points * (settle_s + 1.0 / ifbw_hz)
        self.start_hz = start_hz
        self.stop_hz = stop_hz
        self.points = points
        self.if_bandwidth_hz = ifbw_hz
        self.write(":SENS1:SWE:TIME:AUTO OFF")
        self.write(type(self).sweep_time_s.command(requested_sweep_s))  # unchecked: the analyser clamps it
        self.check_errors("sweep set-up")
        sweep_s = self.sweep_time_s  # the instrument's own, after any clamping
        settings = {
            "method": "swept analyser",
            "parameter": self._parameter,
            "if_bandwidth_hz": self.if_bandwidth_hz,
            "sweep_time_s": sweep_s,
            "source_power_dbm": self.source_power_dbm,
        }
        settings["drive_v"] = dbm_to_volts_rms(settings["source_power_dbm"], self.impedance_ohm)
        start_s = self._sweep_once(sweep_s)
        data = self._block(":CALC1:DATA:SDAT?", 2 * points)
        frequency_hz = self._block(":SENS1:FREQ:DATA?", points)
        self.check_errors("the sweep")
        response = data[0::2] + 1j * data[1::2]
        time_s = start_s + (np.arange(points) + 0.5) * sweep_s / points
        return FrequencyResponse(frequency_hz, response, time_s, settings)

    def _sweep_once(self, sweep_s: float) -> float:
        """`:TRIG:SING`, wait the sweep on the clock, then `*OPC?` with a timeout sized from the sweep."""
        self.write(":TRIG:SING")
        start_s = self.clock.now()
        self.clock.sleep(sweep_s)
        wall_s = sweep_s / float(getattr(self.clock, "scale", 1.0))  # a scaled lab clock runs faster
        with self.link.longer_timeout(self.link.timeout_s + 1.5 * wall_s + 1.0):
            self.query("*OPC?", parse_opc)
        return start_s

    def _block(self, command: str, count: int) -> np.ndarray:
        """A float64 IEEE block of exactly `count` values (retried like any other reply)."""

        def exchange() -> np.ndarray:
            values = np.asarray(self.link.query_float64_block(command, big_endian=False), dtype=float)
            if values.shape != (count,) or not np.all(np.isfinite(values)):
                raise ProtocolError(
                    self.name,
                    command.encode(),
                    f"{values.size} values".encode(),
                    f"expected {count} finite float64 values",
                )
            return values

        return self.link.transact(exchange)

    def ringdown(
        self, drive_hz: float, *, excite_s: float, record_s: float, time_constant_s: float, sample_rate_hz: float
    ) -> Ringdown:
        """Not available (`supports_ringdown` is False): the runner measures Q from the sweep instead."""
        raise InstrumentError(self.name, "a network analyser cannot record a ring-down (use a lock-in)")

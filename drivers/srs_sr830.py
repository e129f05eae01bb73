"""Stanford Research SR830 lock-in amplifier (SR810: same commands), as a `ResonanceProbe`.

The command table is data, each command declared once (SR830 manual, ch. 5; the wire facts and their
sources: docs/instruments/sr830.md); the code of its own is the instrument's quirks: `OUTX` selects which
interface gets replies (a serial client sends `OUTX 0` first), `SLVL` cannot go below 4 mV (so "drive
off" is the minimum), `FREQ` keeps 5 digits (so the frequencies recorded are the ones read back), no time
constant over 30 s above 200 Hz, overloads latch in `LIAS?` (bits 0-2 raise the sensitivity), and the
data buffer (`SRAT`/`REST`/`STRT`/`PAUS`/`SPTS?`/`TRCA?`) records ring-downs, read in chunks whose size and
read timeout follow the link's throughput (9600 baud moves 960 bytes/s: 1000 points take 15.6 s).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from labq.drivers.instrument import (
    Driver,
    MalformedReply,
    choose_index,
    control,
    floats,
    indexed,
    parse_float,
    parse_floats,
    parse_int,
)
from labq.drivers.link import Link

from labq.clock import Clock
from labq.errors import InputError, InstrumentError, LimitError
from labq.roles import FrequencyResponse, Ringdown

TIME_CONSTANTS_S = tuple(float(f"{m}e{e}") for e in range(-5, 5) for m in (1, 3))  # OFLT 0..19
SENSITIVITIES_V = tuple(float(f"{m}e{e}") for e in range(-9, 1) for m in (1, 2, 5))[1:28]  # SENS 0..26
SAMPLE_RATES_HZ = tuple(0.0625 * 2**i for i in range(14))  # SRAT 0..13 (14 = external trigger)
SLOPES_DB = (6, 12, 18, 24)  # OFSL 0..3
SETTLE_TIME_CONSTANTS = {6: 5.0, 12: 7.0, 18: 9.0, 24: 10.0}  # 1 % settling of an n-pole filter, in tau
MIN_DRIVE_V, MAX_DRIVE_V = 0.004, 5.0  # SLVL: it cannot be set to 0
BUFFER_POINTS = 16383  # per channel
TRACE_CHUNK = 1000  # at most this many points per TRCA? read, so one garbled reply costs one chunk
TRCA_BYTES_PER_POINT = 15  # `-1.234567e-009,` (p. 5-16)
CHUNK_TRANSFER_S = 4.0  # a TRCA? chunk takes about this long on the wire at most (fewer points on slow links)
SERIAL_BITS_PER_BYTE = 10  # 8N1: a start bit, 8 data bits, a stop bit
GPIB_BYTES_PER_S = 5000.0  # [assumed] how fast the SR830 prints TRCA? points over GPIB (no source found)
MAX_TC_INDEX_ABOVE_200_HZ = 13  # OFLT 13 = 30 s: longer is not allowed when harmonic x f > 200 Hz (p. 5-6)
ESR_EXE, ESR_CMD = 1 << 4, 1 << 5
LIAS_OVERLOAD, LIAS_UNLOCK = 0b111, 1 << 3


def parse_status_byte(reply: str) -> int:
    """A status register value 0..255 (`*ESR?`, `LIAS?`)."""
    value = parse_int(reply)
    if not 0 <= value <= 255:
        raise MalformedReply("status byte outside 0..255", reply)
    return value


def link_bytes_per_s(link: Link) -> float:
    """What the link moves per second: a serial line's baud rate (`baudrate`, also a serial-to-LAN
    bridge's) over 10 bits per byte, else the SR830's own GPIB output rate."""
    baud = getattr(link, "baudrate", None)
    return baud / SERIAL_BITS_PER_BYTE if baud else GPIB_BYTES_PER_S


def trace_chunk_points(bytes_per_s: float) -> int:
    """Points per `TRCA?` read: what the link moves in `CHUNK_TRANSFER_S`, at most `TRACE_CHUNK`
    (9600 baud: 256 points, 4 s; GPIB: 1000)."""
    return min(TRACE_CHUNK, max(16, int(CHUNK_TRANSFER_S * bytes_per_s / TRCA_BYTES_PER_POINT)))


def time_constant_index(index: int, detection_hz: float) -> int:
    """`index`, or 30 s (OFLT 13) if it is longer and the detection frequency is above 200 Hz (p. 5-6)."""
    return min(index, MAX_TC_INDEX_ABOVE_200_HZ) if detection_hz > 200.0 else index


def ringdown_settings(
    record_s: float, time_constant_s: float, sample_rate_hz: float, detection_hz: float = 0.0
) -> tuple[int, int]:
    """(OFLT, SRAT) indices for a ring-down: the largest time constant <= the request (at most 30 s
    above 200 Hz), the smallest sample rate >= it, lowered until `record_s` fits in the 16383-point
    buffer."""
    try:
        tc_index = time_constant_index(choose_index(TIME_CONSTANTS_S, time_constant_s, "down"), detection_hz)
    except LimitError:
        tc_index = 0
    try:
        rate_index = choose_index(SAMPLE_RATES_HZ, sample_rate_hz, "up")
    except LimitError:
        rate_index = len(SAMPLE_RATES_HZ) - 1
    while rate_index > 0 and record_s * SAMPLE_RATES_HZ[rate_index] > BUFFER_POINTS:
        rate_index -= 1
    return tc_index, rate_index


class SR830(Driver):
    """SR830 on GPIB or RS-232; `interface="serial"` sends `OUTX 0` so replies come back on RS-232."""

    role = "probe"
    model = "SR830"
    supports_ringdown = True
    write_termination = "\n"  # the SR830 accepts CR or LF
    read_termination = "\r"  # RS-232 replies end with CR (GPIB: LF+EOI, the VISA resource's own)

    reference_source = indexed("FMOD?", "FMOD {:d}", ("external", "internal"), rounding="exact")
    frequency_hz = control("FREQ?", "FREQ {:.6e}", parse_float, (1e-3, 102e3), limit="frequency_hz")
    sine_amplitude_v = control("SLVL?", "SLVL {:.3f}", parse_float, (MIN_DRIVE_V, MAX_DRIVE_V), limit="drive_v")
    phase_deg = control("PHAS?", "PHAS {:.2f}", parse_float, (-360.0, 729.99))
    harmonic = control("HARM?", "HARM {:d}", parse_int, (1, 19999))
    time_constant_s = indexed("OFLT?", "OFLT {:d}", TIME_CONSTANTS_S)
    _ofsl = indexed("OFSL?", "OFSL {:d}", SLOPES_DB, rounding="exact")
    sensitivity_v = indexed("SENS?", "SENS {:d}", SENSITIVITIES_V, rounding="up")
    sample_rate_hz = indexed("SRAT?", "SRAT {:d}", SAMPLE_RATES_HZ, rounding="down")
    reserve = indexed("RMOD?", "RMOD {:d}", ("high", "normal", "low_noise"), rounding="exact")
    input_config = indexed("ISRC?", "ISRC {:d}", ("A", "A-B", "I(1M)", "I(100M)"), rounding="exact")
    xy_v = control("SNAP? 1,2", None, floats(2), doc="X and Y at one instant, volts")
    event_status = control("*ESR?", None, parse_status_byte, doc="standard event status (reading clears it)")
    lockin_status = control("LIAS?", None, parse_status_byte, doc="overloads and unlock (reading clears it)")
    snapshot_fields = (
        "reference_source",
        "frequency_hz",
        "sine_amplitude_v",
        "phase_deg",
        "harmonic",
        "time_constant_s",
        "filter_slope_db",
        "sensitivity_v",
        "reserve",
        "input_config",
    )

    def __init__(
        self,
        link: Link,
        *,
        name: str,
        clock: Clock | None = None,
        limits: Mapping[str, Any] | None = None,
        interface: str = "gpib",
        time_constant_s: float | None = None,
        filter_slope_db: int = 24,
        sensitivity_v: float | None = None,
        auto_range: bool = True,
    ) -> None:
        super().__init__(link, name=name, clock=clock, limits=limits)
        if interface not in ("gpib", "serial"):
            raise InputError(name, f"must be gpib or serial, not {interface!r}", field="interface")
        if filter_slope_db not in SLOPES_DB:
            raise InputError(name, f"must be one of 6, 12, 18, 24, not {filter_slope_db!r}", field="filter_slope_db")
        self.interface, self.auto_range = interface, bool(auto_range)
        self._slope_db, self._drive_v = int(filter_slope_db), None
        self.on_connect()
        self.reference_source = "internal"  # the SR830's sine output drives the device
        self.harmonic = 1
        self.filter_slope_db = self._slope_db
        if time_constant_s is not None:
            self.time_constant_s = time_constant_s
        if sensitivity_v is not None:
            self.sensitivity_v = sensitivity_v
        self.check_status("configuration")

    @property
    def filter_slope_db(self) -> int:
        """`OFSL`: 6, 12, 18 or 24 dB/oct (remembered, since the settling wait depends on it)."""
        return self._ofsl

    @filter_slope_db.setter
    def filter_slope_db(self, slope_db: int) -> None:
        self._ofsl = slope_db
        self._slope_db = int(slope_db)

    def on_connect(self) -> None:
        # The SR830 answers only on the interface OUTX selects (0 RS-232, 1 GPIB): manual p. 5-10,
        # docs/instruments/sr830.md#interfaces-and-framing.
        self.write("OUTX 0" if self.interface == "serial" else "OUTX 1")
        idn = self.identify()
        if ",SR8" not in idn:
            raise InstrumentError(self.name, f"is not an SR830 lock-in: *IDN? gave {idn!r}")

    def check_status(self, after: str) -> None:
        """Read (and so clear) `*ESR?`; an execution error or an illegal command raises."""
        esr = self.event_status
        problems = [
            text
            for bit, text in ((ESR_EXE, "execution error (a parameter out of range)"), (ESR_CMD, "illegal command"))
            if esr & bit
        ]
        if problems:
            raise InstrumentError(self.name, f"*ESR? = {esr} after {after}: {' and '.join(problems)}")

    # -- drive ---------------------------------------------------------------------------------------
    def set_drive_v(self, amplitude_v: float) -> None:
        """Sine output amplitude, volts rms (0.004..5 V, and inside the bench's `drive_v` limit)."""
        self.sine_amplitude_v = amplitude_v
        self._drive_v = float(amplitude_v)

    def drive_off(self) -> None:
        """The minimum drive, 4 mV rms: the SR830's sine output cannot be switched off (whatever the bench's
        `drive_v` limit: the minimum is always safe)."""
        self.write(type(self).sine_amplitude_v.command(MIN_DRIVE_V))

    def safe_state(self) -> None:
        self.drive_off()

    # -- measurements -----------------------------------------------------------------------------
    def reading(self) -> dict[str, Any]:
        x_v, y_v = self.xy_v
        return {"x_v": x_v, "y_v": y_v, "frequency_hz": self.frequency_hz}

    def _settle_s(self, time_constant_s: float) -> float:
        return SETTLE_TIME_CONSTANTS[self._slope_db] * time_constant_s

    def _autorange(self, sens_index: int, wait_s: float) -> tuple[int, int]:
        """Raise `SENS` while `LIAS?` reports an overload (bits 0-2); return (index, last status)."""
        status = self.lockin_status
        while self.auto_range and status & LIAS_OVERLOAD and sens_index < len(SENSITIVITIES_V) - 1:
            sens_index += 1
            self.sensitivity_v = SENSITIVITIES_V[sens_index]
            self.clock.sleep(wait_s)
            status = self.lockin_status
        return sens_index, status

    def _check_frequency(self, frequency_hz: float) -> float:
        return type(self).frequency_hz.check(self, frequency_hz)

    def _tune(self, frequency_hz: float) -> float:
        """Set the reference and return the frequency the SR830 holds: it keeps 5 digits (p. 5-4)."""
        self.frequency_hz = frequency_hz
        return self.frequency_hz

    def frequency_response(
        self, start_hz: float, stop_hz: float, points: int, *, settle_s: float, integration_s: float
    ) -> FrequencyResponse:
        """A stepped sweep: `FREQ f` (and `FREQ?`: the points are the frequencies the SR830 holds), wait
        max(settle_s, settling of the filter), `LIAS?`, `SNAP? 1,2`."""
        if isinstance(points, bool) or not isinstance(points, int) or points < 1:
            raise LimitError(f"{self.name}: points must be a whole number >= 1, not {points!r}")
        if not settle_s >= 0 or not integration_s > 0:
            raise LimitError(f"{self.name}: settle_s must be >= 0 and integration_s > 0")
        self._check_frequency(start_hz)
        self._check_frequency(stop_hz)
        tc_index = choose_index(TIME_CONSTANTS_S, integration_s, "nearest")
        time_constant_s = TIME_CONSTANTS_S[time_constant_index(tc_index, max(start_hz, stop_hz))]
        self.time_constant_s = time_constant_s
        self.check_status("sweep set-up")
        sens_index = SENSITIVITIES_V.index(self.sensitivity_v)
        filter_wait_s = self._settle_s(time_constant_s)
        wait_s = max(float(settle_s), filter_wait_s)
        frequency_hz = np.linspace(start_hz, stop_hz, points)
        response = np.empty(points, dtype=complex)
        time_s = np.empty(points)
        overloaded, unlocked, ranged = [], [], 0
        for i, f in enumerate(frequency_hz):
            frequency_hz[i] = self._tune(float(f))
            self.clock.sleep(wait_s)
            new_index, status = self._autorange(sens_index, filter_wait_s)
            ranged += new_index - sens_index
            sens_index = new_index
            if status & LIAS_OVERLOAD:
                overloaded.append(i)
            if status & LIAS_UNLOCK:
                unlocked.append(i)
            x_v, y_v = self.xy_v
            response[i], time_s[i] = complex(x_v, y_v), self.clock.now()
        settings = {
            "method": "stepped lock-in",
            "time_constant_s": time_constant_s,
            "filter_slope_db": self._slope_db,
            "wait_s": wait_s,
            "sensitivity_v": SENSITIVITIES_V[sens_index],
            "sensitivity_steps_up": ranged,
            "overloaded_points": overloaded,
            "unlocked_points": unlocked,
            "drive_v": self.sine_amplitude_v,
        }
        return FrequencyResponse(frequency_hz, response, time_s, settings)

    def ringdown(
        self, drive_hz: float, *, excite_s: float, record_s: float, time_constant_s: float, sample_rate_hz: float
    ) -> Ringdown:
        """Drive at `drive_hz`, buffer X and Y, cut the drive to 4 mV at t = 0, read the buffer back.

        The time constant is the largest setting <= the request, the sample rate the smallest >= it
        (lowered until `record_s` fits in 16383 points); both are recorded in `settings`. The drive (and
        demodulation) frequency is the one the SR830 holds, read back after setting it.
        """
        self._check_frequency(drive_hz)
        if not excite_s >= 0 or not record_s > 0 or not time_constant_s > 0 or not sample_rate_hz > 0:
            raise LimitError(f"{self.name}: ring-down times and rates must be positive")
        tc_index, rate_index = ringdown_settings(record_s, time_constant_s, sample_rate_hz, drive_hz)
        tc, rate_hz = TIME_CONSTANTS_S[tc_index], SAMPLE_RATES_HZ[rate_index]
        drive_v = self._drive_v if self._drive_v is not None else self.sine_amplitude_v
        held_hz = self._tune(drive_hz)
        self.time_constant_s = tc
        for channel in (1, 2):
            self.write(f"DDEF {channel},0,0")  # the buffers record X and Y
        self.sample_rate_hz = rate_hz
        self.write("SEND 0")  # one shot: stop when the buffer is full
        self.write(type(self).sine_amplitude_v.command(drive_v))  # as set_drive_v set it, or as it was
        self.check_status("ring-down set-up")
        self.clock.sleep(excite_s)
        sens_index, _ = self._autorange(SENSITIVITIES_V.index(self.sensitivity_v), self._settle_s(tc))
        self.write("REST")
        strt_s = self.clock.now()
        self.write("STRT")
        start_s = self.clock.now()
        self.drive_off()
        cut_s = self.clock.now()
        # The lock-in's own count once it has cut the drive (commands run in order): every sample from
        # this one on is surely after the cut, whatever the client's clock says (docs/measurement.md#timing).
        points_at_cut = self.query("SPTS?", parse_int)
        self.clock.sleep(record_s + (cut_s - start_s))
        paus_s = self.clock.now()
        self.write("PAUS")
        paused_s = self.clock.now()
        n = self.query("SPTS?", parse_int)
        if not 0 < n <= BUFFER_POINTS:
            raise InstrumentError(self.name, f"the buffer holds {n} points after a {record_s:g} s record")
        sample_s = start_s + np.arange(n) / rate_hz
        after = sample_s >= cut_s
        # The lock-in's count ahead of the client's timeline by more than the one sample an exchange may
        # take (a client too slow for a scaled lab clock, a lagging link): t = 0 at the lock-in's count
        # instead, so no sample of the record is still driven, and the lag kept for the timing check.
        lag_points = max(0, points_at_cut - int(n - after.sum()))
        if lag_points > 1:
            after = np.arange(n) >= points_at_cut
            sample_s = cut_s + (np.arange(n) - points_at_cut) / rate_hz
        if not after.any():
            raise InstrumentError(
                self.name,
                f"the buffer ({n} points) was full before the drive was cut: the client is too slow for the lab clock",
            )
        # The buffer's length against the client's own elapsed time from STRT to PAUS (one sample either way).
        full = n >= BUFFER_POINTS
        low_s, high_s = paus_s - start_s - 1.0 / rate_hz, paused_s - strt_s + 1.0 / rate_hz
        count_error_s = 0.0 if full else max(low_s - n / rate_hz, n / rate_hz - high_s, 0.0)
        x_v, y_v = self._trace(1, n), self._trace(2, n)
        settings = {
            "time_constant_s": tc,
            "filter_slope_db": self._slope_db,
            "sample_rate_hz": rate_hz,
            "buffer_points": n,
            "points_before_cut": int(n - after.sum()),
            "drive_v": drive_v,
            "residual_drive_v": MIN_DRIVE_V,
            "sensitivity_v": SENSITIVITIES_V[sens_index],
            "excite_s": excite_s,
            "record_s": record_s,
            "requested_drive_hz": float(drive_hz),
            "points_at_cut": points_at_cut,
            "cut_lag_s": lag_points / rate_hz,
            "buffer_count_error_s": count_error_s,
        }
        return Ringdown(
            time_s=sample_s[after] - cut_s,
            envelope=(x_v + 1j * y_v)[after],
            demod_hz=held_hz,
            time_constant_s=tc,
            filter_order=self._slope_db // 6,
            drive_off_time_s=cut_s,
            settings=settings,
        )

    def _trace(self, channel: int, n: int) -> np.ndarray:
        """Buffer channel `channel` (1 or 2), `n` points, read in chunks with `TRCA? i,j,k`: as many points
        as the link moves in `CHUNK_TRANSFER_S`, each read given its wire time twice over on top of the
        link's own timeout."""
        bytes_per_s = link_bytes_per_s(self.link)
        chunk = trace_chunk_points(bytes_per_s)
        out: list[float] = []
        for first in range(0, n, chunk):
            k = min(chunk, n - first)
            command = f"TRCA? {channel},{first},{k}"
            wire_s = (len(command) + 1 + k * TRCA_BYTES_PER_POINT + 1) / bytes_per_s
            with self.link.longer_timeout(self.link.timeout_s + 2.0 * wire_s):
                out += self.query(command, lambda reply, k=k: parse_floats(reply, k, trailing_comma=True))
        return np.asarray(out)

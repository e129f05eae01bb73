"""Keysight E5061B ENA with the gain-phase port (T/R) and S21, over SCPI (E5061B programming manual).

The command table of the instrument: SCPI framing, headers and the error queue come from `scpi.py`, the
sweep on the clock from `e5061b_sweep.py`, trace formats and data blocks from `e5061b_traces.py`.
Commands end with LF (a CR before it is white space); out-of-range numbers are clamped to the nearest
limit (ENA convention), and `MIN`/`MAX`/`DEF` stand for the limits and the preset value. A triggered
sweep (`:TRIG:SING`) is the pending operation that `*OPC?` and `*WAI` wait for; a data query mid-sweep
returns the partly updated trace. Wire facts: docs/instruments/e5061b.md.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from typing import Any

import numpy as np
from labq.sim_instruments.emulators.base import Refused
from labq.sim_instruments.emulators.e5061b_sweep import Channel, SweepEngine
from labq.sim_instruments.emulators.e5061b_traces import FORMATS, encode, formatted, interleaved, nr3
from labq.sim_instruments.emulators.scpi import (
    Bounds,
    Handler,
    ScpiEmulator,
    Unit,
    boolean,
    keyword,
    limit_word,
    mnemonics,
    nr1,
    number,
)

MAX_POINTS = 1601
MIN_FREQUENCY_HZ, MAX_FREQUENCY_HZ = 5.0, 3e9
IFBW_STEPS_HZ = sorted({round(m * 10**e, 6) for e in range(0, 5) for m in (1, 1.5, 2, 3, 4, 5, 7)} | {30000.0})
IFBW_STEPS_HZ = [b for b in IFBW_STEPS_HZ if b <= 30000.0]
MIN_POWER_DBM, MAX_POWER_DBM = -45.0, 10.0
MAX_SWEEP_S = 1e5
# The S-parameters, the receivers A, B, R1 (absolute), and the gain-phase port's T, R, T/R (option 005).
PARAMETERS = ("S11", "S21", "S12", "S22", "A", "B", "R1", "T", "R", "TR")
# `:DISPlay:SPLit` and `:DISPlay:WINDow#:SPLit` layouts (the ENA's allocation codes, as PyMeasure lists them).
LAYOUTS = (
    "D1",
    "D12",
    "D1_2",
    "D112",
    "D1_1_2",
    "D123",
    "D1_2_3",
    "D12_33",
    "D11_23",
    "D13_23",
    "D12_13",
    "D1234",
    "D1_2_3_4",
    "D12_34",
)
FREQUENCY_UNITS = {"GHZ": 1e9, "MHZ": 1e6, "KHZ": 1e3, "HZ": 1.0}
SWEEP_TYPES = mnemonics("LINear", "LOGarithmic")  # segment, power and bias sweeps are not emulated
TRIGGER_SOURCES = mnemonics("INTernal", "EXTernal", "MANual", "BUS")
DATA_FORMATS = {"ASC": "ASC", "ASCII": "ASC", "REAL": "REAL", "REAL64": "REAL", "REAL32": "REAL32"}
BYTE_ORDERS = mnemonics("NORMal", "SWAPped")


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


class E5061BEmulator(ScpiEmulator):
    """An E5061B whose gain-phase port (and port 1 → port 2) is wired to this instrument's DUT."""

    model = "E5061B"
    line_terminators = b"\n"
    error_queue_size = 100
    signed_error_codes = True

    def __init__(self, lab: Any, name: str, **options: Any) -> None:
        super().__init__(lab, name, **options)
        serial = options.get("serial_number", f"MY{10000000 + zlib.crc32(name.encode()) % 90000000}")
        self.idn = f"Keysight Technologies,E5061B,{serial},A.03.10"
        probe = lab.probe(name)
        probe.configure(stages=0, integrator=True)
        self.byte_order = "NORM"
        self.data_format = "ASC"
        self.layouts: dict[int, str] = {}  # 0: the channel windows (`:DISP:SPL`), i: window i's traces
        rng = np.random.default_rng(zlib.crc32(f"{lab.seed}:{name}:e5061b".encode()))
        self.sweeps = SweepEngine(lab, probe, rng)

    def begin_message(self) -> None:
        self.sweeps.wake()

    def operations_done_at(self) -> float:
        """A triggered sweep (or average) is the overlapped operation `*OPC?` and `*WAI` wait for."""
        return self.sweeps.single_end_s

    # -- the command table ---------------------------------------------------------------------------
    def commands(self) -> list[tuple[str, Handler]]:
        return [
            *self.common_commands(),
            *self.status_commands(),
            *self.synchronisation_commands(),
            ("*RST", self._preset),
            ("SYSTem:PRESet", self._preset),
            ("*TRG", self._bus_trigger),
            ("SENSe#:FREQuency:STARt[?]", self._frequency("start")),
            ("SENSe#:FREQuency:STOP[?]", self._frequency("stop")),
            ("SENSe#:FREQuency:CENTer[?]", self._frequency("center")),
            ("SENSe#:FREQuency:SPAN[?]", self._frequency("span")),
            ("SENSe#:FREQuency:DATA?", lambda u: self._encode(self._channel(u).frequencies_hz())),
            ("SENSe#:SWEep:POINts[?]", self._setting("points", _whole(Bounds(2, MAX_POINTS, 201)))),
            ("SENSe#:SWEep:TYPE[?]", self._setting("sweep_type", lambda a: keyword(a, SWEEP_TYPES))),
            ("SENSe#:SWEep:TIME:AUTO[?]", self._setting("sweep_time_auto", boolean, nr1)),
            ("SENSe#:SWEep:TIME[?]", self._sweep_time),
            ("SENSe#:BANDwidth[:RESolution][?]", self._setting("ifbw_hz", _ifbw_step, nr3)),
            ("SENSe#:BWIDth[:RESolution][?]", self._setting("ifbw_hz", _ifbw_step, nr3)),
            ("SENSe#:AVERage[:STATe][?]", self._setting("average", boolean, nr1, restarts_average=True)),
            ("SENSe#:AVERage:COUNt[?]", self._setting("average_count", _whole(Bounds(1, 999, 16)), restarts=False)),
            ("SENSe#:AVERage:CLEar", lambda u: self.sweeps.restart_average()),
            ("SOURce#:POWer:GPPort[:LEVel][:IMMediate][:AMPLitude][?]", self._setting("gpp_dbm", *POWER)),
            ("SOURce#:POWer[:LEVel][:IMMediate][:AMPLitude][?]", self._setting("power_dbm", *POWER)),
            ("SOURce#:POWer:ATTenuation[:DATA][?]", self._attenuation),
            ("OUTPut[:STATe][?]", self._output),
            ("CALCulate#:PARameter:COUNt[?]", self._trace_count),
            ("CALCulate#:PARameter#:DEFine[?]", self._parameter),
            ("CALCulate#:PARameter#:SELect", self._select_trace),
            ("CALCulate#[:SELected]:FORMat[?]", self._format),
            ("CALCulate#:TRACe#:FORMat[?]", self._format),
            ("CALCulate#[:SELected]:DATA:FDATa?", self._formatted_data),
            ("CALCulate#:TRACe#:DATA:FDATa?", self._formatted_data),
            ("CALCulate#[:SELected]:DATA:SDATa?", self._corrected_data),
            ("CALCulate#:TRACe#:DATA:SDATa?", self._corrected_data),
            ("CALCulate#[:SELected]:MARKer#[:STATe][?]", self._marker_state),
            ("CALCulate#[:SELected]:MARKer#:X[?]", self._marker_x),
            ("CALCulate#[:SELected]:MARKer#:Y?", self._marker_y),
            ("INITiate#:CONTinuous[?]", self._continuous),
            ("INITiate#[:IMMediate]", self._arm),
            ("ABORt", lambda u: self.sweeps.abort()),
            ("TRIGger[:SEQuence]:SOURce[?]", self._trigger_source),
            ("TRIGger[:SEQuence]:SINGle", lambda u: self.sweeps.trigger_single()),
            ("TRIGger[:SEQuence][:IMMediate]", lambda u: self.sweeps.trigger_single()),
            ("TRIGger[:SEQuence]:AVERage[?]", self._trigger_average),
            ("FORMat:DATA[?]", self._data_format),
            ("FORMat:BORDer[?]", self._byte_order),
            # The display: accepted as the instrument does, with nothing to show.
            ("DISPlay:WINDow#:TRACe#:Y[:SCALe]:AUTO", lambda u: None),
            ("DISPlay:SPLit[?]", self._layout),
            ("DISPlay:WINDow#:SPLit[?]", self._layout),
            ("DISPlay:WINDow#:ACTivate", lambda u: None),
            ("DISPlay:ENABle[?]", lambda u: "1" if u.query else None),
            ("DISPlay:UPDate[:IMMediate]", lambda u: None),
        ]

    # -- helpers of the handlers ---------------------------------------------------------------------
    def _channel(self, unit: Unit) -> Channel:
        i = unit.suffixes[0] if unit.suffixes else 1
        if not 1 <= i <= 4:
            raise Refused(-113)
        return self.sweeps.channels[i]

    def _trace(self, unit: Unit) -> tuple[Channel, int]:
        ch = self._channel(unit)
        tr = unit.suffixes[1] if len(unit.suffixes) > 1 else ch.active_trace
        if not 1 <= tr <= 4:
            raise Refused(-113)
        return ch, tr

    def _setting(
        self,
        attr: str,
        parse: Callable[[str], Any],
        show: Callable[[Any], str] = str,
        *,
        restarts: bool = True,
        restarts_average: bool = False,
    ) -> Handler:
        """A channel setting: the query shows it; the command parses and stores it, then (a stimulus
        setting) restarts the sweep in progress, and (`:SENS:AVER`) the average."""

        def handler(unit: Unit) -> str | None:
            ch = self._channel(unit)
            if unit.query:
                return show(parse(unit.argument) if limit_word(unit.argument) else getattr(ch, attr))
            setattr(ch, attr, parse(unit.argument))
            if restarts_average:
                self.sweeps.restart_average()
            if restarts:
                self.sweeps.settings_changed()
            return None

        return handler

    def _encode(self, values: np.ndarray) -> str | bytes:
        return encode(values, self.data_format, self.byte_order)

    # -- handlers --------------------------------------------------------------------------------------
    def _preset(self, unit: Unit) -> None:
        self.sweeps.preset()  # the byte order survives a preset; the data format goes back to ASCII
        self.data_format = "ASC"
        self.sweeps.rf_on = True
        self.lab.advance_to(self.lab.t)

    def _bus_trigger(self, unit: Unit) -> None:
        """*TRG: a bus trigger, ignored unless the trigger source is BUS."""
        if self.sweeps.trigger_source != "BUS":
            raise Refused(-211)
        self.sweeps.trigger_single()

    def _frequency(self, which: str) -> Handler:
        lo, hi = MIN_FREQUENCY_HZ, MAX_FREQUENCY_HZ
        preset = Channel()
        bounds = {
            "start": Bounds(lo, hi, preset.start_hz),
            "stop": Bounds(lo, hi, preset.stop_hz),
            "center": Bounds(lo, hi, (preset.start_hz + preset.stop_hz) / 2),
            "span": Bounds(0.0, hi - lo, preset.stop_hz - preset.start_hz),
        }[which]

        def handler(unit: Unit) -> str | None:
            ch = self._channel(unit)
            if unit.query:
                if limit_word(unit.argument):
                    return nr3(number(unit.argument, bounds=bounds))
                centre, span = (ch.start_hz + ch.stop_hz) / 2, ch.stop_hz - ch.start_hz
                return nr3({"start": ch.start_hz, "stop": ch.stop_hz, "center": centre, "span": span}[which])
            value = number(unit.argument, FREQUENCY_UNITS, bounds)
            if which == "start":
                ch.start_hz = _clamp(value, lo, hi)
                ch.stop_hz = max(ch.stop_hz, ch.start_hz)
            elif which == "stop":
                ch.stop_hz = _clamp(value, lo, hi)
                ch.start_hz = min(ch.start_hz, ch.stop_hz)
            elif which == "center":
                half = min((ch.stop_hz - ch.start_hz) / 2, value - lo, hi - value)
                value = _clamp(value, lo, hi)
                ch.start_hz, ch.stop_hz = value - max(half, 0.0), value + max(half, 0.0)
            else:
                centre = (ch.start_hz + ch.stop_hz) / 2
                half = min(_clamp(value, 0.0, hi - lo) / 2, centre - lo, hi - centre)
                ch.start_hz, ch.stop_hz = centre - half, centre + half
            self.sweeps.settings_changed()
            return None

        return handler

    def _sweep_time(self, unit: Unit) -> str | None:
        ch = self._channel(unit)
        bounds = Bounds(ch.minimum_sweep_s(), MAX_SWEEP_S)
        if unit.query:
            return nr3(number(unit.argument, bounds=bounds) if limit_word(unit.argument) else ch.actual_sweep_s())
        ch.sweep_time_s = _clamp(number(unit.argument, {"MS": 1e-3, "S": 1.0}, bounds), 0.0, MAX_SWEEP_S)
        ch.sweep_time_auto = False
        self.sweeps.settings_changed()
        return None

    def _output(self, unit: Unit) -> str | None:
        if unit.query:
            return nr1(self.sweeps.rf_on)
        self.sweeps.set_rf(boolean(unit.argument))
        return None

    def _trace_count(self, unit: Unit) -> str | None:
        ch = self._channel(unit)
        if unit.query:
            return str(ch.trace_count)
        ch.trace_count = _whole(Bounds(1, 4, 1))(unit.argument)
        ch.active_trace = min(ch.active_trace, ch.trace_count)
        return None

    def _parameter(self, unit: Unit) -> str | None:
        ch, tr = self._trace(unit)
        if unit.query:
            return ch.parameters[tr - 1]
        word = unit.argument.strip().strip('"').replace("/", "")
        ch.parameters[tr - 1] = keyword(word, {p: p for p in PARAMETERS})
        self.sweeps.settings_changed()
        return None

    def _select_trace(self, unit: Unit) -> None:
        ch, tr = self._trace(unit)
        ch.active_trace = min(tr, ch.trace_count)

    def _format(self, unit: Unit) -> str | None:
        ch, tr = self._trace(unit)
        if unit.query:
            return ch.formats[tr - 1]
        ch.formats[tr - 1] = keyword(unit.argument, {f: f for f in FORMATS})
        return None

    def _formatted_data(self, unit: Unit) -> str | bytes:
        ch, tr = self._trace(unit)
        return self._encode(self._formatted(ch, tr))

    def _formatted(self, ch: Channel, tr: int) -> np.ndarray:
        return formatted(self.sweeps.corrected(ch), ch.formats[tr - 1], ch.frequencies_hz())

    def _corrected_data(self, unit: Unit) -> str | bytes:
        return self._encode(interleaved(self.sweeps.corrected(self._channel(unit))))

    def _marker(self, unit: Unit) -> tuple[Channel, int]:
        return self._channel(unit), unit.suffixes[1] if len(unit.suffixes) > 1 else 1

    def _marker_state(self, unit: Unit) -> str | None:
        ch, mk = self._marker(unit)
        if unit.query:
            return nr1(mk in ch.markers)
        if boolean(unit.argument):
            ch.markers.setdefault(mk, (ch.start_hz + ch.stop_hz) / 2)
        else:
            ch.markers.pop(mk, None)
        return None

    def _marker_x(self, unit: Unit) -> str | None:
        ch, mk = self._marker(unit)
        if unit.query:
            return nr3(ch.markers.get(mk, ch.start_hz))
        bounds = Bounds(ch.start_hz, ch.stop_hz)
        ch.markers[mk] = _clamp(number(unit.argument, FREQUENCY_UNITS, bounds), ch.start_hz, ch.stop_hz)
        return None

    def _marker_y(self, unit: Unit) -> str:
        ch, mk = self._marker(unit)
        i = int(np.argmin(np.abs(ch.frequencies_hz() - ch.markers.get(mk, ch.start_hz))))
        data = self._formatted(ch, ch.active_trace)
        return f"{nr3(data[2 * i])},{nr3(data[2 * i + 1])}"

    def _arm(self, unit: Unit) -> None:
        self._channel(unit)
        self.sweeps.arm()

    def _continuous(self, unit: Unit) -> str | None:
        ch = self._channel(unit)
        if unit.query:
            return nr1(ch.continuous)
        ch.continuous = boolean(unit.argument)
        self.sweeps.rearm()
        return None

    def _trigger_source(self, unit: Unit) -> str | None:
        if unit.query:
            return self.sweeps.trigger_source
        self.sweeps.set_trigger_source(keyword(unit.argument, TRIGGER_SOURCES))
        return None

    def _trigger_average(self, unit: Unit) -> str | None:
        if unit.query:
            return nr1(self.sweeps.trigger_average)
        self.sweeps.trigger_average = boolean(unit.argument)
        return None

    def _data_format(self, unit: Unit) -> str | None:
        if unit.query:
            return self.data_format
        self.data_format = keyword(unit.argument, DATA_FORMATS)
        return None

    def _attenuation(self, unit: Unit) -> str | None:
        """`:SOUR:POW:ATT`: kept for compatibility and does nothing on the E5061B; 0 to 40 dB accepted
        (clamped, as other numbers), and the query answers 0 (E5061B help, `:SOURce:POWer:ATTenuation`)."""
        self._channel(unit)
        if not unit.query:
            number(unit.argument, {"DB": 1.0}, Bounds(0.0, 40.0, 0.0))
        return nr3(0.0) if unit.query else None

    def _layout(self, unit: Unit) -> str | None:
        """The display layout of the channel windows (`:DISP:SPL`) or of one window's traces: kept and read
        back; nothing is drawn."""
        key = unit.suffixes[0] if unit.suffixes else 0
        if key:
            self._channel(unit)  # windows 1 to 4, one per channel
        if unit.query:
            return self.layouts.get(key, "D1")
        self.layouts[key] = keyword(unit.argument, {code: code for code in LAYOUTS})
        return None

    def _byte_order(self, unit: Unit) -> str | None:
        if unit.query:
            return self.byte_order
        self.byte_order = keyword(unit.argument, BYTE_ORDERS)
        return None


def _ifbw_step(argument: str) -> float:
    """The IF bandwidth setting nearest (in ratio) to the request: 1, 1.5, 2, 3, 4, 5, 7 per decade."""
    value = number(argument, {"KHZ": 1e3, "HZ": 1.0}, Bounds(IFBW_STEPS_HZ[0], IFBW_STEPS_HZ[-1], 10e3))
    return min(IFBW_STEPS_HZ, key=lambda b: abs(math.log(b / max(value, 1e-3))))


def _power_dbm(argument: str) -> float:
    return _clamp(
        number(argument, {"DBM": 1.0}, Bounds(MIN_POWER_DBM, MAX_POWER_DBM, 0.0)), MIN_POWER_DBM, MAX_POWER_DBM
    )


POWER = (_power_dbm, nr3)  # a source level: parsed in dBm and clamped, shown as NR3


def _whole(bounds: Bounds) -> Callable[[str], int]:
    """A whole-number setting, rounded and clamped to its bounds."""
    return lambda argument: int(_clamp(round(number(argument, bounds=bounds)), bounds.low, bounds.high))

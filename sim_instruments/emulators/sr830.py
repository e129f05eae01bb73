"""SRS SR830 DSP lock-in amplifier, byte for byte (SR830 manual, ch. 5 "Remote programming"; the wire facts
and their sources: docs/instruments/sr830.md).

The reference (internal `FREQ`, rounded as the SR830 rounds it, or with `FMOD 0` the frequency on REF IN,
the option `external_reference_hz`; nothing there: unlocked) drives the DUT from the sine output (`SLVL`
V rms); the demodulated
input passes the n-stage RC filter (`OFLT`, `OFSL`) of the world's probe path, so X, Y, R, θ and `SNAP?`
are read at the clock's now; the data buffer (`sr830_buffer.py`) is filled at its exact sample instants,
and the status registers are those of `sr830_status.py`.

Parser: 4-letter mnemonics, case-insensitive, several per line with `;`, whitespace ignored anywhere,
`?` before or after a space, a trailing `;`, float values for indices truncated (`SRAT4.000000`). An
unknown or malformed command sets ESR bit 5 (CMD) and sends nothing; an out-of-range value sets ESR bit 4
(EXE) and changes nothing. Replies end with LF (GPIB/LAN, default) or CR (`reply_terminator="\\r"`, RS-232),
each reply of a line on its own (the SR830 is not an IEEE 488.2 compound-query instrument); replies go to
the interface `OUTX` selects (p. 5-10), so an RS-232 emulator (`interface="rs232"`) answers only after
`OUTX 0`. With `FAST 1` or `2` on GPIB every buffered sample is also sent at once as X and Y, two
little-endian int16 of ±30000 = full scale (p. 5-18); `STRD` starts the scan 0.5 s after the command.
"""

from __future__ import annotations

import cmath
import math
import struct
import zlib
from collections.abc import Callable
from typing import Any

from labq.sim_instruments.emulators.base import LineEmulator, Refused
from labq.sim_instruments.emulators.sr830_buffer import DataBuffer, encode_trace
from labq.sim_instruments.emulators.sr830_status import (
    ESR_INP,
    LIAS_INPUT,
    LIAS_OUTPUT,
    LIAS_RANGE,
    LIAS_TRIG,
    LIAS_UNLOCK,
    StatusRegisters,
)
from labq.sim_instruments.emulators.sr830_syntax import (
    ESR_CMD,
    ESR_EXE,
    bounded,
    count,
    format_frequency,
    format_value,
    real,
    round_frequency,
    whole,
)

SENSITIVITIES_V = [m * 10.0**e for e in range(-9, 1) for m in (1, 2, 5)][1:28]  # 2 nV ... 1 V (27 values)
TIME_CONSTANTS_S = [m * 10.0**e for e in range(-5, 5) for m in (1, 3)]  # 10 µs ... 30 ks (20 values)
MIN_SLVL_V, MAX_SLVL_V = 0.004, 5.000
MAX_FREQUENCY_HZ = 102000.0
MAX_TC_ABOVE_200_HZ = 13  # OFLT 13 = 30 s: longer time constants are not allowed above 200 Hz (p. 5-6)
STRD_DELAY_S = 0.5  # STRD starts the scan after 0.5 s (p. 5-18)
FAST_FULL_SCALE = 30000  # FAST stream: ±30000 = ± full scale (p. 5-18)

_DEFAULTS: dict[str, Any] = {
    "fmod": 1, "freq": 1000.0, "phas": 0.0, "harm": 1, "rslp": 0, "slvl": 1.0,
    "isrc": 0, "ignd": 0, "icpl": 0, "ilin": 0, "sens": 26, "rmod": 1, "oflt": 8, "ofsl": 1, "sync": 0,
    "srat": 4, "send": 1, "tstr": 0, "fast": 0,
}  # fmt: skip
# Index settings: mnemonic, lowest and highest index (manual, ch. 5 command lists).
INDEX_SETTINGS = [
    ("FMOD", 0, 1), ("HARM", 1, 19999), ("RSLP", 0, 2), ("ISRC", 0, 3), ("IGND", 0, 1), ("ICPL", 0, 1),
    ("ILIN", 0, 3), ("SENS", 0, 26), ("RMOD", 0, 2), ("OFLT", 0, 19), ("OFSL", 0, 3), ("SYNC", 0, 1),
    ("SRAT", 0, 14), ("SEND", 0, 1), ("TSTR", 0, 1), ("FAST", 0, 2),
]  # fmt: skip

Setter = Callable[[list[str]], None]
Getter = Callable[[list[str]], "str | bytes"]


class SR830Emulator(LineEmulator):
    """An SR830 wired to the DUT whose `probe` is this instrument's name."""

    model = "SR830"
    max_input_bytes = 256  # the SR830's input queue (manual, ch. 4 "Command syntax" [recalled])

    def __init__(self, lab: Any, name: str, **options: Any) -> None:
        super().__init__(lab, name, **options)
        term = options.get("reply_terminator", "\n")
        self.reply_terminator = term.encode() if isinstance(term, str) else bytes(term)
        self.interface = options.get("interface", "gpib")
        serial = options.get("serial_number", f"s/n{10000 + zlib.crc32(name.encode()) % 90000}")
        self.idn = f"Stanford_Research_Systems,SR830,{serial},ver1.07"
        self.probe = lab.probe(name)
        ref = options.get("external_reference_hz")
        self.external_reference_hz = None if ref is None else round_frequency(float(ref))  # on REF IN
        self._stream = bytearray()  # FAST samples not yet sent
        self.status = StatusRegisters()
        self.outx, self.psc, self.locl, self.ovrm = 1, 1, 0, 0
        self._busy_until = 0.0
        self.s: dict[str, Any] = dict(_DEFAULTS)
        self.buffer = DataBuffer(lab, self.s, self._sample)
        self._reset_settings()
        self._commands = self._table()

    # -- settings and their effect on the world -------------------------------------------------
    def _reset_settings(self) -> None:
        self.s.update(_DEFAULTS)
        self.ddef = {1: [0, 0], 2: [0, 0]}
        self.fpop = {1: [0], 2: [0]}
        self.oexp = {1: [0.0, 0], 2: [0.0, 0], 3: [0.0, 0]}
        self.auxv = {i: [0.0] for i in range(1, 5)}
        self.buffer.reset()
        self._apply_drive()
        self._apply_filter()

    def _locked(self) -> bool:
        """The internal reference, or an external one present on REF IN."""
        return self.s["fmod"] == 1 or self.external_reference_hz is not None

    def _reference_hz(self) -> float:
        """What `FREQ?` reads: the internal frequency, or with `FMOD 0` the external one (unlocked: the
        last frequency held)."""
        if self.s["fmod"] == 0 and self.external_reference_hz is not None:
            return self.external_reference_hz
        return self.s["freq"]

    def _apply_drive(self) -> None:
        """The sine output follows the reference (internal or external), at `SLVL`."""
        self.probe.set_drive(self._reference_hz(), self.s["slvl"] if self._locked() else 0.0)

    def _apply_filter(self) -> None:
        self.probe.configure(time_constant_s=TIME_CONSTANTS_S[self.s["oflt"]], stages=self.s["ofsl"] + 1)

    # -- what the instrument measures at the world's present time ---------------------------------
    def _xy(self) -> complex:
        """X + iY in volts rms at the lab's time (no sync), clipped at full scale with overload bits."""
        if not self._locked():
            self.status.lias |= 1 << LIAS_UNLOCK
            return 0j
        if self.s["harm"] != 1:
            return 0j  # the signal sits at f, the detection at h·f: the filter removes it
        z = self.probe.output_now() * cmath.exp(-1j * math.radians(self.s["phas"]))
        fs = SENSITIVITIES_V[self.s["sens"]]
        x, y = z.real, z.imag
        if abs(x) > fs or abs(y) > fs:
            self.status.lias |= 1 << LIAS_OUTPUT
            x, y = max(-fs, min(fs, x)), max(-fs, min(fs, y))
        if abs(z) > 1.0:  # beyond the largest input range
            self.status.lias |= 1 << LIAS_INPUT
        return complex(x, y)

    def _parameter(self, i: int, z: complex) -> float:
        """SNAP?/OUTP? parameter i (1 X, 2 Y, 3 R, 4 θ, 5–8 Aux In, 9 ref freq, 10 CH1, 11 CH2)."""
        if i == 1:
            return z.real
        if i == 2:
            return z.imag
        if i == 3:
            return abs(z)
        if i == 4:
            return math.degrees(math.atan2(z.imag, z.real)) if z != 0 else 0.0
        if 5 <= i <= 8:
            return 0.0  # the aux inputs are not connected
        if i == 9:
            return round(self._reference_hz() * self.s["harm"], 4)
        return self._display(i - 9, z)

    def _display(self, channel: int, z: complex) -> float:
        """What the CH1/CH2 display shows (and the buffer stores): DDEF's quantity less its offset."""
        j, ratio = self.ddef[channel]
        fs = SENSITIVITIES_V[self.s["sens"]]
        if j == 0:
            value = (z.real if channel == 1 else z.imag) - self.oexp[channel][0] / 100 * fs
        elif j == 1:
            value = abs(z) - self.oexp[3][0] / 100 * fs if channel == 1 else self._parameter(4, z)
        elif j == 2:  # Xn, Yn: the readout's noise density behind the filter, V/√Hz
            value = self.probe.noise_v_per_rt_hz
        else:
            value = 0.0  # Aux In 1–4: not connected
        if ratio:
            self.status.lias |= 1 << LIAS_OUTPUT  # ratio to an unconnected (0 V) aux input
            value = 0.0
        return value

    def _sample(self) -> tuple[float, float]:
        """One buffer sample: (CH1, CH2) as displayed; with FAST on (GPIB), X and Y are also queued to be
        sent as int16, offsets and expands applied."""
        z = self._xy()
        if self.s["fast"] and self.interface == "gpib":
            fs = SENSITIVITIES_V[self.s["sens"]]
            counts = []
            for value, (offset_pct, expand) in ((z.real, self.oexp[1]), (z.imag, self.oexp[2])):
                shown = (value / fs - offset_pct / 100) * 10**expand
                counts.append(max(-32768, min(32767, round(FAST_FULL_SCALE * shown))))
            self._stream += struct.pack("<hh", *counts)
        return self._display(1, z), self._display(2, z)

    # -- framing: LineEmulator's lines; each reply framed here -----------------------------------
    def feed(self, data: bytes) -> bytes:
        """The replies to `data`, after the FAST samples taken up to now (`feed(b"")` collects those).
        The world is brought to now here only while FAST streams (each line's commands sync it anyway),
        so input that holds no complete line costs no world step."""
        if self.s["fast"] and self.interface == "gpib":
            self.lab.sync()
        replies = super().feed(data)
        out = bytes(self._stream) + replies
        self._stream.clear()
        return out

    def input_overflow(self) -> bytes:
        """A line longer than the input queue: discarded, ESR bit 0 INP (input queue overflow) set."""
        self.status.esr |= 1 << ESR_INP
        return b""

    def respond(self, line: str) -> bytes:
        """The replies to one line's `;`-separated commands, each ASCII one with `reply_terminator`, the
        binary ones (TRCB?, TRCL?) bare; on RS-232 nothing unless `OUTX 0` sent replies there."""
        self.lab.sync()
        out = bytearray()
        for part in line.split(";"):
            if not part.strip():
                continue
            try:
                reply = self._execute(part)
            except Refused as refused:
                self.status.esr |= 1 << refused.code
                continue
            if reply is None or self.outx != (0 if self.interface == "rs232" else 1):
                continue  # replies go to the interface OUTX selects
            out += reply if isinstance(reply, bytes) else reply.encode("ascii") + self.reply_terminator
        return bytes(out)

    def _execute(self, text: str) -> str | bytes | None:
        compact = "".join(text.split()).upper()
        head, rest = compact[:4], compact[4:]
        if not compact.startswith("*") and not (len(head) == 4 and head.isalpha()):
            raise Refused(ESR_CMD)
        query = rest.startswith("?")
        if query:
            rest = rest[1:]
        args = rest.split(",") if rest else []
        if any(a == "" for a in args):
            raise Refused(ESR_CMD)
        setter, getter = self._commands.get(head, (None, None))
        if query:
            if getter is None:
                raise Refused(ESR_CMD)
            return getter(args)
        if setter is None:
            raise Refused(ESR_CMD)
        setter(args)
        return None

    # -- the command table: mnemonic -> (set, query), None where the form does not exist ------------
    def _table(self) -> dict[str, tuple[Setter | None, Getter | None]]:
        t: dict[str, tuple[Setter | None, Getter | None]] = {
            key: self._index_setting(key.lower(), lo, hi) for key, lo, hi in INDEX_SETTINGS
        }
        t.update(
            {
                "FREQ": (self._set_freq, self._shows(lambda: format_frequency(self._reference_hz()))),
                "PHAS": (self._set_phas, self._shows(lambda: f"{self._wrapped_phase():.2f}")),
                "SLVL": (self._set_slvl, self._shows(lambda: f"{self.s['slvl']:.3f}")),
                "OUTX": self._attribute("outx", 0, 1),
                "LOCL": self._attribute("locl", 0, 2),
                "OVRM": self._attribute("ovrm", 0, 1),
                "*PSC": self._attribute("psc", 0, 1),
                "DDEF": self._per_index("ddef", 1, 2, [lambda a: whole(a, 0, 4), lambda a: whole(a, 0, 2)]),
                "FPOP": self._per_index("fpop", 1, 2, [lambda a: whole(a, 0, 1)]),
                "OEXP": self._per_index(
                    "oexp",
                    1,
                    3,
                    [bounded(-105.0, 105.0, 2), lambda a: whole(a, 0, 2)],
                    show=lambda x, j: f"{x:.2f},{j}",
                ),
                "AUXV": self._per_index("auxv", 1, 4, [bounded(-10.5, 10.5, 3)], show=lambda x: f"{x:.3f}"),
                "AOFF": (self._aoff, None),
                "AGAN": (self._action(self._agan), None),
                "ARSV": (self._action(self._arsv), None),
                "APHS": (self._action(self._aphs), None),
                "OAUX": (None, self._get_oaux),
                "OUTP": (None, lambda a: count(a, 1) or format_value(self._parameter(whole(a[0], 1, 4), self._xy()))),
                "OUTR": (None, lambda a: count(a, 1) or format_value(self._display(whole(a[0], 1, 2), self._xy()))),
                "SNAP": (None, self._get_snap),
                "STRT": (self._action(self.buffer.start), None),
                "STRD": (self._action(lambda: self.buffer.start(STRD_DELAY_S)), None),
                "PAUS": (self._action(self.buffer.pause), None),
                "REST": (self._action(self.buffer.reset), None),
                "TRIG": (self._action(self._trig), None),
                "SPTS": (None, self._shows(lambda: str(len(self.buffer.points)))),
                "TRCA": (None, lambda a: self._trace("TRCA", a)),
                "TRCB": (None, lambda a: self._trace("TRCB", a)),
                "TRCL": (None, lambda a: self._trace("TRCL", a)),
                "LIAS": (None, self._read_lias),
                "ERRS": (None, lambda a: self.status.read("errs", a)),
                "*IDN": (None, self._shows(lambda: self.idn)),
                "*RST": (self._action(self._reset_settings), None),
                "*CLS": (self._action(self.status.clear), None),
                "*ESR": (None, lambda a: self.status.read("esr", a)),
                "*STB": (None, self._get_stb),
                **self.status.enable_commands(),
            }
        )
        return t

    # -- handler factories -------------------------------------------------------------------------
    @staticmethod
    def _shows(value: Callable[[], str]) -> Getter:
        """A query without arguments."""
        return lambda args: count(args, 0) or value()

    @staticmethod
    def _action(run: Callable[[], None]) -> Setter:
        """A command without arguments."""
        return lambda args: count(args, 0) or run()

    def _attribute(self, attr: str, lo: int, hi: int) -> tuple[Setter, Getter]:
        """An index kept as an attribute of the emulator (OUTX, LOCL, OVRM, *PSC)."""

        def setter(args: list[str]) -> None:
            count(args, 1)
            setattr(self, attr, whole(args[0], lo, hi))

        return setter, self._shows(lambda: str(getattr(self, attr)))

    def _per_index(
        self, attr: str, lo: int, hi: int, fields: list[Callable[[str], Any]], show: Callable[..., str] | None = None
    ) -> tuple[Setter, Getter]:
        """A setting per channel or per output (`DDEF i,j,k` / `DDEF? i`): the values of index i."""

        def setter(args: list[str]) -> None:
            count(args, 1 + len(fields))
            i = whole(args[0], lo, hi)
            getattr(self, attr)[i] = [parse(a) for parse, a in zip(fields, args[1:], strict=True)]

        def getter(args: list[str]) -> str:
            count(args, 1)
            values = getattr(self, attr)[whole(args[0], lo, hi)]
            return show(*values) if show else ",".join(str(v) for v in values)

        return setter, getter

    def _index_setting(self, key: str, lo: int, hi: int) -> tuple[Setter, Getter]:
        """An index setting kept in `s`, with what setting it does to the world and the buffer."""

        def setter(args: list[str]) -> None:
            count(args, 1)
            value = whole(args[0], lo, hi)
            if key == "harm":  # set to the largest harmonic whose detection frequency is <= 102 kHz (p. 5-4)
                value = max(1, min(value, int(MAX_FREQUENCY_HZ / self._reference_hz())))
            if key == "oflt" and value > MAX_TC_ABOVE_200_HZ and self._detection_hz() > 200.0:
                raise Refused(ESR_EXE)
            if key == "fmod" and value == 0 and self.external_reference_hz is None:
                self.status.lias |= 1 << LIAS_UNLOCK  # no external reference is connected
            if key == "srat" and self.buffer.scan != "idle" and value != self.s["srat"]:
                self.buffer.reset()  # a new rate resets the buffer
            before = self._detection_hz()
            self.s[key] = value
            if key == "fmod":
                self._apply_drive()
            if key in ("oflt", "ofsl"):
                self._apply_filter()
            self._detection_changed(before)

        return setter, self._shows(lambda: str(self.s[key]))

    # -- handlers ------------------------------------------------------------------------------------
    def _detection_hz(self) -> float:
        return self._reference_hz() * self.s["harm"]

    def _detection_changed(self, before_hz: float) -> None:
        """LIAS bit 4 when the detection frequency crosses 200 Hz; above it, a time constant over 30 s is
        cut to 30 s [inferred: the manual says only that it may not be set there]."""
        after = self._detection_hz()
        if (before_hz < 200.0) != (after < 200.0):
            self.status.lias |= 1 << LIAS_RANGE
        if after > 200.0 and self.s["oflt"] > MAX_TC_ABOVE_200_HZ:
            self.s["oflt"] = MAX_TC_ABOVE_200_HZ
            self._apply_filter()

    def _set_freq(self, args: list[str]) -> None:
        """`FREQ f`: internal reference only; 1 mHz to 102 kHz (harmonic × f too); rounded (p. 5-4)."""
        count(args, 1)
        f = real(args[0])
        if self.s["fmod"] == 0 or not 0.001 <= f <= MAX_FREQUENCY_HZ or f * self.s["harm"] > MAX_FREQUENCY_HZ:
            raise Refused(ESR_EXE)
        before = self._detection_hz()
        self.s["freq"] = round_frequency(f)
        self._apply_drive()
        self._detection_changed(before)

    def _set_phas(self, args: list[str]) -> None:
        count(args, 1)
        self.s["phas"] = bounded(-360.0, 729.99, 2)(args[0])

    def _wrapped_phase(self) -> float:
        p = math.fmod(self.s["phas"], 360.0)
        if p > 180.0:
            p -= 360.0
        elif p <= -180.0:
            p += 360.0
        return round(p, 2)

    def _set_slvl(self, args: list[str]) -> None:
        count(args, 1)
        v = real(args[0])
        if not MIN_SLVL_V <= v <= MAX_SLVL_V:
            raise Refused(ESR_EXE)  # it cannot be set to 0
        self.s["slvl"] = round(round(v / 0.002) * 0.002, 3)
        self._apply_drive()

    def _aoff(self, args: list[str]) -> None:
        count(args, 1)
        i = whole(args[0], 1, 3)
        z = self._xy()
        value = (z.real, z.imag, abs(z))[i - 1]
        pct = max(-105.0, min(105.0, 100.0 * value / SENSITIVITIES_V[self.s["sens"]]))
        self.oexp[i][0] = round(pct, 2)

    def _agan(self) -> None:
        """Auto gain: the smallest sensitivity whose full scale holds R (takes a few time constants)."""
        r = abs(self.probe.output_now()) if self.s["fmod"] == 1 and self.s["harm"] == 1 else 0.0
        fits = [i for i, fs in enumerate(SENSITIVITIES_V) if r < 0.9 * fs]
        self.s["sens"] = fits[0] if fits else len(SENSITIVITIES_V) - 1
        self._busy_until = self.clock.now() + 5 * TIME_CONSTANTS_S[self.s["oflt"]] + 0.2

    def _arsv(self) -> None:
        self.s["rmod"] = 0
        self._busy_until = self.clock.now() + 0.5

    def _aphs(self) -> None:
        z = self._xy()
        if z != 0:
            self.s["phas"] = round(self.s["phas"] + math.degrees(math.atan2(z.imag, z.real)), 2)
            self.s["phas"] = self._wrapped_phase()
        self._busy_until = self.clock.now() + 5 * TIME_CONSTANTS_S[self.s["oflt"]]

    def _get_oaux(self, args: list[str]) -> str:
        count(args, 1)
        whole(args[0], 1, 4)
        return format_value(0.0)  # the aux inputs are not connected

    def _get_snap(self, args: list[str]) -> str:
        if not 2 <= len(args) <= 6:
            raise Refused(ESR_CMD)
        which = [whole(a, 1, 11) for a in args]
        z = self._xy()  # every value from one instant
        return ",".join((format_frequency if i == 9 else format_value)(self._parameter(i, z)) for i in which)

    def _trig(self) -> None:
        self.status.lias |= 1 << LIAS_TRIG
        self.buffer.trigger()

    def _trace(self, command: str, args: list[str]) -> str | bytes:
        """TRCA? / TRCB? / TRCL? i,j,k: k points of channel i from point j."""
        count(args, 3)
        channel = whole(args[0], 1, 2)
        values = self.buffer.trace(channel, int(real(args[1])), int(real(args[2])))
        return encode_trace(command, values)

    def _read_lias(self, args: list[str]) -> str:
        count(args, 0, 1)
        self._xy()  # an overload present now is reported now
        return self.status.read("lias", args)

    def status_byte(self) -> int:
        scanning = self.buffer.scan == "running"
        return self.status.status_byte(scanning=scanning, executing=self.clock.now() < self._busy_until)

    def serial_poll(self) -> int:
        """The GPIB serial poll: the status byte (for a transport's `read_stb`)."""
        self.lab.sync()
        return self.status_byte()

    def device_clear(self) -> None:
        """GPIB device clear: forget a partly received command."""
        self.reset_input()

    def _get_stb(self, args: list[str]) -> str:
        count(args, 0, 1)
        stb = self.status_byte()
        return str((stb >> whole(args[0], 0, 7)) & 1) if args else str(stb)

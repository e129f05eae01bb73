"""SCPI instruments: IEEE 488.2 program messages and SCPI-99 headers and error queue, over `LineEmulator`.

A subclass lists its commands in `commands()` as `(header pattern, handler)` rows. A pattern is written
as the manuals write headers: `SENSe#:FREQuency:STARt[?]`, the upper-case letters the short form, `#` a
numeric suffix (absent means 1), `[:NODE]` an optional node; its ending says which forms exist: `X?`
query only, `X[?]` command and query, `X` command only. A handler takes the `Unit` and returns its reply
(text, or bytes for a binary block without terminator; None for no reply) or raises `Refused(code)` with
a SCPI error number.

What the base does with one program message (one line):
- splits it into its units at `;` outside quotes, with SCPI's path rule: a unit that starts with neither
  `:` nor `*` continues the header path of the unit before it (`:SENS1:FREQ:STAR 1;STOP 2`);
- matches each header in short or long form, any case, with an optional leading colon; anything else,
  and a query of a command-only header or the reverse, is -113 Undefined header;
- queues every error in one queue (`errors`, oldest first, `error_queue_size` deep; when it is full the
  newest entry becomes -350 Queue overflow), read by `:SYST:ERR?`, and sets the standard event status
  bit of its class (-1xx CME, -2xx EXE, -3xx DDE, -4xx QYE) in `esr`;
- sends the replies of the message's queries as one response message: joined by `;`, one
  `reply_terminator` (IEEE 488.2 §8.4.2). A message without a query sends nothing;
- synchronises with the instrument's overlapped operations (`operations_done_at`, e.g. a triggered
  sweep): `*OPC?` holds its reply back until then (`ready_at`), `*OPC` sets the OPC event bit then, and
  `*WAI` holds the rest of its message, and every message after it, unparsed until then (IEEE 488.2
  §10.39): the transport's next `feed` at or after `ready_at` (an idle poll, `feed(b"")`, will do)
  executes them and sends their response message.

Numeric arguments (`number`) take `MINimum`, `MAXimum` and, where the command has a preset value,
`DEFault` (SCPI-99 vol. 1 §7.2.1); a query with one of those words answers that value.
"""

from __future__ import annotations

import itertools
import math
import re
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from labq.sim_instruments.emulators.base import LineEmulator, Refused

ERROR_MESSAGES = {
    -100: "Command error",
    -104: "Data type error",
    -108: "Parameter not allowed",
    -109: "Missing parameter",
    -113: "Undefined header",
    -211: "Trigger ignored",
    -222: "Data out of range",
    -223: "Too much data",
    -224: "Illegal parameter value",
    -350: "Queue overflow",
}
# Standard event status register bit per error class (IEEE 488.2 §11.5.1): -1xx .. -4xx.
ESR_BIT_OF_CLASS = {1: 5, 2: 4, 3: 3, 4: 2}
ESR_OPC, STB_EAV, STB_ESB = 0, 2, 5
LIMIT_WORDS = {"MIN": "low", "MINIMUM": "low", "MAX": "high", "MAXIMUM": "high", "DEF": "default", "DEFAULT": "default"}


@dataclass(frozen=True)
class Unit:
    """One command of a program message: its header's numeric suffixes, its argument text, query or not."""

    suffixes: tuple[int, ...]
    argument: str
    query: bool


Handler = Callable[[Unit], "str | bytes | None"]


class _Wait(Exception):
    """`*WAI` met a pending operation: the rest of the message waits until clock time `until_s`."""

    def __init__(self, until_s: float) -> None:
        super().__init__(until_s)
        self.until_s = until_s


_NODE = re.compile(r"\[:([A-Za-z*]+#?)\]|:?([A-Za-z*]+#?)")
_TOKEN = re.compile(r"^([A-Z*]+)(\d*)$")
_FORMS = {"?": (True, False), "[?]": (True, True), "": (False, True)}  # (query allowed, command allowed)


class HeaderTable:
    """Header patterns -> handlers, looked up by the tokens of a received header."""

    def __init__(self, rows: Iterable[tuple[str, Handler]]) -> None:
        self._by_length: dict[int, list[tuple[list[tuple[str, str, bool]], tuple[bool, bool], Handler]]] = {}
        seen: set[tuple[tuple[str, str, bool], ...]] = set()
        for text, handler in rows:
            ending = "[?]" if text.endswith("[?]") else "?" if text.endswith("?") else ""
            forms = _FORMS[ending]
            for nodes in _expansions(text[: len(text) - len(ending)]):
                if tuple(nodes) in seen:
                    raise ValueError(f"header {text!r} repeats another row's form")
                seen.add(tuple(nodes))
                self._by_length.setdefault(len(nodes), []).append((nodes, forms, handler))

    def find(self, tokens: list[str], query: bool) -> tuple[Handler, tuple[int, ...]]:
        """The handler of a received header and its numeric suffixes; Refused(-113) if none."""
        parsed = [_TOKEN.match(t) for t in tokens]
        if None in parsed:
            raise Refused(-113)
        words = [(m.group(1), m.group(2)) for m in parsed if m is not None]
        for nodes, (query_ok, command_ok), handler in self._by_length.get(len(words), ()):
            suffixes = _match(nodes, words)
            if suffixes is not None:
                if not (query_ok if query else command_ok):
                    raise Refused(-113)
                return handler, suffixes
        raise Refused(-113)


def _expansions(text: str) -> list[list[tuple[str, str, bool]]]:
    """Every form of a pattern, each optional node left out or put in: [(short, long, suffix), ...]."""
    nodes = [(opt or req, bool(opt)) for opt, req in _NODE.findall(text)]
    optional = [i for i, (_, is_optional) in enumerate(nodes) if is_optional]
    out = []
    for keep in itertools.product((True, False), repeat=len(optional)):
        dropped = {i for i, k in zip(optional, keep, strict=True) if not k}
        out.append([_node(n) for i, (n, _) in enumerate(nodes) if i not in dropped])
    return out


def _node(text: str) -> tuple[str, str, bool]:
    word = text.rstrip("#")
    return "".join(c for c in word if c.isupper() or c == "*"), word.upper(), text.endswith("#")


def _match(nodes: list[tuple[str, str, bool]], words: list[tuple[str, str]]) -> tuple[int, ...] | None:
    suffixes: list[int] = []
    for (short, long, wants_suffix), (word, digits) in zip(nodes, words, strict=True):
        if word not in (short, long) or (digits and not wants_suffix):
            return None
        if wants_suffix:
            suffixes.append(int(digits) if digits else 1)
    return tuple(suffixes)


def program_units(message: str) -> list[str]:
    """The units of a program message, split at `;` outside quotes, each with its full header: a unit
    that starts with neither `:` nor `*` continues the path of the one before (SCPI-99 §6.2.4)."""
    parts, current, quoted = [], "", False
    for c in message:
        if c == '"':
            quoted = not quoted
        if c == ";" and not quoted:
            parts.append(current)
            current = ""
        else:
            current += c
    parts.append(current)
    out, prefix = [], ""
    for p in (x.strip() for x in parts):
        if not p:
            continue
        if p.startswith("*"):
            out.append(p)
            continue
        full = p if p.startswith(":") or not prefix else prefix + ":" + p
        header = full.split(" ", 1)[0].lstrip(":")
        prefix = ":".join(header.split(":")[:-1])
        out.append(full)
    return out


class ScpiEmulator(LineEmulator):
    """A SCPI instrument: subclasses give `idn` and `commands()`; see the module docstring."""

    error_queue_size = 10
    max_input_bytes = 65536  # a program message longer than this is discarded with -223 [inferred]
    signed_error_codes = False  # `+0,"No error"` (the ENA) or `0,"No error"`
    idn = ""

    def __init__(self, lab: Any, name: str, **options: Any) -> None:
        super().__init__(lab, name, **options)
        self.errors: deque[int] = deque()
        self.esr = self.ese = self.sre = 0
        self._held: tuple[list[str], list[bytes]] | None = None  # what `*WAI` holds: units, replies so far
        self._opc_at: float | None = None  # when a pending `*OPC` sets the OPC bit
        self._headers = HeaderTable(self.commands())

    def commands(self) -> list[tuple[str, Handler]]:
        """The instrument's command table: (header pattern, handler) rows."""
        raise NotImplementedError

    def operations_done_at(self) -> float:
        """Clock time when every pending overlapped operation is complete (-inf: none is pending)."""
        return -math.inf

    def begin_message(self) -> None:
        """Called before a program message (or the rest that `*WAI` held) executes."""

    # -- one program message -------------------------------------------------------------------------
    def feed(self, data: bytes) -> bytes:
        resumed = self._resume() if self._held is not None and self.clock.now() >= self.ready_at else b""
        return resumed + super().feed(data)

    def holding(self) -> bool:
        return self._held is not None

    def input_overflow(self) -> bytes:
        """A program message longer than the input buffer: discarded, -223 Too much data queued."""
        self.queue_error(-223)
        return b""

    def reset_input(self) -> None:
        super().reset_input()
        self._held = None  # a device clear (or a new connection) drops what `*WAI` held

    def respond(self, line: str) -> bytes:
        self.begin_message()
        return self._run(program_units(line), [])

    def _resume(self) -> bytes:
        assert self._held is not None
        units, replies = self._held
        self._held = None
        self.begin_message()
        return self._run(units, replies)

    def _run(self, units: list[str], replies: list[bytes]) -> bytes:
        """Execute units in order; their replies (with `replies`, those before a `*WAI`) as one message."""
        for i, unit in enumerate(units):
            try:
                reply = self.execute(unit)
            except _Wait as wait:
                self._held = (units[i + 1 :], replies)
                self.ready_at = max(self.ready_at, wait.until_s)
                return b""
            except Refused as refused:
                self.queue_error(refused.code)
                continue
            if reply is not None:
                replies.append(reply.encode("ascii") if isinstance(reply, str) else reply)
        return b";".join(replies) + self.reply_terminator if replies else b""

    def execute(self, text: str) -> str | bytes | None:
        """One unit (`:SENS1:FREQ:STAR 1e3`): its handler's reply, or Refused."""
        header, _, argument = text.strip().partition(" ")
        query = header.endswith("?")
        handler, suffixes = self._headers.find(header.rstrip("?").lstrip(":").upper().split(":"), query)
        return handler(Unit(suffixes, argument.strip(), query))

    def queue_error(self, code: int) -> None:
        """Queue `code` and set its class's event bit; a full queue's newest entry becomes -350 (a
        device-specific error: DDE too)."""
        if len(self.errors) >= self.error_queue_size:
            self.errors[-1] = -350
            self.esr |= 1 << ESR_BIT_OF_CLASS[3]
        else:
            self.errors.append(code)
        self.esr |= 1 << ESR_BIT_OF_CLASS.get(-code // 100, 3)

    # -- the commands every SCPI instrument here answers ------------------------------------------------
    def common_commands(self) -> list[tuple[str, Handler]]:
        """`*IDN?`, `*CLS` and `:SYSTem:ERRor?`."""
        return [("*IDN?", lambda u: self.idn), ("*CLS", self._cls), ("SYSTem:ERRor?", self._next_error)]

    def synchronisation_commands(self) -> list[tuple[str, Handler]]:
        """`*OPC`, `*OPC?` and `*WAI` over `operations_done_at` (IEEE 488.2 §10.18, §10.19, §10.39)."""
        return [("*OPC[?]", self._opc), ("*WAI", self._wai)]

    def status_commands(self) -> list[tuple[str, Handler]]:
        """The IEEE 488.2 status registers: `*ESR?`, `*ESE`, `*SRE`, `*STB?`."""
        return [
            ("*ESR?", self._read_esr),
            ("*ESE[?]", lambda u: self._register("ese", u)),
            ("*SRE[?]", lambda u: self._register("sre", u)),
            ("*STB?", lambda u: str(self.status_byte())),
        ]

    def _event_due(self) -> None:
        """Set the OPC bit once the operations a `*OPC` waits for are complete."""
        if self._opc_at is not None and self.clock.now() >= self._opc_at:
            self.esr |= 1 << ESR_OPC
            self._opc_at = None

    def status_byte(self) -> int:
        """EAV (bit 2) while the error queue holds an entry, ESB (bit 5) for an enabled standard event."""
        self._event_due()
        return (1 << STB_EAV if self.errors else 0) | (1 << STB_ESB if self.esr & self.ese else 0)

    def _cls(self, unit: Unit) -> None:
        self.errors.clear()
        self.esr = 0
        self._opc_at = None

    def _opc(self, unit: Unit) -> str | None:
        done_at = self.operations_done_at()
        if unit.query:
            self.busy_for(done_at - self.clock.now())  # the reply waits for the operation
            return "1"
        self._opc_at = max(done_at, self.clock.now())
        return None

    def _wai(self, unit: Unit) -> None:
        done_at = self.operations_done_at()
        if done_at > self.clock.now():
            raise _Wait(done_at)

    def _next_error(self, unit: Unit) -> str:
        code = self.errors.popleft() if self.errors else 0
        message = ERROR_MESSAGES.get(code, "Error") if code else "No error"
        return f'{code:+d},"{message}"' if self.signed_error_codes else f'{code},"{message}"'

    def _read_esr(self, unit: Unit) -> str:
        self._event_due()
        value, self.esr = self.esr, 0
        return str(value)

    def _register(self, attr: str, unit: Unit) -> str | None:
        if unit.query:
            return str(getattr(self, attr))
        setattr(self, attr, int(number(unit.argument)) & 0xFF)
        return None


# -- arguments ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Bounds:
    """What `MINimum`, `MAXimum` and `DEFault` mean for one numeric argument (None: no `DEFault`)."""

    low: float
    high: float
    default: float | None = None


def limit_word(argument: str) -> bool:
    """Whether the argument is `MIN`, `MAX` or `DEF` (short or long form, any case)."""
    return argument.strip().upper() in LIMIT_WORDS


def number(argument: str, units: dict[str, float] | None = None, bounds: Bounds | None = None) -> float:
    """A numeric argument, optionally with a unit suffix from `units` (tried in order: `KHZ` before `HZ`),
    or a word of `bounds` (`MIN`, `MAX`, `DEF`); -109 if missing, -104 if not a finite number (or a word
    the command has no value for)."""
    if not argument:
        raise Refused(-109)
    word = LIMIT_WORDS.get(argument.strip().upper())
    if word is not None:
        value = getattr(bounds, word, None) if bounds is not None else None
        if value is None:
            raise Refused(-104)
        return float(value)
    text, scale = argument.strip().upper(), 1.0
    for suffix, multiplier in (units or {}).items():
        if text.endswith(suffix):
            text, scale = text[: -len(suffix)].strip(), multiplier
            break
    try:
        value = float(text) * scale
    except ValueError:
        raise Refused(-104) from None
    if not math.isfinite(value):
        raise Refused(-104)
    return value


def boolean(argument: str) -> bool:
    """`ON`/`1` or `OFF`/`0`; -109 if missing, -224 otherwise."""
    word = argument.strip().upper()
    if word in ("ON", "1"):
        return True
    if word in ("OFF", "0"):
        return False
    raise Refused(-109 if not word else -224)


def keyword(argument: str, choices: dict[str, str]) -> str:
    """The value `choices` gives the argument's word (any case); -109 if missing, -224 if not a choice."""
    word = argument.strip().upper()
    if not word:
        raise Refused(-109)
    if word not in choices:
        raise Refused(-224)
    return choices[word]


def mnemonics(*names: str) -> dict[str, str]:
    """`mnemonics("INTernal", "BUS")` -> {"INT": "INT", "INTERNAL": "INT", "BUS": "BUS"}: short or long form
    of each, to its short form."""
    out = {}
    for name in names:
        short = "".join(c for c in name if c.isupper() or c.isdigit())
        out[short] = out[name.upper()] = short
    return out


def nr1(value: bool) -> str:
    """A boolean as SCPI sends it: `1` or `0`."""
    return "1" if value else "0"

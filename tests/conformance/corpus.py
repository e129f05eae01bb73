"""The wire-conformance corpus: load `tests/conformance/<instrument>.toml` into typed exchanges.

Each file holds ordered sequences of exchanges (bytes sent, bytes answered, where the fact comes from);
`docs/instruments/README.md` describes the format. An answer is exact bytes, a text template, or a hex
template; `Answer.matches(got)` checks real bytes against it and `Answer.example` gives bytes a scripted
port can play back to a driver; `emulator_mismatches` replays a sequence into an emulator. The corpus is
evidence held apart from the code it judges, so nothing here imports `labq` (the Modbus CRC below is
written again on purpose, and anchored in the integrity test on the CRC catalogue's check value).
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
CONFIDENCE = ("high", "medium", "low")
KINDS = ("normal", "error", "quirk", "unsolicited")
INTERFACES = ("gpib", "rs232", "rs485", "lan", "usb")
PROTOCOLS = ("ascii-lines", "scpi", "modbus-rtu", "mnemonic-enq")
CRC_MARKS = ("valid", "bad")

# Built-in value formats for `{name}` placeholders; a file adds its own under `[formats]`.
BUILTIN_FORMATS: dict[str, str] = {
    "int": r"[+-]?\d+",
    "float": r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?",
    "text": r"[\x20-\x7e]+",
    "block": r"#[1-9][\s\S]*",  # an IEEE 488.2 definite-length block; its length is checked after
}
UNCONSTRAINED = {"text", "block"}  # formats that take no numeric constraint
_PLACEHOLDER = re.compile(r"\{([a-z][a-z0-9_]*)(?:\*(\d+)|:([^{}=]*)|=([^{}~]+)(?:~([^{}]+))?)?\}")


class CorpusError(ValueError):
    """A corpus file that does not follow the format (names the file, sequence and field)."""


# ------------------------------------------------------------------------------------------- templates
@dataclass(frozen=True)
class Slot:
    """One `{name...}` placeholder: its format and the constraint on the value it captures."""

    group: str
    name: str
    low: float | None = None
    high: float | None = None
    equals: float | None = None
    tolerance: float = 0.0
    size: int | None = None  # for `{block:N}`: the payload length in bytes

    def accepts(self, text: str) -> bool:
        if self.name == "block":
            return _block_ok(text, self.size)
        if self.low is None and self.high is None and self.equals is None:
            return True
        try:
            value = float(text)
        except ValueError:
            return False
        if self.equals is not None:
            return abs(value - self.equals) <= max(self.tolerance, 1e-9 * abs(self.equals))
        return (self.low is None or value >= self.low) and (self.high is None or value <= self.high)


def _block_ok(text: str, size: int | None) -> bool:
    digits = int(text[1])
    length = text[2 : 2 + digits]
    if len(length) != digits or not length.isdigit():
        return False
    payload = len(text) - 2 - digits
    return payload == int(length) and (size is None or payload == size)


@dataclass(frozen=True)
class Template:
    """A text template: literal bytes with `{name}`, `{name:lo..hi}`, `{name=v}`, `{name=v~tol}`,
    `{name*N}` (N repeats) and `{block:N}` placeholders; `{{` and `}}` are literal braces."""

    source: str
    regex: re.Pattern[str]
    slots: tuple[Slot, ...]

    @classmethod
    def compile(cls, text: str, formats: Mapping[str, str]) -> Template:
        parts, slots, pos = [], [], 0
        for m in re.finditer(r"\{\{|\}\}|" + _PLACEHOLDER.pattern, text):
            parts.append(_literal(text[pos : m.start()], text))
            pos = m.end()
            token = m.group(0)
            if token in ("{{", "}}"):
                parts.append(re.escape(token[0]))
                continue
            name, repeat, bounds, equals, tolerance = m.groups()
            if name not in formats:
                raise CorpusError(f"unknown format {{{name}}} in template {text!r}")
            if repeat is not None:
                parts.append(f"(?:{formats[name]}){{{int(repeat)}}}")
                continue
            slot = _slot(f"g{len(slots)}", name, bounds, equals, tolerance, text)
            slots.append(slot)
            parts.append(f"(?P<{slot.group}>{formats[name]})")
        parts.append(_literal(text[pos:], text))
        return cls(text, re.compile("".join(parts), re.DOTALL), tuple(slots))

    def matches(self, got: bytes) -> bool:
        m = self.regex.fullmatch(got.decode("latin-1"))
        return m is not None and all(slot.accepts(m.group(slot.group)) for slot in self.slots)


def _literal(chunk: str, text: str) -> str:
    """The regex of a literal piece of a template; a lone brace there is a mistyped placeholder."""
    if "{" in chunk or "}" in chunk:
        raise CorpusError(f"unbalanced brace or malformed placeholder in template {text!r}")
    return re.escape(chunk)


def _slot(group: str, name: str, bounds: str | None, equals: str | None, tolerance: str | None, text: str) -> Slot:
    try:
        if name == "block":
            return Slot(group, name, size=int(bounds) if bounds else None)
        if (bounds or equals) and name in UNCONSTRAINED:
            raise CorpusError(f"{{{name}}} takes no numeric constraint, in {text!r}")
        if bounds:
            low, _, high = bounds.partition("..")
            return Slot(group, name, low=float(low) if low else None, high=float(high) if high else None)
        if equals:
            return Slot(group, name, equals=float(equals), tolerance=float(tolerance or 0.0))
    except ValueError:
        raise CorpusError(f"bad constraint in template {text!r}") from None
    return Slot(group, name)


# ------------------------------------------------------------------------------------------- answers
@dataclass(frozen=True)
class Answer:
    """What the instrument sends back: `exact` bytes, or a text/hex template plus an `example`."""

    exact: bytes | None = None
    template: Template | None = None
    hex_pattern: tuple[int | None, ...] | None = None
    example: bytes = b""

    def matches(self, got: bytes) -> bool:
        if self.exact is not None:
            return got == self.exact
        if self.template is not None:
            return self.template.matches(got)
        assert self.hex_pattern is not None
        return len(got) == len(self.hex_pattern) and all(
            want is None or want == byte for want, byte in zip(self.hex_pattern, got, strict=True)
        )

    @property
    def silent(self) -> bool:
        """The instrument sends nothing (a query that times out, a frame that is dropped)."""
        return self.exact == b""

    def describe(self) -> str:
        if self.exact is not None:
            return repr(self.exact)
        if self.template is not None:
            return f"pattern {self.template.source!r}"
        return "hex " + " ".join("??" if b is None else f"{b:02X}" for b in self.hex_pattern or ())


def parse_hex(text: str, *, wildcards: bool = False) -> tuple[int | None, ...]:
    """`"01 03 ?? FD"` -> (1, 3, None, 253); `??` only where `wildcards` is allowed."""
    out: list[int | None] = []
    for token in text.split():
        if token == "??" and wildcards:
            out.append(None)
        elif re.fullmatch(r"[0-9A-Fa-f]{2}", token):
            out.append(int(token, 16))
        else:
            raise CorpusError(f"bad hex byte {token!r} in {text!r}")
    return tuple(out)


def modbus_crc(frame: bytes) -> bytes:
    """CRC-16/MODBUS of `frame` (reflected polynomial 0x8005, initial value 0xFFFF), low byte first."""
    crc = 0xFFFF
    for byte in frame:
        crc ^= byte
        for _ in range(8):
            lsb, crc = crc & 1, crc >> 1
            if lsb:
                crc ^= 0xA001
    return crc.to_bytes(2, "little")


def crc_ok(frame: bytes) -> bool:
    return len(frame) >= 4 and modbus_crc(frame[:-2]) == frame[-2:]


# ------------------------------------------------------------------------------------------- exchanges
@dataclass(frozen=True)
class Exchange:
    """One message and its answer, with the evidence for it."""

    where: str  # "file.toml: sequence id #n", for messages
    sent: bytes
    answer: Answer
    source: tuple[str, ...]
    confidence: str
    note: str = ""
    kind: str = "normal"
    wait_s: float = 0.0  # lab time to let pass before sending
    not_before_s: float | None = None  # the answer may not come earlier than this after sending
    sent_template: Template | None = None  # forms a driver may send instead of `sent`
    crc: str = "valid"  # Modbus: "bad" marks a frame sent with a wrong CRC on purpose

    def driver_may_send(self, data: bytes) -> bool:
        """Whether a driver's bytes stand for this message (exactly, or as the `sent_pattern` allows)."""
        return data == self.sent or (self.sent_template is not None and self.sent_template.matches(data))


@dataclass(frozen=True)
class Sequence:
    """Ordered exchanges from a stated initial state; each exchange may rely on the ones before it."""

    id: str
    title: str
    interface: str
    state: Mapping[str, Any]
    exchanges: tuple[Exchange, ...]
    applies_to: str = ""
    setup: str = ""


@dataclass(frozen=True)
class Corpus:
    instrument: str
    model: str
    protocol: str
    doc: str
    sources: Mapping[str, str]
    formats: Mapping[str, str]
    sequences: tuple[Sequence, ...] = field(default_factory=tuple)

    def exchanges(self) -> Iterator[Exchange]:
        for sequence in self.sequences:
            yield from sequence.exchanges

    def sequence(self, sequence_id: str) -> Sequence:
        for sequence in self.sequences:
            if sequence.id == sequence_id:
                return sequence
        raise KeyError(sequence_id)


def names() -> list[str]:
    """The instruments with a corpus file, e.g. `["e5061b", "espec", "sr830", "tpg36x", "watlow_f4"]`."""
    return sorted(p.stem for p in HERE.glob("*.toml"))


def load(name: str) -> Corpus:
    """Read and check `tests/conformance/<name>.toml`; `CorpusError` names what is wrong."""
    path = HERE / f"{name}.toml"
    with path.open("rb") as fh:
        data = tomllib.load(fh)
    return parse(path.name, data)


def parse(file: str, data: Mapping[str, Any]) -> Corpus:
    """A corpus from an already-read TOML table (`file` names it in the errors)."""
    head = _need(data, "instrument", dict, file)
    protocol = _one_of(_need(head, "protocol", str, file), PROTOCOLS, f"{file}: instrument.protocol")
    formats = {**BUILTIN_FORMATS, **data.get("formats", {})}
    for key, regex in formats.items():
        try:
            re.compile(regex)
        except re.error as exc:
            raise CorpusError(f"{file}: formats.{key}: {exc}") from None
    sources = _need(data, "sources", dict, file)
    sequences: list[Sequence] = []
    for raw in _need(data, "sequence", list, file):
        sid = _need(raw, "id", str, file)
        where = f"{file}: {sid}"
        if any(s.id == sid for s in sequences):
            raise CorpusError(f"{where}: a second sequence with this id")
        exchanges = tuple(
            _exchange(f"{where} #{i + 1}", ex, formats, sources)
            for i, ex in enumerate(_need(raw, "exchange", list, where))
        )
        sequences.append(
            Sequence(
                id=sid,
                title=_need(raw, "title", str, where),
                interface=_one_of(_need(raw, "interface", str, where), INTERFACES, f"{where}: interface"),
                state=raw.get("state", {}),
                exchanges=exchanges,
                applies_to=raw.get("applies_to", ""),
                setup=raw.get("setup", ""),
            )
        )
    return Corpus(
        instrument=_need(head, "name", str, file),
        model=_need(head, "model", str, file),
        protocol=protocol,
        doc=_need(head, "doc", str, file),
        sources=sources,
        formats=formats,
        sequences=tuple(sequences),
    )


def _exchange(where: str, raw: dict[str, Any], formats: Mapping[str, str], sources: Mapping[str, str]) -> Exchange:
    if ("sent" in raw) == ("sent_hex" in raw):
        raise CorpusError(f"{where}: give exactly one of sent, sent_hex")
    sent = raw["sent"].encode("latin-1") if "sent" in raw else bytes(parse_hex(raw["sent_hex"]))  # type: ignore[arg-type]
    cited = tuple(_need(raw, "source", list, where))
    for entry in cited:
        key = entry.split(" ", 1)[0].rstrip(":,")
        if key not in sources:
            raise CorpusError(f"{where}: source {entry!r} does not start with a key of [sources]")
    confidence = _one_of(_need(raw, "confidence", str, where), CONFIDENCE, f"{where}: confidence")
    note = raw.get("note", "")
    if confidence != "high" and not note:
        raise CorpusError(f"{where}: a {confidence}-confidence exchange needs a note saying why")
    kind = _one_of(raw.get("kind", "normal"), KINDS, f"{where}: kind")
    if (kind == "unsolicited") != (sent == b""):
        raise CorpusError(f"{where}: an exchange sends nothing exactly when its kind is unsolicited")
    sent_template = Template.compile(raw["sent_pattern"], formats) if "sent_pattern" in raw else None
    if sent_template is not None and not sent_template.matches(sent):
        raise CorpusError(f"{where}: sent {sent!r} does not match its own sent_pattern")
    answer = _answer(where, raw, formats)
    if not answer.matches(answer.example):
        raise CorpusError(f"{where}: the example {answer.example[:60]!r} does not match {answer.describe()[:80]}")
    return Exchange(
        where=where,
        sent=sent,
        answer=answer,
        source=cited,
        confidence=confidence,
        note=note,
        kind=kind,
        wait_s=float(raw.get("wait_s", 0.0)),
        not_before_s=None if "not_before_s" not in raw else float(raw["not_before_s"]),
        sent_template=sent_template,
        crc=_one_of(raw.get("crc", "valid"), CRC_MARKS, f"{where}: crc"),
    )


def _one_of(value: Any, allowed: tuple[str, ...], where: str) -> str:
    if value not in allowed:
        raise CorpusError(f"{where} must be one of {', '.join(allowed)}, not {value!r}")
    return str(value)


def _answer(where: str, raw: dict[str, Any], formats: Mapping[str, str]) -> Answer:
    given = [k for k in ("answer", "answer_hex", "answer_pattern", "answer_hex_pattern") if k in raw]
    if len(given) != 1:
        raise CorpusError(f"{where}: give exactly one of answer, answer_hex, answer_pattern, answer_hex_pattern")
    key = given[0]
    if key == "answer":
        return Answer(exact=raw[key].encode("latin-1"), example=raw[key].encode("latin-1"))
    if key == "answer_hex":
        exact = bytes(parse_hex(raw[key]))  # type: ignore[arg-type]
        return Answer(exact=exact, example=exact)
    if isinstance(raw.get("example"), dict):  # { start = "...", repeat = "...", times = N, end = "..." }
        spec = raw["example"]
        text = spec.get("start", "") + spec["repeat"] * int(spec["times"]) + spec.get("end", "")
        example = text.encode("latin-1")
    elif "example" in raw:
        example = raw["example"].encode("latin-1")
    elif "example_hex" in raw:
        example = bytes(parse_hex(raw["example_hex"]))  # type: ignore[arg-type]
    else:
        raise CorpusError(f"{where}: a pattern answer needs an example (or example_hex) to play back")
    if key == "answer_pattern":
        return Answer(template=Template.compile(raw[key], formats), example=example)
    return Answer(hex_pattern=parse_hex(raw[key], wildcards=True), example=example)


def _need(table: Mapping[str, Any], key: str, kind: type, where: str) -> Any:
    value = table.get(key)
    if not isinstance(value, kind) or (isinstance(value, str | list) and not value):
        raise CorpusError(f"{where}: {key} is missing or not a non-empty {kind.__name__}")
    return value


# ------------------------------------------------------------------------------------------- replay
def emulator_mismatches(sequence: Sequence, feed: Any, clock: Any, ready_at: Any = None) -> list[str]:
    """Feed a sequence's bytes to an emulator and list every answer that does not fit the corpus.

    `feed(bytes) -> bytes` is the emulator's entry point, `clock.sleep(s)` lets lab time pass (each
    exchange's `wait_s` before it is sent) and `ready_at()`, if given, is the clock time before which
    the emulator holds its reply back (checked against `not_before_s`). An unsolicited exchange feeds
    nothing after its wait and collects what the instrument sent by itself.
    """
    problems = []
    for ex in sequence.exchanges:
        if ex.wait_s:
            clock.sleep(ex.wait_s)
        sent_at = clock.now()
        got = feed(ex.sent)
        if not ex.answer.matches(got):
            want = ex.answer.describe()[:120]
            problems.append(f"{ex.where}: sent {ex.sent!r}, got {got[:120]!r}, the corpus has {want}")
        if ex.not_before_s is not None and ready_at is not None and ready_at() - sent_at < ex.not_before_s - 1e-6:
            problems.append(
                f"{ex.where}: answered {ready_at() - sent_at:.3g} s after {ex.sent!r}, "
                f"the corpus says not before {ex.not_before_s:g} s"
            )
    return problems

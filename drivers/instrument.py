"""The shared driver base: a link, a name, a clock and limits, plus declarative controls and strict parsers.

A driver states its instrument's command table as data::

    class SR830(Driver):
        frequency_hz = control("FREQ?", "FREQ {:.6e}", parse_float, (1e-3, 102e3), limit="frequency_hz")
        time_constant_s = indexed("OFLT?", "OFLT {:d}", TIME_CONSTANTS_S)

Reading `drv.frequency_hz` sends `FREQ?` and parses the reply strictly inside `link.transact`, so a garbled
reply is retried and never returned as a value; assigning checks the instrument's own range and the bench
limit *before* anything is written (`LimitError`). Every malformed reply raises `ProtocolError` naming
the instrument and the bytes. Each command is declared once: a driver's procedures assign and read these
declarations (or use `SR830.frequency_hz.check` / `.command`), they do not spell the command again.
"""

from __future__ import annotations

import bisect
import math
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

from labq.drivers.link import Link

from labq.clock import Clock
from labq.errors import LimitError, ProtocolError
from labq.limits import Limits

T = TypeVar("T")

# ------------------------------------------------------------------------------------------------ parsers


class MalformedReply(ProtocolError):
    """A reply that a parser rejects; `reason` is the problem alone (the driver adds its name and bytes)."""

    def __init__(self, reason: str, got: str | bytes, sent: str | bytes = b"", instrument: str = "?") -> None:
        self.reason = reason
        super().__init__(instrument, _bytes(sent), _bytes(got), reason)


def _bytes(text: str | bytes) -> bytes:
    return text if isinstance(text, bytes) else text.encode("utf-8", errors="backslashreplace")


# An NR1/NR2/NR3 number as instruments send it: optional sign, digits with an optional point, exponent.
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_INTEGER = re.compile(r"[+-]?\d+")


def parse_float(reply: str) -> float:
    """One finite number (`-1.01026`, `+7.654321e-009`); anything else raises `MalformedReply`."""
    text = reply.strip()
    if not _NUMBER.fullmatch(text):
        raise MalformedReply("not a number", reply)
    value = float(text)
    if not math.isfinite(value):
        raise MalformedReply("number out of range", reply)
    return value


def parse_int(reply: str) -> int:
    """One integer (`14`, `+0`); a float, an empty or a garbled reply raises `MalformedReply`."""
    text = reply.strip()
    if not _INTEGER.fullmatch(text):
        raise MalformedReply("not an integer", reply)
    return int(text)


def parse_floats(reply: str, count: int | None = None, *, trailing_comma: bool = False) -> list[float]:
    """Comma-separated numbers (`0.951359,0.0253297,1000.00`), exactly `count` of them if given.

    `trailing_comma=True` requires the SR830 `TRCA?` form, where every value is followed by a comma.
    """
    text = reply.strip()
    if trailing_comma:
        if not text.endswith(","):
            raise MalformedReply("list must end with a comma", reply)
        text = text[:-1]
    parts = text.split(",")
    try:
        values = [parse_float(p) for p in parts]
    except MalformedReply:
        raise MalformedReply("not a list of numbers", reply) from None
    if count is not None and len(values) != count:
        raise MalformedReply(f"expected {count} values, got {len(values)}", reply)
    return values


def parse_text(reply: str) -> str:
    """A printable ASCII reply (an identification string); control bytes or emptiness raise."""
    text = reply.strip()
    if not text or not all(" " <= c <= "~" for c in text):
        raise MalformedReply("not printable text", reply)
    return text


def floats(count: int) -> Callable[[str], list[float]]:
    """A parser for exactly `count` comma-separated numbers (for `control`)."""
    return lambda reply: parse_floats(reply, count)


# ------------------------------------------------------------------------------------------------ controls

Validator = tuple[float, float] | Callable[[Any], Any] | None


class control:  # lower case, as `property`: a descriptor declared in a class body
    """A setting declared once: its query `get`, its command form `set`, the reply parser, the
    instrument's own range and the bench limit.

    Reading `drv.x` sends `get` and parses the reply; assigning `drv.x = v` checks `v` (see `check`) and
    writes `set.format(v)`. On the class, `Driver.x` is this declaration, for procedures that need the
    check alone (`Driver.x.check(drv, v)`) or the command form of a value known to be safe
    (`Driver.x.command(v)`: the SR830's minimum drive, whatever the bench limit). `validator` is the
    instrument's closed range `(lo, hi)` or a callable returning the value to send (raising
    `LimitError`); `limit` names the bench limit (`drv.limits[limit]`).
    """

    def __init__(
        self,
        get: str | None,
        set: str | None,
        parse: Callable[[str], Any] = parse_float,
        validator: Validator = None,
        *,
        limit: str | None = None,
        doc: str = "",
    ) -> None:
        self.get, self.set, self.parse, self.validator, self.limit = get, set, parse, validator, limit
        self.__doc__ = doc or f"{get or ''} / {set or ''}"

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, drv: Driver | None, owner: type | None = None) -> Any:
        if drv is None:
            return self
        if self.get is None:
            raise AttributeError(f"{type(drv).__name__}.{self.name}: write-only setting")
        return drv.query(self.get, self.parse)

    def __set__(self, drv: Driver, value: Any) -> None:
        drv.write(self.command(self.check(drv, value)))

    def check(self, drv: Driver, value: Any) -> Any:
        """What may be written for `value`: the bench limit and the instrument's range, else `LimitError`."""
        return drv.validate(value, self.validator, self.limit, self.set or "")

    def command(self, argument: Any) -> str:
        """The set command for `argument`, unchecked."""
        if self.set is None:
            raise AttributeError(f"{self.name}: read-only setting")
        return self.set.format(argument)


class indexed(control):
    """A setting over an index table (`OFLT`, `SENS`): reads the index and maps it to `table[i]`.

    Assigning a value picks its index by `rounding`: `"nearest"` (in log scale for positive numeric
    tables), `"up"` (the smallest entry >= value), `"down"` (the largest <= value) or `"exact"`.
    """

    def __init__(
        self,
        get: str,
        set: str,
        table: Sequence[Any],
        *,
        rounding: str = "nearest",
        limit: str | None = None,
        doc: str = "",
    ) -> None:
        super().__init__(get, set, self._lookup, limit=limit, doc=doc or f"{get} / {set} over {len(table)} settings")
        self.table, self.rounding = tuple(table), rounding

    def _lookup(self, reply: str) -> Any:
        return lookup(self.table, parse_int(reply), reply)

    def check(self, drv: Driver, value: Any) -> int:
        """The index to write for `value` (after the bench limit, if any); `LimitError` if none fits."""
        if self.limit is not None:
            drv.check_limit(self.limit, value)
        return choose_index(self.table, value, self.rounding, drv.name)


def lookup(table: Sequence[T], index: int, reply: str) -> T:
    """`table[index]`, or `MalformedReply` if the instrument sent an index outside the table."""
    if not 0 <= index < len(table):
        raise MalformedReply(f"index {index} outside 0..{len(table) - 1}", reply)
    return table[index]


def choose_index(table: Sequence[Any], value: Any, rounding: str, instrument: str = "") -> int:
    """The index of the table entry for `value` (see `indexed`); `LimitError` if none fits."""
    if rounding == "exact" or not all(isinstance(v, int | float) for v in table):
        for i, entry in enumerate(table):
            if entry == value:
                return i
        raise LimitError(f"{instrument}: {value!r} is not one of {list(table)}")
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise LimitError(f"{instrument}: {value!r} is not a finite number")
    ordered = list(table)
    lo, hi = ordered[0], ordered[-1]
    tol = 1e-9 * abs(value)  # a printed setting read back is not rounded past its neighbour
    if rounding == "up":
        i = bisect.bisect_left(ordered, value - tol)
        if i == len(ordered):
            raise LimitError(f"{instrument}: {value:g} is above the largest setting {hi:g}")
        return i
    if rounding == "down":
        i = bisect.bisect_right(ordered, value + tol) - 1
        if i < 0:
            raise LimitError(f"{instrument}: {value:g} is below the smallest setting {lo:g}")
        return i
    if rounding != "nearest":
        raise ValueError(f"unknown rounding {rounding!r}")
    if lo > 0 and value > 0:
        return min(range(len(ordered)), key=lambda i: abs(math.log(ordered[i] / value)))
    return min(range(len(ordered)), key=lambda i: abs(ordered[i] - value))


# ------------------------------------------------------------------------------------------------ the base


class Driver:
    """What every driver holds: its link, its name, the clock it waits on, and the bench limits.

    Text commands go through `link.query` / `link.write`; `write_termination` / `read_termination` are
    the instrument's framing on a byte-stream link (`Link.frame`; a VISA resource keeps its own).
    """

    model: str = ""
    role: str = "other"  # the bench role it fills: chamber | gauge | pressure_controller | probe | other
    write_termination: str = "\r\n"
    read_termination: str = "\r\n"
    snapshot_fields: tuple[str, ...] = ()  # property names recorded by `settings()`

    def __init__(
        self, link: Link, *, name: str, clock: Clock | None = None, limits: Mapping[str, Any] | None = None
    ) -> None:
        self.link, self.name = link, name
        self.clock: Clock = clock if clock is not None else link.clock
        self.limits: dict[str, Limits] = to_limits(limits)
        self._idn: str | None = None
        link.frame(self.write_termination, self.read_termination)

    # -- the wire ----------------------------------------------------------------------------------
    def ask(self, command: str) -> str:
        """Send one query and return its reply text (no retry; use `query` for a parsed, retried one)."""
        return self.link.query(command)

    def send(self, command: str) -> None:
        """Send one command that has no reply (no retry)."""
        self.link.write(command)

    def query(self, command: str, parse: Callable[[str], T] = parse_text) -> T:
        """Query and parse inside one retried exchange: a garbled reply is tried again, never returned."""
        return self.link.transact(lambda: self.parsed(command, self.ask(command), parse))

    def write(self, command: str) -> None:
        """Write one command, reconnecting and retrying within the link's policy if the link drops."""
        self.link.transact(lambda: self.send(command))

    def parsed(self, command: str, reply: str, parse: Callable[[str], T]) -> T:
        """`parse(reply)`, with any rejection turned into a `ProtocolError` naming this instrument."""
        try:
            return parse(reply)
        except MalformedReply as exc:
            raise ProtocolError(self.name, _bytes(command), _bytes(reply), exc.reason) from None
        except ProtocolError:
            raise
        except (ValueError, TypeError, IndexError, KeyError, OverflowError, ArithmeticError) as exc:
            raise ProtocolError(self.name, _bytes(command), _bytes(reply), f"cannot parse: {exc}") from None

    # -- limits ------------------------------------------------------------------------------------
    def check_limit(self, key: str, value: Any) -> Any:
        """The bench limit `key` (if the bench sets one) applied to `value`; `LimitError` outside it."""
        if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
            raise LimitError(f"{self.name}: {key} {value!r} is not a number")
        lim = self.limits.get(key)
        if lim is not None:
            lim.check(value, self.name)
        return value

    def validate(self, value: Any, validator: Validator, limit: str | None, what: str = "") -> Any:
        """Apply the instrument's range and the bench limit; return what may be written."""
        if limit is not None:
            value = self.check_limit(limit, value)
        if validator is None:
            return value
        if callable(validator):
            return validator(value)
        lo, hi = validator
        if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
            raise LimitError(f"{self.name}: {value!r} is not a number ({what})")
        if not lo <= value <= hi:
            raise LimitError(
                f"{self.name}: {value:g} is outside the instrument's range [{lo:g}, {hi:g}] ({what.split(' ')[0]})"
            )
        return value

    # -- the Instrument role -------------------------------------------------------------------------
    def identify(self) -> str:
        """The instrument's `*IDN?` reply (cached after the first success)."""
        if self._idn is None:
            self._idn = self.query("*IDN?", parse_text)
        return self._idn

    def snapshot(self) -> dict[str, Any]:
        """For the run file: the driver, its name and identity, `settings()`, and the link's faults."""
        snap: dict[str, Any] = {"driver": type(self).__name__, "name": self.name, "idn": self.identify()}
        snap.update(self.settings())
        snap["faults"] = list(self.link.faults)
        return snap

    def settings(self) -> dict[str, Any]:
        """Every setting in `snapshot_fields`, read from the instrument."""
        return {field: getattr(self, field) for field in self.snapshot_fields}

    @property
    def fault_count(self) -> int:
        """Faults its link has met (and retried) since it was opened."""
        return self.link.fault_count

    def reading(self) -> dict[str, Any]:
        """One representative reading (for `labq bench check`)."""
        return {}

    def safe_state(self) -> None:
        """Leave the instrument harmless (drive to the minimum, chamber to standby)."""

    def reconnect(self) -> None:
        """Drop and reopen the link, then redo what a fresh connection needs."""
        self.link.reconnect()
        self._idn = None
        self.on_connect()

    def on_connect(self) -> None:
        """What a fresh connection needs before the first query (e.g. SR830 `OUTX 0` on serial)."""

    def close(self) -> None:
        self.link.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


def to_limits(limits: Mapping[str, Any] | None) -> dict[str, Limits]:
    """Bench limits as `Limits`: a `Limits` is kept, a `[lo, hi]` pair becomes one; other keys are dropped."""
    out: dict[str, Limits] = {}
    for key, value in (limits or {}).items():
        if isinstance(value, Limits):
            out[key] = value
        elif isinstance(value, list | tuple) and len(value) == 2:
            out[key] = Limits(key, float(min(value)), float(max(value)))
    return out

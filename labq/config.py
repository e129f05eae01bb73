"""Reading TOML input files (devices, benches, protocols) with one-line errors naming file and field.

doc = load_toml("data/devices/mcvg_2018.toml")          # InputError on a missing or broken file
root = Fields(doc, source="data/devices/mcvg_2018.toml")
f0 = root.table("modes").table("drive").number("f0_hz", positive=True)
# a bad value raises InputError("data/devices/mcvg_2018.toml", "must be > 0", field="modes.drive.f0_hz")
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from labq.errors import InputError
from labq.resources import File, locate, not_found

_MISSING = object()


def read_text(
    path: str | Path | File, error: type[InputError] = InputError, encoding: str = "utf-8", kind: str | None = None
) -> str:
    """A text file's content: `path` found by `labq.resources.locate` (with `kind`, a built-in of that kind
    by name); a missing or unreadable file raises `error` naming the path as given."""
    try:
        return locate(path, kind).read_text(encoding=encoding)
    except FileNotFoundError:
        raise error(str(path), not_found(kind)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(str(path), f"cannot read: {exc}") from None


def load_toml(path: str | Path | File, kind: str | None = None) -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable or malformed file raises `InputError` naming it."""
    return parse_toml(read_text(path, kind=kind), str(path))


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """Parse TOML text; `source` names it in errors."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(source, f"not valid TOML: {exc}") from None


def check_bounds(
    doc: Any, bounds: dict[str, tuple[float, float]], source: str, *, upper_only: bool = False, path: str = ""
) -> None:
    """Every number in `doc` (tables, arrays of tables, lists of numbers) whose field name has a bound in
    `bounds` lies within it, else `InputError` naming the dotted field: one walk over a whole file
    (`labq.bounds.DEVICE` for device files). `upper_only`: only what is too large (or not finite), so a
    parser can first name a wrong sign in its own words, yet never compute with 1e308."""
    if isinstance(doc, dict):
        for key, value in doc.items():
            field = f"{path}.{key}" if path else str(key)
            if key in bounds and not isinstance(value, dict | list):
                _within(value, bounds[key], source, field, upper_only)
            elif key in bounds and isinstance(value, list) and not any(isinstance(v, dict) for v in value):
                for i, v in enumerate(value):
                    _within(v, bounds[key], source, f"{field}[{i}]", upper_only)
            else:
                check_bounds(value, bounds, source, upper_only=upper_only, path=field)
    elif isinstance(doc, list):
        for i, item in enumerate(doc):
            check_bounds(item, bounds, source, upper_only=upper_only, path=f"{path}[{i}]")


def _within(value: Any, bound: tuple[float, float], source: str, field: str, upper_only: bool) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return  # the parser names the wrong type
    lo, hi = bound
    if not math.isfinite(value) or value > hi or (not upper_only and value < lo):
        raise InputError(
            source, f"must be within [{lo:g}, {hi:g}] (what is physically meaningful), not {value!r}", field=field
        )


class Fields:
    """A view of one TOML table that validates as it reads and knows its dotted path for errors."""

    def __init__(self, data: dict[str, Any], source: str, path: str = "") -> None:
        if not isinstance(data, dict):
            raise InputError(source, "must be a table", field=path or None)
        self.data, self.source, self.path = data, source, path

    def _field(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str | None, problem: str) -> InputError:
        """An `InputError` for field `name` of this table (or the table itself if None)."""
        return InputError(self.source, problem, field=self._field(name) if name else (self.path or None))

    def has(self, name: str) -> bool:
        return name in self.data

    def keys(self) -> list[str]:
        return list(self.data)

    def reject_unknown(self, allowed: Sequence[str]) -> None:
        """Raise on any key not in `allowed`: a misspelt field must not be silently ignored."""
        for key in self.data:
            if key not in allowed:
                raise self.error(key, f"unknown field (expected one of: {', '.join(allowed)})")

    def raw(self, name: str, default: Any = _MISSING) -> Any:
        if name in self.data:
            return self.data[name]
        if default is _MISSING:
            raise self.error(name, "missing")
        return default

    def table(self, name: str, default: Any = _MISSING) -> Fields:
        value = self.raw(name, {} if default is not _MISSING else _MISSING)
        if not isinstance(value, dict):
            raise self.error(name, "must be a table")
        return Fields(value, self.source, self._field(name))

    def tables(self, name: str) -> Iterator[tuple[str, Fields]]:
        """The sub-tables of table `name`, as (key, Fields)."""
        parent = self.table(name)
        for key in parent.data:
            yield key, parent.table(key)

    def number(
        self,
        name: str,
        default: Any = _MISSING,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        minimum: float | None = None,
        maximum: float | None = None,
    ) -> float:
        value = self.raw(name, default)
        if value is None and default is None:
            return None  # type: ignore[return-value]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(name, f"must be a number, not {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(name, f"must be finite, not {value!r}")
        if positive and value <= 0:
            raise self.error(name, f"must be > 0, not {value:g}")
        if nonnegative and value < 0:
            raise self.error(name, f"must be >= 0, not {value:g}")
        if minimum is not None and value < minimum:
            raise self.error(name, f"must be >= {minimum:g}, not {value:g}")
        if maximum is not None and value > maximum:
            raise self.error(name, f"must be <= {maximum:g}, not {value:g}")
        return value

    def integer(
        self, name: str, default: Any = _MISSING, *, minimum: int | None = None, maximum: int | None = None
    ) -> int:
        value = self.raw(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"must be a whole number, not {value!r}")
        if minimum is not None and value < minimum:
            raise self.error(name, f"must be >= {minimum}, not {value}")
        if maximum is not None and value > maximum:
            raise self.error(name, f"must be <= {maximum}, not {value}")
        return value

    def string(self, name: str, default: Any = _MISSING, *, choices: Sequence[str] | None = None) -> str:
        value = self.raw(name, default)
        if value is None and default is None:
            return None  # type: ignore[return-value]
        if not isinstance(value, str):
            raise self.error(name, f"must be a string, not {value!r}")
        if choices is not None and value not in choices:
            raise self.error(name, f"must be one of {', '.join(choices)}, not {value!r}")
        return value

    def boolean(self, name: str, default: Any = _MISSING) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"must be true or false, not {value!r}")
        return value

    def numbers(self, name: str, default: Any = _MISSING) -> list[float]:
        value = self.raw(name, default)
        if not isinstance(value, list) or not value:
            raise self.error(name, "must be a non-empty list of numbers")
        out = []
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise self.error(f"{name}[{i}]", f"must be a finite number, not {v!r}")
            out.append(float(v))
        return out

    def strings(self, name: str, default: Any = _MISSING) -> list[str]:
        value = self.raw(name, default)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.error(name, "must be a list of strings")
        return list(value)

"""Seeded transport-level faults wrapped around an emulator: late, lost, garbled replies and a dropped link.

A bench file configures them per instrument (`[instruments.NAME.faults]`); `FaultyEmulator` keeps the
emulator interface (`feed`, `ready_at`, `reset_input`), so every transport carries faults the same way:

    reply_delay_s = 0.5             every reply held back this long (on the emulator's clock)
    reply_jitter_s = 0.1            plus a uniform extra delay up to this
    timeout_probability = 0.02      a reply is swallowed: the host times out
    drop_byte_probability = 0.001   each reply byte is lost
    corrupt_byte_probability = 0.001  each reply byte has one bit flipped
    disconnect_probability = 0.001  the link drops on a host write
    disconnect_after_writes = 40    the link drops on the 40th host write (once)
    down_s = 2.0                    after a drop, reconnecting fails for this long

Any other key of the table is an instrument-level fault (a gauge sensor error, a chamber alarm...) and is
handed to the emulator, which owns it. The random stream is seeded from the bench seed and the
instrument's name, so a faulty run repeats exactly.
"""

from __future__ import annotations

import random
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any


class LinkDown(ConnectionError):
    """The simulated link is gone (raised by `FaultyEmulator.feed`, mapped by each transport)."""


@dataclass(frozen=True)
class FaultSpec:
    """Transport-level faults of one instrument; all off by default."""

    reply_delay_s: float = 0.0
    reply_jitter_s: float = 0.0
    timeout_probability: float = 0.0
    drop_byte_probability: float = 0.0
    corrupt_byte_probability: float = 0.0
    disconnect_probability: float = 0.0
    disconnect_after_writes: int = 0  # 0: never
    down_s: float = 0.0

    @property
    def any(self) -> bool:
        return any(getattr(self, f.name) for f in fields(self))


TRANSPORT_FAULT_KEYS: tuple[str, ...] = tuple(f.name for f in fields(FaultSpec))
_PROBABILITIES = ("timeout_probability", "drop_byte_probability", "corrupt_byte_probability", "disconnect_probability")


def parse_faults(table: Any) -> tuple[FaultSpec, dict[str, Any]]:
    """Split a bench `faults` table (a `labq.config.Fields`) into transport faults and the emulator's own.

    Bad values raise `InputError` naming the dotted field.
    """
    values: dict[str, Any] = {}
    for key in TRANSPORT_FAULT_KEYS:
        if not table.has(key):
            continue
        if key == "disconnect_after_writes":
            values[key] = table.integer(key, minimum=0)
        elif key in _PROBABILITIES:
            values[key] = table.number(key, minimum=0.0, maximum=1.0)
        else:
            values[key] = table.number(key, nonnegative=True)
    others = {k: v for k, v in table.data.items() if k not in TRANSPORT_FAULT_KEYS}
    return FaultSpec(**values), others


def fault_seed(bench_seed: int, instrument: str) -> int:
    """A stable per-instrument seed (independent of Python's hash randomisation)."""
    return (int(bench_seed) * 1_000_003 + zlib.crc32(instrument.encode())) & 0xFFFFFFFF


class FaultyEmulator:
    """An emulator seen through a faulty link. Attributes it does not define come from the emulator."""

    def __init__(self, emulator: Any, spec: FaultSpec, seed: int) -> None:
        self.inner, self.spec = emulator, spec
        self.rng = random.Random(seed)
        self.writes = 0
        self.down_until_s: float | None = None  # clock time until which the link stays down
        self._held_until_s = 0.0
        self.log: list[tuple[float, str]] = []  # (clock time, fault) for tests and run notes

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    @property
    def clock(self) -> Any:
        return self.inner.clock

    @property
    def model(self) -> str:
        return self.inner.model

    @property
    def ready_at(self) -> float:
        return max(self.inner.ready_at, self._held_until_s)

    def reset_input(self) -> None:
        self.inner.reset_input()

    def _note(self, what: str) -> None:
        self.log.append((self.clock.now(), what))

    def check_connect(self) -> None:
        """Raise `LinkDown` while a dropped link is still down."""
        if self.down_until_s is not None and self.clock.now() < self.down_until_s:
            raise LinkDown(f"{self.inner.name}: link down for {self.down_until_s - self.clock.now():.3g} s more")
        self.down_until_s = None

    def _drop_link(self, why: str) -> None:
        self.down_until_s = self.clock.now() + self.spec.down_s
        self.inner.reset_input()
        self._note(f"disconnect ({why})")
        raise LinkDown(f"{self.inner.name}: connection lost ({why})")

    def feed(self, data: bytes) -> bytes:
        spec = self.spec
        self.check_connect()
        if data:
            self.writes += 1
            if spec.disconnect_after_writes and self.writes == spec.disconnect_after_writes:
                self._drop_link(f"write {self.writes}")
            if spec.disconnect_probability and self.rng.random() < spec.disconnect_probability:
                self._drop_link("random")
        out = self.inner.feed(data)
        if not out:
            return out
        if spec.timeout_probability and self.rng.random() < spec.timeout_probability:
            self._note(f"reply swallowed: {out[:40]!r}")
            return b""
        out = self._garble(out)
        delay = spec.reply_delay_s + (self.rng.uniform(0.0, spec.reply_jitter_s) if spec.reply_jitter_s else 0.0)
        if delay > 0:
            self._held_until_s = self.clock.now() + delay
        return out

    def _garble(self, out: bytes) -> bytes:
        p_drop, p_flip = self.spec.drop_byte_probability, self.spec.corrupt_byte_probability
        if not (p_drop or p_flip):
            return out
        garbled = bytearray()
        for byte in out:
            if p_drop and self.rng.random() < p_drop:
                self._note("byte dropped")
                continue
            if p_flip and self.rng.random() < p_flip:
                byte ^= 1 << self.rng.randrange(8)
                self._note("byte corrupted")
            garbled.append(byte)
        return bytes(garbled)


def with_faults(emulator: Any, spec: FaultSpec, seed: int) -> Any:
    """The emulator itself if `spec` has no fault, else wrapped in a `FaultyEmulator`."""
    return FaultyEmulator(emulator, spec, seed) if spec.any else emulator


def spec_from_mapping(values: Mapping[str, Any]) -> FaultSpec:
    """A `FaultSpec` from plain keyword values (tests, benchmarks)."""
    return FaultSpec(**dict(values))

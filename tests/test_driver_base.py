"""The shared driver base: strict parsers, declarative controls, limits before writes, retries.

`FakeLink` is the tiny scripted transport the driver tests share: it records every byte the driver sends
and plays back canned replies (or faults), with the real `Link.transact` retry loop on a virtual clock.
It is deliberately not the emulator, so a driver and its emulator cannot share one misunderstanding.
"""

from __future__ import annotations

import contextlib
from collections import deque
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from labq.drivers.instrument import (
    Driver,
    MalformedReply,
    choose_index,
    control,
    indexed,
    parse_float,
    parse_floats,
    parse_int,
    parse_text,
)
from labq.drivers.link import Link, RetryPolicy

from labq.clock import VirtualClock
from labq.errors import DisconnectedError, InstrumentTimeout, LimitError, ProtocolError
from labq.limits import Limits


class FakeLink(Link):
    """A VISA-like link over a script of `(sent_bytes, reply)` pairs, checked in order.

    `reply` is a `str` (a text reply), `bytes` (a raw IEEE block for `query_float64_block`), `None`
    (a write: no reply) or an exception instance (raised as the fault the wire would give).
    """

    def __init__(self, script: list[tuple[bytes, Any]], *, attempts: int = 3) -> None:
        super().__init__("fake", VirtualClock(), RetryPolicy(attempts=attempts, backoff_s=0.01), 1.0)
        self.script: deque[tuple[bytes, Any]] = deque(script)
        self.sent: list[bytes] = []
        self.reconnects = 0

    def _next(self, wire: bytes, expect_reply: bool) -> Any:
        self.sent.append(wire)
        assert self.script, f"unexpected {wire!r}: the script is finished"
        expected, reply = self.script.popleft()
        assert wire == expected, f"sent {wire!r}, the manual's exchange is {expected!r}"
        if isinstance(reply, Exception):
            raise reply
        assert (reply is not None) == expect_reply, f"{wire!r}: reply {reply!r} does not fit the call"
        return reply

    def write(self, command: str) -> None:
        self._next(command.encode("ascii") + b"\n", expect_reply=False)

    def query(self, command: str) -> str:
        reply = self._next(command.encode("ascii") + b"\n", expect_reply=True)
        return reply.strip() if isinstance(reply, str) else reply.decode("ascii")

    def query_float64_block(self, command: str, *, big_endian: bool = False) -> np.ndarray:
        from pyvisa.util import from_ieee_block

        raw = self._next(command.encode("ascii") + b"\n", expect_reply=True)
        if not raw.endswith(b"\n"):
            raise ProtocolError(self.name, command.encode(), raw, "block without its terminator")
        try:
            return np.asarray(from_ieee_block(raw[:-1], "d", big_endian, list), dtype=float)
        except ValueError as exc:
            raise ProtocolError(self.name, command.encode(), raw, f"bad binary block: {exc}") from None

    def open(self) -> None:
        self.reconnects += 1

    def close(self) -> None:
        pass

    @property
    def done(self) -> bool:
        return not self.script


class Toy(Driver):
    """A two-setting instrument in the SR830's dialect, to exercise the helpers."""

    model = "TOY"
    frequency_hz = control("FREQ?", "FREQ {:.6e}", parse_float, (1e-3, 102e3), limit="frequency_hz")
    slope_db = indexed("OFSL?", "OFSL {:d}", (6, 12, 18, 24), rounding="exact")
    time_constant_s = indexed("OFLT?", "OFLT {:d}", (1e-3, 3e-3, 10e-3, 30e-3, 100e-3))
    snapshot_fields = ("frequency_hz", "slope_db")


def toy(script: list[tuple[bytes, Any]], **limits: Any) -> tuple[Toy, FakeLink]:
    link = FakeLink(script)
    return Toy(link, name="toy", limits=limits), link


# ----------------------------------------------------------------------------------------- parsers


def test_parsers_accept_the_manuals_forms() -> None:
    assert parse_float("-1.01026") == -1.01026  # SR830 OUTP? reply (docs/instruments/sr830.md)
    assert parse_float("+7.654321e-009\n") == 7.654321e-9
    assert parse_int("14") == 14  # pymeasure SR830 test: ("SENS?", "14")
    assert parse_floats("0.951359,0.0253297,1000.00", 3) == [0.951359, 0.0253297, 1000.0]  # SNAP? 1,2,9
    assert parse_floats("-1.234567e-009,+7.654321e-009,", trailing_comma=True) == [-1.234567e-9, 7.654321e-9]
    assert parse_text("Stanford_Research_Systems,SR830,s/n12345,ver1.07").startswith("Stanford")


@pytest.mark.parametrize(
    ("parser", "reply"),
    [
        (parse_float, ""),
        (parse_float, "1.0e-3,"),
        (parse_float, "nan"),
        (parse_float, "inf"),
        (parse_float, "1e999"),
        (parse_int, "14.0"),
        (parse_int, "SENS"),
        (lambda r: parse_floats(r, 2), "1.0e-3,"),  # the STYLE.md example of a cut SNAP? reply
        (lambda r: parse_floats(r, 2), "1,2,3"),
        (lambda r: parse_floats(r, trailing_comma=True), "1,2"),
        (parse_text, "\x15"),
        (parse_text, ""),
    ],
)
def test_parsers_reject_garbage_with_the_typed_error(parser: Any, reply: str) -> None:
    with pytest.raises(MalformedReply):
        parser(reply)


@given(st.text())
def test_parse_float_lets_nothing_but_protocol_error_escape(reply: str) -> None:
    with contextlib.suppress(ProtocolError):
        assert np.isfinite(parse_float(reply))


@given(st.text())
def test_parse_int_lets_nothing_but_protocol_error_escape(reply: str) -> None:
    with contextlib.suppress(ProtocolError):
        assert isinstance(parse_int(reply), int)


@given(st.text(), st.one_of(st.none(), st.integers(0, 8)), st.booleans())
def test_parse_floats_lets_nothing_but_protocol_error_escape(reply: str, n: int | None, comma: bool) -> None:
    try:
        values = parse_floats(reply, n, trailing_comma=comma)
        assert n is None or len(values) == n
    except ProtocolError:
        pass


@given(st.text())
def test_parse_text_lets_nothing_but_protocol_error_escape(reply: str) -> None:
    with contextlib.suppress(ProtocolError):
        assert parse_text(reply)


@given(st.lists(st.floats(-1e30, 1e30), min_size=1, max_size=6))
def test_parse_floats_reads_back_what_an_instrument_prints(values: list[float]) -> None:
    text = ",".join(f"{v:+.6e}" for v in values)
    assert parse_floats(text, len(values)) == [float(f"{v:+.6e}") for v in values]


# ----------------------------------------------------------------------------------------- controls


def test_control_reads_and_writes_the_manuals_bytes() -> None:
    drv, link = toy([(b"FREQ?\n", "1000.00"), (b"FREQ 4.000000e+03\n", None)])
    assert drv.frequency_hz == 1000.0
    drv.frequency_hz = 4e3
    assert link.done


def test_out_of_range_is_refused_before_anything_is_written() -> None:
    drv, link = toy([], frequency_hz=Limits("frequency_hz", 100.0, 10e3))
    with pytest.raises(LimitError, match="outside the limits"):
        drv.frequency_hz = 20e3  # inside the SR830's range, outside the bench's
    with pytest.raises(LimitError, match="instrument's range"):
        Toy(FakeLink([]), name="toy").frequency_hz = 200e3
    with pytest.raises(LimitError):
        drv.frequency_hz = float("nan")
    assert link.sent == []


def test_bench_limits_may_be_given_as_pairs() -> None:
    drv, link = toy([], frequency_hz=[10.0, 1e3], ramp_c_per_min=3.0)
    with pytest.raises(LimitError):
        drv.frequency_hz = 2e3
    assert link.sent == []


def test_indexed_maps_indices_and_picks_the_nearest_setting() -> None:
    drv, link = toy([(b"OFLT?\n", "2"), (b"OFLT 3\n", None), (b"OFSL 3\n", None), (b"OFSL?\n", "1")])
    assert drv.time_constant_s == 10e-3
    drv.time_constant_s = 25e-3  # nearest in log scale: 30 ms
    drv.slope_db = 24
    assert drv.slope_db == 12
    assert link.done


def test_an_index_outside_the_table_is_a_protocol_error() -> None:
    drv, _ = toy([(b"OFLT?\n", "7")] * 3)
    with pytest.raises(ProtocolError, match="index 7"):
        _ = drv.time_constant_s


def test_choose_index_roundings() -> None:
    table = (1.0, 2.0, 5.0, 10.0)
    assert choose_index(table, 3.0, "up") == 2
    assert choose_index(table, 3.0, "down") == 1
    assert choose_index(table, 2.0, "up") == 1  # an exact match is not rounded up
    assert choose_index(table, 4.0, "nearest") == 2
    with pytest.raises(LimitError):
        choose_index(table, 11.0, "up")
    with pytest.raises(LimitError):
        choose_index(table, 0.5, "down")
    with pytest.raises(LimitError):
        choose_index((6, 12), 7, "exact")


# ----------------------------------------------------------------------------------------- faults


def test_a_garbled_reply_is_retried_and_never_returned() -> None:
    drv, link = toy([(b"FREQ?\n", "1.0e-3,"), (b"FREQ?\n", "1000.00")])
    assert drv.frequency_hz == 1000.0
    assert link.faults == ["ProtocolError: not a number: sent b'FREQ?', got b'1.0e-3,'"]


def test_persistent_garbage_raises_a_protocol_error_naming_the_instrument_and_bytes() -> None:
    drv, link = toy([(b"FREQ?\n", "\x15")] * 3)
    with pytest.raises(ProtocolError) as info:
        _ = drv.frequency_hz
    assert info.value.instrument == "toy"
    assert info.value.sent == b"FREQ?" and info.value.got == b"\x15"
    assert link.done


def test_timeouts_back_off_on_the_clock_then_raise() -> None:
    timeout = InstrumentTimeout("toy", "no reply")
    drv, _link = toy([(b"FREQ?\n", timeout)] * 3)
    with pytest.raises(InstrumentTimeout):
        _ = drv.frequency_hz
    assert drv.clock.now() == pytest.approx(0.01 + 0.02)  # the two back-offs, on the virtual clock


def test_a_disconnect_reconnects_and_carries_on() -> None:
    drv, link = toy([(b"FREQ?\n", DisconnectedError("toy", "reset")), (b"FREQ?\n", "2.5e3")])
    assert drv.frequency_hz == 2500.0
    assert link.reconnects == 1


def test_snapshot_records_identity_and_settings() -> None:
    drv, _ = toy([(b"*IDN?\n", "LabQ,TOY,1,1.0"), (b"FREQ?\n", "1000.00"), (b"OFSL?\n", "3")])
    snap = drv.snapshot()
    assert snap["idn"] == "LabQ,TOY,1,1.0" and snap["frequency_hz"] == 1000.0 and snap["slope_db"] == 24


# ----------------------------------------------------------------------------------------- roles


def _role_methods(role: type) -> dict[str, Any]:
    import inspect

    return {
        name: inspect.signature(getattr(role, name))
        for name in dir(role)
        if not name.startswith("_") and callable(getattr(role, name, None))
    }


def test_every_driver_conforms_to_a_role_by_signature() -> None:
    """Each registered driver implements every method of one role with the role's parameters
    (names, kinds, keyword-only-ness): `isinstance` on a runtime Protocol checks only that names exist."""
    import importlib
    import inspect

    from labq.drivers import DRIVERS, driver_class

    from labq import roles

    role_types = [roles.ResonanceProbe, roles.TemperatureChamber, roles.PressureGauge, roles.PressureController]
    for key in DRIVERS:
        module = DRIVERS[key].partition(":")[0]
        try:
            importlib.import_module(module)
        except ModuleNotFoundError:
            continue  # a driver still being written by another engineer
        cls = driver_class(key)
        matched = [r for r in role_types if all(hasattr(cls, m) for m in _role_methods(r))]
        assert matched, f"{key}: {cls.__name__} implements no role"
        role = matched[0]
        for name, expected in _role_methods(role).items():
            got = inspect.signature(getattr(cls, name))
            want = [(p.name, p.kind) for p in expected.parameters.values()]
            have = [
                (p.name, p.kind)
                for p in got.parameters.values()
                if p.default is inspect.Parameter.empty or p.name in expected.parameters
            ]
            assert have == want, f"{key}: {cls.__name__}.{name}{got} does not match {role.__name__}{expected}"


def test_drivers_are_built_the_bench_way() -> None:
    """`cls(link, *, name, clock, limits, **options)`: every option is keyword-only (labq.bench checks them)."""
    import inspect

    from labq.drivers.keysight_e5061b import E5061B
    from labq.drivers.srs_sr830 import SR830

    for cls in (SR830, E5061B):
        params = list(inspect.signature(cls).parameters.values())
        assert params[0].name == "link" and params[0].kind is inspect.Parameter.POSITIONAL_OR_KEYWORD
        assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in params[1:])
        assert {"name", "clock", "limits"} <= {p.name for p in params}

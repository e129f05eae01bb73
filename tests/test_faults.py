"""Injected transport faults, seeded, and what the link layer makes of them: a retry, a reconnect, or a
clear typed error within a bounded time -- never a hang, never an untyped exception."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from labq.drivers.instrument import Driver, control, parse_float
from labq.drivers.link import RetryPolicy, SerialLink, VisaLink
from labq.sim_instruments.emulators.base import LineEmulator
from labq.sim_instruments.transports import registry
from labq.sim_instruments.transports.faults import FaultSpec, FaultyEmulator, LinkDown, parse_faults
from labq.sim_instruments.transports.tcp import TcpLab

from labq.clock import ScaledClock, VirtualClock
from labq.config import Fields
from labq.errors import DisconnectedError, InputError, InstrumentError, InstrumentTimeout

RETRY = RetryPolicy(attempts=3, backoff_s=0.05)
TIMEOUT_S = 1.0
# one exchange: three tries, the back-offs, and VisaLink.clear_input's 8 reads of 50 ms after each fault
BOUND_S = RETRY.worst_case_s(TIMEOUT_S) + 3 * 8 * 0.05 + 0.1


class Meter(LineEmulator):
    model = "METER"

    def handle(self, line):
        if line == "*IDN?":
            return "LabQ,METER,0001,1.0"
        if line == "VOLT?":
            return "1.250000e+00"
        return None


class MeterDriver(Driver):
    volts = control("VOLT?", None, parse_float)


def faulty(lab, seed=7, **faults):
    return FaultyEmulator(Meter(lab, "meter"), FaultSpec(**faults), seed)


@pytest.fixture
def lab():
    return SimpleNamespace(clock=VirtualClock())


def visa_driver(lab, emulator, resource="GPIB0::21::INSTR"):
    endpoint = registry.register_visa(resource, emulator)
    link = VisaLink(resource, name="meter", clock=lab.clock, visa_library="@labq", timeout_s=TIMEOUT_S, retry=RETRY)
    return MeterDriver(link, name="meter", clock=lab.clock), endpoint


@pytest.fixture
def cleanup():
    endpoints = []
    yield endpoints
    for e in endpoints:
        registry.unregister(e)


def test_fault_table_splits_transport_faults_from_the_instruments_own():
    table = Fields(
        {"timeout_probability": 0.1, "down_s": 2, "sensor_error": [10.0, 20.0]},
        "bench.toml",
        "instruments.gauge.faults",
    )
    spec, own = parse_faults(table)
    assert spec == FaultSpec(timeout_probability=0.1, down_s=2.0)
    assert own == {"sensor_error": [10.0, 20.0]}
    with pytest.raises(InputError, match=r"bench.toml: instruments.gauge.faults.timeout_probability: must be <= 1"):
        parse_faults(Fields({"timeout_probability": 1.5}, "bench.toml", "instruments.gauge.faults"))
    with pytest.raises(InputError, match="disconnect_after_writes: must be a whole number"):
        parse_faults(Fields({"disconnect_after_writes": 2.5}, "bench.toml", "instruments.gauge.faults"))


def test_faults_repeat_exactly_with_the_same_seed(lab):
    def run(seed):
        emulator = faulty(lab, seed, corrupt_byte_probability=0.05, timeout_probability=0.1)
        return [emulator.feed(b"VOLT?\n") for _ in range(300)]

    assert run(1) == run(1)
    assert run(1) != run(2)
    assert len(set(run(1))) > 2  # clean, swallowed, and garbled replies all occur


def test_a_swallowed_reply_ends_in_a_typed_timeout_within_the_bound(lab, cleanup):
    driver, endpoint = visa_driver(lab, faulty(lab, timeout_probability=1.0))
    cleanup.append(endpoint)
    t0 = lab.clock.now()
    with pytest.raises(InstrumentTimeout, match="meter: no reply to 'VOLT\\?'"):
        _ = driver.volts
    assert 3 * TIMEOUT_S <= lab.clock.now() - t0 <= BOUND_S
    assert len(driver.link.faults) == RETRY.attempts


def test_occasional_timeouts_are_retried_transparently(lab, cleanup):
    driver, endpoint = visa_driver(lab, faulty(lab, seed=3, timeout_probability=0.3))
    cleanup.append(endpoint)
    values = []
    for _ in range(60):
        try:
            values.append(driver.volts)
        except InstrumentTimeout:
            values.append(None)  # three swallowed replies in a row: p = 0.027 per reading
    assert values.count(1.25) >= 50
    assert any(f.startswith("InstrumentTimeout") for f in driver.link.faults)


@pytest.mark.filterwarnings("ignore:read string doesn't end with termination characters")
@pytest.mark.parametrize("faults", [
    {"corrupt_byte_probability": 0.05},
    {"drop_byte_probability": 0.05},
    {"corrupt_byte_probability": 1.0},
    {"drop_byte_probability": 1.0},
])  # fmt: skip
def test_garbled_replies_give_values_or_typed_errors_never_anything_else(lab, cleanup, faults):
    driver, endpoint = visa_driver(lab, faulty(lab, seed=11, **faults))
    cleanup.append(endpoint)
    outcomes = []
    for _ in range(40):
        t0 = lab.clock.now()
        try:
            outcomes.append(driver.volts)
        except InstrumentError as exc:  # ProtocolError or InstrumentTimeout, naming the instrument
            assert str(exc).startswith("meter: ")
            outcomes.append(type(exc).__name__)
        assert lab.clock.now() - t0 <= BOUND_S
    if max(faults.values()) < 1.0:
        assert outcomes.count(1.25) >= 20
    else:
        assert 1.25 not in outcomes
    assert driver.link.faults  # the link saw (and logged) the faults


@pytest.mark.parametrize("transport", ["visa", "serial"])
def test_a_dropped_link_is_reconnected_and_the_exchange_retried(lab, cleanup, transport):
    emulator = faulty(lab, disconnect_after_writes=3)
    if transport == "visa":
        driver, endpoint = visa_driver(lab, emulator)
    else:
        endpoint = registry.register_serial("faultymeter", emulator)
        url = "labqsim://faultymeter"
        link = SerialLink(url, name="meter", clock=lab.clock, timeout_s=TIMEOUT_S, retry=RETRY, read_termination="\n")
        driver = MeterDriver(link, name="meter", clock=lab.clock)
    cleanup.append(endpoint)
    assert [driver.volts for _ in range(5)] == [1.25] * 5  # the third write dropped the link
    assert any(f.startswith("disconnect") for f in driver.link.faults)
    assert emulator.log and "disconnect" in emulator.log[0][1]


def test_a_link_that_stays_down_is_a_typed_disconnect_within_the_bound(lab, cleanup):
    driver, endpoint = visa_driver(lab, faulty(lab, disconnect_after_writes=1, down_s=60.0))
    cleanup.append(endpoint)
    t0 = lab.clock.now()
    with pytest.raises(DisconnectedError, match="meter"):
        _ = driver.volts
    assert lab.clock.now() - t0 <= BOUND_S
    assert any(f.startswith("reconnect failed") for f in driver.link.faults)
    lab.clock.advance(60.0)  # the instrument is back: the next exchange reconnects
    assert driver.volts == 1.25


def test_a_late_reply_within_the_timeout_costs_its_delay(lab, cleanup):
    driver, endpoint = visa_driver(lab, faulty(lab, reply_delay_s=0.4))
    cleanup.append(endpoint)
    t0 = lab.clock.now()
    assert driver.volts == 1.25
    assert lab.clock.now() - t0 >= 0.4
    assert not driver.link.faults


def test_a_reply_later_than_the_timeout_is_a_typed_timeout(lab, cleanup):
    driver, endpoint = visa_driver(lab, faulty(lab, reply_delay_s=5.0))
    cleanup.append(endpoint)
    with pytest.raises(InstrumentTimeout):
        _ = driver.volts


def test_link_down_while_down_refuses_new_connections(lab):
    emulator = faulty(lab, disconnect_after_writes=1, down_s=2.0)
    with pytest.raises(LinkDown):
        emulator.feed(b"VOLT?\n")
    with pytest.raises(LinkDown):
        emulator.check_connect()
    lab.clock.advance(2.0)
    emulator.check_connect()
    assert emulator.feed(b"VOLT?\n") == b"1.250000e+00\n"


def test_over_tcp_a_dropped_connection_is_reconnected():
    lab = SimpleNamespace(clock=ScaledClock(50.0))
    emulator = faulty(lab, disconnect_after_writes=2)
    with TcpLab({"meter": (emulator, 0)}) as server:
        url = f"socket://127.0.0.1:{server.ports['meter']}"
        link = SerialLink(url, name="meter", clock=lab.clock, timeout_s=1.0, retry=RETRY, read_termination="\n")
        driver = MeterDriver(link, name="meter", clock=lab.clock)
        try:
            assert [driver.volts for _ in range(4)] == [1.25] * 4
        finally:
            link.close()
    assert any(f.startswith(("disconnect", "InstrumentTimeout")) for f in link.faults)


def test_over_tcp_pyvisa_py_a_closed_connection_is_a_disconnect_and_reconnects():
    # pyvisa-py reports a peer's EOF only as a timeout; VisaLink tells the two apart and reconnects.
    lab = SimpleNamespace(clock=ScaledClock(50.0))
    emulator = faulty(lab, disconnect_after_writes=2)
    with TcpLab({"meter": (emulator, 0)}) as server:
        resource = f"TCPIP0::127.0.0.1::{server.ports['meter']}::SOCKET"
        link = VisaLink(resource, name="meter", clock=lab.clock, timeout_s=0.5, retry=RETRY)
        driver = MeterDriver(link, name="meter", clock=lab.clock)
        try:
            assert [driver.volts for _ in range(4)] == [1.25] * 4
        finally:
            link.close()
    assert link.faults == ["disconnect: 'VOLT?': the instrument closed the connection"]

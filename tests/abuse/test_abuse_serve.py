"""`labq sim serve` under abuse: garbage, 10 MB lines, 200 connections, clients that never read or vanish.

The server (`TcpLab`) runs in process over the simulated lab of `data/benches/sim_tcp.toml` (plus an Espec
controller), on a scaled clock, with every instrument on a free loopback port. Each case asserts that
every other instrument keeps answering while one is abused, that input buffers stay bounded, and that an
over-long line is reported the instrument's own way. Seeded; each case takes a few seconds. The latency
figures are printed by `benchmarks/serve_abuse.py`, not asserted here.
"""

from __future__ import annotations

import random
import socket
import struct
import threading
import time
from collections.abc import Iterator
from types import SimpleNamespace

import pytest
from abuse_support import REPO

from labq.clock import ScaledClock

SCALE = 5.0  # lab seconds per wall second
ESPEC = """
[instruments.espec]
driver = "espec"
role = "other"
port = "socket://127.0.0.1:0"
"""
REPLY_TIMEOUT_S = 5.0  # a liveness bound, far above any reply's latency (the flood froze minutes before)
MB10 = 10 * 1024 * 1024


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimpleNamespace]:
    from labq.sim_instruments.transports.tcp import TcpLab

    from labq.bench import build_emulators, load_bench

    bench = tmp_path_factory.mktemp("serve") / "serve.toml"
    bench.write_text((REPO / "data/benches/sim_tcp.toml").read_text() + ESPEC)
    _world, emulators = build_emulators(load_bench(bench), ScaledClock(SCALE))
    # A continuously sweeping ENA steps the world at every sweep point, which at this scale costs more
    # CPU than the wall time it covers on a loaded 2-core machine (docs/reliability.md): hold it.
    emulators["vna1"].feed(b":INIT1:CONT OFF\n")
    server = TcpLab({name: (emulator, 0) for name, emulator in emulators.items()})
    ports = server.start()
    yield SimpleNamespace(server=server, ports=ports, emulators=emulators)
    server.close()


class Client:
    """One raw TCP client of one instrument: `ask(line)` sends it and reads one reply line."""

    def __init__(self, port: int, end: bytes = b"\n", sock: socket.socket | None = None) -> None:
        self.sock = sock or socket.create_connection(("127.0.0.1", port), timeout=REPLY_TIMEOUT_S)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(REPLY_TIMEOUT_S)
        self.end, self.rest = end, b""

    def ask(self, data: bytes) -> bytes:
        self.sock.sendall(data)
        return self.line()

    def line(self) -> bytes:
        while self.end not in self.rest:
            chunk = self.sock.recv(65536)
            assert chunk, "the server closed the connection"
            self.rest += chunk
        line, _, self.rest = self.rest.partition(self.end)
        return line

    def close(self) -> None:
        self.sock.close()


def modbus(frame_hex: str) -> bytes:
    from labq.sim_instruments.emulators.watlow_f4 import crc16_modbus

    frame = bytes.fromhex(frame_hex)
    return frame + crc16_modbus(frame)


def read_pv(port: int) -> bytes:
    """The F4's register 100 over a fresh connection (after a silent gap, as a host's retry would)."""
    with socket.create_connection(("127.0.0.1", port), timeout=REPLY_TIMEOUT_S) as sock:
        sock.sendall(modbus("01 03 00 64 00 01"))
        reply = b""
        while len(reply) < 7:
            chunk = sock.recv(64)
            assert chunk
            reply += chunk
    return reply


def every_instrument_answers(lab: SimpleNamespace) -> None:
    """A fresh connection to each instrument gets its identity (or, for the F4, register 100)."""
    p = lab.ports
    for name, query in (("lockin1", b"*IDN?\n"), ("vna1", b"*IDN?\n"), ("valve", b"*IDN?\n")):
        client = Client(p[name])
        assert client.ask(query), name
        client.close()
    gauge = Client(p["gauge"], end=b"\r\n")
    gauge.sock.sendall(b"\x03")  # ETX: ends a power-up stream and clears the input
    assert gauge.ask(b"TID\r\n\x05").endswith(b"\x06") or gauge.line()  # ACK, then the data on ENQ
    gauge.close()
    espec = Client(p["espec"], end=b"\r\n")
    assert espec.ask(b"ROM?\r\n")
    espec.close()
    assert read_pv(p["chamber"])[:3] == bytes.fromhex("01 03 02")


def answers_meanwhile(port: int, busy: threading.Event, count: int = 5) -> int:
    """While `busy` is set, keep asking the SR830 on `port` for its identity; how many answers came."""
    client, answered = Client(port), 0
    try:
        while busy.is_set() or answered < count:
            assert client.ask(b"*IDN?\n").startswith(b"Stanford_Research_Systems,SR830")
            answered += 1
    finally:
        client.close()
    return answered


def flood(port: int, data: bytes, chunk: int = 65536) -> None:
    with socket.create_connection(("127.0.0.1", port), timeout=30.0) as sock:
        for start in range(0, len(data), chunk):
            sock.sendall(data[start : start + chunk])
        time.sleep(0.2)  # let the server take the last of it before the connection closes


def test_garbage_into_every_instrument_while_the_sr830_keeps_answering(lab: SimpleNamespace) -> None:
    rng = random.Random(15)
    garbage = {name: rng.randbytes(65536) for name in lab.ports if name != "lockin1"}
    busy = threading.Event()
    busy.set()
    floods = [threading.Thread(target=flood, args=(lab.ports[n], g)) for n, g in garbage.items()]
    for thread in floods:
        thread.start()
    result: list[int] = []
    asker = threading.Thread(target=lambda: result.append(answers_meanwhile(lab.ports["lockin1"], busy)))
    asker.start()
    for thread in floods:
        thread.join(timeout=60)
    busy.clear()
    asker.join(timeout=30)
    assert result and result[0] >= 5
    every_instrument_answers(lab)


@pytest.mark.parametrize("name", ["lockin1", "vna1", "valve", "espec", "gauge", "chamber"])
def test_a_10_mb_line_without_terminator_is_bounded_and_discarded(lab: SimpleNamespace, name: str) -> None:
    emulator = lab.emulators[name]
    busy = threading.Event()
    busy.set()
    result: list[int] = []
    other = "vna1" if name == "lockin1" else "lockin1"
    if other == "lockin1":
        asker = threading.Thread(target=lambda: result.append(answers_meanwhile(lab.ports["lockin1"], busy)))
        asker.start()
    line = b"A" * MB10 if name != "chamber" else random.Random(15).randbytes(MB10)  # RTU has no lines
    with socket.create_connection(("127.0.0.1", lab.ports[name]), timeout=30.0) as sock:
        if name in ("lockin1", "vna1", "valve"):
            sock.sendall(b"*CLS\n")  # no error left from an earlier case
        for start in range(0, len(line), 65536):
            sock.sendall(line[start : start + 65536])
        if name == "chamber":
            time.sleep(0.3)
            with lab.server.lock:  # not in the middle of a feed
                assert len(emulator._buffer) <= 264  # one function-16 frame's worth at most
            return_to_answers = read_pv(lab.ports["chamber"])
            assert return_to_answers[:3] == bytes.fromhex("01 03 02")
        elif name == "gauge":
            sock.sendall(b"\r\n")
            time.sleep(0.3)
            with lab.server.lock:
                assert len(emulator._line) <= 80
        else:
            sock.sendall(b"\n")
            time.sleep(0.3)
            with lab.server.lock:
                assert emulator.buffered_bytes <= emulator.max_input_bytes
            _check_overflow_reported(lab, name, sock)
    busy.clear()
    if other == "lockin1":
        asker.join(timeout=30)
        assert result and result[0] >= 5


def _check_overflow_reported(lab: SimpleNamespace, name: str, sock: socket.socket) -> None:
    """The discarded line is reported the instrument's way, on the same connection."""
    client = Client(lab.ports[name], end=b"\r\n" if name == "espec" else b"\n", sock=sock)
    if name == "lockin1":
        assert int(client.ask(b"*ESR? 0\n")) == 1  # INP: input queue overflow (the manual's bit 0)
    elif name in ("vna1", "valve"):
        errors = []
        while not (reply := client.ask(b":SYST:ERR?\n")).startswith((b"+0", b"0")):
            errors.append(reply)
        assert any(b"-223" in e for e in errors), errors  # Too much data
    else:
        assert client.rest.startswith(b"NA:CMD ERR") or client.line() == b"NA:CMD ERR"


def test_200_simultaneous_connections_leave_the_others_answering(lab: SimpleNamespace) -> None:
    baseline = sum(t.is_alive() for t in lab.server._threads)
    busy = threading.Event()
    busy.set()
    result: list[int] = []
    asker = threading.Thread(target=lambda: result.append(answers_meanwhile(lab.ports["lockin1"], busy)))
    asker.start()
    targets = ["chamber", "gauge", "valve", "vna1", "espec"]
    socks = []
    for i in range(200):
        sock = socket.create_connection(("127.0.0.1", lab.ports[targets[i % len(targets)]]), timeout=10.0)
        sock.sendall(b"*IDN?\n" if i % 3 else b"\x00garbage")
        socks.append(sock)
    time.sleep(0.5)
    for sock in socks:
        sock.close()
    busy.clear()
    asker.join(timeout=30)
    assert result and result[0] >= 5
    every_instrument_answers(lab)
    deadline = time.monotonic() + 5.0
    while sum(t.is_alive() for t in lab.server._threads) > baseline + 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert sum(t.is_alive() for t in lab.server._threads) <= baseline + 1  # no thread left per connection
    assert len(lab.server._threads) <= baseline + 8  # and none remembered


def test_a_client_that_never_reads_blocks_only_itself(lab: SimpleNamespace) -> None:
    lab.server.send_timeout_s = 0.5
    try:
        with socket.create_connection(("127.0.0.1", lab.ports["vna1"]), timeout=10.0) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            query = b":SENS1:FREQ:DATA?\n" * 256
            sent, dropped = 0, False
            sock.settimeout(0.5)
            while sent < 4000 and not dropped:  # queries whose replies nobody reads
                try:
                    sock.sendall(query)
                    sent += 1
                except (TimeoutError, OSError):
                    dropped = True  # the server stopped reading (its send is blocked), or dropped us
                client = Client(lab.ports["lockin1"])
                assert client.ask(b"*IDN?\n").startswith(b"Stanford")  # the world lock is free
                client.close()
            assert dropped
        every_instrument_answers(lab)
    finally:
        lab.server.send_timeout_s = 10.0


def test_a_client_that_vanishes_mid_line_frees_its_instrument(lab: SimpleNamespace) -> None:
    for _ in range(20):  # half a command, then a reset (no FIN): the peer is gone
        sock = socket.create_connection(("127.0.0.1", lab.ports["lockin1"]), timeout=5.0)
        sock.sendall(b"*ID")
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        sock.close()
    silent = socket.create_connection(("127.0.0.1", lab.ports["vna1"]), timeout=5.0)  # connects, says nothing
    try:
        client = Client(lab.ports["lockin1"])
        assert client.ask(b"*IDN?\n").startswith(b"Stanford")  # no half command left over
        client.close()
    finally:
        silent.close()
    every_instrument_answers(lab)


def test_the_gauge_streams_after_com_over_tcp(lab: SimpleNamespace) -> None:
    """The server polls an idle line for the connection's whole life: `COM,1` (one line per lab second)
    streams after the client has spoken (before the fix nothing came after the ACK)."""
    gauge = Client(lab.ports["gauge"], end=b"\r\n")
    try:
        gauge.sock.sendall(b"\x03")
        assert gauge.ask(b"COM,1\r\n").endswith(b"\x06")
        lines = [gauge.line() for _ in range(3)]  # about 0.6 s of wall time at scale 5
        assert all(line.count(b",") >= 1 and b"E" in line for line in lines), lines
    finally:
        gauge.sock.sendall(b"\x03")
        gauge.close()


def test_a_reply_held_by_wai_arrives_over_tcp(lab: SimpleNamespace) -> None:
    """`*WAI` holds the rest of the message until the triggered sweep ends; an idle poll then sends it."""
    vna = Client(lab.ports["vna1"])
    try:
        vna.sock.sendall(b":SENS1:SWE:POIN 5;:SENS1:SWE:TIME:AUTO OFF;:SENS1:SWE:TIME 2\n")
        clock = lab.emulators["vna1"].clock
        start_s = clock.now()
        assert vna.ask(b":INIT1;:TRIG:SING;*WAI;:SENS1:SWE:POIN?\n") == b"5"
        assert clock.now() - start_s >= 2.0  # answered after the sweep, not before
    finally:
        vna.sock.sendall(b":SENS1:SWE:TIME:AUTO ON\n")
        vna.close()

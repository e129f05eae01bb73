"""The loopback TCP server: one port per emulator, reached by pyvisa-py and pyserial like a LAN bench."""

from __future__ import annotations

import contextlib
import socket
from types import SimpleNamespace

import pytest
import pyvisa
import serial
from labq.sim_instruments.emulators.base import Emulator, LineEmulator
from labq.sim_instruments.transports.tcp import TcpLab

from labq.clock import ScaledClock


class Scpi(LineEmulator):
    model = "SCPI-TEST"

    def handle(self, line):
        if line == "*IDN?":
            return "LabQ,SCPI-TEST,0,1"
        if line.startswith("WAIT? "):
            self.busy_for(float(line[6:]))
            self.replied_at = self.ready_at
            return "DONE"
        if line == "PART?":
            return "PART"
        return None


class Beacon(Emulator):
    """Sends one line per lab second, unprompted."""

    def __init__(self, lab, name, **options):
        super().__init__(lab, name, **options)
        self.next_s = self.clock.now() + 0.5

    def feed(self, data):
        out = b""
        while self.next_s <= self.clock.now():
            out += b"tick\r\n"
            self.next_s += 1.0
        return out


@pytest.fixture(scope="module")
def served():
    lab = SimpleNamespace(clock=ScaledClock(20.0))
    scpi, beacon = Scpi(lab, "scpi"), Beacon(lab, "beacon")
    server = TcpLab({"scpi": (scpi, 0), "beacon": (beacon, 0)})
    ports = server.start()
    yield SimpleNamespace(lab=lab, scpi=scpi, ports=ports, server=server)
    server.close()


def test_each_instrument_gets_its_own_loopback_port(served):
    assert set(served.ports) == {"scpi", "beacon"}
    assert len(set(served.ports.values())) == 2
    assert all(port > 0 for port in served.ports.values())


def test_pyvisa_py_socket_resource_queries(served):
    rm = pyvisa.ResourceManager("@py")
    inst = rm.open_resource(
        f"TCPIP0::127.0.0.1::{served.ports['scpi']}::SOCKET",
        read_termination="\n",
        write_termination="\n",
        timeout=2000,
    )
    try:
        assert inst.query("*IDN?") == "LabQ,SCPI-TEST,0,1"
        for _ in range(20):  # write, write, query: the pattern the Nagle stall hits
            inst.write("NOOP")
            inst.write("NOOP")
            assert inst.query("PART?") == "PART"
    finally:
        inst.close()


def test_a_reply_leaves_no_earlier_than_ready_at_on_the_lab_clock(served):
    port = serial.serial_for_url(f"socket://127.0.0.1:{served.ports['scpi']}", timeout=2.0)
    try:
        port.write(b"WAIT? 4\n")  # 4 lab seconds = 0.2 s of wall time at scale 20
        assert port.read_until(b"\n") == b"DONE\n"
        assert served.lab.clock.now() >= served.scpi.replied_at
    finally:
        port.close()


def test_a_new_connection_starts_with_a_clean_input(served):
    with socket.create_connection(("127.0.0.1", served.ports["scpi"]), timeout=2.0) as first:
        first.sendall(b"*ID")  # half a command, then the client goes away
    with socket.create_connection(("127.0.0.1", served.ports["scpi"]), timeout=2.0) as second:
        second.sendall(b"PART?\n")
        assert second.recv(64) == b"PART\n"


def test_an_instrument_may_speak_unprompted(served):
    port = serial.serial_for_url(f"socket://127.0.0.1:{served.ports['beacon']}", timeout=2.0)
    try:
        assert port.read_until(b"\r\n").endswith(b"tick\r\n")
    finally:
        port.close()


def test_close_stops_every_thread_and_frees_the_ports():
    lab = SimpleNamespace(clock=ScaledClock(1.0))
    server = TcpLab({"scpi": (Scpi(lab, "scpi"), 0)})
    port = server.start()["scpi"]
    client = socket.create_connection(("127.0.0.1", port), timeout=2.0)
    threads = list(server._threads)
    assert len(threads) >= 1
    server.close()
    assert not any(t.is_alive() for t in threads)
    with contextlib.suppress(ConnectionResetError):  # the server hung up, or reset the connection
        assert client.recv(16) == b""
    client.close()
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=0.5)


def test_a_port_in_use_is_reported_and_nothing_stays_bound():
    lab = SimpleNamespace(clock=ScaledClock(1.0))
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        busy = taken.getsockname()[1]
        server = TcpLab({"a": (Scpi(lab, "a"), 0), "b": (Scpi(lab, "b"), busy)})
        with pytest.raises(OSError):
            server.start()
        assert server._listeners == []

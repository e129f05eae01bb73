"""`labq sim serve` as a subprocess: every instrument on its own loopback port, reached through the real
stacks (pyvisa-py SOCKET, pyserial socket://), literal bytes on the wire, clean stop on SIGTERM."""

from __future__ import annotations

import json
import re
import signal
import socket
import time

import pytest
from support import REPO, start_sim_serve, stop_sim_serve

SIM_TCP = REPO / "data" / "benches" / "sim_tcp.toml"
# Espec's ASCII protocol too (a bench has one chamber, so this second controller of the same simulated
# chamber takes no role): every driver then runs through the real stack against the server.
ESPEC = """
[instruments.espec]
driver = "espec"
role = "other"
port = "socket://127.0.0.1:0"
"""
ADDRESS = re.compile(r"(socket://127\.0\.0\.1:)\d+|(TCPIP0::127\.0\.0\.1::)\d+(::SOCKET)")


def with_port(text: str, port_of) -> str:
    """`text` with each instrument's loopback port replaced by `port_of(instrument name)`."""
    out, name = [], None
    for line in text.splitlines(keepends=True):
        header = re.match(r"\[instruments\.([A-Za-z0-9_]+)\]", line)
        if header:
            name = header.group(1)
        elif line.startswith("[") and not line.startswith(f"[instruments.{name}."):
            name = None
        if name is not None:
            line = ADDRESS.sub(
                lambda m, n=name: (
                    f"{m.group(1)}{port_of(n)}" if m.group(1) else f"{m.group(2)}{port_of(n)}{m.group(3)}"
                ),
                line,
            )
        out.append(line)
    return "".join(out)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("serve")
    bench = tmp / "serve.toml"
    text = SIM_TCP.read_text() + ESPEC
    bench.write_text(with_port(text, lambda _name: 0))
    proc, data = start_sim_serve(bench)
    client = tmp / "client.toml"
    client.write_text(with_port(text, lambda n: data["instruments"][n]["port"]))
    yield {"proc": proc, "addresses": data, "client": client}
    stop_sim_serve(proc)  # SIGTERM unless test_sigterm_stops_the_server_cleanly did; checks it exited 0


def test_addresses_json_names_every_instrument_with_its_own_model_and_loopback_port(server):
    instruments = server["addresses"]["instruments"]
    assert {n: a["model"] for n, a in instruments.items()} == {
        "chamber": "Watlow F4",
        "gauge": "TPG 362",
        "valve": "LV-SIM",
        "lockin1": "SR830",
        "vna1": "E5061B",
        "espec": "Espec SU-262",
    }
    ports = [a["port"] for a in instruments.values()]
    assert len(set(ports)) == len(ports) and all(p > 0 for p in ports)
    for a in instruments.values():
        assert a["host"] == "127.0.0.1"
        assert a["visa"] == f"TCPIP0::127.0.0.1::{a['port']}::SOCKET"
        assert a["serial_url"] == f"socket://127.0.0.1:{a['port']}"
    assert server["addresses"]["clock"]["time_scale"] == 1.0


def _exchange(port: int, data: bytes, want: int, timeout_s: float = 5.0) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as sock:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.sendall(data)
        got = b""
        while len(got) < want:
            try:
                chunk = sock.recv(4096)
            except TimeoutError:
                break
            if not chunk:
                break
            got += chunk
        return got


def test_tpg_on_raw_tcp_answers_ack_then_data_on_enq(server):
    port = server["addresses"]["instruments"]["gauge"]["port"]
    with socket.create_connection(("127.0.0.1", port), timeout=5.0) as sock:
        sock.sendall(b"\x03")  # ETX: stop the power-up stream and clear the input
        time.sleep(0.2)
        sock.setblocking(False)
        try:
            while sock.recv(4096):
                pass
        except BlockingIOError:
            pass
        sock.setblocking(True)
        sock.settimeout(5.0)
        sock.sendall(b"PR1\r\n")
        assert sock.recv(16) == b"\x06\r\n"
        sock.sendall(b"\x05")
        line = sock.recv(64)
    assert re.fullmatch(rb"[0-6],[+-]?\d\.\d{4}E[+-]\d\d\r\n", line), line


def test_watlow_modbus_rtu_frames_pass_over_raw_tcp(server):
    port = server["addresses"]["instruments"]["chamber"]["port"]
    reply = _exchange(port, bytes.fromhex("01 03 00 64 00 01 C5 D5"), 7)  # read register 100
    assert reply[:3] == bytes.fromhex("01 03 02") and len(reply) == 7
    crc = 0xFFFF
    for byte in reply[:5]:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    assert reply[5:] == bytes([crc & 0xFF, crc >> 8])
    assert _exchange(port, bytes.fromhex("01 03 00 64 00 01 C5 D6"), 1, timeout_s=0.5) == b""  # bad CRC: silence


def test_sr830_raw_scpi_socket_with_pyvisa_py(server):
    import pyvisa

    rm = pyvisa.ResourceManager("@py")
    inst = rm.open_resource(
        server["addresses"]["instruments"]["lockin1"]["visa"],
        read_termination="\n",
        write_termination="\n",
        timeout=5000,
    )
    try:
        assert inst.query("*IDN?").startswith("Stanford_Research_Systems,SR830,")
        inst.write("FREQ 4000")
        assert float(inst.query("FREQ?")) == pytest.approx(4000.0)
    finally:
        inst.close()


def test_bench_check_against_the_server_reports_every_instrument_ok(server, run_cli):
    code, out, _err = run_cli("bench", "check", server["client"], "--json")
    result = json.loads(out)["instruments"]
    assert code == 0, result
    assert set(result) == set(server["addresses"]["instruments"])
    assert all(r["ok"] for r in result.values())
    assert result["espec"]["reading"]["temperature_c"] == pytest.approx(
        result["chamber"]["reading"]["temperature_c"], abs=0.5
    )  # one chamber, two controllers


def test_e5061b_real64_block_with_embedded_terminators_over_pyvisa_py(server):
    import pyvisa

    rm = pyvisa.ResourceManager("@py")
    inst = rm.open_resource(
        server["addresses"]["instruments"]["vna1"]["visa"], read_termination="\n", write_termination="\n", timeout=5000
    )
    try:
        inst.write(":FORM:DATA REAL;:FORM:BORD SWAP")
        inst.write(":SENS1:FREQ:STAR 3990;:SENS1:FREQ:STOP 4010;:SENS1:SWE:POIN 201")
        freqs = inst.query_binary_values(
            ":SENS1:FREQ:DATA?", datatype="d", is_big_endian=False, expect_termination=True
        )
        assert len(freqs) == 201
        assert freqs[0] == pytest.approx(3990.0) and freqs[-1] == pytest.approx(4010.0)
        assert inst.query(":SYST:ERR?").startswith("+0")
    finally:
        inst.close()


def test_sigterm_stops_the_server_cleanly(server):
    proc = server["proc"]
    proc.send_signal(signal.SIGTERM)
    out, _err = proc.communicate(timeout=10)
    assert proc.returncode == 0
    assert out.strip().endswith("labq sim serve: stopped")
    port = server["addresses"]["instruments"]["lockin1"]["port"]
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=0.5)


def test_serve_refuses_a_bench_without_a_simulation(run_cli):
    code, out, err = run_cli("sim", "serve", "--bench", "data/benches/example_lab.toml")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "simulation" in err


def test_serve_refuses_a_bad_time_scale(run_cli):
    code, _out, err = run_cli("sim", "serve", "--time-scale", "0")
    assert code == 2 and "--time-scale" in err

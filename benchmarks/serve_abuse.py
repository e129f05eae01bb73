"""`labq sim serve` under abuse (issue 15): how long another instrument takes to answer while one is
flooded, what a 10 MB line costs in memory, what 200 connections leave, how fast the F4 frames garbage.

    .venv/bin/python benchmarks/serve_abuse.py

The server runs in process (`TcpLab`) over `data/benches/sim_tcp.toml` on a scaled clock (×5), the ENA
held (a continuously sweeping ENA steps the world at every sweep point). Latency: wall time of an SR830
`*IDN?` round trip on a kept connection (median and max over the phase).
"""

from __future__ import annotations

import random
import socket
import statistics
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "abuse"))


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def latencies(port: int, busy: threading.Event, minimum: int = 20) -> list[float]:
    sock = socket.create_connection(("127.0.0.1", port), timeout=60)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    out: list[float] = []
    try:
        while busy.is_set() or len(out) < minimum:
            t = time.perf_counter()
            sock.sendall(b"*IDN?\n")
            got = b""
            while not got.endswith(b"\n"):
                got += sock.recv(4096)
            out.append(time.perf_counter() - t)
    finally:
        sock.close()
    return out


def phase(name: str, port: int, load) -> None:
    busy = threading.Event()
    busy.set()
    result: list[list[float]] = []
    asker = threading.Thread(target=lambda: result.append(latencies(port, busy)))
    asker.start()
    t = time.perf_counter()
    before = rss_mb()
    load()
    took = time.perf_counter() - t
    peak = rss_mb()
    busy.clear()
    asker.join()
    ms = [x * 1000 for x in result[0]]
    print(
        f"{name:<44} load {took:6.2f} s  SR830 *IDN? median {statistics.median(ms):6.1f} ms, "
        f"max {max(ms):7.1f} ms (n={len(ms)})  RSS {before:.0f} -> {peak:.0f} MB"
    )


def send(port: int, data: bytes, linger_s: float = 0.3) -> None:
    with socket.create_connection(("127.0.0.1", port), timeout=60) as sock:
        for start in range(0, len(data), 65536):
            sock.sendall(data[start : start + 65536])
        time.sleep(linger_s)


def main() -> None:
    from labq.sim_instruments.emulators.watlow_f4 import WatlowF4Emulator
    from labq.sim_instruments.transports.tcp import TcpLab
    from labq.sim_instruments.world.lab import Lab

    from labq.bench import build_emulators, load_bench
    from labq.clock import ScaledClock, VirtualClock

    _lab, emulators = build_emulators(load_bench(REPO / "data/benches/sim_tcp.toml"), ScaledClock(5.0))
    emulators["vna1"].feed(b":INIT1:CONT OFF\n")
    server = TcpLab({name: (emulator, 0) for name, emulator in emulators.items()})
    ports = server.start()
    rng = random.Random(15)
    lock = ports["lockin1"]
    try:
        phase("quiet", lock, lambda: time.sleep(2.0))
        phase(
            "64 KiB garbage into chamber, gauge, valve, vna1",
            lock,
            lambda: [send(ports[n], rng.randbytes(65536)) for n in ("chamber", "gauge", "valve", "vna1")],
        )
        phase("1 MiB garbage into the F4", lock, lambda: send(ports["chamber"], rng.randbytes(1 << 20)))
        phase("10 MB line without terminator into vna1", lock, lambda: send(ports["vna1"], b"A" * 10_000_000))
        phase("10 MB line without terminator into the gauge", lock, lambda: send(ports["gauge"], b"A" * 10_000_000))

        def storm() -> None:
            socks = [
                socket.create_connection(("127.0.0.1", ports[("chamber", "gauge", "valve", "vna1")[i % 4]]))
                for i in range(200)
            ]
            for s in socks:
                s.sendall(b"*IDN?\n")
            time.sleep(0.5)
            for s in socks:
                s.close()

        phase("200 simultaneous connections", lock, storm)
        time.sleep(1.0)
        alive = sum(t.is_alive() for t in server._threads)
        print(f"threads alive after the storm: {alive} (listeners: {len(ports)}), remembered: {len(server._threads)}")
    finally:
        server.close()

    lab = Lab.for_tests(VirtualClock(), seed=5)
    f4 = WatlowF4Emulator(lab, "chamber")
    for name, data in (
        ("random", rng.randbytes(1 << 20)),
        ("01 10 .. FF (a 16 frame at every 7th byte)", bytes.fromhex("01 10 00 00 00 01 FF") * 149796),
    ):
        t = time.perf_counter()
        for start in range(0, len(data), 4096):
            f4.feed(data[start : start + 4096])
        lab.clock.advance(0.5)
        print(f"F4 framing, 1 MiB {name}: {time.perf_counter() - t:.2f} s, buffer left {len(f4._buffer)} bytes")


if __name__ == "__main__":
    main()

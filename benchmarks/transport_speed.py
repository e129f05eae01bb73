"""Wall time per exchange through each transport of the simulated lab (prints figures; asserts nothing).

    .venv/bin/python benchmarks/transport_speed.py [--n 1000]

(a) the real SR830 driver on data/benches/sim.toml (in process, "@labq" GPIB, virtual clock): n readings
    of X, Y through `SNAP? 1,2` -- the issue's budget is 1000 under 1 s of wall time;
(b) the real TPG 36x driver on the same bench (`labqsim://`, 9600 baud charged to the lab clock): n
    pressure reads (command, ACK, ENQ, data);
(c) the loopback TCP server with a trivial emulator: pyvisa-py `*IDN?`, and write-write-query with the
    client's Nagle left on (the stall TCP_QUICKACK on the server side removes) and turned off;
(d) pyserial `socket://` against the same server: one line exchange.
"""

from __future__ import annotations

import argparse
import socket
import statistics
import time
from types import SimpleNamespace

from labq.sim_instruments.emulators.base import LineEmulator
from labq.sim_instruments.transports.tcp import TcpLab

from labq.bench import open_bench
from labq.clock import ScaledClock


class Echo(LineEmulator):
    def handle(self, line: str) -> str | None:
        return "LabQ,ECHO,0,1.0" if line == "*IDN?" else None


def timed(fn, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def report(label: str, samples: list[float], lab_s: float | None = None) -> None:
    med, p99 = statistics.median(samples), sorted(samples)[int(0.99 * (len(samples) - 1))]
    total = sum(samples)
    extra = f", lab time {lab_s:.3f} s" if lab_s is not None else ""
    print(f"{label:<46} total {total:7.3f} s  median {med * 1e6:8.1f} µs  p99 {p99 * 1e6:8.1f} µs{extra}")


def in_process(n: int) -> None:
    with open_bench("data/benches/sim.toml") as bench:
        lockin, gauge = bench.probes["lockin1"], bench.gauge
        t0 = bench.clock.now()
        report(f"(a) SR830 driver xy_v via @labq, n={n}", timed(lambda: lockin.xy_v, n), bench.clock.now() - t0)
        t0 = bench.clock.now()
        report(
            f"(b) TPG driver read_pressure_pa via labqsim://, n={n}",
            timed(gauge.read_pressure_pa, n),
            bench.clock.now() - t0,
        )


def over_tcp(n: int) -> None:
    import pyvisa
    import serial

    lab = SimpleNamespace(clock=ScaledClock(1.0))
    with TcpLab({"echo": (Echo(lab, "echo"), 0)}) as server:
        port = server.ports["echo"]
        rm = pyvisa.ResourceManager("@py")
        inst = rm.open_resource(f"TCPIP0::127.0.0.1::{port}::SOCKET", read_termination="\n", write_termination="\n")
        report(f"(c) pyvisa-py *IDN?, n={n}", timed(lambda: inst.query("*IDN?"), n))

        def write_write_query() -> None:
            inst.write("A")
            inst.write("B")
            inst.query("*IDN?")

        m = max(n // 10, 20)
        report(f"(c) write,write,query, client Nagle on, n={m}", timed(write_write_query, m))
        rm.visalib.sessions[inst.session].interface.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        report(f"(c) write,write,query, client NODELAY, n={m}", timed(write_write_query, m))
        inst.close()
        port_ = serial.serial_for_url(f"socket://127.0.0.1:{port}", timeout=1.0)

        def line() -> None:
            port_.write(b"*IDN?\n")
            port_.read_until(b"\n")

        report(f"(d) pyserial socket:// line exchange, n={n}", timed(line, n))
        port_.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000)
    args = parser.parse_args()
    in_process(args.n)
    over_tcp(args.n)


if __name__ == "__main__":
    main()

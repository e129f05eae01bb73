"""Wall time of in-process simulated-lab work on the virtual clock (the issue's budget: 1000 lock-in
readings under 1 s).

    .venv/bin/python benchmarks/sim_speed.py

(a) 1000 `SNAP? 1,2` readings fed straight to the SR830 emulator, 10 ms of lab time apart;
(b) the same through PyMeasure-free pyvisa on the in-process "@labq" backend (GPIB wire, ~1 ms per
    exchange charged to the lab clock);
(c) a 41-point stepped sweep waiting 5τ per point (≈ 11 lab minutes), and a 1200 s thermal soak;
(d) a world with five driven lock-in probes advanced by 10 lab hours in a steady chamber (goal ≤ 50 ms),
    and by 10 lab hours that begin with a 30 K ramp at 3 °C/min (the ramp itself reported apart), every
    probe read at the end of each part (lazy probes do their work when read); and a 30 s ring-down
    buffered at 512 Hz on one of them (the demo's measurement);
(e) first-request latency against `labq sim serve` (the built-in sim_tcp bench, every instrument) at
    time scales 1, 100, 1000 and 10000, each request after 5 s of idle (goal ≤ 20 ms p99; none of these
    requests has a lab-time latency of its own). `--rounds N` (default 5) requests per instrument and
    scale; `--skip-serve` leaves (e) out.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from labq.sim_instruments.emulators.sr830 import SR830Emulator
from labq.sim_instruments.world import Lab

from labq.clock import VirtualClock


def lab_and_lockin() -> tuple[Lab, SR830Emulator]:
    lab = Lab.for_tests(VirtualClock(), seed=1, duts={"gyro": {"probe": "li", "package": "sealed"}})
    li = SR830Emulator(lab, "li")
    f0 = lab.truth()["duts"]["gyro"]["modes"]["drive"]["f0_hz"]
    li.feed(f"FREQ {f0:.4f};SLVL 1;SENS 23;OFLT 6;OFSL 3\n".encode())
    lab.clock.sleep(30.0)
    return lab, li


def direct(n: int = 1000) -> float:
    lab, li = lab_and_lockin()
    start = time.perf_counter()
    for _ in range(n):
        lab.clock.advance(0.01)
        li.feed(b"SNAP? 1,2\n")
    return time.perf_counter() - start


def through_pyvisa(n: int = 1000) -> float:
    import pyvisa
    from labq.sim_instruments.transports import registry

    lab, li = lab_and_lockin()
    endpoint = registry.register_visa("GPIB0::8::INSTR", li)
    try:
        inst = pyvisa.ResourceManager("@labq").open_resource(
            "GPIB0::8::INSTR", read_termination="\n", write_termination="\n"
        )
        start = time.perf_counter()
        for _ in range(n):
            inst.query("SNAP? 1,2")
            lab.clock.sleep(0.01)
        return time.perf_counter() - start
    finally:
        registry.unregister(endpoint)


def stepped_sweep_and_soak() -> tuple[float, float, float]:
    lab, li = lab_and_lockin()
    truth = lab.truth()["duts"]["gyro"]["modes"]["drive"]
    f0, gamma, tau = truth["f0_hz"], truth["linewidth_hz"], truth["ringdown_tau_s"]
    start = time.perf_counter()
    t0 = lab.clock.now()
    for k in range(41):
        li.feed(f"FREQ {f0 + gamma * (-3 + 6 * k / 40):.4f}\n".encode())
        lab.clock.sleep(5 * tau)
        li.feed(b"SNAP? 1,2\n")
    sweep_wall, sweep_lab = time.perf_counter() - start, lab.clock.now() - t0
    lab.chamber.set_setpoint_c(40.0)
    start = time.perf_counter()
    lab.clock.sleep(1200.0)
    li.feed(b"SNAP? 1,2\n")
    return sweep_wall, sweep_lab, time.perf_counter() - start


def five_probe_world() -> tuple[Lab, list[SR830Emulator]]:
    """Five DUTs (open and sealed packages, 1 Pa), each driven on resonance by its own lock-in."""
    duts = {f"g{i}": {"probe": f"li{i}", "package": "sealed" if i % 2 else "open"} for i in range(5)}
    lab = Lab.for_tests(VirtualClock(), seed=3, duts=duts, vacuum={"initial_pa": 1.0, "base_pressure_pa": 1.0})
    lockins = [SR830Emulator(lab, f"li{i}") for i in range(5)]
    for i, li in enumerate(lockins):
        f0 = lab.truth()["duts"][f"g{i}"]["modes"]["drive"]["f0_hz"]
        li.feed(f"FREQ {f0:.4f};SLVL 1;SENS 23;OFLT 8;OFSL 3\n".encode())
    lab.clock.sleep(7200.0)  # soaked
    lab.sync()
    return lab, lockins


def read_all(lockins: list[SR830Emulator]) -> None:
    """Every lock-in read once: a lazily advanced probe does its work when it is read."""
    for li in lockins:
        li.feed(b"SNAP? 1,2\n")


def buffered_ringdown() -> tuple[float, float, int]:
    """(wall s, CPU s, points) of a 30 s ring-down buffered at 512 Hz on one of the five probes (the
    demo's measurement), the others driven and read once afterwards."""
    lab, lockins = five_probe_world()
    li = lockins[0]
    start, cpu = time.perf_counter(), time.process_time()
    li.feed(b"OFLT 2;SRAT 13;SEND 0;REST;SLVL 0.004;STRT\n")
    lab.clock.sleep(30.0)
    li.feed(b"SPTS?\n")
    points = len(li.buffer.points)
    read_all(lockins)
    return time.perf_counter() - start, time.process_time() - cpu, points


def ten_hours() -> tuple[float, int, float, int, float, float, float]:
    """(steady wall s, its steps, ramp-alone wall s, its steps, ramp + rest of 10 h wall s, and the
    CPU seconds of the steady and the ramp parts: on a loaded machine wall time is mostly waiting)."""
    lab, lockins = five_probe_world()
    steps = [0]
    original = lab._step

    def counted(end: float) -> None:
        steps[0] += 1
        original(end)

    lab._step = counted  # type: ignore[method-assign]
    start, cpu = time.perf_counter(), time.process_time()
    lab.clock.sleep(36000.0)
    read_all(lockins)
    steady, steady_steps, steady_cpu = time.perf_counter() - start, steps[0], time.process_time() - cpu
    steps[0] = 0
    lab.chamber.set_setpoint_c(lab.chamber.setpoint_c + 30.0)  # 600 s of ramp at 3 °C/min
    start, cpu = time.perf_counter(), time.process_time()
    lab.clock.sleep(600.0)
    read_all(lockins)
    ramp, ramp_steps, ramp_cpu = time.perf_counter() - start, steps[0], time.process_time() - cpu
    lab.clock.sleep(36000.0 - 600.0)
    read_all(lockins)
    return steady, steady_steps, ramp, ramp_steps, time.perf_counter() - start, steady_cpu, ramp_cpu


def _crc16_modbus(frame: bytes) -> bytes:
    crc = 0xFFFF
    for byte in frame:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return bytes([crc & 0xFF, crc >> 8])


_READ_AIR = bytes([1, 3, 0, 100, 0, 1])
# name -> (request, a complete reply) for the sim_tcp bench's instruments.
REQUESTS: dict[str, tuple[bytes, object]] = {
    "chamber": (_READ_AIR + _crc16_modbus(_READ_AIR), lambda r: len(r) >= 7),
    "gauge": (b"PR1\r\n", lambda r: r.endswith(b"\r\n")),
    "gauge ENQ": (b"\x05", lambda r: r.endswith(b"\r\n")),
    "valve": (b"*IDN?\n", lambda r: r.endswith(b"\n")),
    "lockin1": (b"*IDN?\n", lambda r: r.endswith(b"\n")),
    "vna1": (b"*IDN?\n", lambda r: r.endswith(b"\n")),
}


def _exchange(sock: socket.socket, request: bytes, complete: object) -> float:
    start = time.perf_counter()
    sock.sendall(request)
    reply = b""
    while not complete(reply):  # type: ignore[operator]
        chunk = sock.recv(4096)
        if not chunk:
            raise ConnectionError("closed")
        reply += chunk
    return time.perf_counter() - start


def serve_latency(scale: float, rounds: int, idle_s: float = 5.0) -> dict[str, list[float]]:
    """Start `labq sim serve` at `scale`, then `rounds` times: idle, one request per instrument."""
    with tempfile.TemporaryDirectory() as tmp:
        addresses = Path(tmp) / "addresses.json"
        cmd = [
            sys.executable,
            "-m",
            "labq",
            "sim",
            "serve",
            "--port-base",
            "0",
            "--time-scale",
            str(scale),
            "--addresses-json",
            str(addresses),
        ]
        server = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            deadline = time.monotonic() + 60.0
            while not addresses.exists():
                if time.monotonic() > deadline or server.poll() is not None:
                    raise RuntimeError(f"sim serve did not start: {server.stderr.read().decode()[-400:]}")
                time.sleep(0.05)
            ports = {n: a["port"] for n, a in json.loads(addresses.read_text())["instruments"].items()}
            socks = {}
            for name, port in ports.items():
                sock = socket.create_connection(("127.0.0.1", port), timeout=10.0)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                socks[name] = sock
            time.sleep(0.3)
            for sock in socks.values():  # drain the TPG's power-up stream, if any
                sock.settimeout(0.05)
                try:
                    while sock.recv(4096):
                        pass
                except (TimeoutError, OSError):
                    pass
                sock.settimeout(10.0)
            out: dict[str, list[float]] = {name: [] for name in REQUESTS}
            for _ in range(rounds):
                time.sleep(idle_s)
                for name, (request, complete) in REQUESTS.items():
                    out[name].append(_exchange(socks[name.split()[0]], request, complete))
            for sock in socks.values():
                sock.close()
            return out
        finally:
            server.terminate()
            server.wait(timeout=10)


def main() -> None:
    d = direct()
    print(f"1000 SR830 readings, emulator direct:      {d:.3f} s wall ({'within' if d < 1 else 'OVER'} the 1 s budget)")
    v = through_pyvisa()
    print(f"1000 SR830 readings, pyvisa @labq (GPIB): {v:.3f} s wall ({'within' if v < 1 else 'OVER'} the 1 s budget)")
    sweep_wall, sweep_lab, soak = stepped_sweep_and_soak()
    print(f"41-point stepped sweep, 5 tau per point:   {sweep_wall:.3f} s wall for {sweep_lab:.0f} s of lab time")
    print(f"1200 s thermal soak (ramp 20 -> 40 C):     {soak:.3f} s wall")
    steady, steady_steps, ramp, ramp_steps, ramp_day, steady_cpu, ramp_cpu = ten_hours()
    ok = "within" if steady <= 0.05 else "OVER"
    print(
        f"5 probes, 10 lab h steady:                 {steady * 1e3:.1f} ms wall ({steady_cpu * 1e3:.1f} ms CPU), "
        f"{steady_steps} steps ({ok} 50 ms)"
    )
    print(f"5 probes, 30 K ramp at 3 C/min (600 s):    {ramp:.2f} s wall ({ramp_cpu:.2f} s CPU), {ramp_steps} steps")
    print(f"5 probes, 10 lab h starting with that ramp: {ramp_day:.2f} s wall")
    ring_wall, ring_cpu, ring_points = buffered_ringdown()
    print(f"5 probes, 30 s ring-down at 512 Hz:  {ring_wall:.2f} s wall ({ring_cpu:.2f} s CPU), {ring_points} points")
    if "--skip-serve" in sys.argv:
        return
    rounds = int(sys.argv[sys.argv.index("--rounds") + 1]) if "--rounds" in sys.argv else 5
    for scale in (1.0, 100.0, 1000.0, 10000.0):
        lat = serve_latency(scale, rounds)
        worst = max(max(v) for v in lat.values())
        cells = "  ".join(f"{n} {1e3 * sorted(v)[len(v) // 2]:.1f}/{1e3 * max(v):.1f}" for n, v in lat.items())
        print(f"sim serve x{scale:<6g} after 5 s idle, median/max ms: {cells}  (worst {1e3 * worst:.1f} ms)")


if __name__ == "__main__":
    main()

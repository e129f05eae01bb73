"""Scaffolding the instrument tests share: a scripted pyserial port, a `SerialLink` bound to it, an
emulator served in process as `labqsim://NAME`, a bench served by `labq sim serve` in a subprocess, and a
stand-in world of one chamber for the chamber emulators.

Import it from a test module as `from support import ...` (pytest puts tests/ on `sys.path`).
"""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from labq.drivers.link import RetryPolicy, SerialLink

from labq.clock import VirtualClock

REPO = Path(__file__).resolve().parent.parent


# --- a pyserial port that plays a script ---------------------------------------------------------
def hex_bytes(data: bytes) -> str:
    """`01 03 00 64`: how a binary (Modbus RTU) frame reads in a failed script check."""
    return data.hex(" ")


class ScriptedPort:
    """A pyserial-like port that checks each write against a script and queues the scripted reply.

    `script` is `[(bytes the host must write, bytes the instrument answers), ...]`; `pending` is what
    waits in the input buffer before the first write (a streaming gauge's line); `show` renders bytes in
    the assertion messages (`repr`, or `hex_bytes` for binary frames). Every byte written stays in
    `written`; an empty `script` at the end means the driver sent exactly what was expected.
    """

    def __init__(
        self, script: list[tuple[bytes, bytes]], pending: bytes = b"", show: Callable[[bytes], str] = repr
    ) -> None:
        self.script, self.rx, self.written = list(script), bytearray(pending), []
        self.is_open, self.timeout, self.port, self.baudrate = True, 1.0, "scripted", 9600
        self.show = show

    def write(self, data: bytes) -> int:
        data = bytes(data)
        self.written.append(data)
        assert self.script, f"unexpected write {self.show(data)}"
        expected, reply = self.script.pop(0)
        assert data == expected, f"wrote {self.show(data)}, the script expects {self.show(expected)}"
        self.rx += reply
        return len(data)

    def read(self, size: int = 1) -> bytes:
        got = bytes(self.rx[:size])
        del self.rx[:size]
        return got

    def read_until(self, expected: bytes = b"\n", size: int | None = None) -> bytes:
        end = self.rx.find(expected)
        return self.read(len(self.rx) if end < 0 else end + len(expected))

    def reset_input_buffer(self) -> None:
        self.rx.clear()

    def reset_output_buffer(self) -> None:
        pass

    def flush(self) -> None:
        pass

    def open(self) -> None:
        self.is_open = True

    def close(self) -> None:
        self.is_open = False


class PortLink(SerialLink):
    """A `SerialLink` over a handed-in port, such as a `ScriptedPort` (the retry, timeout and fault logic
    are the real ones: three attempts, 0.05 s backoff doubling to at most 2 s)."""

    def __init__(self, port: Any, clock: VirtualClock, name: str) -> None:
        self._port = port
        super().__init__("fake://", name=name, clock=clock, retry=RetryPolicy(3, 0.05, 2.0))

    def open(self) -> None:
        self.serial = self._port


# --- an emulator in process, as a pyserial URL ---------------------------------------------------
@contextlib.contextmanager
def labqsim_serial(name: str, emulator: Any, faults: dict[str, Any] | None = None, seed: int = 3) -> Iterator[str]:
    """Serve `emulator` as `labqsim://NAME` (behind the link faults `faults` names, seeded with `seed`,
    if any) and yield that URL; unregistered on leaving."""
    from labq.sim_instruments.transports import registry
    from labq.sim_instruments.transports.faults import spec_from_mapping, with_faults

    if faults is not None:
        emulator = with_faults(emulator, spec_from_mapping(faults), seed=seed)
    endpoint = registry.register_serial(name, emulator)
    try:
        yield f"labqsim://{name}"
    finally:
        registry.unregister(endpoint)


# --- `labq sim serve` in a subprocess ------------------------------------------------------------
def start_sim_serve(
    bench: Path, text: str | None = None, timeout_s: float = 30.0, options: tuple[str, ...] = ()
) -> tuple[subprocess.Popen[str], dict[str, Any]]:
    """Start `labq sim serve --bench BENCH --addresses-json ...` (from the repository root, so a bench's
    relative paths resolve) and wait for its addresses file: `(process, the parsed addresses JSON)`.
    With `text`, the bench file is written from it first; `options` are more options of `labq sim serve`.

    Name port 0 for each instrument in the bench (`socket://127.0.0.1:0`, `TCPIP0::127.0.0.1::0::SOCKET`):
    the server picks free ports and the JSON says which.
    """
    if text is not None:
        bench.write_text(text, encoding="utf-8")
    addresses = bench.with_name(f"{bench.stem}.addresses.json")
    cmd = [
        sys.executable,
        "-c",
        "from labq.cli import main; main()",
        "sim",
        "serve",
        "--bench",
        str(bench),
        "--addresses-json",
        str(addresses),
        *options,
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    deadline = time.monotonic() + timeout_s
    while not addresses.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"labq sim serve did not start: {proc.communicate()[1]}")
        time.sleep(0.05)
    return proc, json.loads(addresses.read_text())


def stop_sim_serve(proc: subprocess.Popen[str], timeout_s: float = 10.0, check: bool = True) -> None:
    """SIGTERM the server (unless it has stopped already) and, with `check`, assert that it exited with
    status 0 (a server that ignores SIGTERM is killed, and with `check` that fails the test)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        _out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        _out, err = proc.communicate()
        if check:
            pytest.fail(f"labq sim serve did not stop on SIGTERM: {err}")
    if check:
        assert proc.returncode == 0, err  # stops cleanly


@contextlib.contextmanager
def sim_serve(bench: Path, text: str | None = None, timeout_s: float = 30.0) -> Iterator[dict[str, Any]]:
    """`with sim_serve(tmp_path / "bench.toml", TEXT) as served:` the bench (written from `text`, if
    given) served by `labq sim serve` in a subprocess, `served` its addresses JSON (`{"instruments":
    {NAME: {model, host, port, visa, serial_url}}, "clock": {time_scale, epoch_wall_s}}`); on leaving,
    SIGTERM and a check that it exits 0 (not checked when the body failed, so that the body's own failure
    is the one reported)."""
    proc, addresses = start_sim_serve(bench, text, timeout_s)
    passed = False
    try:
        yield addresses
        passed = True
    finally:
        stop_sim_serve(proc, check=passed)


def served_clock(served: dict[str, Any]) -> Any:
    """The server's lab clock, for the drivers that talk to it: a `ScaledClock` on its epoch and scale."""
    from labq.clock import ScaledClock

    return ScaledClock(served["clock"]["time_scale"], served["clock"]["epoch_wall_s"])


# --- a stand-in world for a chamber emulator -------------------------------------------------------
class StandInChamber:
    """The part of the world's chamber that a chamber emulator reads and sets (the controller's working
    set point is the set point: no ramp)."""

    def __init__(self, setpoint_c: float, air_c: float) -> None:
        from labq.sim_instruments.world.chamber import ChamberParameters

        self.setpoint_c, self.air_c, self.mode, self.alarms = setpoint_c, air_c, "CONSTANT", []
        self.params = ChamberParameters(initial_c=air_c)

    def set_setpoint_c(self, temperature_c: float) -> None:
        self.setpoint_c = temperature_c

    def reference_c(self) -> float:
        return self.setpoint_c

    def air_temperature_c(self) -> float:
        return self.air_c

    def set_mode(self, mode: str) -> None:
        self.mode = mode


class StandInChamberLab:
    """A lab of one `StandInChamber` (set point and air temperature as given) on a `VirtualClock`."""

    def __init__(self, setpoint_c: float, air_c: float) -> None:
        self.clock, self.chamber = VirtualClock(), StandInChamber(setpoint_c, air_c)


def one_probe_bench(driver: str, name: str, *, time_scale: float, seed: int, sealing_pressure_pa: float) -> str:
    """The text of a bench for `labq sim serve`: one probe instrument (`driver`, served on a free raw-socket
    port) wired to one sealed gyroscope of the paper's design, on a clock `time_scale` times wall time."""
    return f"""
[bench]
clock = "scaled"
time_scale = {time_scale}
seed = {seed}
[simulation]
seed = {seed}
[instruments.{name}]
driver = "{driver}"
resource = "TCPIP0::127.0.0.1::0::SOCKET"
[duts.gyro1]
device = "data/devices/mcvg_2018.toml"
probe = "{name}"
package = "sealed"
sealing_pressure_pa = {sealing_pressure_pa}
"""

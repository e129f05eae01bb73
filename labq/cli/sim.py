"""`labq sim serve`: the simulated lab of a bench file on loopback TCP, one port per instrument.

Ports come from the bench's resource strings (`TCPIP0::host::PORT::SOCKET`, `socket://host:PORT`); an
instrument without one, or with port 0, gets any free port. `--port-base N` puts the instruments on N,
N+1, … in bench order instead, and `--port-base 0` on free ports, so two servers on one machine never
collide. Every address is printed on stdout and, with `--addresses-json`, written as
`{"instruments": {NAME: {model, host, port, visa, serial_url}}}` (plus `"clock": {"time_scale",
"epoch_wall_s"}`, so a client can share the server's lab time). A background keeper (`WorldKeeper`) holds
the world within 20 ms of wall time of now, so a request never waits for a long catch-up. Stops
cleanly on Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import Any

import typer

from labq.errors import InputError

app = typer.Typer(help="The simulated lab: serve it on loopback TCP.", no_args_is_help=True)

DEFAULT_BENCH = "sim_tcp"  # the built-in data/benches/sim_tcp.toml


BenchOpt = typer.Option(DEFAULT_BENCH, "--bench", help="Bench file with a simulation table, or a built-in: sim_tcp.")
HostOpt = typer.Option("127.0.0.1", "--host", help="Address to bind (loopback unless told otherwise).")
AddressesOpt = typer.Option(None, "--addresses-json", help="Write every instrument's address here (JSON).")
ScaleOpt = typer.Option(None, "--time-scale", help="Lab seconds per wall second (default: the bench's).")
PortBaseOpt = typer.Option(
    None, "--port-base", min=0, max=65535,
    help="Serve the instruments on ports N, N+1, … in bench order instead of the bench's ports; 0: any free "
    "ports (read them from --addresses-json), so that two servers on one machine never collide.",
)  # fmt: skip


@app.command("serve")
def serve(
    bench: str = BenchOpt,
    host: str = HostOpt,
    addresses_json: Path | None = AddressesOpt,
    time_scale: float | None = ScaleOpt,
    port_base: int | None = PortBaseOpt,
) -> None:
    """Serve every instrument of the bench's simulated lab on its own TCP port until Ctrl-C or SIGTERM."""
    from labq.bench import build_emulators, load_bench
    from labq.bench.simulation import WorldKeeper
    from labq.clock import ScaledClock
    from labq.sim_instruments.transports.tcp import TcpLab

    spec = load_bench(bench)
    if not spec.simulated:
        raise InputError(
            str(bench), "missing: labq sim serve needs a bench with a [simulation] world", field="simulation"
        )
    scale = spec.time_scale if time_scale is None else time_scale
    if not scale > 0:
        raise InputError("--time-scale", f"must be > 0, not {scale:g}")
    clock = ScaledClock(scale)
    lab, emulators = build_emulators(spec, clock)
    if port_base and port_base + len(spec.instruments) - 1 > 65535:
        raise InputError("--port-base", f"{port_base} leaves no room for {len(spec.instruments)} ports below 65536")
    instruments = enumerate(spec.instruments.items())
    wanted = {name: (emulators[name], _port(inst, i, port_base)) for i, (name, inst) in instruments}
    server = TcpLab(wanted, host=host)
    try:
        ports = server.start()
    except OSError as exc:
        raise InputError(str(bench), f"cannot listen on {host}: {exc}") from None
    # The world current in the background, so every request is short; it takes the server's lock too,
    # so that the world never moves in the middle of an exchange.
    keeper = WorldKeeper(lab, lock=server.lock).start()

    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        addresses = _addresses(emulators, ports, host, clock)
        if addresses_json is not None:
            _write_json(addresses_json, addresses)
        for name, a in addresses["instruments"].items():
            typer.echo(f"{name:<12} {a['model']:<12} {a['visa']:<36} {a['serial_url']}")
        typer.echo(f"labq sim serve: ready on {host}, time scale {scale:g}; Ctrl-C to stop")
        _flush()
        while not stop.wait(0.5):
            pass
    finally:
        keeper.close()
        server.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    typer.echo("labq sim serve: stopped")


def _port(inst: Any, index: int, port_base: int | None) -> int:
    """The port for the bench's `index`-th instrument: `port_base + index` (0: any free port) with a
    `--port-base`, else the one the bench names; 0 for an in-process or non-TCP one."""
    if port_base is not None:
        return 0 if port_base == 0 else port_base + index
    address = None if inst.in_process else inst.tcp_address
    return address[1] if address is not None else 0


def _addresses(emulators: dict[str, Any], ports: dict[str, int], host: str, clock: Any) -> dict[str, Any]:
    reach = "127.0.0.1" if host in ("", "0.0.0.0") else host
    instruments = {
        name: {
            "model": emulators[name].model,
            "host": reach,
            "port": port,
            "visa": f"TCPIP0::{reach}::{port}::SOCKET",
            "serial_url": f"socket://{reach}:{port}",
        }
        for name, port in ports.items()
    }
    return {"instruments": instruments, "clock": {"time_scale": clock.scale, "epoch_wall_s": clock.epoch_wall_s}}


def _write_json(path: Path, data: dict[str, Any]) -> None:
    """Write atomically, so a client polling for the file never reads half of it."""
    from labq.atomic import replace_json

    try:
        replace_json(path, data, indent=2)
    except OSError as exc:
        raise InputError(str(path), f"cannot write: {exc.strerror or exc}") from None


def _flush() -> None:
    import sys

    sys.stdout.flush()

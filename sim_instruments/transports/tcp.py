"""Loopback TCP server: every emulator of a lab on its own port (what `labq sim serve` runs).

    server = TcpLab({"lockin1": (sr830, 0), "gauge": (tpg, 0)}, host="127.0.0.1")
    ports = server.start()          # {"lockin1": 40123, ...}; port 0 = any free port
    ...
    server.close()

The server carries bytes and nothing else: each emulator does its own framing (LF for a SCPI socket,
CR LF and bare ENQ for a TPG's Ethernet port, Modbus RTU frames as a serial-to-Ethernet converter
passes them, CR LF for Espec). A reply leaves no earlier than the emulator's `ready_at` on the lab
clock. Each instrument listens to one client at a time (a newer connection replaces the older), as a
TPG's Ethernet port or a serial-to-Ethernet converter does. Accepted sockets get TCP_NODELAY, and
TCP_QUICKACK after every read, so a client that leaves Nagle on still sees sub-millisecond replies
(docs/python_stack.md#nagle-stall).

One lock serialises every emulator, because they share one world; it is fair (first come, first served)
and held for at most `FEED_SLICE_BYTES` of one client's input at a time, so a client flooding one
instrument (garbage, a 10 MB line) delays another instrument's reply by one slice, not by the flood.
Each emulator bounds its own input buffer (docs/reliability.md). An idle line is polled with
`feed(b"")` for the connection's whole life (every `IDLE_POLL_S`, sooner when a deferred reply falls
due), so an instrument may speak unprompted: a gauge streaming after power-up or after `COM`, a reply
that `*WAI` held. Replies are sent outside the lock; a client that stops reading blocks only its own
connection, which is dropped once a reply has waited `send_timeout_s` to be taken. Finished
connections' threads are forgotten, so a server that has seen many connections holds no more than it
serves.
"""

from __future__ import annotations

import contextlib
import socket
import threading
from collections.abc import Iterator
from typing import Any

from labq.sim_instruments.transports.faults import LinkDown

IDLE_POLL_S = 0.1  # wall seconds between idle polls of a quiet connection
MIN_POLL_S = 0.002  # the shortest wait for a deferred reply (wall seconds)
FEED_SLICE_BYTES = 4096  # the most input one emulator takes per hold of the world lock
RECV_BYTES = 65536
SEND_TIMEOUT_S = 10.0  # wall seconds a reply may wait for a client that does not read
BACKLOG = 64  # pending connections per listening socket
_QUICKACK = getattr(socket, "TCP_QUICKACK", None)


class TcpLab:
    """One listening socket per instrument, one thread per connection."""

    def __init__(self, instruments: dict[str, tuple[Any, int]], host: str = "127.0.0.1") -> None:
        self.instruments = dict(instruments)
        self.host = host
        self.lock = FairLock()  # the world is shared: one exchange at a time, in order of arrival
        self.send_timeout_s = SEND_TIMEOUT_S
        self.ports: dict[str, int] = {}
        self._stop = threading.Event()
        self._listeners: list[socket.socket] = []
        self._clients: set[socket.socket] = set()
        self._current: dict[str, socket.socket] = {}  # the connection each instrument listens to
        self._threads: list[threading.Thread] = []

    def start(self) -> dict[str, int]:
        """Bind every port (raising `OSError` if one is taken) and start serving; returns name -> port."""
        try:
            for name, (emulator, port) in self.instruments.items():
                sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                self._listeners.append(sock)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                try:
                    sock.bind((self.host, int(port)))
                except OSError as exc:
                    raise OSError(exc.errno, f"{name}: port {port}: {exc.strerror}") from None
                sock.listen(BACKLOG)
                sock.settimeout(0.2)
                self.ports[name] = sock.getsockname()[1]
                self._spawn(self._accept_loop, name, emulator, sock)
        except OSError:
            self.close()
            raise
        return dict(self.ports)

    def _spawn(self, target: Any, *args: Any) -> None:
        thread = threading.Thread(target=target, args=args, name=f"labq-sim-{args[0]}", daemon=True)
        self._threads = [t for t in self._threads if t.is_alive()]  # finished connections forgotten
        self._threads.append(thread)
        thread.start()

    def _accept_loop(self, name: str, emulator: Any, listener: socket.socket) -> None:
        while not self._stop.is_set():
            try:
                conn, _addr = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                with self.lock:
                    check = getattr(emulator, "check_connect", None)
                    if check is not None:
                        check()
                    # One client at a time: the newer connection replaces the older one, whose
                    # unprocessed bytes are dropped, and the instrument forgets a half-received command.
                    old = self._current.get(name)
                    if old is not None:
                        _shut(old)
                    self._current[name] = conn
                    emulator.reset_input()
            except LinkDown:
                _shut(conn)  # the instrument is still down: the client sees the connection closed
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)  # a vanished peer is found in time
            conn.settimeout(IDLE_POLL_S)
            self._clients.add(conn)
            self._spawn(self._serve, name, emulator, conn)

    def _serve(self, name: str, emulator: Any, conn: socket.socket) -> None:
        try:
            while not self._stop.is_set():
                conn.settimeout(self._poll_s(emulator))
                try:
                    data = conn.recv(RECV_BYTES)
                except TimeoutError:
                    data = None  # idle: let the instrument speak (a stream, a deferred reply)
                if data == b"":
                    return  # the client closed
                if data and _QUICKACK is not None:
                    conn.setsockopt(socket.IPPROTO_TCP, _QUICKACK, 1)
                for piece in _slices(data or b""):
                    with self.lock:
                        if self._current.get(name) is not conn:
                            return  # replaced by a newer connection
                        out = emulator.feed(piece)
                        ready_at = emulator.ready_at
                    if out:
                        self._wait_until(emulator.clock, ready_at)
                        conn.settimeout(self.send_timeout_s)
                        conn.sendall(out)  # outside the lock: a slow reader stalls only itself
        except LinkDown:
            return  # an injected disconnect: drop the connection
        except OSError:
            return  # the client went away, or did not take a reply within send_timeout_s
        finally:
            self._clients.discard(conn)
            with self.lock:
                if self._current.get(name) is conn:
                    del self._current[name]
            _shut(conn)

    @staticmethod
    def _poll_s(emulator: Any) -> float:
        """Wall seconds to wait for input before the next idle poll: `IDLE_POLL_S`, or until a deferred
        reply falls due on the lab clock."""
        clock = emulator.clock
        if getattr(clock, "advance", None) is not None:
            return IDLE_POLL_S  # a virtual clock: time moves only when someone moves it
        due_s = (emulator.ready_at - clock.now()) / float(getattr(clock, "scale", 1.0))
        return IDLE_POLL_S if due_s <= 0 else min(IDLE_POLL_S, max(due_s, MIN_POLL_S))

    def _wait_until(self, clock: Any, lab_time_s: float) -> None:
        """Hold a reply until `lab_time_s` on the lab clock (a scaled clock runs `scale` times wall time)."""
        advance = getattr(clock, "advance", None)
        if advance is not None:  # a virtual clock (tests): time jumps to the reply
            with self.lock:
                advance(lab_time_s - clock.now())
            return
        scale = float(getattr(clock, "scale", 1.0))
        while not self._stop.is_set():
            due = lab_time_s - clock.now()
            if due <= 0:
                return
            self._stop.wait(min(due / scale, 0.5))

    def close(self) -> None:
        """Stop accepting, drop every connection and join the threads."""
        self._stop.set()
        for sock in self._listeners:
            with contextlib.suppress(OSError):
                sock.close()
        for conn in list(self._clients):
            _shut(conn)
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(timeout=2.0)
        self._listeners.clear()
        self._threads.clear()

    def __enter__(self) -> TcpLab:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _shut(conn: socket.socket) -> None:
    with contextlib.suppress(OSError):
        conn.shutdown(socket.SHUT_RDWR)
    with contextlib.suppress(OSError):
        conn.close()


def _slices(data: bytes) -> Iterator[bytes]:
    """`data` in pieces of at most `FEED_SLICE_BYTES` (b"" once for an idle poll)."""
    if not data:
        yield b""
        return
    view = memoryview(data)
    for start in range(0, len(data), FEED_SLICE_BYTES):
        yield bytes(view[start : start + FEED_SLICE_BYTES])


class FairLock:
    """A non-reentrant lock granted in order of request, so no thread can re-take it ahead of a waiter
    (Python's own lock lets the releasing thread win again, which starves the other instruments)."""

    def __init__(self) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._next_ticket = 0
        self._serving = 0

    def __enter__(self) -> FairLock:
        with self._cond:
            ticket = self._next_ticket
            self._next_ticket += 1
            while self._serving != ticket:
                self._cond.wait()
        return self

    def __exit__(self, *exc: object) -> None:
        with self._cond:
            self._serving += 1
            self._cond.notify_all()

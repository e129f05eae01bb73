"""What every emulator is: bytes in, bytes out, over a command table that reads and changes the world.

Transports (in-process pyvisa backend, pyserial handler, TCP server) call only `feed`, `ready_at` and
`reset_input` (and, on GPIB, `serial_poll` / `device_clear` where an emulator has them); they never know
which instrument they carry. Line-framed ASCII instruments subclass `LineEmulator` and implement
`handle(line)`, or `respond(line)` where they frame their replies themselves (SR830: several per line,
binary ones bare); SCPI instruments subclass `scpi.ScpiEmulator`; byte-framed ones (TPG's bare ENQ,
Modbus RTU) override `feed`. A command an instrument refuses raises `Refused` with what the instrument
reports for it (an error number, a status bit, a message), which each emulator turns into its own reply.
"""

from __future__ import annotations

import re
from collections import deque
from typing import Any


class Refused(Exception):
    """The instrument refuses a command; `code` is what it reports (e.g. SCPI -113, Modbus 02, `PARA ERR`)."""

    def __init__(self, code: Any) -> None:
        super().__init__(code)
        self.code = code


class Emulator:
    """One simulated instrument. `model` is the instrument's own model name (e.g. "SR830")."""

    model: str = ""

    def __init__(self, lab: Any, name: str, **options: Any) -> None:
        self.lab, self.name = lab, name
        self.clock = lab.clock
        self.options = options
        self.ready_at = 0.0  # clock time before which the pending reply may not be delivered

    def feed(self, data: bytes) -> bytes:
        """Take bytes from the host; return the bytes the instrument sends back (may be empty)."""
        raise NotImplementedError

    def reset_input(self) -> None:
        """Forget a partly received command (a new connection, or the host cleared the line)."""

    def busy_for(self, seconds: float) -> None:
        """Hold the next reply back until `seconds` from now (e.g. a sweep before `*OPC?` answers)."""
        self.ready_at = max(self.ready_at, self.clock.now() + seconds)


class LineEmulator(Emulator):
    """An ASCII instrument whose commands end with one of `line_terminators` (CR or LF unless the
    instrument says otherwise) and whose replies end with `reply_terminator`.

    The input buffer holds at most `max_input_bytes` (the partial line and, while `holding`, the lines
    waiting behind it): a line that would overflow it is discarded up to its terminator and the
    instrument reports it its own way (`input_overflow`), as an input queue that overflows does. Framing
    is linear in the bytes received: each byte is scanned once for a terminator."""

    reply_terminator: bytes = b"\n"
    line_terminators: bytes = b"\r\n"  # any one of these bytes ends a command
    max_input_bytes: int = 4096

    def __init__(self, lab: Any, name: str, **options: Any) -> None:
        super().__init__(lab, name, **options)
        self._partial = bytearray()  # the line being received
        self._lines: deque[bytes] = deque()  # received lines not yet executed (while `holding`)
        self._queued_bytes = 0  # their total length
        self._discarding = False  # inside a line that overflowed the buffer: dropped to its terminator
        self._terminator = re.compile(b"[" + re.escape(self.line_terminators) + b"]")

    def feed(self, data: bytes) -> bytes:
        out = bytearray(self._run_lines())
        start, size = 0, len(data)
        while start < size:
            found = self._terminator.search(data, start)
            end = found.start() if found else size
            piece, start = data[start:end], (found.end() if found else size)
            if self._discarding:
                self._discarding = found is None
                continue
            if self._queued_bytes + len(self._partial) + len(piece) > self.max_input_bytes:
                self._partial.clear()  # the input buffer is full: this line is lost
                self._discarding = found is None
                out += self.input_overflow()
                continue
            self._partial += piece
            if found:
                self._lines.append(bytes(self._partial))
                self._queued_bytes += len(self._partial)
                self._partial.clear()
                out += self._run_lines()
        return bytes(out)

    @property
    def buffered_bytes(self) -> int:
        """Bytes held in the input buffer (the partial line and the lines waiting behind `holding`)."""
        return len(self._partial) + self._queued_bytes

    def _run_lines(self) -> bytes:
        out = bytearray()
        while self._lines and not self.holding():
            line = self._lines.popleft()
            self._queued_bytes -= len(line)
            if line.strip():
                out += self.respond(line.decode("ascii", errors="replace"))
        return bytes(out)

    def input_overflow(self) -> bytes:
        """What the instrument does when a line overflows its input buffer (the line is discarded):
        set its error bit or queue its error; the bytes it sends back, if any."""
        return b""

    def holding(self) -> bool:
        """Whether received lines must wait unparsed (an IEEE 488.2 `*WAI` until an operation completes)."""
        return False

    def respond(self, line: str) -> bytes:
        """Every byte sent back for one received line: `handle`'s reply and `reply_terminator`, or nothing
        for None. An instrument with several replies to one line, each framed on its own, overrides this."""
        reply = self.handle(line)
        if reply is None:
            return b""
        return (reply.encode("ascii") if isinstance(reply, str) else reply) + self.reply_terminator

    def reset_input(self) -> None:
        self._partial.clear()
        self._lines.clear()
        self._queued_bytes = 0
        self._discarding = False

    def handle(self, line: str) -> str | bytes | None:
        """One received line (without its terminator); None sends nothing, as the instrument would."""
        raise NotImplementedError

"""`VisaLink`: a message-based pyvisa resource (GPIB, VXI-11, raw SCPI sockets, ASRL, USBTMC)."""

from __future__ import annotations

import contextlib
import socket
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar, Unpack

from labq.drivers.link.base import Link, LinkOptions

from labq.errors import DisconnectedError, InstrumentTimeout, ProtocolError

if TYPE_CHECKING:
    import numpy as np

T = TypeVar("T")

_RESOURCE_MANAGERS: dict[str, Any] = {}


class VisaLink(Link):
    """A message-based pyvisa resource: text commands, text replies, IEEE-488.2 binary blocks."""

    def __init__(self, resource: str, *, visa_library: str = "@py", **options: Unpack[LinkOptions]) -> None:
        options.setdefault("timeout_s", 2.0)
        super().__init__(**options)
        self.address = self.resource_name = resource
        self.visa_library = visa_library
        self.resource: Any = None
        self.open()

    def frame(self, write_termination: str, read_termination: str) -> None:
        """A message-based resource keeps its own terminations (the bench's, LF by default)."""

    def open(self) -> None:
        import pyvisa

        try:
            rm = _RESOURCE_MANAGERS.get(self.visa_library)
            if rm is None:
                rm = _RESOURCE_MANAGERS[self.visa_library] = pyvisa.ResourceManager(self.visa_library)
            self.resource = rm.open_resource(
                self.resource_name,
                read_termination=self.read_termination,
                write_termination=self.write_termination,
                timeout=int(self.timeout_s * 1000),
            )
        except (pyvisa.errors.VisaIOError, OSError, ValueError) as exc:
            raise DisconnectedError(self.name, f"cannot open {self.resource_name}: {exc}") from None
        self._disable_nagle()

    def _apply_timeout(self) -> None:
        if self.resource is not None:
            with contextlib.suppress(Exception):
                self.resource.timeout = int(self.timeout_s * 1000)

    def _socket(self) -> socket.socket | None:
        """The TCP socket of a pyvisa-py SOCKET session (private API), or None."""
        try:
            sock = getattr(self.resource.visalib.sessions[self.resource.session], "interface", None)
        except (AttributeError, KeyError, TypeError):
            return None
        return sock if isinstance(sock, socket.socket) else None

    def _disable_nagle(self) -> None:
        # PyVISA-py leaves TCP_NODELAY off on SOCKET sessions, which stalls write-write-query by ~40 ms
        # (docs/python_stack.md#nagle-stall). Reach the socket through pyvisa-py's session table where it exists.
        sock = self._socket()
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def _peer_closed(self) -> bool:
        """Whether the far end closed a SOCKET session: pyvisa-py reports that EOF only as a timeout."""
        sock = self._socket()
        if sock is None:
            return False
        try:
            return sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) == b""
        except BlockingIOError:
            return False
        except OSError:
            return True

    def close(self) -> None:
        if self.resource is not None:
            with contextlib.suppress(Exception):
                self.resource.close()
            self.resource = None

    def _call(self, sent: str | bytes, operation: Callable[[], T]) -> T:
        import pyvisa

        if self.resource is None:
            raise DisconnectedError(self.name, "not connected")
        try:
            return operation()
        except pyvisa.errors.VisaIOError as exc:
            if exc.error_code == pyvisa.constants.StatusCode.error_timeout:
                if self._peer_closed():
                    raise DisconnectedError(self.name, f"{sent!r}: the instrument closed the connection") from None
                problem = f"no reply to {sent!r} within {self.timeout_s:g} s"
                raise InstrumentTimeout(self.name, problem) from None
            raise DisconnectedError(self.name, f"{sent!r}: {exc.description}") from None
        except (ConnectionError, OSError, pyvisa.errors.InvalidSession) as exc:
            raise DisconnectedError(self.name, f"{sent!r}: {exc}") from None
        except UnicodeDecodeError as exc:
            got = sent.encode() if isinstance(sent, str) else sent
            raise ProtocolError(self.name, got, exc.object, "reply is not text") from None

    def write(self, text: str) -> None:
        self._sent = text.encode()
        self._call(text, lambda: self.resource.write(text))

    def query(self, text: str) -> str:
        return self._call(text, lambda: self.resource.query(text)).strip()

    def write_bytes(self, data: bytes) -> None:
        self._sent = data
        self._call(data, lambda: self.resource.write_raw(data))

    def read_line(self) -> bytes:
        raw = self._call(self._sent, lambda: self.resource.read_raw())
        end = self.read_termination.encode("ascii")
        return raw[: -len(end)] if end and raw.endswith(end) else raw

    def read_bytes(self, count: int) -> bytes:
        return self._call(self._sent, lambda: self.resource.read_bytes(count))

    def query_float64_block(self, text: str, *, big_endian: bool = False) -> np.ndarray:
        import numpy as np
        import pyvisa

        def exchange() -> np.ndarray:
            try:
                return self.resource.query_binary_values(
                    text,
                    datatype="d",
                    is_big_endian=big_endian,
                    container=np.asarray,
                    header_fmt="ieee",
                    expect_termination=True,
                )
            except (ValueError, pyvisa.errors.InvalidBinaryFormat) as exc:
                got = str(exc).encode()
                raise ProtocolError(self.name, text.encode(), got, "bad binary block") from None

        return self._call(text, exchange)

    def clear_input(self) -> None:
        """Read and drop anything pending, with a short timeout."""
        if self.resource is None:
            return
        saved = self.resource.timeout
        with contextlib.suppress(Exception):
            self.resource.timeout = 50
            for _ in range(8):
                self.resource.read_raw()
        with contextlib.suppress(Exception):
            self.resource.timeout = saved

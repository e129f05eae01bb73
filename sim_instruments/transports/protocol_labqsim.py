"""pyserial URL handler `labqsim://NAME`: a serial port wired to an in-process emulator.

    import labq.sim_instruments.transports            # adds this package to serial.protocol_handler_packages
    registry.register_serial("gauge", tpg_emulator)
    port = serial.serial_for_url("labqsim://gauge", baudrate=9600, timeout=1.0)

Bytes take their wire time at the port's baud rate (10 bits per byte) on the lab clock, a read waits on
that clock for at most the port's timeout, and a dropped link raises `SerialException` until reopened.
PyVISA-py's ASRL sessions pass their board string to `serial_for_url`, so `ASRLlabqsim://gauge::INSTR`
works through `@py` too.
"""

from __future__ import annotations

from labq.sim_instruments.transports import registry
from labq.sim_instruments.transports.faults import LinkDown
from labq.sim_instruments.transports.pipe import Pipe
from labq.sim_instruments.transports.registry import Wire
from serial.serialutil import PortNotOpenError, SerialBase, SerialException

SCHEME = "labqsim://"


class Serial(SerialBase):
    """A pyserial port whose far end is a registered emulator."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        self._pipe: Pipe | None = None
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        if self.is_open:
            raise SerialException("Port is already open.")
        url = str(self._port)
        if not url.lower().startswith(SCHEME):
            raise SerialException(f"expected a {SCHEME}NAME URL, not {url!r}")
        name = url[len(SCHEME) :].split("?", 1)[0].strip("/")
        endpoint = registry.serial_endpoint(name)
        if endpoint is None:
            raise SerialException(f"no simulated instrument registered as {url!r}")
        try:
            self._pipe = Pipe(endpoint, Wire("serial", int(self._baudrate)))
        except LinkDown as exc:
            raise SerialException(str(exc)) from None
        self.is_open = True
        self._reconfigure_port()

    def close(self) -> None:
        self.is_open = False
        self._pipe = None

    def _reconfigure_port(self) -> None:
        if not isinstance(self._baudrate, int) or self._baudrate <= 0:
            raise ValueError(f"invalid baudrate: {self._baudrate!r}")
        if self._pipe is not None:
            self._pipe.wire = Wire("serial", self._baudrate)

    def _live_pipe(self) -> Pipe:
        if not self.is_open or self._pipe is None:
            raise PortNotOpenError()
        return self._pipe

    @property
    def in_waiting(self) -> int:
        pipe = self._live_pipe()
        try:
            if not pipe.ready_bytes():
                pipe.wait(0.0)
        except LinkDown as exc:
            raise SerialException(str(exc)) from None
        return pipe.ready_bytes()

    def read(self, size: int = 1) -> bytes:
        pipe = self._live_pipe()
        out = bytearray()
        remaining = self._timeout
        clock = pipe.clock
        try:
            while len(out) < size:
                if not pipe.ready_bytes():
                    started = clock.now()
                    if not pipe.wait(remaining):
                        break
                    if remaining is not None:
                        remaining = max(0.0, remaining - (clock.now() - started))
                got, _end = pipe.take(size - len(out))
                out += got
        except LinkDown as exc:
            raise SerialException(str(exc)) from None
        return bytes(out)

    def write(self, data: bytes) -> int:
        pipe = self._live_pipe()
        try:
            return pipe.write(bytes(data))
        except LinkDown as exc:
            raise SerialException(str(exc)) from None

    def reset_input_buffer(self) -> None:
        self._live_pipe().discard()

    def reset_output_buffer(self) -> None:
        self._live_pipe()

    @property
    def out_waiting(self) -> int:
        return 0

    def _update_break_state(self) -> None:
        self._live_pipe()

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True

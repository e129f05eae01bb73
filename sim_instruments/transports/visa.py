"""pyvisa backend "@labq": VISA resources served by in-process emulators, on the lab's clock.

    registry.register_visa("GPIB0::8::INSTR", sr830_emulator)
    rm = pyvisa.ResourceManager("@labq")
    lockin = rm.open_resource("GPIB::8", read_termination="\\n", write_termination="\\n")

pyvisa still builds its usual resource classes (GPIBInstrument, TCPIPSocket...), so a driver cannot tell
this from hardware. Reads honour VI_ATTR_TERMCHAR / TERMCHAR_EN; a GPIB (or VXI-11) reply also ends with
END, a raw socket's does not, so on a SOCKET resource without a read termination a read times out as it
does on pyvisa-py. Timeouts are charged to the lab clock (see `pipe`). `read_stb` and `clear` use the
emulator's `serial_poll()` / `device_clear()` when it has them, else `*STB?` / an input reset.
"""

from __future__ import annotations

import itertools
from typing import Any

from labq.sim_instruments.transports import registry
from labq.sim_instruments.transports.faults import LinkDown
from labq.sim_instruments.transports.pipe import Pipe
from pyvisa import constants, highlevel, rname
from pyvisa.constants import ResourceAttribute as Attr
from pyvisa.constants import StatusCode
from pyvisa.util import LibraryPath

_DEFAULTS: dict[Any, Any] = {
    Attr.timeout_value: 2000,
    Attr.termchar: 0x0A,
    Attr.termchar_enabled: False,
    Attr.send_end_enabled: True,
    Attr.suppress_end_enabled: False,
    Attr.io_prot: constants.IOProtocol.normal,
    Attr.dma_allow_enabled: False,
    Attr.file_append_enabled: False,
    Attr.tcpip_nodelay: True,
    Attr.tcpip_keepalive: False,
    Attr.asrl_baud_rate: 9600,
}


class _Session:
    def __init__(self, resource: str, endpoint: registry.Endpoint) -> None:
        self.resource, self.endpoint = resource, endpoint
        self.pipe = Pipe(endpoint)
        info = rname.parse_resource_name(resource)
        self.attrs: dict[Any, Any] = dict(_DEFAULTS)
        self.attrs[Attr.resource_name] = resource
        self.attrs[Attr.interface_type] = info.interface_type_const
        self.attrs[Attr.resource_class] = info.resource_class

    def timeout_s(self) -> float | None:
        ms = self.attrs[Attr.timeout_value]
        return None if ms == constants.VI_TMO_INFINITE else ms / 1000.0


class LabqVisaLibrary(highlevel.VisaLibraryBase):
    """The in-process simulated lab as a VISA library."""

    @staticmethod
    def get_library_paths() -> tuple[LibraryPath, ...]:
        return (LibraryPath("labq-in-process"),)

    @staticmethod
    def get_debug_info() -> list[str]:
        return ["labq in-process simulated lab", *registry.visa_resources()]

    def _init(self) -> None:
        self.sessions: dict[int, Any] = {}
        self._ids = itertools.count(1000)

    def _new_session(self, obj: Any) -> int:
        sid = next(self._ids)
        self.sessions[sid] = obj
        return sid

    def _session(self, session: int) -> _Session | None:
        s = self.sessions.get(session)
        return s if isinstance(s, _Session) else None

    # --- resource manager ---------------------------------------------------------------------------
    def open_default_resource_manager(self) -> tuple[int, StatusCode]:
        sid = self._new_session("resource manager")
        return sid, self.handle_return_value(sid, StatusCode.success)

    def list_resources(self, session: int, query: str = "?*::INSTR") -> tuple[str, ...]:
        return tuple(rname.filter(registry.visa_resources(), query))

    def open(
        self,
        session: int,
        resource_name: str,
        access_mode: Any = constants.AccessModes.no_lock,
        open_timeout: int = 0,
    ) -> tuple[int, StatusCode]:
        try:
            name = registry.normalise_resource(resource_name)
        except rname.InvalidResourceName:
            return 0, self.handle_return_value(None, StatusCode.error_invalid_resource_name)
        endpoint = registry.visa_endpoint(name)
        if endpoint is None:
            return 0, self.handle_return_value(None, StatusCode.error_resource_not_found)
        try:
            sess = _Session(name, endpoint)
        except LinkDown:
            return 0, self.handle_return_value(None, StatusCode.error_connection_lost)
        sid = self._new_session(sess)
        return sid, self.handle_return_value(sid, StatusCode.success)

    def close(self, session: int) -> StatusCode:
        if self.sessions.pop(session, None) is None:
            return self.handle_return_value(None, StatusCode.error_invalid_object)
        return StatusCode.success

    # --- attributes ---------------------------------------------------------------------------------
    def get_attribute(self, session: int, attribute: Any) -> tuple[Any, StatusCode]:
        s = self._session(session)
        if s is None:
            return None, self.handle_return_value(None, StatusCode.error_invalid_object)
        if attribute not in s.attrs:
            return None, self.handle_return_value(session, StatusCode.error_nonsupported_attribute)
        return s.attrs[attribute], self.handle_return_value(session, StatusCode.success)

    def set_attribute(self, session: int, attribute: Any, attribute_state: Any) -> StatusCode:
        s = self._session(session)
        if s is None:
            return self.handle_return_value(None, StatusCode.error_invalid_object)
        s.attrs[attribute] = attribute_state
        if attribute == Attr.asrl_baud_rate and s.pipe.wire.kind == "serial":
            s.pipe.wire = registry.Wire("serial", int(attribute_state))  # wire time follows the baud rate
        return self.handle_return_value(session, StatusCode.success)

    # --- I/O ----------------------------------------------------------------------------------------
    def write(self, session: int, data: bytes) -> tuple[int, StatusCode]:
        s = self._session(session)
        if s is None:
            return 0, self.handle_return_value(None, StatusCode.error_invalid_object)
        try:
            n = s.pipe.write(bytes(data))
        except LinkDown:
            return 0, self.handle_return_value(session, StatusCode.error_connection_lost)
        return n, self.handle_return_value(session, StatusCode.success)

    def read(self, session: int, count: int) -> tuple[bytes, StatusCode]:
        s = self._session(session)
        if s is None:
            return b"", self.handle_return_value(None, StatusCode.error_invalid_object)
        stop = s.attrs[Attr.termchar] if s.attrs[Attr.termchar_enabled] else None
        budget = s.timeout_s()
        clock = s.pipe.clock
        out = bytearray()
        try:
            while True:
                started = clock.now()
                if not s.pipe.wait(budget):
                    return bytes(out), self.handle_return_value(session, StatusCode.error_timeout)
                if budget is not None:
                    budget = max(0.0, budget - (clock.now() - started))
                got, message_end = s.pipe.take(count - len(out), stop)
                out += got
                if stop is not None and got.endswith(bytes([stop])):
                    status = StatusCode.success_termination_character_read
                elif len(out) >= count:
                    status = StatusCode.success_max_count_read
                elif message_end and s.pipe.wire.message_end:
                    status = StatusCode.success
                else:
                    continue  # a raw socket or serial line: keep reading until termchar or timeout
                return bytes(out), self.handle_return_value(session, status)
        except LinkDown:
            return bytes(out), self.handle_return_value(session, StatusCode.error_connection_lost)

    def read_stb(self, session: int) -> tuple[int, StatusCode]:
        s = self._session(session)
        if s is None:
            return 0, self.handle_return_value(None, StatusCode.error_invalid_object)
        poll = getattr(s.endpoint.emulator, "serial_poll", None)
        try:
            if poll is not None:
                return int(poll()), self.handle_return_value(session, StatusCode.success)
            reply = s.endpoint.emulator.feed(b"*STB?\n")
            return int(reply.strip() or b"x"), self.handle_return_value(session, StatusCode.success)
        except LinkDown:
            return 0, self.handle_return_value(session, StatusCode.error_connection_lost)
        except ValueError:
            return 0, self.handle_return_value(session, StatusCode.error_nonsupported_operation)

    def clear(self, session: int) -> StatusCode:
        s = self._session(session)
        if s is None:
            return self.handle_return_value(None, StatusCode.error_invalid_object)
        s.pipe.discard()
        s.pipe.reset_instrument_input()
        device_clear = getattr(s.endpoint.emulator, "device_clear", None)
        if device_clear is not None:
            device_clear()
        return self.handle_return_value(session, StatusCode.success)

    def flush(self, session: int, mask: Any) -> StatusCode:
        s = self._session(session)
        if s is None:
            return self.handle_return_value(None, StatusCode.error_invalid_object)
        read_flags = constants.BufferOperation.discard_read_buffer | constants.BufferOperation.discard_read_buffer_no_io
        if int(mask) & int(read_flags):
            s.pipe.discard()
        return self.handle_return_value(session, StatusCode.success)

    def assert_trigger(self, session: int, protocol: Any) -> StatusCode:
        s = self._session(session)
        if s is None:
            return self.handle_return_value(None, StatusCode.error_invalid_object)
        trigger = getattr(s.endpoint.emulator, "trigger", None)
        try:
            if trigger is not None:
                trigger()
            else:
                s.pipe.write(b"*TRG\n")
        except LinkDown:
            return self.handle_return_value(session, StatusCode.error_connection_lost)
        return self.handle_return_value(session, StatusCode.success)

    def lock(
        self, session: int, lock_type: Any, timeout: int, requested_key: str | None = None
    ) -> tuple[str, StatusCode]:
        return requested_key or "", self.handle_return_value(session, StatusCode.success)

    def unlock(self, session: int) -> StatusCode:
        return self.handle_return_value(session, StatusCode.success)

    def disable_event(self, session: int, event_type: Any, mechanism: Any) -> StatusCode:
        return self.handle_return_value(session, StatusCode.success)

    def discard_events(self, session: int, event_type: Any, mechanism: Any) -> StatusCode:
        return self.handle_return_value(session, StatusCode.success)


WRAPPER_CLASS = LabqVisaLibrary

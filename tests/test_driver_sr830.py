"""SR830 driver, wire level: the exact bytes of the manual's command set, against a scripted link.

Literals come from docs/instruments/sr830.md (tagged [M p. N] = the SR830 manual's page, or [C] =
PyMeasure's SR830 tests), not from our emulator; the conformance corpus replays are in
tests/test_conformance_corpus.py.
"""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from labq.drivers import srs_sr830
from labq.drivers.srs_sr830 import SENSITIVITIES_V, SR830, TIME_CONSTANTS_S, parse_status_byte, ringdown_settings
from support import served_clock, sim_serve
from test_driver_base import FakeLink

from labq.errors import InputError, InstrumentError, LimitError, ProtocolError

IDN = "Stanford_Research_Systems,SR830,s/n12345,ver1.07"  # *IDN? reply [C: pymeasure test_id]


def preamble(outx: str = "OUTX 1", *extra: tuple[bytes, Any]) -> list[tuple[bytes, Any]]:
    return [
        (f"{outx}\n".encode(), None),  # OUTX 0 = RS-232, 1 = GPIB [M p. 5-10]
        (b"*IDN?\n", IDN),
        (b"FMOD 1\n", None),  # internal reference, stepped-sweep recipe step 1
        (b"HARM 1\n", None),
        (b"OFSL 3\n", None),  # OFSL 3 = 24 dB/oct
        *extra,
        (b"*ESR?\n", "0"),  # "Check *ESR? after configuring"
    ]


def lockin(script: list[tuple[bytes, Any]], pre: list[tuple[bytes, Any]] | None = None, **kw: Any):
    limits = kw.pop("limits", None)
    link = FakeLink((pre if pre is not None else preamble()) + script)
    return SR830(link, name="lockin1", limits=limits, **kw), link


def test_the_index_tables_match_the_manual() -> None:
    # [M pp. 5-6, 5-12]: OFLT 4 = 1 ms, 8 = 100 ms, 10 = 1 s; SENS 0 = 2 nV, 14 = 100 µV, 25 = 0.5 V, 26 = 1 V
    assert (TIME_CONSTANTS_S[4], TIME_CONSTANTS_S[8], TIME_CONSTANTS_S[10]) == (1e-3, 0.1, 1.0)
    assert len(TIME_CONSTANTS_S) == 20 and TIME_CONSTANTS_S[-1] == 30e3
    assert (SENSITIVITIES_V[0], SENSITIVITIES_V[14], SENSITIVITIES_V[25], SENSITIVITIES_V[26]) == (
        2e-9,
        100e-6,
        0.5,
        1.0,
    )
    assert len(SENSITIVITIES_V) == 27
    assert srs_sr830.SAMPLE_RATES_HZ[13] == 512.0  # SRAT 13 = 512 Hz


def test_serial_selects_the_rs232_interface_before_anything_else() -> None:
    _, link = lockin([], pre=preamble("OUTX 0"), interface="serial")
    assert link.sent[0] == b"OUTX 0\n" and link.done


def test_options_configure_time_constant_and_sensitivity() -> None:
    # docs/python_stack.md#pymeasures-sr830: time_constant = 0.1 -> OFLT8, sensitivity = 1e-3 -> SENS17
    _, link = lockin(
        [], pre=preamble("OUTX 1", (b"OFLT 8\n", None), (b"SENS 17\n", None)), time_constant_s=0.1, sensitivity_v=1e-3
    )
    assert link.done


def test_an_execution_error_after_configuring_is_reported() -> None:
    pre = preamble()
    pre[-1] = (b"*ESR?\n", "16")  # ESR bit 4 EXE [M p. 5-21]
    with pytest.raises(InstrumentError, match="execution error"):
        lockin([], pre=pre)


def test_a_foreign_instrument_is_refused() -> None:
    link = FakeLink([(b"OUTX 1\n", None), (b"*IDN?\n", "LabQ,FakeDMM,0001,1.0")])
    with pytest.raises(InstrumentError, match="not an SR830"):
        SR830(link, name="lockin1")


def test_bad_options_are_input_errors() -> None:
    with pytest.raises(InputError, match="interface"):
        SR830(FakeLink([]), name="lockin1", interface="usb")


def test_settings_read_and_write_the_manuals_bytes() -> None:
    drv, link = lockin(
        [
            (b"FREQ?\n", "1000.00"),  # SNAP? example's reference value [M p. 5-15]
            (b"FREQ 4.000000e+03\n", None),  # InstrumentKit form `FREQ 1.000000e+03`
            (b"SENS?\n", "14"),  # pymeasure test ("SENS?", "14") -> 100 µV
            (b"OFLT?\n", "10"),  # 10 = 1 s
            (b"SNAP? 1,2\n", "-4.17234e-007,-5.9605e-007"),  # pymeasure test pair
        ]
    )
    assert drv.frequency_hz == 1000.0
    drv.frequency_hz = 4e3
    assert drv.sensitivity_v == 100e-6 and drv.time_constant_s == 1.0
    assert drv.xy_v == [-4.17234e-7, -5.9605e-7]
    assert link.done


def test_drive_and_its_minimum() -> None:
    drv, link = lockin([(b"SLVL 0.500\n", None), (b"SLVL 0.004\n", None), (b"SLVL 0.004\n", None)])
    drv.set_drive_v(0.5)
    drv.drive_off()  # SLVL 0.004 V: it cannot be set to 0 [M p. 5-4]
    drv.safe_state()
    assert link.done


def test_drive_outside_the_instrument_or_bench_is_refused_before_any_write() -> None:
    drv, link = lockin([], limits={"drive_v": [0.004, 0.1], "frequency_hz": [1e3, 10e3]})
    sent = len(link.sent)
    for bad in (0.0, 0.5, 6.0, float("nan")):
        with pytest.raises(LimitError):
            drv.set_drive_v(bad)
    with pytest.raises(LimitError):
        drv.frequency_response(500.0, 4e3, 11, settle_s=1.0, integration_s=0.1)
    with pytest.raises(LimitError):
        drv.ringdown(20e3, excite_s=1.0, record_s=1.0, time_constant_s=0.01, sample_rate_hz=64.0)
    assert len(link.sent) == sent


def test_stepped_sweep_waits_ranges_up_on_overload_and_snaps() -> None:
    drv, link = lockin(
        [
            (b"OFLT 8\n", None),
            (b"*ESR?\n", "0"),
            (b"SENS?\n", "14"),
            (b"FREQ 3.990000e+03\n", None),
            (b"FREQ?\n", "3990.00"),  # the held frequency is recorded
            (b"LIAS?\n", "0"),
            (b"SNAP? 1,2\n", "1.0e-005,2.0e-006"),
            (b"FREQ 4.000000e+03\n", None),
            (b"FREQ?\n", "4000.00"),
            (b"LIAS?\n", "1"),  # LIAS bit 0: input/reserve overload -> raise SENS [M p. 5-21]
            (b"SENS 15\n", None),
            (b"LIAS?\n", "0"),
            (b"SNAP? 1,2\n", "0.951359,0.0253297"),
            (b"SLVL?\n", "0.100"),
        ]
    )
    fr = drv.frequency_response(3990.0, 4000.0, 2, settle_s=0.5, integration_s=0.1)
    assert link.done
    np.testing.assert_allclose(fr.frequency_hz, [3990.0, 4000.0])
    np.testing.assert_allclose(fr.response, [1e-5 + 2e-6j, 0.951359 + 0.0253297j])
    # wait per point: max(settle 0.5 s, 10 tau at 24 dB/oct = 1 s); the re-range waits another 1 s
    np.testing.assert_allclose(fr.time_s, [1.0, 3.0])
    assert fr.settings["time_constant_s"] == 0.1 and fr.settings["sensitivity_v"] == 200e-6
    assert fr.settings["sensitivity_steps_up"] == 1 and fr.settings["drive_v"] == 0.1


def test_a_garbled_snap_is_retried_not_returned() -> None:
    drv, link = lockin([(b"SNAP? 1,2\n", "1.0e-3,"), (b"SNAP? 1,2\n", "1.0e-3,2.0e-3")])
    assert drv.xy_v == [1e-3, 2e-3]
    assert len(link.faults) == 1 and "SNAP? 1,2" in link.faults[0]


def test_persistent_garbage_raises_protocol_error_naming_the_bytes() -> None:
    drv, _ = lockin([(b"SNAP? 1,2\n", "1.0e-3,")] * 3)
    with pytest.raises(ProtocolError) as info:
        _ = drv.xy_v
    assert info.value.instrument == "lockin1" and info.value.got == b"1.0e-3,"


def test_ringdown_buffers_x_and_y_and_cuts_the_drive_at_t0() -> None:
    x = "1.000000e-003,9.000000e-004,8.100000e-004,7.290000e-004,"  # TRCA? form: a comma after each [M p. 5-16]
    y = "-1.234567e-009,+7.654321e-009,0.000000e+000,1.000000e-009,"
    drv, link = lockin(
        [
            (b"SLVL 0.100\n", None),
            (b"FREQ 4.000000e+03\n", None),
            (b"FREQ?\n", "4000.00"),
            (b"OFLT 7\n", None),  # 30 ms: the largest <= 50 ms
            (b"DDEF 1,0,0\n", None),
            (b"DDEF 2,0,0\n", None),  # displays (and so the buffer) show X and Y
            (b"SRAT 6\n", None),  # 62.5 mHz x 2^6 = 4 Hz
            (b"SEND 0\n", None),
            (b"SLVL 0.100\n", None),
            (b"*ESR?\n", "0"),
            (b"SENS?\n", "20"),
            (b"LIAS?\n", "0"),
            (b"REST\n", None),
            (b"STRT\n", None),
            (b"SLVL 0.004\n", None),
            (b"SPTS?\n", "0"),  # the lock-in's own count at the cut (the client's timing is checked against it)
            (b"PAUS\n", None),
            (b"SPTS?\n", "4"),
            (b"TRCA? 1,0,4\n", x),
            (b"TRCA? 2,0,4\n", y),
        ]
    )
    drv.set_drive_v(0.1)
    rd = drv.ringdown(4e3, excite_s=5.0, record_s=1.0, time_constant_s=0.05, sample_rate_hz=4.0)
    assert link.done
    np.testing.assert_allclose(rd.time_s, [0.0, 0.25, 0.5, 0.75])
    np.testing.assert_allclose(rd.envelope.real, [1e-3, 9e-4, 8.1e-4, 7.29e-4])
    np.testing.assert_allclose(rd.envelope.imag, [-1.234567e-9, 7.654321e-9, 0.0, 1e-9])
    assert rd.time_constant_s == 0.03 and rd.filter_order == 4 and rd.demod_hz == 4e3
    assert rd.drive_off_time_s == pytest.approx(5.0)  # after the excitation, on the virtual clock
    assert rd.settings["sample_rate_hz"] == 4.0 and rd.settings["residual_drive_v"] == 0.004
    assert drv.clock.now() == pytest.approx(6.0)


def test_ringdown_settings_fit_the_record_in_the_buffer() -> None:
    # 100 s x 128 Hz = 12800 <= 16383 points; 256 and 512 Hz would overflow: SRAT 11
    assert ringdown_settings(100.0, 1e-3, 512.0) == (4, 11)
    assert ringdown_settings(1.0, 0.05, 4.0) == (7, 6)  # 30 ms <= 50 ms; exactly 4 Hz
    assert ringdown_settings(1.0, 1e-6, 1e4) == (0, 13)  # below the shortest / above the fastest


def test_the_buffer_is_read_in_chunks_and_a_garbled_chunk_is_retried(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(srs_sr830, "TRACE_CHUNK", 2)
    drv, link = lockin(
        [
            (b"TRCA? 1,0,2\n", "1.0e-003,2.0e-003"),  # no trailing comma: not the manual's form
            (b"TRCA? 1,0,2\n", "1.0e-003,2.0e-003,"),
            (b"TRCA? 1,2,1\n", "3.0e-003,"),
        ]
    )
    np.testing.assert_allclose(drv._trace(1, 3), [1e-3, 2e-3, 3e-3])
    assert link.done and len(link.faults) == 1


@given(st.text())
def test_status_byte_parser_lets_nothing_but_protocol_error_escape(reply: str) -> None:
    with contextlib.suppress(ProtocolError):
        assert 0 <= parse_status_byte(reply) <= 255


def test_the_role_is_a_resonance_probe() -> None:
    from labq.roles import ResonanceProbe

    drv, _ = lockin([])
    assert isinstance(drv, ResonanceProbe) and drv.supports_ringdown


# ------------------------------------------------------------------ end to end, against the simulated lab
# The driver over the real pyvisa / pyserial stacks, the emulator behind them, and the world's truth.

SEALED_100PA = {"package": "sealed", "sealing_pressure_pa": 100.0}  # Q ~ 6e3: tau ~ 0.5 s, quick to run


def simulated_lockin(clock: Any, **emulator_options: Any) -> tuple[Any, Any, dict[str, float]]:
    from labq.sim_instruments.emulators.sr830 import SR830Emulator
    from labq.sim_instruments.world.lab import Lab

    lab = Lab.for_tests(clock, seed=3, duts={"gyro": {"probe": "lockin", **SEALED_100PA}})
    emulator = SR830Emulator(lab, "lockin", **emulator_options)
    return lab, emulator, lab.truth()["duts"]["gyro"]["modes"]["drive"]


def fitted_tau_s(rd: Any, tau_s: float) -> float:
    """Exponential decay time of |z - z_inf| over 10 filter time constants .. 3 tau.

    z_inf (the steady response to the 4 mV residual drive) is the mean beyond 9 tau.
    """
    z_inf = rd.envelope[rd.time_s > 9 * tau_s].mean()
    window = (rd.time_s > 10 * rd.time_constant_s) & (rd.time_s < 3 * tau_s)
    slope = np.polyfit(rd.time_s[window], np.log(np.abs(rd.envelope[window] - z_inf)), 1)[0]
    return -1.0 / slope


def ringdown_of(drv: SR830, truth: dict[str, float]) -> Any:
    f0, tau = truth["f0_hz"], truth["ringdown_tau_s"]
    drv.set_drive_v(0.5)
    rd = drv.ringdown(f0, excite_s=10 * tau, record_s=12 * tau, time_constant_s=tau / 10, sample_rate_hz=50 / tau)
    rate = rd.settings["sample_rate_hz"]
    assert rate == 128.0 and rd.time_constant_s == 0.03  # >= 50 points per tau; TC <= tau/10
    np.testing.assert_allclose(np.diff(rd.time_s), 1.0 / rate)
    assert 0.0 <= rd.time_s[0] < 1.0 / rate
    assert rd.time_s[-1] >= 12 * tau - 2.0 / rate  # PAUS may land late on a loaded scaled clock, not early
    return rd


def test_in_process_stepped_sweep_finds_the_true_resonance() -> None:
    from labq.drivers.link import VisaLink
    from labq.sim_instruments.transports import registry

    from labq.clock import VirtualClock

    clock = VirtualClock()
    _, emulator, truth = simulated_lockin(clock)
    endpoint = registry.register_visa("GPIB0::8::INSTR", emulator)
    try:
        link = VisaLink("GPIB0::8::INSTR", name="lockin", clock=clock, visa_library="@labq")
        drv = SR830(link, name="lockin", clock=clock, sensitivity_v=1e-3)
        assert drv.identify().startswith("Stanford_Research_Systems,SR830")
        f0, tau, width = truth["f0_hz"], truth["ringdown_tau_s"], truth["linewidth_hz"]
        drv.set_drive_v(0.1)
        fr = drv.frequency_response(f0 - 1.5, f0 + 1.5, 21, settle_s=5 * tau, integration_s=0.03)
        step = 3.0 / 20
        peak = fr.frequency_hz[np.argmax(np.abs(fr.response))]
        assert abs(peak - f0) <= step  # the grid's resolution
        half = fr.frequency_hz[np.abs(fr.response) >= np.abs(fr.response).max() / np.sqrt(2)]
        assert width - 2 * step <= np.ptp(half) <= width + 2 * step  # FWHM, within the grid
        assert np.all(np.diff(fr.time_s) >= 5 * tau)  # each point waited for the resonator
        rd = ringdown_of(drv, truth)
        # Q = pi f0 tau; 10 %: readout noise, the filter's tail and the residual drive over a 3-tau
        # window give a few % (measured -3 % .. +3 % over seeds); a wrong time axis is off by a factor.
        assert np.pi * f0 * fitted_tau_s(rd, tau) == pytest.approx(truth["q"], rel=0.10)
        drv.safe_state()
        assert emulator.s["slvl"] == 0.004
    finally:
        registry.unregister(endpoint)


def test_over_tcp_on_rs232_through_pyserial_socket() -> None:
    from labq.drivers.link import SerialLink
    from labq.sim_instruments.transports.tcp import TcpLab

    from labq.clock import ScaledClock

    clock = ScaledClock(20.0)
    _, emulator, truth = simulated_lockin(clock, interface="rs232", reply_terminator="\r")
    with TcpLab({"lockin": (emulator, 0)}) as server:
        port = server.start()["lockin"]
        link = SerialLink(f"socket://127.0.0.1:{port}", name="lockin", clock=clock, timeout_s=2.0)
        drv = SR830(link, name="lockin", clock=clock, interface="serial", sensitivity_v=1e-3)
        assert emulator.outx == 0  # without OUTX 0 an RS-232 SR830 stays silent
        rd = ringdown_of(drv, truth)
        # On a scaled clock the moment of the cut is only known to the server's latency x the scale
        # (50 ms wall = 1 s lab under load), so here the record must show a decay, not a precise Q.
        r = np.abs(rd.envelope)
        assert r[-20:].mean() < 0.2 * r[:20].mean()
        drv.close()


@pytest.mark.parametrize(
    ("faults", "seen"),
    [
        ({"timeout_probability": 0.1}, "InstrumentTimeout"),
        ({"corrupt_byte_probability": 0.003, "drop_byte_probability": 0.003}, "ProtocolError"),
        ({"disconnect_after_writes": 12, "down_s": 0.02}, "disconnect"),
    ],
    ids=["timeouts", "garbled", "disconnect"],
)
def test_faults_end_in_a_retry_a_reconnect_or_a_typed_error(faults: dict[str, Any], seen: str) -> None:
    from labq.drivers.link import VisaLink
    from labq.sim_instruments.transports import registry
    from labq.sim_instruments.transports.faults import FaultyEmulator, spec_from_mapping

    from labq.clock import VirtualClock
    from labq.errors import LabqError

    clock = VirtualClock()
    _, emulator, truth = simulated_lockin(clock)
    faulty = FaultyEmulator(emulator, spec_from_mapping(faults), seed=5)
    endpoint = registry.register_visa("GPIB0::9::INSTR", faulty)
    try:
        link = VisaLink("GPIB0::9::INSTR", name="lockin", clock=clock, visa_library="@labq", timeout_s=0.5)
        drv = SR830(link, name="lockin", clock=clock, sensitivity_v=1e-3)
        start = clock.now()
        try:
            fr = drv.frequency_response(truth["f0_hz"] - 1, truth["f0_hz"] + 1, 11, settle_s=0.0, integration_s=0.01)
            assert np.all(np.isfinite(fr.response))
        except LabqError:
            pass  # a clear typed error is an allowed end
        queries = 3 + 11 * 5  # set-up plus, per point, FREQ, LIAS?, SNAP? (and a possible re-range)
        bound = queries * link.retry.worst_case_s(link.timeout_s) + 11 * 0.4 + 1.0
        assert clock.now() - start <= bound
        assert faulty.log, "the fault was injected"
        assert any(line.startswith(seen) for line in link.faults), "the link saw it and retried"
    finally:
        registry.unregister(endpoint)


def test_a_new_slope_changes_the_settling_wait() -> None:
    drv, link = lockin(
        [
            (b"OFSL 0\n", None),  # 6 dB/oct: 5 tau
            (b"OFLT 10\n", None),
            (b"*ESR?\n", "0"),
            (b"SENS?\n", "14"),
            (b"FREQ 4.000000e+03\n", None),
            (b"FREQ?\n", "4000.00"),
            (b"LIAS?\n", "0"),
            (b"SNAP? 1,2\n", "1.0e-005,2.0e-006"),
            (b"SLVL?\n", "0.100"),
        ]
    )
    drv.filter_slope_db = 6
    fr = drv.frequency_response(4e3, 4e3, 1, settle_s=0.0, integration_s=1.0)
    assert link.done and fr.time_s[0] == pytest.approx(5.0) and fr.settings["filter_slope_db"] == 6


SERVE_BENCH = """
[bench]
name = "driver tests against labq sim serve"
clock = "scaled"
time_scale = 20.0
seed = 3

[simulation]
seed = 3

[instruments.lockin1]
driver = "sr830"
resource = "TCPIP0::127.0.0.1::0::SOCKET"   # port 0: any free port, read back from --addresses-json

[instruments.vna1]
driver = "e5061b"
resource = "TCPIP0::127.0.0.1::0::SOCKET"

[duts.gyro1]
device = "data/devices/mcvg_2018.toml"
probe = "lockin1"
package = "sealed"
sealing_pressure_pa = 100.0

[duts.gyro2]
device = "data/devices/mcvg_2018.toml"
probe = "vna1"
package = "sealed"
sealing_pressure_pa = 100.0
"""


def test_both_drivers_against_labq_sim_serve(tmp_path: Any) -> None:
    """The server in its own process (started here), the drivers through pyvisa-py SOCKET sessions."""
    from labq.drivers.keysight_e5061b import E5061B
    from labq.drivers.link import VisaLink

    with sim_serve(tmp_path / "serve.toml", SERVE_BENCH) as served:  # SIGTERM on leaving, checks exit 0
        clock = served_clock(served)
        visa = {name: a["visa"] for name, a in served["instruments"].items()}

        lockin = SR830(VisaLink(visa["lockin1"], name="lockin1", clock=clock), name="lockin1", clock=clock)
        assert ",SR830," in lockin.identify()
        lockin.set_drive_v(0.1)
        fr = lockin.frequency_response(3999.0, 4001.0, 3, settle_s=0.5, integration_s=0.01)
        assert np.all(np.isfinite(fr.response)) and np.all(np.abs(fr.response) > 0)
        lockin.safe_state()
        lockin.close()

        vna = E5061B(VisaLink(visa["vna1"], name="vna1", clock=clock, timeout_s=5.0), name="vna1", clock=clock)
        assert ",E5061B," in vna.identify()
        fr = vna.frequency_response(3990.0, 4010.0, 11, settle_s=0.0, integration_s=1e-3)
        assert fr.response.shape == (11,) and np.all(np.isfinite(fr.response))
        vna.safe_state()
        vna.close()


@given(st.text(alphabet=st.characters(max_codepoint=127)), st.text(alphabet=st.characters(max_codepoint=127)))
def test_any_reply_to_a_query_is_a_value_or_a_protocol_error(sens: str, snap: str) -> None:
    with contextlib.suppress(ProtocolError):
        assert lockin([(b"SENS?\n", sens)] * 3)[0].sensitivity_v in SENSITIVITIES_V
    with contextlib.suppress(ProtocolError):
        assert len(lockin([(b"SNAP? 1,2\n", snap)] * 3)[0].xy_v) == 2


# ------------------------------------------------------------------ the link's throughput (issue 14)
def test_chunks_and_timeouts_follow_the_links_throughput() -> None:
    from labq.drivers.srs_sr830 import link_bytes_per_s, trace_chunk_points

    serial_9600 = type("Serial", (), {"baudrate": 9600})()
    assert link_bytes_per_s(serial_9600) == 960.0  # 8N1: 10 bits per byte
    assert trace_chunk_points(960.0) == 256  # 4 s of wire time per chunk
    assert trace_chunk_points(link_bytes_per_s(FakeLink([]))) == 1000  # GPIB (no baud rate): the cap
    assert trace_chunk_points(11.0) == 16  # never fewer than 16 points a read


def test_a_1000_point_trace_over_9600_baud_rs232_through_the_serial_wire_model() -> None:
    """15 bytes a point at 960 bytes/s: 1000 points are 15.6 s of wire time against a 2 s read timeout.
    Through `labqsim://` (the wire charged at the port's baud rate on the lab clock) one 1000-point read
    times out, as on a bench; the driver's throughput-sized chunks read it all."""
    from labq.drivers.link import SerialLink
    from labq.sim_instruments.transports import registry

    from labq.clock import VirtualClock
    from labq.errors import InstrumentTimeout

    clock = VirtualClock()
    _, emulator, _ = simulated_lockin(clock, interface="rs232", reply_terminator="\r")
    endpoint = registry.register_serial("lockin-9600", emulator, baudrate=9600)
    try:
        link = SerialLink("labqsim://lockin-9600", baudrate=9600, name="lockin", clock=clock, timeout_s=2.0)
        drv = SR830(link, name="lockin", clock=clock, interface="serial")
        for command in ("REST", "SRAT 13", "SEND 0", "STRT"):  # 512 Hz, one shot
            drv.write(command)
        clock.sleep(2.5)
        drv.write("PAUS")
        assert drv.query("SPTS?", int) > 1000
        with pytest.raises(InstrumentTimeout):
            link.transact(lambda: link.query("TRCA? 1,0,1000"))  # one chunk: the old driver's read
        clock.sleep(60.0)
        link.clear_input()
        start = clock.now()
        values = drv._trace(1, 1000)
        lab_s = clock.now() - start
        assert values.shape == (1000,) and np.all(np.isfinite(values)) and link.timeout_s == 2.0
        assert 1000 * 15 / 960 <= lab_s < 1000 * 15 / 960 + 1.0  # the wire time, and no retry
        assert values == pytest.approx(drv._trace(1, 1000))
        drv.close()
    finally:
        registry.unregister(endpoint)

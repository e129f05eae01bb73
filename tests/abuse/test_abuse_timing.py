"""A client too slow for the lab clock: a ring-down must be flagged or failed, never stored ok with a wrong Q.

Over `labq sim serve --time-scale 1000` a write returns long (in lab time) before the instrument runs it,
so the drive is cut later than the client believes and the first "free decay" samples are still driven:
the fit reads a Q that is too high (issue 15: 51151 ± 2086 stored ok against the sweep's 40449 ± 588).
Here the lag is injected, deterministically, on the virtual clock: a server that takes a fixed lab time
over each write, so that the writes of a burst (`STRT`, then the drive cut) run later and later.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
import pytest

from labq.clock import VirtualClock

SEALED_100PA = {"package": "sealed", "sealing_pressure_pa": 100.0}  # Q ~ 6e3, tau ~ 0.5 s: quick


class Lagging:
    """An emulator behind a server that takes `busy_s` of lab time over each write it is sent, one
    after the other (a world that steps slower than a scaled clock runs): a burst of writes runs later
    and later behind the client, as over `labq sim serve` at a high time scale."""

    def __init__(self, inner: Any, busy_s: float) -> None:
        self.inner, self.busy_s = inner, busy_s
        self._queue: deque[tuple[float, bytes]] = deque()
        self._free_s = 0.0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def feed(self, data: bytes) -> bytes:
        now = self.inner.clock.now()
        if data:
            self._free_s = max(self._free_s, now) + self.busy_s
            self._queue.append((self._free_s, data))
        out = b""
        while self._queue and self._queue[0][0] <= now:
            due_s, chunk = self._queue.popleft()
            self.inner.lab.advance_to(due_s)  # the write runs when the server gets to it
            out += self.inner.feed(chunk)
        return out + self.inner.feed(b"")


def ringdown(lag_s: float) -> tuple[Any, float, float]:
    """(measurement, fitted Q, true Q) of one ring-down through `measure_ringdown` with `lag_s` of lag."""
    from labq.drivers.link import VisaLink
    from labq.drivers.srs_sr830 import SR830
    from labq.sim_instruments.emulators.sr830 import SR830Emulator
    from labq.sim_instruments.transports import registry
    from labq.sim_instruments.world.lab import Lab

    from labq.protocol import Measure
    from labq.runner.measurement import Estimate, measure_ringdown

    clock = VirtualClock()
    lab = Lab.for_tests(clock, seed=3, duts={"gyro": {"probe": "lockin", **SEALED_100PA}})
    truth = lab.truth()["duts"]["gyro"]["modes"]["drive"]
    emulator = SR830Emulator(lab, "lockin")
    endpoint = registry.register_visa("GPIB0::8::INSTR", Lagging(emulator, lag_s) if lag_s else emulator)
    try:
        link = VisaLink("GPIB0::8::INSTR", name="lockin", clock=clock, visa_library="@labq", timeout_s=30.0)
        probe = SR830(link, name="lockin", clock=clock, sensitivity_v=1e-3)
        probe.set_drive_v(0.5)
        out = measure_ringdown(probe, Estimate(truth["f0_hz"], truth["q"]), Measure())
        probe.drive_off()
    finally:
        registry.unregister(endpoint)
    assert out.primary is not None
    return out, out.primary.q, truth["q"]


def test_a_prompt_client_is_not_flagged() -> None:
    out, q, true_q = ringdown(0.0)
    assert "clock_mismatch" not in out.flags
    assert q == pytest.approx(true_q, rel=0.05)


@pytest.mark.parametrize("lag_s", [0.2, 0.5])
def test_a_lagging_instrument_flags_the_point_and_the_cut_comes_from_the_lock_in(lag_s: float) -> None:
    out, q, true_q = ringdown(lag_s)
    assert "clock_mismatch" in out.flags  # never stored ok
    settings = out.ringdown.settings
    assert settings["cut_lag_s"] >= lag_s  # the cut ran at least one write's time after STRT
    assert q == pytest.approx(true_q, rel=0.05)  # t = 0 at the lock-in's own count: no driven samples
    assert np.all(np.diff(out.ringdown.time_s) > 0)


def test_the_timing_check_judges_only_what_the_lock_in_recorded() -> None:
    from labq.runner.timing import ringdown_timing_flags

    assert ringdown_timing_flags({"sample_rate_hz": 128.0, "cut_lag_s": 0.0, "buffer_count_error_s": 0.0}, 1.0) == []
    assert ringdown_timing_flags({"sample_rate_hz": 128.0, "cut_lag_s": 0.03}, 1.0) == ["clock_mismatch"]
    assert ringdown_timing_flags({"sample_rate_hz": 128.0, "buffer_count_error_s": -0.5}, 10.0) == ["clock_mismatch"]
    assert ringdown_timing_flags({"sample_rate_hz": 4.0, "cut_lag_s": 0.4}, 1.0) == []  # within two samples
    assert ringdown_timing_flags({"sample_rate_hz": 128.0, "cut_lag_s": float("nan")}, 1.0) == ["clock_mismatch"]
    assert ringdown_timing_flags({}, 1.0) == []  # another probe's record: not judged


def test_a_record_that_does_not_decay_fails_the_point_instead_of_the_run() -> None:
    """What a client far too slow for the clock records (issue 15 at ×1000: a FitError traceback ended
    the run): the measurement has no fit, so the engine stores the point as failed."""
    from labq.protocol import Measure
    from labq.roles import Ringdown
    from labq.runner.measurement import Estimate, measure_ringdown

    class Flat:
        def ringdown(self, drive_hz: float, **_: Any) -> Ringdown:
            t = np.arange(200) / 128.0
            return Ringdown(t, np.full(t.size, 1e-3 + 0j), drive_hz, 0.01, 4, 0.0, {"sample_rate_hz": 128.0})

    out = measure_ringdown(Flat(), Estimate(4000.0, 6000.0), Measure())  # type: ignore[arg-type]
    assert out.primary is None and out.flags[-1].startswith("fit: ")

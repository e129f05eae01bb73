"""`labq sim serve`'s background keeper keeps the lazily advanced probes current, not only the world, so
that a request does not pay for replaying the path its probe has not followed yet."""

from __future__ import annotations

import time

from labq.sim_instruments.world import Lab

from labq.bench.simulation import WorldKeeper
from labq.clock import ScaledClock


def test_the_keeper_brings_the_probes_along():
    lab = Lab.for_tests(ScaledClock(scale=100.0), seed=4, duts={"g": {"package": "sealed", "probe": "lockin1"}})
    probe = lab.probe("lockin1")
    created_at = probe.t
    keeper = WorldKeeper(lab).start()
    try:
        time.sleep(0.5)  # 50 lab seconds
    finally:
        keeper.close()
    assert lab.t - created_at > 20.0  # the world moved on ...
    assert lab.t - probe.t < 0.25 * (lab.t - created_at)  # ... and the probe with it, without a request

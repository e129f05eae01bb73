"""The manual pressure controller: the operator is prompted, the gauge decides, the wait is bounded."""

from __future__ import annotations

import math

import pytest

from labq.clock import VirtualClock
from labq.errors import InstrumentAlarm, InstrumentTimeout, LimitError
from labq.limits import Limits
from labq.manual_pressure import ManualPressureController
from labq.roles import GaugeReading, GaugeStatus, PressureController


class FirstOrderGauge:
    """A chamber that relaxes toward whatever the operator set, read by an ideal gauge."""

    name = "gauge"

    def __init__(self, clock: VirtualClock, pressure_pa: float, tau_s: float = 20.0) -> None:
        self.clock, self.p0, self.t0, self.target, self.tau_s = clock, pressure_pa, 0.0, pressure_pa, tau_s
        self.status = GaugeStatus.OK

    def set(self, target_pa: float) -> None:
        self.p0, self.t0, self.target = self.pressure(), self.clock.now(), target_pa

    def pressure(self) -> float:
        return self.target + (self.p0 - self.target) * math.exp(-(self.clock.now() - self.t0) / self.tau_s)

    def read_pressure_pa(self) -> GaugeReading:
        valued = self.status is GaugeStatus.OK
        return GaugeReading(self.pressure() if valued else math.nan, self.status)


def test_prompts_then_waits_until_within_tolerance_and_stable() -> None:
    clock = VirtualClock()
    gauge = FirstOrderGauge(clock, 1000.0)
    prompts: list[str] = []

    def operator(message: str) -> None:
        prompts.append(message)
        gauge.set(10.0)

    controller = ManualPressureController(
        gauge, clock, prompt=operator, tolerance_fraction=0.05, stable_s=60.0, poll_s=5.0
    )
    assert isinstance(controller, PressureController)
    controller.set_target_pa(10.0)
    # Within 5 % once 990 e^{-t/20} <= 0.5: t = 20 ln(1980) = 152 s, then 60 s held (5 s polls).
    assert 152.0 + 60.0 <= clock.now() <= 152.0 + 60.0 + 10.0
    assert len(prompts) == 1 and "10 Pa" in prompts[0] and "1000 Pa" in prompts[0]
    assert abs(gauge.pressure() - 10.0) <= 0.5


def test_already_there_needs_only_the_stable_time() -> None:
    clock = VirtualClock()
    controller = ManualPressureController(FirstOrderGauge(clock, 10.2), clock, prompt=lambda m: None, stable_s=30)
    controller.set_target_pa(10.0)
    assert clock.now() == pytest.approx(30.0)


def test_reprompts_and_times_out_within_the_bound() -> None:
    clock = VirtualClock()
    prompts: list[str] = []
    controller = ManualPressureController(
        FirstOrderGauge(clock, 1000.0), clock, prompt=prompts.append, timeout_s=900.0, reprompt_s=300.0, poll_s=7.0
    )
    with pytest.raises(InstrumentTimeout, match=r"did not settle at 10 Pa .*last reading 1000 Pa"):
        controller.set_target_pa(10.0)
    assert clock.now() == pytest.approx(900.0)  # bounded: never past the timeout
    assert len(prompts) == 3 and prompts[1].startswith("manual pressure: Still waiting")


def test_a_failed_gauge_raises_an_alarm_not_a_long_wait() -> None:
    clock = VirtualClock()
    gauge = FirstOrderGauge(clock, 1000.0)
    gauge.status = GaugeStatus.ERROR
    controller = ManualPressureController(gauge, clock, prompt=lambda m: None, poll_s=5.0, error_polls=3)
    with pytest.raises(InstrumentAlarm, match="sensor error"):
        controller.set_target_pa(10.0)
    assert clock.now() == pytest.approx(10.0)


def test_limits_and_bad_targets_are_refused_before_prompting() -> None:
    clock = VirtualClock()
    prompts: list[str] = []
    limits = {"pressure_pa": Limits("pressure_pa", 0.01, 3000.0)}
    controller = ManualPressureController(FirstOrderGauge(clock, 1.0), clock, prompt=prompts.append, limits=limits)
    for bad in (5000.0, 0.0, -1.0, float("nan"), True):
        with pytest.raises(LimitError):
            controller.set_target_pa(bad)
    assert prompts == [] and clock.now() == 0.0


def test_with_the_simulated_lab_and_the_tpg_driver() -> None:
    from labq.drivers.link import SerialLink
    from labq.drivers.pfeiffer_tpg36x import TPG36x
    from labq.sim_instruments.emulators.tpg36x import TPG36xEmulator
    from labq.sim_instruments.transports import registry
    from labq.sim_instruments.world.lab import Lab

    lab = Lab.for_tests(VirtualClock(), seed=3)
    endpoint = registry.register_serial("manual-gauge", TPG36xEmulator(lab, "gauge"))
    try:
        link = SerialLink("labqsim://manual-gauge", name="gauge", clock=lab.clock, timeout_s=0.5)
        gauge = TPG36x(link, name="gauge", clock=lab.clock)
        lab.clock.sleep(600.0)  # pumped down

        def operator(message: str) -> None:  # turns the valve until the gauge (not the truth) reads 50 Pa
            lab.vacuum.set_target_pa(50.0 / lab.gauge_factor("gauge"))

        controller = ManualPressureController(gauge, lab.clock, prompt=operator, stable_s=60.0)
        controller.set_target_pa(50.0)
        assert gauge.read_pressure_pa().pressure_pa == pytest.approx(50.0, rel=0.05)
        assert controller.snapshot()["target_pa"] == 50.0
    finally:
        registry.unregister(endpoint)

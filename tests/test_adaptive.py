"""Adaptive campaigns (issue 19): the `[adaptive]` table, the choice rule, stopping, storing and resuming."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from labq.adaptive import design
from labq.errors import InputError
from labq.protocol import parse_protocol
from labq.resources import builtin
from labq.runner import execute, prepare
from labq.runner.adaptive import AdaptiveChooser, Observation, loss_terms
from labq.store import open_run
from labq.store.decisions import read_decisions

REPO = Path(__file__).resolve().parent.parent

PRESSURE = """
[protocol]
name = "adaptive_test"
duts = ["open1"]
package = "open"
method = "ringdown"

[setpoints]
temperature_c = [20.0]
pressure_pa = [0.05, 1.0, 5.0, 10.0]

[settle]
temperature_hold_s = 60
pressure_hold_s = 30
drift_checks = 0

[adaptive]
parameters = ["extra_inverse_q", "air_scale"]
budget_s = {budget}
[adaptive.target]
extra_inverse_q = {x}
air_scale = {{ relative = {s} }}
"""


def protocol_text(budget: float = 3600.0, x: float = 1e-12, s: float = 1e-6) -> str:
    return PRESSURE.format(budget=budget, x=x, s=s)


# ---- the table ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("change", "field"),
    [
        (('parameters = ["extra_inverse_q", "air_scale"]', 'parameters = ["wobble"]'), "adaptive.parameters"),
        (("budget_s = 3600.0", "budget_s = -1"), "adaptive.budget_s"),
        (("budget_s = 3600.0", "budget_s = 1e308"), "adaptive.budget_s"),
        (("budget_s = 3600.0", ""), "adaptive.budget_s"),
        (("air_scale = { relative = 1e-06 }", "air_scale = { relative = 2.0 }"), "adaptive.target.air_scale.relative"),
        (
            ("air_scale = { relative = 1e-06 }", "air_scale = { relative = 0.1, absolute = 1 }"),
            "adaptive.target.air_scale",
        ),
        (("extra_inverse_q = 1e-12", "extra_inverse_q = 0"), "adaptive.target.extra_inverse_q"),
        (("extra_inverse_q = 1e-12", "extra_inverse_q_per_k = 1e-9"), "adaptive.target.extra_inverse_q_per_k"),
    ],
)
def test_a_bad_adaptive_field_is_one_error_naming_file_and_field(change, field):
    text = protocol_text().replace(*change)
    assert text != protocol_text()
    with pytest.raises(InputError) as err:
        parse_protocol(text, "campaign.toml")
    assert str(err.value).startswith(f"campaign.toml: {field}: "), str(err.value)
    assert "\n" not in str(err.value)


def test_the_shipped_adaptive_protocols_load_and_plan_nothing_ahead():
    for name in ("paper_2018_pressure_adaptive", "paper_2018_temperature_adaptive"):
        protocol = parse_protocol(builtin("protocol", name).read_text(encoding="utf-8"), name)
        assert protocol.adaptive is not None and protocol.plan() == []
        assert {t.parameter for t in protocol.adaptive.targets} == {"extra_inverse_q", "air_scale"}
    pressure = parse_protocol(builtin("protocol", "paper_2018_pressure_adaptive").read_text(encoding="utf-8"), "p")
    assert min(pressure.pressure_pa) == pytest.approx(0.017) and max(pressure.pressure_pa) == pytest.approx(3000)


# ---- the choice rule on a toy posterior ------------------------------------------------------------------
def test_a_point_that_cannot_inform_a_parameter_is_never_chosen_for_it():
    names = ["a", "b"]
    cov = np.diag([1.0, 1.0])  # a and b independent: informing b teaches nothing about a
    only_b, only_a = np.array([0.0, 1.0]), np.array([1.0, 0.0])
    g_b = design.gain(cov, only_b, 0.1, names, ["a"])
    g_a = design.gain(cov, only_a, 0.1, names, ["a"])
    assert g_b.joint == 0.0 and g_b.per_parameter["a"] == 0.0
    assert g_a.joint > 1.0
    # b's point is 1000x cheaper, yet with only a above target it is not chosen; nor when it is alone
    scores = [
        design.Score(0, 1.0, g_b.joint, {}, g_b.joint * 3600),
        design.Score(1, 1000.0, g_a.joint, {}, g_a.joint * 3.6),
    ]
    assert design.best(scores).candidate == 1
    assert design.best(scores[:1]) is None
    # once a and b are correlated, b's point does inform a (through b), and the rule sees it
    correlated = np.array([[1.0, 0.9], [0.9, 1.0]])
    assert design.gain(correlated, only_b, 0.1, names, ["a"]).joint > 0.1


def test_the_gain_is_the_drop_of_the_unpinned_log_determinant():
    rng = np.random.default_rng(4)
    m = rng.normal(size=(3, 3))
    cov = m @ m.T + np.eye(3)
    row = rng.normal(size=3)
    after = design.updated(cov, row, 0.3)
    expected = 0.5 * (math.log(np.linalg.det(cov[:2, :2])) - math.log(np.linalg.det(after[:2, :2])))
    assert design.gain(cov, row, 0.3, ["x", "y", "z"], ["x", "y"]).joint == pytest.approx(expected, rel=1e-9)
    assert np.allclose(np.linalg.inv(after), np.linalg.inv(cov) + np.outer(row, row) / 0.09)


# ---- stopping --------------------------------------------------------------------------------------------
def _chooser(text: str) -> AdaptiveChooser:
    prepared = prepare(parse_protocol(text, "campaign.toml"), builtin("bench", "sim"))
    return AdaptiveChooser(prepared.protocol, prepared.bench_spec, prepared.wiring)


def _observations(
    chooser: AdaptiveChooser, pressures: list[float], x: float, s: float, sigma: float, duration_s: float = 100.0
) -> list[Observation]:
    p = np.array(pressures)
    inv_i, inv_a = loss_terms(chooser.wiring["open1"], "drive", np.full(len(p), 20.0), p)
    q = 1.0 / (inv_i + s * inv_a + x)
    return [
        Observation(i, "open1", "drive", 20.0, float(pi), float(qi), float(qi * sigma), "ringdown", duration_s)
        for i, (pi, qi) in enumerate(zip(p, q, strict=True))
    ]


def test_it_stops_when_every_target_is_met_and_says_so():
    chooser = _chooser(protocol_text(x=1e-7, s=0.01))
    chooser.observations = _observations(chooser, [0.05, 10.0, 10.0, 5.0], 2e-6, 0.97, 2e-4)
    assert chooser.next_point() is None
    assert chooser.stop_reason == "every target σ is met"
    assert chooser.decisions[-1]["kind"] == "stop"
    estimate = chooser.decisions[-1]["estimate"]["open1/drive"]
    assert estimate["air_scale"]["value"] == pytest.approx(0.97, rel=1e-6) and estimate["air_scale"]["met"]


def test_it_goes_on_while_a_target_is_not_met_and_stops_when_the_budget_is_spent():
    chooser = _chooser(protocol_text(budget=3600.0, x=1e-12, s=1e-6))
    chooser.observations = _observations(chooser, [0.05, 10.0, 5.0], 2e-6, 0.97, 2e-4)
    point = chooser.next_point()
    assert point is not None and point.index == 3 and point.dut == "open1"  # after the stored 0, 1, 2
    assert chooser.decisions[-1]["kind"] == "point" and len(chooser.decisions[-1]["candidates"]) == 4
    spent = _chooser(protocol_text(budget=3600.0, x=1e-12, s=1e-6))
    spent.observations = _observations(spent, [0.05, 10.0, 5.0], 2e-6, 0.97, 2e-4, duration_s=1200.0)
    assert spent.next_point() is None
    assert spent.stop_reason.startswith("lab-time budget spent")


def test_a_target_is_never_met_without_a_point_to_spare():
    chooser = _chooser(protocol_text(x=1.0, s=0.5))  # any σ meets these: only the point count decides
    chooser.observations = _observations(chooser, [0.05, 10.0], 2e-6, 0.97, 2e-4)
    assert chooser.next_point() is not None  # two points, two parameters: no residual to judge the model by


# ---- storing and resuming ----------------------------------------------------------------------------------
def _run_in_process(protocol: Path, out: Path, seed: int) -> None:
    from labq.protocol import load_protocol

    execute(prepare(load_protocol(protocol), builtin("bench", "sim"), seed=seed), out, handle_signals=False)


def _setpoints(decisions: list[dict]) -> list[tuple]:
    return [(d["kind"], d.get("setpoint", {}).get("pressure_pa")) for d in decisions]


def test_decisions_are_stored_shown_and_resumed_after_kill_with_the_same_next_choice(tmp_path, run_cli):
    protocol = tmp_path / "campaign.toml"
    protocol.write_text(protocol_text(budget=1300.0))  # unreachable targets: the budget ends it
    straight = tmp_path / "straight.h5"
    _run_in_process(protocol, straight, seed=7)
    reference, damaged = read_decisions(straight)
    assert not damaged and reference[-1]["kind"] == "stop" and "budget" in reference[-1]["why"]
    assert len(reference) >= 4
    code, out, _ = run_cli("show", straight)
    assert code == 0 and "adaptive decisions" in out and "lab-time budget spent" in out

    killed = tmp_path / "killed.h5"
    args = [sys.executable, "-m", "labq", "run", str(protocol), "--out", str(killed), "--seed", "7", "--quiet"]
    proc = subprocess.Popen(args, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            if killed.exists() and len(open_run(killed).points) >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    stored_at_kill = len(open_run(killed).points)
    before, _ = read_decisions(killed)
    code, _, err = run_cli("run", "--resume", killed, "--quiet")
    assert code == 0, err
    after, damaged = read_decisions(killed)
    assert not damaged and after[: len(before)] == before  # nothing stored was changed
    # every decision made from the points stored before the kill, the next choice included, is the
    # uninterrupted run's (the points measured after the resume are new measurements, so may differ)
    same = stored_at_kill + 1
    assert _setpoints(after[:same]) == _setpoints(reference[:same])
    assert [d["candidates"] for d in after[:same]] == [d["candidates"] for d in reference[:same]]
    indices = sorted(int(i) for i in open_run(killed).points["index"])
    assert indices == list(range(len(indices)))  # every decided point exactly once
    code, out, _ = run_cli("run", "--resume", killed)
    assert code == 0 and "complete" in out


def test_dry_run_shows_the_first_choices_and_touches_nothing(tmp_path, run_cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli("run", "paper_2018_pressure_adaptive", "--dry-run")
    assert code == 0, err
    assert "first choices" in out and "nats" in out and " Pa " in out
    assert list(tmp_path.iterdir()) == []


def test_the_adaptive_package_reaches_no_bench_nor_runner():
    sys.path.insert(0, str(Path(__file__).parent))
    from test_architecture import offenders

    assert (
        offenders("labq.adaptive", ("labq.runner", "labq.bench", "labq.drivers", "labq.sim_instruments", "labq.store"))
        == []
    )


def test_the_default_prior_on_the_gas_scale_is_the_calibrations():
    from labq.adaptive.spec import PRIOR_SIGMA
    from labq.report.calibrate import AIR_PRIOR_SIGMA

    assert PRIOR_SIGMA["air_scale"] == AIR_PRIOR_SIGMA


def test_show_json_holds_the_decisions_without_nan(tmp_path, run_cli):
    import json

    protocol = tmp_path / "campaign.toml"
    protocol.write_text(protocol_text(budget=900.0))
    out = tmp_path / "run.h5"
    _run_in_process(protocol, out, seed=3)
    code, text, err = run_cli("show", out, "--json")
    assert code == 0, err
    decisions = json.loads(text)["decisions"]
    assert decisions[0]["kind"] == "point" and decisions[-1]["kind"] == "stop"
    assert decisions[0]["estimate"]["open1/drive"]["air_scale"]["sigma"] is None  # ∞ before any point


@pytest.mark.parametrize(
    ("line", "field"),
    [("q_sigma_relative = 1e308", "adaptive.q_sigma_relative"), ("q_sigma_relative = 0", "adaptive.q_sigma_relative"),
     ("max_points = 1000000000", "adaptive.max_points"), ("max_points = 0", "adaptive.max_points"),
     ("max_points = 1.5", "adaptive.max_points"), ("budget_s = inf", "adaptive.budget_s"),
     ("prior_sigma = { air_scale = 1e308 }", "adaptive.prior_sigma.air_scale"),
     ("prior_sigma = { air_scale = -1 }", "adaptive.prior_sigma.air_scale"),
     ("prior_sigma = { wobble = 1 }", "adaptive.prior_sigma.wobble")],
)  # fmt: skip
def test_every_adaptive_number_is_bounded(line, field):
    key = line.split(" = ")[0]
    text = protocol_text()
    if key == "budget_s":
        text = text.replace("budget_s = 3600.0", line)
    else:
        text = text.replace("[adaptive]\n", f"[adaptive]\n{line}\n")
    with pytest.raises(InputError) as err:
        parse_protocol(text, "campaign.toml")
    assert str(err.value).startswith(f"campaign.toml: {field}: "), str(err.value)


def test_without_one_no_parameter_rests_on_a_single_measurement():
    loose = protocol_text(x=3e-8, s=0.01)
    plain = _chooser(loose)
    plain.observations = _observations(plain, [0.05, 10.0, 10.0], 2e-6, 0.97, 2e-4)
    assert plain.next_point() is None and plain.stop_reason == "every target σ is met"
    strict = _chooser(loose.replace("[adaptive]\n", "[adaptive]\nwithout_one = true\n"))
    strict.observations = _observations(strict, [0.05, 10.0, 10.0], 2e-6, 0.97, 2e-4)
    point = strict.next_point()  # x rests on the one plateau point: without it, x is unknown
    assert point is not None and point.pressure_pa_set != 10.0  # not a third point where s is already known
    assert strict.decisions[-1]["estimate"]["open1/drive"]["extra_inverse_q"]["met"] is False


class _FirstOrderChamber:
    """A pressure controller and gauge: the pressure approaches each target at first order (V/S = tau)."""

    def __init__(self, clock, start_pa: float, tau_s: float) -> None:
        self.clock, self.tau_s = clock, tau_s
        self.start_pa, self.target_pa, self.t0 = start_pa, start_pa, clock.now()

    def pressure(self) -> float:
        decay = math.exp(-(self.clock.now() - self.t0) / self.tau_s)
        return self.target_pa + (self.start_pa - self.target_pa) * decay

    def set_target_pa(self, pressure_pa: float) -> None:
        self.start_pa, self.target_pa, self.t0 = self.pressure(), pressure_pa, self.clock.now()

    def read_pressure_pa(self):
        from labq.roles import GaugeReading, GaugeStatus

        return GaugeReading(self.pressure(), GaugeStatus.OK)


@pytest.mark.parametrize(("start", "target", "tau"), [(0.017, 11.4, 20.0), (11.4, 0.109, 20.0), (10.0, 30.0, 45.0)])
def test_the_cost_of_a_pressure_move_is_what_settle_pressure_waits(start, target, tau):
    from labq.clock import VirtualClock
    from labq.protocol import Settle
    from labq.runner.conditions import pressure_settle_s, settle_pressure
    from labq.runner.control import Control

    clock = VirtualClock()
    chamber = _FirstOrderChamber(clock, start, tau)
    settle = Settle()
    assert settle_pressure(chamber, chamber, target, settle, Control(clock)) == []
    waited = clock.now()
    assert pressure_settle_s(start, target, settle, tau) == pytest.approx(waited, abs=2 * settle.poll_s)
    assert waited > settle.pressure_hold_s + 60.0  # more than the old hold + 60 s: the steady wait counts


def test_the_pressure_time_constant_is_learned_from_the_moves():
    from labq.protocol import Settle
    from labq.runner.conditions import PRESSURE_TIME_CONSTANT_PRIOR_S, pressure_settle_s, pressure_time_constant_s

    settle = Settle()
    assert pressure_time_constant_s([], settle) == PRESSURE_TIME_CONSTANT_PRIOR_S
    moves = [(a, b, pressure_settle_s(a, b, settle, 60.0) + 3.0) for a, b in [(0.02, 10.0), (10.0, 0.1), (3.0, 30.0)]]
    assert pressure_time_constant_s(moves, settle) == pytest.approx(60.0, rel=0.1)


# ---- correlated repeats ------------------------------------------------------------------------------------
def test_back_to_back_repeats_count_as_fewer_points_when_their_errors_are_correlated():
    from labq.runner.adaptive_fit import effective_count, repeat_inflation

    assert effective_count(1, 0.0, 300.0) == 1.0 and effective_count(5, 60.0, 0.0) == 5.0
    assert effective_count(5, 60.0, 300.0) == pytest.approx(1.2) and effective_count(5, 3000.0, 300.0) == 5.0
    chooser = _chooser(protocol_text())
    obs = _observations(chooser, [0.05, 10.0, 10.0, 10.0, 10.0, 5.0], 2e-6, 0.97, 2e-4)
    obs = [replace(o, time_s=100.0 + 15.0 * o.index) for o in obs]
    factor = repeat_inflation(obs, 300.0)
    run = math.sqrt(4 / (1 + 45.0 / 300.0))  # four points at 10 Pa over 45 s are worth 1.15
    assert factor == pytest.approx([1.0, run, run, run, run, 1.0])
    assert (repeat_inflation(obs, 0.0) == 1.0).all()
    apart = [replace(o, time_s=1000.0 * o.index) for o in obs]  # far apart in time: independent
    assert (repeat_inflation(apart, 300.0) == 1.0).all()


def test_a_repeat_right_after_teaches_less_when_repeats_are_correlated():
    text = protocol_text()
    independent, correlated = (
        _chooser(text),
        _chooser(text.replace("[adaptive]\n", "[adaptive]\nrepeat_correlation_s = 300\n")),
    )
    gains = []
    for chooser in (independent, correlated):
        assert chooser.correlation_s in (0.0, 300.0)
        obs = _observations(chooser, [0.05, 10.0, 5.0], 2e-6, 0.97, 2e-4)
        chooser.observations = [replace(o, duration_s=20.0, time_s=20.0 * (o.index + 1)) for o in obs]
        chooser.next_point()  # the first decision: some candidate
        k = chooser.decisions[-1]["choice"]
        chooser.observations.append(
            Observation(
                3, "open1", "drive", 20.0, chooser.candidates[k][1], obs[0].q, obs[0].q_sigma, "ringdown", 20.0, 80.0
            )
        )
        fits = {key: chooser.fit(*key) for key in chooser._devices()}
        scores = chooser.score(fits, {key: ["extra_inverse_q", "air_scale"] for key in fits})
        gains.append(scores[k].gain)
    assert gains[1] < 0.5 * gains[0]


def test_batch_gains_take_independent_counts_per_candidate():
    rng = np.random.default_rng(7)
    m = rng.normal(size=(2, 2))
    cov, rows, noise = m @ m.T + np.eye(2), rng.normal(size=(5, 2)), np.full(5, 0.1)
    batches = np.array(design.BATCHES, dtype=float)
    tiled = np.tile(batches, (5, 1))
    names = ["a", "b"]
    assert np.allclose(
        design.gains_batch(cov, rows, noise, tiled, names, ["a"]),
        design.gains_batch(cov, rows, noise, batches, names, ["a"]),
    )
    assert design.gains_batch(cov, rows, noise, tiled[:, :3], names, []).shape == (5, 3)  # nothing unpinned
    halved = design.gains_batch(cov, rows, noise, tiled / 2, names, ["a"])
    assert (halved < design.gains_batch(cov, rows, noise, tiled, names, ["a"])).all()


def test_a_temperature_move_costs_what_the_runs_own_moves_took_beyond_ramp_and_hold():
    prepared = prepare(load_shipped("paper_2018_temperature_adaptive"), builtin("bench", "sim"))
    chooser = AdaptiveChooser(prepared.protocol, prepared.bench_spec, prepared.wiring)
    duts = prepared.protocol.duts
    assert chooser.move_between_s(40.0, math.nan, 60.0, math.nan) == chooser.move_between_s(
        40.0, math.nan, 60.0, math.nan, extra=False
    )  # nothing seen yet: ramp and hold only
    decisions, observations = [], []
    for n, t in enumerate((20.0, 40.0)):
        points = []
        for dut in duts:
            i = len(observations)
            obs = Observation(i, dut, "drive", t, math.nan, 4e4, 40.0, "ringdown", 0.0, 0.0)
            measured = chooser._measured_s(obs)
            extra = 1000.0 / len(duts) if n == 1 else 0.0
            observations.append(Observation(i, dut, "drive", t, math.nan, 4e4, 40.0, "ringdown", measured + extra, 0.0))
            points.append({"index": i})
        if n == 1:  # the first DUT's point also carries the ramp and the hold
            o = observations[-len(duts)]
            ramp_and_hold = chooser.move_between_s(20.0, math.nan, 40.0, math.nan, extra=False)
            observations[-len(duts)] = replace(o, duration_s=o.duration_s + ramp_and_hold)
        decisions.append(
            {"kind": "point", "n": n, "setpoint": {"temperature_c": t, "pressure_pa": math.nan}, "points": points}
        )
    chooser.observations, chooser.decisions = observations, decisions
    assert chooser._temperature_extra_s() == pytest.approx(1000.0)
    chooser.temperature_extra_s = chooser._temperature_extra_s()
    plain = chooser.move_between_s(40.0, math.nan, 60.0, math.nan, extra=False)
    assert chooser.move_between_s(40.0, math.nan, 60.0, math.nan) == pytest.approx(plain + 1000.0)


def load_shipped(name: str):
    return parse_protocol(builtin("protocol", name).read_text(encoding="utf-8"), name)

"""The adaptive runner's chooser: after each stored point, refit the calibration and pick the next setpoint.

`AdaptiveChooser.next_point()` is called by the runner whenever its queue is empty. It refits each
device's calibration (`labq.report.calibrate.fit_log_q`: ln Q against the model's loss terms) on the
points stored so far, stops when every target σ is met or the lab-time budget would be exceeded, and
otherwise scores every candidate setpoint of the protocol by its expected information about the
unpinned parameters per lab second (`labq.adaptive.design`) and queues one point per DUT and mode at
the best. Every decision — candidates scored, the choice, why, or why the run stops — is committed to
the run file (`labq.store.decisions`) before its points are measured.

The choice is a function of the stored points alone (their values, the setpoint of the last decision,
the lab time they took), never of the bench's state in memory: a run resumed after `kill -9` measures
the pending decision's points, then makes the choice an uninterrupted run would have made. Lab-time
costs come from the bench's limits and the protocol's settling (as `estimate_lab_time_s` does); no
simulation internals are read, so it runs on a real bench the same way.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from labq.adaptive import design
from labq.adaptive.spec import REFERENCE_TEMPERATURE_C
from labq.protocol import PlannedPoint, Protocol
from labq.runner.adaptive_fit import (
    Fitted,
    Observation,
    expected_noise,
    fit_device,
    loss_terms,
    near_pressure,
    near_temperature,
    observation_of,
)
from labq.runner.conditions import pressure_settle_s, pressure_time_constant_s
from labq.runner.measurement import Estimate, choose_method, expected_duration_s
from labq.runner.tracking import Wiring


class AdaptiveChooser:
    """Decides the next points of an adaptive protocol; `log` stores each decision (None: a preview)."""

    def __init__(
        self,
        protocol: Protocol,
        bench_spec: Any,
        wiring: dict[str, Wiring],
        log: Any = None,
        observations: list[Observation] | None = None,
        decisions: list[dict[str, Any]] | None = None,
    ) -> None:
        assert protocol.adaptive is not None
        self.protocol, self.spec, self.wiring, self.log = protocol, protocol.adaptive, wiring, log
        self.observations = list(observations or [])
        self.decisions = list(decisions if decisions is not None else (log.decisions if log is not None else []))
        self.queue: list[PlannedPoint] = []
        self.stop_reason = ""
        temps, pressures = protocol.temperature_c or (math.nan,), protocol.pressure_pa or (math.nan,)
        self.candidates = [(t, p, d) for t in temps for p in pressures for d in protocol.measure.drive_v]
        self.rate_c_per_min = _ramp_rate(bench_spec)
        self._terms = {key: self._loss_terms(*key) for key in self._devices()}
        self._probe_f0 = self._probes_and_f0(bench_spec)
        self.pressure_tau_s = self._pressure_tau_s()
        self.temperature_extra_s = self._temperature_extra_s()

    # ---- the runner's interface ---------------------------------------------------------------------
    def stored(self, record: Any) -> None:
        self.observations.append(observation_of(record))

    def next_point(self) -> PlannedPoint | None:
        if not self.queue and not self.stop_reason:
            self._decide()
        return self.queue.pop(0) if self.queue else None

    def pending(self, completed: frozenset[int] | set[int]) -> list[PlannedPoint]:
        """The points decided (stored in the decisions) but not stored: measured first on resume."""
        decided = [PlannedPoint.from_dict(p) for d in self.decisions for p in d.get("points", [])]
        return [p for p in decided if p.index not in completed]

    @property
    def finished(self) -> str:
        """The stop decision's reason, if one is stored."""
        last = self.decisions[-1] if self.decisions else None
        return last["why"] if last is not None and last["kind"] == "stop" else ""

    # ---- fitting -------------------------------------------------------------------------------------
    def _devices(self) -> list[tuple[str, str]]:
        return [(dut, mode) for dut in self.protocol.duts for mode in self.protocol.modes]

    def _loss_terms(self, dut: str, mode: str) -> tuple[np.ndarray, np.ndarray]:
        t = np.array([c[0] if math.isfinite(c[0]) else REFERENCE_TEMPERATURE_C for c in self.candidates])
        p = np.array([c[1] for c in self.candidates])
        return loss_terms(self.wiring[dut], mode, t, p)

    def fit(self, dut: str, mode: str) -> Fitted:
        """The calibration of one device on the points stored so far."""
        return fit_device(self.spec, self.wiring[dut], mode, self._observed(dut, mode), self.correlation_s)

    @property
    def correlation_s(self) -> float:
        """How long the errors of back-to-back repeats stay correlated (`[adaptive] repeat_correlation_s`;
        0: independent)."""
        return self.spec.repeat_correlation_s

    def _repeating(self) -> tuple[int, int, float]:
        """The candidate of the last decision, and the run of back-to-back points there so far (count and
        the lab seconds they span, per device: the largest), which new points there would extend."""
        last = next((d for d in reversed(self.decisions) if d["kind"] == "point"), None)
        if last is None:
            return -1, 0, 0.0
        setpoint = last["setpoint"]
        n, span = 0, 0.0
        for key in self._devices():
            mine = [o for o in self._observed(*key) if math.isfinite(o.time_s)]
            run: list[Observation] = []
            for o in reversed(mine):
                t, p = setpoint["temperature_c"], setpoint["pressure_pa"]
                if not (near_temperature(o.temperature_c, t) and near_pressure(o.pressure_pa, p)):
                    break
                run.append(o)
            if run and len(run) >= n:
                n, span = len(run), run[0].time_s - run[-1].time_s
        return int(last["choice"]), n, span

    def _noise(self, dut: str, mode: str, method: str, fitted: Fitted) -> float:
        return expected_noise(self.spec, self._observed(dut, mode), method, fitted)

    def _observed(self, dut: str, mode: str) -> list[Observation]:
        return [o for o in self.observations if (o.dut, o.mode) == (dut, mode)]

    # ---- costs ---------------------------------------------------------------------------------------
    def _probes_and_f0(self, bench_spec: Any) -> dict[tuple[str, str], tuple[Any, np.ndarray]]:
        from labq.bench import probe_supports_ringdown
        from labq.model import resonance_frequency_hz

        class _Probe:  # what choose_method needs to know of a probe
            def __init__(self, supports: bool) -> None:
                self.supports_ringdown = supports

        out = {}
        t = np.array([c[0] if math.isfinite(c[0]) else REFERENCE_TEMPERATURE_C for c in self.candidates])
        for dut, mode in self._devices():
            w = self.wiring[dut]
            f0 = np.broadcast_to(np.asarray(resonance_frequency_hz(w.device, mode, t), dtype=float), t.shape)
            out[(dut, mode)] = (_Probe(probe_supports_ringdown(bench_spec, w.probe)), f0)
        return out

    def predicted_q(self, key: tuple[str, str], k: int, values: dict[str, float]) -> float:
        """Q at candidate `k` under the current calibration of device `key`."""
        inv_i, inv_a = self._terms[key]
        t = self.candidates[k][0]
        dt = (t if math.isfinite(t) else REFERENCE_TEMPERATURE_C) - REFERENCE_TEMPERATURE_C
        total = (
            inv_i[k]
            + values.get("air_scale", 1.0) * inv_a[k]
            + values.get("extra_inverse_q", 0.0)
            + values.get("extra_inverse_q_per_k", 0.0) * dt
        )
        return 1.0 / max(total, 1e-300)

    def measurement(self, key: tuple[str, str], k: int, values: dict[str, float]) -> tuple[str, float]:
        """The method the runner will choose at candidate `k` and the lab seconds it takes.

        Q is predicted as the runner's tracker does (`labq.runner.tracking`): the device's last measured Q
        moved by the model's ratio, so the method (ring-down or sweep) is the one the runner will pick."""
        probe, f0 = self._probe_f0[key]
        inv_i, inv_a = self._terms[key]
        q = 1.0 / (inv_i[k] + inv_a[k])
        last = next((o for o in reversed(self.observations) if (o.dut, o.mode) == key and o.q > 0), None)
        if last is not None:
            then_i, then_a = loss_terms(
                self.wiring[key[0]], key[1], np.array([last.temperature_c]), np.array([last.pressure_pa])
            )
            q = last.q * (then_i[0] + then_a[0]) / (inv_i[k] + inv_a[k])
        estimate = Estimate(float(f0[k]), q)
        method = choose_method(self.protocol.method, estimate, self.protocol.measure, probe)
        return method, expected_duration_s(method, estimate, self.protocol.measure)

    def _where(self) -> tuple[float, float, bool]:
        """The setpoint of the last decision (temperature, pressure) and whether any was made."""
        last = next((d for d in reversed(self.decisions) if d["kind"] == "point"), None)
        if last is None:
            return REFERENCE_TEMPERATURE_C, math.nan, False
        return float(last["setpoint"]["temperature_c"]), float(last["setpoint"]["pressure_pa"]), True

    def _moves(self) -> list[tuple[float, float, float, float, list[Observation | None]]]:
        """Each point decision after the first as (from T, from P, to T, to P, its stored points' observations
        in order, None where a point is not stored yet)."""
        by_index = {o.index: o for o in self.observations}
        moves, previous = [], None
        for d in self.decisions:
            if d["kind"] != "point":
                continue
            t, p = float(d["setpoint"]["temperature_c"]), float(d["setpoint"]["pressure_pa"])
            if previous is not None:
                moves.append((*previous, t, p, [by_index.get(q["index"]) for q in d.get("points", [])]))
            previous = (t, p)
        return moves

    def _pressure_tau_s(self) -> float:
        """The chamber's pressure time constant, fitted to the settling time of every pressure move so far
        (a decision's first point: its lab time less the expected time of its measurement), so the cost of
        a move follows `settle_pressure`'s rule on this bench (`labq.runner.conditions.pressure_settle_s`)."""
        moves = []
        for t0, p0, t, p, mine in self._moves():
            first = mine[0] if mine else None
            if _same(t0, t) and p != p0 and first is not None:
                seconds = first.duration_s - self._measured_s(first)
                if math.isfinite(seconds):
                    moves.append((p0, p, seconds))
        return pressure_time_constant_s(moves, self.protocol.settle)

    def _temperature_extra_s(self) -> float:
        """What a temperature move has cost beyond the ramp, the hold and the measurements (the device's
        lag: the f0 drift checks and their waits, the air's approach to its band): the median over the
        run's temperature moves so far (a decision's points' lab time less the predicted ramp, hold and
        measurement times); 0 before the first move."""
        extras = []
        for t0, p0, t, p, mine in self._moves():
            if math.isfinite(t) and t != t0 and mine and all(mine):
                measured = sum(self._measured_s(o) for o in mine)
                moved = self.move_between_s(t0, p0, t, p, extra=False)
                seconds = sum(o.duration_s for o in mine) - measured - moved
                if math.isfinite(seconds):
                    extras.append(max(seconds, 0.0))
        return float(np.median(extras)) if extras else 0.0

    def _measured_s(self, o: Observation) -> float:
        """The expected lab seconds of a stored point's own measurement (its method at its measured Q)."""
        from labq.model import resonance_frequency_hz

        if not (math.isfinite(o.q) and o.q > 0):
            return math.nan
        f0 = float(resonance_frequency_hz(self.wiring[o.dut].device, o.mode, o.temperature_c))
        return expected_duration_s(o.method, Estimate(f0, o.q), self.protocol.measure)

    def move_cost_s(self, to_t: float, to_p: float) -> float:
        """Lab seconds to reach a setpoint from the last one: ramp at the bench's limit, hold, pressure settling."""
        t, p, started = self._where()
        return self.move_between_s(t, p, to_t, to_p, started)

    def move_between_s(
        self, t: float, p: float, to_t: float, to_p: float, started: bool = True, extra: bool = True
    ) -> float:
        """Lab seconds from setpoint (t, p) to (to_t, to_p); `started` False: nothing is settled yet.

        A temperature move: the ramp at the bench's limit, the hold and what the run's own temperature
        moves took beyond them (`_temperature_extra_s`); a pressure move: the settling rule
        of `settle_pressure` for the chamber's pressure time constant as this run has seen it."""
        settle = self.protocol.settle
        cost = 0.0
        if math.isfinite(to_t) and (not started or to_t != t):
            ramp = abs(to_t - t) / self.rate_c_per_min * 60.0 if self.rate_c_per_min else 0.0
            cost += ramp + settle.temperature_hold_s
            if extra and started:
                cost += self.temperature_extra_s  # what the run's own moves took beyond ramp and hold
        if math.isfinite(to_p) and to_p != p:
            cost += pressure_settle_s(p, to_p, settle, self.pressure_tau_s)
        return cost

    # ---- deciding ------------------------------------------------------------------------------------
    def spent_s(self) -> float:
        return float(sum(o.duration_s for o in self.observations))

    def _decide(self) -> None:
        spec = self.spec
        self.pressure_tau_s = self._pressure_tau_s()
        self.temperature_extra_s = self._temperature_extra_s()
        fits = {key: self.fit(*key) for key in self._devices()}
        estimate, unmet = {}, {}
        for (dut, mode), f in fits.items():
            name = f"{dut}/{mode}"
            estimate[name] = {
                p: {
                    "value": float(f.values[p]),
                    "sigma": float(f.full_sigmas[p]),
                    "sigma_without_one": float(f.sigmas[p]),
                }
                for p in spec.parameters
            }
            unmet[(dut, mode)] = []
            for target in spec.targets:
                limit = target.limit(f.values[target.parameter])
                value, sigma = f.values[target.parameter], f.sigmas[target.parameter]
                met = bool(f.ok and target.met(value, sigma))
                estimate[name][target.parameter].update(target_sigma=float(limit), met=met)
                if not met:
                    unmet[(dut, mode)].append(target.parameter)
        base = {
            "kind": "stop",
            "spent_s": self.spent_s(),
            "budget_s": spec.budget_s,
            "estimate": estimate,
            "points_stored": len(self.observations),
            "pressure_time_constant_s": self.pressure_tau_s,
            "temperature_move_extra_s": self.temperature_extra_s,
        }
        if not any(unmet.values()):
            return self._stop(base, "every target σ is met")
        n_decided = sum(len(d.get("points", [])) for d in self.decisions)
        first_free = max(max((o.index for o in self.observations), default=-1) + 1, n_decided)  # unique indices
        if n_decided >= spec.max_points:
            return self._stop(base, f"max_points = {spec.max_points} reached before the targets were met")
        scores = self.score(fits, unmet)
        choice = design.best(scores)
        if choice is None:
            return self._stop(base, "no candidate setpoint informs the parameters still above target")
        if self.spent_s() + choice.cost_s > spec.budget_s:
            why = (
                f"lab-time budget spent: {self.spent_s():.0f} s used, the best next point needs "
                f"{choice.cost_s:.0f} s more than the {spec.budget_s:.0f} s budget allows; targets not met"
            )
            return self._stop({**base, "candidates": [s.as_dict() for s in scores]}, why)
        t, p, drive = self.candidates[choice.candidate]
        points = []
        for dut, mode in self._devices():
            repeat = sum(
                1
                for d in self.decisions
                for q in d.get("points", [])
                if (q["dut"], q["mode"], q["drive_v"]) == (dut, mode, drive)
                and _same(q["temperature_c_set"], t)
                and _same(q["pressure_pa_set"], p)
            )
            points.append(PlannedPoint(first_free + len(points), dut, mode, repeat, t, p, drive, self.protocol.method))
        taught = sorted(choice.per_parameter.items(), key=lambda kv: -kv[1])
        names = ", ".join(
            f"{k} (σ −{100 * (1 - math.exp(-v)):.1f} %)"
            for k, v in taught
            if v > 5e-4 and k.rsplit(":", 1)[1] in _flat(unmet, k)
        )
        why = (
            f"{_setpoint_text(t, p, drive)}: {choice.gain:.3g} nats about the parameters above target in "
            f"{choice.cost_s:.0f} s, the best of {len(scores)} candidates ({_plan_text(choice, self.candidates)}); "
            f"informs {names or 'the parameters above target only jointly (none by 0.05 % alone)'}"
        )
        decision = {
            **base,
            "kind": "point",
            "why": why,
            "choice": choice.candidate,
            "setpoint": {"temperature_c": t, "pressure_pa": p, "drive_v": drive},
            "candidates": [s.as_dict() for s in scores],
            "points": [q.to_dict() for q in points],
        }
        self._commit(decision)
        self.queue.extend(points)

    def score(self, fits: dict[tuple[str, str], Fitted], unmet: dict[tuple[str, str], list[str]]) -> list[design.Score]:
        """Every candidate's cost, gain about the unpinned parameters and best rate of information per lab hour.

        The rate looks one move ahead: the best of `m` points at the candidate, alone or followed by `m2`
        points at any other candidate, in nats per lab second of the whole (see docs/adaptive.md), so a
        costly move is valued with the cheap repeats it opens, and a cheap repeat here with the move it
        prepares. The candidate's own one-point gain must be positive for it to be chosen at all."""
        names = list(self.spec.parameters)
        n = len(self.candidates)
        keys = list(fits)
        rows = {key: np.empty((n, len(names))) for key in keys}
        noise = {key: np.empty(n) for key in keys}
        measure_s = np.zeros(n)
        for k, (t, _p, _drive) in enumerate(self.candidates):
            tc = t if math.isfinite(t) else REFERENCE_TEMPERATURE_C
            for key in keys:
                f = fits[key]
                method, seconds = self.measurement(key, k, f.values)
                measure_s[k] += seconds
                inv_i, inv_a = self._terms[key]
                rows[key][k] = design.sensitivity(names, f.values, inv_i[k], inv_a[k], tc)
                noise[key][k] = self._noise(*key, method, f)
        here = np.array([self.move_cost_s(t, p) for t, p, _ in self.candidates])
        between = np.array(
            [[self.move_between_s(a[0], a[1], b[0], b[1]) for b in self.candidates] for a in self.candidates]
        )
        batches = np.array(design.BATCHES, dtype=float)
        limits = {key: self._limits(fits[key], unmet[key]) for key in keys}
        current, n0, span0 = self._repeating()
        lag = self.correlation_s

        def worth(k: int, before: int, m: np.ndarray | float) -> np.ndarray:
            """Independent points that m more back-to-back points at k are worth after `before` there (at
            the last decision's candidate they extend the run of points stored there; `effective_count`)."""
            n_prev, s_prev = (n0, span0) if k == current and n0 > 0 else (0, 0.0)
            dt = measure_s[k]

            def eff(count: np.ndarray) -> np.ndarray:
                total = n_prev + count
                span = s_prev + count * dt if n_prev > 0 else np.maximum(count - 1, 0) * dt
                return np.where(total <= 1, total, np.minimum(total, 1.0 + span / lag))

            m = np.asarray(m, dtype=float)
            if not lag > 0:
                return m  # independent repeats: m points are worth m
            return np.maximum(eff(before + m) - eff(np.asarray(float(before))), 1e-6)

        out = []
        for k in range(n):
            gain, per = 0.0, {}
            one = {}
            first_worth = float(worth(k, 0, 1.0))
            for key in keys:
                sigma1 = noise[key][k] / math.sqrt(first_worth)
                g = design.gain(fits[key].covariance, rows[key][k], sigma1, names, unmet[key])
                gain += g.joint
                one[key] = g
                per.update({f"{key[0]}/{key[1]}:{name}": v for name, v in g.per_parameter.items()})
            best_rate, plan, reach_s, reach_plan = 0.0, (1, -1, 0), math.inf, (1, -1, 0)
            for m in design.BATCHES:
                first_cost = here[k] + m * measure_s[k]
                g1, after = 0.0, {}
                for key in keys:
                    sigma = noise[key][k] / math.sqrt(float(worth(k, 0, float(m))))
                    g1 += design.gain(fits[key].covariance, rows[key][k], sigma, names, unmet[key]).joint
                    after[key] = design.updated(fits[key].covariance, rows[key][k], sigma)
                rate = g1 / max(first_cost, 1e-9)
                if rate > best_rate:
                    best_rate, plan = rate, (m, -1, 0)
                if first_cost < reach_s and all(_reaches(after[key], limits[key]) for key in keys):
                    reach_s, reach_plan = first_cost, (m, -1, 0)
                counts = np.array([worth(j, m if j == k else 0, batches) for j in range(n)])  # n × b
                reached = np.ones((n, len(batches)), dtype=bool)
                for key in keys:
                    reached &= design.reaches_batch(after[key], rows[key], noise[key], counts, limits[key])
                if reached.any():
                    cost_all = np.where(
                        reached, first_cost + between[k][:, None] + measure_s[:, None] * batches, np.inf
                    )
                    j, b = np.unravel_index(int(np.argmin(cost_all)), cost_all.shape)
                    if cost_all[j, b] < reach_s:
                        reach_s, reach_plan = float(cost_all[j, b]), (m, int(j), int(batches[b]))
                g2 = sum(
                    design.gains_batch(after[key], rows[key], noise[key], counts, names, unmet[key]) for key in keys
                )
                cost2 = first_cost + between[k][:, None] + measure_s[:, None] * batches[None, :]
                rates = (g1 + g2) / np.maximum(cost2, 1e-9)
                j, b = np.unravel_index(int(np.argmax(rates)), rates.shape)
                if rates[j, b] > best_rate:
                    best_rate, plan = float(rates[j, b]), (m, int(j), int(batches[b]))
            cost = here[k] + measure_s[k]
            if math.isfinite(reach_s):
                plan = reach_plan
            out.append(design.Score(k, cost, gain, per, best_rate * 3600.0, plan, reach_s))
        return out

    def _limits(self, fitted: Fitted, unmet: list[str]) -> dict[int, float]:
        """Parameter position -> the target σ² of each parameter still above target."""
        names = list(self.spec.parameters)
        out = {}
        for name in unmet:
            target = self.spec.target_of(name)
            limit = target.limit(fitted.values[name]) if target is not None else math.inf
            out[names.index(name)] = limit**2
        return out

    def _stop(self, base: dict[str, Any], why: str) -> None:
        self.stop_reason = why
        self._commit({**base, "why": why})

    def _commit(self, decision: dict[str, Any]) -> None:
        if self.log is not None:
            self.log.append(decision)
            self.decisions = list(self.log.decisions)
        else:
            self.decisions.append({**decision, "n": len(self.decisions)})


def _plan_text(choice: design.Score, candidates: list[tuple[float, float, float]]) -> str:
    m, j, m2 = choice.plan
    then = f", then {m2} at {_setpoint_text(*candidates[j])}" if j >= 0 else ""
    if math.isfinite(choice.reach_s):
        return f"starts the cheapest plan that meets every target: {m} point(s) here{then}, {choice.reach_s:.0f} s"
    return f"starts the plan with the most nats per lab hour: {m} point(s) here{then}, {choice.score:.3g} nats/h"


def _reaches(covariance: np.ndarray, limits: dict[int, float]) -> bool:
    return all(covariance[i, i] <= v for i, v in limits.items())


def _flat(unmet: dict[tuple[str, str], list[str]], key: str) -> list[str]:
    device = key.rsplit(":", 1)[0]
    return next((v for (dut, mode), v in unmet.items() if f"{dut}/{mode}" == device), [])


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def _setpoint_text(t: float, p: float, drive: float) -> str:
    parts = [f"{t:g} °C" if math.isfinite(t) else "", f"{p:.4g} Pa" if math.isfinite(p) else "", f"{drive:g} V"]
    return " ".join(x for x in parts if x)


def _ramp_rate(bench_spec: Any) -> float | None:
    chamber = next((n for n, i in bench_spec.instruments.items() if i.role == "chamber"), None)
    limits = (bench_spec.instruments[chamber].limits or {}).get("temperature_c") if chamber else None
    return limits.max_rate_per_min if limits is not None else None


def preview(protocol: Protocol, bench_spec: Any, wiring: dict[str, Wiring], count: int = 12) -> list[dict[str, Any]]:
    """The first decisions of an adaptive protocol (`--dry-run`): each chosen point taken as measured at the
    current estimate with the expected σ, so only the uncertainties move (exact for a linear model)."""
    chooser = AdaptiveChooser(protocol, bench_spec, wiring)
    while len(chooser.decisions) < count:
        point = chooser.next_point()
        if point is None:
            break
        key = (point.dut, point.mode)
        f = chooser.fit(*key)
        k = chooser.decisions[-1]["choice"]
        t = point.temperature_c_set if math.isfinite(point.temperature_c_set) else REFERENCE_TEMPERATURE_C
        q = chooser.predicted_q(key, k, f.values)
        method, _ = chooser.measurement(key, k, f.values)
        sigma = chooser._noise(*key, method, f)
        first = point.index == chooser.decisions[-1]["points"][0]["index"]
        cost = chooser.decisions[-1]["candidates"][k]["cost_s"] if first else 0.0
        chooser.observations.append(
            Observation(
                point.index,
                point.dut,
                point.mode,
                t,
                point.pressure_pa_set,
                q,
                q * sigma,
                method,
                cost,
                chooser.spent_s() + cost,
            )
        )
    return chooser.decisions

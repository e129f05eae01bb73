"""The `[adaptive]` table of a protocol: which parameters to pin, how well, and within what lab time.

    [setpoints]                        # the candidate region: every setpoint the campaign may visit
    pressure_pa = { start = 0.017, stop = 3000, points = 25, log = true }

    [adaptive]
    parameters = ["extra_inverse_q", "air_scale"]
    budget_s = 43200                   # lab seconds: stop when the next point would exceed it
    q_sigma_relative = 0.003           # σ(ln Q) assumed until the device's own points state theirs
    max_points = 200
    without_one = false                # true: no parameter may rest on one measurement (docs/adaptive.md)
    repeat_correlation_s = 0           # repeats' errors correlated this long: n back-to-back count as fewer
    [adaptive.target]                  # stop when every σ is at or below its target
    extra_inverse_q = 2e-7             # absolute (1/Q)
    air_scale = { relative = 0.01 }    # σ / |value|

The candidate region is the protocol's own `[setpoints]` (temperature and/or pressure lists or ranges)
and `[measure].drive_v`, so every candidate is checked against the bench's limits like a fixed plan.
"""

from __future__ import annotations

from dataclasses import dataclass

from labq import bounds as B
from labq.config import Fields

# The calibration's parameters (labq.report.calibrate) and the temperature coefficient of the extra loss.
PARAMETERS = ("extra_inverse_q", "air_scale", "extra_inverse_q_per_k")
UNITS = {"extra_inverse_q": "1/Q", "air_scale": "x model", "extra_inverse_q_per_k": "1/Q per K"}
REFERENCE_TEMPERATURE_C = 20.0  # the temperature coefficient's reference: x(T) = x + x_T·(T − 20 °C)
# Prior σ of each parameter before any point (the model's gas damping: the calibration's own prior).
PRIOR_SIGMA = {"extra_inverse_q": 1e-4, "air_scale": 0.05, "extra_inverse_q_per_k": 1e-6}
ADAPTIVE_KEYS = (
    "parameters",
    "target",
    "budget_s",
    "q_sigma_relative",
    "max_points",
    "prior_sigma",
    "without_one",
    "repeat_correlation_s",
)


@dataclass(frozen=True)
class Target:
    """A parameter's target σ: absolute, or relative to the parameter's current value."""

    parameter: str
    sigma: float
    relative: bool

    def met(self, value: float, sigma: float) -> bool:
        return sigma <= self.limit(value)

    def limit(self, value: float) -> float:
        return self.sigma * abs(value) if self.relative else self.sigma

    def text(self) -> str:
        return f"{self.sigma:.3g} relative" if self.relative else f"{self.sigma:.3g}"


@dataclass(frozen=True)
class AdaptiveSpec:
    parameters: tuple[str, ...]  # fitted, in this order
    targets: tuple[Target, ...]  # one per parameter to pin (a subset of `parameters`)
    budget_s: float
    q_sigma_relative: float
    max_points: int
    prior_sigma: dict[str, float]
    without_one: bool = False  # judge the targets on the fit without its most influential point
    # back-to-back repeats at one setpoint whose errors stay correlated this long count as fewer points
    # (labq.runner.adaptive_fit.effective_count); 0: every point independent
    repeat_correlation_s: float = 0.0

    def target_of(self, name: str) -> Target | None:
        return next((t for t in self.targets if t.parameter == name), None)


def parse_adaptive(table: Fields) -> AdaptiveSpec:
    """Check an `[adaptive]` table; every problem is one `InputError` naming the file and field."""
    table.reject_unknown(ADAPTIVE_KEYS)
    parameters = table.strings("parameters", ["extra_inverse_q", "air_scale"])
    if not parameters:
        raise table.error("parameters", "must name at least one parameter")
    for name in parameters:
        if name not in PARAMETERS:
            raise table.error("parameters", f"unknown parameter {name!r} (expected: {', '.join(PARAMETERS)})")
    if len(set(parameters)) != len(parameters):
        raise table.error("parameters", "names a parameter twice")
    target_table = table.table("target")
    if not target_table.keys():
        raise target_table.error(None, "needs the target σ of at least one parameter")
    target_table.reject_unknown(parameters)
    targets = []
    for name in parameters:
        if not target_table.has(name):
            continue
        raw = target_table.raw(name)
        if isinstance(raw, dict):
            one = target_table.table(name)
            one.reject_unknown(["relative", "absolute"])
            if len(one.keys()) != 1:
                raise one.error(None, "give either relative or absolute")
            relative = one.has("relative")
            key = "relative" if relative else "absolute"
            sigma = one.number(key, positive=True, maximum=1.0 if relative else 1e6)
        else:
            relative, sigma = False, target_table.number(name, positive=True, maximum=1e6)
        targets.append(Target(name, sigma, relative))
    prior = dict(PRIOR_SIGMA)
    if table.has("prior_sigma"):
        given = table.table("prior_sigma")
        given.reject_unknown(parameters)
        prior.update({k: given.number(k, positive=True, maximum=1e6) for k in list(given.data)})
    return AdaptiveSpec(
        parameters=tuple(parameters),
        targets=tuple(targets),
        budget_s=table.number("budget_s", positive=True, maximum=B.WAIT_MAX_S * 52),  # a year of lab time
        q_sigma_relative=table.number("q_sigma_relative", 0.005, positive=True, maximum=1.0),
        max_points=table.integer("max_points", 500, minimum=1, maximum=B.PLAN_POINTS_MAX),
        prior_sigma=prior,
        without_one=table.boolean("without_one", False),
        repeat_correlation_s=table.number("repeat_correlation_s", 0.0, nonnegative=True, maximum=B.WAIT_MAX_S),
    )

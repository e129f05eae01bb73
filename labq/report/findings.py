"""Model-form findings: what the calibrated residuals say about where the model's form is wrong.

    findings, tests = diagnose(cmp, calibrations, models)
    [f.as_dict() for f in findings]   # {"device", "mode", "kind", "detail", "p_value"}

Kinds (docs/report.md#findings): `extra_loss` and `gas_scale` (what the calibration absorbs), and the
model-form ones, each a family of columns added to the calibration's in labq.report.trends:

    temperature_trend     −Q·ΔT, −Q·ΔT²                 Q(T) differs from the model's beyond x and s
    gas_density           −share_air·ΔT, sealed points  a sealed package's gas density changing with T
    pressure_shape        −share_air·ℓ, −share_air·ℓ²   ℓ = ln(P/P̄): the gas damping's shape in P
    amplitude_dependence  ln(drive) within a condition  Q (and f0) moving with the drive level

on the residual u = 1 − q_cal/q (exact for added losses). The null of gas_density, pressure_shape and
amplitude_dependence holds a free loss per temperature level (any T-law, the same open and sealed), and
every null the sealed gas damping's own T-law to within what a gas film at a fixed density can do
(between T^(e_μ/2) and T^e_μ): a film the device file lacks is then not taken for a density change.
Each source's σ gets the noise floor its residuals show (docs/report.md#the-tests).

A finding is listed when its p < ALPHA, or, without a p-value, when the data show the effect but leave no
degree of freedom to test it (the detail says so and what would make it testable). temperature_trend and
gas_density are one family: its p decides, and gas_density is named only when the partial test of the
gas-density column is significant with the temperature column in (an open package or a second sealing
pressure tells them apart); otherwise the finding is temperature_trend and says it may be either.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from labq.report import shape
from labq.report.calibrate import AIR_PRIOR_SIGMA, Calibration
from labq.report.compare import Comparison, cluster
from labq.report.trends import TrendModel, condition_centred, fixed_effect_slope_p, two_sided_p

KINDS = ("extra_loss", "gas_scale", "temperature_trend", "pressure_shape", "amplitude_dependence", "gas_density")
CALIBRATION_KINDS = ("extra_loss", "gas_scale")
ALPHA = 0.01
MAX_T_LEVELS = 16  # up to this many temperatures, the null of the non-temperature tests has a loss per level
KELVIN = 273.15
MIN_SOURCE_POINTS = 6  # a source's own noise floor is read from this many points or more
_MIN_AIR_SHARE = 0.01  # below this everywhere the gas column is left out of the null
# A gauge reading k·P and a gas scale 1/k together move a single-gap film's Q(P) exactly as a gap k × wider
# does (Kn = λ/D ∝ 1/(P·D)): only the gauge's accuracy tells a wrong transition from a gauge error. 1σ of
# ln k; a capacitance gauge is ±0.2–0.5 % of reading, the simulated lab draws 2 %.
GAUGE_PRIOR_SIGMA = 0.03
# A common bias of the Q estimates (the estimator, the readout's calibration): 1σ of ln Q.
BIAS_PRIOR_SIGMA = 0.01


@dataclass(frozen=True)
class Finding:
    device: str
    mode: str
    kind: str
    detail: str
    p_value: float | None

    def as_dict(self) -> dict[str, Any]:
        p = None if self.p_value is None or not math.isfinite(self.p_value) else float(self.p_value)
        return {"device": self.device, "mode": self.mode, "kind": self.kind, "detail": self.detail, "p_value": p}


@dataclass(frozen=True)
class FormTest:
    """One test that was run (listed or not), for tables and for scoring at any threshold."""

    device: str
    mode: str
    kind: str
    p_value: float | None
    df: tuple[int, int]
    n: int

    def as_dict(self) -> dict[str, Any]:
        return {
            "device": self.device,
            "mode": self.mode,
            "kind": self.kind,
            "p_value": self.p_value,
            "df": list(self.df),
            "n": self.n,
        }


def diagnose(
    cmp: Comparison, calibrations: Sequence[Calibration], models: Mapping[str, Any]
) -> tuple[list[Finding], list[FormTest]]:
    """Findings and the tests behind them, per device under test and mode."""
    findings: list[Finding] = []
    tests: list[FormTest] = []
    by_first_row = {int(c.index[0]): c for c in calibrations}
    table = cmp.table
    seen: dict[tuple[str, str, str], None] = {}
    for combo in zip(table.device, table.model_key, cmp.mode, strict=True):
        seen.setdefault(combo, None)
    for device, key, mode in seen:
        rows = np.flatnonzero((table.device == device) & (table.model_key == key) & (cmp.mode == mode))
        cal = by_first_row.get(int(rows[0]))
        group = _Group(cmp, rows, cal, models[key], str(device), str(mode))
        findings += group.calibration_findings()
        f, t = group.form_findings()
        findings += f
        tests += t
    return findings, tests


class _Group:
    """One device under test and mode: its residuals, columns and the text of its findings."""

    def __init__(self, cmp: Comparison, rows: np.ndarray, cal: Calibration | None, model: Any, device: str, mode: str):
        t = cmp.table
        self.cmp, self.rows, self.cal, self.model, self.device, self.mode = cmp, rows, cal, model, device, mode
        self.x = cal.extra_inverse_q if cal else 0.0
        self.s = cal.air_scale if cal else 1.0
        self.q = t.q[rows]
        self.q_cal = cal.q_calibrated if cal else cmp.q_model[rows]
        self.inv_air = cmp.inverse_q["air"][rows]
        self.share_air = self.s * self.inv_air * self.q_cal
        self.t = t.temperature_c[rows]
        self.p = t.pressure_pa[rows]
        self.sealed = t.package[rows] == "sealed"
        self.condition = cmp.condition[rows]
        sig = t.q_sigma[rows] / self.q
        known = np.isfinite(sig)
        self.sigma_known = bool(known.any())
        self.weight = 1.0 / np.where(known, sig, np.median(sig[known])) if self.sigma_known else np.ones(len(rows))
        self.residual = np.log(self.q) - np.log(self.q_cal)
        # the trend tests' residual, in 1/Q where losses add: u = 1 − q_cal/q = −q_cal·(1/q − 1/q_cal), so a
        # column −q_cal·δ(1/Q) is exact, not a linearisation (an extra loss of 40 % of a plateau point's
        # 1/Q is ln 1.4 = 0.34 in ln Q, not 0.4); σ(u) = (q_cal/q)·σ(ln q)
        self.u = 1.0 - self.q_cal / self.q
        self.u_weight = self.weight * self.q / self.q_cal

    # -- the calibration's own findings --------------------------------------------------------------
    def calibration_findings(self) -> list[Finding]:
        cal = self.cal
        if cal is None:
            return []
        dof = None if cal.sigma_from == "q_sigma" else max(cal.n - len(cal.parameters), 0)
        out = []
        x_words, s_words = ("unmodelled", "the model's loss is too large"), ("gas damping",)  # how each line begins
        checks = (
            ("extra_inverse_q", "extra_loss", cal.extra_inverse_q, cal.extra_inverse_q_sigma, x_words),
            ("air_scale", "gas_scale", cal.air_scale - 1.0, cal.air_scale_sigma, s_words),
        )
        for name, kind, value, sigma, words in checks:
            if name not in cal.parameters or not sigma > 0:
                continue
            p = two_sided_p(value / sigma, dof)
            if math.isfinite(p) and p < ALPHA:
                text = next((d for d in cal.diagnosis if d.startswith(words)), "")
                evidence = f"{cal.n} points, calibration {' + '.join(cal.parameters)} ({cal.sigma_from})"
                out.append(Finding(self.device, self.mode, kind, f"{text}; evidence: {evidence}", p))
        return out

    # -- model-form families -------------------------------------------------------------------------
    def _columns(self) -> tuple[dict[str, np.ndarray], dict[str, list[str]]]:
        # the null: what the calibration absorbs (an extra loss, the gas scale), the gauge's reading, the
        # sealing pressure (a sealed package's own gas scale) and a common bias of the Q estimates (all
        # losses scaled alike: the estimator, the readout)
        cols: dict[str, np.ndarray] = {"extra": -self.q_cal, "bias": -np.ones(len(self.rows))}
        if np.max(self.share_air, initial=0.0) >= _MIN_AIR_SHARE:
            cols["air"] = -self.share_air
            if self.sealed.any() and not self.sealed.all():
                cols["sealing"] = -self.share_air * self.sealed
            gauge = self._gauge_column()
            if gauge is not None:
                cols["gauge"] = gauge
        families: dict[str, list[str]] = {}
        t_group = self.cmp.temperature_group_c[self.rows]
        t_levels = _levels(t_group, 1.0)
        if len(t_levels) >= 3 and np.ptp(self.t) >= 5.0:
            self.t_ref = float(np.average(self.t, weights=self.weight**2))
            families["temperature"] = self._temperature_columns(cols, t_group)
            sealed_levels = _levels(t_group[self.sealed], 1.0)
            if len(sealed_levels) >= 3 and "air" in cols:
                # the null holds the sealed gas damping's own temperature law, known only to within the range
                # of the gas mechanisms (_gas_t_law_prior): a film the device file lacks or mis-states follows T
                # otherwise than the file's films, and that is neither a density change nor a loss's trend
                t_k = self.t + KELVIN
                cols["gas_t_law"] = -self.share_air * np.log(t_k / (self.t_ref + KELVIN)) * self.sealed
            if len(sealed_levels) >= 3 and "air" in cols and self._density_separable():
                cols["gas_density"] = -self.share_air * (self.t - self.t_ref) / 10.0 * self.sealed
                families["temperature"].append("gas_density")
        # the shape in pressure is read from the open points (a sealed package has one pressure)
        shaped = (self.share_air >= 0.05) & ~self.sealed
        p_levels = _levels(np.log(self.cmp.pressure_group_pa[self.rows][shaped]), math.log1p(0.15))
        if "air" in cols and len(p_levels) >= 3 and np.ptp(np.log(self.p[shaped])) >= math.log(3.0):
            open_ = ~self.sealed
            weights = self.share_air[open_] * self.weight[open_] ** 2
            self.p_ref = float(np.exp(np.average(np.log(self.p[open_]), weights=weights)))
            ell = np.log(self.p / self.p_ref) * open_
            cols["pressure_tilt"] = -self.share_air * ell
            families["pressure_shape"] = ["pressure_tilt"]
            if len(p_levels) >= 5:
                cols["pressure_curvature"] = -self.share_air * (ell * ell - np.mean(ell[open_] ** 2)) * open_
                families["pressure_shape"].append("pressure_curvature")
        drive = self.cmp.table.drive_v[self.rows]
        if np.all(np.isfinite(drive)):
            contrast = condition_centred(np.log(drive), self.condition)
            if np.max(np.abs(contrast), initial=0.0) > 0.05:
                cols["amplitude"] = contrast
                families["amplitude_dependence"] = ["amplitude"]
        return cols, families

    def _temperature_columns(self, cols: dict[str, np.ndarray], t_group: np.ndarray) -> list[str]:
        """A loss depending on temperature, common to every point at a temperature (open and sealed alike).

        Two forms. The `temperature_trend` test is of a smooth law, −Q·ΔT and (five or more temperatures)
        −Q·ΔT²: a physical loss is smooth in T, a bias of the Q estimates at one temperature (a drift during
        a ring-down) is not. The other tests' null holds any law: with up to MAX_T_LEVELS temperatures one
        free extra loss per level (the first is the calibration's x, `self.level_names`), so that a curved
        loss (activated: ×9 over −40..60 °C, which ΔT² misses by ~1 % of a plateau point's Q) leaves nothing
        for the gas-density or the pressure-shape columns to take up."""
        dt = (self.t - self.t_ref) / 10.0
        cols["temperature_trend"] = -self.q_cal * dt
        smooth = ["temperature_trend"]
        labels = cluster(np.asarray(t_group, dtype=float), 1.0)
        levels = np.unique(labels)
        if len(levels) >= 5:  # an activated or other curved loss, not only a linear one
            cols["temperature_curvature"] = -self.q_cal * (dt * dt - np.mean(dt * dt))
            smooth.append("temperature_curvature")
        self.level_names: list[str] = []
        if len(levels) <= MAX_T_LEVELS:
            for k in levels[1:]:
                name = f"temperature_level_{int(k)}"
                cols[name] = -self.q_cal * (labels == k)
                self.level_names.append(name)
        return smooth

    def _gas_t_law_prior(self) -> tuple[float, float]:
        """Prior (mean, σ) of the sealed gas damping's T-exponent beyond the model's, e = d ln(1/Q_air)/d ln T.

        At a fixed gas density every gas damping formula lies between a Stokes layer in the continuum
        (√(μρ), ρ fixed: e = e_μ/2 ≈ 0.39) and a viscous film (μ: e = e_μ ≈ 0.79), the free-molecular
        limits (n·√T: 0.5; μ/λ with a hard-sphere λ: e_μ) between them (docs/report.md#the-tests). The
        prior is that interval's middle minus the model's own exponent, σ its half-width."""
        t_k = self.t[self.sealed] + KELVIN
        gas = self.model.gas
        up, down = gas.viscosity_pa_s_at(t_k * 1.01), gas.viscosity_pa_s_at(t_k / 1.01)
        e_mu = float(np.mean(np.log(up / down))) / (2.0 * math.log(1.01))  # d ln μ/d ln T, 0.79 for air at 0 °C
        ln_t = np.log(t_k)
        ln_air = np.log(self.inv_air[self.sealed])
        e_model = float(np.polyfit(ln_t, ln_air, 1)[0]) if np.ptp(ln_t) > 0 else e_mu
        self.gas_t_law = (e_mu, e_model)
        return 0.75 * e_mu - e_model, 0.25 * e_mu

    def _density_separable(self) -> bool:
        """Whether a sealed gas density changing with T can be told from any other temperature trend: only
        with temperature points outside the sealed package (open, on the plateau or in gas) or sealed
        packages at two sealing pressures. A sealed sweep alone has one air share per temperature, and any
        smooth trend fits both explanations."""
        open_t = _levels(self.t[~self.sealed], 1.0)
        if len(open_t) >= 2 and np.ptp(self.t[~self.sealed]) >= 5.0:
            return True
        return len(_levels(np.log(self.p[self.sealed]), math.log1p(0.15))) >= 2

    def _noise_floor_weights(self, cols: dict[str, np.ndarray]) -> np.ndarray:
        """The weights 1/√(σ² + τ²) with τ per source (run file or CSV): the scatter its stated σ misses.

        A fit's σ is its white-noise part; a drift during a ring-down, a line-shape or an estimator bias add
        a floor that does not shrink with the drive level (on the simulated lab the 1 V ring-downs scatter
        3–4× their σ of ~0.01 %, the 0.25 V ones about 1×; the pressure sweep's fits 1.4–2.8×). The F-tests
        cancel one common error in σ, not one per point, and a few over-weighted points would be taken for
        a temperature trend or a pressure shape. τ solves Σ r²/(σ² + τ²) = dof of the source (its share of
        the residual dof in proportion to its points), r the residuals about every column at once, from
        sources of at least MIN_SOURCE_POINTS; τ = 0 where the stated σ already covers the scatter."""
        w = self.u_weight
        x = np.column_stack([cols[k] for k in cols]) * w[:, None]
        coef, *_ = np.linalg.lstsq(x, self.u * w, rcond=None)
        r = self.u - (x @ coef) / w
        var = 1.0 / w**2
        n, rank = len(r), int(np.linalg.matrix_rank(x))
        if n - rank < MIN_SOURCE_POINTS:
            return w
        floor = np.zeros(n)
        source = np.asarray(self.cmp.table.source[self.rows]).astype(str)
        for name in np.unique(source):
            sel = source == name
            dof = sel.sum() * (n - rank) / n
            if sel.sum() < MIN_SOURCE_POINTS or np.sum(r[sel] ** 2 / var[sel]) <= dof:
                continue
            lo, hi = 0.0, float(np.max(np.abs(r[sel])))
            for _ in range(60):  # Σ r²/(σ² + τ²) falls with τ: bisect
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if np.sum(r[sel] ** 2 / (var[sel] + mid * mid)) > dof else (lo, mid)
            floor[sel] = hi
        return 1.0 / np.sqrt(var + floor**2)

    def _priors(self) -> dict[str, tuple[float, float]]:
        """The null's nuisances as far as they are known: the gas scale to the calibration's prior (about 1,
        from the calibrated s), the gauge and a common Q bias to their accuracy. In units of the weighted
        residuals: with unknown σ, of their own scatter."""
        unit = 1.0 if self.sigma_known else float(np.std(self.residual)) or 1.0
        priors = {"gauge": (0.0, GAUGE_PRIOR_SIGMA / unit), "bias": (0.0, BIAS_PRIOR_SIGMA / unit)}
        if self.sealed.any() and np.ptp(self.t[self.sealed]) > 0:
            mean, sigma = self._gas_t_law_prior()
            priors["gas_t_law"] = (mean, sigma / unit)  # (the prior row is (b − mean)·unit/σ: see TrendModel)
        if self.sigma_known and self.cal is not None and "prior" in self.cal.sigma_from:
            priors["air"] = ((1.0 - self.s) / self.s / unit, AIR_PRIOR_SIGMA / self.s / unit)
        return priors

    def _gauge_column(self) -> np.ndarray | None:
        """d ln Q/d ln P at the open points: a gauge reading k·P moves Q along it. In the free-molecular
        regime it is the gas scale's direction; in the transition it is a shape, which the null must hold
        so that a gauge's calibration error is not taken for the model's pressure shape."""
        from labq.report.calibrate import calibrated_q

        open_ = ~self.sealed
        if len(_levels(np.log(self.p[open_]), math.log1p(0.15))) < 2:
            return None
        h = 0.01
        column = np.zeros(len(self.rows))
        t, p = self.t[open_], self.p[open_]
        up = calibrated_q(self.model, self.mode, t, p * math.exp(h), "open", self.x, self.s)
        down = calibrated_q(self.model, self.mode, t, p * math.exp(-h), "open", self.x, self.s)
        column[open_] = (np.log(up) - np.log(down)) / (2 * h)
        return column

    def form_findings(self) -> tuple[list[Finding], list[FormTest]]:
        cols, families = self._columns()
        if self.sigma_known:
            self.u_weight = self._noise_floor_weights(cols)
        model = TrendModel(self.u, self.u_weight, cols, self._priors())
        levels = getattr(self, "level_names", [])
        smooth = [k for k in families.get("temperature", []) if k != "gas_density"]
        # the temperature tests with a smooth T-law in the model; the others with any T-law in their null
        with_smooth = [k for k in cols if k not in levels]
        with_levels = [k for k in cols if k not in smooth] if levels else with_smooth
        full = model.fit(with_smooth)
        findings, tests = [], []

        def record(kind: str, group: list[str], everything: list[str]) -> float | None:
            test = model.partial(group, everything)
            tests.append(FormTest(self.device, self.mode, kind, test.p_value, (test.df_num, test.df_den), model.n))
            return test.p_value

        if "temperature" in families:
            p_family = record("temperature", families["temperature"], with_smooth)
            p_trend = p_density = None
            coef = full.coefficients
            if "gas_density" in families["temperature"]:
                p_trend = record("temperature_trend", smooth, with_smooth)
                p_density = record("gas_density", ["gas_density"], with_levels)
                density = model.fit(with_levels).coefficients  # the density as its test reads it
                coef = {**coef, "gas_density": density["gas_density"], "gas_t_law": density.get("gas_t_law", 0.0)}
            findings += self._temperature(coef, p_family, p_trend, p_density)
        p_shape = None
        if "pressure_shape" in families:
            p_shape = record("pressure_shape", families["pressure_shape"], with_levels)
            if p_shape is not None and p_shape < ALPHA:
                findings.append(self._pressure_finding(p_shape))
        if p_shape is None:
            untestable = self._untestable_pressure_shape()
            if untestable is not None:
                findings.append(untestable)
        if "amplitude_dependence" in families:
            p_q = record("amplitude_dependence", ["amplitude"], with_levels)
            findings += self._amplitude(full.coefficients, p_q, tests)
        return findings, tests

    # -- temperature ---------------------------------------------------------------------------------
    def _temperature(
        self, coef: dict[str, float], p_family: float | None, p_trend: float | None, p_density: float | None
    ) -> list[Finding]:
        if p_family is None or p_family >= ALPHA:
            return []
        evidence = self._t_evidence()
        trend = self._trend_text(coef)
        density = self._density_text(coef)
        both = p_trend is not None and p_density is not None
        if both and p_trend < ALPHA and p_density < ALPHA:
            return [
                Finding(self.device, self.mode, "temperature_trend", f"{trend}; {evidence}", p_trend),
                Finding(self.device, self.mode, "gas_density", f"{density}; {evidence}", p_density),
            ]
        if both and p_density < ALPHA:
            why = "the trend follows the gas damping of the sealed points, not the total loss"
            return [Finding(self.device, self.mode, "gas_density", f"{density}; {why}; {evidence}", p_density)]
        if both and p_trend < ALPHA:
            return [Finding(self.device, self.mode, "temperature_trend", f"{trend}; {evidence}", p_trend)]
        if not both and self.sealed.any():
            ambiguity = (
                "the temperature points are all in a sealed package, so the data cannot tell a temperature-"
                "dependent loss from a gas density changing with temperature (outgassing or a getter): measure "
                "an open package, or a second sealing pressure, over temperature"
            )
            return [Finding(self.device, self.mode, "temperature_trend", f"{trend}; {ambiguity}; {evidence}", p_family)]
        if both:
            ambiguity = (
                "the data cannot tell a temperature-dependent loss from a sealed gas density changing with "
                "temperature (outgassing or a getter) or a gas film following T otherwise than the file's: "
                "measure an open package in gas, or a second sealing pressure, over temperature"
            )
            return [Finding(self.device, self.mode, "temperature_trend", f"{trend}; {ambiguity}; {evidence}", p_family)]
        return [Finding(self.device, self.mode, "temperature_trend", f"{trend}; {evidence}", p_family)]

    def _t_evidence(self) -> str:
        n_t = len(_levels(self.cmp.temperature_group_c[self.rows], 1.0))
        return (
            f"evidence: {len(self.rows)} points at {n_t} temperatures, {self.t.min():.0f} to {self.t.max():.0f} °C, "
            "after calibrating an extra loss and the gas scale"
        )

    def _trend_text(self, coef: dict[str, float]) -> str:
        slope = coef.get("temperature_trend", 0.0)  # extra 1/Q per 10 K
        lo, hi = self.t.min(), self.t.max()
        change = 100.0 * slope * (hi - lo) / 10.0 * float(np.median(self.q_cal))
        side = "rises" if slope > 0 else "falls"
        return (
            f"the loss {side} with temperature faster than the model's: an extra 1/Q of {slope:+.2g} per 10 K "
            f"({change:+.1f} % of the loss over {lo:.0f}..{hi:.0f} °C); likely a temperature-dependent loss the "
            "model lacks or mis-states (surface or defect loss, the tabulated TED's slope, anchor loss)"
        )

    def _density_text(self, coef: dict[str, float]) -> str:
        slope = coef.get("gas_density", 0.0)  # relative change of the gas damping per 10 K
        cause = "outgassing (density rises with T)" if slope > 0 else "getter sorption (density falls with T)"
        text = (
            f"the sealed package's gas damping changes by {100 * slope:+.2g} % per 10 K beyond the model's "
            f"fixed-density gas: a gas density changing with temperature, e.g. {cause}"
        )
        law = getattr(self, "gas_t_law", None)
        if law is None:
            return text + ", or gas surfaces whose damping follows temperature otherwise than the device file's"
        e_mu, e_model = law
        e_seen = e_model + coef.get("gas_t_law", 0.0) + slope * (self.t_ref + KELVIN) / 10.0
        return text + (
            f"; the sealed gas damping goes as T^{e_seen:.2f} (the model's T^{e_model:.2f}), outside what any gas "
            f"film or face at a fixed density gives (T^{e_mu / 2:.2f} for a Stokes layer to T^{e_mu:.2f} for a "
            "viscous film), so a missing or mis-modelled film does not explain it"
        )

    # -- pressure (the words: labq.report.shape) ------------------------------------------------------
    def _pressure_finding(self, p: float) -> Finding:
        return Finding(self.device, self.mode, "pressure_shape", shape.tested_detail(self), p)

    def _untestable_pressure_shape(self) -> Finding | None:
        detail = shape.untestable_detail(self, ALPHA)
        return None if detail is None else Finding(self.device, self.mode, "pressure_shape", detail, None)

    # -- amplitude -----------------------------------------------------------------------------------
    def _amplitude(self, coef: dict[str, float], p_q: float | None, tests: list[FormTest]) -> list[Finding]:
        t = self.cmp.table
        drive = t.drive_v[self.rows]
        f0 = t.f0_hz[self.rows]
        p_f, slope_f = None, math.nan
        if np.all(np.isfinite(f0)):
            from labq.model import resonance_frequency_hz

            offset = f0 - resonance_frequency_hz(self.model, self.mode, self.t)
            p_f, slope_f = fixed_effect_slope_p(offset, np.log(drive), self.condition)
            df = (1, len(self.rows) - len(np.unique(self.condition)) - 1)
            tests.append(FormTest(self.device, self.mode, "amplitude_f0", p_f, df, len(self.rows)))
        ps = [p for p in (p_q, p_f) if p is not None]
        if not ps:
            return []
        p = min(1.0, len(ps) * min(ps))  # Bonferroni over the Q and the f0 test
        if p >= ALPHA:
            return []
        per_doubling = 100.0 * (2.0 ** coef.get("amplitude", 0.0) - 1.0)
        levels = ", ".join(f"{v:g}" for v in np.unique(np.round(drive, 6)))
        text = [f"Q changes by {per_doubling:+.2f} % per doubling of the drive at fixed conditions"]
        if math.isfinite(slope_f):
            text.append(f"f0 by {1e3 * slope_f * math.log(2):+.3g} mHz per doubling")
        mech = (
            "likely nonlinear damping (Q falling with amplitude) or self-heating"
            if per_doubling < 0
            else "likely a drive-dependent background or fit bias"
        )
        if math.isfinite(slope_f) and p_f is not None and p_f < ALPHA:
            mech += "; the f0 shift says Duffing stiffness, which also distorts the line a fit reads Q from"
        detail = (
            f"{'; '.join(text)}; {mech}; the data cannot tell nonlinear damping from a Duffing-distorted line "
            f"without the line shapes; evidence: {len(self.rows)} points at drive levels {levels} V, "
            f"{len(np.unique(self.condition))} conditions"
        )
        return [Finding(self.device, self.mode, "amplitude_dependence", detail, p)]


def _levels(values: np.ndarray, tolerance: float) -> np.ndarray:
    """The distinct levels of `values` (closer than `tolerance` is one level)."""
    return np.unique(cluster(np.asarray(values, dtype=float), tolerance)) if len(values) else np.zeros(0)

"""One report: the comparison, its aggregates, calibrations and model-form findings, and the JSON form.

rep = make_report(table, models, mode=None, fit="auto", figures=True)
as_json(rep)   # {"verdict": [...], "findings": [...], "points": [...], "summary": {...}, "calibration": {...}, ...}

Reading order (HTML and Markdown alike): the verdict, the summary figure, the findings, then the tables.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labq.report.calibrate import AIR_PRIOR_SIGMA, Calibration, calibrate
from labq.report.compare import (
    MECHANISMS,
    Comparison,
    by_condition,
    by_sweep,
    compare,
    error_stats,
)
from labq.report.findings import ALPHA, Finding, FormTest, diagnose
from labq.report.inputs import MeasuredTable


@dataclass(frozen=True)
class Report:
    cmp: Comparison
    calibrations: list[Calibration]
    summary: dict[str, Any]
    sweeps: list[dict[str, Any]]
    conditions: list[dict[str, Any]]
    sources: list[str]
    models: dict[str, str]  # model key -> device name (for the header)
    figures: dict[str, bytes] = field(default_factory=dict)
    truth: dict[str, dict[str, float]] = field(default_factory=dict)  # simulation truth per device
    skipped: int = 0  # run-file points left out (failed, no Q)
    findings: list[Finding] = field(default_factory=list)
    form_tests: list[FormTest] = field(default_factory=list)


def make_report(
    table: MeasuredTable,
    models: Mapping[str, Any],
    *,
    mode: str | None = None,
    fit: str = "auto",
    figures: bool = True,
    truth: Mapping[str, Mapping[str, float]] | None = None,
    skipped: int = 0,
    air_prior_sigma: float | None = AIR_PRIOR_SIGMA,
) -> Report:
    """Compare, aggregate, calibrate and (optionally) draw."""
    cmp = compare(table, models, mode)
    calibrations = calibrate(cmp, models, fit, air_prior_sigma)
    findings, form_tests = diagnose(cmp, calibrations, models)
    rep = Report(
        cmp=cmp,
        calibrations=calibrations,
        summary=error_stats(cmp.error_percent),
        sweeps=by_sweep(cmp),
        conditions=by_condition(cmp),
        sources=list(dict.fromkeys(table.source.tolist())),
        models={k: getattr(m, "name", k) for k, m in models.items()},
        truth={d: dict(v) for d, v in (truth or {}).items()},
        skipped=skipped,
        findings=findings,
        form_tests=form_tests,
    )
    if figures:
        from labq.report.plots import make_figures

        rep.figures.update(make_figures(cmp, calibrations, models))
    return rep


def _number(value: float) -> float | None:
    """JSON has no NaN: unknown values are null."""
    return None if value is None or not math.isfinite(value) else float(value)


def point_rows(cmp: Comparison) -> list[dict[str, Any]]:
    """The per-point records of the JSON output."""
    t = cmp.table
    shares = np.column_stack([np.round(cmp.share_percent[m], 4) for m in MECHANISMS]).tolist() if len(cmp) else []
    columns = zip(
        t.device.tolist(),
        cmp.mode.tolist(),
        t.temperature_c.tolist(),
        t.pressure_pa.tolist(),
        t.package.tolist(),
        t.q.tolist(),
        t.q_sigma.tolist(),
        cmp.q_model.tolist(),
        cmp.model_sigma_log.tolist(),
        cmp.error_percent.tolist(),
        cmp.dominant.tolist(),
        cmp.sweep.tolist(),
        t.source.tolist(),
        shares,
        t.note.tolist(),
        strict=True,
    )
    return [
        {
            "device": d,
            "mode": m,
            "temperature_c": tc,
            "pressure_pa": p,
            "package": pk,
            "q_measured": q,
            "q_sigma": _number(qs),
            "q_model": qm,
            "q_model_band_95": [qm * math.exp(-1.959964 * sl), qm * math.exp(1.959964 * sl)],
            "error_percent": e,
            "dominant": dom,
            "sweep": sw,
            "source": src,
            "share_percent": dict(zip(MECHANISMS, sh, strict=True)),
            **({"note": note} if note else {}),
        }
        for d, m, tc, p, pk, q, qs, qm, sl, e, dom, sw, src, sh, note in columns
    ]


def truth_check(rep: Report, cal: Calibration) -> dict[str, Any]:
    """The simulation truth beside the fitted values, with z = (fitted − true)/σ (empty off simulation)."""
    truth = rep.truth.get(cal.device)
    if not truth:
        return {}
    seen = dict(truth)
    if "air_scale" in seen and seen.get("gauge_factor", 0) > 0:  # a gauge reading k·P: the fit sees s/k
        seen["air_scale_seen"] = seen["air_scale"] / seen["gauge_factor"]
    out: dict[str, Any] = {"truth": seen}
    for name, key, value, sigma in (
        ("extra_inverse_q", "extra_inverse_q", cal.extra_inverse_q, cal.extra_inverse_q_sigma),
        (
            "air_scale",
            "air_scale_seen" if "air_scale_seen" in seen else "air_scale",
            cal.air_scale,
            cal.air_scale_sigma,
        ),
    ):
        if name in cal.parameters and key in seen and sigma > 0:
            out[f"{name}_z"] = (value - seen[key]) / sigma
    return out


def _clean(obj: Any) -> Any:
    if isinstance(obj, float):
        return _number(obj)
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    return obj


def verdict(rep: Report) -> list[str]:
    """The answer first: how far the model is off, whether calibration closes it, where its form is wrong."""
    s, cmp = rep.summary, rep.cmp
    n_devices = len(set(cmp.table.device.tolist()))
    lines = [
        f"The model predicts {s['n']} measured points of {n_devices} device(s) with errors up to "
        f"{s['max_abs_error_percent']:.0f} % (RMS {s['rms_error_percent']:.1f} %, "
        f"mean {s['mean_error_percent']:+.1f} %)."
    ]
    outside = _outside_band(cmp)
    has_band = bool(np.any(cmp.model_sigma_log > 0))
    if has_band:
        lines.append(
            f"{outside} of {len(cmp)} points lie outside the model's 95 % band from the device tolerances: "
            + ("the model's inputs cannot explain them." if outside else "its inputs' tolerances cover them.")
        )
    if rep.calibrations:
        before = np.sqrt(np.mean([c.rms_before_percent**2 for c in rep.calibrations]))
        after = np.sqrt(np.mean([c.rms_after_percent**2 for c in rep.calibrations]))
        lines.append(
            f"Calibrating an extra loss and the gas damping per device brings the RMS error from {before:.1f} % "
            f"to {after:.1f} %."
        )
    form = [f for f in rep.findings if f.kind not in ("extra_loss", "gas_scale")]
    if form:
        named = ", ".join(
            f"{f.kind} ({f.device}, {f.mode}, " + ("no p-value" if f.p_value is None else f"p = {f.p_value:.2g}") + ")"
            for f in form
        )
        lines.append(f"Where the model's form is wrong: {named}. The findings below give the evidence.")
    else:
        tested = sorted({t.kind for t in rep.form_tests if t.p_value is not None})
        lines.append(
            "No model-form finding: after calibration the residuals show no structure at p < "
            f"{ALPHA:g}" + (f" (tested: {', '.join(tested)})." if tested else " (too few points to test any).")
        )
    return lines


def _outside_band(cmp: Comparison) -> int:
    if not len(cmp):
        return 0
    z = np.abs(np.log(cmp.table.q / cmp.q_model))
    return int(np.sum((cmp.model_sigma_log > 0) & (z > 1.959964 * cmp.model_sigma_log)))


def as_json(rep: Report) -> dict[str, Any]:
    """The report as JSON-ready data: verdict, findings, points, summary, sweeps, conditions, calibration."""
    return {
        "verdict": verdict(rep),
        "findings": [_clean(f.as_dict()) for f in rep.findings],
        "model_form_tests": [_clean(t.as_dict()) for t in rep.form_tests],
        "points": point_rows(rep.cmp),
        "summary": _clean({**rep.summary, "skipped": rep.skipped}),
        "sweeps": _clean(rep.sweeps),
        "conditions": _clean(rep.conditions),
        "calibration": {
            "model": "1/Q = 1/Q_intrinsic + air_scale/Q_air + extra_inverse_q, least squares in log Q",
            "devices": [_clean({**c.as_dict(), **truth_check(rep, c)}) for c in rep.calibrations],
        },
        "sources": rep.sources,
    }

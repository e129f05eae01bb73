"""The report's tables in reading order (findings, calibration, simulation truth, then the errors per
sweep, condition and point): what both the HTML and the Markdown renderers draw."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from labq.report.compare import MECHANISMS, format_pressure
from labq.report.document import Report, truth_check
from labq.report.findings import ALPHA


def _notes(note: np.ndarray) -> dict[str, int]:
    texts, counts = np.unique(note[note != ""].astype(str), return_counts=True) if len(note) else ([], [])
    return dict(zip(list(texts), [int(c) for c in counts], strict=True))


@dataclass(frozen=True)
class Section:
    """A titled table with notes: what both the Markdown and the HTML renderers draw."""

    title: str
    header: tuple[str, ...]
    rows: list[tuple[str, ...]]
    notes: tuple[str, ...] = ()


def _q(value: float) -> str:
    return "–" if not math.isfinite(value) else f"{value:,.0f}" if abs(value) >= 100 else f"{value:.3g}"


def _pct(value: float) -> str:
    return "–" if not math.isfinite(value) else f"{value:+.1f}"


def _shares(shares: Mapping[str, float]) -> str:
    return " / ".join(f"{shares[m]:.1f}" for m in MECHANISMS)


def sections(rep: Report, max_points: int = 50) -> list[Section]:
    """The report's tables, in reading order; the per-point table stops after `max_points` rows."""
    s = rep.summary
    out = [
        Section(
            "Summary",
            ("points", "largest |error| (%)", "mean error (%)", "RMS error (%)"),
            [
                (
                    str(s["n"]),
                    f"{s['max_abs_error_percent']:.1f}",
                    _pct(s["mean_error_percent"]),
                    f"{s['rms_error_percent']:.1f}",
                )
            ],
            (
                "error = 100·(measured − model)/model, at the measured temperature and pressure",
                *(
                    [f"{rep.skipped} run-file points left out (failed, no Q, or no measured condition)"]
                    if rep.skipped
                    else []
                ),
                *(f"{n} points: {text}" for text, n in _notes(rep.cmp.table.note).items()),
            ),
        )
    ]
    out.append(
        Section(
            "Per sweep",
            ("sweep", "points", "largest |error| (%)", "mean error (%)", "RMS error (%)"),
            [
                (
                    w["sweep"],
                    str(w["n"]),
                    f"{w['max_abs_error_percent']:.1f}",
                    _pct(w["mean_error_percent"]),
                    f"{w['rms_error_percent']:.1f}",
                )
                for w in rep.sweeps
            ],
        )
    )
    out.append(
        Section(
            "Per condition (mean ± standard deviation across devices)",
            (
                "sweep",
                "T (°C)",
                "P (Pa)",
                "devices",
                "Q measured",
                "Q model",
                "error (%)",
                "dominant",
                "shares (%) " + "/".join(MECHANISMS),
            ),
            [
                (
                    c["sweep"],
                    f"{c['temperature_c']:.1f}",
                    format_pressure(c["pressure_pa"], unit=False),
                    str(c["n_devices"]),
                    f"{_q(c['q_measured_mean'])} ± {_q(c['q_measured_std'])}",
                    _q(c["q_model"]),
                    _pct(c["error_percent"]),
                    c["dominant"],
                    _shares(c["share_percent"]),
                )
                for c in rep.conditions
            ],
            (
                "± is the standard deviation across devices; with one device, across its repeats; with one point, "
                "its q_sigma",
            ),
        )
    )
    cmp, t = rep.cmp, rep.cmp.table
    n_show = min(len(cmp), max_points)
    point_notes = () if n_show == len(cmp) else (f"first {n_show} of {len(cmp)} points; all are in the JSON",)
    out.append(
        Section(
            "Points",
            (
                "device",
                "mode",
                "T (°C)",
                "P (Pa)",
                "package",
                "Q measured ± σ",
                "Q model",
                "error (%)",
                "dominant",
                "shares (%) " + "/".join(MECHANISMS),
            ),
            [
                (
                    str(t.device[i]),
                    str(cmp.mode[i]),
                    f"{t.temperature_c[i]:.2f}",
                    format_pressure(t.pressure_pa[i], unit=False),
                    str(t.package[i]),
                    f"{_q(t.q[i])} ± {_q(t.q_sigma[i])}",
                    _q(cmp.q_model[i]),
                    _pct(cmp.error_percent[i]),
                    str(cmp.dominant[i]),
                    _shares({m: cmp.share_percent[m][i] for m in MECHANISMS}),
                )
                for i in range(n_show)
            ],
            point_notes,
        )
    )
    cal_rows, notes = [], []
    for c in rep.calibrations:
        extra = f"{c.extra_inverse_q:.3g} ± {c.extra_inverse_q_sigma:.2g}" if "extra_inverse_q" in c.parameters else "–"
        air = f"{c.air_scale:.3g} ± {c.air_scale_sigma:.2g}" if "air_scale" in c.parameters else "–"
        cal_rows.append(
            (
                c.device,
                c.mode,
                str(c.n),
                extra,
                air,
                f"{c.rms_before_percent:.1f} → {c.rms_after_percent:.1f}",
                f"{c.p_value:.2g}",
                c.sigma_from,
            )
        )
        notes.extend(f"{c.device}: {d}" for d in c.diagnosis)
    details = out
    out = [_findings_section(rep)]
    out.append(
        Section(
            "Calibration (least squares in log Q: 1/Q = 1/Q_intrinsic + s/Q_air + x)",
            (
                "device",
                "mode",
                "points",
                "extra loss x = 1/Q",
                "air scale s",
                "RMS error (%) model → calibrated",
                "F-test p",
                "uncertainty from",
            ),
            cal_rows,
            tuple(notes) or ("no calibration (fewer points than parameters, or --fit none)",),
        )
    )
    if rep.truth:
        out.append(_truth_section(rep))
    return out + details


def _findings_section(rep: Report) -> Section:
    rows = [
        (f.kind, f.device, f.mode, "–" if f.p_value is None else f"{f.p_value:.2g}", f.detail) for f in rep.findings
    ]
    tests = [t for t in rep.form_tests if t.kind in ("temperature", "pressure_shape", "amplitude_dependence")]
    tested = "; ".join(
        f"{t.device} {t.mode} {t.kind}: " + ("no dof left" if t.p_value is None else f"p = {t.p_value:.2g}")
        for t in tests
    )
    return Section(
        "Findings: where the model's form is wrong",
        ("kind", "device", "mode", "p", "evidence and likely mechanism"),
        rows,
        (
            f"listed: p < {ALPHA:g}, or an effect the data show but leave no degree of freedom to test; "
            "extra_loss and gas_scale are what the calibration absorbs, the other kinds are what it cannot "
            "(docs/report.md#findings)",
            *([f"tests run: {tested}"] if tested else ["no model-form test possible with these points"]),
        ),
    )


def _truth_section(rep: Report) -> Section:
    rows = []
    for c in rep.calibrations:
        check = truth_check(rep, c)
        if not check:
            continue
        t = check["truth"]
        cells = [c.device]
        for name, value, sigma in (
            ("extra_inverse_q", c.extra_inverse_q, c.extra_inverse_q_sigma),
            ("air_scale", c.air_scale, c.air_scale_sigma),
        ):
            true = t.get("air_scale_seen", t.get(name, math.nan)) if name == "air_scale" else t.get(name, math.nan)
            z = check.get(f"{name}_z")
            fitted = f"{value:.3g} ± {sigma:.2g}" if name in c.parameters else "not fitted"
            cells += [f"{true:.3g}", fitted, "–" if z is None else f"{z:+.1f}"]
        rows.append(tuple(cells))
    return Section(
        "Simulation truth (hidden deviations of each simulated device)",
        ("device", "true extra 1/Q", "fitted", "z", "true air scale", "fitted", "z"),
        rows,
        (
            "z = (fitted − true)/σ; |z| ≤ 2 recovers the truth within twice the stated uncertainty",
            "the fitted air scale also absorbs the pressure gauge's calibration error (hidden in the simulation "
            "too): a gauge reading k·P scales it by 1/k, so the true air scale shown is the device's own over the "
            "median k of its points (free-molecular; labq/report/calibrate.py)",
        ),
    )

"""The report's figures as PNG bytes (matplotlib's Agg canvas, no pyplot, no display).

    figures = make_figures(cmp, calibrations, models)   # {"summary": b"\\x89PNG...", ...}

Points are drawn per device and condition (mean ± standard deviation of repeats, else ± q_sigma), so a
report over 1e5 points draws a few hundred markers; residual plots draw at most `MAX_SCATTER` points.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from labq.plotting import q_axes
from labq.report.calibrate import Calibration, calibrated_q, mechanisms_with_extra
from labq.report.compare import MECHANISMS, Comparison, by_condition, cluster, format_pressure

FIGURE_NAMES = ("summary", "residuals", "loss_budget")
MAX_PANELS = 6  # sweeps drawn (the ones with most points), each in its own panel
MAX_SCATTER = 4000
MAX_BARS = 40
_CURVE_POINTS = 120


def make_figures(cmp: Comparison, calibrations: Sequence[Calibration], models: Mapping[str, Any]) -> dict[str, bytes]:
    """Every figure of the report, by name (see FIGURE_NAMES)."""
    sweeps = sweep_panels(cmp)
    return {
        "summary": _png(_summary(cmp, calibrations, models, sweeps)),
        "residuals": _png(_residuals(cmp, calibrations, models, sweeps)),
        "loss_budget": _png(_loss_budget(cmp, calibrations)),
    }


def _figure(width: float = 7.5, height: float = 4.5) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=100, layout="constrained")


def _png(fig: Any) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _device_points(
    cmp: Comparison, rows: np.ndarray
) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per device: condition temperatures, pressures, mean Q and error bar over `rows`."""
    table = cmp.table
    out = []
    for device in dict.fromkeys(table.device[rows]):
        r = rows[table.device[rows] == device]
        cond, inv = np.unique(cmp.condition[r], return_inverse=True)
        inv = inv.ravel()
        n = np.bincount(inv)
        q_mean = np.bincount(inv, table.q[r]) / n
        var = np.bincount(inv, (table.q[r] - q_mean[inv]) ** 2) / np.maximum(n - 1, 1)
        sigma = np.where(n > 1, np.sqrt(var), np.bincount(inv, np.nan_to_num(table.q_sigma[r])) / n)
        first = np.zeros(len(cond), dtype=int)
        first[inv[::-1]] = r[::-1]
        out.append((str(device), cmp.temperature_group_c[first], cmp.pressure_group_pa[first], q_mean, sigma))
    return out


def sweep_panels(cmp: Comparison) -> list[tuple[str, str, np.ndarray]]:
    """(title, axis, rows) per sweep: rows at one (model, mode, package) and one value of the other
    condition, along the axis that varies; a lone condition is drawn against pressure. Largest first."""
    table = cmp.table
    t_label = cluster(cmp.temperature_group_c, 1.0)
    p_label = cluster(np.log(cmp.pressure_group_pa), math.log1p(0.15)) if len(cmp) else t_label
    panels = []
    for axis, fixed in (("temperature", p_label), ("pressure", t_label)):
        along = t_label if axis == "temperature" else p_label
        groups: dict[tuple[Any, ...], list[int]] = {}
        for i, combo in enumerate(zip(table.model_key, cmp.mode, table.package, fixed, strict=True)):
            groups.setdefault(combo, []).append(i)
        for (_, mode, package, _), idx in groups.items():
            rows = np.array(idx)
            if len(np.unique(along[rows])) < 2:
                continue
            if axis == "temperature":
                at = format_pressure(float(np.exp(np.mean(np.log(cmp.pressure_group_pa[rows])))))
            else:
                at = f"{float(np.mean(cmp.temperature_group_c[rows])) + 0.0:.0f} °C"
            panels.append((f"{mode}, {package}, {at}", axis, rows))
    covered = np.zeros(len(cmp), dtype=bool)
    for _, _, rows in panels:
        covered[rows] = True
    if not covered.all():  # lone conditions: one panel against pressure per (model, mode, package)
        rest: dict[tuple[Any, ...], list[int]] = {}
        for i in np.flatnonzero(~covered):
            rest.setdefault((table.model_key[i], cmp.mode[i], table.package[i]), []).append(int(i))
        panels += [(f"{mode}, {package}", "pressure", np.array(idx)) for (_, mode, package), idx in rest.items()]
    return _diverse(panels)


def _diverse(panels: list[tuple[str, str, np.ndarray]]) -> list[tuple[str, str, np.ndarray]]:
    """The largest sweeps, taken in turn from each kind (axis, package), so that a grid of 11 pressure
    sweeps does not crowd out the temperature sweeps; at most MAX_PANELS."""
    kinds: dict[tuple[str, str], list[tuple[str, str, np.ndarray]]] = {}
    for panel in sorted(panels, key=lambda g: -len(g[2])):
        kinds.setdefault((panel[1], panel[0].split(", ")[1]), []).append(panel)
    out: list[tuple[str, str, np.ndarray]] = []
    while len(out) < MAX_PANELS and any(kinds.values()):
        for queue in kinds.values():
            if queue and len(out) < MAX_PANELS:
                out.append(queue.pop(0))
    return out


def _grid(n: int, width: float, height: float) -> tuple[Any, list[Any]]:
    cols = 1 if n == 1 else 2
    rows = max(1, math.ceil(n / cols))
    fig = _figure(width, height * rows)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel().tolist()
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, axes[: max(n, 1)]


def _curve_grid(cmp: Comparison, rows: np.ndarray, axis: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, T and P along the panel's axis, padded around the points."""
    t_fixed = float(np.mean(cmp.temperature_group_c[rows]))
    p_fixed = float(np.exp(np.mean(np.log(cmp.pressure_group_pa[rows]))))
    if axis == "temperature":
        lo, hi = float(cmp.table.temperature_c[rows].min()), float(cmp.table.temperature_c[rows].max())
        pad = max(5.0, 0.1 * (hi - lo))
        x = np.linspace(lo - pad, hi + pad, _CURVE_POINTS)
        return x, x, np.full_like(x, p_fixed)
    lo, hi = float(cmp.table.pressure_pa[rows].min()), float(cmp.table.pressure_pa[rows].max())
    x = np.geomspace(lo / 3.0, hi * 3.0, _CURVE_POINTS)
    return x, np.full_like(x, t_fixed), x


def _summary(
    cmp: Comparison,
    calibrations: Sequence[Calibration],
    models: Mapping[str, Any],
    panels: list[tuple[str, str, np.ndarray]],
) -> Any:
    """Measured Q against the model with its 95 % band, one panel per sweep, and the calibrated model."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from labq.model import prediction_band

    fig, axes = _grid(len(panels), 10.0, 3.6)
    if not panels:
        axes[0].text(0.5, 0.5, "no points", ha="center", transform=axes[0].transAxes)
    cal_by_device = {(c.device, c.mode): c for c in calibrations}
    devices = list(dict.fromkeys(cmp.table.device.tolist()))
    marker_of = dict(zip(devices, _markers(), strict=False))
    color_of = dict(zip(devices, _palette(), strict=False))
    for ax, (title, axis, rows) in zip(axes, panels, strict=False):
        q_axes(ax, axis)
        ax.grid(False, which="minor")  # minor log gridlines cost more to lay out than they tell
        i0 = rows[0]
        key, mode, package = cmp.table.model_key[i0], cmp.mode[i0], cmp.table.package[i0]
        model = models[key]
        x, t_grid, p_grid = _curve_grid(cmp, rows, axis)
        band = prediction_band(model, mode, t_grid, p_grid, package)
        ax.fill_between(x, band.low, band.high, color="0.6", alpha=0.35, lw=0)
        ax.plot(x, band.q, color="k", lw=1.5)
        for device, t, p, q_mean, sigma in _device_points(cmp, rows):
            xs = t if axis == "temperature" else p
            yerr = np.where(np.isfinite(sigma), sigma, 0.0)
            color = color_of.get(device, "C0")
            ax.errorbar(xs, q_mean, yerr=yerr, fmt=marker_of.get(device, "o"), color=color, ms=5, capsize=3, ls="none")
            cal = cal_by_device.get((device, mode))
            if cal is not None:
                q_cal = calibrated_q(model, mode, t_grid, p_grid, package, cal.extra_inverse_q, cal.air_scale)
                ax.plot(x, q_cal, color=color, lw=1, ls="--")
        shown = cmp.table.q[rows]
        if axis == "temperature" and shown.max() < 3 * shown.min():
            ax.set_yscale("linear")
        ax.set_title(title, fontsize=9)
    handles = [Line2D([], [], color="k", lw=1.5), Patch(color="0.6", alpha=0.35)]
    labels = ["model", "model, 95 % band (device tolerances)"]
    if calibrations:
        handles.append(Line2D([], [], color="0.3", lw=1, ls="--"))
        labels.append("calibrated, per device")
    for device in devices[:8]:
        handles.append(Line2D([], [], color=color_of[device], marker=marker_of[device], ls="none"))
        labels.append(f"measured: {device}")
    fig.legend(handles, labels, loc="outside lower center", ncols=min(4, len(labels)), fontsize=8)
    return fig


def _decimate(n: int) -> np.ndarray:
    if n <= MAX_SCATTER:
        return np.arange(n)
    return np.linspace(0, n - 1, MAX_SCATTER).astype(int)


def _residuals(
    cmp: Comparison,
    calibrations: Sequence[Calibration],
    models: Mapping[str, Any],
    panels: list[tuple[str, str, np.ndarray]],
) -> Any:
    """Signed error 100·(measured − model)/model per sweep, against the sweep's own axis, before and after
    the calibration, with the model's 95 % band as a grey zone (a point of one sweep is in its panel only)."""
    from labq.model import prediction_band

    fig, axes = _grid(len(panels), 10.0, 3.0)
    after = np.full(len(cmp), np.nan)
    for cal in calibrations:
        after[cal.index] = cal.error_after_percent
    for ax, (title, axis, rows) in zip(axes, panels, strict=False):
        keep = rows[_decimate(len(rows))]
        x = cmp.table.temperature_c if axis == "temperature" else cmp.table.pressure_pa
        i0 = rows[0]
        grid, t_grid, p_grid = _curve_grid(cmp, rows, axis)
        band = prediction_band(models[cmp.table.model_key[i0]], cmp.mode[i0], t_grid, p_grid, cmp.table.package[i0])
        ax.fill_between(
            grid, 100.0 * (band.low / band.q - 1.0), 100.0 * (band.high / band.q - 1.0), color="0.6", alpha=0.3, lw=0
        )
        ax.axhline(0.0, color="0.4", lw=0.8)
        ax.plot(x[keep], cmp.error_percent[keep], "o", ms=4, color="C3", label="model")
        if np.isfinite(after[keep]).any():
            ax.plot(x[keep], after[keep], "x", ms=5, color="C0", label="calibrated")
        ax.set_xlabel("temperature (°C)" if axis == "temperature" else "pressure (Pa)")
        if axis == "pressure":
            ax.set_xscale("log")
        ax.set_ylabel("error (%)")
        ax.set_title(title, fontsize=9)
        ax.grid(True, alpha=0.3)
    if panels:
        axes[0].legend(fontsize=8)
    fig.suptitle("Residuals per sweep: 100·(measured − model)/model; grey: the model's 95 % band", fontsize=10)
    return fig


def _loss_budget(cmp: Comparison, calibrations: Sequence[Calibration]) -> Any:
    """Stacked shares of 1/Q per condition: the model, and (if calibrated) the calibrated budget."""
    rows = by_condition(cmp)
    if len(rows) > MAX_BARS:
        rows = [rows[int(k)] for k in np.linspace(0, len(rows) - 1, MAX_BARS)]
    panels = 2 if calibrations else 1
    fig = _figure(9.0, 3.2 * panels + 1.0)
    axes = np.atleast_1d(fig.subplots(panels, 1))
    labels = [f"{r['package']} {r['temperature_c']:.0f}°C {format_pressure(r['pressure_pa'])}" for r in rows]
    x = np.arange(len(rows))
    bottom = np.zeros(len(rows))
    for k, m in enumerate(MECHANISMS):
        share = np.array([r["share_percent"][m] for r in rows])
        axes[0].bar(x, share, bottom=bottom, color=f"C{k}", label=m)
        bottom += share
    axes[0].set_title("model loss budget: share of 1/Q (%)", fontsize=9)
    if calibrations:
        cal = max(calibrations, key=lambda c: (len(np.unique(cmp.condition[c.index])), -c.p_value))
        shares = mechanisms_with_extra(cmp, cal)
        cond = cmp.condition[cal.index]
        uniq, inv = np.unique(cond, return_inverse=True)
        inv = inv.ravel()
        first_row = np.zeros(len(uniq), dtype=int)
        first_row[inv[::-1]] = np.arange(len(inv))[::-1]
        t_first = cmp.temperature_group_c[cal.index][first_row]
        order = np.lexsort((cmp.pressure_group_pa[cal.index][first_row], cluster(t_first, 1.0)))
        if len(order) > MAX_BARS:
            order = order[np.linspace(0, len(order) - 1, MAX_BARS).astype(int)]
        bottom2 = np.zeros(len(order))
        names = [*MECHANISMS, "extra"]
        for k, m in enumerate(names):
            share = (np.bincount(inv, shares[m]) / np.bincount(inv))[order]
            axes[1].bar(np.arange(len(order)), share, bottom=bottom2, color=f"C{k}", label=m)
            bottom2 += share
        cal_labels = [
            f"{cmp.table.package[i]} {cmp.temperature_group_c[i]:.0f}°C {format_pressure(cmp.pressure_group_pa[i])}"
            for i in cal.index[first_row[order]]
        ]
        axes[1].set_xticks(np.arange(len(order)), cal_labels, rotation=60, ha="right", fontsize=7)
        axes[1].set_title(f"calibrated loss budget of {cal.device} (with the fitted extra loss)", fontsize=9)
        axes[1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    axes[0].set_xticks(x, labels, rotation=60, ha="right", fontsize=7)
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    for ax in axes:
        ax.set_ylim(0, 100)
    return fig


def _markers() -> list[str]:
    return list("osD^v<>ph*") * 10


def _palette() -> list[str]:
    return [f"C{k}" for k in range(10)] * 10

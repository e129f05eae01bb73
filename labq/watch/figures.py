"""The watch page's figures as SVG (matplotlib's Figure without pyplot, so any thread may draw one).

    models = RunModels.of(run.metadata)          # each DUT's recorded device file, package, sealing pressure
    conditions_svg(run)                          # chamber and device temperature, pressure, over lab time
    q_svg(run, models)                           # Q measured so far against the model over the planned sweep

Lab time runs on across writer sessions: each point sits at the lab time its run had spent when it was
stored (the sum of the stored points' durations), so a resumed run's clock restarting at zero does not
fold the plot back.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from labq.plotting import q_axes

if TYPE_CHECKING:
    import pandas as pd

    from labq.model import Device
    from labq.store import Run, RunMetadata

_CURVE_POINTS = 120
STATUS_STYLE = {"ok": ("o", "full"), "flagged": ("s", "none")}  # marker and fill; failed points have no Q


def prediction_band(
    device: Device, mode: str, temperature_c: np.ndarray, pressure_pa: np.ndarray, package: str
) -> tuple[np.ndarray, np.ndarray] | None:
    """The model's prediction band along a curve (low and high Q), drawn around it when there is one.

    None for now: the band comes from the device file's tolerances once the model propagates them;
    this is the one place the page asks for it.
    """
    return None


@dataclass(frozen=True)
class Dut:
    device: Device
    package: str
    pressure_pa: float | None  # a sealed package's sealing pressure (what `budget` takes for "sealed")
    text: str  # the recorded device file: DUTs that share one (and package and pressure) share a curve


@dataclass(frozen=True)
class RunModels:
    """The device model of each DUT of a run, as recorded in its file (parsed once)."""

    duts: dict[str, Dut]
    problem: str = ""  # why a DUT has no model (its recorded device file or bench does not read)

    @classmethod
    def of(cls, metadata: RunMetadata, source: str = "run file") -> RunModels:
        from labq.bench import parse_bench
        from labq.errors import LabqError
        from labq.model import parse_device, sealing_pressure_pa

        try:
            bench = parse_bench(metadata.bench_text, f"{source}: recorded bench", recorded=True)
            duts = {}
            for name, text in metadata.device_texts.items():
                device = parse_device(text, f"{source}: recorded device file of {name}")
                spec = bench.duts.get(name)
                package = spec.package if spec is not None else "open"
                sealing = sealing_pressure_pa(device, spec.sealing_pressure_pa if spec else None)
                duts[name] = Dut(device, package, sealing if package == "sealed" else None, text)
        except LabqError as exc:
            return cls({}, str(exc))
        return cls(duts)


def sweep_axis(plan: list[dict[str, Any]]) -> str:
    """ "pressure" when the plan sets more than one pressure (and fewer temperatures), else "temperature"."""

    def distinct(key: str) -> int:
        return len({p.get(key) for p in plan if _finite(p.get(key))})

    return "pressure" if distinct("pressure_pa_set") > max(distinct("temperature_c_set"), 1) else "temperature"


def lab_hours(points: pd.DataFrame) -> np.ndarray:
    """Each point's place on the run's lab-time axis, in hours (see the module's docstring)."""
    duration = (points["time_end_s"] - points["time_start_s"]).to_numpy(dtype=float)
    return np.cumsum(np.nan_to_num(np.maximum(duration, 0.0))) / 3600.0


def conditions_svg(run: Run) -> bytes:
    """Chamber and device temperature (top) and pressure (bottom) at each stored point, over lab time."""
    fig = _figure(7.5, 4.6)
    top, bottom = fig.subplots(2, 1, sharex=True)
    pts = run.points
    hours = lab_hours(pts)
    truth = _truth(run, "device_temperature_c", pts)
    top.step(hours, pts["temperature_c_set"], where="pre", color="0.6", lw=1, label="chamber setpoint")
    top.plot(hours, pts["temperature_c"], "o-", color="C0", ms=3, lw=1, label="chamber (measured)")
    if np.isfinite(pts["device_temperature_c"].to_numpy(dtype=float)).any():
        top.plot(hours, pts["device_temperature_c"], "^-", color="C3", ms=3, lw=1, label="device (measured)")
    elif np.isfinite(truth).any():
        top.plot(hours, truth, "^--", color="C3", ms=3, lw=1, label="device (simulation truth)")
    top.set_ylabel("temperature (°C)")
    pressure = pts["pressure_pa"].to_numpy(dtype=float)
    if (pressure > 0).any():
        bottom.step(hours, pts["pressure_pa_set"], where="pre", color="0.6", lw=1, label="setpoint")
        bottom.plot(hours, np.where(pressure > 0, pressure, np.nan), "o-", color="C2", ms=3, lw=1, label="gauge")
        _log_if_wide(bottom, pressure)
    else:
        gas = _truth(run, "gas_pressure_pa", pts)
        if (gas > 0).any():
            bottom.plot(hours, gas, "^--", color="C2", ms=3, lw=1, label="package gas (simulation truth)")
            _log_if_wide(bottom, gas)
        bottom.text(
            0.99,
            0.04,
            "no gauge reading: sealed packages keep their own gas",
            ha="right",
            va="bottom",
            fontsize=7,
            color="0.4",
            transform=bottom.transAxes,
        )
    bottom.set_ylabel("pressure (Pa)")
    bottom.set_xlabel("lab time into the run (h)")
    for ax in (top, bottom):
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best")
    if not len(pts):
        top.text(0.5, 0.5, "no point stored yet", ha="center", va="center", transform=top.transAxes)
    top.set_title("conditions at each stored point", fontsize=9)
    return _svg(fig)


def q_svg(run: Run, models: RunModels) -> bytes:
    """Q measured so far (± σ; hollow: flagged) per DUT/mode, and the model over the whole planned sweep
    (one curve per distinct device file, mode, package and condition)."""
    from labq.model import budget

    plan = run.metadata.plan
    axis = sweep_axis(plan)
    fig = _figure(7.5, 4.6)
    ax = fig.add_subplot()
    q_axes(ax, axis)
    pts = run.points
    groups = dict.fromkeys((str(p.get("dut")), str(p.get("mode"))) for p in plan)
    curves: dict[tuple[Any, ...], tuple[np.ndarray, np.ndarray, Dut, str, list[str]]] = {}
    for (dut, mode), color in zip(groups, _colors(), strict=False):
        mine = [p for p in plan if p.get("dut") == dut and p.get("mode") == mode]
        rows = pts[(pts["device"] == dut) & (pts["mode"] == mode)]
        model = models.duts.get(dut)
        if model is not None and mode in model.device.modes and mine:
            x, t, p = _model_grid(axis, mine, rows, model)
            key = (model.text, mode, model.package, float(t[0]) if axis == "pressure" else float(p[0]))
            curves.setdefault(key, (x, np.stack([t, p]), model, mode, []))[4].append(dut)
        for status, (marker, fill) in STATUS_STYLE.items():
            got = rows[(rows["status"] == status) & (rows["q"] > 0)]
            if len(got):
                ax.errorbar(
                    _measured_x(axis, got),
                    got["q"],
                    yerr=np.nan_to_num(got["q_sigma"].to_numpy(float)),
                    fmt=marker,
                    fillstyle=fill,
                    color=color,
                    ms=5,
                    capsize=2,
                    ls="none",
                    label=f"{dut}/{mode} ({status})",
                )
    for (x, (t, p), model, mode, duts), style in zip(curves.values(), ("-", "--", ":", "-."), strict=False):
        q = np.broadcast_to(np.asarray(budget(model.device, mode, t, p, model.package).q["total"]), x.shape)
        ax.plot(x, q, color="0.2", lw=1.2, ls=style, label=f"model {model.device.name}/{mode}: {', '.join(duts)}")
        band = prediction_band(model.device, mode, t, p, model.package)
        if band is not None:
            ax.fill_between(x, band[0], band[1], color="0.5", alpha=0.2, lw=0)
    failed = int((pts["status"] == "failed").sum())
    if failed:
        ax.text(0.01, 0.01, f"{failed} failed point(s): no Q", transform=ax.transAxes, fontsize=8, color="C3")
    if models.problem:
        ax.text(0.01, 0.95, f"no model: {models.problem}"[:120], transform=ax.transAxes, fontsize=7, color="C3")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title(f"Q versus {axis}: measured so far (filled ok, hollow flagged), model in grey", fontsize=9)
    return _svg(fig)


def _model_grid(
    axis: str, plan: list[dict[str, Any]], rows: pd.DataFrame, model: Dut
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The curve's x and its temperatures and pressures: the planned range, a little beyond the ends."""
    key, other = ("pressure_pa_set", "temperature_c_set")
    if axis == "temperature":
        key, other = other, key
    setpoints = [float(p[key]) for p in plan if _finite(p.get(key))]
    fixed = [float(p[other]) for p in plan if _finite(p.get(other))]
    if axis == "pressure":
        lo, hi = (min(setpoints), max(setpoints)) if setpoints else (1.0, 1000.0)
        x = np.geomspace(lo / 2.0, hi * 2.0, _CURVE_POINTS)
        measured_t = rows["temperature_c"].to_numpy(dtype=float)
        t_fixed = fixed[0] if fixed else _mean(measured_t, 20.0)
        return x, np.full_like(x, t_fixed), x
    lo, hi = (min(setpoints), max(setpoints)) if setpoints else (20.0, 20.0)
    pad = max(5.0, 0.05 * (hi - lo))
    x = np.linspace(lo - pad, hi + pad, _CURVE_POINTS)
    if model.package == "sealed":
        p_fixed = model.pressure_pa
    else:
        p_fixed = fixed[0] if fixed else _mean(rows["pressure_pa"].to_numpy(dtype=float), 101325.0)
    return x, x, np.full_like(x, p_fixed)


def _measured_x(axis: str, rows: pd.DataFrame) -> np.ndarray:
    """Measured temperature or pressure, the setpoint where the measurement is missing."""
    name = "pressure_pa" if axis == "pressure" else "temperature_c"
    measured = rows[name].to_numpy(dtype=float)
    return np.where(
        np.isfinite(measured) & ((measured > 0) | (axis != "pressure")),
        measured,
        rows[name + "_set"].to_numpy(dtype=float),
    )


def _truth(run: Run, quantity: str, pts: pd.DataFrame) -> np.ndarray:
    """A simulation-truth quantity per stored point (NaN where none: a real bench)."""
    table = run.truth_table
    values = dict(
        zip(
            table["point_index"][table["quantity"] == quantity],
            table["value"][table["quantity"] == quantity],
            strict=True,
        )
    )
    return np.array([values.get(int(i), math.nan) for i in pts["index"]], dtype=float)


def _log_if_wide(ax: Any, values: np.ndarray) -> None:
    """A log axis for values spanning more than a decade (a linear one reads better within one)."""
    positive = values[values > 0]
    if len(positive) and positive.max() > 10 * positive.min():
        ax.set_yscale("log")


def _mean(values: np.ndarray, default: float) -> float:
    finite = values[np.isfinite(values)]
    return float(np.mean(finite)) if len(finite) else default


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and math.isfinite(value)


def _colors() -> list[str]:
    return [f"C{i}" for i in range(10)] * 10


def _figure(width: float, height: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=100, layout="constrained")


def _svg(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="svg", metadata=dict.fromkeys(("Creator", "Date", "Format", "Type")))  # no RDF block
    return buf.getvalue()

"""`labq model`: the loss budget at one condition (`budget`) or along a temperature or pressure axis
(`curve`), from a device file. Thin: parse and check options, call `labq.model`, print."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from labq.errors import InputError

app = typer.Typer(help="The Q loss-budget model: budget at one condition, curves over T or P.", no_args_is_help=True)

MECHANISMS = ("thermoelastic", "anchor", "surface", "akhiezer", "air")
ABSOLUTE_ZERO_C = -273.15

DeviceOpt = typer.Option(..., "--device", help="Device file (TOML), or a built-in one by name: mcvg_2018.")
ModeOpt = typer.Option("drive", "--mode", help="Mode name in the device file.")
PackageOpt = typer.Option(
    "open", "--package", help="open: gas at the gauge's P and chamber's T; sealed: density fixed at sealing."
)
CsvOpt = typer.Option(None, "--csv", help="Write the curve as CSV to this file.")
PlotOpt = typer.Option(None, "--plot", help="Plot each mechanism and the total (PNG).")
BandOpt = typer.Option(
    None, "--band", help="Prediction band of Q_tot at this level in % (e.g. 95), from the device's [tolerances]."
)


def _band_level(band: float | None) -> float | None:
    if band is None:
        return None
    if not (math.isfinite(band) and 0.0 < band < 100.0):
        raise InputError("--band", f"must be a level between 0 and 100 (%), not {band:g}")
    return band / 100.0


def _band_note(dev, mode: str, level: float) -> str:
    """Where the band comes from, in one line."""
    from labq.model.band import relevant_tolerances

    n = len(relevant_tolerances(dev, mode))
    if not n:
        return f"band {100 * level:g} %: none (the device file gives no [tolerances] for mode {mode!r})"
    return f"band {100 * level:g} %: {n} input tolerances of the device file, linearised in ln Q"


def parse_values(text: str, option: str) -> list[float]:
    """`-40:60:5` (inclusive), `0.01:3000:log50` (50 log-spaced points), `0.017,1,10`, or one number."""
    from labq.ranges import RangeError, parse_range

    try:
        return parse_range(text)
    except RangeError as exc:
        raise InputError(option, f"malformed range: {exc}") from None


def _check_conditions(temperatures_c: list[float], pressures_pa: list[float] | None) -> None:
    low = min(temperatures_c)
    if low <= ABSOLUTE_ZERO_C:
        raise InputError("--temperature", f"{low:g} °C is at or below absolute zero ({ABSOLUTE_ZERO_C} °C)")
    if pressures_pa is not None and min(pressures_pa) < 0:
        raise InputError("--pressure", f"{min(pressures_pa):g} Pa is negative")


def _pressure_or_default(pressure: str | None, package: str) -> str | None:
    if pressure is None and package == "open":
        raise InputError("--pressure", "is required for an open package (sealed defaults to the device's)")
    return pressure


def _number(value: float | None) -> float | None:
    """JSON-safe: an infinite Q (no loss, e.g. no gas at 0 Pa) prints as null."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


@app.command("budget")
def budget(
    device: str = DeviceOpt,
    temperature: float = typer.Option(20.0, "--temperature", help="Device temperature, °C."),
    pressure: float | None = typer.Option(
        None, "--pressure", help="Gas pressure, Pa (sealed: the sealing pressure; default the device's)."
    ),
    package: str = PackageOpt,
    mode: str = ModeOpt,
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of a table."),
    band: float | None = BandOpt,
) -> None:
    """Each mechanism's Q and share of 1/Q at one temperature and pressure."""
    import json

    from labq.model import budget as model_budget
    from labq.model import load_device, prediction_band

    _check_package(package)
    if pressure is None and package == "open":
        _pressure_or_default(None, package)
    if not math.isfinite(temperature):
        raise InputError("--temperature", f"must be finite, not {temperature}")
    if pressure is not None and not math.isfinite(pressure):
        raise InputError("--pressure", f"must be finite, not {pressure}")
    _check_conditions([temperature], None if pressure is None else [pressure])
    level = _band_level(band)
    dev = load_device(device)
    b = model_budget(dev, mode, temperature, pressure, package)
    q = {k: _number(b.q[k]) for k in (*MECHANISMS, "total")}
    share = {k: (None if b.share_percent[k] is None else float(b.share_percent[k])) for k in MECHANISMS}
    surfaces = {
        name: {"q_air": _number(b.air_by_surface[name]), "knudsen": _number(b.knudsen[name])}
        for name in b.air_by_surface
    }
    qband = None if level is None else prediction_band(dev, mode, temperature, pressure, package, level=level)
    if as_json:
        doc = {
            "temperature_c": float(b.temperature_c),
            "pressure_pa": float(b.pressure_pa),
            "package": b.package,
            "q": q,
            "share_percent": share,
            "dominant": b.dominant,
            "air_surfaces": surfaces,
        }
        if qband is not None:
            doc["band"] = {
                "level_percent": 100 * level,
                "q_low": _number(qband.low),
                "q_high": _number(qband.high),
                "sigma_log": float(qband.sigma_log),
                "contributions": {k: float(v) for k, v in qband.contributions.items()},
            }
        typer.echo(json.dumps(doc))
        return
    where = f"{dev.name} {mode}: {temperature:g} °C, {float(b.pressure_pa):g} Pa, {package} package"
    if package == "sealed":
        where += f" (gas now at {float(b.gas_pressure_pa):.4g} Pa)"
    lines = [where, f"{'mechanism':<14} {'Q':>12} {'share of 1/Q':>13}"]
    for k in (*MECHANISMS, "total"):
        if b.q[k] is None:
            lines.append(f"{k:<14} {'off':>12} {'':>13}")
            continue
        qv = float(b.q[k])
        shown = f"{qv:.6g}" if math.isfinite(qv) else "inf"
        pct = "" if k == "total" else f"{share[k]:.2f} %"
        lines.append(f"{k:<14} {shown:>12} {pct:>13}")
        if k == "air":
            for name, v in surfaces.items():
                qa = "inf" if v["q_air"] is None else f"{v['q_air']:.6g}"
                kn = "" if v["knudsen"] is None else f"Kn {v['knudsen']:.3g}"
                lines.append(f"  {name}: Q_air {qa}, {kn}")
    lines.append(f"dominant: {b.dominant}")
    if qband is not None:
        lines.append(_band_note(dev, mode, level))
        if qband.contributions:
            top = ", ".join(f"{name} ({100 * d:.1f} %)" for name, d in qband.dominant_inputs())
            lines.append(f"Q_tot {float(qband.low):.6g} .. {float(qband.high):.6g}; largest inputs: {top}")
    typer.echo("\n".join(lines))


def _check_package(package: str) -> None:
    if package not in ("open", "sealed"):
        raise InputError("--package", f"must be open or sealed, not {package!r}")


@app.command("curve")
def curve(
    device: str = DeviceOpt,
    temperature: str = typer.Option(
        "20", "--temperature", help="°C: a number, start:stop:step (inclusive) or a comma list."
    ),
    pressure: str | None = typer.Option(
        None, "--pressure", help="Pa: a number, a list, start:stop:step or start:stop:logN (N log-spaced)."
    ),
    package: str = PackageOpt,
    mode: str = ModeOpt,
    csv_path: Path | None = CsvOpt,
    plot_path: Path | None = PlotOpt,
    band: float | None = BandOpt,
) -> None:
    """Each mechanism's Q along a temperature or a pressure axis (the other held fixed)."""
    import numpy as np

    from labq.model import budget as model_budget
    from labq.model import load_device, prediction_band

    _check_package(package)
    level = _band_level(band)
    temps = parse_values(temperature, "--temperature")
    press_text = _pressure_or_default(pressure, package)
    press = None if press_text is None else parse_values(press_text, "--pressure")
    _check_conditions(temps, press)
    if press is not None and len(temps) > 1 and len(press) > 1:
        raise InputError("--pressure", "give a range for either --temperature or --pressure, not both")
    dev = load_device(device)
    axis = "pressure" if press is not None and len(press) > 1 else "temperature"
    t = np.asarray(temps, dtype=float)
    p = None if press is None else np.asarray(press, dtype=float)
    b = model_budget(dev, mode, t, p, package)
    t_col = np.broadcast_to(b.temperature_c, np.shape(b.q["total"]))
    p_col = np.broadcast_to(b.pressure_pa, np.shape(b.q["total"]))
    on = [k for k in MECHANISMS if b.q[k] is not None]
    qband = None if level is None else prediction_band(dev, mode, t, p, package, level=level)
    band_columns = [] if qband is None else ["q_total_low", "q_total_high"]
    columns = ["temperature_c", "pressure_pa", *[f"q_{k}" for k in (*MECHANISMS, "total")], *band_columns, "dominant"]
    dominant = np.broadcast_to(np.asarray(b.dominant), t_col.shape)
    rows = []
    for i in range(t_col.size):
        row = [f"{t_col[i]:.6g}", f"{p_col[i]:.6g}"]
        row += ["" if b.q[k] is None else f"{np.atleast_1d(b.q[k])[i]:.6g}" for k in (*MECHANISMS, "total")]
        if qband is not None:
            row += [f"{np.atleast_1d(qband.low)[i]:.6g}", f"{np.atleast_1d(qband.high)[i]:.6g}"]
        rows.append([*row, str(dominant[i])])
    if csv_path is not None:
        _write_csv(csv_path, columns, rows)
    total_at = 2 + len(MECHANISMS)
    shown = [0, 1, *[2 + MECHANISMS.index(k) for k in on], *range(total_at, len(columns))]
    head = [columns[j].removeprefix("q_") for j in shown]
    widths = [max(len(head[n]), *(len(r[j]) for r in rows)) for n, j in enumerate(shown)]
    title = f"{dev.name} {mode}, {package} package, along {axis}"
    out = [title, "  ".join(h.rjust(w) for h, w in zip(head, widths, strict=True))]
    out += ["  ".join(r[j].rjust(w) for j, w in zip(shown, widths, strict=True)) for r in rows]
    if qband is not None:
        out.append(_band_note(dev, mode, level))
    typer.echo("\n".join(out))
    if plot_path is not None:
        x = p_col if axis == "pressure" else t_col
        edges = None if qband is None else (np.atleast_1d(qband.low), np.atleast_1d(qband.high), level)
        _plot(plot_path, axis, x, {k: np.atleast_1d(b.q[k]) for k in (*on, "total")}, title, edges)


def _write_csv(path: Path, columns: list[str], rows: list[list[str]]) -> None:
    import csv

    try:
        with path.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(columns)
            w.writerows(rows)
    except OSError as exc:
        raise InputError("--csv", f"cannot write {path}: {exc.strerror or exc}") from None


def _plot(path: Path, axis: str, x, curves: dict, title: str, band=None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from labq.plotting import q_axes

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, q in curves.items():
        ax.plot(x, q, label=name, lw=2.5 if name == "total" else 1.5, color="k" if name == "total" else None)
    if band is not None:
        low, high, level = band
        ax.fill_between(x, low, high, color="0.5", alpha=0.3, lw=0, label=f"total, {100 * level:g} % band")
    q_axes(ax, axis)
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=120)
    except OSError as exc:
        raise InputError("--plot", f"cannot write {path}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)

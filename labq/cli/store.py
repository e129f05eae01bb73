"""`labq show RUN.h5 [--json]` and `labq export RUN.h5 --csv DIR | --touchstone DIR`."""

from __future__ import annotations

from pathlib import Path

import typer

RunFileArg = typer.Argument(..., metavar="RUN.h5", help="A labq run file.")
JsonOpt = typer.Option(False, "--json", help='Print {"run": {...}, "points": [...]} as JSON.')
CsvDirOpt = typer.Option(None, "--csv", metavar="DIR", help="Write the tables and every trace as CSV.")
TouchstoneDirOpt = typer.Option(
    None, "--touchstone", metavar="DIR", help="Write each frequency response as a Touchstone .s1p file."
)


VerifyOpt = typer.Option(
    False, "--verify", help="Also check every trace against its checksum (summaries are always checked)."
)


def show(run_file: Path = RunFileArg, as_json: bool = JsonOpt, verify: bool = VerifyOpt) -> None:
    """Summarise a run file: what was run, and one line per stored point. Exit status 1 if any point
    is damaged (it is left out, or shown as damaged, never as a value)."""
    import json

    from labq.store import open_run, run_summary
    from labq.store.decisions import read_decisions

    summary = run_summary(open_run(run_file), verify=verify)
    decisions, damaged_decisions = read_decisions(run_file)
    if as_json:
        if decisions or damaged_decisions:
            summary["decisions"] = _finite(decisions)
        typer.echo(json.dumps(summary, indent=2, ensure_ascii=False, allow_nan=False))
    else:
        typer.echo(_printable(_text(summary)))
        if decisions:
            typer.echo(_printable(_decisions_text(decisions)))
    for line in damaged_decisions:
        typer.echo(f"labq: {run_file}: DAMAGED: {line}", err=True)
    for line in _integrity_warnings(summary["run"]):
        typer.echo(f"labq: {run_file}: {line}", err=True)
    if summary["run"]["integrity"]["damaged"]:
        raise typer.Exit(1)


def _integrity_warnings(run: dict) -> list[str]:
    """What the reader of a summary must know about what could not be checked or did not pass."""
    integrity, lines = run["integrity"], []
    if integrity["missing_bytes"]:
        lines.append(
            f"WARNING: the file is cut short by {integrity['missing_bytes']} bytes; read with them as "
            "zeros, only points that pass their checksums are shown"
        )
    if not integrity["summaries_checked"]:
        lines.append(
            f"note: schema {run['schema_version']} file: its summary rows carry no checksum (only "
            "traces and texts can be checked, with --verify)"
        )
    lines += [f"DAMAGED: {d['problem']}" for d in integrity["damaged"]]
    return lines


def export(
    run_file: Path = RunFileArg, csv: Path | None = CsvDirOpt, touchstone: Path | None = TouchstoneDirOpt
) -> None:
    """Export a run file's points and traces as CSV, or its frequency responses as Touchstone."""
    if csv is None and touchstone is None:
        from labq.errors import InputError

        raise InputError("labq export", "give --csv DIR, --touchstone DIR or both")
    from labq.store import open_run
    from labq.store.export import export_csv, export_touchstone
    from labq.store.integrity import trace_damage

    run = open_run(run_file)
    bad = frozenset(run.verify())  # every trace is read anyway: check them all before writing anything
    if csv is not None:
        files = export_csv(run, csv, skip=bad)
        typer.echo(f"wrote {len(files)} CSV/JSON files to {csv}")
    if touchstone is not None:
        files = export_touchstone(run, touchstone, skip=bad)
        typer.echo(f"wrote {len(files)} Touchstone files to {touchstone}")
    damaged = run.damaged + trace_damage(bad)
    for d in damaged:
        typer.echo(f"labq: {run_file}: DAMAGED, not exported: {d.problem}", err=True)
    if damaged:
        raise typer.Exit(1)


def _text(summary: dict) -> str:
    run, points = summary["run"], summary["points"]
    counts = ", ".join(f"{n} {s}" for s, n in run["status_counts"].items())
    lines = [
        f"{run['path']}: protocol {run['protocol_name']}, created {run['created_utc']} by labq {run['labq_version']}"
        f" (schema {run['schema_version']})",
        f"  {'simulation' if run['simulation'] else 'measurement'}, seed {run['seed']}, "
        f"devices {', '.join(run['devices']) or '-'}, {run['sessions']} writer session(s)",
        f"  points: {run['points_stored']} stored of {run['points_planned']} planned ({counts})",
    ]
    if run.get("lab_time_s") is not None:
        lines.append(f"  lab time: {run['lab_time_s']:.0f} s (first command to last point)")
    if run["operator_note"]:
        lines.append(f"  note: {run['operator_note']}")
    for name, identity in run["instruments"].items():
        lines.append(f"  instrument {name}: {identity}")
    if points:
        lines.append("")
        lines.append(
            f"{'index':>6} {'device':<12} {'mode':<8} {'T_set/C':>8} {'T/C':>8} {'p/Pa':>10} "
            f"{'package':<7} {'method':<12} {'f0/Hz':>14} {'Q':>10} {'Q sigma':>9}  status"
        )
        for p in points:
            lines.append(
                f"{p['index']:>6} {p['device']:<12.12} {p['mode']:<8.8} {_num(p['temperature_c_set'], '.2f'):>8} "
                f"{_num(p['temperature_c'], '.2f'):>8} {_num(p['pressure_pa'], '.3g'):>10} {p['package']:<7} "
                f"{p['method']:<12.12} {_num(p['f0_hz'], '.3f'):>14} {_num(p['q'], '.5g'):>10} "
                f"{_num(p['q_sigma'], '.3g'):>9}  {p['status']}"
            )
    return "\n".join(lines)


def _finite(value: object) -> object:
    """`value` with every NaN or infinity as None (JSON has neither)."""
    import math

    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


def _decisions_text(decisions: list[dict]) -> str:
    """An adaptive run's decisions: one line each (the choice or the stop, and why), then the last estimate."""
    lines = ["", f"adaptive decisions ({len(decisions)}):"]
    for d in decisions:
        points = ", ".join(str(p["index"]) for p in d.get("points", []))
        scored = f" [{len(d.get('candidates', []))} candidates scored; points {points}]" if d["kind"] == "point" else ""
        lines.append(f"  {d['n']:4d} {d['kind']:<5} after {d['spent_s']:8.0f} s lab time: {d['why']}{scored}")
    lines.append("  estimate at the last decision:")
    for device, params in decisions[-1].get("estimate", {}).items():
        for name, e in params.items():
            target = f", target σ {e['target_sigma']:.3g} ({'met' if e['met'] else 'not met'})" if "met" in e else ""
            lines.append(f"    {device} {name} = {e['value']:.6g} ± {e['sigma']:.3g}{target}")
    return "\n".join(lines)


def _printable(text: str) -> str:
    """`text` with control and format characters (a terminal escape in a DUT name or a note) made visible."""
    import unicodedata

    return "".join(
        c if c == "\n" or unicodedata.category(c) not in ("Cc", "Cf") else f"\\x{{{ord(c):x}}}" for c in text
    )


def _num(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)

"""`labq run` (a protocol on a bench, or `--resume` a run file) and `labq demo` (the paper's tests, simulated)."""

from __future__ import annotations

import math
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any

import typer

from labq.errors import InputError

DEFAULT_BENCH = "sim"  # the built-in in-process simulated lab, data/benches/sim.toml
NOTIFY_TIMEOUT_S = 120


def _lab_time(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    hours, rem = divmod(round(seconds), 3600)
    minutes, secs = divmod(rem, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}"


class _Progress:
    """A rich progress bar: point k of n, conditions now, the last Q ± σ, the lab-time ETA."""

    def __init__(self, total: int, done: int, title: str, enabled: bool = True) -> None:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

        self.total, self.enabled, self.start_done = total, enabled, done
        self.bar = Progress(
            TextColumn("[bold]{task.fields[title]}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[info]}"),
            transient=False,
            disable=not enabled,
        )
        self.task = self.bar.add_task("run", total=total, completed=done, title=title, info="starting")
        self.last = ""

    def __enter__(self) -> _Progress:
        self.bar.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self.bar.__exit__(*exc)

    def __call__(self, event: Any) -> None:
        if event.kind == "status":
            self.bar.update(self.task, info=f"{self.last}  {event.message}")
            return
        r = event.record
        fit = r.primary_fit
        q = f"Q {fit.q:.5g} ± {fit.q_sigma:.2g}" if fit is not None and math.isfinite(fit.q) else r.status
        conditions = f"{r.temperature_c:.2f} °C" if math.isfinite(r.temperature_c) else ""
        if math.isfinite(r.pressure_pa):
            conditions += f" {r.pressure_pa:.3g} Pa"
        per_point = event.lab_time_s / max(event.done - self.start_done, 1)
        eta = per_point * (self.total - event.done)
        self.last = f"{r.device}/{r.mode} {conditions}  {q}  [{r.status}]  lab ETA {_lab_time(eta)}"
        self.bar.update(self.task, completed=event.done, info=self.last)


def _default_out(name: str) -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path("runs") / f"{name}-{stamp}.h5"


def _print_plan(prepared: Any, estimate_s: float) -> None:
    protocol = prepared.protocol
    if protocol.adaptive is not None:
        _print_choices(prepared)
        return
    typer.echo(f"protocol {protocol.name}: {len(prepared.plan)} points on {prepared.bench_spec.path}")
    for point in prepared.plan:
        t = "" if math.isnan(point.temperature_c_set) else f"{point.temperature_c_set:g} °C "
        p = "" if math.isnan(point.pressure_pa_set) else f"{point.pressure_pa_set:.4g} Pa "
        typer.echo(f"  {point.index:4d}  {point.dut}/{point.mode}  {t}{p}drive {point.drive_v:g} V  {point.method}")
    typer.echo(f"estimated lab time: {_lab_time(estimate_s)} ({estimate_s:.0f} s)")


def _print_choices(prepared: Any) -> None:
    """An adaptive protocol's first choices, each point taken as measured at the current estimate."""
    from labq.runner.adaptive import preview

    protocol, spec = prepared.protocol, prepared.protocol.adaptive
    targets = ", ".join(f"{t.parameter} σ ≤ {t.text()}" for t in spec.targets)
    typer.echo(
        f"protocol {protocol.name}: adaptive, {len(protocol.duts)} DUT(s), targets {targets}, "
        f"budget {_lab_time(spec.budget_s)} on {prepared.bench_spec.path}"
    )
    typer.echo(
        "first choices (predicted: each point taken as measured with its expected σ, so only the uncertainties move):"
    )
    for decision in preview(prepared.protocol, prepared.bench_spec, prepared.wiring):
        typer.echo(f"  {decision['n']:3d}  {decision['kind']:<5} {decision['why']}")


def notify_command(text: str | None) -> list[str] | None:
    """`--notify CMD` split into its words (no shell), checked to name a program that exists."""
    import shlex
    import shutil

    if text is None:
        return None
    try:
        argv = shlex.split(text)
    except ValueError as exc:
        raise InputError("--notify", f"cannot be split into words: {exc}") from None
    if not argv:
        raise InputError("--notify", "is empty: give a command, e.g. --notify 'scripts/mail-me.sh'")
    if shutil.which(argv[0]) is None:
        raise InputError("--notify", f"{argv[0]!r} is not a program that can be run (not found or not executable)")
    return argv


def _notify(argv: list[str] | None, out: Path, outcome: str, message: str, counts: dict[str, int]) -> None:
    """Run the `--notify` command with the run file and its outcome in the environment; warn if it fails."""
    import os
    import subprocess

    if argv is None:
        return
    env = {
        **os.environ,
        "LABQ_RUN_FILE": str(out.resolve()),
        "LABQ_OUTCOME": outcome,
        "LABQ_MESSAGE": message,
        **{f"LABQ_POINTS_{k.upper()}": str(v) for k, v in counts.items()},
    }
    try:
        code = subprocess.run(argv, env=env, stdin=subprocess.DEVNULL, timeout=NOTIFY_TIMEOUT_S).returncode
    except subprocess.TimeoutExpired:
        typer.echo(f"labq: WARNING: --notify command still running after {NOTIFY_TIMEOUT_S} s: stopped", err=True)
        return
    except OSError as exc:
        typer.echo(f"labq: WARNING: --notify command could not be run: {exc.strerror or exc}", err=True)
        return
    if code:
        typer.echo(f"labq: WARNING: --notify command exited with status {code}", err=True)


def _execute(prepared: Any, out: Path, writer: Any, quiet: bool, note: str, notify: list[str] | None = None) -> int:
    from labq.runner import execute
    from labq.runner.status import outcome_of

    done = len(writer.completed) if writer is not None else 0
    planned = len(prepared.plan)
    try:
        with _Progress(planned, done, prepared.protocol.name, enabled=not quiet) as progress:
            summary = execute(prepared, out, writer=writer, note=note, on_event=progress)
    except BaseException as exc:
        outcome = "interrupted" if isinstance(exc, KeyboardInterrupt) else "error"
        _notify(notify, out, outcome, str(exc) or type(exc).__name__, {"planned": planned})
        raise
    stored = done + summary.completed
    counts = {"planned": planned, "stored": stored, "failed": summary.failed, "flagged": summary.flagged}
    _notify(notify, out, outcome_of(summary, planned, stored), summary.stopped, counts)
    typer.echo(
        f"{out}: {summary.completed} point(s) measured this session ({summary.flagged} flagged, "
        f"{summary.failed} failed), {_lab_time(summary.lab_time_s)} lab time"
    )
    if summary.adaptive_stop:
        typer.echo(f"{out}: adaptive campaign stopped: {summary.adaptive_stop}")
    for failure in summary.unsafe:
        typer.echo(f"labq: WARNING: not in its safe state: {failure}", err=True)
    if summary.stopped:
        typer.echo(f"labq: run stopped: {summary.stopped}", err=True)
        safe = "some instruments are NOT in their safe state (above)" if summary.unsafe else "the bench is safe"
        again = f"resume with: labq run --resume {out}" if out.exists() else "no run file was made"
        typer.echo(f"labq: {safe}; {again}", err=True)
        return 1
    return 0


def _resume(path: Path, bench: str | None, use_new_bench: bool, dry_run: bool) -> tuple[Any, Any]:
    """`prepare_resume`, saying on stderr what the user must know: a bench that differs, damaged points
    to measure again, a file that had to be rebuilt."""
    from labq.runner import prepare_resume
    from labq.runner.session import BenchChanged

    try:
        prepared, writer = prepare_resume(path, bench, use_new_bench=use_new_bench, open_writer=not dry_run)
    except BenchChanged as exc:
        for line in exc.diff:
            typer.echo(line, err=True)
        raise
    if writer is not None:
        if writer.repaired is not None:
            typer.echo(
                f"labq: {path} could not be reopened for writing: its intact points were copied into a "
                f"fresh {path}; the original is kept as {writer.repaired}",
                err=True,
            )
        for damage in writer.damaged:
            typer.echo(f"labq: {path}: DAMAGED, measured again: {damage.problem}", err=True)
    return prepared, writer


def run(
    protocol: Annotated[
        Path | None,
        typer.Argument(help="Protocol file (TOML), or a built-in one by name: quick_demo, paper_2018_temperature…"),
    ] = None,
    bench: Annotated[
        str | None,
        typer.Option(
            "--bench",
            help="Bench file, or a built-in one: sim (the default), sim_tcp. With --resume: must be the stored one.",
        ),
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Run file to write (default runs/NAME-TIME.h5).")] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Seed of the simulated lab.")] = None,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Check, print the plan and its lab time; touch nothing.")
    ] = False,
    resume: Annotated[Path | None, typer.Option("--resume", help="Continue a run file (needs no protocol).")] = None,
    note: Annotated[str, typer.Option("--note", help="Operator note stored in the run file.")] = "",
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress display.")] = False,
    notify: Annotated[
        str | None,
        typer.Option(
            "--notify",
            metavar="CMD",
            help="Run CMD when the run ends, fails or stops (alarm, fault, signal); its environment holds "
            "LABQ_RUN_FILE, LABQ_OUTCOME (finished|alarm|fault|interrupted|error), LABQ_MESSAGE and the "
            "LABQ_POINTS_* counts.",
        ),
    ] = None,
    use_new_bench: Annotated[
        bool, typer.Option("--use-new-bench", help="With --resume and --bench: go on with a bench that differs.")
    ] = False,
) -> None:
    """Run a sweep protocol on a bench (the in-process simulated lab by default) into an HDF5 run file."""
    from labq.protocol import load_protocol
    from labq.runner import estimate_lab_time_s, prepare
    from labq.runner.session import RunComplete

    notify_argv = notify_command(notify)
    if resume is not None:
        if protocol is not None:
            raise InputError("--resume", "takes no protocol: the run file holds it")
        try:
            prepared, writer = _resume(resume, bench, use_new_bench, dry_run)
        except RunComplete as done:
            typer.echo(str(done))
            return
        if dry_run:
            _print_plan(prepared, estimate_lab_time_s(prepared))
            return
        typer.echo(f"{resume}: {len(writer.completed)} of {len(prepared.plan)} points stored; resuming")
        raise typer.Exit(_execute(prepared, resume, writer, quiet, note, notify_argv))
    if protocol is None:
        raise InputError("labq run", "needs a PROTOCOL file, or --resume RUN.h5")
    if use_new_bench:
        raise InputError("--use-new-bench", "is for --resume")
    if seed is not None and seed < 0:
        raise InputError("--seed", f"must be >= 0, not {seed}")
    prepared = prepare(load_protocol(protocol), bench or DEFAULT_BENCH, seed=seed)
    if dry_run:
        _print_plan(prepared, estimate_lab_time_s(prepared))
        return
    target = out or _default_out(prepared.protocol.name)
    if target.exists():
        raise InputError(str(target), "exists already: choose another --out, or continue it with --resume")
    target.parent.mkdir(parents=True, exist_ok=True)
    raise typer.Exit(_execute(prepared, target, None, quiet, note, notify_argv))


def _start_beside(protocol: Path, bench: Path, out: Path, seed: int) -> Any:
    """`labq run` of one of the demo's tests in a second process (its output kept for later), so the
    demo's two independent runs use two cores: same seed, same run file as run one after the other.
    `protocol` and `bench` are real files (`importlib.resources.as_file` of a built-in)."""
    import subprocess
    import sys

    argv = [sys.executable, "-m", "labq", "run", str(protocol), "--bench", str(bench), "--seed", str(seed)]
    argv += ["--out", str(out), "--quiet", "--note", "labq demo"]
    return subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish_beside(process: Any, *, stop: bool = False) -> int:
    """Wait for a run started by `_start_beside` (stopping it first if `stop`: it then stops safely and
    leaves a resumable run file), echo what it said, return its exit status."""
    if stop and process.poll() is None:
        process.terminate()
    stdout, stderr = process.communicate()
    if stdout:
        typer.echo(stdout, nl=False)
    if stderr:
        typer.echo(stderr, nl=False, err=True)
    return process.returncode


def demo(
    out: Annotated[Path, typer.Option("--out", help="Folder for the run files and the report.")] = Path("demo_out"),
    seed: Annotated[int, typer.Option("--seed", help="Seed of the simulated lab.")] = 2018,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress display.")] = False,
) -> None:
    """Run the paper's temperature and pressure tests on the simulated lab, then report model vs measurement.

    The pressure test runs in a second process beside the temperature test (each has its own simulated
    lab from the same seed, so the run files are those of `labq run` one after the other)."""
    from contextlib import ExitStack
    from importlib.resources import as_file

    from labq.protocol import load_protocol
    from labq.resources import builtin
    from labq.runner import prepare

    if seed < 0:
        raise InputError("--seed", f"must be >= 0, not {seed}")
    out.mkdir(parents=True, exist_ok=True)
    runs = [out / "paper_2018_temperature.h5", out / "paper_2018_pressure.h5"]
    for target in runs:
        target.unlink(missing_ok=True)
    with ExitStack() as files:
        # always the built-in files, whatever lies in the working directory
        bench = files.enter_context(as_file(builtin("bench", DEFAULT_BENCH)))
        pressure = files.enter_context(as_file(builtin("protocol", "paper_2018_pressure")))
        prepared = prepare(load_protocol(builtin("protocol", "paper_2018_temperature")), bench, seed=seed)
        beside = _start_beside(pressure, bench, runs[1], seed)
        try:
            code = _execute(prepared, runs[0], None, quiet, note="labq demo")
        except BaseException:
            _finish_beside(beside, stop=True)
            raise
        code = _finish_beside(beside, stop=code != 0) or code
    if code:
        raise typer.Exit(code)
    from labq.cli.report import report

    report(
        runs=runs,
        out=out / "report.html",
        json_path=out / "report.json",
        markdown_path=out / "report.md",
        quiet=quiet,
    )
    typer.echo(f"demo: run files and report in {out}/ (open {out / 'report.html'})")

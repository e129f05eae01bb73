"""The labq command line: one typer app; each command lives in its own module and stays thin.

Heavy libraries (numpy, scipy, h5py, pyvisa, matplotlib) are imported inside the commands that use
them, so `labq --help` stays quick. Expected failures (`LabqError`) and bad options print one line on
stderr and exit with status 2.
"""

from __future__ import annotations

import os
import sys

# One BLAS thread, unless the user chose otherwise, set before anything imports numpy. labq's linear
# algebra is on small matrices (a simulated probe's few states, a fit's few parameters over a few
# thousand samples): OpenBLAS's thread pool only spins there, and on a 2-core machine the spinning takes
# the core that `labq demo`'s second process, or `labq sim serve`'s keeper, needs. Measured: `labq demo`
# 32 s of CPU and 20 s wall with OpenBLAS's default threads, 23 s and 14.5 s with one.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import typer

from labq.cli import bench, fit, model, report, run, sim, starter, store, watch

app = typer.Typer(
    name="labq",
    help="Measure, simulate and model the quality factor (Q) of MEMS resonators and gyroscopes.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _print_version(wanted: bool) -> None:
    if wanted:
        from labq import __version__

        typer.echo(f"labq {__version__}")
        raise typer.Exit()


@app.callback()
def _options(
    version: bool = typer.Option(
        False, "--version", callback=_print_version, is_eager=True, help="Print labq's version and exit."
    ),
) -> None:
    """labq's own options."""


app.add_typer(model.app, name="model")
app.add_typer(sim.app, name="sim")
app.add_typer(bench.app, name="bench")
app.command("fit")(fit.fit)
app.command("run")(run.run)
app.command("demo")(run.demo)
app.command("init")(starter.init)
app.command("show")(store.show)
app.command("export")(store.export)
app.command("report")(report.report)
app.command("watch")(watch.watch)


def fail(message: str) -> typer.Exit:
    """Print `labq: message` on stderr and return the exit-2 exception for the caller to raise."""
    typer.echo(f"labq: {message}", err=True)
    return typer.Exit(2)


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the app, mapping usage errors and `LabqError` to one line and exit 2."""
    from labq.errors import LabqError

    command = typer.main.get_command(app)
    try:
        code = command.main(args=argv, prog_name="labq", standalone_mode=False)
    except typer.TyperException as exc:  # usage errors: bad option, missing argument, bad value
        ctx = getattr(exc, "ctx", None)
        where = f"{ctx.command_path}: " if ctx is not None else ""
        typer.echo(f"labq: {where}{exc.format_message()}".replace("\n", " "), err=True)
        sys.exit(2)
    except LabqError as exc:
        typer.echo(f"labq: {exc}".replace("\n", " "), err=True)
        sys.exit(2)
    except (typer.Abort, KeyboardInterrupt):
        typer.echo("labq: interrupted", err=True)
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)

"""`labq demo` runs its pressure test in a second process: the same points as `labq run` of it, its
failure reaches the user, and a demo that stops takes the second run down with it."""

from __future__ import annotations

import subprocess
import sys

import pytest

from labq.cli import main
from labq.cli import run as run_cli
from labq.store import open_run


def _fake_beside(code: str):
    def start(protocol, bench, out, seed):
        return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    return start


def test_a_failing_pressure_run_fails_the_demo_with_its_message(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(run_cli, "_execute", lambda *args, **kwargs: 0)
    monkeypatch.setattr(run_cli, "_start_beside", _fake_beside("import sys; sys.exit('gauge: no reply')"))
    with pytest.raises(SystemExit) as exc:
        main(["demo", "--out", str(tmp_path), "--quiet"])
    assert exc.value.code == 1
    assert "gauge: no reply" in capsys.readouterr().err
    assert not (tmp_path / "report.html").exists()


@pytest.mark.parametrize("failure", ["stopped", "interrupted"])
def test_a_stopped_demo_stops_the_pressure_run(tmp_path, monkeypatch, failure):
    started = []

    def start(*args):
        process = _fake_beside("import time; time.sleep(60)")(*args)
        started.append(process)
        return process

    def execute(*args, **kwargs):
        if failure == "interrupted":
            raise KeyboardInterrupt
        return 1

    monkeypatch.setattr(run_cli, "_execute", execute)
    monkeypatch.setattr(run_cli, "_start_beside", start)
    with pytest.raises((SystemExit, KeyboardInterrupt)):
        main(["demo", "--out", str(tmp_path), "--quiet"])
    assert started and started[0].poll() is not None  # not left running for its 60 s


def test_the_second_process_writes_what_labq_run_writes(tmp_path):
    """The side process is `labq run` of the built-in protocol on the built-in bench with the demo's seed."""
    from contextlib import ExitStack
    from importlib.resources import as_file

    from labq.resources import builtin

    with ExitStack() as files:
        bench = files.enter_context(as_file(builtin("bench", "sim")))
        protocol = files.enter_context(as_file(builtin("protocol", "quick_demo")))
        process = run_cli._start_beside(protocol, bench, tmp_path / "beside.h5", 7)
        assert run_cli._finish_beside(process) == 0
    main_code = None
    try:
        main(["run", "quick_demo", "--seed", "7", "--quiet", "--out", str(tmp_path / "here.h5")])
    except SystemExit as exc:
        main_code = exc.code
    assert main_code in (0, None)
    beside, here = open_run(tmp_path / "beside.h5"), open_run(tmp_path / "here.h5")
    assert len(beside.points) == len(here.points) > 0
    for column in ("q", "q_sigma", "f0_hz", "temperature_c"):
        assert list(beside.points[column]) == list(here.points[column]), column

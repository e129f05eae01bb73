"""`labq watch` without a browser: the live status beside a run file, the page's state, the server's
routes and headers, bad input; and `labq run --notify`."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from dataclasses import replace
from pathlib import Path

import pytest
from store_kill_writer import sample_metadata, sample_point
from support import REPO

from labq.runner.engine import Event
from labq.runner.status import StatusBoard, read_status, status_path, writer_alive
from labq.store import RunWriter
from labq.store.follow import Follower
from labq.watch.server import Watch, make_server
from labq.watch.state import page_state

SIM = REPO / "data" / "benches" / "sim.toml"
ONE_POINT = """
[protocol]
name = "one"
duts = ["gyro1"]
method = "ringdown"

[setpoints]
temperature_c = [{temperatures}]

[settle]
temperature_hold_s = 60
"""


def run_file(path: Path, n_plan: int = 4, points=None) -> Path:
    """A run file of `n_plan` planned points holding `points` (default: the first two, one failed)."""
    if points is None:
        failed = replace(
            sample_point(1, fr_points=32, rd_samples=64),
            status="failed",
            fits=(),
            error="lockin1: no reply within 1 s (3 tries)",
        )
        retried = replace(
            sample_point(0, fr_points=32, rd_samples=64),
            status="flagged",
            reasons=("2 instrument fault(s) retried during the point",),
        )
        points = [retried, failed]
    with RunWriter.create(path, sample_metadata(n_plan=n_plan), durable=False) as writer:
        for p in points:
            writer.append(p)
    return path


def dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


# ---- the status beside the run file -------------------------------------------------------------


def test_the_status_board_publishes_the_point_in_flight_and_the_end(tmp_path):
    from labq.protocol import PlannedPoint

    out = tmp_path / "run.h5"
    board = StatusBoard(out, total=4, done=1, estimate_lab_time_s=3600.0)
    assert read_status(out)["state"] == "running" and read_status(out)["done"] == 1
    point = PlannedPoint(2, "gyro1", "drive", 0, 20.0, float("nan"), 0.5, "ringdown")
    board(
        Event("status", 1, 4, message="settling at 20 °C", phase="settle", point=point, lab_time_s=60.0, link_faults=3)
    )
    status = read_status(out)
    assert status["phase"] == "settle" and status["point"]["index"] == 2 and status["link_faults"] == 3
    assert status["point"]["pressure_pa_set"] is None  # NaN never reaches the JSON
    board.finish("alarm", "chamber alarm, bench made safe")
    status = read_status(out)
    assert status["state"] == "alarm" and [r["phase"] for r in status["recent"]] == ["settle", "alarm"]
    assert not list(tmp_path.glob("*.tmp"))  # written by rename: no temporary file left


def test_writer_alive_tells_a_running_writer_from_a_killed_one():
    here = socket.gethostname()
    assert writer_alive({"host": here, "pid": os.getpid()}) is True
    assert writer_alive({"host": here, "pid": dead_pid()}) is False
    assert writer_alive({"host": here + "-elsewhere", "pid": os.getpid()}) is None
    assert writer_alive({"host": here, "pid": -1}) is None


def test_read_status_ignores_what_is_not_a_status(tmp_path):
    out = tmp_path / "run.h5"
    assert read_status(out) is None
    status_path(out).write_text("{half", encoding="utf-8")
    assert read_status(out) is None
    status_path(out).write_text('{"format": "something else"}', encoding="utf-8")
    assert read_status(out) is None


# ---- the page's state -----------------------------------------------------------------------------


def state_of(path: Path) -> dict:
    watch = Watch(path)
    return page_state(watch.about, Follower(path).poll(), read_status(path))


def test_the_state_shows_progress_eta_points_and_faults(tmp_path):
    path = run_file(tmp_path / "run.h5")
    state = state_of(path)
    assert state["progress"]["stored"] == 2 and state["progress"]["planned"] == 4
    assert state["progress"]["failed"] == 1 and state["progress"]["flagged"] == 1
    # each sample point lasts 42.5 lab seconds: two more to go
    assert state["progress"]["lab_eta_s"] == pytest.approx(85.0)
    assert [p["status"] for p in state["points"]] == ["flagged", "failed", "planned", "planned"]
    kinds = [(f["index"], f["kind"]) for f in state["faults"]]
    assert kinds == [(0, "retried"), (1, "failed")]
    assert state["state"] == "idle" and "--resume" in state["state_detail"]
    json.dumps(state, allow_nan=False)  # plain JSON: no NaN for the page's parser


def test_a_run_whose_writer_is_gone_shows_as_killed(tmp_path):
    path = run_file(tmp_path / "run.h5")
    StatusBoard(path, total=4, done=2, estimate_lab_time_s=None)  # "running", by this process...
    doc = read_status(path)
    doc["pid"] = dead_pid()  # ...that then died
    status_path(path).write_text(json.dumps(doc), encoding="utf-8")
    state = state_of(path)
    assert state["state"] == "killed" and state["in_flight"] is None
    assert state["faults"][-1]["kind"] == "killed" and "--resume" in state["faults"][-1]["text"]


def test_a_running_status_names_the_point_in_flight(tmp_path):
    from labq.protocol import PlannedPoint

    path = run_file(tmp_path / "run.h5")
    board = StatusBoard(path, total=4, done=2, estimate_lab_time_s=None)
    board(
        Event(
            "status",
            2,
            4,
            message="gyro1/drive: ring-down",
            phase="ring-down",
            point=PlannedPoint(2, "gyro1", "drive", 0, 22.0, float("nan"), 0.05, "auto"),
        )
    )
    state = state_of(path)
    assert state["state"] == "running"
    assert state["in_flight"]["index"] == 2 and state["in_flight"]["phase"] == "ring-down"
    assert [p["status"] for p in state["points"]][2:] == ["in flight", "planned"]


# ---- the server -----------------------------------------------------------------------------------


@pytest.fixture
def served(tmp_path):
    path = run_file(tmp_path / "run.h5")
    server = make_server(Watch(path), "127.0.0.1", 0)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


def get(url: str) -> tuple[int, dict, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=30) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as exc:
        return exc.code, dict(exc.headers), exc.read()


def test_the_server_serves_the_page_its_script_state_and_figures(served):
    code, headers, body = get(served + "/")
    assert code == 200 and b'id="stored"' in body and headers["Content-Type"].startswith("text/html")
    assert "default-src 'self'" in headers["Content-Security-Policy"]
    assert b"http" not in body.replace(b"http-equiv", b"")  # nothing fetched from elsewhere
    for route in ("/watch.js", "/watch.css"):
        code, _, body = get(served + route)
        assert code == 200 and b"http://" not in body and b"https://" not in body
    code, _, body = get(served + "/state.json")
    assert code == 200 and json.loads(body)["progress"]["stored"] == 2
    assert json.loads(get(served + "/about.json")[2])["protocol"] == "t-sweep"
    for name in ("q", "conditions"):
        code, headers, body = get(served + f"/figure/{name}.svg?v=1")
        assert code == 200 and headers["Content-Type"] == "image/svg+xml" and b"<svg" in body[:2000]
        assert b'href="http' not in body and b"url(http" not in body  # (xmlns names are names, not fetched)
    assert get(served + "/figure/../../etc/passwd")[0] == 404
    assert get(served + "/run.h5")[0] == 404


def test_the_server_refuses_to_change_anything(served):
    request = urllib.request.Request(served + "/state.json", data=b"{}", method="POST")
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(request, timeout=30)
    assert err.value.code == 501


# ---- bad input: one line, exit 2 ----------------------------------------------------------------------


def test_watch_refuses_a_missing_or_foreign_file(run_cli, tmp_path):
    code, _, err = run_cli("watch", tmp_path / "missing.h5", "--port", "0")
    assert code == 2 and err.count("\n") == 1 and "missing.h5" in err and "no such file" in err
    notes = tmp_path / "notes.h5"
    notes.write_text("not a run\n")
    code, _, err = run_cli("watch", notes, "--port", "0")
    assert code == 2 and err.count("\n") == 1 and "not an HDF5 file" in err


def test_watch_refuses_a_port_in_use_or_out_of_range(run_cli, tmp_path):
    path = run_file(tmp_path / "run.h5")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        code, _, err = run_cli("watch", path, "--port", port)
    assert code == 2 and err.count("\n") == 1 and "--port" in err and "in use" in err
    code, _, err = run_cli("watch", path, "--port", "70000")
    assert code == 2 and err.count("\n") == 1 and "--port" in err
    code, _, err = run_cli("watch", path, "--host", "no-such-host.invalid", "--port", "0")
    assert code == 2 and err.count("\n") == 1 and "--host" in err


# ---- labq run --notify ------------------------------------------------------------------------------------


def notify_script(tmp_path: Path) -> tuple[str, Path]:
    """A --notify command that records its environment's LABQ_* variables in a JSON file."""
    record = tmp_path / "notified.json"
    script = tmp_path / "notify.py"
    script.write_text(
        "import json, os\n"
        "labq = {k: v for k, v in os.environ.items() if k.startswith('LABQ_')}\n"
        f"open({str(record)!r}, 'w').write(json.dumps(labq))\n"
    )
    return f"{sys.executable} {script}", record


def test_notify_runs_when_the_run_ends(run_cli, tmp_path):
    command, record = notify_script(tmp_path)
    protocol, out = tmp_path / "one.toml", tmp_path / "run.h5"
    protocol.write_text(ONE_POINT.format(temperatures="20.0"))
    code, _, err = run_cli("run", protocol, "--bench", SIM, "--out", out, "--quiet", "--notify", command)
    assert code == 0, err
    env = json.loads(record.read_text())
    assert env["LABQ_RUN_FILE"] == str(out.resolve()) and env["LABQ_OUTCOME"] == "finished"
    assert env["LABQ_POINTS_STORED"] == env["LABQ_POINTS_PLANNED"] == "1"
    assert read_status(out)["state"] == "finished"


def test_notify_runs_when_an_alarm_stops_the_run(run_cli, tmp_path):
    command, record = notify_script(tmp_path)
    protocol, out, bench = tmp_path / "three.toml", tmp_path / "run.h5", tmp_path / "bench.toml"
    protocol.write_text(ONE_POINT.format(temperatures="20.0, 25.0, 30.0"))
    bench.write_text(SIM.read_text() + "\n[instruments.chamber.faults]\nalarm_at_s = 900.0\n")
    code, _, err = run_cli("run", protocol, "--bench", bench, "--out", out, "--quiet", "--notify", command)
    assert code == 1 and "alarm" in err
    env = json.loads(record.read_text())
    assert env["LABQ_OUTCOME"] == "alarm" and "alarm" in env["LABQ_MESSAGE"]
    assert read_status(out)["state"] == "alarm"


@pytest.mark.parametrize("command", ["", "no-such-program-labq-test --x", "'unclosed"])
def test_a_bad_notify_command_is_refused_before_anything_runs(run_cli, tmp_path, command):
    protocol, out = tmp_path / "one.toml", tmp_path / "run.h5"
    protocol.write_text(ONE_POINT.format(temperatures="20.0"))
    code, _, err = run_cli("run", protocol, "--bench", SIM, "--out", out, "--notify", command)
    assert code == 2 and err.count("\n") == 1 and "--notify" in err
    assert not out.exists()


def test_a_run_killed_mid_way_is_watched_as_killed(tmp_path):
    protocol, out = tmp_path / "three.toml", tmp_path / "run.h5"
    protocol.write_text(ONE_POINT.format(temperatures="20.0, 25.0, 30.0, 35.0"))
    run = subprocess.Popen(
        [sys.executable, "-m", "labq", "run", str(protocol), "--bench", str(SIM), "--out", str(out), "--quiet"],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and run.poll() is None:
            status = read_status(out)
            if status is not None and status["done"] >= 1:
                break
            time.sleep(0.05)
        assert run.poll() is None, "the run ended before it could be killed"
        run.kill()  # SIGKILL: no chance to say how it ended
        run.wait(timeout=30)
    finally:
        if run.poll() is None:
            run.kill()
    state = state_of(out)
    assert state["state"] == "killed" and 1 <= state["progress"]["stored"] < 4
    assert state["in_flight"] is None and f"labq run --resume {out}" in state["state_detail"]

"""What the abuse tests share: the CLI in a fresh process, the one-line-error contract, a file's digest,
the smallest real protocol."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
FULL = os.environ.get("LABQ_ABUSE_FULL") == "1"  # every sample, not the CI subset
SIM = REPO / "data/benches/sim.toml"

# Two ring-down points on the in-process simulated lab: the smallest real run (a few seconds).
TINY_PROTOCOL = """
[protocol]
name = "tiny"
duts = ["gyro1"]
method = "ringdown"

[setpoints]
temperature_c = [20.0, 22.0]

[settle]
temperature_hold_s = 60
drift_checks = 0
"""


def labq(
    *args: object, cwd: Path = REPO, env: dict[str, str] | None = None, timeout: float = 300
) -> tuple[int, str, str]:
    """`labq ARGS` in a fresh process: (exit status, stdout, stderr)."""
    proc = subprocess.run(
        [sys.executable, "-m", "labq", *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=timeout,
    )
    return proc.returncode, proc.stdout, proc.stderr


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def one_line_error(code: int, err: str) -> bool:
    """The CLI's contract for bad input: exit 2, one line `labq: ...` on stderr, no traceback."""
    return code == 2 and err.startswith("labq: ") and err.count("\n") == 1 and "Traceback" not in err


def cli(*args: object) -> tuple[int, str, str]:
    """`labq ARGS` in this process: (exit status, stdout, stderr)."""
    import contextlib
    import io

    from labq.cli import main

    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main([str(a) for a in args])
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return code, out.getvalue(), err.getvalue()


def isolated(action, *args: object) -> dict:
    """`action(*args)` in a forked child, so that a crash (a segfault in a C library) is seen, not suffered:
    `{"ok": result}` (JSON-able), `{"error": text}` for an exception, `{"crash": wait status}`."""
    import json
    import traceback

    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        os.close(read_fd)
        try:
            result = {"ok": action(*args)}
        except BaseException as exc:
            result = {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
        with os.fdopen(write_fd, "w") as fh:
            fh.write(json.dumps(result, default=str))
        os._exit(0)
    os.close(write_fd)
    with os.fdopen(read_fd) as fh:
        data = fh.read()
    _, status = os.waitpid(pid, 0)
    return json.loads(data) if data else {"crash": status}

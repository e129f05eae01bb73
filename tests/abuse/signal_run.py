"""`labq run` with a signal sent to itself at one phase of the run, then the bench's state written out.

    python tests/abuse/signal_run.py PHASE SIGNAL STATE.json -- <labq run arguments>

PHASE is where the signal arrives: `open` (opening the bench), `create` (writing the new run file),
`settle` (the first settling wait), `measure` (a measurement), `store` (inside storing a point),
`safe` (while the bench is being made safe after the run), `longwait` (0.5 s into a wait longer than
10 s, on a bench with a wall clock). SIGNAL is INT or TERM. Options after PHASE: `raise=NAME,...` makes
the safe-state step of those instruments raise a RuntimeError (a driver's bug).

On exit STATE.json holds the exit code, every in-process emulator's safe-state values (each SR830's
sine amplitude, the chamber's set point), when the signal was sent and when the run returned.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import labq.bench
import labq.runner.campaign as campaign
import labq.runner.conditions as conditions
import labq.store.image as image
import labq.store.writer as writer
from labq.bench.live import Bench
from labq.cli import main
from labq.runner.control import Control


def _install(phase: str, signum: int, raising: set[str], bench: list[Bench], sent: list[float]) -> None:
    def send() -> None:
        if not sent:
            sent.append(time.monotonic())
            os.kill(os.getpid(), signum)

    def before(obj: Any, name: str, when: str) -> None:
        real = getattr(obj, name, None)
        if real is None:  # (an older labq without this step: the phase is never reached)
            return

        def hooked(*args: Any, **kwargs: Any) -> Any:
            if phase == when:
                send()
            return real(*args, **kwargs)

        setattr(obj, name, hooked)

    real_open = labq.bench.open_bench

    def open_bench(*args: Any, **kwargs: Any) -> Bench:
        if phase == "open":
            send()
        opened = real_open(*args, **kwargs)
        bench.append(opened)
        for name, driver in opened.instruments.items():
            if name in raising:

                def broken(name: str = name) -> None:
                    raise RuntimeError(f"simulated driver bug in {name}'s safe state")

                driver.safe_state = broken  # type: ignore[method-assign]
        return opened

    labq.bench.open_bench = open_bench
    before(image, "write_image", "create")
    before(conditions, "hold_in_band", "settle")
    before(campaign, "measure_point", "measure")  # the engine measures through its campaign
    before(writer.RunWriter, "append", "store")
    before(Bench, "safe_state", "safe")
    real_wait = Control.wait

    def wait(self: Control, seconds: float) -> None:
        if phase == "longwait" and seconds > 10 and not sent:
            threading.Timer(0.5, send).start()
        real_wait(self, seconds)

    Control.wait = wait  # type: ignore[method-assign]


def _state(bench: list[Bench]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if not bench:
        return out
    for name, emulator in bench[0].emulators.items():
        inner = getattr(emulator, "inner", emulator)
        if hasattr(inner, "s") and "slvl" in inner.s:
            out[name] = {"sine_amplitude_v": inner.s["slvl"]}
    lab = bench[0].lab
    if lab is not None:
        out["chamber"] = {"setpoint_c": lab.chamber.setpoint_c}
    return out


def run() -> None:
    phase, signame, state_path = sys.argv[1:4]
    options = sys.argv[4 : sys.argv.index("--")]
    args = sys.argv[sys.argv.index("--") + 1 :]
    raising = {n for o in options if o.startswith("raise=") for n in o[len("raise=") :].split(",")}
    bench: list[Bench] = []
    sent: list[float] = []
    _install(phase, getattr(signal, f"SIG{signame}"), raising, bench, sent)
    code: Any = 0
    try:
        main(args)
    except SystemExit as exc:
        code = exc.code
    except BaseException as exc:  # a traceback: the test must see it
        code = f"{type(exc).__name__}: {exc}"
        raise
    finally:
        returned = time.monotonic()
        state = {
            "code": code,
            "instruments": _state(bench),
            "signal_sent": bool(sent),
            "seconds_to_stop": returned - sent[0] if sent else None,
        }
        Path(state_path).write_text(json.dumps(state))
    sys.exit(code if isinstance(code, int) else 1)


if __name__ == "__main__":
    run()

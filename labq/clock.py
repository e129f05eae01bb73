"""Clocks: the one notion of time shared by drivers, the runner and the simulated lab.

A driver never calls `time.sleep` or `time.monotonic` directly: it is handed a `Clock`, so the same
driver waits for real on a bench, instantly on the virtual clock of the in-process simulated lab, and
at a scaled rate against `labq sim serve --time-scale K`.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol


class Clock(Protocol):
    """Seconds, monotonic, and a way to wait."""

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


class _Baton:
    """Real-time concurrency for `run_concurrently`: one task holds the baton (talks to instruments) at a
    time and gives it up while it sleeps, so the tasks' waits overlap and no two use a link at once."""

    def __init__(self) -> None:
        self._baton = threading.Lock()
        self._members: set[int] = set()
        self._held = threading.local()  # depth of `atomic` sections of this thread

    def run(self, tasks: Sequence[Callable[[], Any]]) -> list[Any]:
        results: list[Any] = [None] * len(tasks)

        def body(k: int) -> None:
            with self._baton:
                self._members.add(threading.get_ident())
                try:
                    results[k] = tasks[k]()
                except BaseException as exc:  # handed back to the caller, never lost in a thread
                    results[k] = exc
                finally:
                    self._members.discard(threading.get_ident())

        threads = [threading.Thread(target=body, args=(k,), name=f"labq-task-{k}") for k in range(len(tasks))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        return results

    @contextlib.contextmanager
    def atomic(self) -> Iterator[None]:
        self._held.depth = getattr(self._held, "depth", 0) + 1
        try:
            yield
        finally:
            self._held.depth -= 1

    def sleep(self, seconds: float, sleep: Callable[[float], None]) -> None:
        if threading.get_ident() not in self._members or getattr(self._held, "depth", 0):
            sleep(seconds)
            return
        self._baton.release()
        try:
            sleep(seconds)
        finally:
            self._baton.acquire()


class WallClock:
    """Real time (a real bench)."""

    def __init__(self) -> None:
        self._baton = _Baton()

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self._baton.sleep(seconds, time.sleep)

    def run_concurrently(self, tasks: Sequence[Callable[[], Any]]) -> list[Any]:
        """Run `tasks` in threads whose waits overlap (one talks to the instruments at a time); each
        task's result, or the exception it raised, in task order."""
        return self._baton.run(tasks)

    def atomic(self) -> contextlib.AbstractContextManager[None]:
        """A section no other task of `run_concurrently` cuts into, even where it waits (one exchange
        with an instrument the tasks share)."""
        return self._baton.atomic()


class VirtualClock:
    """Deterministic simulated time: `sleep` advances `now` and costs no wall time.

    `run_concurrently` runs tasks as if at the same time, as a discrete-event simulation: each task has
    its own thread but only one runs at a time; a task that sleeps (or is charged transaction time)
    waits until it is the one that wakes first (ties: task order), and the clock jumps to that wake-up.
    So concurrent waits overlap (the lab time is the longest task's, not the sum), and the order of
    everything is fixed by the tasks alone: the same seed gives the same bytes."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = float(start_s)
        self._lock = threading.Lock()
        self._turn = threading.Condition(threading.Lock())
        self._wake: dict[int, float] = {}  # task -> clock time it wakes (the running one: now)
        self._task_of: dict[int, int] = {}  # thread ident -> task
        self._running: int | None = None
        self._held = threading.local()  # depth of `atomic` sections of this thread

    def now(self) -> float:
        return self._t

    @contextlib.contextmanager
    def atomic(self) -> Iterator[None]:
        """A section no other task cuts into: its waits advance the clock without handing on the turn
        (one exchange with an instrument the tasks share; a task asleep meanwhile wakes that much late)."""
        self._held.depth = getattr(self._held, "depth", 0) + 1
        try:
            yield
        finally:
            self._held.depth -= 1

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self.advance(seconds)

    def advance(self, seconds: float) -> None:
        """Move time forward (used by transports to charge transaction time)."""
        seconds = max(0.0, float(seconds))
        task = self._task_of.get(threading.get_ident()) if self._task_of else None
        if task is None or getattr(self._held, "depth", 0):
            with self._lock:
                self._t += seconds
            return
        if seconds == 0.0:
            return
        with self._turn:
            self._wake[task] = self._t + seconds
            self._hand_on()
            while self._running != task:
                self._turn.wait()

    def _hand_on(self) -> None:
        """Give the turn to the task that wakes first and move the clock to its wake-up (lock held)."""
        if not self._wake:
            self._running = None
            return
        task = min(self._wake, key=lambda k: (self._wake[k], k))
        self._t = max(self._t, self._wake[task])
        self._running = task
        self._turn.notify_all()

    def run_concurrently(self, tasks: Sequence[Callable[[], Any]]) -> list[Any]:
        """Run `tasks` as if at the same time (see the class); each task's result, or the exception it
        raised, in task order. Not re-entrant: a task must not call it."""
        if self._task_of:
            raise RuntimeError("run_concurrently is not re-entrant")
        results: list[Any] = [None] * len(tasks)
        ready = threading.Barrier(len(tasks) + 1)

        def body(k: int) -> None:
            with self._turn:
                self._task_of[threading.get_ident()] = k
            ready.wait()
            with self._turn:
                while self._running != k:
                    self._turn.wait()
            try:
                results[k] = tasks[k]()
            except BaseException as exc:  # handed back to the caller, never lost in a thread
                results[k] = exc
            finally:
                with self._turn:
                    self._wake.pop(k, None)
                    self._task_of.pop(threading.get_ident(), None)
                    self._hand_on()

        with self._turn:
            self._wake = {k: self._t for k in range(len(tasks))}
        threads = [threading.Thread(target=body, args=(k,), name=f"labq-task-{k}") for k in range(len(tasks))]
        for t in threads:
            t.start()
        ready.wait()
        with self._turn:
            self._hand_on()
        for t in threads:
            t.join()
        self._task_of.clear()
        return results


class ScaledClock:
    """Lab time running `scale` times faster than wall time (for `labq sim serve --time-scale`).

    Two processes that make a `ScaledClock` with the same scale and the same `epoch_wall_s` (a
    `time.time()` value) agree on lab time, so a bench file can give the runner the server's clock.
    """

    def __init__(self, scale: float = 1.0, epoch_wall_s: float | None = None) -> None:
        if scale <= 0:
            raise ValueError("time scale must be positive")
        self.scale = float(scale)
        self.epoch_wall_s = time.time() if epoch_wall_s is None else float(epoch_wall_s)
        self._baton = _Baton()

    def now(self) -> float:
        return (time.time() - self.epoch_wall_s) * self.scale

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self._baton.sleep(seconds / self.scale, time.sleep)

    def run_concurrently(self, tasks: Sequence[Callable[[], Any]]) -> list[Any]:
        """As `WallClock.run_concurrently`."""
        return self._baton.run(tasks)

    def atomic(self) -> contextlib.AbstractContextManager[None]:
        """As `WallClock.atomic`."""
        return self._baton.atomic()


def run_concurrently(clock: Clock, tasks: Sequence[Callable[[], Any]]) -> list[Any]:
    """`clock.run_concurrently(tasks)` where the clock has it, else the tasks one after another (same
    return: each result or exception, in task order)."""
    runner = getattr(clock, "run_concurrently", None)
    if runner is not None:
        return runner(tasks)
    results: list[Any] = []
    for task in tasks:
        try:
            results.append(task())
        except BaseException as exc:
            results.append(exc)
    return results

"""Long calls off the UI thread: a `Task` runs a function on a worker thread with progress and cancel.

A DCC's UI thread must never wait on the network. An operator starts a Task; a timer on the
UI thread calls `Tasks.poll` to show progress and to apply the finished ones (only the UI
thread may touch the scene). The function gets a `Work` handle: it reports progress, asks
whether it was cancelled, and registers what cancelling must stop (a gRPC call).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from .connection import Cancelled, CoactiveError

RUNNING, DONE, FAILED, CANCELLED = "running", "done", "failed", "cancelled"


@dataclass
class Work:
    """What a task's function sees: progress to report, a cancel flag, and stoppers to run on cancel."""

    what: str
    stage: str = ""
    done: float = 0.0
    total: float = 0.0
    _cancel: threading.Event = field(default_factory=threading.Event)
    _stoppers: list[Callable[[], Any]] = field(default_factory=list)

    def progress(self, stage: str, done: float, total: float) -> None:
        self.stage, self.done, self.total = stage, float(done), float(total)

    @property
    def fraction(self) -> float:
        return min(1.0, self.done / self.total) if self.total > 0 else 0.0

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def check(self) -> None:
        """Raise Cancelled when the user cancelled."""
        if self.cancelled:
            raise Cancelled(self.what)

    def on_cancel(self, stop: Callable[[], Any]) -> None:
        """Run `stop` (e.g. a gRPC call's `cancel`) when the task is cancelled; at once if it already was."""
        self._stoppers.append(stop)
        if self.cancelled:
            stop()


@dataclass
class Task:
    """`fn(work)` on a daemon thread; `apply(result)` is for the UI thread once it is done."""

    name: str
    work: Work
    apply: Callable[[Any], Any] | None = None
    state: str = RUNNING
    result: Any = None
    error: CoactiveError | None = None
    started: float = field(default_factory=time.monotonic)
    _thread: threading.Thread | None = None

    def cancel(self) -> None:
        self.work._cancel.set()
        for stop in list(self.work._stoppers):
            stop()

    def join(self, timeout: float | None = None) -> bool:
        self._thread.join(timeout)
        return not self._thread.is_alive()


def start(name: str, what: str, fn: Callable[[Work], Any], apply: Callable[[Any], Any] | None = None) -> Task:
    """Run `fn(work)` on a new daemon thread; the returned Task holds its state, result or error."""
    task = Task(name, Work(what), apply)

    def run():
        try:
            task.result = fn(task.work)
            task.state = CANCELLED if task.work.cancelled else DONE
        except Cancelled as e:
            task.error, task.state = e, CANCELLED
        except CoactiveError as e:
            task.error, task.state = e, (CANCELLED if task.work.cancelled else FAILED)
        except Exception as e:  # a bug of the client: shown to the user rather than lost on a thread
            task.error, task.state = CoactiveError(f"{what}: {type(e).__name__}: {e}", "INTERNAL"), FAILED

    task._thread = threading.Thread(target=run, name=f"coactive-{name}", daemon=True)
    task._thread.start()
    return task


class Tasks:
    """The running tasks of one client, at most one per name (starting a name that runs is refused)."""

    def __init__(self):
        self._tasks: dict[str, Task] = {}

    def start(self, name: str, what: str, fn: Callable[[Work], Any],
              apply: Callable[[Any], Any] | None = None) -> Task:
        running = self._tasks.get(name)
        if running is not None and running.state == RUNNING:
            raise CoactiveError(f"{running.work.what} is still running; wait for it or cancel it", "ABORTED")
        task = self._tasks[name] = start(name, what, fn, apply)
        return task

    def running(self) -> list[Task]:
        return [t for t in self._tasks.values() if t.state == RUNNING]

    def get(self, name: str) -> Task | None:
        return self._tasks.get(name)

    def poll(self) -> list[Task]:
        """The tasks that ended since the last poll, forgotten here; their `apply` has not run."""
        ended = [t for t in self._tasks.values() if t.state != RUNNING]
        for t in ended:
            del self._tasks[t.name]
        return ended

    def cancel_all(self) -> None:
        for t in self.running():
            t.cancel()

    def wait(self, timeout: float) -> bool:
        """Block until no task runs or `timeout` seconds passed (for scripts and tests); True when idle."""
        deadline = time.monotonic() + timeout
        for t in list(self._tasks.values()):
            if not t.join(max(0.0, deadline - time.monotonic())):
                return False
        return True

"""Where heavy work runs: outside the request threads, bounded, behind one small interface.

`Executor.submit(fn, *args)` returns a Task: its result (waited on with a timeout),
its progress as (stage, done, total), and cancel(). `LocalExecutor` runs each task in
its own worker process, at most `workers` at once and at most `queue` waiting; more
raises Busy, which the server turns into RESOURCE_EXHAUSTED. Processes come from a
forkserver (never a fork of the threaded gRPC server) that has the pipeline imported
already. A cancelled task's process is terminated. `map` runs many small pieces of work
(move validation, rollouts) on a pool of long-lived processes.
"""

from __future__ import annotations

import multiprocessing as mp
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Callable, Protocol

PRELOAD = ["service.worker", "service.music", "service.pipeline"]


class Busy(RuntimeError):
    """Too many heavy tasks are waiting; retry later."""


class Cancelled(RuntimeError):
    """The task was cancelled before it finished."""


class WorkerDied(RuntimeError):
    """The worker process ended without a result (killed, or out of memory)."""


class Task:
    def __init__(self):
        self.future: Future = Future()
        self.progress: tuple[str, float, float] = ("", 0.0, 0.0)
        self.on_progress: Callable[[str, float, float], None] | None = None
        self._cancel = threading.Event()

    def result(self, timeout: float | None = None):
        return self.future.result(timeout)

    def cancel(self) -> None:
        self._cancel.set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def done(self) -> bool:
        return self.future.done()


class Executor(Protocol):
    def submit(self, fn: Callable, *args, on_progress: Callable[[str, float, float], None] | None = None) -> Task: ...

    def map(self, fn: Callable, items, chunksize: int = 1) -> list: ...

    def shutdown(self) -> None: ...


def _orphan_watch(parent_pid: int) -> None:
    """End this worker when the server that owns it is gone (even after a kill -9)."""
    import os

    while True:
        time.sleep(1.0)
        if os.getppid() != parent_pid:
            os._exit(1)


def _child(conn, fn, args) -> None:
    import os

    threading.Thread(target=_orphan_watch, args=(os.getppid(),), daemon=True).start()

    def progress(stage, done, total):
        conn.send(("progress", (stage, float(done), float(total))))

    try:
        result = fn(*args, progress=progress)
    except BaseException as e:  # the parent re-raises it
        try:
            conn.send(("error", e))
        except Exception:
            conn.send(("error", RuntimeError(f"{type(e).__name__}: {e}")))
    else:
        conn.send(("ok", result))
    finally:
        conn.close()


class LocalExecutor:
    """Worker processes on this machine, `workers` at a time, `queue` more waiting."""

    def __init__(self, workers: int = 2, queue: int = 16):
        self.workers, self.queue = workers, queue
        self._ctx = mp.get_context("forkserver")
        self._ctx.set_forkserver_preload(PRELOAD)
        self._threads = ThreadPoolExecutor(workers, thread_name_prefix="coactive-worker")
        self._lock = threading.Lock()
        self._pending = 0
        self._pool = None

    def submit(self, fn: Callable, *args, on_progress=None) -> Task:
        with self._lock:
            if self._pending >= self.workers + self.queue:
                raise Busy(f"the server is busy: {self._pending} heavy tasks are running or queued "
                           f"(limit {self.workers + self.queue}); retry later")
            self._pending += 1
        task = Task()
        task.on_progress = on_progress
        self._threads.submit(self._run, task, fn, args)
        return task

    def _run(self, task: Task, fn, args) -> None:
        result, error = None, None
        try:
            if task.cancelled:
                raise Cancelled("cancelled before it started")
            result = self._in_process(task, fn, args)
        except BaseException as e:
            error = e
        with self._lock:
            self._pending -= 1
        if error is None:
            task.future.set_result(result)
        else:
            task.future.set_exception(error)

    def _in_process(self, task: Task, fn, args):
        parent, child = self._ctx.Pipe(duplex=False)
        proc = self._ctx.Process(target=_child, args=(child, fn, args), daemon=True)
        proc.start()
        child.close()
        try:
            while True:
                if task.cancelled:
                    raise Cancelled("cancelled while it ran")
                if parent.poll(0.1):
                    try:
                        kind, value = parent.recv()
                    except EOFError:
                        raise WorkerDied(f"the worker process ended without a result (exit code {proc.exitcode})")
                    if kind == "progress":
                        task.progress = value
                        if task.on_progress:
                            task.on_progress(*value)
                    elif kind == "ok":
                        return value
                    else:
                        raise value
                elif not proc.is_alive() and not parent.poll():
                    raise WorkerDied(f"the worker process ended without a result (exit code {proc.exitcode})")
        finally:
            if proc.is_alive():
                proc.terminate()
            proc.join(5)
            parent.close()

    def map(self, fn: Callable, items, chunksize: int = 1) -> list:
        """fn over items on a pool of `workers` long-lived processes, results in order.

        For many small pieces of work (validating moves, rollouts): the processes stay up
        between calls, so fn can keep a per-process cache (a loaded pybullet world).
        fn must be a module-level function; with workers <= 1 it runs in this process.
        """
        items = list(items)
        if self.workers <= 1:
            return [fn(item) for item in items]
        with self._lock:
            if self._pool is None:
                self._pool = self._ctx.Pool(self.workers)
        return self._pool.map(fn, items, chunksize)

    def shutdown(self) -> None:
        self._threads.shutdown(wait=False, cancel_futures=True)
        if self._pool is not None:
            self._pool.terminate()
            self._pool = None

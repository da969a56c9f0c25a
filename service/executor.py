"""Where heavy work runs: outside the request threads, bounded, behind one small interface.

`Executor.submit(fn, *args)` returns a Task: its result (waited on with a timeout),
its progress as (stage, done, total), and cancel(). `LocalExecutor` runs each task in
its own worker process, at most `workers` at once and at most `queue` waiting; more
raises Busy, which the server turns into RESOURCE_EXHAUSTED. Processes come from a
forkserver (never a fork of the threaded gRPC server) that has the pipeline imported
already. A cancelled task's process is terminated. `map` runs many small pieces of work
(move validation, rollouts) on a pool of long-lived processes.

`RayExecutor` does the same on a Ray cluster: a local one it starts (`local`), the one
this machine belongs to (`auto`), or one at an address. Ray workers import the project
by name, so on a remote cluster every node needs the same checkout installed in the
same Python environment (`pip install -e '.[ray]'`), or the cluster started with a
runtime_env that carries it; a local cluster started from the repository needs nothing.
`make_executor` picks one of the two.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import socket
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Callable, Protocol

PRELOAD = ["service.server.worker", "service.music.analysis", "service.pipeline"]
# seconds a local Ray session's GCS server may take to start: Ray waits 30 by default, and on a small
# machine whose cores are busy (a training, a parallel test run) its start can take longer than that
LOCAL_RAY_START_SECONDS = 120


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


def _admit(executor) -> None:
    """Take one of the executor's running-or-queued slots (its lock held), or raise Busy."""
    if executor._pending >= executor.workers + executor.queue:
        raise Busy(f"the server is busy: {executor._pending} heavy tasks are running or queued "
                   f"(limit {executor.workers + executor.queue}); retry later")
    executor._pending += 1


def _settle(executor, task: Task, work: Callable) -> None:
    """Run a task's work (unless it was cancelled first), free its slot, then resolve its future."""
    result, error = None, None
    try:
        if task.cancelled:
            raise Cancelled("cancelled before it started")
        result = work()
    except BaseException as e:
        error = e
    with executor._lock:
        executor._pending -= 1
    if error is None:
        task.future.set_result(result)
    else:
        task.future.set_exception(error)


def _orphan_watch(parent_pid: int) -> None:
    """End this worker when the server that owns it is gone (even after a kill -9)."""
    while True:
        time.sleep(1.0)
        if os.getppid() != parent_pid:
            os._exit(1)


def _child(conn, fn, args) -> None:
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
            _admit(self)
        task = Task()
        task.on_progress = on_progress
        self._threads.submit(self._run, task, fn, args)
        return task

    def _run(self, task: Task, fn, args) -> None:
        _settle(self, task, lambda: self._in_process(task, fn, args))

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


def fork_map(fn: Callable, items, workers: int = 1):
    """Yield fn(item) for each item, in order, on up to `workers` forked processes of this one.

    For a library call that splits its own work (babble episodes, lag tempos) and has no
    executor: the forks share what this process has loaded. With one worker or one item,
    or inside a daemonic process (a service worker, which may not start processes), the
    items run in turn here; the results are the same either way.
    """
    items = list(items)
    if workers <= 1 or len(items) <= 1 or mp.current_process().daemon:
        for item in items:
            yield fn(item)
        return
    with mp.get_context("fork").Pool(min(workers, len(items))) as pool:
        yield from pool.imap(fn, items)


def fork_shares(fn: Callable, count: int, share: Callable[[slice], object], workers: int = 1) -> list:
    """fn over `count` items in up to `workers` shares, each fork taking every n-th item, the results in order.

    For many small items of like cost (a vocabulary's moves), which one fork should take a
    share of: share(s) makes the job of the items in slice s, and fn(job) returns one result
    per item of it. The results are the same on any number of workers (`fork_map`).
    """
    n = max(1, workers)
    slices = [slice(i, None, n) for i in range(min(n, count))]
    out: list = [None] * count
    for s, results in zip(slices, fork_map(fn, [share(s) for s in slices], workers)):
        out[s] = list(results)
    return out


class ExecutorError(RuntimeError):
    """The executor cannot start (ray missing, a cluster out of reach); the message says what to do."""

def make_executor(workers: int = 2, queue: int = 16, ray: str | None = None) -> Executor:
    """Local worker processes, or a Ray cluster when `ray` is an address, `auto` or `local`."""
    if ray is None:
        return LocalExecutor(workers, queue)
    return RayExecutor(workers, queue, address=ray)


def _import_ray():
    try:
        import ray  # optional: the `ray` extra
    except ImportError:
        raise ExecutorError("ray is not installed: pip install 'coactive[ray]' (or pip install ray), "
                            "or leave out --ray to use local worker processes") from None
    return ray


def _reachable(address: str, seconds: float = 5.0) -> None:
    """A quick TCP check, because ray.init waits minutes on an address nobody answers."""
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise ExecutorError(f"--ray {address!r} is not HOST:PORT, ray://HOST:PORT, 'auto' or 'local'")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=seconds).close()
    except OSError as e:
        raise ExecutorError(f"cannot reach the Ray cluster at {address}: {e.strerror or e}; check the address "
                            f"(the head node's GCS port, 6379 by default) or start one with `ray start --head`") from None


def start_local_ray(ray, workers: int) -> None:
    """A Ray session on this machine with `workers` CPUs, given `LOCAL_RAY_START_SECONDS` to start
    (an operator's own RAY_gcs_server_port_wait_time_s is kept)."""
    os.environ.setdefault("RAY_gcs_server_port_wait_time_s", str(LOCAL_RAY_START_SECONDS))
    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)


def connect_ray(address: str = "local", workers: int = 2):
    """The ray module, initialised: reuse a running session, else start or join the one named."""
    ray = _import_ray()
    if ray.is_initialized():
        return ray
    if address == "local":
        start_local_ray(ray, workers)
        return ray
    if address != "auto":
        _reachable(address)
    try:
        ray.init(address=address, log_to_driver=False)
    except ConnectionError as e:
        raise ExecutorError(f"no Ray cluster at {address!r} ({e}); start one with `ray start --head`, "
                            f"or use --ray local for one on this machine") from None
    return ray


class _ProgressBoard:
    """A Ray actor the remote tasks report their progress to, collected by the executor."""
    def __init__(self):
        self.reports: dict[str, list] = {}

    def report(self, key: str, stage: str, done: float, total: float) -> None:
        self.reports.setdefault(key, []).append((stage, float(done), float(total)))

    def take(self, key: str) -> list:
        return self.reports.pop(key, [])


def _remote_call(board, key: str, fn, args):
    """What runs on a Ray worker: fn with a progress callback that reports to the board."""
    last = []

    def progress(stage, done, total):
        last[:] = [board.report.remote(key, stage, done, total)]

    try:
        return fn(*args, progress=progress)
    finally:
        if last:
            import ray  # optional: the `ray` extra

            ray.get(last[0])  # every report is on the board before the result is


def _remote_chunk(fn, chunk: list) -> list:
    return [fn(item) for item in chunk]


class RayExecutor:
    """Ray tasks, `workers` at a time, `queue` more waiting; same behaviour as LocalExecutor.

    A task that raises has its own exception raised from Task.result; a Ray worker that
    dies (killed, out of memory, its node lost) gives WorkerDied. Tasks are never retried.
    """

    def __init__(self, workers: int = 2, queue: int = 16, address: str = "local"):
        self.workers, self.queue, self.address = workers, queue, address
        self._started = not _import_ray().is_initialized()
        self._ray = ray = connect_ray(address, workers)
        self._board = ray.remote(num_cpus=0)(_ProgressBoard).remote()
        self._call = ray.remote(max_retries=0)(_remote_call)
        self._chunk = ray.remote(max_retries=0)(_remote_chunk)
        self._threads = ThreadPoolExecutor(workers, thread_name_prefix="coactive-ray")
        self._lock = threading.Lock()
        self._pending = 0
        self._count = 0

    def submit(self, fn: Callable, *args, on_progress=None) -> Task:
        with self._lock:
            _admit(self)
            self._count += 1
            key = f"{id(self)}-{self._count}"
        task = Task()
        task.on_progress = on_progress
        self._threads.submit(self._run, task, key, fn, args)
        return task

    def _run(self, task: Task, key: str, fn, args) -> None:
        _settle(self, task, lambda: self._on_ray(task, key, fn, args))

    def _deliver(self, task: Task, key: str) -> None:
        for report in self._ray.get(self._board.take.remote(key)):
            task.progress = report
            if task.on_progress:
                task.on_progress(*report)

    def _on_ray(self, task: Task, key: str, fn, args):
        ray = self._ray
        ref = self._call.remote(self._board, key, fn, args)
        while True:
            if task.cancelled:
                if not ray.wait([ref], timeout=0)[0]:
                    ray.cancel(ref, force=True)
                self._board.take.remote(key)
                raise Cancelled("cancelled while it ran")
            ready, _ = ray.wait([ref], timeout=0.1)
            self._deliver(task, key)
            if ready:
                return self._get(ref)

    def _get(self, ref):
        from ray import exceptions as rex  # optional: the `ray` extra

        try:
            return self._ray.get(ref)
        except rex.RayTaskError as e:
            cause = getattr(e, "cause", None)
            if isinstance(cause, BaseException):
                raise cause from None
            raise RuntimeError(str(e)) from None
        except (rex.WorkerCrashedError, rex.NodeDiedError, rex.RayActorError, rex.OutOfMemoryError,
                rex.LocalRayletDiedError, rex.ObjectLostError) as e:
            raise WorkerDied(f"the Ray worker ended without a result ({type(e).__name__})") from None
        except rex.TaskCancelledError:
            raise Cancelled("the task was cancelled on the cluster") from None

    def map(self, fn: Callable, items, chunksize: int = 1) -> list:
        """fn over items as Ray tasks of `chunksize` items each, results in order.

        Ray keeps its worker processes between tasks, so a per-process cache in fn's
        module is reused as on LocalExecutor. fn must be importable on the workers.
        When one item raises, the other chunks still run to their end: cancelling a
        task Ray has just finished can abort the driver (Ray 2.61, task_manager.cc).
        """
        items = list(items)
        chunksize = max(1, int(chunksize))
        refs = [self._chunk.remote(fn, items[i:i + chunksize]) for i in range(0, len(items), chunksize)]
        return [value for ref in refs for value in self._get(ref)]

    def shutdown(self) -> None:
        self._threads.shutdown(wait=False, cancel_futures=True)
        self._ray.kill(self._board)
        if self._started:
            self._ray.shutdown()

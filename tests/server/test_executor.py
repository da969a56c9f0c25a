"""The local executor: results, errors, progress, cancellation, its bound and map; make_executor's choice; fork_shares."""

import os
import sys
import time

import pytest

from service.executor import Busy, Cancelled, ExecutorError, LocalExecutor, fork_shares, make_executor


def square(x, progress):
    progress("square", 1, 1)
    return x * x, os.getpid()


def fail(progress):
    raise ValueError("bad input")


def sleep(seconds, progress):
    time.sleep(seconds)
    return seconds


CALLS = {"n": 0}


def double_slowly(x):
    """Later items finish first; CALLS counts the calls this process has served (a per-process cache)."""
    time.sleep(0.02 * (5 - x % 5))
    CALLS["n"] += 1
    return 2 * x, os.getpid(), CALLS["n"]


def reciprocal(x):
    return 1 / x


@pytest.fixture(scope="module")
def executor():
    ex = LocalExecutor(workers=2, queue=1)
    yield ex
    ex.shutdown()


def test_results_errors_and_progress_come_back_from_a_worker_process(executor):
    seen = []
    task = executor.submit(square, 7, on_progress=lambda *p: seen.append(p))
    value, pid = task.result(60)
    assert value == 49 and pid != os.getpid()
    assert seen == [("square", 1.0, 1.0)] and task.progress == ("square", 1.0, 1.0)
    with pytest.raises(ValueError, match="bad input"):
        executor.submit(fail).result(60)


def test_cancel_ends_a_running_task_and_the_queue_is_bounded(executor):
    tasks = [executor.submit(sleep, 30) for _ in range(3)]
    with pytest.raises(Busy, match="busy"):
        executor.submit(sleep, 0)
    for t in tasks:
        t.cancel()
    for t in tasks:
        with pytest.raises(Cancelled):
            t.result(60)
    assert executor.submit(square, 2).result(60)[0] == 4


def test_map_keeps_the_order_and_its_processes_between_calls(executor):
    first = executor.map(double_slowly, range(10))
    assert [r[0] for r in first] == [2 * x for x in range(10)]
    assert all(pid != os.getpid() for _, pid, _ in first)
    second = executor.map(double_slowly, range(10, 14), chunksize=2)
    assert [r[0] for r in second] == [20, 22, 24, 26]
    served = {}
    for _, pid, n in first + second:
        served.setdefault(pid, []).append(n)
    assert len(served) <= executor.workers
    for counts in served.values():
        assert counts == list(range(1, len(counts) + 1)), "each process kept its state across both calls"
    with pytest.raises(ZeroDivisionError):
        executor.map(reciprocal, [2, 0])


def test_map_with_one_worker_runs_in_this_process():
    ex = LocalExecutor(workers=1)
    try:
        assert [r[:2] for r in ex.map(double_slowly, [3, 1])] == [(6, os.getpid()), (2, os.getpid())]
    finally:
        ex.shutdown()


def test_make_executor_is_local_by_default_and_names_what_to_do_with_a_bad_ray_address(monkeypatch):
    ex = make_executor(2, 4)
    assert isinstance(ex, LocalExecutor) and (ex.workers, ex.queue) == (2, 4)
    ex.shutdown()
    with pytest.raises(ExecutorError, match="is not HOST:PORT"):
        make_executor(ray="nowhere")
    with pytest.raises(ExecutorError, match="cannot reach the Ray cluster at 127.0.0.1:1.*ray start --head"):
        make_executor(ray="127.0.0.1:1")
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ExecutorError, match="ray is not installed: pip install"):
        make_executor(ray="local")


def tagged_squares(job):
    """fork_shares' fn: each item squared, with the process that squared it."""
    return [(x * x, os.getpid()) for x in job]


def test_fork_shares_gives_each_fork_every_nth_item_and_the_results_in_order():
    items = list(range(7))
    alone = fork_shares(tagged_squares, len(items), lambda s: items[s], workers=1)
    shared = fork_shares(tagged_squares, len(items), lambda s: items[s], workers=3)
    assert [r for r, _ in alone] == [r for r, _ in shared] == [x * x for x in items]
    assert {pid for _, pid in alone} == {os.getpid()}
    by_share = [{pid for _, pid in shared[i::3]} for i in range(3)]
    assert all(len(p) == 1 for p in by_share) and os.getpid() not in set.union(*by_share)  # each share one fork
    assert fork_shares(tagged_squares, 0, lambda s: items[s], workers=2) == []
    assert [r for r, _ in fork_shares(tagged_squares, 2, lambda s: items[:2][s], workers=4)] == [0, 1]  # fewer items

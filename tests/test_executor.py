"""The local executor: results, errors, progress, cancellation and its bound."""

import os
import time

import pytest

from service.executor import Busy, Cancelled, LocalExecutor


def square(x, progress):
    progress("square", 1, 1)
    return x * x, os.getpid()


def fail(progress):
    raise ValueError("bad input")


def sleep(seconds, progress):
    time.sleep(seconds)
    return seconds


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

"""The agent node's planning thread: jobs run one at a time in the order they were queued,
a failing job is handed on (and ends the thread), and after `stop()` nothing more runs."""

from __future__ import annotations

import threading

from efe_glean_ros.nodes.serial_worker import SerialWorker

WAIT_S = 10.0  # bounded waits: the jobs themselves take microseconds


def test_jobs_run_in_order_one_at_a_time() -> None:
    done: list[int] = []
    running = threading.Lock()
    finished = threading.Event()
    worker = SerialWorker("test", on_error=lambda exc: None)

    def job(i: int) -> None:
        assert running.acquire(blocking=False), "two jobs ran at once"
        done.append(i)
        running.release()
        if i == 99:
            finished.set()

    for i in range(100):
        worker.submit(lambda i=i: job(i))
    assert finished.wait(WAIT_S)
    assert done == list(range(100))
    assert worker.stop(WAIT_S)


def test_a_failing_job_is_handed_on_and_ends_the_thread() -> None:
    errors: list[BaseException] = []
    handed = threading.Event()
    worker = SerialWorker("test", on_error=lambda exc: (errors.append(exc), handed.set()))
    ran: list[str] = []
    worker.submit(lambda: (_ for _ in ()).throw(ValueError("bad plan")))
    worker.submit(lambda: ran.append("after"))
    assert handed.wait(WAIT_S)
    assert [str(e) for e in errors] == ["bad plan"]
    assert worker.stop(WAIT_S) and ran == []


def test_nothing_runs_after_stop_and_a_running_job_is_waited_for() -> None:
    started, release = threading.Event(), threading.Event()
    ran: list[str] = []
    worker = SerialWorker("test", on_error=lambda exc: None)
    worker.submit(lambda: (started.set(), release.wait(WAIT_S), ran.append("long")))
    worker.submit(lambda: ran.append("queued"))
    assert started.wait(WAIT_S)
    assert not worker.stop(0.05)  # the long job is still running: not ended yet
    worker.submit(lambda: ran.append("late"))
    release.set()
    assert worker.stop(WAIT_S)
    assert ran == ["long"]


def test_jobs_of_one_key_keep_only_the_newest_depth_waiting() -> None:
    started, release, finished = threading.Event(), threading.Event(), threading.Event()
    ran: list[str] = []
    worker = SerialWorker("test", on_error=lambda exc: None)
    worker.submit(lambda: (started.set(), release.wait(WAIT_S)))
    assert started.wait(WAIT_S)  # the thread is busy: what follows waits
    for i in range(5):
        worker.submit(lambda i=i: ran.append(f"pos{i}"), "position", 2)
        worker.submit(lambda i=i: ran.append(f"trial{i}"), "trial")  # no bound
    worker.submit(finished.set)
    release.set()
    assert finished.wait(WAIT_S) and worker.stop(WAIT_S)
    assert ran == ["trial0", "trial1", "trial2", "pos3", "trial3", "pos4", "trial4"]

"""One thread that runs submitted jobs in the order they came: the agent node's planning
thread, fed by callbacks that only queue.

Why not rclpy's MultiThreadedExecutor with a mutually exclusive group for the inputs: Jazzy's
executor hands every ready entity of the group to its pool at once (a step's position, colour
and range arrive together); all but one find the group busy, give their entity back and wake
the executor, which hands it out again. On two cores that loop took most of a core and the
interpreter lock while a step waited, and in realtime the agent answered steps up to seconds
late. Here the node spins a single-threaded executor whose callbacks queue a job each, so
that its parameter services answer while a plan runs, and this thread runs the jobs one
after the other, so that a plan never interleaves with the inputs it uses.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable


class SerialWorker:
    """Runs jobs in submission order on a thread of its own until `stop()`; a job that
    raises ends the thread and reaches `on_error` (unless stopping, when it is expected)."""

    def __init__(self, name: str, on_error: Callable[[BaseException], None]) -> None:
        self._jobs: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self._stopping = threading.Event()
        self._on_error = on_error
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: Callable[[], None]) -> None:
        """Queue `job` (nothing once stopping)."""
        if not self._stopping.is_set():
            self._jobs.put(job)

    def stop(self, timeout_s: float) -> bool:
        """Run no further job and wait, at most `timeout_s`, for the running one; True if
        the thread has ended."""
        self._stopping.set()
        self._jobs.put(None)
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None or self._stopping.is_set():
                return
            try:
                job()
            except Exception as exc:  # noqa: BLE001 - handed on whole, to end the node
                if not self._stopping.is_set():  # a fault while the node is torn down
                    self._on_error(exc)  # under it is not news
                return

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

import threading
from collections import deque
from collections.abc import Callable, Hashable


class SerialWorker:
    """Runs jobs in submission order on a thread of its own until `stop()`; a job that
    raises ends the thread and reaches `on_error` (unless stopping, when it is expected).

    Jobs of one `key` keep at most `depth` waiting, the oldest dropped first: the keep-last
    history of the subscription they come from, so that a flood of messages queues no more
    here than DDS would have kept for a busy reader."""

    def __init__(self, name: str, on_error: Callable[[BaseException], None]) -> None:
        self._jobs: deque[tuple[Hashable, Callable[[], None]]] = deque()
        # jobs waiting per key, kept rather than counted: a 1 kHz flood submits into a
        # queue of up to every topic's depth, where a scan per message grows with the queue
        self._waiting: dict[Hashable, int] = {}
        self._ready = threading.Condition()
        self._stopping = False
        self._on_error = on_error
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: Callable[[], None], key: Hashable = None,
               depth: int | None = None) -> None:
        """Queue `job` (nothing once stopping), dropping the oldest waiting job of `key`
        beyond `depth` (None: no bound)."""
        with self._ready:
            if self._stopping:
                return
            if depth is not None and self._waiting.get(key, 0) >= depth:
                oldest = next(i for i, (k, _) in enumerate(self._jobs) if k == key)
                del self._jobs[oldest]
                self._waiting[key] -= 1
            self._jobs.append((key, job))
            self._waiting[key] = self._waiting.get(key, 0) + 1
            self._ready.notify()

    def stop(self, timeout_s: float) -> bool:
        """Run no further job and wait, at most `timeout_s`, for the running one; True if
        the thread has ended."""
        with self._ready:
            self._stopping = True
            self._ready.notify()
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def _run(self) -> None:
        while True:
            with self._ready:
                while not self._jobs and not self._stopping:
                    self._ready.wait()
                if self._stopping:
                    return
                key, job = self._jobs.popleft()
                self._waiting[key] -= 1
            try:
                job()
            except Exception as exc:  # noqa: BLE001 - handed on whole, to end the node
                with self._ready:
                    stopping = self._stopping
                if not stopping:  # a fault while the node is torn down under it is
                    self._on_error(exc)  # not news
                return

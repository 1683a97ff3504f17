"""`efe-glean experiment --executor ray`: the same trials as Ray tasks, for users who outgrow
one machine. Ray is an optional extra, pinned in requirements-ray.lock (`EFE_WITH_RAY=1
launch_scripts/setup.sh`); without it the executor says so.

One actor per worker loads the model once (as a local worker process does) and runs the
trials it is given; each trial is still seeded by (run seed, index) alone, so the summary is
the same as with local workers. With `--address` the driver joins that cluster (every node
needs this package installed, and `--model`, if given, must be a path every node can read);
without it Ray starts a local instance with `--workers` CPUs and stops it at the end.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence


class _TrialActor:
    def __init__(self, init: tuple) -> None:
        from efe_glean_ros.experiments.worker import init_worker

        init_worker(*init)

    def run(self, seed: int, index: int) -> dict:
        from efe_glean_ros.experiments.worker import run_trial_here

        return run_trial_here(seed, index)


def run_on_ray(init: tuple, seed: int, todo: Sequence[int], workers: int,
               address: str | None) -> Iterator[dict]:
    """Finished trials in completion order from `workers` Ray actors."""
    import ray  # the command checked that it is installed

    ray.init(address=address, num_cpus=None if address else workers,
             include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        actor_class = ray.remote(num_cpus=1)(_TrialActor)
        actors = [actor_class.remote(init) for _ in range(min(workers, len(todo)))]
        queue = list(todo)
        pending = {}
        for actor in actors:
            if queue:
                pending[actor.run.remote(seed, queue.pop(0))] = actor
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            actor = pending.pop(ref)
            if queue:
                pending[actor.run.remote(seed, queue.pop(0))] = actor
            yield ray.get(ref)
    finally:
        ray.shutdown()

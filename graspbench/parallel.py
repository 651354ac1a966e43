"""The local process pool (kept for callers of `run_pool`); the implementation is
`graspbench.workunits.LocalBackend`, one of the two backends behind the parallel stages.

Workers are spawned (no forked GL or JAX state) with the offscreen GL backend the parent selected
and one BLAS thread each; they report progress by putting counts on a queue that the parent drains
while it waits. An exception in a job, or a KeyboardInterrupt in the parent, cancels what has not
started and propagates: finished jobs have already been handed to `finished`, so nothing is lost.
"""

from __future__ import annotations

from typing import Any, Callable


def run_pool(fn: Callable[[Any], Any], jobs: list, workers: int, backend: str,
             initializer: Callable[[dict[str, str], Any], None], finished: Callable[[Any], None],
             counted: Callable[[int], None], tick: Callable[[], None], every: float = 0.5,
             replace: Callable[[Any], bool] | None = None) -> None:
    """Run `fn(job)` for every job on `workers` spawned processes (GL backend `backend`); see
    `graspbench.workunits.LocalBackend.map` (`replace(result)`: retire the worker that returned it)."""
    from graspbench.render import backend_env
    from graspbench.workunits import LocalBackend

    LocalBackend(workers).map(fn, jobs, finished=finished, counted=counted, tick=tick, initializer=initializer,
                              env=backend_env(backend), every=every, replace=replace)

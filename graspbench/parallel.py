"""One process pool for the stages that fan work out over cores (dataset shards, evaluation chunks).

Workers are spawned (no forked GL or JAX state) with the offscreen GL backend the parent selected
and one BLAS thread each; they report progress by putting counts on a queue that the parent drains
while it waits. An exception in a job, or a KeyboardInterrupt in the parent, cancels what has not
started and propagates: finished jobs have already been handed to `finished`, so nothing is lost.
"""

from __future__ import annotations

import multiprocessing
import queue as queue_mod
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Callable


def run_pool(fn: Callable[[Any], Any], jobs: list, workers: int, backend: str,
             initializer: Callable[[dict[str, str], Any], None], finished: Callable[[Any], None],
             counted: Callable[[int], None], tick: Callable[[], None], every: float = 0.5) -> None:
    """Run `fn(job)` for every job on `workers` spawned processes.

    `initializer(env, queue)` runs in each worker (it applies `env` and keeps `queue.put` to report
    counts); `finished(result)` gets each result in the parent as it arrives, `counted(n)` each count a
    worker reported, `tick()` is called every `every` seconds."""
    from graspbench.render import backend_env

    ctx = multiprocessing.get_context("spawn")
    q = ctx.Queue()
    env = {**backend_env(backend), "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    last = 0.0
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx, initializer=initializer,
                             initargs=(env, q)) as pool:
        pending = {pool.submit(fn, job) for job in jobs}
        try:
            while pending:
                done, pending = wait(pending, timeout=every, return_when=FIRST_COMPLETED)
                while True:
                    try:
                        counted(q.get_nowait())
                    except queue_mod.Empty:
                        break
                for fut in done:
                    finished(fut.result())
                now = time.perf_counter()
                if now - last > every:
                    tick()
                    last = now
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise

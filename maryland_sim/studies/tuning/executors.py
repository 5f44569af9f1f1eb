"""Where evaluations run: one `concurrent.futures.Executor` whichever the place.

- this process: `InlineExecutor`, which runs each task as it is submitted;
- local worker processes: `ProcessPoolExecutor` (spawned, as numba's OpenMP threads do not
  survive a fork), each worker keeping its own Runner;
- a dask.distributed cluster: `distributed.Client(address).get_executor()`.

`open_workers` picks one and says how many tasks to give it at once (`slots`, the chunks a
population is split into) and how many numba threads each task should use, so that the cores
are shared out and not oversubscribed. A study that runs whole searches as tasks can submit
them to the same executor.

Local workers count their pool's running tasks in shared memory (`idle_core_share`): at the tail
of a task list, when fewer tasks run than there are workers, a running task takes the idle
cores' threads at its next batch instead of leaving them idle. (Results do not depend on the
number of threads: every case of a batch is computed alone.)

Local workers end with their parent: leaving `Workers` by an exception (Ctrl-C, SIGTERM turned
into one by the command line, a failed task) terminates them at once instead of waiting for
their tasks, a worker ignores SIGINT (a Ctrl-C is the parent's to handle), and a worker whose
parent is gone however it died exits by itself. With the workers, multiprocessing's resource
tracker ends too.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Callable

from maryland_sim.base.config import ConfigError

# In a local worker process: the shared count of its pool's running tasks, and the cores.
_BUSY: Any = None
_CORES = 0


#: How often [s] a local worker looks whether its parent is still there, and how long [s] a
#: terminated worker is given to end before it is killed.
PARENT_CHECK_PERIOD = 0.5
TERMINATE_GRACE = 3.0


def _init_worker(busy: Any, cores: int, parent: int) -> None:
    global _BUSY, _CORES
    _BUSY, _CORES = busy, int(cores)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True,
                     name="exit-with-parent").start()


def _exit_with_parent(parent: int) -> None:
    """In a local worker: end this process once its parent process is gone."""
    while os.getppid() == parent:
        time.sleep(PARENT_CHECK_PERIOD)
    os._exit(1)


def _counted(fn: Callable, /, *args, **kwargs):
    """fn(*args, **kwargs), counted among the pool's running tasks while it runs."""
    with _BUSY.get_lock():
        _BUSY.value += 1
    try:
        return fn(*args, **kwargs)
    finally:
        with _BUSY.get_lock():
            _BUSY.value -= 1


def idle_core_share(threads: int) -> int:
    """The numba threads a task may use now: `threads` (its share of the cores), or, in a local
    worker process while fewer of its pool's tasks run than there are cores, the cores over the
    running tasks. 0 (numba's default) stays 0; outside a local pool, `threads`."""
    if _BUSY is None or threads <= 0:
        return threads
    return max(threads, _CORES // max(1, _BUSY.value))


class _CountingProcessPool(ProcessPoolExecutor):
    """A ProcessPoolExecutor whose workers count their running tasks (`idle_core_share`)."""

    def __init__(self, max_workers: int, cores: int):
        ctx = multiprocessing.get_context("spawn")
        super().__init__(max_workers=max_workers, mp_context=ctx, initializer=_init_worker,
                         initargs=(ctx.Value("i", 0), cores, os.getpid()))

    def submit(self, fn, /, *args, **kwargs):
        return super().submit(_counted, fn, *args, **kwargs)

    def terminate_workers(self) -> None:
        """Drop the queued tasks and end the worker processes now (SIGTERM, then SIGKILL after
        TERMINATE_GRACE), without waiting for their running tasks."""
        processes = list((self._processes or {}).values())
        self.shutdown(wait=False, cancel_futures=True)
        # CPython 3.11's pool manager, seeing its workers gone, sets an exception on every
        # pending future and raises InvalidStateError (a traceback from its thread) on one that
        # is already cancelled or done (3.12 skips those): leave it only the futures still open
        pending = getattr(self, "_pending_work_items", {})
        for work_id, item in list(pending.items()):
            if item.future.done():
                pending.pop(work_id, None)
        for p in processes:
            if p.is_alive():
                p.terminate()
        deadline = time.monotonic() + TERMINATE_GRACE
        for p in processes:
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(1.0)


class InlineExecutor(Executor):
    """Runs each submitted call at once, in this thread; its exception lands in the Future (a
    KeyboardInterrupt goes straight up)."""

    def submit(self, fn: Callable, /, *args, **kwargs) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as exc:   # noqa: BLE001 - raised again by future.result()
            future.set_exception(exc)
        return future


@dataclass
class Workers:
    """An executor with what a caller needs to feed it: the number of tasks it runs at once
    (`slots`) and the numba threads each task should use (`threads`, 0: numba's default)."""

    executor: Executor
    slots: int
    threads: int
    description: str
    _close: Callable[[], None] | None = field(default=None, repr=False)   # None: shutdown()
    _abort: Callable[[], None] | None = field(default=None, repr=False)   # None: close()

    def close(self) -> None:
        """Shut the executor down: drop queued tasks, wait for running ones (and close the
        dask client, if this opened it)."""
        if self._close is None:
            self.executor.shutdown(wait=True)
        else:
            self._close()

    def abort(self) -> None:
        """Shut the executor down at once: drop queued tasks and end local worker processes
        without waiting for their running tasks."""
        if self._abort is None:
            self.close()
        else:
            self._abort()

    def __enter__(self) -> "Workers":
        return self

    def __exit__(self, exc_type, *exc) -> None:
        """Close; left by an exception (an interrupt or a failure), abort."""
        if exc_type is None:
            self.close()
        else:
            self.abort()


def open_workers(workers: int = 1, dask: Any = None, threads: int = 0) -> Workers:
    """The executor for `workers` and `dask`: dask (a scheduler address or a
    `distributed.Client`; `workers` > 1 then sets the number of chunks, default one per dask
    thread), else `workers` local processes (> 1), else this process.

    `threads` sets the numba threads per task; 0 takes the place's default: numba's own in this
    process, the cores shared out over local processes, 1 per dask thread. (A search that runs
    as a task inside a worker passes the worker's share here.)
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"--workers: expected a positive number of processes, got {workers!r}")
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise ConfigError(f"threads: expected a non-negative number of numba threads, "
                          f"got {threads!r}")
    if dask is not None:
        return _dask_workers(dask, workers if workers > 1 else None, threads or 1)
    if workers > 1:
        threads = threads or max(1, (os.cpu_count() or 1) // workers)
        pool = _CountingProcessPool(workers, os.cpu_count() or 1)
        return Workers(pool, workers, threads,
                       f"{workers} local worker processes x {threads} thread(s), "
                       f"one batch per worker, idle cores lent to the running tasks",
                       lambda: pool.shutdown(wait=True, cancel_futures=True),
                       pool.terminate_workers)
    where = f"{threads} thread(s)" if threads else "the cores"
    return Workers(InlineExecutor(), 1, threads,
                   f"in this process (one batch, cases in parallel over {where})")


def _dask_workers(dask: Any, chunks: int | None, threads: int) -> Workers:
    from distributed import Client

    own = not isinstance(dask, Client)
    if own:
        try:
            client = Client(dask, timeout="10s")
        except (OSError, ValueError) as exc:   # unreachable, or not an address
            raise ConfigError(f"--dask {dask}: cannot connect to the dask scheduler: {exc}"
                              ) from None
    else:
        client = dask
    nthreads = sum(client.nthreads().values())
    address = client.scheduler.address if client.scheduler is not None else str(dask)
    if nthreads < 1:
        if own:
            client.close()
        raise ConfigError(f"--dask {address}: the dask cluster has no workers")
    slots = int(chunks) if chunks else nthreads
    # pure=False: a task is a computation to run, not a value to deduplicate by its arguments
    executor = client.get_executor(pure=False)

    def close() -> None:
        executor.shutdown(wait=True)
        if own:
            client.close()

    return Workers(executor, slots, threads,
                   f"dask cluster {address} "
                   f"({len(client.nthreads())} workers), {slots} batches per generation", close)

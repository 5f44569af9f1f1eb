"""The study as a list of independent tasks, each kept on disk once finished.

A `Task` is a module-level function and its (picklable) arguments; its id is a digest of the
function and the arguments, so a changed setting makes a new task and never reuses a stale
result. `TaskStore` keeps each finished task's value as one pickle file, written to a temporary
name and renamed into place, so an interrupted study (Ctrl-C or SIGKILL) leaves only whole
results; `run_tasks` skips the ones on disk, so a resumed study redoes nothing and, the tasks
being deterministic, gives the numbers of an uninterrupted one.

Tasks run on a `concurrent.futures.Executor` (`tuning.executors.open_workers`: this process,
local worker processes, or a dask cluster), one line per finished task with the time left
estimated from the work done so far (a task's `cost` is its closed-loop case-seconds). The
tasks to run are submitted longest first.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import time
from concurrent.futures import FIRST_COMPLETED, Executor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from maryland_sim.studies.tuning.executors import InlineExecutor
from maryland_sim.studies.tuning.search import format_duration


@dataclass(frozen=True)
class Task:
    """One unit of the study: `fn(*args)`, named `label`, costing `cost` case-seconds."""

    label: str
    fn: Callable
    args: tuple
    cost: float = 1.0

    @property
    def id(self) -> str:
        """Digest of the function and its arguments: the file name of its result."""
        text = repr((self.fn.__module__, self.fn.__qualname__, self.args))
        return f"{self.label.replace(' ', '-')}-{hashlib.sha1(text.encode()).hexdigest()[:16]}"


class TaskStore:
    """Finished tasks' values under `root`, one pickle per task id."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    def path(self, task: Task) -> Path:
        return self.root / f"{task.id}.pkl"

    def done(self, task: Task) -> bool:
        return self.path(task).is_file()

    def load(self, task: Task) -> Any:
        with open(self.path(task), "rb") as f:
            return pickle.load(f)

    def save(self, task: Task, value: Any) -> None:
        """Write atomically: a temporary file in the same folder, then a rename."""
        final = self.path(task)
        tmp = final.with_name(f".{final.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, final)


def run_tasks(tasks: Sequence[Task], store: TaskStore, executor: Executor,
              printer: Callable[[str], None] | None = print, stage: str = "") -> list:
    """Values of `tasks` in order: from the store where finished, else run on `executor` and
    stored as each finishes. Prints one line per finished task with the time left."""
    tasks = list(tasks)
    values: list = [None] * len(tasks)
    todo = []
    for j, t in enumerate(tasks):
        if store.done(t):
            values[j] = store.load(t)
        else:
            todo.append(j)
    if printer is not None and len(todo) < len(tasks):
        printer(f"{stage}{len(tasks) - len(todo)} of {len(tasks)} tasks already on disk, "
                f"{len(todo)} to run")
    if not todo:
        return values
    # longest first (a stable sort: equal costs keep their order), so that the last tasks to
    # finish are short ones and no worker idles long at the end of the list
    todo.sort(key=lambda j: -tasks[j].cost)
    total = sum(tasks[j].cost for j in todo)
    t0, done_cost, n_done = time.perf_counter(), 0.0, 0

    def finished(j: int, value: Any, wall: float | None = None) -> None:
        nonlocal done_cost, n_done
        store.save(tasks[j], value)
        values[j] = value
        done_cost += tasks[j].cost
        n_done += 1
        if printer is not None:
            elapsed = time.perf_counter() - t0
            left = elapsed * (total - done_cost) / done_cost if done_cost > 0 else float("nan")
            printer(f"{stage}[{n_done}/{len(todo)}] {tasks[j].label} done; elapsed "
                    f"{format_duration(elapsed)}, left ~{format_duration(left)}")

    if isinstance(executor, InlineExecutor):
        for j in todo:                      # one at a time, each stored as soon as it is done
            finished(j, tasks[j].fn(*tasks[j].args))
        return values
    futures = {executor.submit(tasks[j].fn, *tasks[j].args): j for j in todo}
    try:
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                finished(futures[f], f.result())
    finally:
        for f in futures:
            f.cancel()
    return values

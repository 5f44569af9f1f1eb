"""The study as a list of independent tasks, each kept on disk once finished.

A `Task` is a module-level function and its (picklable) arguments. `TaskStore` keeps each
finished task's value as one JSON file (`task_json`: data that reads back to the same numbers,
bit for bit, and can run nothing), named by a digest of the function and the arguments and
holding

- the digest of the task's inputs: the function, its arguments (settings, seed, controller,
  rig, run) and the code that computes it (`code_version`: the sources of the computing
  packages, the numerical libraries' versions, the store's format version);
- the digest of its own content.

A file that cannot be read or parsed, that another format or another version of the code
wrote, whose inputs are not the task's or whose content does not match its digest is named in
one warning line and its task computed again. Each file is written to a temporary name and
renamed into place, so an interrupted study (Ctrl-C or SIGKILL) leaves only whole results;
`run_tasks` takes the ones on disk, so a resumed study redoes nothing and, the tasks being
deterministic, gives the numbers of an uninterrupted one.

Tasks run on a `concurrent.futures.Executor` (`tuning.executors.open_workers`: this process,
local worker processes, or a dask cluster), one line per finished task with the time left
estimated from the work done so far (a task's `cost` is its closed-loop case-seconds). The
tasks to run are submitted longest first.
"""

from __future__ import annotations

import functools
import importlib
import json
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Executor, wait
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Sequence

from maryland_sim.base.output_paths import output_dir
from maryland_sim.studies.study.task_json import canonical_text, decode, digest, encode
from maryland_sim.studies.tuning.executors import InlineExecutor
from maryland_sim.studies.tuning.search import format_duration

#: What a task file says it is, and the version of its layout this code reads and writes.
STORE_FORMAT = "maryland study task"
STORE_VERSION = 1
#: The packages whose code computes the tasks' values, and the libraries they compute with.
COMPUTING_PACKAGES = ("maryland_control", "maryland_sim.base", "maryland_sim.model",
                      "maryland_sim.loop", "maryland_sim.studies")
LIBRARIES = ("numpy", "numba", "scipy", "pymoo")
SUFFIX = ".json"


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """Digest of what computes a task besides its arguments: the store's format version, the
    Python and library versions and every source file of the computing packages."""
    parts = [f"{STORE_FORMAT} {STORE_VERSION}", f"python {sys.version}"]
    parts += [f"{lib} {metadata.version(lib)}" for lib in LIBRARIES]
    for name in COMPUTING_PACKAGES:
        root = Path(importlib.import_module(name).__file__ or "").parent
        for path in sorted(root.rglob("*.py")):
            parts.append(f"{name}/{path.relative_to(root).as_posix()} "
                         f"{digest(path.read_text(errors='replace'))}")
    return digest("\n".join(parts))


@dataclass(frozen=True)
class Task:
    """One unit of the study: `fn(*args)`, named `label`, costing `cost` case-seconds."""

    label: str
    fn: Callable
    args: tuple
    cost: float = 1.0

    @property
    def digest(self) -> str:
        """Digest of the function and its arguments (SHA-256, hex)."""
        return digest(repr((self.fn.__module__, self.fn.__qualname__, self.args)))

    @property
    def id(self) -> str:
        """The file name of its result, without the suffix: the label and the digest's start."""
        return f"{self.label.replace(' ', '-')}-{self.digest[:16]}"

    def inputs_digest(self) -> str:
        """Digest of everything that defines the task's value: its function and arguments and
        `code_version`."""
        return digest(f"{self.digest} {code_version()}")


class UntrustedResult(ValueError):
    """A stored result that is not used: why, in words."""


def _warn_stderr(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr, flush=True)


class TaskStore:
    """Finished tasks' values under `root`, one JSON file per task id; `warn` gets one line
    for each file that is not used and for files that are no task result of this format."""

    def __init__(self, root: str | Path, warn: Callable[[str], None] = _warn_stderr):
        self.root = output_dir(root, "the task store")
        self.warn = warn
        others = sorted(p.name for p in self.root.iterdir()
                        if not p.name.startswith(".") and p.suffix != SUFFIX)
        if others:
            more = f" and {len(others) - 3} more" if len(others) > 3 else ""
            warn(f"{self.root}: {len(others)} file(s) that are not task results of this "
                 f"version are ignored, never opened: {', '.join(others[:3])}{more}")

    def path(self, task: Task) -> Path:
        return self.root / f"{task.id}{SUFFIX}"

    def load(self, task: Task) -> tuple[bool, Any]:
        """(True, value) of the task's stored result; (False, None) if there is none, or if
        it cannot be used (said in one warning line: the task is to be computed again)."""
        path = self.path(task)
        if not path.exists():
            return False, None
        try:
            return True, self._read(path, task)
        except UntrustedResult as exc:
            self.warn(f"{path}: {exc}; computing the task again")
            return False, None

    def _read(self, path: Path, task: Task) -> Any:
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise UntrustedResult(f"cannot be read ({exc.strerror or exc})") from None
        if not raw.strip():
            raise UntrustedResult("empty, not a task result")
        try:
            doc = json.loads(raw.decode("utf-8"))
        except UnicodeDecodeError:
            raise UntrustedResult("not a task result (not UTF-8 text: binary, or another "
                                  "format)") from None
        except (ValueError, RecursionError) as exc:
            raise UntrustedResult(f"not a task result (not JSON: {str(exc)[:80]})") from None
        if not isinstance(doc, dict) or doc.get("format") != STORE_FORMAT:
            raise UntrustedResult(f"not a task result (no 'format: {STORE_FORMAT}')")
        if doc.get("version") != STORE_VERSION:
            raise UntrustedResult(f"written in task format version {doc.get('version')!r}; "
                                  f"this version reads {STORE_VERSION}")
        if doc.get("code") != code_version():
            raise UntrustedResult("written by another version of the code or of its libraries "
                                  f"({', '.join(LIBRARIES)})")
        if doc.get("inputs") != task.inputs_digest():
            raise UntrustedResult("holds the result of other inputs than this task's")
        if "value" not in doc or doc.get("content") != digest(canonical_text(doc["value"])):
            raise UntrustedResult("its content does not match its digest (changed or damaged "
                                  "since it was written)")
        try:
            return decode(doc["value"])
        except ValueError as exc:
            raise UntrustedResult(f"its value is malformed ({exc})") from None

    def save(self, task: Task, value: Any) -> Any:
        """Store `value` as the task's result; returns it as it reads back (tuples, arrays,
        plain floats), so that a computed value and a stored one are alike. Written
        atomically: a temporary file in the same folder, then a rename."""
        encoded = encode(value)
        text = json.dumps({"format": STORE_FORMAT, "version": STORE_VERSION,
                           "task": task.label, "inputs": task.inputs_digest(),
                           "code": code_version(),
                           "content": digest(canonical_text(encoded)), "value": encoded},
                          allow_nan=True)
        final = self.path(task)
        tmp = final.with_name(f".{final.name}.{os.getpid()}.tmp")
        try:
            with open(tmp, "w", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, final)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            self.warn(f"{final}: cannot be stored ({exc.strerror or exc}); the result is kept "
                      "for this run only")
        return decode(json.loads(text)["value"])


def run_tasks(tasks: Sequence[Task], store: TaskStore, executor: Executor,
              printer: Callable[[str], None] | None = print, stage: str = "") -> list:
    """Values of `tasks` in order: from the store where finished, else run on `executor` and
    stored as each finishes. Prints one line per finished task with the time left."""
    tasks = list(tasks)
    values: list = [None] * len(tasks)
    todo = []
    for j, t in enumerate(tasks):
        found, value = store.load(t)
        if found:
            values[j] = value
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
        values[j] = store.save(tasks[j], value)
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

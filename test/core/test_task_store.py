"""The study's task store holds data, not code: JSON with digests, exact numbers; a file it
cannot trust is one warning line and its task computed again, and a pickle is never loaded.

Toy tasks here (seconds); the real `maryland study --quick` over a damaged store is in
test/core/test_study.py.
"""

import json
import math
import pickle
from pathlib import Path

import numpy as np
import pytest

from maryland_sim.studies.study import tasks as task_store
from maryland_sim.studies.study.task_json import decode, encode
from maryland_sim.studies.study.tasks import Task, TaskStore, run_tasks
from maryland_sim.studies.tuning.executors import InlineExecutor

CALLS: list = []


def toy(seed: int, n: int) -> dict:
    """A task's kind of value: arrays, tuples, odd floats, records."""
    CALLS.append(seed)
    rng = np.random.default_rng(seed)
    return {"seed": seed, "variables": ("kp", "ki"), "X": rng.normal(size=(n, 2)),
            "F": rng.uniform(size=(n, 2)) * 10.0 ** rng.integers(-300, 300, size=(n, 2)),
            "stable": rng.uniform(size=n) > 0.5, "empty": np.empty((0, 3)),
            "counts": np.arange(n, dtype=np.int64), "odd": [float("nan"), -0.0, 5e-324,
                                                             float("inf"), 1e308, None],
            "records": [{"label": "pid paper", "sse_rad2": 0.1 + 0.2, "stable": True,
                         "failure": None}], "error": None}


def tasks3():
    return [Task(f"toy {s}", toy, (s, 5)) for s in (1, 2, 3)]


class Payload:
    """What a crafted pickle carries: unpickling it creates the marker file."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def crafted_pickle(marker: Path) -> bytes:
    data = pickle.dumps(Payload(marker))
    # the payload is real: loading these bytes (not a file) does create a marker
    probe = marker.with_name(marker.name + ".probe")
    pickle.loads(pickle.dumps(Payload(probe))).close()
    assert probe.exists()
    probe.unlink()
    return data


def same(a, b) -> bool:
    """Equal values, bit for bit (NaN equal to NaN, -0.0 unlike 0.0), same types."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, float):
        return math.copysign(1.0, a) == math.copysign(1.0, b) and (
            a == b or (math.isnan(a) and math.isnan(b)))
    return a == b


def run(store):
    CALLS.clear()
    return run_tasks(tasks3(), store, InlineExecutor(), printer=None)


@pytest.fixture
def store_dir(tmp_path):
    return tmp_path / "tasks"


def test_values_round_trip_exactly_as_json(store_dir):
    fresh = [toy(s, 5) for s in (1, 2, 3)]
    warnings: list = []
    first = run(TaskStore(store_dir, warnings.append))
    assert CALLS == [1, 2, 3]
    again = run(TaskStore(store_dir, warnings.append))
    assert CALLS == [] and warnings == []
    for a, b, c in zip(fresh, first, again):
        assert same(decode(encode(a)), b) and same(b, c)
        assert np.array_equal(a["F"], c["F"]) and a["F"].tobytes() == c["F"].tobytes()
    files = sorted(store_dir.iterdir())
    assert [p.suffix for p in files] == [".json"] * 3
    doc = json.loads(files[0].read_text())
    assert doc["format"] == task_store.STORE_FORMAT and doc["version"] == task_store.STORE_VERSION
    assert len(doc["inputs"]) == len(doc["content"]) == 64


def test_no_pickle_is_ever_loaded_wherever_it_lies(store_dir, tmp_path):
    """A crafted pickle in a fresh store, beside good results, and in place of a result."""
    marker = tmp_path / "payload-ran"
    evil = crafted_pickle(marker)
    store_dir.mkdir()
    (store_dir / "evil.pkl").write_bytes(evil)                       # a fresh store
    t1, t2, t3 = tasks3()
    (store_dir / f"{t1.id}.pkl").write_bytes(evil)                   # the old name of a task
    warnings: list = []
    good = run(TaskStore(store_dir, warnings.append))
    assert CALLS == [1, 2, 3] and not marker.exists()
    assert len(warnings) == 1 and "2 file(s)" in warnings[0] and "evil.pkl" in warnings[0]
    (store_dir / "beside.pkl").write_bytes(evil)                     # beside good results
    store = TaskStore(store_dir, warnings.append)
    store.path(t2).write_bytes(evil)                                 # in place of a result
    warnings.clear()
    again = run(store)
    assert CALLS == [2] and not marker.exists()
    assert warnings == [f"{store.path(t2)}: not a task result (not UTF-8 text: binary, or "
                        "another format); computing the task again"]
    assert same(again, good)


@pytest.mark.parametrize("damage, why", [
    (lambda b: b[: len(b) // 2], "not a task result (not JSON: "),
    (lambda b: b"", "empty, not a task result"),
    (lambda b: b"\n  \n", "empty, not a task result"),
    (lambda b: b"garbage, not JSON", "not a task result (not JSON: "),
    (lambda b: b"[" * 100_000, "not a task result (not JSON: "),
    (lambda b: b'{"seed": 2}', "not a task result (no 'format: maryland study task')"),
    (lambda b: b.replace(b'"version": 1', b'"version": 0'),
     "written in task format version 0; this version reads 1"),
    (lambda b: b.replace(b'"code": "', b'"code": "0'),
     "written by another version of the code or of its libraries"),
    (lambda b: b.replace(b'"inputs": "', b'"inputs": "0'),
     "holds the result of other inputs than this task's"),
    (lambda b: b.replace(b'"seed": 2', b'"seed": 7'),
     "its content does not match its digest (changed or damaged since it was written)"),
])
def test_a_file_it_cannot_trust_is_one_warning_and_computed_again(store_dir, damage, why):
    warnings: list = []
    good = run(TaskStore(store_dir, warnings.append))
    store = TaskStore(store_dir, warnings.append)
    path = store.path(tasks3()[1])
    path.write_bytes(damage(path.read_bytes()))
    again = run(store)
    assert CALLS == [2] and len(warnings) == 1
    assert warnings[0].startswith(f"{path}: {why}") and "\n" not in warnings[0]
    assert warnings[0].endswith("; computing the task again")
    assert same(again, good)
    warnings.clear()
    run(TaskStore(store_dir, warnings.append))                       # stored again, whole
    assert CALLS == [] and warnings == []


def test_a_forged_digest_still_cannot_build_objects(store_dir):
    """A file whose digests are right but whose value is not what `encode` writes."""
    run(TaskStore(store_dir))
    store = TaskStore(store_dir)
    path = store.path(tasks3()[0])
    doc = json.loads(path.read_text())
    doc["value"] = {"$array": {"dtype": "object", "shape": [1], "data": ["os.system"]}}
    doc["content"] = task_store.digest(task_store.canonical_text(doc["value"]))
    path.write_text(json.dumps(doc))
    warnings: list = []
    store.warn = warnings.append
    run(store)
    assert CALLS == [1] and len(warnings) == 1 and "its value is malformed" in warnings[0]


def test_a_result_that_cannot_be_stored_is_said_and_kept(store_dir):
    store = TaskStore(store_dir)
    (store_dir / f"{tasks3()[0].id}.json").mkdir()                   # a folder at its name
    warnings: list = []
    store.warn = warnings.append
    values = run(store)
    assert CALLS == [1, 2, 3] and values[0]["seed"] == 1
    assert [w.split(": ", 1)[1] for w in warnings] == [
        "cannot be read (Is a directory); computing the task again",
        "cannot be stored (Is a directory); the result is kept for this run only"]


def test_no_pickle_load_in_the_study():
    root = Path(task_store.__file__).resolve().parents[1]
    for path in root.rglob("*.py"):
        text = path.read_text()
        assert "pickle.load" not in text and "import pickle" not in text, path

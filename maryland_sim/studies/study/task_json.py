"""A finished task's value as JSON text that gives back the same value, bit for bit.

The study's tasks return plain data: dicts with string keys, lists, tuples, strings, booleans,
integers, floats (NaN and infinities included), None, and numpy arrays of float64, int64 or
bool. JSON holds the plain types as they are (a float is written as its shortest repr, which
reads back to the same double); a tuple and an array are tagged objects, a one-key dict whose
key starts with `$`:

- ``{"$tuple": [...]}``;
- ``{"$array": {"dtype": "float64", "shape": [2, 3], "data": [...]}}`` (data row-major).

`decode` accepts only what `encode` writes, so a file of any other shape is an error
(`ValueError`), never an object built from the file's say-so: nothing in it is run.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Any

import numpy as np

#: The array dtypes a value may hold, and the Python type of each element in JSON.
ARRAY_DTYPES = {"float64": (float,), "int64": (int,), "bool": (bool,)}
TAG = "$"


def encode(value: Any) -> Any:
    """`value` as JSON-ready plain data (tagged tuples and arrays); TypeError for anything
    else (a programming error: a task must return plain data)."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, float)):          # np.float64 is a float
        return float(value) if isinstance(value, float) else int(value)
    if isinstance(value, np.generic):
        return encode(value.item())
    if isinstance(value, np.ndarray):
        dtype = value.dtype.name
        if dtype not in ARRAY_DTYPES:
            raise TypeError(f"an array of {dtype}: a task value holds arrays of "
                            + ", ".join(ARRAY_DTYPES) + " only")
        return {TAG + "array": {"dtype": dtype, "shape": list(value.shape),
                                "data": value.ravel().tolist()}}
    if isinstance(value, tuple):
        return {TAG + "tuple": [encode(v) for v in value]}
    if isinstance(value, list):
        return [encode(v) for v in value]
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str) or k.startswith(TAG):
                raise TypeError(f"dict key {k!r}: a task value's keys are strings not "
                                f"starting with {TAG!r}")
            out[k] = encode(v)
        return out
    raise TypeError(f"{type(value).__name__}: not plain data a task value may hold")


def decode(doc: Any) -> Any:
    """The value `encode` made `doc` of; ValueError if `doc` is not something it writes."""
    if doc is None or isinstance(doc, (bool, str, int, float)):
        return doc
    if isinstance(doc, list):
        return [decode(v) for v in doc]
    if not isinstance(doc, dict):
        raise ValueError(f"unexpected {type(doc).__name__}")
    tagged = [k for k in doc if k.startswith(TAG)]
    if not tagged:
        return {k: decode(v) for k, v in doc.items()}
    if len(doc) != 1:
        raise ValueError(f"tag {tagged[0]!r} beside other keys")
    tag, body = next(iter(doc.items()))
    if tag == TAG + "tuple" and isinstance(body, list):
        return tuple(decode(v) for v in body)
    if tag == TAG + "array":
        return _array(body)
    raise ValueError(f"unknown tag {tag!r}")


def _array(body: Any) -> np.ndarray:
    if not isinstance(body, dict) or set(body) != {"dtype", "shape", "data"}:
        raise ValueError("an array is {dtype, shape, data}")
    dtype, shape, data = body["dtype"], body["shape"], body["data"]
    if dtype not in ARRAY_DTYPES:
        raise ValueError(f"array dtype {dtype!r}; expected one of " + ", ".join(ARRAY_DTYPES))
    if (not isinstance(shape, list) or not all(isinstance(n, int) and not isinstance(n, bool)
                                               and n >= 0 for n in shape)):
        raise ValueError(f"array shape {shape!r}")
    if not isinstance(data, list) or len(data) != math.prod(shape):
        raise ValueError(f"array of shape {shape} with {len(data) if isinstance(data, list) else 0}"
                         " elements")
    kinds = ARRAY_DTYPES[dtype]
    for v in data:
        if not isinstance(v, kinds) or (dtype != "bool" and isinstance(v, bool)):
            raise ValueError(f"{v!r} in an array of {dtype}")
    return np.array(data, dtype=dtype).reshape(shape)


def canonical_text(doc: Any) -> str:
    """The one JSON text of encoded `doc` (keys sorted, no spaces): what a digest is taken of."""
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=True)


def digest(text: str) -> str:
    """SHA-256 of `text` (UTF-8), in hex."""
    return hashlib.sha256(text.encode()).hexdigest()

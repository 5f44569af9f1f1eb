"""Print an OpenBLAS kernel this CPU can run other than the one OpenBLAS picks for it, for a
second pass of the core tests under another kernel (`make test-portable`):

    OPENBLAS_CORETYPE=$(python scripts/other_openblas_kernel.py) python -m pytest test/core

Haswell (AVX2) where OpenBLAS picked an AVX-512 kernel; SkylakeX where it picked Haswell or
another AVX2 kernel on a CPU with AVX-512; else Sandybridge (AVX), else Nehalem (SSE4.2).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy  # noqa: F401  (loads numpy's OpenBLAS)
from threadpoolctl import threadpool_info

AVX512_KERNELS = {"skylakex", "cooperlake", "sapphirerapids"}


def cpu_flags() -> set[str]:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def host_kernel() -> str:
    """The kernel numpy's OpenBLAS runs on this CPU (its `architecture`)."""
    for lib in threadpool_info():
        if lib.get("internal_api") == "openblas":
            return str(lib.get("architecture", ""))
    raise SystemExit("numpy does not run on OpenBLAS here: no other kernel to choose")


def other_kernel(host: str, flags: set[str]) -> str:
    if host.lower() in AVX512_KERNELS:
        return "Haswell"
    if "avx512f" in flags and "avx512vl" in flags:
        return "SkylakeX"
    if host.lower() != "sandybridge" and "avx" in flags:
        return "Sandybridge"
    return "Nehalem"


if __name__ == "__main__":
    print(other_kernel(host_kernel(), cpu_flags()))
    sys.exit(0)

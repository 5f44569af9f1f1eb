"""One numba on-disk cache per version of the rig's compiled kernels.

numba keys a cached function on its own source file only, and the hot path inlines kernels
across modules (the runner's loop inlines the plant and the controllers; the controllers inline
the fractional operators and the fuzzy inference). So the cache folder is keyed on a hash of
every kernel source of both packages: an edit anywhere gets fresh machine code, never a stale
mix. It lives at the bottom of both (imported by `maryland_control` and so by `maryland_sim`)
before any kernel is compiled; a kernel file moved or added must be listed in KERNEL_FILES.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

#: The folder holding both packages (the source tree, or site-packages when installed).
_ROOT = Path(__file__).resolve().parents[1]
KERNEL_FILES = tuple(_ROOT / f for f in (
    "maryland_sim/base/config.py", "maryland_sim/model/kinematics.py",
    "maryland_sim/model/dynamics.py", "maryland_sim/model/plant.py",
    "maryland_sim/model/references.py", "maryland_sim/model/motor.py",
    "maryland_sim/loop/step.py", "maryland_sim/loop/lab.py", "maryland_sim/loop/lanes.py",
    "maryland_sim/loop/lane_step.py",
    "maryland_sim/loop/runner.py",
    "maryland_control/fractional.py", "maryland_control/fuzzy.py",
    "maryland_control/controllers.py", "maryland_control/limb.py"))


def kernel_digest() -> str:
    """Short hash of every kernel source file."""
    h = hashlib.sha1()
    for f in KERNEL_FILES:
        if f.is_file():
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def configure() -> Path:
    """Point numba's cache at <base>/<digest>; base is $NUMBA_CACHE_DIR or ~/.cache/maryland_sim."""
    import numba

    base = Path(os.environ.get("NUMBA_CACHE_DIR") or Path.home() / ".cache" / "maryland_sim")
    folder = base / kernel_digest()
    numba.config.CACHE_DIR = str(folder)
    return folder


CACHE_DIR = configure()

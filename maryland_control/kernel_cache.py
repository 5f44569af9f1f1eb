"""One numba on-disk cache per version of the rig's compiled kernels.

numba keys a cached function on its own source file only, and the hot path inlines kernels
across modules (the runner's loop inlines the plant and the controllers; the controllers inline
the fractional operators and the fuzzy inference). So the cache folder is keyed on a hash of
every kernel source of both packages: an edit anywhere gets fresh machine code, never a stale
mix. It lives at the bottom of both (imported by `maryland_control` and so by `maryland_sim`)
before any kernel is compiled; a kernel file moved or added must be listed in KERNEL_FILES.

numba would also key each kernel's entry on the absolute path of its source's folder, so a copy
of the same sources elsewhere (the package installed into a colcon workspace, beside the
checkout it was built from) would compile every kernel again, in every process that loads one.
`PackageCacheLocator` keys the entry on the folder's path inside the package instead
(`maryland_sim/model`): the same sources load the same machine code wherever they are installed.
numba still checks each source file's contents (a hash of its bytes) before it loads an entry.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba
from numba.core.caching import CacheImpl, UserProvidedCacheLocator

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


#: The packages whose kernels `PackageCacheLocator` places.
PACKAGES = ("maryland_sim", "maryland_control")


def package_subpath(py_file: str) -> str | None:
    """The folder of `py_file` inside its top package, as a cache subfolder name
    (`maryland_sim_model` for .../maryland_sim/model/plant.py), or None for a file outside the
    rig's packages. The top package is the highest folder of the chain of `__init__.py`s."""
    folder = Path(py_file).resolve().parent
    parts: list[str] = []
    while (folder / "__init__.py").is_file():
        parts.insert(0, folder.name)
        folder = folder.parent
    if not parts or parts[0] not in PACKAGES:
        return None
    return "_".join(parts)


class PackageCacheLocator(UserProvidedCacheLocator):
    """numba's cache locator for the rig's kernels: the entry of a kernel lives under CACHE_DIR
    in the folder named by its source's place inside the package (`package_subpath`), not by
    the absolute path; other files are left to numba's own locators."""

    @classmethod
    def from_function(cls, py_func, py_file):
        if package_subpath(py_file) is None:
            return None
        return super().from_function(py_func, py_file)

    @classmethod
    def get_suitable_cache_subpath(cls, py_file):
        return package_subpath(py_file)


def configure() -> Path:
    """Point numba's cache at <base>/<digest> (base is $NUMBA_CACHE_DIR or
    ~/.cache/maryland_sim) and place the rig's kernels in it by `PackageCacheLocator`, before
    the locators numba would try (its own, or those $NUMBA_CACHE_LOCATOR_CLASSES names)."""
    base = Path(os.environ.get("NUMBA_CACHE_DIR") or Path.home() / ".cache" / "maryland_sim")
    folder = base / kernel_digest()
    numba.config.CACHE_DIR = str(folder)
    ours = f"{__name__}.{PackageCacheLocator.__name__}"
    given = [c.strip() for c in (numba.config.CACHE_LOCATOR_CLASSES or "").split(",")
             if c.strip() and c.strip() != ours]
    others = given or [c.__name__ for c in CacheImpl._locator_classes]
    numba.config.CACHE_LOCATOR_CLASSES = ",".join([ours, *others])
    return folder


CACHE_DIR = configure()

"""Where a tool writes its outputs, checked before it does any work.

`output_dir` makes a folder (and its parents) and proves it writable; `output_file` does so for
the folder of a file and checks the file itself. A path that cannot serve is a ConfigError of
one line naming the path (as `what`, e.g. the option, gave it) and what is wrong with it, which
every `maryland` subcommand prints as such (exit 2).
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

from maryland_sim.base.config import ConfigError


def _kind(path: Path) -> str:
    """What an existing path is, in words."""
    mode = path.stat().st_mode
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISREG(mode):
        return "a file"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISFIFO(mode):
        return "a pipe"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a folder"


def _blocking_ancestor(path: Path) -> Path | None:
    """The nearest existing ancestor of `path` that is not a folder, if any."""
    for parent in path.parents:
        if parent.exists():
            return None if parent.is_dir() else parent
    return None


def _cannot(path: Path, exc: OSError) -> str:
    """Why `path` cannot be made a folder, from the error of trying."""
    blocker = _blocking_ancestor(path)
    if blocker is not None:
        return f"{blocker} is {_kind(blocker)}, not a folder"
    return f"cannot create the folder ({exc.strerror or exc})"


def _folder_problem(path: Path, name: str | None = None) -> str | None:
    """What keeps `path` (called `name` in the reason; None: the path the message is about)
    from being a writable folder, made if missing; None if nothing does."""
    try:
        if path.exists() and not path.is_dir():
            return f"{'' if name is None else name + ' is '}{_kind(path)}, not a folder"
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return _cannot(path, exc)
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-probe-", dir=path)
    except OSError as exc:
        return f"cannot write in {name or 'the folder'} ({exc.strerror or exc})"
    try:
        os.write(fd, b"\n")
    except OSError as exc:
        return f"cannot write in {name or 'the folder'} ({exc.strerror or exc})"
    finally:
        os.close(fd)
        os.unlink(probe)
    return None


def output_dir(path: str | Path, what: str = "--out") -> Path:
    """`path` as a folder that exists and takes files; ConfigError `what PATH: why` if not."""
    path = Path(path)
    problem = _folder_problem(path)
    if problem is not None:
        raise ConfigError(f"{what} {path}: {problem}")
    return path


def output_file(path: str | Path, what: str = "--out") -> Path:
    """`path` as a file that can be written: its folder made and writable, the path itself
    absent or a writable file (an existing file is not changed here); ConfigError if not."""
    path = Path(path)
    try:
        exists = path.exists()
    except OSError as exc:
        raise ConfigError(f"{what} {path}: {exc.strerror or exc}") from None
    if exists and not path.is_file():
        raise ConfigError(f"{what} {path}: {_kind(path)}, not a file")
    problem = _folder_problem(path.parent, str(path.parent))
    if problem is not None:
        raise ConfigError(f"{what} {path}: {problem}")
    if exists:
        try:
            with open(path, "ab"):
                pass
        except OSError as exc:
            raise ConfigError(f"{what} {path}: cannot write the file ({exc.strerror or exc})"
                              ) from None
    return path

"""How much memory a run may take: what this machine has available, and a check against it.

Precomputed tables grow with the run (the reference table holds 16 floats per control step),
so a long run at a short period can ask for more than the machine holds. A table that does not
fit in half of the memory available now is refused before it is built, naming the parameters
that decide its size, instead of driving the machine into swap (where start-up stops answering
Ctrl-C).
"""

from __future__ import annotations

from pathlib import Path

from maryland_sim.base.config import ConfigError

#: Share of the available memory one precomputed table may take.
TABLE_SHARE = 0.5


def available_bytes() -> int | None:
    """MemAvailable of /proc/meminfo in bytes (None where the kernel does not say)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_fits(nbytes: int, what: str, why: str, available: int | None = None) -> None:
    """Raise ConfigError when `nbytes` exceed TABLE_SHARE of the available memory.

    `what` names the table, `why` the parameters behind its size (e.g. "run.duration 1e+05 s
    at run.period 0.001 s: 1e8 steps").
    """
    available = available_bytes() if available is None else available
    if available is None:
        return
    limit = TABLE_SHARE * available
    if nbytes > limit:
        raise ConfigError(f"{why}: {what} needs {nbytes / 2**30:.3g} GiB, more than the "
                          f"{limit / 2**30:.3g} GiB this machine can give it (half of the "
                          f"{available / 2**30:.3g} GiB available); shorten run.duration or "
                          f"lengthen run.period")

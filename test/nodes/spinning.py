"""Bounded waiting for the in-process node tests: spin until a condition holds, or fail."""

import time


def wait_until(cond, spin, timeout: float, what: str) -> None:
    """Call `spin()` until `cond()` is true; fail naming `what` after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        spin()

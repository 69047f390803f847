"""Waiting in tests: for a condition, up to a deadline, never for a fixed time.

A fixed sleep is either too short on a loaded machine (the test fails) or too long on a quiet
one (every run pays for it). ``wait_until`` returns as soon as what the test waits for is there;
``holds_for`` is for the other kind of wait, where the time itself is the point ("nothing starts
for a while"): it checks all along instead of once at the end.
"""
from __future__ import annotations

import asyncio
import time


def wait_until(poll, what: str, timeout: float = 30.0, interval: float = 0.05, until=bool):
    """``poll()``'s value once ``until(value)`` holds (by default: once it is true); after
    ``timeout`` an AssertionError naming ``what`` and the last value polled."""
    deadline = time.monotonic() + timeout
    while True:
        last = poll()
        if until(last):
            return last
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what} (last: {last!r})")
        time.sleep(interval)


async def await_until(predicate, what: str, timeout: float = 30.0, interval: float = 0.01):
    """``wait_until`` for a test's own event loop: ``predicate()`` is called on the loop."""
    deadline = time.monotonic() + timeout
    while True:
        last = predicate()
        if last:
            return last
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what} (last: {last!r})")
        await asyncio.sleep(interval)


def holds_for(predicate, what: str, seconds: float, interval: float = 0.05):
    """Assert ``predicate()`` stays true for ``seconds`` (checked every ``interval``); its last
    value. For waits whose length is the point: a job that must not start, a line that must not
    move."""
    end = time.monotonic() + seconds
    while True:
        last = predicate()
        assert last, f"{what} did not hold (last: {last!r})"
        if time.monotonic() >= end:
            return last
        time.sleep(interval)

"""Helpers of the hypothesis bad-input suite: the outcome contract, a hang guard and case counters.

Reliability tests (tests/reliability/test_bad_inputs.py): every generated input either works or raises the
documented error type with a one-line message; anything else (another exception, a hang) fails the case.
"""

from __future__ import annotations

import contextlib
import signal
from collections import Counter
from collections.abc import Callable, Iterator
from typing import Any

from hypothesis import HealthCheck, settings

__all__ = ["Hang", "no_hang", "expect_ok_or", "COUNTS", "SUITE_SETTINGS", "report"]

SUITE_SETTINGS = settings(max_examples=120, deadline=None, derandomize=True, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
"""Bounded and repeatable: a fixed number of examples drawn from a fixed seed; hangs are caught by :func:`no_hang`."""

COUNTS: dict[str, Counter] = {}


class Hang(Exception):
    """A call ran past its time limit."""


@contextlib.contextmanager
def no_hang(seconds: int) -> Iterator[None]:
    """Raise :class:`Hang` if the block runs longer than ``seconds`` (SIGALRM; main thread only)."""
    def _alarm(signum, frame):
        raise Hang(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def expect_ok_or(suite: str, error: type[BaseException] | tuple[type[BaseException], ...], fn: Callable[[], Any],
                 seconds: int = 30) -> Any:
    """Run ``fn``: it returns (counted "ok") or raises ``error`` with a non-empty one-line message ("refused").

    Any other exception, a multi-line or empty message, or a hang fails the case.
    """
    counts = COUNTS.setdefault(suite, Counter())
    try:
        with no_hang(seconds):
            result = fn()
    except error as exc:
        msg = str(exc)
        assert msg.strip() and "\n" not in msg.strip(), f"{suite}: {type(exc).__name__} message not one line: {msg!r}"
        counts["refused"] += 1
        return exc
    counts["ok"] += 1
    return result


def report(suite: str) -> str:
    """``suite: N cases (ok A, refused B)``."""
    c = COUNTS.get(suite, Counter())
    return f"{suite}: {sum(c.values())} cases (ok {c['ok']}, refused {c['refused']})"

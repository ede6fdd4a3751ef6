"""The project's error type and the one-line reporting of user mistakes.

A ``BuddyError`` is raised for bad input (a malformed file, a NaN, an unknown scene or body, an
impossible option). Its message names the source and the problem; entry points turn it into one
line on stderr and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import TypeVar

F = TypeVar("F", bound=Callable[..., object])

EXIT_USER_ERROR = 2


class BuddyError(Exception):
    """A user-facing error: bad input, an unknown name, an impossible option."""


def report_errors(main: F) -> F:
    """Wrap an entry point: a ``BuddyError`` becomes ``error: <message>`` and exit code 2."""

    @functools.wraps(main)
    def wrapper(*args, **kwargs):
        try:
            return main(*args, **kwargs)
        except BuddyError as exc:
            print(f"error: {exc}", file=sys.stderr)
            raise SystemExit(EXIT_USER_ERROR) from None
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            raise SystemExit(130) from None

    return wrapper  # type: ignore[return-value]

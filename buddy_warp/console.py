"""What the entry points print: Warp quiet unless asked, and nothing of a dependency's on stdout.

Warp logs its start-up banner and one line per loaded kernel module at info level, on stdout. The
package runs ``configure_output`` on import, before Warp starts, and an entry point's ``--verbose``
runs it again: info messages are kept only when verbose, and every message Warp logs goes to stderr,
so a command's stdout holds only its own results.
"""

from __future__ import annotations

import sys
import warnings

import warp as wp


class _StderrLogger:
    """Warp's logger protocol (debug, info, warning, error), all on stderr."""

    def debug(self, message: str) -> None:
        print(message, file=sys.stderr)

    def info(self, message: str) -> None:
        print(message, file=sys.stderr)

    def warning(self, message: str, category=None, stacklevel: int = 1) -> None:
        warnings.warn(message, category or UserWarning, stacklevel=stacklevel + 1)

    def error(self, message: str) -> None:
        print(message, file=sys.stderr)


def configure_output(verbose: bool = False) -> None:
    """Warp's info messages (banner, module loads) shown only when ``verbose``, all on stderr."""
    wp.config.log_level = wp.LOG_INFO if verbose else wp.LOG_WARNING
    wp.set_logger(_StderrLogger())

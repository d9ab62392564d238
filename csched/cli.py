"""Shared command-line plumbing: every `csched-<verb>` turns expected errors into one line and exit 2."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

from .errors import CschedError

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


def run_cli(
    prog: str, main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None
) -> int:
    """Run `main(argv)`; a CschedError prints `prog: error: message` and returns 2, Ctrl-C 130."""
    try:
        return main(argv)
    except CschedError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return 0

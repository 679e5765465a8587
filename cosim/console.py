"""The ``cosim`` command's entry point.

It imports the command line only once Ctrl-C is handled: the imports (numpy, scipy, fmpy,
matplotlib) take a moment, and an interruption then ends the command with one line and exit
status 130 instead of a traceback. Nothing here imports more than the standard library.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any

# Ctrl-C that landed where Python cannot raise it (a callback of the import machinery, which it
# reports as "Exception ignored in ..." with a traceback, and then goes on importing).
_swallowed: list[BaseException] = []


def _unraisable(hook_args: Any) -> None:
    """sys.unraisablehook while the command line is imported: keep an interrupt, report the
    rest as Python does.
    """
    if isinstance(hook_args.exc_value, KeyboardInterrupt):
        _swallowed.append(hook_args.exc_value)
        return
    sys.__unraisablehook__(hook_args)


def _command_line() -> Callable[[], int]:
    from .cli import main as command_line

    return command_line


def main() -> int:
    try:
        sys.unraisablehook = _unraisable
        try:
            command_line = _command_line()
        finally:
            sys.unraisablehook = sys.__unraisablehook__
        if _swallowed:  # the user asked to stop while the imports ran
            raise KeyboardInterrupt
        return command_line()  # handles signals itself once its parser is built
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        # Not a return: an interrupt that lands in code an extension module runs through
        # PyRun_* while it is imported makes the interpreter end itself by SIGINT at exit,
        # whatever we return (-2 instead of 130). Nothing has been computed or written yet.
        os._exit(130)

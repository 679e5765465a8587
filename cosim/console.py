"""The ``cosim`` command's entry point.

It imports the command line only once Ctrl-C is handled: the imports (numpy, scipy, fmpy,
matplotlib) take a moment, and an interruption then ends the command with one line and exit
status 130 instead of a traceback. Nothing here imports more than the standard library.
"""

from __future__ import annotations

import os
import sys


def main() -> int:
    try:
        from .cli import main as command_line

        return command_line()  # handles signals itself once its parser is built
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        # Not a return: an interrupt that lands in code an extension module runs through
        # PyRun_* while it is imported makes the interpreter end itself by SIGINT at exit,
        # whatever we return (-2 instead of 130). Nothing has been computed or written yet.
        os._exit(130)

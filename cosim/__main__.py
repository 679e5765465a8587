"""``python -m cosim`` = the ``cosim`` command."""

try:
    from .console import main
except KeyboardInterrupt:  # Ctrl-C before the entry point handles it: the same one line
    import os
    import sys

    print("interrupted", file=sys.stderr)
    sys.stderr.flush()
    os._exit(130)

raise SystemExit(main())

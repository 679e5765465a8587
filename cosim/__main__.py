"""``python -m cosim`` = the ``cosim`` command."""

from .console import main

raise SystemExit(main())

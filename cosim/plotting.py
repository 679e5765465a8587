"""Figures without a screen: pyplot on matplotlib's Agg backend, chosen in one place."""

from __future__ import annotations

from types import ModuleType


def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` drawing to files (Agg), imported when the first figure is made."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt

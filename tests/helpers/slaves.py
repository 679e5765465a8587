"""Patches of the FMUs' Python slaves, in the installed sources and in every loaded build."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import pytest


def patch_slaves(monkeypatch: pytest.MonkeyPatch, name: str,
                 wrap: Callable[[Callable[..., Any]], Callable[..., Any]]) -> None:
    """Wrap GlueSlave.<name> in the installed sources and in every FMU build loaded (each
    build runs its own vendored copy)."""
    for module_name, module in list(sys.modules.items()):
        if module_name == "fmu_runtime.slave" or module_name.endswith(".fmu_runtime.slave"):
            cls = module.GlueSlave
            monkeypatch.setattr(cls, name, wrap(getattr(cls, name)))

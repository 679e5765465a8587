"""Tables that tests record (closed-loop metrics); conftest prints them in pytest's terminal
summary."""

from __future__ import annotations

RECORDED_TABLES: list[tuple[str, list[str]]] = []

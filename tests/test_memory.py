"""No per-instance memory growth: 500 instantiate/free cycles of the Plate FMU grow the host's
resident memory by less than 1 MiB (measured in a fresh process after a warm-up)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

CYCLES = 500
LIMIT = 1024 * 1024


def rss_growth(fmu: str, cycles: int) -> int:
    """Bytes of resident memory gained over ``cycles`` instantiate/free cycles (in-process)."""
    from helpers.raw_fmi2 import RawFmi2, resident_bytes

    raw = RawFmi2(fmu)

    def cycle(n: int) -> None:
        for _ in range(n):
            raw.slave.fmi2FreeInstance(raw.instantiate())

    cycle(50)  # warm-up: Python's caches, the first imports, allocator pools
    before = resident_bytes()
    cycle(cycles)
    return resident_bytes() - before


def test_instantiate_and_free_do_not_grow_memory(plate_fmu: Path) -> None:
    result = subprocess.run([sys.executable, __file__, str(plate_fmu), str(CYCLES)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    growth = int(result.stdout.split()[-1])
    assert growth < LIMIT, f"{CYCLES} cycles grew the resident memory by {growth / 1024:.0f} KiB"


if __name__ == "__main__":
    print(rss_growth(sys.argv[1], int(sys.argv[2])))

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
    import pathlib
    from ctypes import byref

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
    from fmpy.logging import addLoggerProxy

    md = read_model_description(fmu)
    unzipped = extract(fmu)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                      modelIdentifier=md.coSimulation.modelIdentifier)
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda *args: None)
    addLoggerProxy(byref(callbacks))
    location = pathlib.Path(unzipped, "resources").as_uri().encode()

    def resident() -> int:
        return int(Path("/proc/self/statm").read_text().split()[1]) * 4096

    def cycle(n: int) -> None:
        for _ in range(n):
            component = slave.fmi2Instantiate(b"plate", 1, md.guid.encode(), location,
                                              byref(callbacks), 0, 0)
            assert component, "instantiation failed"
            slave.fmi2FreeInstance(component)

    cycle(50)  # warm-up: Python's caches, the first imports, allocator pools
    before = resident()
    cycle(cycles)
    return resident() - before


def test_instantiate_and_free_do_not_grow_memory(plate_fmu: Path) -> None:
    result = subprocess.run([sys.executable, __file__, str(plate_fmu), str(CYCLES)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    growth = int(result.stdout.split()[-1])
    assert growth < LIMIT, f"{CYCLES} cycles grew the resident memory by {growth / 1024:.0f} KiB"


if __name__ == "__main__":
    print(rss_growth(sys.argv[1], int(sys.argv[2])))

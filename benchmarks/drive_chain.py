"""Every built-in law on the `low-voltage` configuration (100 mm patches, the paper's load case)
through the FMUs, as designed and against what a real plate adds: laminate patches that the
controllers' model neglects, a real amplifier (``cosim.study.REAL_AMPLIFIER``: 2 kHz, 50 mA,
PZT's field limits -0.35 MV/m against the poling and 2 MV/m along it, i.e. -87.5 V and +500 V
on 0.25 mm), 1 mV
RMS sensor noise, and all of them at once. Prints the attenuation table (Markdown).

    .venv/bin/python benchmarks/drive_chain.py [--fmus DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
from pathlib import Path

from cosim.build import DEFAULT_FMUS
from cosim.cli import main as cli
from cosim.study import REAL_AMPLIFIER
from fmu_controller.registry import model_identifiers

AMPLIFIER = ["--amp-bandwidth", repr(REAL_AMPLIFIER.bandwidth),
             "--amp-current", repr(REAL_AMPLIFIER.current_limit),
             f"--amp-field={REAL_AMPLIFIER.field_min!r}:{REAL_AMPLIFIER.field_max!r}"]
CONDITIONS = {
    "as designed": [],
    "laminate patches": ["--set", "plate.patch_model=1"],
    "amplifier": AMPLIFIER,
    "1 mV noise": ["--sensor-noise", "1e-3"],
    "all three": ["--set", "plate.patch_model=1", *AMPLIFIER, "--sensor-noise", "1e-3"],
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmus", default=str(DEFAULT_FMUS))
    args = parser.parse_args()
    laws = model_identifiers()
    table: dict[str, dict[str, tuple[float, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for condition, options in CONDITIONS.items():
            out = Path(tmp) / condition.replace(" ", "-")
            with contextlib.redirect_stdout(io.StringIO()):  # only the table below
                code = cli(["compare", "--controllers", ",".join(laws), "--scenario", "low-voltage",
                            "--fmus", args.fmus, "--out", str(out), "--quiet", *options])
            metrics = json.loads((out / "metrics.json").read_text())["metrics"]
            table[condition] = {law: (metrics[law]["attenuation_dB"],
                                      metrics[law]["peak_voltage_V"]) for law in laws
                                if law in metrics}
            if code not in (0, 1):
                raise SystemExit(f"compare failed under {condition!r} (exit {code})")
    last = list(CONDITIONS)[-1]
    print("| law | " + " | ".join(f"{c} [dB]" for c in CONDITIONS)
          + f" | peak V, as designed / {last} |")
    print("|---|" + "---:|" * (len(CONDITIONS) + 1))
    for law in laws:
        cells = [f"{table[c][law][0]:.1f}" if law in table[c] else "failed" for c in CONDITIONS]
        peaks = " / ".join(f"{table[c][law][1]:.0f}" if law in table[c] else "-"
                           for c in (list(CONDITIONS)[0], last))
        print(f"| {law} | " + " | ".join(cells) + f" | {peaks} |")


if __name__ == "__main__":
    main()

"""The robustness battery as Markdown tables: every built-in law, per scenario, in each row of
``cosim.study.ROBUSTNESS_BATTERY`` (the design model; truth plates of 12 and 24 modes;
laminate patches; a real amplifier; 1 and 10 mV of sensor noise), the median attenuation over
the plant samples, or "diverged".

    .venv/bin/python benchmarks/robustness.py [--samples 2] [--scenarios impulse,sine]
                                              [--out out/robustness] [--workers 2]

It runs ``cosim score --controller vvec --robustness`` with these options (resumable: a second
call with the same --out only formats the tables).
"""

from __future__ import annotations

import argparse

import pandas as pd

from cosim.study import OPEN_LOOP, ROBUSTNESS_BATTERY, score


def table(card: pd.DataFrame, scenario: str) -> str:
    rows = card[(card["scenario"] == scenario) & (card["controller"] != OPEN_LOOP)]
    conditions = [c.name for c in ROBUSTNESS_BATTERY]
    lines = ["| law | " + " | ".join(conditions) + " |", "|---|" + "---:|" * len(conditions)]
    for law in dict.fromkeys(rows["controller"]):
        cells = []
        for condition in conditions:
            row = rows[(rows["controller"] == law) & (rows["condition"] == condition)].iloc[0]
            if row["diverged"] == row["runs"]:
                cells.append("diverged")
            elif row["failed"] == row["runs"]:
                cells.append("failed")
            elif row["failed"]:
                cells.append(f"{row['attenuation_db_median']:.1f} ({int(row['failed'])} of "
                             f"{int(row['runs'])} failed)")
            else:
                cells.append(f"{row['attenuation_db_median']:.1f}")
        lines.append(f"| {law} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2)
    parser.add_argument("--scenarios", default="impulse,sine")
    parser.add_argument("--out", default="out/robustness")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    scenarios = args.scenarios.split(",")
    card, result = score("vvec", args.out, samples=args.samples, scenarios=scenarios,
                         workers=args.workers, progress=False, conditions=ROBUSTNESS_BATTERY)
    for scenario in scenarios:
        print(f"\n{scenario} ({args.samples} plant samples, median attenuation in dB):\n")
        print(table(card, scenario))
    print(f"\n{result.total} runs, {result.computed} computed in {result.wall_s:.0f} s")


if __name__ == "__main__":
    main()

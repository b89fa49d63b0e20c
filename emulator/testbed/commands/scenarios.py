"""``fcemu scenarios``: list every closed-loop scenario ``fcemu fly`` can fly."""

from __future__ import annotations

import argparse

NAME = "scenarios"
HELP = (
    "list the flight scenarios (name, thesis figure, boot + trial seconds, plant"
    " configuration, description)"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--names", action="store_true", help="print only the names, one a line (for scripts)"
    )


def run(args: argparse.Namespace) -> int:
    from emulator.testbed.flight.scenarios import SCENARIOS

    if args.names:
        for name in SCENARIOS:
            print(name)
        return 0
    width = max(len(n) for n in SCENARIOS)
    print(f"{'name':<{width}}  {'figure':<8} {'boot':>6}   {'trial':>6}   {'plant':<10}  what")
    for s in SCENARIOS.values():
        fig = f"fig {s.figure}" if s.figure else ""
        print(
            f"{s.name:<{width}}  {fig:<8} {s.trial_start_s:6.1f} s {s.trial_s:6.1f} s"
            f"  {s.plant_config:<10}  {s.description}"
        )
    print(
        "(boot: reset to the trial start, i.e. boot, arming, take-off and settle;"
        " 'fcemu fly --seconds' counts the trial)"
    )
    return 0

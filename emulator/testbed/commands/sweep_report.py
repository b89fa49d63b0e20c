"""``fcemu sweep-report DIR``: survival table, distributions per axis value, stability maps.

Reads the Parquet dataset that ``fcemu sweep --out DIR`` wrote (pandas for the
rows, DuckDB SQL for the grouped tables), prints a Markdown report and writes
it with CSV tables (and, with --plot, the stability-map PNGs) to DIR/report/.
See docs/sweeps.md for what each figure measures and how to query the dataset
yourself.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from protocol.cli_support import CliError

NAME = "sweep-report"
HELP = "survival, distributions and stability maps of a sweep's results"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", type=Path, metavar="DIR", help="the sweep's --out directory")
    parser.add_argument("--plot", action="store_true", help="also write stability-map PNGs")


def run(args: argparse.Namespace) -> int:
    from emulator.testbed.sweep.report import build_report
    from emulator.testbed.sweep.store import StoreError

    if not args.dir.is_dir():
        raise CliError(f"{args.dir} is not a directory")
    try:
        rep = build_report(args.dir, plot=args.plot)
    except StoreError as exc:
        raise CliError(str(exc)) from None
    print(rep.text)
    print(f"\nwrote {', '.join(p.name for p in rep.files)} to {args.dir / 'report'}")
    return 0

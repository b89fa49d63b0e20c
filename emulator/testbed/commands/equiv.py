"""``fcemu equiv``: prove that the C twin computes what the emulator flies.

Builds (when needed) the AVR harness with the C law and MK codec of
``firmware/avr/`` (avr-gcc -mmcu=atmega1284p -Os), runs it on simavr's
ATmega1284p core, and feeds the same law inputs to the Python law and to the
AVR: random vectors over every input field's full range, edge values, and
the per-frame law traces that ``fcemu fly`` writes (``--trace DIR``: every
``law_trace.npz`` / ``law_trace.csv`` under DIR). Every output integer and
the carried state after every step are compared. Prints vectors run,
mismatches (the first in full: inputs, state, both results, which fields)
and the AVR cycles per law step (mean, max) against the 128 Hz frame.
Exit status 0 when equivalent, 1 otherwise. See docs/flash_equivalence.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from protocol.cli_support import CliError

NAME = "equiv"
HELP = "check the AVR (simavr) build of the law against the Python law, bit for bit"
DESCRIPTION = __doc__

DEFAULT_VECTORS = 10_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--vectors",
        type=int,
        default=DEFAULT_VECTORS,
        metavar="N",
        help=f"random vectors (default {DEFAULT_VECTORS}; 0 = none)",
    )
    parser.add_argument(
        "--trace",
        type=Path,
        action="extend",
        nargs="+",
        default=[],
        metavar="DIR",
        help="law trace files, or directories searched for law_trace.npz/.csv (repeatable)",
    )
    parser.add_argument("--seed", type=int, default=0, metavar="N", help="random seed (default 0)")
    parser.add_argument("--no-edge", action="store_true", help="skip the edge-value vectors")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if args.vectors < 0:
        raise CliError("--vectors must be 0 or more")
    import firmware.law as law_module
    from emulator.testbed.avr import equiv
    from emulator.testbed.avr.build import F_CPU_HZ, build_harness
    from emulator.testbed.avr.runner import AvrHarness, HarnessError
    from emulator.testbed.avr.toolchain import ToolchainError
    from firmware import law_constants

    law = equiv.Law(law_module)
    try:
        traces = equiv.find_traces(args.trace)
        batches: list[list[equiv.Case]] = []
        if args.vectors:
            batches.append(equiv.random_cases(law, args.vectors, seed=args.seed))
        if not args.no_edge:
            batches.append(equiv.edge_cases(law))
        for t in traces:
            batches.append(equiv.trace_cases(law, t))
    except equiv.TraceError as exc:
        raise CliError(str(exc)) from None
    if not any(batches):
        raise CliError("nothing to check: give --vectors N, --trace DIR or drop --no-edge")

    report = equiv.EquivReport(frame_cycles=F_CPU_HZ // law_constants.FRAME_HZ)
    total = sum(len(b) for b in batches)
    bar = None
    if not args.quiet and not args.json and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=total, unit="step", file=sys.stderr)
    try:
        elf = build_harness(with_law=True)
        with AvrHarness(elf) as harness:
            for b in batches:
                equiv.compare(law, harness, b, report, progress=bar.update if bar else None)
    except (ToolchainError, HarnessError) as exc:
        raise CliError(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
    else:
        print(equiv.format_report(report))
    return 0 if report.mismatches == 0 else 1

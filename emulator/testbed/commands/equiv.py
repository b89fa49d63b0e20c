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
Every law (``--law``, default ``all``): the hexamac law (``law.c`` with
``law_constants.h``), the thesis law (``law.c`` with ``law_constants_thesis.h``, against
``firmware.law.laws``' thesis ``law_step``) and the thesis law as printed
(``law_constants_thesis_printed.h``), each over the same vectors.
Gain sets: the law's 27 gains are settings (percentages of the designed gains, a RAM
table on both sides). The random and edge vectors run with the designed gains, then
again with each non-default set: ``--gain-sets N`` seeded random sets (each percentage
drawn in 0..200, ``--gain-seed``; default 1) and the two edge sets alternating 0 and
200. Each set's table is compared too (``law_set_gains`` on the AVR against
``firmware.law.step.gains_for``); traces run with the designed gains only.
Exit status 0 when every law checked is equivalent, 1 otherwise. See
docs/flash_equivalence.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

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
    parser.add_argument(
        "--gain-sets",
        type=int,
        default=1,
        metavar="N",
        help="seeded random gain sets besides the designed and the two 0/200 edge sets "
        "(default 1; -1 = the designed gains only)",
    )
    parser.add_argument(
        "--gain-seed", type=int, default=None, metavar="N", help="seed of the random gain sets"
    )
    parser.add_argument(
        "--law",
        choices=("hexamac", "thesis", "thesis-printed", "all"),
        default="all",
        help="which law's C twin to check (default all: each, one after the other)",
    )
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if args.vectors < 0:
        raise CliError("--vectors must be 0 or more")
    if args.gain_sets < -1:
        raise CliError("--gain-sets must be -1, 0 or more")
    from emulator.testbed.avr import equiv
    from firmware.law.laws import LAW_NAMES, law_module_for

    laws = LAW_NAMES if args.law == "all" else (args.law,)
    try:
        traces = equiv.find_traces(args.trace)
    except equiv.TraceError as exc:
        raise CliError(str(exc)) from None
    if not args.vectors and args.no_edge and not traces:
        raise CliError("nothing to check: give --vectors N, --trace DIR or drop --no-edge")
    reports = {
        name: _check(equiv, equiv.Law(law_module_for(LAW_NAMES.index(name))), name, traces, args)
        for name in laws
    }
    if args.json:
        if len(reports) == 1:
            ((name, rep),) = reports.items()
            print(json.dumps({"law": name, **rep.as_dict()}, indent=2))
        else:
            doc = {
                "vectors": sum(r.vectors for r in reports.values()),
                "mismatches": sum(r.mismatches for r in reports.values()),
                "laws": {name: rep.as_dict() for name, rep in reports.items()},
            }
            print(json.dumps(doc, indent=2))
    else:
        parts = [f"law {name}\n{equiv.format_report(rep)}" for name, rep in reports.items()]
        print("\n\n".join(parts))
    return 0 if all(r.mismatches == 0 for r in reports.values()) else 1


def _check(equiv: Any, law: Any, name: str, traces: list[Path], args: argparse.Namespace) -> Any:
    """One law: its vectors through the Python law and its AVR build; the report."""
    from emulator.testbed.avr.build import F_CPU_HZ, build_harness
    from emulator.testbed.avr.runner import AvrHarness, HarnessError
    from emulator.testbed.avr.toolchain import ToolchainError
    from firmware import law_constants

    if args.gain_sets < 0:
        sets = [("designed", (100,) * law.n_gains)]
    else:
        seed = equiv.GAIN_SEED if args.gain_seed is None else args.gain_seed
        sets = equiv.gain_sets(law.n_gains, args.gain_sets, seed)
    law.set_gains((100,) * law.n_gains)  # traces: flown with the designed gains
    try:
        traces_cases = [equiv.trace_cases(law, t) for t in traces] if traces else []
    except equiv.TraceError as exc:
        raise CliError(str(exc)) from None
    per_set = (args.vectors + (0 if args.no_edge else len(equiv.edge_cases(law)))) * len(sets)
    total = per_set + sum(len(b) for b in traces_cases)

    report = equiv.EquivReport(frame_cycles=F_CPU_HZ // law_constants.FRAME_HZ)
    bar = None
    if not args.quiet and not args.json and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=total, unit="step", desc=name, file=sys.stderr)
    try:
        elf = build_harness(with_law=True, law=name)
        with AvrHarness(elf) as harness:
            try:
                for set_name, pcts in sets:
                    equiv.set_gain_set(law, harness, set_name, pcts, report)
                    tag = "" if set_name == "designed" else f", gains {set_name}"
                    batches: list[list[Any]] = []
                    if args.vectors:
                        batches.append(
                            equiv.random_cases(
                                law, args.vectors, seed=args.seed, source="random" + tag
                            )
                        )
                    if not args.no_edge:
                        batches.append(equiv.edge_cases(law, source="edge" + tag))
                    for b in batches:
                        equiv.compare(law, harness, b, report, progress=bar.update if bar else None)
                equiv.designed_gains(law, harness)
                for b in traces_cases:
                    equiv.compare(law, harness, b, report, progress=bar.update if bar else None)
            finally:
                law.set_gains((100,) * law.n_gains)
    except (ToolchainError, HarnessError) as exc:
        raise CliError(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    return report

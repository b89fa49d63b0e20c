"""``fcemu replay-law RUN_DIR``: a recorded flight's law inputs through the current or a changed law.

Feeds every frame of RUN_DIR/law_trace.npz (written by fcemu fly, or by fcemu
sweep --only) through the integer law open loop, carrying the law's own state,
and compares outputs frame by frame with the recording: prints
'identical: N frames', or the first differing frame, the size of the difference
and how many frames differ per output. The law is the current one (default),
a named variant (--law-variant gain-scale=1.2), or the law with the constants
of FILE replacing the generated ones (--constants FILE: .toml/.json NAME =
integer, or a .py shaped like firmware/law_constants.py). See docs/sweeps.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from protocol.cli_support import CliError

NAME = "replay-law"
HELP = "replay a recorded flight's law inputs through the current or a changed law, open loop"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "run_dir", type=Path, metavar="RUN_DIR", help="run directory (law_trace.npz)"
    )
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--law-variant", metavar="NAME", help="nominal or gain-scale=S")
    g.add_argument("--constants", type=Path, metavar="FILE", help="replacement law constants")
    parser.add_argument("--plot", action="store_true", help="write RUN_DIR/replay_law.png")
    parser.add_argument("--out", type=Path, metavar="PNG", help="with --plot: the figure's path")


def run(args: argparse.Namespace) -> int:
    from emulator.testbed.sweep.law_variant import (
        LawVariantError,
        load_variant_law,
        named_overrides,
        overrides_from_file,
    )
    from emulator.testbed.sweep.replay import (
        ReplayError,
        format_result,
        load_trace,
        plot_result,
        replay,
    )

    try:
        arrays = load_trace(args.run_dir)
        if args.constants is not None:
            overrides = overrides_from_file(args.constants)
            law = f"the law with {len(overrides)} constants from {args.constants}"
            step, _ = load_variant_law(overrides)
        elif args.law_variant is not None:
            overrides = named_overrides(args.law_variant)
            law = f"law variant {args.law_variant} ({len(overrides)} constants changed)"
            step, _ = load_variant_law(overrides)
        else:
            from firmware.law import law_step as step

            law = "the current law"
    except (ReplayError, LawVariantError) as exc:
        raise CliError(str(exc)) from None
    res = replay(arrays, step)
    print(format_result(res, str(args.run_dir), law))
    if args.plot:
        target = (
            args.out
            or (args.run_dir if args.run_dir.is_dir() else args.run_dir.parent) / "replay_law.png"
        )
        plot_result(res, target, f"{args.run_dir}: {law}")
        print(f"  wrote {target}")
    return 0

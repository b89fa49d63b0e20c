"""``fcemu fly``: fly a scenario in the closed loop and write its records.

Runs the emulated FlightCtrl against the plant with the scripted pilot and the
in-process vision computer, as fast as possible (or paced to the wall clock
with ``--pty``, to watch the debug stream live with ``fcgs log``), then prints
a summary and writes to ``--out`` (default ``runs/<scenario>``):
``summary.json``, ``serial_tx.hxraw`` (every byte the FlightCtrl sent on
USART0), ``trajectory.npz`` (truth and estimates), ``law_trace.npz`` (every
law step's integer inputs, state and outputs) and, with ``--plot``, PNG
figures laid out like the thesis's figures 6.7-6.18. See ``docs/flight.md``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from protocol.cli_support import CliError

NAME = "fly"
HELP = "fly a closed-loop scenario (see 'fcemu scenarios') and write summary, capture, traces"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", required=True, metavar="NAME", help="scenario to fly")
    parser.add_argument(
        "--seconds", type=float, metavar="S", help="emulated seconds (default: the scenario's)"
    )
    parser.add_argument("--seed", type=int, default=0, metavar="N", help="noise seed (default 0)")
    parser.add_argument(
        "--out", type=Path, metavar="DIR", help="output directory (runs/<scenario>)"
    )
    parser.add_argument("--plot", action="store_true", help="also write PNG figures")
    parser.add_argument(
        "--pty",
        action="store_true",
        help="expose USART0 on a pseudo-terminal and pace to real time (prints 'serial: <path>')",
    )
    parser.add_argument(
        "--speed", type=float, default=1.0, help="with --pty: emulated / wall time (default 1.0)"
    )
    parser.add_argument(
        "--strict", action="store_true", help="strict mode: dispatch every interrupt individually"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument(
        "--plant-variation",
        type=int,
        metavar="SEED",
        help="draw the plant's parameters (+-10 %%, docs/sweeps.md) from SEED; the firmware "
        "keeps its nominal design (default: the nominal plant)",
    )


def run(args: argparse.Namespace) -> int:
    from emulator.testbed.flight import runner
    from emulator.testbed.flight.scenarios import UnknownScenario, get
    from emulator.testbed.flight.summary import format_summary

    try:
        scenario = get(args.scenario)
    except UnknownScenario as exc:
        raise CliError(str(exc)) from None
    if args.seconds is not None and not (math.isfinite(args.seconds) and args.seconds > 0):
        raise CliError(f"--seconds must be a positive number, got {args.seconds}")
    if args.speed is not None and not (math.isfinite(args.speed) and args.speed > 0):
        raise CliError(f"--speed must be a positive number, got {args.speed}")
    if not 0 <= args.seed < 2**32:
        raise CliError(f"--seed must be in 0..{2**32 - 1}, got {args.seed}")
    out_dir: Path = args.out if args.out is not None else Path("runs") / scenario.name
    if out_dir.exists() and not out_dir.is_dir():
        raise CliError(f"--out {out_dir} exists and is not a directory")
    try:
        from emulator.testbed.flight.backend import RigBackend
    except ImportError as exc:
        raise CliError(f"the rig is not available: {exc}") from None

    rig_kwargs: dict[str, object] = {}
    variation: dict[str, float] | None = None
    if args.plant_variation is not None:
        if not 0 <= args.plant_variation < 2**32:
            raise CliError(
                f"--plant-variation must be in 0..{2**32 - 1}, got {args.plant_variation}"
            )
        from emulator.testbed.sweep.variation import draw_params

        rig_kwargs["params"], variation = draw_params(args.plant_variation)
    try:
        backend = RigBackend(
            seed=args.seed,
            sensor_noise=scenario.sensor_noise,
            strict=True if args.strict else None,
            pty=args.pty,
            **rig_kwargs,
        )
    except (OSError, ValueError) as exc:
        raise CliError(f"cannot build the rig: {exc}") from None
    if args.pty:
        print(f"serial: {backend.pty_path}", flush=True)
    total = scenario.default_seconds if args.seconds is None else args.seconds
    bar = None
    if not args.quiet and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=round(total, 2), unit="s", desc=scenario.name, file=sys.stderr)

    def progress(t_s: float) -> None:
        if bar is not None:
            bar.n = round(t_s, 2)
            bar.refresh()

    try:
        result = runner.fly(
            backend,
            scenario,
            seconds=args.seconds,
            seed=args.seed,
            progress=progress,
            pace=args.speed if args.pty else None,
            io_poll=backend.poll_io if args.pty else None,
        )
    finally:
        if bar is not None:
            bar.close()
        backend.close()
    if variation is not None:
        result.summary["plant_variation_seed"] = args.plant_variation
        result.summary["plant_params"] = variation
    try:
        files = runner.write_result(result, out_dir, plot=args.plot)
    except OSError as exc:
        raise CliError(f"cannot write to {out_dir}: {exc}") from None
    print(format_summary(result.summary))
    print(f"  wrote {', '.join(p.name for p in files.values())} to {out_dir}")
    return 0

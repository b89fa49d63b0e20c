"""``fcemu sweep SPEC --out DIR``: many closed-loop flights as Dask tasks, one Parquet row each.

SPEC is a TOML sweep file (docs/sweeps.md): scenarios, axes (seeds, faults,
disturbance magnitude, transit speed, controller and baseline gain scale,
plant parameters) on a grid or as seeded random draws, and the plant's
uncertainty (on by default: the plant is drawn per run while the firmware keeps
its nominal design). Without --scheduler a LocalCluster of --workers processes
runs here; with it the same sweep goes to an existing Dask cluster. Rows land
in DIR/rows/*.parquet as runs finish; running the same command again flies
only the runs that have no row (after a Ctrl-C, a lost worker, a crash).
--only N re-flies run N alone and writes its summary, trajectory, law trace
and capture to --out.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from protocol.cli_support import CliError

NAME = "sweep"
HELP = "fly a Monte Carlo / grid sweep of scenarios on Dask into a Parquet dataset"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", type=Path, metavar="SPEC", help="TOML sweep file")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="results directory")
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="Dask scheduler (tcp://HOST:8786); default: a LocalCluster",
    )
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="LocalCluster worker processes (default: CPU count)",
    )
    parser.add_argument(
        "--only", type=int, metavar="INDEX", help="fly run INDEX alone and write its files to --out"
    )
    parser.add_argument("--list", action="store_true", help="print the runs; fly nothing")
    parser.add_argument("--limit", type=int, metavar="N", help="fly at most N of the missing runs")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from emulator.testbed.sweep.spec import SpecError, load

    try:
        spec = load(args.spec)
    except SpecError as exc:
        raise CliError(str(exc)) from None
    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers must be at least 1, got {args.workers}")
    if args.workers is not None and args.scheduler:
        raise CliError("--workers is for the LocalCluster; a --scheduler's cluster has its own")
    n = spec.n_runs()
    if args.list:
        for r in spec.runs():
            params = " ".join(f"{k}={v}" for k, v in sorted(r.params.items()))
            print(
                f"{r.index:6d} {r.scenario:14s} seed={r.seed} plant={r.plant_variation_seed} {params}"
            )
        return 0
    if args.only is not None:
        return _only(spec, args.only, args.out)
    if args.out.exists() and not args.out.is_dir():
        raise CliError(f"--out {args.out} exists and is not a directory")

    from emulator.testbed.sweep.driver import run_sweep
    from emulator.testbed.sweep.store import StoreError

    try:
        outcome = run_sweep(
            spec,
            args.out,
            scheduler=args.scheduler,
            workers=args.workers,
            progress=not args.quiet and sys.stderr.isatty(),
            limit=args.limit,
        )
    except StoreError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"cannot run the sweep: {exc}") from None
    done = outcome.already_done + outcome.flown
    print(
        f"sweep {spec.name}: {done} of {n} runs done ({outcome.already_done} before, "
        f"{outcome.flown} now, {outcome.failed} failed); "
        f"{outcome.flight_s:.0f} flight-s in {outcome.wall_s:.0f} s wall "
        f"= {outcome.throughput:.2f} flight-s per wall-s"
    )
    print(f"  rows: {args.out / 'rows'}; report: fcemu sweep-report {args.out}")
    print(
        f"  re-fly one row alone: fcemu sweep {args.spec} --only INDEX --out runs/sweep-run-INDEX"
    )
    if outcome.interrupted:
        print(
            "interrupted: run the same command again to fly only the missing runs", file=sys.stderr
        )
        return 130
    return 0


def _only(spec, index: int, out: Path) -> int:  # type: ignore[no-untyped-def]
    from emulator.testbed.flight.summary import format_summary
    from emulator.testbed.sweep.execute import run_in_child
    from emulator.testbed.sweep.spec import SpecError

    try:
        run = spec.run(index)
    except SpecError as exc:
        raise CliError(str(exc)) from None
    params = " ".join(f"{k}={v}" for k, v in sorted(run.params.items()))
    print(f"run {index}: {run.scenario} seed={run.seed} plant={run.plant_variation_seed} {params}")
    reply = run_in_child(run, spec.timeout_s, out_dir=out)
    if reply["status"] != "ok":
        raise CliError(f"run {index} {reply['status']}: {reply.get('error')}")
    print(format_summary(reply["summary"]))
    print(f"  wrote summary.json, trajectory.npz, law_trace.npz, serial_tx.hxraw to {out}")
    return 0

"""``fcgs replay CAPTURE``: decode a capture to CSV, plot it, summarise it, or re-emit it."""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
from typing import Any

from ground_station.capture import CaptureContents, Direction, timed_chunks
from ground_station.commands._common import load, write_output, write_output_bytes
from ground_station.debugstream import (
    ROW_ANALOG,
    ROW_T,
    TIME_COLUMN,
    DebugTable,
    decode_capture,
    stream_stats,
    write_table_csv,
)
from ground_station.ftcstream import LAMBDA_ONE, FtcRow, ftc_rows
from ground_station.reemit import CaptureAnswers, PtyEmitter, ReemitError
from protocol.cli_support import CliError, silence_stdout

NAME = "replay"
HELP = "decode a capture to CSV, plot channels, print statistics, or re-emit it on a pty"
DESCRIPTION = """\
Read CAPTURE (written by `fcgs log --capture`, or a plain raw-byte file such as
`cat /dev/ttyUSB0 > file`) and, as asked:

  --csv OUT      one row per DebugOut: t_s + 32 labelled values (the same CSV
                 `fcgs log` wrote live for the same run); t_s is the receive
                 time of a `fcgs log` capture, the emulated FlightCtrl clock
                 (s since reset) of an `fcemu fly` serial_tx.hxraw
  --plot OUT.png chosen --channels against time (matplotlib), plus a panel of
                 the adaptive law's lambda_hat (rotors 1..6) when the capture
                 holds FtcStatus ('F') frames; the time axis says which clock
  --stats        frames by command, checksum errors, gaps, effective rate
                 (the default when nothing else is asked)
  --to-pty       re-emit the received bytes on a new virtual serial port with
                 the recorded timing divided by --speed; prints `serial: PATH`
                 first, waits for a client, stops when done or when it closes.
                 Label ('a') and version ('v') requests are answered with the
                 capture's own 'A' and 'V' frames, so `fcgs log PATH` works
                 against the replay as against the board

A file without the capture header is read as raw serial bytes; one in which
no MikroKopter frame ('#' ... '\r' with a good checksum) can be found is not
a capture either way, and is refused with a one-line error.

Damaged or truncated captures replay every intact record; what was skipped is
reported on stderr."""

#: Channels plotted when --channels is not given.
DEFAULT_PLOT_CHANNELS = 4


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("capture", help="capture file or raw serial bytes")
    parser.add_argument("--csv", metavar="OUT", help="write DebugOut rows as CSV ('-': stdout)")
    parser.add_argument("--plot", metavar="OUT.png", help="plot channels against time")
    parser.add_argument(
        "--channels",
        nargs="+",
        metavar="CH",
        help=f"channels to plot: labels or indices 0..31 (default the first {DEFAULT_PLOT_CHANNELS})",
    )
    parser.add_argument("--stats", action="store_true", help="print stream statistics")
    parser.add_argument("--json", action="store_true", help="statistics as one JSON object")
    parser.add_argument(
        "--to-pty", action="store_true", help="re-emit on a new virtual serial port"
    )
    parser.add_argument("--link", metavar="PATH", help="with --to-pty: a stable symlink to the pty")
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="with --to-pty: time scale (2 = twice as fast)",
    )
    parser.add_argument(
        "--wait",
        type=float,
        metavar="S",
        help="with --to-pty: give up if no client opens the port within S seconds (default: wait)",
    )


def run(args: argparse.Namespace) -> int:
    if not args.speed > 0:
        raise CliError(f"--speed {args.speed} must be positive")
    if args.link and not args.to_pty:
        raise CliError("--link needs --to-pty")
    if args.channels and not args.plot:
        raise CliError("--channels needs --plot")
    contents = load(args.capture, "fcgs replay")
    if contents.raw:
        _require_frames(args.capture, contents)
    if args.to_pty:
        return _to_pty(args, contents)
    try:
        return _replay(args, contents)
    except BrokenPipeError:
        raise
    except OSError as exc:  # stdout (--csv -, the statistics) on a full disk
        silence_stdout()
        raise CliError(f"cannot write stdout: {exc.strerror or exc}") from None


def _require_frames(path: str, contents: CaptureContents) -> None:
    """A raw byte file must hold at least one good frame to count as serial bytes."""
    frames, _counters = decode_capture(contents, Direction.RX)
    if frames:
        return
    what = "empty" if not contents.total_bytes else f"{contents.total_bytes} bytes"
    raise CliError(
        f"{path} is not a capture: no capture header, and no MikroKopter frame in it ({what})"
    )


def _replay(args: argparse.Namespace, contents: CaptureContents) -> int:
    table, _counters = DebugTable.from_capture(contents)
    if args.csv:
        _write_csv(table, args.csv)
    if args.plot:
        _plot(table, args.plot, args.channels, ftc_rows(contents), contents.time_basis)
    if args.stats or args.json or not (args.csv or args.plot):
        frames, counters = decode_capture(contents, Direction.RX)
        tx, _ = decode_capture(contents, Direction.TX)
        stats = stream_stats(frames, counters, tx, time_basis=contents.time_basis)
        out = sys.stdout if args.csv != "-" else sys.stderr
        if args.json:
            d = stats.as_dict()
            d["capture_skipped"] = [
                {"offset": s.offset, "length": s.length, "reason": s.reason}
                for s in contents.skipped
            ]
            print(json.dumps(d), file=out)
        else:
            for line in stats.lines():
                print(line, file=out)
            if contents.skipped:
                print(
                    f"capture damage: {contents.skipped_bytes} bytes skipped in"
                    f" {len(contents.skipped)} ranges",
                    file=out,
                )
    sys.stdout.flush()
    return 0


def _write_csv(table: DebugTable, path: str) -> None:
    if path == "-":
        write_table_csv(table, sys.stdout)
        return
    write_output(path, lambda f: write_table_csv(table, f))


def resolve_channels(columns: list[str], wanted: list[str] | None) -> list[int]:
    """Indices (0..31) of the channels named by label or number."""
    names = columns[1:]
    if not wanted:
        return list(range(min(DEFAULT_PLOT_CHANNELS, len(names))))
    out = []
    for w in wanted:
        if w in names:
            out.append(names.index(w))
        elif w.isdigit() and int(w) < len(names):
            out.append(int(w))
        else:
            raise CliError(f"unknown channel {w!r}; channels are 0..31 or: {', '.join(names)}")
    return out


def time_axis_label(time_basis: str) -> str:
    """The plot's time-axis label for a capture's ``time_basis`` (``CaptureContents``)."""
    return f"{TIME_COLUMN} (s): {time_basis}"


def _plot(
    table: DebugTable,
    path: str,
    wanted: list[str] | None,
    ftc: list[FtcRow] | None = None,
    time_basis: str = "receive times",
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = replay_figure(table, wanted, ftc, time_basis)
    # Rendered in memory, then written whole: matplotlib does not report a write
    # that fails when its file is closed (``--plot /dev/full`` "succeeded").
    image = io.BytesIO()
    fmt = os.path.splitext(path)[1][1:].lower() or "png"
    try:
        fig.savefig(image, dpi=100, format=fmt)
    except ValueError as exc:
        raise CliError(f"cannot write {path}: {exc}") from None
    finally:
        plt.close(fig)
    write_output_bytes(path, image.getvalue())


def replay_figure(
    table: DebugTable,
    wanted: list[str] | None,
    ftc: list[FtcRow] | None = None,
    time_basis: str = "receive times",
) -> Any:
    """The ``--plot`` figure (a matplotlib ``Figure``, not closed): one panel per channel,
    labelled with the channel's debug label (name and unit, or ``analog<i>`` when the
    capture has no labels), and the lambda_hat panel; the time axis names the clock."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = table.columns
    chans = resolve_channels(columns, wanted)
    if not table.rows:
        raise CliError("no DebugOut frames in the capture: nothing to plot")
    t = [r[ROW_T] / 1e9 for r in table.rows]
    panels = len(chans) + (1 if ftc else 0)
    fig, axes = plt.subplots(panels, 1, sharex=True, figsize=(9, 1.8 * panels + 0.8))
    if panels == 1:
        axes = [axes]
    for ax, ch in zip(axes, chans, strict=False):
        ax.plot(t, [r[ROW_ANALOG + ch] for r in table.rows], linewidth=0.8)
        ax.set_ylabel(columns[1 + ch], fontsize=8)
        ax.grid(True, alpha=0.3)
    if ftc:
        ax = axes[-1]
        tf = [r[0] / 1e9 for r in ftc]
        for i in range(6):
            ax.plot(tf, [r[1 + i] / LAMBDA_ONE for r in ftc], linewidth=0.8, label=f"rotor {i + 1}")
        ax.set_ylabel("lambda_hat ('F')", fontsize=8)
        ax.legend(fontsize=6, ncol=6, loc="lower left")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel(time_axis_label(time_basis))
    if not any(table.labels):
        axes[0].set_title(
            "no debug labels ('A') in the capture: channels by index", fontsize=8, loc="left"
        )
    fig.tight_layout()
    return fig


def _to_pty(args: argparse.Namespace, contents: CaptureContents) -> int:
    chunks = list(timed_chunks(contents, Direction.RX))
    frames, _counters = decode_capture(contents, Direction.RX)
    answers = CaptureAnswers(f.frame for f in frames)
    try:
        emitter = PtyEmitter(args.link)
    except ReemitError as exc:
        raise CliError(str(exc)) from None
    with emitter:
        print(f"serial: {emitter.link or emitter.path}", flush=True)
        held = f"{len(answers.labels)} labels" + (", the version" if answers.version else "")
        print(
            f"replay: {len(chunks)} records; answers {held}; waiting for a client to open the port",
            file=sys.stderr,
        )
        if not emitter.wait_for_client(args.wait):
            raise CliError(f"no client opened {emitter.path} within {args.wait:g} s")
        report = emitter.emit(chunks, speed=args.speed, respond=answers)
        emitter.linger(respond=answers)
    how = "client closed the port; stopped" if report.client_closed else "done"
    print(
        f"replay: {how}: {report.records} of {len(chunks)} records, {report.bytes} bytes,"
        f" worst lateness {report.max_late_ns / 1e6:.3f} ms; {answers.answered} requests"
        f" answered, {answers.unanswered} without an answer in the capture",
        file=sys.stderr,
    )
    return 0

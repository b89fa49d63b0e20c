"""``fcgs log URL``: fetch the debug labels, subscribe, and log DebugOut rows as CSV."""

from __future__ import annotations

import argparse
import sys
import time
from typing import IO

from ground_station.capture import CaptureError, CaptureWriter
from ground_station.debugstream import DebugCsvWriter, DebugRow, DebugTable, debug_row
from ground_station.ftcstream import ftc_row, write_ftc_header, write_ftc_row
from ground_station.link import Link, LinkError, Received, interval_for_rate
from protocol.cli_support import CliError, silence_stdout
from protocol.messages import DEBUG_CHANNELS

NAME = "log"
HELP = "log the FlightCtrl's debug stream as labelled CSV (optionally capturing every byte)"
DESCRIPTION = """\
Open URL at 57,600 baud, fetch the 32 debug labels, subscribe to the DebugOut
stream at --rate and write one CSV row per DebugOut: a receive-time column
(t_s, seconds since the log started) and the 32 values under their labels.
The subscription is renewed every second (the FlightCtrl drops it 4 s after
the last request). A vanished port or a restarting peer is reported and
reconnected. A live count of frames and errors goes to stderr. With
--capture, every byte received and sent is recorded (see docs/capture.md).
The CSV is flushed after every read from the port that produced rows, so a
killed log loses at most the rows of the read in progress; a write error (a
full disk) stops the log with a one-line error and exit status 1."""

#: Seconds between two updates of the live status line (terminal) ...
STATUS_PERIOD_TTY_S = 0.25
#: ... and between two status lines when stderr is not a terminal.
STATUS_PERIOD_PIPE_S = 5.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("url", help="serial device path or pyserial URL")
    parser.add_argument(
        "--rate",
        type=float,
        default=10.0,
        metavar="HZ",
        help="DebugOut frames per second to request (default 10; the line limits it to ~61)",
    )
    parser.add_argument(
        "--seconds", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)"
    )
    parser.add_argument("--out", metavar="FILE.csv", help="CSV output (default: stdout)")
    parser.add_argument("--capture", metavar="FILE", help="record every byte to this capture")
    parser.add_argument(
        "--ftc-out",
        metavar="FILE.csv",
        help="also subscribe to the adaptive law's FtcStatus ('F') and write its rows here",
    )
    parser.add_argument(
        "--ftc-rate",
        type=float,
        default=10.0,
        metavar="HZ",
        help="FtcStatus frames per second to request with --ftc-out (default 10: 340 bytes/s)",
    )
    parser.add_argument(
        "--quiet", action="store_true", help="no live status on stderr (messages still appear)"
    )


class _Status:
    """The live count on stderr: one rewritten line on a terminal, periodic lines otherwise."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.period_s = STATUS_PERIOD_TTY_S if self.tty else STATUS_PERIOD_PIPE_S
        self._last = time.monotonic()
        self._shown = False

    def message(self, text: str) -> None:
        if self._shown:
            sys.stderr.write("\r\x1b[K")
            self._shown = False
        print(text, file=sys.stderr, flush=True)

    def update(self, line: str, force: bool = False) -> bool:
        now = time.monotonic()
        if not force and now - self._last < self.period_s:
            return False
        self._last = now
        if self.enabled:
            if self.tty:
                sys.stderr.write("\r\x1b[K" + line)
                self._shown = True
            else:
                sys.stderr.write(line + "\n")
            sys.stderr.flush()
        return True

    def finish(self) -> None:
        if self._shown:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self._shown = False


def _status_line(link: Link, rows: int, elapsed_s: float) -> str:
    c = link.counters
    rate = rows / elapsed_s if elapsed_s > 0 else 0.0
    errors = c["checksum_errors"] + c["overlong"] + c["malformed"] + c["truncated"]
    return (
        f"log: {rows} DebugOut ({rate:.1f}/s), {c['frames']} frames, {errors} errors"
        f" ({c['checksum_errors']} checksum), {c['garbage_bytes']} garbage bytes,"
        f" {c['disconnects']} disconnects"
    )


def run(args: argparse.Namespace) -> int:
    try:
        interval = interval_for_rate(args.rate)
    except ValueError as exc:
        raise CliError(f"--rate: {exc}") from None
    if args.seconds is not None and not args.seconds > 0:
        raise CliError(f"--seconds {args.seconds} must be positive")
    ftc_interval = None
    if args.ftc_out:
        try:
            ftc_interval = interval_for_rate(args.ftc_rate)
        except ValueError as exc:
            raise CliError(f"--ftc-rate: {exc}") from None
    status = _Status(enabled=not args.quiet)
    capture = None
    if args.capture:
        try:
            capture = CaptureWriter(args.capture)
        except CaptureError as exc:
            raise CliError(str(exc)) from None
    out: IO[str]
    if args.out:
        try:
            out = open(args.out, "w", newline="")  # noqa: SIM115 - closed below
        except OSError as exc:
            if capture:
                capture.close()
            raise CliError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    else:
        out = sys.stdout
    where = args.out or "stdout"
    ftc_file: IO[str] | None = None
    if args.ftc_out:
        try:
            ftc_file = open(args.ftc_out, "w", newline="")  # noqa: SIM115 - closed below
        except OSError as exc:
            if capture:
                capture.close()
            if out is not sys.stdout:
                out.close()
            raise CliError(f"cannot write {args.ftc_out}: {exc.strerror or exc}") from None
    link = Link(args.url, capture=capture, status=status.message)
    error: str | None = None
    broken_pipe = False
    if ftc_file is not None and ftc_interval is not None:
        ftc_writer = write_ftc_header(ftc_file)

        def on_ftc(rec: Received) -> None:
            row = ftc_row(rec.t_ns, rec.frame)
            if row is not None:
                write_ftc_row(ftc_writer, row)

        link.on("F", on_ftc)
    try:
        return _log(link, args, interval, out, status, ftc_interval)
    except (CliError, CaptureError) as exc:
        error = str(exc)
    except BrokenPipeError:
        broken_pipe = True  # stdout's reader went away (`| head`): stop quietly
    except OSError as exc:  # the CSV: a full disk, ...
        error = f"cannot write {where}: {exc.strerror or exc}"
    finally:
        # Close everything even after an error, then report the first error only:
        # a close that fails after a failed write must not mask the reason.
        link.close()
        if ftc_file is not None:
            try:
                ftc_file.close()
            except OSError as exc:
                error = error or f"cannot write {args.ftc_out}: {exc.strerror or exc}"
        if capture:
            try:
                capture.close()
            except CaptureError as exc:
                error = error or str(exc)
        try:
            if out is not sys.stdout:
                out.close()
            elif not broken_pipe:
                out.flush()
        except OSError as exc:
            error = error or f"cannot write {where}: {exc.strerror or exc}"
        if out is sys.stdout and (error or broken_pipe):
            silence_stdout()
    if error:
        raise CliError(error)
    return 0


def _log(
    link: Link,
    args: argparse.Namespace,
    interval: int,
    out: IO[str],
    status: _Status,
    ftc_interval: int | None = None,
) -> int:
    writer = DebugCsvWriter(out)
    columns: list[str] = []
    early: list[DebugRow] = []  # DebugOut received before the labels were known
    rows = 0

    def on_debug(rec: Received) -> None:
        # Every DebugOut received becomes a row, even one from a subscription still
        # running when the log started, so that the replay of the capture (which
        # holds every byte) gives the same CSV.
        nonlocal rows
        row = debug_row(rec.t_ns, rec.frame)
        if row is None:
            return
        if columns:
            writer.write_row(row, columns)
        else:
            early.append(row)
        rows += 1

    link.on("D", on_debug)
    try:
        link.open()
        labels = link.fetch_labels(DEBUG_CHANNELS)
    except LinkError as exc:
        raise CliError(str(exc)) from None
    columns.extend(DebugTable(labels=list(labels)).columns)
    writer.write_header(columns)
    for row in early:
        writer.write_row(row, columns)
    writer.flush()
    note = " (the line carries at most ~61 DebugOut/s)" if interval < 2 else ""
    status.message(
        f"log: {len(labels)} labels; requesting DebugOut every {interval * 10} ms"
        f" ({100 / interval:g} Hz){note}"
    )
    start = time.monotonic()
    deadline = None if args.seconds is None else start + args.seconds
    link.subscribe_debug(interval)
    if ftc_interval is not None:
        link.subscribe_ftc(ftc_interval)
    interrupted = False
    try:
        while deadline is None or time.monotonic() < deadline:
            before = rows
            link.poll()
            if rows != before:
                # Every read that produced rows is flushed at once: the CSV never
                # lags the capture by more than the read in progress.
                writer.flush()
            status.update(_status_line(link, rows, time.monotonic() - start))
    except KeyboardInterrupt:
        interrupted = True
    writer.flush()
    if link.connected:
        link.unsubscribe_debug()
        if ftc_interval is not None:
            link.unsubscribe_ftc()
    status.update(_status_line(link, rows, time.monotonic() - start), force=True)
    status.finish()
    where = args.out or "stdout"
    cap = f"; capture {args.capture}" if args.capture else ""
    status.message(
        f"log: wrote {rows} rows to {where}{cap}" + (" (interrupted)" if interrupted else "")
    )
    return 0

"""``fcgs decode FILE|-``: print every MikroKopter frame in raw serial bytes or a capture."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from typing import Any

from ground_station.capture import CaptureContents, Direction
from ground_station.commands._common import load, write_output
from ground_station.debugstream import (
    DEBUG_OUT_BYTES,
    DebugTable,
    TimedFrame,
    decode_capture,
    direction_of,
    format_time,
    write_table_csv,
)
from protocol.cli_support import CliError, silence_stdout
from protocol.framing import DecoderCounters
from protocol.messages import MessageError, parse_frame, spec_for, unpack_debug_out

NAME = "decode"
HELP = "print one line per frame of raw serial bytes or a capture, then the counters"
DESCRIPTION = """\
Decode FILE (raw serial bytes as from `cat /dev/ttyUSB0 > file`, or a capture
written by `fcgs log --capture`; `-` reads stdin) and print one line per frame:
time (s; for raw bytes the nominal time at 57,600 baud), direction (rx: from
the FlightCtrl, tx: to it), address, command and the typed fields. Ends with
the decoder's counters (frames, checksum errors, overlong, garbage bytes, ...).
--json prints JSON lines instead (the last one holds the summary); --csv OUT
writes the DebugOut records with 32 columns named by the labels when 'A'
frames were seen, else analog0..analog31."""

DIRECTION_NAMES = {Direction.RX: "rx", Direction.TX: "tx"}
DEBUG_OUT_NAME = spec_for("D").name


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="raw serial bytes or a capture ('-': stdin)")
    parser.add_argument("--json", action="store_true", help="JSON lines")
    parser.add_argument("--csv", metavar="OUT", help="write the DebugOut records as CSV")
    parser.add_argument(
        "--checksum", choices=["mk", "crc16"], default="mk", help="frame checksum (default mk)"
    )


def plain(obj: Any) -> Any:
    """construct containers as JSON-ready dicts and lists (private keys dropped)."""
    if isinstance(obj, Mapping):
        return {str(k): plain(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, list | tuple):
        return [plain(v) for v in obj]
    if isinstance(obj, bytes):
        return obj.hex()
    return obj


def frame_record(tf: TimedFrame) -> dict[str, Any]:
    """The JSON-ready description of one frame."""
    f = tf.frame
    rec: dict[str, Any] = {
        "t_s": float(format_time(tf.t_ns)),
        "dir": DIRECTION_NAMES[tf.direction],
        "address": f.address,
        "command": f.command,
    }
    if f.command == "D" and tf.direction == Direction.RX and len(f.payload) >= DEBUG_OUT_BYTES:
        # The bulk of any stream: unpacked with the struct twin of the DebugOut layout
        # (protocol.messages.fast_unpacker), 50x faster than construct, same fields.
        v = unpack_debug_out(f.payload)
        rec["name"] = DEBUG_OUT_NAME
        rec["fields"] = {"status": list(v[:2]), "analog": list(v[2:])}
        return rec
    try:
        msg = parse_frame(f, direction_of(tf.direction))
    except MessageError as exc:
        rec["payload_hex"] = f.payload.hex()
        rec["error"] = str(exc)
        return rec
    rec["name"] = msg.name
    rec["fields"] = plain(msg.fields)
    return rec


def frame_line(rec: dict[str, Any]) -> str:
    """The text line of one frame record."""
    head = f"{rec['t_s']:.6f} {rec['dir']} addr {rec['address']} {rec['command']}"
    if "error" in rec:
        return f"{head} ! {rec['error']} payload {rec['payload_hex'] or '-'}"
    fields = " ".join(f"{k}={_short(v)}" for k, v in rec["fields"].items())
    return f"{head} {rec['name']} {fields}".rstrip()


def _short(v: Any) -> str:
    if isinstance(v, list):
        return "[" + ",".join(map(str, v)) + "]"
    if isinstance(v, str):
        return json.dumps(v)
    return str(v)


def run(args: argparse.Namespace) -> int:
    contents = load(args.file, "fcgs decode")
    rx, rx_counters = decode_capture(contents, Direction.RX, args.checksum)
    tx, tx_counters = decode_capture(contents, Direction.TX, args.checksum)
    frames = sorted(rx + tx, key=lambda tf: tf.t_ns) if tx else rx
    try:
        return _print(args, contents, frames, rx, rx_counters, tx_counters)
    except BrokenPipeError:
        raise
    except OSError as exc:
        silence_stdout()
        raise CliError(f"cannot write stdout: {exc.strerror or exc}") from None


def _print(
    args: argparse.Namespace,
    contents: CaptureContents,
    frames: list[TimedFrame],
    rx: list[TimedFrame],
    rx_counters: DecoderCounters,
    tx_counters: DecoderCounters,
) -> int:
    out = sys.stdout
    for tf in frames:
        rec = frame_record(tf)
        out.write((json.dumps(rec) if args.json else frame_line(rec)) + "\n")
    summary: dict[str, Any] = {"rx": rx_counters.as_dict()}
    if not contents.raw:
        summary["tx"] = tx_counters.as_dict()
        summary["capture"] = {
            "records": len(contents.records),
            "skipped_bytes": contents.skipped_bytes,
            "skipped_ranges": len(contents.skipped),
        }
    if args.csv:
        table = DebugTable().observe_all(rx)
        write_output(args.csv, lambda f: write_table_csv(table, f))
        summary["csv_rows"] = len(table.rows)
    if args.json:
        out.write(json.dumps({"summary": summary}) + "\n")
    else:
        for part, d in summary.items():
            if isinstance(d, dict):
                items = ", ".join(f"{k} {v}" for k, v in d.items())
                out.write(f"summary {part}: {items}\n")
            else:
                out.write(f"summary {part}: {d}\n")
    out.flush()
    return 0

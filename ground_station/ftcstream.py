"""The adaptive law's telemetry (FtcStatus, 'F'): rows, CSV and the columns both share.

Information: ``fcgs log --ftc-out`` writes one row per 'F' as it arrives;
``fcgs replay --plot`` adds a panel of lambda_hat when the capture holds 'F'
frames. Fields and units: ``protocol.messages.FtcStatus`` and docs/protocol.md.
"""

from __future__ import annotations

import csv
from typing import IO, Any

from ground_station.capture import CaptureContents, Direction
from ground_station.debugstream import decode_capture, format_time
from protocol.framing import Frame
from protocol.messages import MOTORS, MessageError, parse_frame

FTC_COLUMNS: tuple[str, ...] = (
    "t_s",
    *(f"lambda_{i + 1}" for i in range(MOTORS)),
    "rotor",
    "flags",
    "state",
    "abandoned",
    "e_uk",
    "e_un",
)
"""CSV columns: receive time (s), lambda_hat of rotors 1..6 (1 = nominal), the rest raw."""

LAMBDA_ONE = 1 << 14
"""lambda_hat = 1 in the message (Q14)."""

FtcRow = tuple[int, ...]
"""``(t_ns, lambda_q14 x 6, rotor, flags, state, abandoned, e_uk, e_un)``."""


def ftc_row(t_ns: int, frame: Frame) -> FtcRow | None:
    """The row of one 'F' frame (None for any other frame or one that does not parse)."""
    if frame.command != "F":
        return None
    try:
        m = parse_frame(frame, "from_fc")
    except MessageError:
        return None
    f = m.fields
    return (t_ns, *f.lambda_q14, f.rotor, f.flags, f.state, f.abandoned, f.e_uk, f.e_un)


def ftc_rows(contents: CaptureContents) -> list[FtcRow]:
    """Every 'F' the FlightCtrl sent in a capture, in order."""
    frames, _ = decode_capture(contents, Direction.RX)
    rows = []
    for tf in frames:
        r = ftc_row(tf.t_ns, tf.frame)
        if r is not None:
            rows.append(r)
    return rows


def write_ftc_header(out: IO[str]) -> Any:
    """Start an FtcStatus CSV: the header; returns the writer for :func:`write_ftc_row`."""
    w = csv.writer(out, lineterminator="\n")
    w.writerow(FTC_COLUMNS)
    return w


def write_ftc_row(w: Any, row: FtcRow) -> None:
    """One row: time in s, lambda_hat as decimals (exact Q14), the rest as integers."""
    lam = [f"{v / LAMBDA_ONE:.5f}" for v in row[1 : 1 + MOTORS]]
    w.writerow([format_time(row[0]), *lam, *row[1 + MOTORS :]])

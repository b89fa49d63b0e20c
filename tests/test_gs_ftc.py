"""The ground station's view of the adaptive law: 'F' rows from a capture, their CSV, the
lambda_hat panel of ``fcgs replay --plot``."""

from __future__ import annotations

import io
import struct

from ground_station.capture import CaptureWriter, Direction, parse_capture
from ground_station.commands.replay import _plot
from ground_station.debugstream import DebugTable
from ground_station.ftcstream import FTC_COLUMNS, ftc_rows, write_ftc_header, write_ftc_row
from protocol.messages import build_frame

LAMBDA = [16384, 8192, 16000, 16384, 15000, 17000]


def _capture(path, with_ftc: bool) -> None:
    w = CaptureWriter(path, start_unix_ns=0)
    t = 1_000_000
    for k in range(20):
        t += 10_000_000
        w.write(Direction.RX, build_frame("D", status=[0, 0], analog=[k] * 32), t_ns=t)
        if with_ftc:
            lam = [v - 100 * k for v in LAMBDA]
            f = build_frame(
                "F", lambda_q14=lam, rotor=2, flags=1, state=3, abandoned=0, e_uk=-40, e_un=5
            )
            w.write(Direction.RX, f, t_ns=t + 5_000_000)
    w.close()


def test_ftc_rows_come_out_of_a_capture_in_order_and_write_as_csv(tmp_path):
    cap = tmp_path / "c.hxcap"
    _capture(cap, with_ftc=True)
    rows = ftc_rows(parse_capture(cap.read_bytes()))
    assert len(rows) == 20
    assert rows[0][1:7] == tuple(LAMBDA) and rows[0][7:] == (2, 1, 3, 0, -40, 5)
    assert [r[0] for r in rows] == sorted(r[0] for r in rows)
    out = io.StringIO()
    w = write_ftc_header(out)
    write_ftc_row(w, rows[0])
    header, first = out.getvalue().splitlines()
    assert header.split(",") == list(FTC_COLUMNS)
    assert first.split(",")[1:3] == ["1.00000", "0.50000"]


def _png_height(path) -> int:
    return struct.unpack(">I", path.read_bytes()[20:24])[0]


def test_replay_plot_adds_a_lambda_panel_only_when_the_capture_has_ftc_frames(tmp_path):
    heights = []
    for with_ftc in (False, True):
        cap = tmp_path / f"c{with_ftc}.hxcap"
        _capture(cap, with_ftc)
        contents = parse_capture(cap.read_bytes())
        table, _ = DebugTable.from_capture(contents)
        png = tmp_path / f"p{with_ftc}.png"
        _plot(table, str(png), ["0", "1"], ftc_rows(contents))
        heights.append(_png_height(png))
    assert heights[1] > heights[0]


def test_fcgs_log_ftc_out_writes_the_emulated_flightctrls_ftc_status(tmp_path):
    import csv
    import subprocess
    import sys

    from tests.test_gs_e2e import _start_fcemu, _stop

    out, ftc = tmp_path / "d.csv", tmp_path / "ftc.csv"
    fc, url = _start_fcemu("--seconds", "30", where=("--tcp", "127.0.0.1:0"))
    try:
        log = subprocess.run(
            [sys.executable, "-m", "ground_station", "log", url, "--seconds", "2",
             "--out", str(out), "--ftc-out", str(ftc), "--ftc-rate", "20"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    finally:
        _stop(fc)
    assert log.returncode == 0, log.stderr
    with open(ftc, newline="") as f:
        table = list(csv.reader(f))
    assert table[0] == list(FTC_COLUMNS)
    rows = table[1:]
    assert len(rows) >= 15  # 20 Hz for 2 s, less the start-up
    # fcemu run flies the baseline on the ground: estimates 1, no rotor chosen, state 0
    assert all(r[1:7] == ["1.00000"] * 6 and r[7] == "0" and r[9] == "0" for r in rows)

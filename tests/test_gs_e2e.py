"""End to end against the emulated FlightCtrl, through a real pty, as a new user would.

`fcemu run --pty` and the `fcgs` commands run as separate processes. The
emulator's own record of what it sent is its VCD trace (`fcemu run --vcd`),
whose `usart0.TXD0` wire holds the transmit pin at bit accuracy: the test
decodes the UART bytes from it and checks that the CSV the logger wrote holds
exactly the DebugOut values the emulator transmitted, under the labels it
answered with, at the requested rate on the emulator's clock.
"""

from __future__ import annotations

import bisect
import csv
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ground_station.capture import read_capture
from ground_station.link import Link
from protocol.framing import FrameDecoder
from protocol.messages import parse_frame, unpack_debug_out

FCGS = [sys.executable, "-m", "ground_station"]
FCEMU = [sys.executable, "-m", "emulator"]
#: VCD time unit of the emulator's pins trace (s): its header says "1 us".
VCD_TICK_S = 1e-6


def _rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        table = list(csv.reader(f))
    return table[0], table[1:]


def vcd_wire(path: Path, scope: str, name: str) -> tuple[list[int], list[int]]:
    """(times in ticks, levels) of every change of a 1-bit wire in a VCD file."""
    ident = None
    current = None
    times: list[int] = []
    levels: list[int] = []
    now = 0
    with open(path, encoding="ascii") as f:
        for line in f:
            if ident is None:
                if line.startswith("$scope"):
                    current = line.split()[2]
                elif line.startswith("$var") and current == scope:
                    parts = line.split()
                    if parts[4] == name:
                        ident = parts[3]
                elif line.startswith("$enddefinitions"):
                    raise AssertionError(f"no wire {scope}.{name} in {path}")
                continue
            c = line[0]
            if c == "#":
                now = int(line[1:])
            elif c in "01" and line[1:].rstrip("\n") == ident:
                times.append(now)
                levels.append(int(c))
    return times, levels


def uart_decode(times: list[int], levels: list[int]) -> list[tuple[int, int]]:
    """(tick of the stop bit's middle, byte) of every 8N1 byte on an idle-high wire.

    The bit time is the shortest interval between two changes (every stream of
    MikroKopter frames holds single-bit pulses).
    """
    bit = min(b - a for a, b in zip(times, times[1:], strict=False))

    def level(t: float) -> int:
        k = bisect.bisect_right(times, t) - 1
        return levels[k] if k >= 0 else 1

    out = []
    k = 0
    while k < len(times):
        if levels[k] != 0:
            k += 1
            continue
        start = times[k]
        value = sum(level(start + (1.5 + b) * bit) << b for b in range(8))
        stop = start + 9.5 * bit
        assert level(stop) == 1, f"framing error at tick {start}"
        out.append((int(stop), value))
        k = bisect.bisect_right(times, stop)
    return out


def _start_fcemu(*args: str, where: tuple[str, ...] = ("--pty",)) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(
        [*FCEMU, "run", *where, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    line = proc.stdout.readline()
    if not line.startswith("serial: "):
        proc.kill()
        pytest.fail(f"fcemu run did not print its serial path: {line!r} {proc.stderr.read()}")
    return proc, line.split(" ", 1)[1].strip()


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()


def test_fcgs_version_prints_the_emulated_flightctrls_answer():
    proc, path = _start_fcemu("--seconds", "30")
    try:
        res = subprocess.run([*FCGS, "version", path], capture_output=True, text=True, timeout=30)
    finally:
        _stop(proc)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("FlightCtrl software ")
    assert "protocol " in res.stdout and "hardware errors " in res.stdout


def test_version_and_log_work_over_a_tcp_url(tmp_path):
    fc, url = _start_fcemu("--seconds", "30", where=("--tcp", "127.0.0.1:0"))
    try:
        assert url.startswith("socket://127.0.0.1:")
        ver = subprocess.run([*FCGS, "version", url], capture_output=True, text=True, timeout=30)
        out = tmp_path / "tcp.csv"
        log = subprocess.run(
            [*FCGS, "log", url, "--rate", "20", "--seconds", "1.5", "--out", str(out)],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    finally:
        _stop(fc)
    assert ver.returncode == 0 and ver.stdout.startswith("FlightCtrl software "), ver.stderr
    assert log.returncode == 0, log.stderr
    _header, rows = _rows(out)
    assert len(rows) >= 10


def test_fcgs_log_rows_are_the_values_the_emulator_sent_at_the_rate(tmp_path):
    live, cap, trace = tmp_path / "live.csv", tmp_path / "run.hxcap", tmp_path / "fc.vcd"
    fc, path = _start_fcemu("--seconds", "5.5", "--vcd", str(trace))
    try:
        res = subprocess.run(
            [*FCGS, "log", path, "--rate", "10", "--seconds", "3", "--out", str(live),
             "--capture", str(cap)],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        fc.communicate(timeout=60)  # the emulator finishes its 5.5 s and closes the trace
    finally:
        _stop(fc)
    assert res.returncode == 0, res.stderr

    # What the emulator transmitted, from its own trace.
    tx = uart_decode(*vcd_wire(trace, "usart0", "TXD0"))
    stream = bytes(b for _t, b in tx)
    frames = FrameDecoder().feed(stream)
    cr_ticks = [t for t, b in tx if b == 0x0D]
    assert len(frames) == len(cr_ticks)  # a clean stream: every '\r' ends one frame
    labels = {}
    emu_rows, emu_times = [], []
    for tick, f in zip(cr_ticks, frames, strict=True):
        if f.command == "A":
            m = parse_frame(f)
            labels[m.index] = m.label
        elif f.command == "D":
            emu_rows.append(list(unpack_debug_out(f.payload)[2:]))
            emu_times.append(tick * VCD_TICK_S)

    header, rows = _rows(live)
    assert header[0] == "t_s"
    assert header[1:] == [labels[i] or f"analog{i}" for i in range(32)]
    values = [[int(v) for v in r[1:]] for r in rows]
    assert len(values) >= 15  # 3 s at 10 Hz, even if the emulator ran behind real time
    start = emu_rows.index(values[0])
    assert values == emu_rows[start : start + len(values)]
    assert len(emu_rows) - start - len(values) <= 2  # at most what was in flight at the end
    # The requested rate, on the emulator's clock: a DebugOut every 100 ms, give or
    # take one 128 Hz main-loop period.
    times = emu_times[start : start + len(values)]
    intervals = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert abs(statistics.median(intervals) - 0.100) <= 1 / 128

    # The capture of the same run replays to the same CSV, byte for byte.
    again = tmp_path / "replay.csv"
    rep = subprocess.run(
        [*FCGS, "replay", str(cap), "--csv", str(again)], capture_output=True, text=True, timeout=60
    )
    assert rep.returncode == 0, rep.stderr
    assert again.read_bytes() == live.read_bytes()

    # Re-emitted on a pty, a consumer decodes the same frames in the same order.
    proc = subprocess.Popen(
        [*FCGS, "replay", str(cap), "--to-pty", "--speed", "4"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    pty_path = proc.stdout.readline().split(" ", 1)[1].strip()
    recorded = FrameDecoder().feed(
        b"".join(r.data for r in read_capture(cap).records if r.direction == 0)
    )
    got = []
    with Link(pty_path, reconnect=False, status=lambda s: None) as link:
        end = time.monotonic() + 20
        while len(got) < len(recorded) and time.monotonic() < end:
            got.extend(r.frame for r in link.poll())
    proc.communicate(timeout=30)
    assert got == recorded


def test_fcgs_log_survives_the_emulator_restarting_behind_a_stable_link(tmp_path):
    stable = tmp_path / "fc"
    live, cap = tmp_path / "live.csv", tmp_path / "run.hxcap"
    first, _ = _start_fcemu("--link", str(stable))
    log = subprocess.Popen(
        [*FCGS, "log", str(stable), "--rate", "10", "--seconds", "7", "--out", str(live),
         "--capture", str(cap)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(2.5)
    _stop(first)  # the port vanishes mid-log
    time.sleep(0.5)
    second, _ = _start_fcemu("--link", str(stable))  # the peer comes back
    try:
        _out, err = log.communicate(timeout=60)
    finally:
        _stop(second)
    assert log.returncode == 0, err
    assert "Traceback" not in err
    assert "lost" in err and "back after" in err
    _header, rows = _rows(live)
    times = [float(r[0]) for r in rows]
    before = [t for t in times if t < 2.5]
    after = [t for t in times if t > 3.5]
    assert len(before) >= 8 and len(after) >= 10  # rows from both emulator runs
    assert read_capture(cap).skipped == []
    again = tmp_path / "replay.csv"
    subprocess.run([*FCGS, "replay", str(cap), "--csv", str(again)], check=True, timeout=60)
    assert again.read_bytes() == live.read_bytes()  # nothing recorded was lost

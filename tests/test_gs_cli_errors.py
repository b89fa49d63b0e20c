"""Every failure of an `fcgs` command line is one line on stderr and a non-zero exit.

Full disks (``/dev/full``: every write fails with ENOSPC), inputs that are not
capture files (devices, FIFOs, directories, a live pty), inputs too large to
hold, and a log killed with SIGKILL (the live CSV keeps up with the capture).
"""

from __future__ import annotations

import csv
import errno
import io
import os
import signal
import subprocess
import sys
import time
import types

import pytest
import serial

from ground_station import capture as capture_mod
from ground_station.capture import (
    CaptureError,
    CaptureWriter,
    Direction,
    encode_header,
    read_capture,
)
from ground_station.cli import main
from ground_station.commands._common import write_output
from ground_station.debugstream import decode_capture
from ground_station.fake_fc import FakeFlightCtrl
from ground_station.link import _reason
from protocol.cli_support import CliError
from protocol.framing import encode_frame
from protocol.messages import build_frame

FCGS = [sys.executable, "-m", "ground_station"]
FULL = "/dev/full"

needs_dev_full = pytest.mark.skipif(not os.path.exists(FULL), reason="no /dev/full")


def _assert_one_line_error(res: subprocess.CompletedProcess, *words: str) -> None:
    assert res.returncode != 0
    assert "Traceback" not in res.stderr and "Exception" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("fcgs ") and ": error: " in lines[0]
    for w in words:
        assert w in lines[0], lines[0]


def _fcgs(*argv: str, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, timeout=60):
    return subprocess.run(
        [*FCGS, *argv], stdout=stdout, stderr=subprocess.PIPE, stdin=stdin, text=True,
        timeout=timeout,
    )  # fmt: skip


@pytest.fixture(scope="module")
def cap(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("cap") / "run.hxcap"
    with CaptureWriter(path) as w:
        for i in range(32):
            w.write(Direction.RX, build_frame("A", index=i, label=f"ch {i}"))
        for _ in range(40):
            w.write(Direction.RX, encode_frame(1, "D", bytes(66)))
    return str(path)


# -- full disk ---------------------------------------------------------------


@needs_dev_full
@pytest.mark.parametrize(
    "argv",
    [
        ["replay", "{cap}", "--csv", FULL],
        ["replay", "{cap}", "--plot", FULL],
        ["decode", "{cap}", "--csv", FULL],
    ],
)
def test_an_output_file_on_a_full_disk_is_a_one_line_error(cap, argv):
    res = _fcgs(*[a.format(cap=cap) for a in argv])
    _assert_one_line_error(res, "cannot write /dev/full", "No space left on device")


@needs_dev_full
@pytest.mark.parametrize("argv", [["decode", "{cap}"], ["replay", "{cap}", "--csv", "-"]])
def test_stdout_on_a_full_disk_is_a_one_line_error(cap, argv):
    with open(FULL, "w") as full:
        res = _fcgs(*[a.format(cap=cap) for a in argv], stdout=full)
    _assert_one_line_error(res, "cannot write stdout", "No space left on device")


@needs_dev_full
@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--out", FULL], ["cannot write /dev/full"]),
        (["--capture", FULL], ["cannot write capture /dev/full"]),
        # the CSV fails; closing the capture afterwards must not mask that error
        (["--out", FULL, "--capture", "{tmp}/c.hxcap"], ["cannot write /dev/full"]),
        ([], ["cannot write stdout"]),
    ],
)
def test_fcgs_log_on_a_full_disk_is_a_one_line_error(tmp_path, extra, words):
    argv = [a.format(tmp=tmp_path) for a in extra]
    with FakeFlightCtrl() as fc, open(FULL, "w") as full:
        res = _fcgs(
            "log", fc.path, "--rate", "20", "--seconds", "1", "--quiet", *argv,
            stdout=full if not extra else subprocess.PIPE,
        )  # fmt: skip
    _assert_one_line_error(res, "No space left on device", *words)


def test_a_capture_write_that_fails_leaves_the_capture_valid_to_its_last_record(tmp_path):
    path = tmp_path / "c.hxcap"
    w = CaptureWriter(path)
    w.write(Direction.RX, b"first")
    w.write(Direction.RX, b"second")
    real = w._file

    class HalfWrite:
        """Takes half of the next write, then fails like a full disk."""

        def __init__(self) -> None:
            self.calls = 0

        def write(self, view) -> int:
            self.calls += 1
            if self.calls == 1:
                return real.write(view[: len(view) // 2])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def __getattr__(self, name):
            return getattr(real, name)

    w._file = HalfWrite()
    with pytest.raises(CaptureError, match="No space left on device"):
        w.write(Direction.RX, b"third, cut in half" * 10)
    with pytest.raises(CaptureError, match="earlier write error"):
        w.write(Direction.RX, b"fourth")
    w._file = real
    w.close()
    got = read_capture(path)
    assert [r.data for r in got.records] == [b"first", b"second"]
    assert got.skipped == []


def test_an_output_that_fails_leaves_no_partial_file_and_no_temporary(tmp_path):
    target = tmp_path / "out.csv"

    def fail_midway(f) -> None:
        f.write("t_s,a\n" * 1000)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(CliError, match="No space left on device"):
        write_output(str(target), fail_midway)
    assert list(tmp_path.iterdir()) == []
    target.write_text("old\n")
    with pytest.raises(CliError):
        write_output(str(target), fail_midway)
    assert target.read_text() == "old\n" and list(tmp_path.iterdir()) == [target]
    write_output(str(target), lambda f: f.write("new\n"))
    assert target.read_text() == "new\n" and list(tmp_path.iterdir()) == [target]


# -- inputs that are not capture files ------------------------------------------


@pytest.mark.parametrize("command", ["replay", "decode"])
@pytest.mark.parametrize("what", ["dev_zero", "fifo", "directory", "pty"])
def test_an_input_that_is_not_a_capture_file_is_refused_at_once(tmp_path, command, what):
    master = None
    if what == "dev_zero":
        path = "/dev/zero"
        words = ["character device"]
    elif what == "fifo":
        path = str(tmp_path / "fifo")
        os.mkfifo(path)  # no writer: reading it would block forever
        words = ["FIFO"]
    elif what == "directory":
        path = str(tmp_path)
        words = ["directory"]
    else:
        master, slave = os.openpty()  # the live port of a running FlightCtrl
        path = os.ttyname(slave)
        words = ["character device", "fcgs log --capture"]
    try:
        res = _fcgs(command, path, timeout=30)
    finally:
        if master is not None:
            os.close(master)
            os.close(slave)
    _assert_one_line_error(res, path, *words)


def test_a_file_larger_than_the_reader_holds_is_refused_before_reading(tmp_path, monkeypatch):
    big = tmp_path / "big.hxcap"
    big.write_bytes(encode_header(0) + bytes(5000))
    monkeypatch.setattr(capture_mod, "MAX_CAPTURE_FILE_BYTES", 1000)
    with pytest.raises(CaptureError, match="too large"):
        read_capture(big)


def test_endless_stdin_is_cut_off_with_an_error(monkeypatch, capsys):
    monkeypatch.setattr(capture_mod, "MAX_CAPTURE_FILE_BYTES", 1000)
    fake = types.SimpleNamespace(buffer=io.BytesIO(bytes(5000)), isatty=lambda: False)
    monkeypatch.setattr(sys, "stdin", fake)
    assert main(["replay", "-"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "stdin holds more than 1000 bytes" in err


def test_a_terminal_on_stdin_is_refused(monkeypatch, capsys):
    fake = types.SimpleNamespace(buffer=io.BytesIO(b""), isatty=lambda: True)
    monkeypatch.setattr(sys, "stdin", fake)
    assert main(["decode", "-"]) == 1
    assert "stdin is a terminal" in capsys.readouterr().err


# -- the live log ------------------------------------------------------------------


def _size(path) -> int:
    return path.stat().st_size if path.exists() else 0


def test_a_killed_log_loses_no_row_its_capture_holds(tmp_path):
    out, cap = tmp_path / "live.csv", tmp_path / "run.hxcap"
    with FakeFlightCtrl() as fc:
        proc = subprocess.Popen(
            [*FCGS, "log", fc.path, "--rate", "50", "--out", str(out), "--capture", str(cap)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and _size(out) < 2000:  # header and a few rows
                time.sleep(0.1)
            time.sleep(1.5)  # well inside the old 5 s flush period
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=10)
    with open(out, newline="") as f:
        rows = list(csv.reader(f))[1:]
    frames, _ = decode_capture(read_capture(cap), Direction.RX)
    debug = [tf for tf in frames if tf.frame.command == "D"]
    assert len(debug) >= 50
    # at most the rows of the read in progress are missing (one read: a frame or two)
    assert len(rows) >= len(debug) - 3, (len(rows), len(debug))


def test_a_vanished_port_is_reported_without_pyserials_guess():
    exc = serial.SerialException(
        "device reports readiness to read but returned no data"
        " (device disconnected or multiple access on port?)"
    )
    assert "multiple access" not in _reason(exc)
    assert "disconnected" in _reason(exc)

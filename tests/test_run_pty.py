"""``fcemu run`` end to end, as a new user would: a real pty, pyserial, the MikroKopter protocol."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
import serial

from firmware import debug
from protocol.framing import FrameDecoder
from protocol.messages import build_frame, parse_frame


class Fc:
    """A running ``fcemu run`` and a pyserial client on its pty."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "emulator", "run", "--pty", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        first = self.proc.stdout.readline()
        assert first.startswith("serial: "), first
        self.path = first.split(": ", 1)[1].strip()
        self.port = serial.Serial(self.path, 57600, timeout=0.05)
        self.dec = FrameDecoder()
        self.msgs: list[tuple[float, object]] = []

    def send(self, cmd: str, **fields: object) -> None:
        self.port.write(build_frame(cmd, fields or None, address=1))

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for f in self.dec.feed(self.port.read(4096)):
                self.msgs.append((time.monotonic(), parse_frame(f)))

    def wait(self, cmd: str, timeout_s: float = 20.0) -> object:
        n0 = len(self.msgs)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.pump(0.02)
            for _, m in self.msgs[n0:]:
                if m.command == cmd:
                    return m
        raise AssertionError(f"no '{cmd}' within {timeout_s} s")

    def finish(self, timeout_s: float = 60.0) -> str:
        """Wait for the process to end (``--seconds``), draining the pty; return stderr."""
        end = time.monotonic() + timeout_s
        while self.proc.poll() is None and time.monotonic() < end:
            try:
                self.pump(0.05)
            except serial.SerialException:  # the emulator closed the pty
                break
        try:
            _, err = self.proc.communicate(timeout=max(1.0, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            self.proc.terminate()
            _, err = self.proc.communicate(timeout=10)
        self.port.close()
        return err

    def count(self, cmd: str) -> int:
        return sum(1 for _, m in self.msgs if m.command == cmd)


def test_version_and_all_32_labels_over_a_real_pty():
    # unpaced, so the emulated-time budget must outlast 33 wall-clock round trips (each at
    # least one 50 ms pyserial read timeout); the emulator is terminated below anyway
    fc = Fc("--speed", "max", "--seconds", "120")
    try:
        fc.send("v")
        v = fc.wait("V")
        assert (v.sw_major, v.sw_minor, v.proto_major) == (0, 1, 11)
        labels = {}
        for i in range(32):
            fc.send("a", index=i)
            a = fc.wait("A")
            labels[a.index] = a.label
        assert [labels[i] for i in range(32)] == list(debug.LABELS)
    finally:
        fc.proc.terminate()
        fc.finish()


#: Emulated seconds of an unpaced run that counts a subscription's frames. The request is
#: written once the pty opens, but unpaced the emulator may have run on by the time the
#: bridge injects it (a loaded host: the run on 18 December saw 1.7 s); the 4 s window
#: must still fit, so the run lasts far longer than 4 s (at 10x, 36 s of margin is 3.6 s
#: of wall time for the write to land).
UNPACED_RUN_S = 40


def test_debug_every_100_ms_lasts_4_s_after_the_last_request():
    # unpaced: 4 s of subscription at 10 frames per emulated second, then silence
    fc = Fc("--speed", "max", "--seconds", str(UNPACED_RUN_S))
    fc.send("d", interval=10)
    err = fc.finish()
    n = fc.count("D")
    assert 38 <= n <= 42, (n, fc.proc.returncode, err)
    assert f"stopped after {UNPACED_RUN_S}.00 s" in err


def test_debug_every_10_ms_is_limited_by_the_line_rate():
    fc = Fc("--speed", "max", "--seconds", str(UNPACED_RUN_S))
    fc.send("d", interval=1)
    fc.finish()
    n = fc.count("D")
    # 4 s at 61.9 frames/s (94-byte frames at 58,140 baud)
    assert 236 <= n <= 252, n


def test_real_time_run_is_paced_to_the_wall_clock_and_stops_cleanly_on_ctrl_c():
    # Paced means never ahead of the wall clock: the emulated seconds the exit line
    # reports are at most the wall seconds the process lived. (Counting frames in a
    # wall-clock window is not that property: an emulator held back by a loaded
    # machine catches up, legitimately, faster than real time.)
    started = time.monotonic()
    fc = Fc("--speed", "1")
    try:
        fc.send("v")
        fc.wait("V", 30.0)  # boot (0.7 s emulated) then the answer
        fc.send("d", interval=10)
        fc.wait("D", 30.0)
        fc.pump(1.5)
        assert fc.count("D") >= 1
    finally:
        fc.proc.send_signal(2)  # SIGINT, as Ctrl-C
        wall_s = time.monotonic() - started
        err = fc.finish(20)
    assert fc.proc.returncode == 0
    assert "fcemu run: interrupted after" in err and "Traceback" not in err
    emulated_s = float(err.split("interrupted after ", 1)[1].split(" s emulated", 1)[0])
    assert 0.7 < emulated_s <= wall_s + 0.2, (emulated_s, wall_s)


def test_link_makes_a_symlink_and_bad_arguments_give_one_line_errors(tmp_path):
    link = tmp_path / "fc"
    fc = Fc("--speed", "max", "--seconds", "1", "--link", str(link))
    try:
        assert fc.path == str(link) and os.readlink(link).startswith("/dev/pts/")
    finally:
        fc.finish()
    assert not link.exists()
    bad = tmp_path / "bad.eep"
    bad.write_bytes(b"\x00" * 10)
    res = subprocess.run(
        [sys.executable, "-m", "emulator", "run", "--pty", "--eeprom", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 1 and "Traceback" not in res.stderr
    assert res.stderr.startswith("fcemu run: error:")
    res = subprocess.run(
        [sys.executable, "-m", "emulator", "run", "--eeprom", str(tmp_path / "no" / "fc.eep")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 1 and "not writable" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.parametrize("arg", ["--speed=-1", "--seconds=abc", "--tcp=nohost"])
def test_invalid_options_are_one_line_errors(arg):
    # one style for every range error, as ``fcemu fly``'s: one line, exit 1 (no usage text)
    res = subprocess.run(
        [sys.executable, "-m", "emulator", "run", arg], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 1 and "Traceback" not in res.stderr
    assert res.stderr.startswith("fcemu run: error:") and len(res.stderr.splitlines()) == 1


def _start(*args: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "emulator", "run", "--pty", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    first = proc.stdout.readline()
    assert first.startswith("serial: "), first
    return proc, first.split(": ", 1)[1].strip()


def _rows(path) -> int:
    return max(0, len(path.read_text().splitlines()) - 1) if path.exists() else 0


def _wait_rows(path, n: int, timeout_s: float) -> int:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if (k := _rows(path)) >= n:
            return k
        time.sleep(0.1)
    raise AssertionError(f"{path}: {_rows(path)} rows, expected {n} within {timeout_s} s")


def test_an_overlapping_restart_keeps_the_link_and_the_logger_logging(tmp_path):
    # emulator 1 on --link L, a logger on L; emulator 2 on the same L takes it over;
    # emulator 1's exit must leave L (now emulator 2's) alone, and the logger follows
    link = tmp_path / "fc"
    csv = tmp_path / "log.csv"
    procs: list[subprocess.Popen] = []
    try:
        emu1, name = _start("--link", str(link), "--seconds", "120")
        procs.append(emu1)
        assert name == str(link)
        pty1 = os.readlink(link)
        log = subprocess.Popen(
            [sys.executable, "-m", "ground_station", "log", str(link), "--out", str(csv)]
            + ["--rate", "10", "--quiet"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        procs.append(log)
        _wait_rows(csv, 5, 60)
        emu2, _ = _start("--link", str(link), "--seconds", "120")
        procs.append(emu2)
        pty2 = os.readlink(link)
        assert pty2 != pty1 and pty2.startswith("/dev/pts/")
        emu1.send_signal(2)
        _, err1 = emu1.communicate(timeout=30)
        assert emu1.returncode == 0 and "Traceback" not in err1
        assert os.readlink(link) == pty2  # emulator 1 did not remove emulator 2's link
        n = _rows(csv)
        _wait_rows(csv, n + 10, 60)  # the logger reconnected to emulator 2 and logs on
        log.send_signal(2)
        _, log_err = log.communicate(timeout=30)
        assert "back after" in log_err, log_err
        emu2.send_signal(2)
        _, err2 = emu2.communicate(timeout=30)
        assert emu2.returncode == 0
        assert f"pointed to {pty1}, a live pty; it now points here" in err2
        assert not os.path.lexists(link)  # emulator 2 removed its own link
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()

"""``fcemu run --tcp`` serves pyserial's socket:// URL; ``--vcd`` writes a trace of the run."""

from __future__ import annotations

import subprocess
import sys
import time

import serial

from protocol.framing import FrameDecoder
from protocol.messages import build_frame, parse_frame


def test_tcp_server_answers_version_and_writes_a_vcd(tmp_path):
    vcd = tmp_path / "run.vcd"
    proc = subprocess.Popen(
        [sys.executable, "-m", "emulator", "run", "--tcp", "127.0.0.1:0", "--speed", "max",
         "--seconds", "1.2", "--vcd", str(vcd)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        first = proc.stdout.readline().strip()
        assert first.startswith("serial: socket://127.0.0.1:")
        port = serial.serial_for_url(first.split(": ", 1)[1], timeout=0.05)
        port.write(build_frame("v", address=1))
        dec = FrameDecoder()
        got = []
        end = time.monotonic() + 20
        while not got and time.monotonic() < end:
            try:
                got = dec.feed(port.read(512))
            except serial.SerialException:
                break
        assert got and parse_frame(got[0]).command == "V"
        port.close()
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0 and "stopped after 1.20 s" in err
    text = vcd.with_name("run.cpu.vcd").read_text()
    assert "$enddefinitions" in text and "$scope module isr" in text
    assert "TIMER2_COMPA" in text and "led_green" in text
    pins = vcd.read_text()
    assert "$timescale 1 us $end" in pins and "TXD0" in pins and "isr" not in pins

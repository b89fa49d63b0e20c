"""`fcemu run --vcd` opens in sigrok: its UART decoder reads TXD0 into the bytes of the
serial capture `fcgs log` made of the same run, and RXD0 into the bytes the log sent.

sigrok-cli comes from Debian (`scripts/setup.sh` installs it); when it is missing the
test installs it with apt-get, and skips only when that is impossible (not root, no
apt-get, no package index reachable).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

from ground_station.capture import Direction, read_capture, timed_chunks
from protocol.framing import FrameDecoder

FCGS = [sys.executable, "-m", "ground_station"]
FCEMU = [sys.executable, "-m", "emulator"]
#: The MikroKopter link's rate on the board: 20 MHz / (8 * (42 + 1)), U2X.
BAUD = 58_140


def _sigrok_cli() -> str:
    found = shutil.which("sigrok-cli")
    if found:
        return found
    if os.geteuid() != 0 or not shutil.which("apt-get"):
        pytest.skip("sigrok-cli is not installed and apt-get cannot install it (not root)")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for cmd in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", "sigrok-cli"]):
        res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
        if res.returncode != 0:
            pytest.skip(f"apt-get could not install sigrok-cli: {res.stderr.strip()[-200:]}")
    found = shutil.which("sigrok-cli")
    if not found:
        pytest.skip("apt-get installed sigrok-cli but it is not on PATH")
    return found


def _sigrok_uart(sigrok: str, vcd: str, pin: str) -> bytes:
    """The bytes sigrok's UART decoder reads from ``pin`` of a VCD file (8N1)."""
    res = subprocess.run(
        [sigrok, "-I", "vcd", "-i", vcd, "-P", f"uart:rx={pin}:baudrate={BAUD}:format=hex",
         "-A", "uart=rx-data"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "Skipping" not in res.stderr, res.stderr  # nothing in the file it cannot read
    return bytes(int(line.split(":", 1)[1], 16) for line in res.stdout.splitlines())


def test_sigrok_decodes_txd0_of_the_trace_into_the_serial_capture(tmp_path):
    sigrok = _sigrok_cli()
    trace, cap = tmp_path / "fc.vcd", tmp_path / "log.hxcap"
    fc = subprocess.Popen(
        [*FCEMU, "run", "--pty", "--seconds", "3", "--vcd", str(trace)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        line = fc.stdout.readline()
        assert line.startswith("serial: "), line
        log = subprocess.run(
            [*FCGS, "log", line.split(" ", 1)[1].strip(), "--rate", "20", "--seconds", "1",
             "--capture", str(cap), "--out", str(tmp_path / "log.csv"), "--quiet"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        _out, err = fc.communicate(timeout=60)  # the run ends and closes its trace
    finally:
        if fc.poll() is None:
            fc.kill()
            fc.communicate()
    assert log.returncode == 0, log.stderr
    assert fc.returncode == 0, err
    contents = read_capture(cap)
    received = b"".join(d for _t, d in timed_chunks(contents, Direction.RX))
    sent = b"".join(d for _t, d in timed_chunks(contents, Direction.TX))

    txd0 = _sigrok_uart(sigrok, str(trace), "TXD0")
    frames = FrameDecoder().feed(received)
    assert len(frames) > 32  # the labels and DebugOut frames
    # Everything the log received, in order; after it only what the board sent once the
    # log had closed the port (the answer to its last request, at most a frame or two).
    assert txd0[: len(received)] == received
    assert len(FrameDecoder().feed(txd0)) - len(frames) <= 2
    assert _sigrok_uart(sigrok, str(trace), "RXD0") == sent

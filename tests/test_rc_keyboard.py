"""`fcgs rc --keyboard` under tmux: keys in, the screen read back, and the emulator's
stick channels (its debug stream) follow; the transmitter switched off is a lost link.

Needs tmux (`scripts/setup.sh` installs it); skipped with that reason without it. The
tmux server runs on its own socket and is killed at the end.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable

import pytest

from ground_station.link import Link
from protocol.messages import unpack_debug_out

pytestmark = pytest.mark.skipif(
    shutil.which("tmux") is None, reason="tmux is not installed (scripts/setup.sh installs it)"
)

FCEMU = [sys.executable, "-m", "emulator"]
SOCKET = f"hexamac-rc-test-{os.getpid()}"
#: DebugOut: status bytes 0 (mode) and 1 (flags), then the 32 channels.
FLAG_RC_LOST = 0x04
STICK_ROLL, STICK_PITCH, STICK_YAW, THROTTLE = 14, 15, 16, 17


def _tmux(*args: str) -> str:
    res = subprocess.run(["tmux", "-L", SOCKET, *args], capture_output=True, text=True,
                         timeout=30, check=True)  # fmt: skip
    return res.stdout


def _session_alive() -> bool:
    has = ["tmux", "-L", SOCKET, "has-session", "-t", "ui"]
    return subprocess.run(has, capture_output=True, timeout=30).returncode == 0


def _screen() -> str:
    return _tmux("capture-pane", "-p", "-t", "ui")


def _wait_for(what: str, ok: Callable[[], object], timeout_s: float = 15) -> object:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        got = ok()
        if got:
            return got
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def _debug(link: Link) -> tuple[int, ...] | None:
    """The newest DebugOut (status + 32 values) received so far, if any."""
    last = None
    for rec in link.poll():
        if rec.frame.command == "D":
            last = unpack_debug_out(rec.frame.payload)
    return last


def test_keys_move_the_sticks_on_screen_and_in_the_emulator(tmp_path):
    fc = subprocess.Popen([*FCEMU, "run", "--pty", "--rc", "pty", "--seconds", "60"],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        serial_path = fc.stdout.readline().split()[1]
        rc_path = fc.stdout.readline().split()[1]
        env = f"PYTHONPATH={os.environ.get('PYTHONPATH', '')}"
        _tmux("new-session", "-d", "-s", "ui", "-x", "110", "-y", "20",
              f"env {env} {sys.executable} -m ground_station rc {rc_path} --keyboard")  # fmt: skip
        _wait_for("the UI", lambda: "transmitter on" in _screen())
        _tmux("send-keys", "-t", "ui", *["w"] * 4, "Up", "Up", "Right", "d")

        def all_keys_shown() -> bool:
            lines = {ln.split()[0]: ln for ln in _screen().splitlines() if ln.strip()}
            return (
                lines["throttle"].rstrip().endswith("20 %   w/s")
                and "+20 %" in lines["pitch"]
                and "+10 %" in lines["roll"]
                and "+10 %" in lines["yaw"]
            )

        _wait_for("the keys on screen", all_keys_shown)

        with Link(serial_path, reconnect=False, status=lambda s: None) as link:
            link.subscribe_debug(5)
            # the firmware's stick channels: 10 stick units per percent, throttle 0..1000
            d = _wait_for(
                "the sticks in the debug stream",
                lambda: (x := _debug(link)) and x[2 + THROTTLE] == 200 and x,
                timeout_s=30,
            )
            assert d[2 + STICK_PITCH] == 200 and d[2 + STICK_ROLL] == 100
            assert d[2 + STICK_YAW] == 100 and not d[1] & FLAG_RC_LOST
            # transmitter off: the screen says so and the firmware loses the R/C link
            _tmux("send-keys", "-t", "ui", "x")
            _wait_for("OFF on screen", lambda: "OFF (link lost)" in _screen())
            _wait_for("the lost link", lambda: (x := _debug(link)) and x[1] & FLAG_RC_LOST)
            _tmux("send-keys", "-t", "ui", "x", "c")
            _wait_for(
                "the link back, sticks centred",
                lambda: (x := _debug(link)) and not x[1] & FLAG_RC_LOST and x[2 + STICK_PITCH] == 0,
            )
        _tmux("send-keys", "-t", "ui", "q")
        _wait_for("the UI to quit on q", lambda: not _session_alive())
    finally:
        subprocess.run(["tmux", "-L", SOCKET, "kill-server"], capture_output=True, timeout=30)
        fc.terminate()
        fc.communicate(timeout=30)

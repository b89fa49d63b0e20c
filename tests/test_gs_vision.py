"""``fcgs vision`` as its own process: camera port in, 'b' out, on a pty to ``fcemu run``."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest


def _fcemu_run(*extra: str) -> tuple[subprocess.Popen, str, str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "emulator", "run", "--pty", "--camera-port", "0", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    serial_line = proc.stdout.readline().strip()
    camera_line = proc.stdout.readline().strip()
    assert serial_line.startswith("serial: ") and camera_line.startswith("camera: ")
    return proc, serial_line.split(": ", 1)[1], camera_line.split(": ", 1)[1]


@pytest.mark.slow
def test_vision_process_talks_to_the_emulator_over_a_pty():
    emu, pty, cam = _fcemu_run("--seconds", "12", "--camera-rate", "60")
    try:
        r = subprocess.run(
            [sys.executable, "-m", "ground_station", "vision", pty, "--camera", cam,
             "--seconds", "4", "--seed", "1"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    finally:
        emu.terminate()
        _, emu_err = emu.communicate(timeout=30)
    assert r.returncode == 0, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    m = re.search(
        r"(\d+) frames tracked, (\d+) lost, \d+ poor, (\d+) estimates sent, (\d+) IMU samples, "
        r"(\d+) status answers",
        last,
    )
    assert m, last
    frames, lost, sent, imu, status = map(int, m.groups())
    assert 200 <= frames <= 260  # 4 s at 60 Hz
    assert sent >= frames - lost - 5
    assert imu >= 150  # 'i' at 64 Hz answered over the pty
    assert status >= sent - 10  # every 'b' answered with 'E'
    assert "camera:" in emu_err and "0 dropped (client too slow)" in emu_err


@pytest.mark.parametrize(
    "args, message",
    [
        (["--camera", "127.0.0.1:1"], "cannot connect to the camera"),
        (["--camera", "nonsense"], "--camera expects HOST:PORT"),
        (["--camera", "127.0.0.1:9", "--rate", "50"], "--rate must be 30, 60 or 120"),
        (["--camera", "127.0.0.1:9", "--latency", "-5"], "--latency must be in"),
    ],
)
def test_bad_options_and_a_dead_camera_are_one_line_errors(args, message):
    r = subprocess.run(
        [sys.executable, "-m", "ground_station", "vision", "/dev/null", *args],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert r.returncode == 1
    assert len(r.stderr.strip().splitlines()) == 1 and message in r.stderr, r.stderr

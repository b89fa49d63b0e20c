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
    # every 'b' answered with 'E', but those of the FlightCtrl's first 0.7 s (it boots as
    # the port opens) and of the last moments before the vision process stops
    assert sent - 60 <= status <= sent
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


@pytest.mark.slow
def test_fcemu_fly_hovers_on_a_separate_fcgs_vision_process(tmp_path):
    """Two processes on a pty, as a new user would run them: the scripted hover flown with
    its estimates from ``fcgs vision`` (position hold engaged by the pilot's switch)."""
    import numpy as np

    out = tmp_path / "run"
    emu = subprocess.Popen(
        [sys.executable, "-m", "emulator", "fly", "--scenario", "hover", "--seconds", "4",
         "--pty", "--camera-port", "0", "--vision", "external", "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        pty = emu.stdout.readline().strip().split(": ", 1)[1]
        cam = emu.stdout.readline().strip().split(": ", 1)[1]
        vis = subprocess.Popen(
            [sys.executable, "-m", "ground_station", "vision", pty, "--camera", cam],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        emu_out, emu_err = emu.communicate(timeout=180)
        _, vis_err = vis.communicate(timeout=30)
    finally:
        for p in (emu,):
            if p.poll() is None:
                p.kill()
    assert emu.returncode == 0, emu_err
    assert "camera stream ended" in vis_err, vis_err
    traj = np.load(out / "trajectory.npz")
    t, pos = traj["t_s"], traj["pos_ned_m"]
    from emulator.testbed.flight.scenarios import get

    t0 = get("hover").trial_start_s  # --seconds 4 counts from it
    trial = t >= t0
    horiz = pos[trial][:, :2]
    assert -pos[trial][:, 2].min() > 0.5  # airborne
    assert np.abs(horiz - horiz.mean(axis=0)).max() < 0.15  # position held
    law = np.load(out / "law_trace.npz")
    valid = law["LawInputs.pos_valid"][law["cycle"] / 20e6 > t0]
    assert valid.mean() > 0.95  # the estimates came from the separate process

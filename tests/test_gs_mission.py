"""``fcgs mission`` as its own process on a pty to ``fcemu fly``, as a new user runs it.

The emulator flies only the pilot's part of the ``circuit`` scenario (boot, arming,
throttle closed; ``--vision external``); the separate ``fcgs mission`` process, with a
one-site mission file, is the vision computer and the mission runner: it takes off,
flies to the site and lands through the serial link. About 22 s of wall time (paced to real time).
"""

from __future__ import annotations

import math
import re
import subprocess
import sys

import numpy as np
import pytest

MISSION = """\
name = "hop"
height_m = 1.0
settle_s = 1.0

[[sites]]
name = "A"
north_m = 1.0
east_m = 0.5
"""


@pytest.mark.slow
def test_fcgs_mission_flies_and_lands_a_separate_emulator_over_a_pty(tmp_path):
    mission = tmp_path / "hop.toml"
    mission.write_text(MISSION)
    out = tmp_path / "run"
    emu = subprocess.Popen(
        [sys.executable, "-m", "emulator", "fly", "--scenario", "circuit", "--seconds", "14",
         "--pty", "--camera-port", "0", "--vision", "external", "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        pty = emu.stdout.readline().strip().split(": ", 1)[1]
        cam = emu.stdout.readline().strip().split(": ", 1)[1]
        gs = subprocess.Popen(
            [sys.executable, "-m", "ground_station", "mission", pty, str(mission), "--camera", cam],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        gs_out, gs_err = gs.communicate(timeout=180)
        _, emu_err = emu.communicate(timeout=180)
    finally:
        for p in (emu,):
            if p.poll() is None:
                p.kill()
    assert gs.returncode == 0, gs_err
    assert "Traceback" not in gs_err + emu_err
    m = re.search(r"landing 1 at A: touchdown at ([\d.]+) s, estimated ([\d.]+) cm", gs_out)
    assert m, gs_out
    assert float(m.group(2)) < 20.0
    traj = np.load(out / "trajectory.npz")
    t, pos = traj["t_s"], traj["pos_ned_m"]
    assert -pos[:, 2].min() > 1.0  # it flew (cg above 1 m)
    k = int(np.searchsorted(t, float(m.group(1))))
    assert math.hypot(pos[k, 0] - 1.0, pos[k, 1] - 0.5) < 0.20  # truth at the touchdown
    assert -pos[-1, 2] < 0.25  # on the ground at the end

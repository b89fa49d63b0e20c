"""`fcemu fly` end to end: bad input is one clear line, a short real flight writes every record."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from emulator.testbed.cli import main as fcemu_main
from emulator.testbed.flight.recording import read_raw_capture

pytest.importorskip("emulator.testbed.flight.backend")


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--scenario", "nope"], "unknown scenario 'nope'; known: hover"),
        (["--scenario", "hover", "--seconds", "0"], "--seconds must be a positive number"),
        (["--scenario", "hover", "--seconds", "nan"], "--seconds must be a positive number"),
        (["--scenario", "hover", "--seed", "-1"], "--seed must be in"),
    ],
)
def test_bad_arguments_are_one_line_errors_with_status_1(argv, message, capsys):
    assert fcemu_main(["fly", *argv]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert "Traceback" not in err[0]


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert fcemu_main(["fly", "--scenario", "hover", "--seconds", "1", "--out", str(f)]) == 1
    assert "not a directory" in capsys.readouterr().err


def test_short_flight_writes_summary_capture_trajectory_and_law_trace(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["fly", "--scenario", "hover", "--seconds", "2", "--out", str(out), "--quiet"]
    assert fcemu_main(argv) == 0
    text = capsys.readouterr().out
    assert "scenario hover" in text and "real time" in text
    s = json.loads((out / "summary.json").read_text())
    for key in (
        "sim_seconds", "wall_seconds", "rtf", "max_tilt_deg", "max_position_error_m",
        "crashed", "overruns", "main_loop_max_cycles", "handler_load",
    ):  # fmt: skip
        assert key in s
    assert s["sim_seconds"] == 2.0
    cap = read_raw_capture(out / "serial_tx.hxraw")
    assert len(cap.data) == s["serial_tx_bytes"] > 0
    with np.load(out / "trajectory.npz") as z:
        assert z["pos_ned_m"].shape == (len(z["t_s"]), 3)
    with np.load(out / "law_trace.npz") as z:
        assert len(z["cycle"]) == s["law_steps"]


def test_pty_mode_prints_the_serial_path_first(tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "emulator", "fly", "--scenario", "hover", "--seconds", "0.5",
         "--pty", "--speed", "100", "--quiet", "--out", str(tmp_path / "p")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    first = res.stdout.splitlines()[0]
    assert first.startswith("serial: /dev/")

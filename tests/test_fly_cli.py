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
        (["--scenario", "hover", "--seed", str(2**40)], "--seed must be in 0..4294967295"),
        (["--scenario", "hover", "--seconds", "inf"], "--seconds must be a positive number"),
        (["--scenario", "hover", "--seconds", "-inf"], "--seconds must be a positive number"),
        (["--scenario", "hover", "--seconds", "abc"], "--seconds expects a number"),
        (["--scenario", "hover", "--speed", "1e-300"], "--speed must be a finite number"),
        (["--scenario", "hover", "--speed", "0"], "--speed must be a finite number"),
        (["--scenario", "hover", "--out", "/proc/x"], "--out /proc/x: cannot create"),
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
    # --seconds counts the trial: boot, take-off and settle come first and are stated
    assert s["sim_seconds"] == s["boot_s"] + 2.0 and s["trial_seconds"] == 2.0
    assert f"({s['boot_s']:.1f} s boot, take-off and settle + 2.0 s trial)" in text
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


def test_out_is_checked_before_the_flight(capsys):
    # refused at once: nothing is flown for results that could not be written
    import time

    t0 = time.monotonic()
    assert fcemu_main(["fly", "--scenario", "hover", "--out", "/proc/x", "--quiet"]) == 1
    assert time.monotonic() - t0 < 5
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err


def test_a_full_disk_while_writing_is_one_line_and_leaves_whole_files_only(
    tmp_path, monkeypatch, capsys
):
    import errno

    def full(fh, **arrays):  # numpy's, so that it applies to the compiled build too
        fh.write(b"PK\x03\x04 half a zip")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", full)
    out = tmp_path / "run"
    argv = ["fly", "--scenario", "hover", "--seconds", "2", "--out", str(out), "--quiet"]
    assert fcemu_main(argv) == 1
    text = capsys.readouterr().err
    err = [ln for ln in text.splitlines() if ln.startswith("fcemu fly: error:")]
    assert len(err) == 1 and "No space left on device" in err[0] and "Traceback" not in text
    # the capture was complete before the failure and is valid; no temporary is left
    assert sorted(p.name for p in out.iterdir()) == ["serial_tx.hxraw"]
    assert len(read_raw_capture(out / "serial_tx.hxraw").data) > 0


def test_a_trial_too_short_for_its_event_says_so(tmp_path, capsys):
    out = tmp_path / "short"
    argv = ["fly", "--scenario", "fail-prop1", "--seconds", "0.5", "--out", str(out), "--quiet"]
    assert fcemu_main(argv) == 0
    text, err = capsys.readouterr()
    assert "ends the trial before 1 of its events (t=1s propeller 1 at 0%)" in err
    assert "WARNING: 1 event(s) after the end of the run were not flown" in text
    s = json.loads((out / "summary.json").read_text())
    assert s["trial_reached"] is True and s["events"] == [] and not s["crashed"]
    assert s["events_not_reached"] == ["t=1s propeller 1 at 0%"]
    assert set(s["serial"]) == {
        "link_dropped", "tx_unread", "rx_overruns", "answers_dropped", "serial_errors",
    }  # fmt: skip

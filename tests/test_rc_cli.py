"""`fcgs rc`: stick scripts (TOML, CSV, refused with one line when bad) and a manual
flight of `fcemu run --rc pty` from a stick script, watched through the debug stream."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest

from ground_station.sticks import ScriptError, Sticks, load_script

FCGS = [sys.executable, "-m", "ground_station"]
FCEMU = [sys.executable, "-m", "emulator"]

HOP_TOML = """\
# arm, climb in altitude hold, hover, sink, land, disarm (t in s, sticks in %)
[[point]]
t = 0.0
throttle = 0
[[point]]
t = 1.5          # the firmware has booted (0.72 s): start motors, yaw full left
yaw = -100
[[point]]
t = 4.0          # held 2.5 s (the firmware needs 1 s; margin for a slow emulator)
yaw = 0
[[point]]
t = 5.0          # spun up: climb in altitude hold
throttle = 70
alt_hold = true
[[point]]
t = 8.0          # mid throttle: hold the altitude
throttle = 50
[[point]]
t = 10.0         # below the dead band: sink
throttle = 30
[[point]]
t = 16.0         # on the ground: throttle bottom
throttle = 0
[[point]]
t = 17.0         # stop motors, yaw full right
yaw = 100
[[point]]
t = 19.5
yaw = 0
[[point]]
t = 20.0
"""


def test_toml_and_csv_scripts_give_the_same_sticks(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text("ramp = true\n[[point]]\nt = 0\nthrottle = 10\n[[point]]\nt = 2\n"
                    "throttle = 30\nroll = -40\nalt_hold = true\n")  # fmt: skip
    table = tmp_path / "s.csv"
    table.write_text("t,throttle,roll,alt_hold\n0,10,,\n2,30,-40,true\n")
    a, b = load_script(toml), load_script(table, ramp=True)
    for t in (0.0, 0.5, 1.0, 2.0, 3.0):
        assert a.at(t) == b.at(t)
    assert a.at(1.0) == Sticks(throttle=20.0, roll=-20.0, alt_hold=False)
    assert a.at(2.5) == Sticks(throttle=30.0, roll=-40.0, alt_hold=True)
    assert load_script(toml, ramp=False).at(1.0).throttle == 10.0  # steps


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("a.toml", "[[point]]\nt = 0\nthrottle = 120\n", "point 1: throttle 120 outside 0..100"),
        ("a.toml", "[[point]]\nt = 1\n[[point]]\nt = 0.5\n", "point 2: t 0.5 is before"),
        ("a.toml", "[[point]]\nt = 0\nflaps = 3\n", "point 1: unknown field 'flaps'"),
        ("a.toml", "[[point]]\nthrottle = 3\n", "point 1: no time t"),
        ("a.toml", "[[point]\nt = 0\n", "not valid TOML"),
        ("a.toml", "", "no points"),
        ("a.csv", "t,yaw\n0,-100\n1,abc\n", "a.csv:3: yaw 'abc' is not a number"),
        ("a.csv", "t,yaw\n0,-100,3\n", "a.csv:2: 3 cells, the header has 2"),
        ("a.csv", "time,yaw\n0,1\n", "a.csv:1: the header must name a column t"),
        ("a.csv", "t,alt_hold\n0,2\n", "alt_hold must be true/false"),
        ("a.txt", "t\n0\n", "a stick script is .toml or .csv"),
    ],
)
def test_a_bad_script_is_one_line_naming_the_place(tmp_path, name, text, message):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ScriptError) as err:
        load_script(path)
    assert message in str(err.value) and "\n" not in str(err.value)
    res = subprocess.run(
        [*FCGS, "rc", "/dev/null", "--script", str(path)], capture_output=True, text=True,
        timeout=30,
    )  # fmt: skip
    assert res.returncode == 1
    assert res.stderr.startswith("fcgs rc: error: ") and res.stderr.count("\n") == 1, res.stderr
    assert message in res.stderr


def test_fcgs_rc_says_so_when_the_port_cannot_be_opened(tmp_path):
    script = tmp_path / "s.csv"
    script.write_text("t\n0\n")
    res = subprocess.run(
        [*FCGS, "rc", str(tmp_path / "nope"), "--script", str(script)],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert res.returncode == 1 and res.stderr.startswith("fcgs rc: error: cannot open ")


def _start(cmd: list[str]) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_a_stick_script_arms_takes_off_hovers_and_lands_fcemu_run(tmp_path):
    script = tmp_path / "hop.toml"
    script.write_text(HOP_TOML)
    out = tmp_path / "log.csv"
    fc = _start([*FCEMU, "run", "--pty", "--rc", "pty", "--seconds", "40"])
    log = rc = None
    try:
        serial_line, rc_line = fc.stdout.readline(), fc.stdout.readline()
        assert serial_line.startswith("serial: ") and rc_line.startswith("rc: "), rc_line
        log = _start([*FCGS, "log", serial_line.split()[1], "--rate", "10", "--seconds", "26",
                      "--out", str(out), "--quiet"])  # fmt: skip
        rc = subprocess.run(
            [*FCGS, "rc", rc_line.split()[1], "--script", str(script), "--quiet"],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        _o, log_err = log.communicate(timeout=120)
    finally:
        for p in (log, fc):
            if p is not None and p.poll() is None:
                p.terminate()
                p.communicate(timeout=30)
    assert rc.returncode == 0, rc.stderr
    assert log.returncode == 0, log_err
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    alt = [int(r["Altitude mm"]) for r in rows]
    motors = [max(int(r[f"Motor{i}"]) for i in range(1, 7)) for r in rows]
    yaw = [int(r["StickYaw"]) for r in rows]
    throttle = [int(r["Throttle"]) for r in rows]
    # the sticks arrived: both stick commands and the climb throttle
    assert -1000 in yaw and 1000 in yaw and 700 in throttle
    first_spin = next(i for i, m in enumerate(motors) if m > 0)
    assert all(m == 0 for m in motors[:first_spin])  # disarmed until the start command
    ground = alt[first_spin]
    top = max(alt)
    assert top - ground >= 300, f"climbed only {top - ground} mm"  # took off
    assert motors[-1] == 0  # stopped by the stop command, on the ground
    assert abs(alt[-1] - ground) <= 250, f"landed {alt[-1] - ground} mm off the ground level"
    print(f"\nhop: ground {ground} mm, top {top} mm, end {alt[-1]} mm, {len(rows)} rows")

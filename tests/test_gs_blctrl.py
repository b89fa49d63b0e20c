"""``fcgs blctrl`` against a real ``fcemu run --pty``: the BL-Ctrls' parameters are read back
over TWI ('u' -> 'W'), written and read back ('w' -> 'W'), and bad input is a one-line
error before the port is opened (thesis 5.2.3: "get and set each of the motor controller
parameters")."""

from __future__ import annotations

import subprocess
import sys

import pytest

from ground_station.cli import main as fcgs_main

TIMEOUT = "3"
"""Seconds per request: generous, the emulator may run below real time on a loaded host."""


@pytest.fixture(scope="module")
def port():
    proc = subprocess.Popen(
        [sys.executable, "-m", "emulator", "run", "--pty", "--seconds", "600"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
    )
    first = proc.stdout.readline()
    assert first.startswith("serial: "), (first, proc.poll())
    yield first.split(": ", 1)[1].strip()
    proc.terminate()
    proc.communicate(timeout=60)


def blctrl(capsys, *argv: str) -> tuple[int, str]:
    status = fcgs_main(["blctrl", *argv])
    out, err = capsys.readouterr()
    return status, out + err


def test_get_reads_every_controller_back(port, capsys):
    status, out = blctrl(capsys, port, "--timeout", TIMEOUT, "get")
    assert status == 0, out
    lines = out.splitlines()
    assert [line.split(":")[0] for line in lines] == [f"motor {n}" for n in range(1, 7)]
    # a BL-Ctrl out of the box: no limits programmed, full setpoint range
    assert all("max_setpoint 255" in line for line in lines)


def test_set_writes_and_the_answer_is_what_the_controller_holds_afterwards(port, capsys):
    status, out = blctrl(
        capsys, port, "--timeout", TIMEOUT, "set", "3", "max_setpoint=200", "current_limit_a=30"
    )
    assert status == 0, out
    assert "max_setpoint 255 -> 200" in out and "current_limit_a 0 -> 30" in out
    assert "written and read back: motor 3: current_limit_a 30 A" in out
    status, out = blctrl(capsys, port, "--timeout", TIMEOUT, "get", "3")
    assert status == 0 and out.strip() == (
        "motor 3: current_limit_a 30 A, temperature_limit_c 0 C, max_setpoint 200, bitconfig 0"
    )
    status, out = blctrl(capsys, port, "--timeout", TIMEOUT, "get", "4")
    assert "max_setpoint 255" in out  # only motor 3 changed


@pytest.mark.parametrize(
    "argv,text",
    [
        (["get", "7"], "motor 7 is not one of 1..6"),
        (["set", "1", "max=3"], "expected NAME=VALUE with NAME one of current_limit_a"),
        (["set", "1", "max_setpoint=256"], "256 is outside 0..255"),
        (["set", "1", "max_setpoint=x"], "'x' is not a decimal integer"),
    ],
)
def test_bad_input_is_one_line_before_the_port_is_opened(capsys, argv, text):
    status, out = blctrl(capsys, "/nonexistent/port", *argv)
    assert status != 0 and text in out and len(out.strip().splitlines()) == 1

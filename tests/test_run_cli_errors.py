"""``fcemu run``: every bad command line and every failure during a run is one clear line.

Each case runs the real program (``python -m emulator run ...``) and asserts a non-zero
exit, a one-line error on stderr and no traceback; failures during a run (an EEPROM
image that cannot be written, a VCD on a full disk) leave no temporary file behind.
"""

from __future__ import annotations

import errno
import subprocess
import sys
from pathlib import Path

import pytest

from emulator.testbed.cli import main as fcemu_main


def _run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "emulator", "run", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


def _errors(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("fcemu run: error:")]


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--seconds", "inf"], "--seconds must be a positive number"),
        (["--seconds", "-inf"], "--seconds must be a positive number"),
        (["--seconds=-1"], "--seconds must be a positive number"),
        (["--seconds", "nan"], "--seconds must be a positive number"),
        (["--seconds", "abc"], "--seconds expects a number"),
        (["--speed", "1e-300"], "--speed must be a finite number >= 0.001"),
        (["--speed", "0"], "('max' runs unpaced)"),
        (["--speed", "inf"], "--speed must be a finite number"),
        (["--seed", str(2**40)], "--seed must be in 0..4294967295"),
        (["--seed", "-1"], "--seed must be in"),
        (["--tcp", "nohost"], "--tcp expects HOST:PORT"),
        (["--tcp", "127.0.0.1:1", "--link", "/tmp/x"], "--link only applies to --pty"),
        (["--tcp", "127.0.0.1:1", "--pty"], "--pty and --tcp exclude each other"),
        (["--vcd", "/dev/full"], "--vcd /dev/full: not a regular file"),
        (["--vcd", "/proc/x/t.vcd"], "is missing or not writable"),
        (["--eeprom", "/proc/x/fc.eep"], "is missing or not writable"),
        (["--eeprom", "/dev/full"], "not a regular file"),
        (["--rc", "udp:5"], "--rc expects 'pty' or 'tcp:PORT'"),
        (["--rc", "tcp:99999"], "--rc expects 'pty' or 'tcp:PORT'"),
    ],
)
def test_range_errors_are_one_line_and_status_1(argv, message):
    res = _run(*argv) if "--tcp" in argv else _run("--pty", *argv)
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr and "usage:" not in res.stderr
    assert res.stderr.splitlines() == _errors(res.stderr) and len(_errors(res.stderr)) == 1
    assert message in res.stderr
    assert res.stdout == ""  # refused before the port was offered


def test_an_eeprom_write_failing_during_the_run_is_one_line_and_leaves_no_tmp(tmp_path):
    image = tmp_path / "fc.eep"
    (tmp_path / "fc.eep.tmp").mkdir()  # the atomic write's temporary cannot be created
    res = _run("--eeprom", str(image), "--seconds", "5", "--speed", "max")
    assert res.returncode == 1 and "Traceback" not in res.stderr
    errs = _errors(res.stderr)
    assert len(errs) == 1 and "cannot write EEPROM image" in errs[0], res.stderr
    assert "fcemu run: failed after" in res.stderr  # the exit line still reports the counts
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fc.eep.tmp"]


def test_a_failed_eeprom_write_removes_its_temporary(tmp_path, monkeypatch):
    from emulator.chip.eeprom import EepromImageError
    from emulator.chip.mcu import Mcu

    m = Mcu(eeprom_path=tmp_path / "fc.eep")
    real = Path.write_bytes

    def full(self: Path, data: bytes) -> int:
        real(self, data[:100])  # part of it reached the disk
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_bytes", full)
    with pytest.raises(EepromImageError, match="No space left"):
        m.eeprom.persist()
    assert list(tmp_path.iterdir()) == []


def test_a_vcd_on_a_full_disk_stops_the_run_with_one_line(tmp_path, monkeypatch, capsys):
    import emulator.host.vcd as vcd

    def full(*_a: object, **kw: object) -> object:
        return open("/dev/full", "w", **kw)  # noqa: SIM115 (the tracer closes it)

    monkeypatch.setattr(vcd, "open", full, raising=False)
    argv = ["run", "--vcd", str(tmp_path / "t.vcd"), "--seconds", "0.5", "--speed", "max"]
    assert fcemu_main(argv) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    errs = [ln for ln in err.splitlines() if ln.startswith("fcemu run: error:")]
    assert len(errs) == 1 and "No space left on device" in errs[0], err


@pytest.mark.parametrize("damage", ["random", "one flipped byte"])
def test_a_corrupt_eeprom_image_is_reported_on_stderr_without_log(tmp_path, damage):
    image = tmp_path / "fc.eep"
    res = _run("--eeprom", str(image), "--seconds", "3", "--speed", "max")
    assert res.returncode == 0 and "warning" not in res.stderr  # a new image: no warning
    res = _run("--eeprom", str(image), "--seconds", "1", "--speed", "max")
    assert "warning" not in res.stderr  # the written-back defaults are valid
    data = bytearray(image.read_bytes())
    if damage == "random":
        import random

        data = bytearray(random.Random(1).randbytes(len(data)))
    else:
        data[next(i for i, b in enumerate(data) if b != 0xFF)] ^= 0x01
    image.write_bytes(bytes(data))
    res = _run("--eeprom", str(image), "--seconds", "1", "--speed", "max")
    assert res.returncode == 0 and "Traceback" not in res.stderr
    warn = [ln for ln in res.stderr.splitlines() if ln.startswith("fcemu run: warning:")]
    assert len(warn) == 1 and "factory defaults loaded" in warn[0], res.stderr

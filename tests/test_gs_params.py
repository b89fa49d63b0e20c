"""``fcgs params`` against a real ``fcemu run --pty`` (the MK 'q'/'s' settings commands), and
its settings files: accepted writes are read back, persist in the EEPROM file and survive a
restart; refused ones name the field and the firmware's reason and change nothing; bad
names and files are one-line errors before the port is opened."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from firmware import eeprom as fw_eeprom
from ground_station.cli import main as fcgs_main
from protocol.messages import SETTINGS_DEFAULTS
from protocol.settings_file import (
    FIELD_MEANINGS,
    FIELDS,
    SettingsFileError,
    format_settings_file,
    read_settings_file,
)

#: Seconds per request: generous, the emulator may run below real time on a loaded host.
TIMEOUT = "3"


class Emulator:
    """A ``fcemu run --pty`` subprocess (real time) and the pty path of its serial line."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "emulator", "run", "--pty", "--seconds", "900", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            text=True,
        )
        first = self.proc.stdout.readline()
        assert first.startswith("serial: "), (first, self.proc.poll())
        self.port = first.split(": ", 1)[1].strip()

    def stop(self) -> str:
        """SIGTERM, wait (the EEPROM file is written byte by byte as the chip writes)."""
        self.proc.terminate()
        _, err = self.proc.communicate(timeout=60)
        return err


def params(capsys, port: str, *argv: str) -> tuple[int, str, str]:
    """``fcgs params PORT ARGV...`` in process: (status, stdout, stderr)."""
    status = fcgs_main(["params", port, "--timeout", TIMEOUT, *argv])
    out, err = capsys.readouterr()
    return status, out, err


def get_all(capsys, port: str) -> dict[str, int]:
    status, out, err = params(capsys, port, "get")
    assert status == 0, err
    values = {}
    for line in out.splitlines():
        name, _, rest = line.partition(" = ")
        values[name] = int(rest.split()[0])
    assert list(values) == list(FIELDS)
    return values


def image_settings(path: Path) -> dict[str, int]:
    """The settings block in an EEPROM image file (magic and CRC checked)."""
    raw = path.read_bytes()[: fw_eeprom.IMAGE_SIZE]
    assert raw[0] == fw_eeprom.EEPROM_MAGIC
    assert fw_eeprom.crc16(raw[:-2]) == (raw[-2] << 8) | raw[-1]
    return fw_eeprom.parse_block(raw[1:-2])


def hardware_error_byte1(capsys, port: str) -> int:
    assert fcgs_main(["version", port, "--timeout", TIMEOUT]) == 0
    out = capsys.readouterr().out
    return int(out.split("hardware errors ")[1].split()[1], 16)


@pytest.fixture(scope="module")
def booted(tmp_path_factory):
    """One emulator booted from ``fcemu run --params`` (failsafe_timeout_ms 700) on an
    EEPROM file, shared by the tests that leave its settings as they found them."""
    d = tmp_path_factory.mktemp("params")
    (d / "boot.toml").write_text("failsafe_timeout_ms = 700\n")
    fc = Emulator("--eeprom", str(d / "fc.eep"), "--params", str(d / "boot.toml"))
    yield fc, d
    fc.stop()


def test_fcemu_run_params_boots_from_the_file_and_programs_the_eeprom_file(booted, capsys):
    fc, d = booted
    values = get_all(capsys, fc.port)
    expected = dict(SETTINGS_DEFAULTS, failsafe_timeout_ms=700)
    assert values == expected
    assert image_settings(d / "fc.eep") == expected
    # a valid image: the firmware did not fall back to the factory defaults (bit 0)
    assert hardware_error_byte1(capsys, fc.port) & 1 == 0


@pytest.mark.parametrize(
    "assignments,line",
    [
        # the FlightCtrl's answers ('S' refused: field and reason)
        (["motor_max_setpoint=99"], "refused: motor_max_setpoint: out of range 100..255"),
        (["ada_abandon_q14=0"], "refused: ada_abandon_q14: abandon not above min"),
        (["failsafe_throttle=450", "ch_roll=1"], "refused: ch_roll: channel used twice"),
        (["motor_idle_setpoint=60", "motor_max_setpoint=100"], None),  # accepted: reverted below
        # cannot travel (the field is a byte): refused here, with the FlightCtrl's text
        (
            ["motor_max_setpoint=300"],
            "refused: motor_max_setpoint: out of range 100..255 (not sent: 300 does not fit"
            " the field, u8)",
        ),
    ],
)
def test_a_refused_write_names_field_and_reason_and_changes_nothing(
    booted, capsys, assignments, line
):
    fc, d = booted
    before = get_all(capsys, fc.port)
    image_before = (d / "fc.eep").read_bytes()
    status, out, err = params(capsys, fc.port, "set", *assignments)
    if line is None:  # the cross-check's other side: a legal pair is accepted ...
        assert status == 0 and out.splitlines()[-1] == "accepted", (out, err)
        status, out, err = params(capsys, fc.port, "set", "motor_idle_setpoint=12",
                                  "motor_max_setpoint=250")  # fmt: skip
        assert status == 0, err
    else:
        assert status == 1 and out.splitlines() == [line], (out, err)
        assert err == ""
    assert get_all(capsys, fc.port) == before
    assert (d / "fc.eep").read_bytes() == image_before


def test_save_then_load_round_trips(booted, capsys, tmp_path):
    fc, _ = booted
    saved = tmp_path / "fc.toml"
    status, out, err = params(capsys, fc.port, "save", str(saved))
    assert status == 0, err
    text = saved.read_text()
    assert text.startswith("# Hexamac FlightCtrl settings block, version 3")
    assert "FlightCtrl software 0.1." in text.splitlines()[1]
    original = read_settings_file(saved)
    assert original == get_all(capsys, fc.port)
    # a partial file changes its fields only
    (tmp_path / "one.toml").write_text("low_battery_mv_per_cell = 3500\n")
    status, out, err = params(capsys, fc.port, "load", str(tmp_path / "one.toml"))
    assert status == 0 and out.splitlines() == [
        f"low_battery_mv_per_cell: {original['low_battery_mv_per_cell']} -> 3500",
        "accepted",
    ], (out, err)
    assert get_all(capsys, fc.port) == dict(original, low_battery_mv_per_cell=3500)
    # loading the saved file puts everything back; saving again gives the same fields
    status, out, err = params(capsys, fc.port, "load", str(saved))
    assert status == 0 and out.splitlines()[-1] == "accepted", (out, err)
    assert get_all(capsys, fc.port) == original
    again = tmp_path / "again.toml"
    assert params(capsys, fc.port, "save", str(again))[0] == 0
    body = [ln for ln in again.read_text().splitlines() if not ln.startswith("#")]
    assert body == [ln for ln in text.splitlines() if not ln.startswith("#")]


def test_set_is_accepted_read_back_persisted_and_survives_a_restart(tmp_path, capsys):
    image = tmp_path / "fc.eep"
    fc = Emulator("--eeprom", str(image))
    try:
        status, out, err = params(capsys, fc.port, "set", "failsafe_throttle=400")
        assert status == 0, err
        assert out.splitlines() == ["failsafe_throttle: 350 -> 400", "accepted"]
        status, out, _ = params(capsys, fc.port, "get", "failsafe_throttle")
        assert out.startswith("failsafe_throttle = 400  # throttle (0..1000)")
    finally:
        fc.stop()
    # the 'S' answer came after the EEPROM write: the file holds the new block
    assert image_settings(image) == dict(SETTINGS_DEFAULTS, failsafe_throttle=400)
    fc = Emulator("--eeprom", str(image))
    try:
        assert get_all(capsys, fc.port) == dict(SETTINGS_DEFAULTS, failsafe_throttle=400)
        assert hardware_error_byte1(capsys, fc.port) & 1 == 0  # booted from the image
    finally:
        fc.stop()


def _write(path: Path, text: str) -> str:
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(
    "argv,message",
    [
        (["get", "nope"], "unknown setting 'nope'; valid: index, version, rc_receiver"),
        (["set", "nope=1"], "unknown setting 'nope'; valid: index"),
        (["set", "failsafe_throttle"], "expected NAME=VALUE, got 'failsafe_throttle'"),
        (["set", "failsafe_throttle=4.5"], "failsafe_throttle: expected an integer, got '4.5'"),
        (["load", "{d}/missing.toml"], "missing.toml: cannot read: No such file or directory"),
        (["load", "{d}/bad.toml"], "bad.toml: not a settings file (TOML): "),
        (["load", "{d}/str.toml"], "str.toml: failsafe_throttle: expected an integer, got '4'"),
        (["load", "{d}/bool.toml"], "bool.toml: ada_enable: expected an integer, got True"),
        (["load", "{d}/table.toml"], "table.toml: unknown setting 'settings'; valid: index"),
        (["load", "{d}/unknown.toml"], "unknown.toml: unknown setting 'gain'; valid: index"),
        (["load", "{d}/range.toml"], "range.toml: motor_max_setpoint = 99: out of range 100..255"),
        (["load", "{d}/wide.toml"], "wide.toml: ch_roll = 256: out of range 0..15 (does not fit"),
        (["load", "{d}/empty.toml"], "empty.toml: no settings in it"),
        (["--timeout", "0", "get"], "--timeout 0.0 must be positive"),
    ],
)
def test_bad_names_and_files_are_one_line_errors_before_the_port_is_opened(
    tmp_path, capsys, argv, message
):
    _write(tmp_path / "bad.toml", "failsafe_throttle = [\n")
    _write(tmp_path / "str.toml", 'failsafe_throttle = "4"\n')
    _write(tmp_path / "bool.toml", "ada_enable = true\n")
    _write(tmp_path / "table.toml", "[settings]\nfailsafe_throttle = 400\n")
    _write(tmp_path / "unknown.toml", "gain = 3\n")
    _write(tmp_path / "range.toml", "failsafe_throttle = 400\nmotor_max_setpoint = 99\n")
    _write(tmp_path / "wide.toml", "ch_roll = 256\n")
    _write(tmp_path / "empty.toml", "# nothing\n")
    argv = [a.replace("{d}", str(tmp_path)) for a in argv]
    # the port does not exist: every error here is found before it would be opened
    assert fcgs_main(["params", str(tmp_path / "no-port"), *argv]) == 1
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert out == "" and len(lines) == 1, err
    assert lines[0].startswith("fcgs params: error: ") and message in lines[0], lines[0]


def test_no_port_and_no_answer_are_one_line_errors(tmp_path, capsys):
    assert fcgs_main(["params", str(tmp_path / "no-port"), "get"]) == 1
    assert "cannot open" in capsys.readouterr().err
    # loop:// echoes the request back: no 'Q' ever comes
    assert fcgs_main(["params", "loop://", "--timeout", "0.05", "get"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "fcgs params: error: no 'Q' answer from loop:// to 'q' (3 attempts, 0.05 s each)"
    ]


def test_a_bad_file_is_one_line_without_traceback_as_a_process(tmp_path):
    bad = _write(tmp_path / "bad.toml", "motor_idle_setpoint = -1\n")
    res = subprocess.run(
        [sys.executable, "-m", "ground_station", "params", "/dev/null", "load", bad],
        capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert res.returncode == 1
    assert res.stderr.strip().splitlines() == [
        f"fcgs params: error: {bad}: motor_idle_setpoint = -1: out of range 1..60"
        " (does not fit the field, u8)"
    ]


def test_every_field_has_a_meaning_and_a_file_round_trips(tmp_path):
    assert list(FIELD_MEANINGS) == list(FIELDS)
    path = tmp_path / "d.toml"
    path.write_text(format_settings_file(SETTINGS_DEFAULTS, ["header", ""]))
    assert read_settings_file(path) == SETTINGS_DEFAULTS
    assert path.read_text().startswith("# header\n#\nindex = 0  # settings block")


def test_fcemu_run_refuses_what_the_firmware_would_refuse_before_starting(tmp_path, capsys):
    from emulator.testbed.cli import main as fcemu_main

    bad = _write(tmp_path / "clamps.toml", "ada_lambda_min_q14 = 2000\n")
    assert fcemu_main(["run", "--pty", "--params", bad]) == 1
    out, err = capsys.readouterr()
    assert "serial:" not in out
    assert err.strip().splitlines() == [
        f"fcemu run: error: --params {bad}: the firmware refuses ada_abandon_q14 = 1638:"
        " abandon not above min"
    ]
    with pytest.raises(SettingsFileError, match="unknown setting"):
        read_settings_file(_write(tmp_path / "u.toml", "Failsafe_throttle = 1\n"))


def _roll_response(eeprom_image: bytes) -> list[int]:
    """The next flight, in process: a FlightCtrl booted from an EEPROM holding
    ``eeprom_image``, armed, taken off, a roll-stick step; the law's roll-rate estimate
    (rad/s Q12) over the quarter second after the step."""
    from emulator.testbed.rig import Rig

    rig = Rig(seed=1, eeprom_image=eeprom_image)
    rig.run_until(0.8)
    rig.set_rc_channels([0, 0, -1000, -1000])  # arm: throttle closed, yaw full left
    rig.run_for(1.7)
    rig.set_rc_channels([0, 0, 300, 0])  # climb
    rig.run_for(1.0)
    assert rig.fw.modes.in_air
    rig.set_rc_channels([400, 0, 300, 0])  # roll right
    rates = []
    for _ in range(32):
        rig.run_for(1 / 128)
        rates.append(rig.fw.law_out.p_q12)
    return rates


def test_a_gain_set_over_the_link_changes_the_next_flight_persists_and_survives_a_restart(
    tmp_path, capsys
):
    image = tmp_path / "fc.eep"
    fc = Emulator("--eeprom", str(image))
    try:
        # refused by the FlightCtrl with its reason; nothing changes
        status, out, err = params(capsys, fc.port, "set", "gain_roll_rate_pct=201")
        assert status == 1 and out.splitlines() == [
            "refused: gain_roll_rate_pct: out of range 0..200"
        ], (out, err)
        assert get_all(capsys, fc.port) == SETTINGS_DEFAULTS
        status, out, err = params(capsys, fc.port, "set", "gain_roll_rate_pct=40")
        assert status == 0 and out.splitlines() == ["gain_roll_rate_pct: 100 -> 40", "accepted"]
        status, out, _ = params(capsys, fc.port, "get", "gain_roll_rate_pct")
        assert out.startswith(
            "gain_roll_rate_pct = 40  # roll rate gain, % of the law's designed K_ROLL_RATE"
        )
    finally:
        fc.stop()
    tuned = dict(SETTINGS_DEFAULTS, gain_roll_rate_pct=40)
    assert image_settings(image) == tuned  # persisted: the 'S' came after the write
    fc = Emulator("--eeprom", str(image))  # a restart boots from the file
    try:
        assert get_all(capsys, fc.port) == tuned
        assert hardware_error_byte1(capsys, fc.port) & 1 == 0
    finally:
        fc.stop()
    # the next flight flies it: same seed, same sticks, another roll response
    factory = fw_eeprom.make_image(fw_eeprom.Settings(SETTINGS_DEFAULTS))
    slow, designed = _roll_response(image.read_bytes()), _roll_response(factory)
    assert slow != designed
    assert max(slow) != max(designed)

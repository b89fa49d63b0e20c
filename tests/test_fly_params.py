"""``fcemu fly --params FILE``: the EEPROM the firmware boots from holds the file's settings,
the flight flies them and its summary names them; what the firmware would refuse is a
one-line error before the flight."""

from __future__ import annotations

import json

import pytest

from emulator.testbed.cli import main as fcemu_main
from emulator.testbed.flight import plots
from emulator.testbed.flight.scenarios import get
from emulator.testbed.params import controller_of, load

pytest.importorskip("emulator.testbed.flight.backend")


def test_a_setting_from_the_file_changes_the_law_flown_and_is_in_the_summary(tmp_path, capsys):
    # hover is a baseline scenario; ada_controller 1 in the EEPROM makes the firmware fly
    # the adaptive law: its estimates are recorded (the baseline law gives none)
    p = tmp_path / "ada.toml"
    p.write_text("ada_controller = 1\n")
    out = tmp_path / "run"
    argv = ["fly", "--scenario", "hover", "--seconds", "0.2", "--params", str(p),
            "--out", str(out), "--quiet"]  # fmt: skip
    assert fcemu_main(argv) == 0
    text = capsys.readouterr().out
    assert f"  settings {p}: ada_controller = 1" in text
    s = json.loads((out / "summary.json").read_text())
    assert s["params_file"] == str(p) and s["params"] == {"ada_controller": 1}
    assert s["controller"] == "adaptive"
    assert (out / "adaptive_trace.npz").is_file() and len(s["lambda_hat_final"]) == 6


@pytest.mark.parametrize(
    "text,argv,message",
    [
        ("failsafe_throttle = 1001\n", [],
         "the firmware refuses failsafe_throttle = 1001: out of range 0..1000"),
        ("motor_idle_setpoint = 60\nmotor_max_setpoint = 100\nfailsafe_throttle = 400\n"
         "ch_yaw = 0\n", [], "the firmware refuses ch_roll = 0: channel used twice"),
        ("stick_angle_cdeg = 2500\n", [],
         "the firmware refuses stick_angle_cdeg = 2500: fixed by build: 2291"),
        ("ada_controller = 1\n", ["--controller", "baseline"],
         "ada_controller 1 and ada_enable 1 fly adaptive, not --controller baseline; drop one"),
        ("failsafe_throttle = 4.0\n", [], "failsafe_throttle: expected an integer, got 4.0"),
    ],
)  # fmt: skip
def test_a_file_the_firmware_would_refuse_is_one_line_before_the_flight(
    tmp_path, capsys, text, argv, message
):
    p = tmp_path / "p.toml"
    p.write_text(text)
    out = tmp_path / "run"
    argv = ["fly", "--scenario", "hover", "--params", str(p), "--out", str(out), *argv]
    assert fcemu_main(argv) == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"fcemu fly: error: --params {p}: "), lines
    assert message in lines[0]
    assert "scenario hover" not in captured.out and not (out / "summary.json").exists()


def test_partial_files_fill_in_the_factory_settings_of_the_controller(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text("failsafe_throttle = 420\n")
    base = load(p)
    assert base.changed == {"failsafe_throttle": 420} and base.controller == "baseline"
    frozen = load(p, "adaptive-frozen")
    assert frozen.changed == {"failsafe_throttle": 420}
    assert controller_of(frozen.values) == "adaptive-frozen"
    assert frozen.values["ada_controller"] == 1 and frozen.values["ada_enable"] == 0


def test_the_figure_title_lists_the_params_file_as_an_override_not_as_gains():
    sc = get("hover")
    title = plots.figure_title(
        sc, {"seed": 0, "params_file": "runs/fs.toml", "params": {"failsafe_throttle": 400}}
    )
    assert "gains hexamac" in title  # the law's gains are generated constants, not settings
    assert "overrides: --params fs.toml (failsafe_throttle 400)" in title


def test_a_higher_gamma_in_the_params_file_identifies_the_lost_rotor_faster(tmp_path, capsys):
    """The adaptive settings fly (no longer 'fixed by build'): the same 1.3 s trial of the
    reversible-rotor loss with gamma 0.5/s and 8/s in the EEPROM; the higher gamma pulls
    lambda_hat_1 further down in the 0.3 s after the loss, and the summary names the file's
    settings."""
    finals = {}
    for gamma_q8 in (128, 2048):
        p = tmp_path / f"g{gamma_q8}.toml"
        p.write_text(f"ada_gamma_q8 = {gamma_q8}\n")
        out = tmp_path / f"run{gamma_q8}"
        argv = ["fly", "--scenario", "fail-prop1-reversible-adaptive", "--seconds", "1.3",
                "--params", str(p), "--out", str(out), "--quiet"]  # fmt: skip
        assert fcemu_main(argv) == 0
        capsys.readouterr()
        s = json.loads((out / "summary.json").read_text())
        assert s["params"] == {"ada_gamma_q8": gamma_q8} and s["controller"] == "adaptive"
        finals[gamma_q8] = s["lambda_hat_final"]
    assert finals[2048][0] < finals[128][0] - 0.1, finals


def test_gain_settings_from_the_file_are_flown_and_named_in_the_summary(tmp_path, capsys):
    p = tmp_path / "gains.toml"
    p.write_text("gain_roll_rate_pct = 80\ngain_alt_int_pct = 0\n")
    out = tmp_path / "run"
    argv = ["fly", "--scenario", "hover", "--seconds", "0.2", "--params", str(p),
            "--out", str(out), "--quiet"]  # fmt: skip
    assert fcemu_main(argv) == 0
    capsys.readouterr()
    s = json.loads((out / "summary.json").read_text())
    assert s["params"] == {"gain_roll_rate_pct": 80, "gain_alt_int_pct": 0}
    # read back from the firmware after the flight: what its law flew
    assert s["gain_settings"] == {"gain_roll_rate_pct": 80, "gain_alt_int_pct": 0}
    assert s["gain_set"].endswith("gain_roll_rate_pct 80 %, gain_alt_int_pct 0 %")
    p.write_text("gain_roll_rate_pct = 201\n")
    assert fcemu_main([*argv[:-3], "--out", str(tmp_path / "bad")]) == 1
    err = capsys.readouterr().err
    assert "the firmware refuses gain_roll_rate_pct = 201: out of range 0..200" in err

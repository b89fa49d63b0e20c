"""The thesis's laws beside the hexamac law (issue 18 item 3): one source, three constant sets,
the baseline switches, the EEPROM setting that picks one, and the printed yaw gain's failure.

The law-level tests run single frames; the rig tests boot the emulated board (about
1-5 emulated seconds, the thesis laws interpreted).
"""

from __future__ import annotations

import importlib
import types

import numpy as np
import pytest

import firmware.law as law_package
from emulator.testbed.avr import equiv
from emulator.testbed.flight import runner
from emulator.testbed.flight.backend import RigBackend
from emulator.testbed.flight.scenarios import get
from emulator.testbed.rig import Rig
from firmware import eeprom, law_constants
from firmware.cint import mulsr
from firmware.design import gains
from firmware.law import LawInputs
from firmware.law.laws import (
    CONSTANTS_MODULES,
    GAIN_SETS,
    LAW_HEXAMAC,
    LAW_NAMES,
    LAW_THESIS,
    LAW_THESIS_PRINTED,
    law_functions,
    law_module_for,
    load_law,
)
from firmware.main import BuildOptions
from protocol.framing import FrameDecoder
from protocol.messages import SETTINGS_DEFAULTS, SettingsV1, build_frame, parse_frame

MOTOR_START_S = 3.4
"""The hover scenario's pilot starts the motors at about 3.3 s after reset (seed 0)."""


def _constants(base: types.ModuleType, **changes: int) -> types.ModuleType:
    """A copy of a generated constants module with some values replaced."""
    mod = types.ModuleType("constants_copy")
    for k, v in vars(base).items():
        if k.isupper():
            setattr(mod, k, v)
    for k, v in changes.items():
        assert hasattr(mod, k), k
        setattr(mod, k, v)
    return mod


def _flying_state(step, reset, **inputs: int):
    """The state after a second of level flight (altitude hold unless ``inputs`` say)."""
    base = dict(
        motors_running=1,
        in_air=1,
        stick_throttle=500,
        alt_hold=1,
        battery_mv=14800,
        pressure=6000,
        pressure_ground=6000,
    )
    base.update(inputs)
    st = reset()
    for _ in range(128):
        st = step(LawInputs(**base), st)[1]
    return st, base


# ---------------------------------------------------------------- which law is which


def test_law_ids_names_and_generated_constants_agree():
    assert LAW_NAMES == gains.LAWS
    assert len(GAIN_SETS) == len(CONSTANTS_MODULES) == len(LAW_NAMES)
    for i, name in enumerate(CONSTANTS_MODULES):
        assert i == importlib.import_module(name).LAW_ID
    assert (LAW_HEXAMAC, LAW_THESIS, LAW_THESIS_PRINTED) == (0, 1, 2)
    assert (eeprom.LAW_HEXAMAC, eeprom.LAW_THESIS, eeprom.LAW_THESIS_PRINTED) == (0, 1, 2)


def test_the_law_source_with_the_hexamac_constants_gives_the_hexamac_integers():
    step, reset = load_law(law_constants)
    law = equiv.Law(law_package)
    for case in equiv.random_cases(law, 400, seed=11):
        if case.py_error is not None:
            continue
        out, st = step(case.inputs, case.state)
        assert out.values() == case.py_out.values()
        assert st.values() == case.py_state.values()
    assert law_functions(LAW_HEXAMAC) == (law_package.law_step, law_package.law_reset)


def test_each_thesis_law_computes_other_integers_than_hexamac_in_flight():
    hexamac = equiv.Law(law_package)
    for law_id in (LAW_THESIS, LAW_THESIS_PRINTED):
        other = equiv.Law(law_module_for(law_id))
        st, inp = _flying_state(other.step, other.reset, stick_roll=200)
        a = hexamac.step(LawInputs(**inp), st)[0]
        b = other.step(LawInputs(**inp), st)[0]
        assert a.cmd_pdot_q8 != b.cmd_pdot_q8


# ---------------------------------------------------------------- the baseline switches


def test_without_bias_feedforward_the_collective_has_no_bias_term():
    from firmware import law_constants_thesis as T

    on = load_law(_constants(T, BIAS_FEEDFORWARD=1))
    off = load_law(_constants(T, BIAS_FEEDFORWARD=0))
    st, inp = _flying_state(*off)
    st.abias_q16 = 3 * 65536 // 10  # 0.3 m/s^2 of observed vertical bias
    a = on[0](LawInputs(**inp), st)[0]
    b = off[0](LawInputs(**inp), st)[0]
    assert b.cmd_az_q8 - a.cmd_az_q8 == (st.abias_q16 + 128) >> 8  # exactly the fed-forward term


def test_without_tilt_compensation_the_collective_does_not_grow_with_tilt():
    on = load_law(_constants(law_constants, TILT_COMPENSATION=1))
    off = load_law(_constants(law_constants, TILT_COMPENSATION=0))
    st, inp = _flying_state(*off)
    st.phi_q19 = 2 << 19 >> 3  # 0.25 rad of roll
    a, sa = on[0](LawInputs(**inp), st)
    b, sb = off[0](LawInputs(**inp), st)
    phi12, theta12 = sb.phi_q19 >> 7, sb.theta_q19 >> 7
    tilt2 = min((phi12 * phi12 + theta12 * theta12) >> 12, law_constants.TILT2_MAX_Q12)
    assert tilt2 > 0
    assert a.cmd_az_q8 - b.cmd_az_q8 == mulsr(b.cmd_az_q8, tilt2 >> 1, 12)


def test_without_bias_feedforward_position_mode_tilts_for_no_observed_bias():
    from firmware import law_constants_thesis as T

    on = load_law(_constants(T, BIAS_FEEDFORWARD=1))
    off = load_law(_constants(T, BIAS_FEEDFORWARD=0))
    pos = dict(pos_valid=1, pos_d_mm=-1000, target_d_mm=-1000)
    st, inp = _flying_state(*off, **pos)
    assert st.pos_src == 1
    st.bn_q16 = st.be_q16 = st.abias_q16 = 0
    # no bias: the switch changes nothing
    assert on[0](LawInputs(**inp), st)[0].values() == off[0](LawInputs(**inp), st)[0].values()
    st.bn_q16 = 2 * 65536  # 2 m/s^2 north
    a = on[0](LawInputs(**inp), st)[0]
    b = off[0](LawInputs(**inp), st)[0]
    assert a.cmd_qdot_q8 != b.cmd_qdot_q8  # the feed-forward tilt, only with the switch on


# ---------------------------------------------------------------- the EEPROM setting


def test_the_law_setting_sits_in_version_1s_reserved_byte_and_takes_0_to_2():
    assert eeprom.SETTINGS_FIELDS.index("law") == [sc.name for sc in SettingsV1.subcons].index(
        "reserved"
    )
    assert SETTINGS_DEFAULTS["law"] == eeprom.LAW_HEXAMAC
    values = dict(SETTINGS_DEFAULTS, law=2)
    assert eeprom.validate(values)[0] == eeprom.FIELD_NONE
    values["law"] = 3
    assert eeprom.validate(values) == (eeprom.SETTINGS_FIELDS.index("law"), "out of range 0..2")
    assert eeprom.defaults(law=eeprom.LAW_THESIS).law == eeprom.LAW_THESIS


class _Client:
    def __init__(self, rig: Rig) -> None:
        self.rig, self.dec, self.frames = rig, FrameDecoder(), []
        rig.on_usart0_tx(self._byte)

    def _byte(self, b: int) -> None:
        self.frames += [parse_frame(f) for f in self.dec.feed(bytes((b,)))]

    def ask(self, cmd: str, answer: str, **fields: object):
        n0 = len(self.frames)
        self.rig.usart0_write(build_frame(cmd, fields or None, address=1))
        for _ in range(200):
            self.rig.run_for(0.005)
            got = [m for m in self.frames[n0:] if m.command == answer]
            if got:
                return got[0]
        raise AssertionError(f"no '{answer}' answer")


def test_the_factory_law_is_flown_and_an_accepted_settings_write_switches_the_law():
    rig = Rig(seed=3, options=BuildOptions(law_factory=eeprom.LAW_THESIS))
    c = _Client(rig)
    rig.run_until(0.8)
    assert rig.fw.law_id == LAW_THESIS and rig.fw.settings.law == LAW_THESIS
    assert any(s == "control law: thesis" for _, s in rig.log_lines())
    assert c.ask("q", "Q", index=0).law == LAW_THESIS
    ans = c.ask("s", "S", **dict(SETTINGS_DEFAULTS, law=LAW_THESIS_PRINTED))
    assert ans.result == 0
    assert rig.fw.law_id == LAW_THESIS_PRINTED
    assert rig.fw.other_law_step is law_functions(LAW_THESIS_PRINTED)[0]
    ans = c.ask("s", "S", **dict(SETTINGS_DEFAULTS, law=3))
    assert ans.result == 1 and ans.field == eeprom.SETTINGS_FIELDS.index("law")
    assert c.ask("s", "S", **dict(SETTINGS_DEFAULTS)).result == 0
    assert rig.fw.law_id == LAW_HEXAMAC and rig.fw.other_law_step is None


# ---------------------------------------------------------------- the printed yaw gain


def _motor_start_yaw_commands(law: str, after_s: float = 1.0) -> np.ndarray:
    """``cmd_rdot_q8`` of the hover scenario's first ``after_s`` after the motors start."""
    sc = get("hover")
    backend = RigBackend(seed=0, sensor_noise=sc.sensor_noise, law=law)
    try:
        res = runner.fly(backend, sc, seconds=MOTOR_START_S + after_s, seed=0)
    finally:
        backend.close()
    assert res.summary["law"] == law
    assert res.summary["gain_set"] == GAIN_SETS[LAW_NAMES.index(law)]
    tr = res.law_trace.arrays()
    running = tr["LawInputs.motors_running"] > 0
    assert running.any(), "the motors never started"
    return tr["LawOutputs.cmd_rdot_q8"][running].astype(int)


def test_the_printed_yaw_gain_limit_cycles_at_the_frame_rate_from_motor_start():
    cmd = _motor_start_yaw_commands("thesis-printed", after_s=1.8)
    clamp = law_constants.CMD_MAX_YAW_Q8
    late = cmd[-32:]  # the last quarter second
    # the yaw command bangs between near the clamps, changing sign every frame (64 Hz)
    assert np.all(np.abs(late) >= clamp * 8 // 10) and np.any(np.abs(late) == clamp)
    assert np.all(np.sign(late[1:]) == -np.sign(late[:-1]))


@pytest.mark.parametrize("law", ["thesis", "hexamac"])
def test_without_the_printed_k_rdot_the_yaw_command_stays_far_from_its_clamp(law):
    cmd = _motor_start_yaw_commands(law)
    assert np.max(np.abs(cmd)) < law_constants.CMD_MAX_YAW_Q8 // 10


def test_the_thesis_laws_are_the_named_law_variants_of_replay_law_and_sweeps():
    from emulator.testbed.sweep.law_variant import load_variant_law, named_overrides

    law = equiv.Law(law_module_for(LAW_THESIS))
    over = named_overrides("thesis")
    assert over["LAW_ID"] == LAW_THESIS and over["BIAS_FEEDFORWARD"] == 0
    assert named_overrides("thesis-printed")["LAW_ID"] == LAW_THESIS_PRINTED
    step, _ = load_variant_law(over)
    for case in equiv.random_cases(law, 200, seed=5):
        if case.py_error is None:
            assert step(case.inputs, case.state)[0].values() == case.py_out.values()


def test_figure_titles_and_the_printed_summary_name_the_law_and_gain_set_flown():
    from emulator.testbed.flight.plots import figure_title
    from emulator.testbed.flight.summary import format_summary

    s = {"scenario": "dist-x", "law": "thesis", "gain_set": GAIN_SETS[LAW_THESIS], "seed": 0}
    title = figure_title(get("dist-x"), s)
    assert "law thesis" in title and f"gains {GAIN_SETS[LAW_THESIS]}" in title
    assert "--law thesis" in title  # an override of the default law
    assert "--law" not in figure_title(get("dist-x"), dict(s, law="hexamac"))
    assert f"law thesis (gains {GAIN_SETS[LAW_THESIS]})" in format_summary(s)


def test_a_params_file_keeps_the_law_of_fly_unless_it_names_another(tmp_path, capsys):
    from emulator.testbed import params as params_mod
    from emulator.testbed.cli import main as fcemu_main

    empty = tmp_path / "empty.toml"
    empty.write_text("failsafe_throttle = 300\n")
    assert params_mod.load(empty, "baseline", "thesis").values["law"] == LAW_THESIS
    printed = tmp_path / "printed.toml"
    printed.write_text("law = 2\n")
    argv = ["fly", "--scenario", "hover", "--law", "thesis", "--params", str(printed)]
    assert fcemu_main([*argv, "--out", str(tmp_path / "run")]) == 1
    err = capsys.readouterr().err.strip()
    assert "law 2 flies thesis-printed, not --law thesis" in err and "\n" not in err

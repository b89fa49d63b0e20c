"""The law's 27 state-feedback gains are settings (issue 19 item 2): percentages of the
designed gains, turned into the law's RAM gain table when settings are applied.

Unit level: the table's arithmetic ((K * pct) / 100, C division, the designed shift kept),
the int16 bound, the order of the fields (settings, ``LawGains``, the constants); the law
flies the table it is given; the firmware computes it at boot and on an accepted 's',
charges its cycles, migrates a version-2 block and keeps two emulators in one process
apart. (The serial loop, ``fcgs params`` against ``fcemu run``: tests/test_gs_params.py;
the C twin: tests/test_equiv.py.)
"""

from __future__ import annotations

import importlib

import pytest

from emulator.testbed.rig import Rig
from firmware import costs, eeprom
from firmware.cint import div
from firmware.law import step as hexamac_step
from firmware.law.laws import CONSTANTS_MODULES, LAW_NAMES, LAW_THESIS, law_module_for, step_module
from firmware.law.structs import LawGains, LawInputs
from firmware.main import BuildOptions
from firmware.mk_serial import REQ_SETTINGS_WRITE, Request
from protocol.messages import (
    GAIN_FIELDS,
    LAW_GAINS,
    SETTINGS_DEFAULTS,
    SETTINGS_LIMITS,
    SettingsV2,
    build_frame,
)

DESIGNED = [100] * len(GAIN_FIELDS)


@pytest.fixture(autouse=True)
def _designed_gains_after():
    """Every law module back to its designed gains (the table is a module global)."""
    yield
    for law_id in range(len(LAW_NAMES)):
        m = step_module(law_id)
        m.set_gains(m.gains_for(DESIGNED))


def _constant_names() -> list[str]:
    return [f"K_{axis.upper()}_{term.upper()}" for axis, term in LAW_GAINS]


def test_the_settings_gain_fields_the_table_and_the_constants_name_the_same_27_gains():
    assert len(GAIN_FIELDS) == len(LawGains.FIELDS) == hexamac_step.N_GAINS == 27
    assert [f"k_{a}_{t}" for a, t in LAW_GAINS] == [n for n, _ in LawGains.FIELDS]
    assert [f"gain_{a}_{t}_pct" for a, t in LAW_GAINS] == list(GAIN_FIELDS)
    C = importlib.import_module(CONSTANTS_MODULES[0])
    assert sorted(_constant_names()) == sorted(
        n for n in vars(C) if n.startswith("K_") and not n.endswith("_SHIFT")
    )
    for name in GAIN_FIELDS:
        assert SETTINGS_LIMITS[name] == (0, 200) and SETTINGS_DEFAULTS[name] == 100


@pytest.mark.parametrize("law_id", range(len(LAW_NAMES)))
def test_every_designed_gain_is_below_16384_so_200_percent_fits_int16(law_id):
    C = importlib.import_module(CONSTANTS_MODULES[law_id])
    ks = [getattr(C, n) for n in _constant_names()]
    assert max(abs(k) for k in ks) < 16384
    m = step_module(law_id)
    assert list(m.designed_gains()) == ks
    for pct in (0, 1, 99, 100, 101, 199, 200):
        m.gains_for([pct] * 27).check()  # every field an int16


@pytest.mark.parametrize("law_id", range(len(LAW_NAMES)))
def test_at_100_percent_the_table_is_each_laws_designed_constants(law_id):
    C = importlib.import_module(CONSTANTS_MODULES[law_id])
    m = step_module(law_id)
    table = m.gains_for(DESIGNED)
    assert list(table.values()) == [getattr(C, n) for n in _constant_names()]
    # and that is the table each law module flies until told otherwise
    assert m.gains().values() == table.values()


def test_the_effective_gain_is_truncated_toward_zero_like_c_and_keeps_the_shift():
    C = importlib.import_module(CONSTANTS_MODULES[0])
    pcts = [33] * 27
    table = hexamac_step.gains_for(pcts)
    assert C.K_YAW_ACC < 0  # a negative gain: C truncates toward zero, not down
    assert table.k_yaw_acc == div(C.K_YAW_ACC * 33, 100) == -((-C.K_YAW_ACC * 33) // 100)
    assert table.k_roll_rate == (C.K_ROLL_RATE * 33) // 100
    assert hexamac_step.gains_for([0] * 27).values() == (0,) * 27
    with pytest.raises(ValueError, match="not 0..200"):
        hexamac_step.gains_for([100] * 26 + [201])
    with pytest.raises(ValueError, match="27 gain percentages"):
        hexamac_step.gains_for([100] * 26)


def _flying_roll_case() -> tuple[LawInputs, object]:
    """A flying frame with a roll rate on the gyro and a roll-stick command."""
    st = hexamac_step.law_reset()
    flying = LawInputs(
        motors_running=1, in_air=1, battery_mv=14800, pressure=6000, pressure_ground=6000,
        stick_throttle=500,
    )  # fmt: skip
    for _ in range(64):
        _, st = hexamac_step.law_step(flying, st)
    inp = flying.copy()
    inp.gyro_roll = 20
    inp.stick_roll = 5
    return inp, st


def test_the_law_flies_the_table_it_is_given():
    inp, st = _flying_roll_case()
    designed, _ = hexamac_step.law_step(inp, st)
    pcts = list(DESIGNED)
    pcts[GAIN_FIELDS.index("gain_roll_rate_pct")] = 50
    hexamac_step.set_gains(hexamac_step.gains_for(pcts))
    halved, _ = hexamac_step.law_step(inp, st)
    assert abs(designed.cmd_pdot_q8) < 2000  # not at the command clamp
    assert halved.cmd_pdot_q8 != designed.cmd_pdot_q8
    assert halved.cmd_qdot_q8 == designed.cmd_qdot_q8  # pitch untouched
    # only the rate term moved: back to 100 % gives the designed output again
    hexamac_step.set_gains(hexamac_step.gains_for(DESIGNED))
    again, _ = hexamac_step.law_step(inp, st)
    assert again.values() == designed.values()


def test_the_thesis_laws_percentages_are_of_its_own_design():
    thesis = law_module_for(LAW_THESIS)
    C = importlib.import_module(CONSTANTS_MODULES[LAW_THESIS])
    table = thesis.gains_for([50] * 27)
    assert table.k_roll_angle == div(C.K_ROLL_ANGLE * 50, 100)
    # the hexamac module's table is a different one
    assert hexamac_step.gains().k_roll_angle != thesis.gains().k_roll_angle


def _image(values: dict[str, int]) -> bytes:
    return eeprom.make_image(eeprom.Settings(values))


def _rig(tmp_path, image: bytes, seed: int = 1) -> Rig:
    path = tmp_path / f"eeprom{seed}.bin"
    path.write_bytes(image + b"\xff" * (4096 - len(image)))
    return Rig(seed=seed, eeprom_path=path, options=BuildOptions())


def test_the_firmware_builds_its_table_from_the_eeprom_at_boot(tmp_path):
    values = dict(eeprom.defaults().as_dict(), gain_roll_rate_pct=60, gain_alt_pos_pct=150)
    rig = _rig(tmp_path, _image(values))
    rig.run_for(1.0)
    assert not rig.fw.eeprom_defaults
    pcts = [values[n] for n in GAIN_FIELDS]
    assert rig.fw.law_gains.values() == hexamac_step.gains_for(pcts).values()
    assert (
        rig.fw.law_gains.k_roll_rate
        == (importlib.import_module(CONSTANTS_MODULES[0]).K_ROLL_RATE * 60) // 100
    )


def test_a_version_2_block_is_migrated_with_every_gain_at_100_and_written_back(tmp_path):
    v2 = {sc.name: SETTINGS_DEFAULTS[sc.name] for sc in SettingsV2.subcons}
    v2.update(version=2, failsafe_throttle=420)
    body = bytes([eeprom.EEPROM_MAGIC]) + SettingsV2.build(v2)
    c = eeprom.crc16(body)
    rig = _rig(tmp_path, body + bytes([c >> 8, c & 0xFF]))
    rig.run_for(2.5)  # boot and the 66-byte write-back (one byte a frame)
    log = [s for _, s in rig.log_lines()]
    assert any(s.startswith("settings v2 migrated to v3") for s in log), log
    st = rig.fw.settings
    assert (st.version, st.failsafe_throttle) == (3, 420)
    assert all(getattr(st, n) == 100 for n in GAIN_FIELDS)
    image = (tmp_path / "eeprom1.bin").read_bytes()[: eeprom.IMAGE_SIZE]
    assert image == eeprom.make_image(st)


def test_an_unknown_version_is_refused_with_its_number(tmp_path):
    values = eeprom.defaults().as_dict()
    img = bytearray(_image(values))
    img[2] = 4
    c = eeprom.crc16(bytes(img[:-2]))
    img[-2:] = bytes([c >> 8, c & 0xFF])
    rig = _rig(tmp_path, bytes(img))
    rig.run_for(1.0)
    assert rig.fw.eeprom_defaults
    assert any("settings version 4 unknown" in s for _, s in rig.log_lines())


def test_an_accepted_write_installs_the_table_and_is_charged_its_cycles(tmp_path):
    rig = _rig(tmp_path, _image(eeprom.defaults().as_dict()))
    rig.run_for(1.0)
    values = dict(rig.fw.settings.as_dict(), gain_pitch_angle_pct=120)
    rig.usart0_write(build_frame("s", values, address=1))
    rig.run_for(0.1)
    assert rig.fw.settings.gain_pitch_angle_pct == 120
    pcts = [values[n] for n in GAIN_FIELDS]
    assert rig.fw.law_gains.values() == hexamac_step.gains_for(pcts).values()
    # serving an accepted 's' returns the table's measured cycles: step 1 adds them to
    # its per-command charge (firmware.main._serial_input)
    req = Request(REQ_SETTINGS_WRITE)
    req.settings = eeprom.Settings(dict(values, gain_pitch_angle_pct=80))
    assert rig.fw._serve(req) == costs.COST_LAW_SET_GAINS > 0
    assert (
        rig.fw.law_gains.k_pitch_angle
        == hexamac_step.gains_for(
            [80 if n == "gain_pitch_angle_pct" else values[n] for n in GAIN_FIELDS]
        ).k_pitch_angle
    )


def test_two_firmwares_in_one_process_fly_their_own_tables(tmp_path):
    a = _rig(tmp_path, _image(dict(eeprom.defaults().as_dict(), gain_roll_rate_pct=10)), 1)
    b = _rig(tmp_path, _image(eeprom.defaults().as_dict()), 2)
    a.run_for(1.0)
    b.run_for(1.0)  # b boots last: the module's table is b's now
    seen: list[int] = []
    a.fw.law_hook = lambda *_: seen.append(hexamac_step.gains().k_roll_rate)
    a.run_for(0.05)
    assert seen and set(seen) == {a.fw.law_gains.k_roll_rate}
    assert a.fw.law_gains.k_roll_rate != b.fw.law_gains.k_roll_rate

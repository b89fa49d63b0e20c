"""The adaptive law on the FlightCtrl: gates, switches, settings v2, the 'F' telemetry, the
``--controller`` flights (issue 16 items 2, 4, 5, 7).

Rig-level tests boot the emulated board (about 2 emulated seconds, no flight); the
flight tests fly the hover scenario for a few emulated seconds after take-off.
"""

from __future__ import annotations

import pytest

from emulator.testbed.cli import main as fcemu_main
from emulator.testbed.rig import Rig
from firmware import adaptive_constants as A
from firmware import eeprom
from firmware import law_constants as LC
from firmware.ftc import STATE_ENABLED, STATE_RC_ON, STATE_SERIAL_ON, Ftc
from firmware.law.adaptive import (
    AFLAG_ADAPTED,
    AdaptiveTable,
    adaptive_reset,
    adaptive_step,
    adaptive_table,
    factory_table,
)
from firmware.law.ftc import ftc_frame, ftc_publish, ftc_reset
from firmware.law.step import MIX_FIELDS, law_reset
from firmware.law.structs import LawOutputs
from firmware.main import BuildOptions
from protocol.framing import BAUD_NOMINAL, FrameDecoder, frame_length
from protocol.messages import (
    GAIN_FIELDS,
    SETTINGS_DEFAULTS,
    SettingsV1,
    build_frame,
    parse_frame,
    spec_for,
)

BOOT_S = 2.5
"""Emulated seconds until initialisation is done (boot, calibration, pressure range)."""
HOVER_W2_Q4 = 210794 * 16 // 10  # about omega_hover^2 (rad/s)^2, Q4


def _rig(tmp_path=None, image: bytes | None = None, factory: int = 1) -> Rig:
    path = None
    if image is not None:
        path = tmp_path / "eeprom.bin"
        path.write_bytes(image + b"\xff" * (4096 - len(image)))
    return Rig(seed=1, eeprom_path=path, options=BuildOptions(adaptive_factory=factory))


def _frames(data: bytes) -> list:
    dec = FrameDecoder()
    return [parse_frame(f, "from_fc") for f in dec.feed(data) if f.command in "FQS"]


# --- unit level: the gate ------------------------------------------------------------


def _hover_out(flags: int = 0) -> LawOutputs:
    o = LawOutputs()
    for i in range(6):
        setattr(o, f"w2_q4_{i + 1}", HOVER_W2_Q4 + 4000 * i)
    o.flags = flags
    return o


def _run_ftc(ftc: Ftc, frames: int, flags: int = 0, in_air: bool = True) -> int:
    """Step ``frames`` frames; the OR of the unit's flags over them (3.41 runs in one
    frame of every ``ADAPT_PERIOD``, so one frame's flags may not show it)."""
    st = law_reset()
    seen = 0
    for n in range(frames):
        # a lost rotor's worth of roll and a heave error: the gate alone decides
        st = ftc.step((40 * (n & 1), 0, 0), 300, _hover_out(flags), st, True, in_air)
        seen |= ftc.out.flags if ftc.out is not None else 0
    return seen


def test_adaptation_runs_only_with_every_gate_open():
    open_ = Ftc()
    assert _run_ftc(open_, 64) & AFLAG_ADAPTED
    assert open_.out is not None and open_.out.lam_q14_1 != 1 << 14
    for kw in ({"flags": 1}, {"flags": 4}, {"in_air": False}):
        ftc = Ftc()
        assert not _run_ftc(ftc, 64, **kw) & AFLAG_ADAPTED, kw
        assert ftc.out is not None, kw
        assert [getattr(ftc.out, f"lam_q14_{i + 1}") for i in range(6)] == [1 << 14] * 6, kw
    off = Ftc()
    off.serial_on = False
    _run_ftc(off, 64)
    assert off.out is not None and off.out.lam_q14_1 == 1 << 14
    assert not off.status & STATE_ENABLED


def test_the_adaptive_mixer_is_copied_into_a_new_law_state():
    ftc = Ftc()
    st = law_reset()
    new = ftc.step((0, 0, 0), 0, _hover_out(), st, True, True)
    assert new is not st
    assert [getattr(new, n) for n in MIX_FIELDS] == [getattr(ftc.out, n) for n in MIX_FIELDS]
    assert [getattr(st, n) for n in MIX_FIELDS] == list(LC.MIXERS[:24])


def test_rc_switch_follows_its_channel_and_holds_while_rc_is_lost():
    ftc = Ftc()
    st = eeprom.defaults(eeprom.CONTROLLER_ADAPTIVE)
    ftc.rc_switch(st, True, -1000)
    assert ftc.rc_on  # no channel set: the switch is always on
    st.ch_adaptive = 6
    ftc.rc_switch(st, True, -1000)
    assert not ftc.rc_on
    ftc.rc_switch(st, False, 1000)
    assert not ftc.rc_on  # held while the signal is lost
    ftc.rc_switch(st, True, 1000)
    assert ftc.rc_on


def test_ftc_step_is_the_pure_glue_around_the_unit():
    """``Ftc.step`` is ``ftc_frame``, ``adaptive_step``, ``ftc_publish`` on the records it
    hands its hook (the functions ``firmware/avr/ftc.c`` is proved against on simavr,
    tests/test_ftc_equiv.py), the R/C switch inside the frame."""
    ftc = Ftc()
    seen = []
    ftc.hook = lambda *recs: seen.append(tuple(r.copy() for r in recs))
    fs, ada_st, st = ftc_reset(), adaptive_reset(), law_reset()
    for n in range(48):
        rc = (5, n % 7 != 0, 480 + n)  # crosses 500 at n = 21; the signal drops now and then
        flags = 2 if n % 5 == 0 else 0
        new = ftc.step(
            (40 * (n & 1), -20 * n, 3), 300 - n, _hover_out(flags), st, n > 2, n > 10, rc
        )
        inp, fs0, ada0, ls0 = seen[-1]
        assert (fs0, ada0, ls0) == (fs, ada_st, st)
        assert (inp.ch_adaptive, inp.rc_ok, inp.stick) == (5, int(n % 7 != 0), 480 + n)
        ada_in, fs = ftc_frame(inp, fs)
        out, ada_st = adaptive_step(ada_in, ada_st, ftc.table)
        want, fs = ftc_publish(out, st, fs)
        assert (ftc.inputs, ftc.out, ftc.fs, ftc.state) == (ada_in, out, fs, ada_st)
        assert new == want
        st = new
    assert ftc.rc_on and ftc.status & STATE_RC_ON


# --- settings v2 -----------------------------------------------------------------------


def test_the_design_adaptive_values_are_the_factory_settings():
    for name, v in (*eeprom.ADAPTIVE_FACTORY.items(), *eeprom.LAW_COMPILED.items()):
        assert SETTINGS_DEFAULTS[name] == v, name
    assert eeprom.validate(eeprom.defaults().as_dict()) == (eeprom.FIELD_NONE, "")
    assert eeprom.ADAPTIVE_FACTORY["ada_gamma_q8"] == 2 * 256  # thesis 7.2.1: gamma = 2


def _table_of(values: dict) -> AdaptiveTable:
    return adaptive_table(*(values[n] for n in ADAPTIVE_TABLE_FIELDS))


ADAPTIVE_TABLE_FIELDS = (
    "ada_gamma_q8",
    "ada_eps_ru",
    "ada_lambda_min_q14",
    "ada_lambda_max_q14",
    "ada_abandon_q14",
)


def test_the_factory_settings_give_exactly_the_generated_constants():
    """The live table of the factory settings is what the unit read as constants before."""
    tab = _table_of(SETTINGS_DEFAULTS)
    assert tab == factory_table()
    assert (tab.tg, tab.tg_shift, tab.eps_ru, tab.inv_eps_q14, tab.inv_eps_shift) == (
        A.TG,
        A.TG_SHIFT,
        A.EPS_RU,
        A.INV_EPS_Q14,
        A.INV_EPS_Q14_SHIFT,
    )
    assert (tab.lambda_min_q16, tab.lambda_max_q16, tab.abandon_q14) == (
        A.LAMBDA_MIN_Q16,
        A.LAMBDA_MAX_Q16,
        A.ABANDON_Q14,
    )


@pytest.mark.parametrize("gamma_q8", [1, 3, 128, 256, 511, 512, 513, 1000, 2048, 4095, 4096])
def test_the_table_gamma_is_the_generators_normal_form_exactly(gamma_q8):
    """tg / 2**tg_shift = 4 T gamma exactly, with the mantissa the generator's qk_bounded picks."""
    from firmware.design.adaptive_constants import qk_bounded

    tab = adaptive_table(gamma_q8, 659, 0, 24576, 1638)
    assert tab.tg * 2**A.GAMMA_Q8_TG_SHIFT == gamma_q8 * 2**tab.tg_shift
    four_t_gamma = 4 * (A.ADAPT_PERIOD / LC.FRAME_HZ) * gamma_q8 / 256
    assert (tab.tg, tab.tg_shift) == qk_bounded(four_t_gamma, 16383)


@pytest.mark.parametrize("eps_ru", [1, 2, 3, 7, 100, 658, 659, 660, 1000, 4095, 16384, 32767])
def test_the_table_reciprocal_of_eps_is_the_generators_rounding(eps_ru):
    from firmware.design.adaptive_constants import qk_bounded

    tab = adaptive_table(512, eps_ru, 0, 24576, 1638)
    if eps_ru > 2:
        assert (tab.inv_eps_q14, tab.inv_eps_shift) == qk_bounded(2.0**14 / eps_ru, 16383)
    else:  # no 14-bit mantissa below 2**14 / eps: shift 0, the exact quotient
        assert (tab.inv_eps_q14, tab.inv_eps_shift) == (2**14 // eps_ru, 0)
    assert (tab.lambda_min_q16, tab.lambda_max_q16) == (0, 4 * 24576)


def test_the_adaptive_settings_are_accepted_within_their_rules():
    values = eeprom.defaults().as_dict()
    values.update(ada_gamma_q8=128, ada_eps_ru=100, ada_lambda_min_q14=800)
    values.update(ada_lambda_max_q14=32767, ada_abandon_q14=2000)
    assert eeprom.validate(values) == (eeprom.FIELD_NONE, "")


@pytest.mark.parametrize(
    ("changes", "field", "reason"),
    [
        ({"ada_gamma_q8": 0}, "ada_gamma_q8", "out of range 1..4096"),
        ({"ada_gamma_q8": 4097}, "ada_gamma_q8", "out of range 1..4096"),
        ({"ada_eps_ru": 0}, "ada_eps_ru", "out of range 1..32767"),
        ({"ada_lambda_max_q14": 16000}, "ada_lambda_max_q14", "out of range 16384..32767"),
        (
            {"ada_lambda_min_q14": 16384, "ada_lambda_max_q14": 16384, "ada_abandon_q14": 16384},
            "ada_lambda_min_q14",
            "lambda min not below max",
        ),
        ({"ada_lambda_min_q14": 1638}, "ada_abandon_q14", "abandon not above min"),
        ({"ada_abandon_q14": 0}, "ada_abandon_q14", "abandon not above min"),
        (
            {"ada_lambda_max_q14": 16384, "ada_abandon_q14": 16384},
            "ada_abandon_q14",
            "abandon not below max",
        ),
    ],
)
def test_an_adaptive_setting_breaking_a_rule_is_refused_with_its_reason(changes, field, reason):
    values = eeprom.defaults().as_dict()
    values.update(changes)
    got_field, got_reason = eeprom.validate(values)
    assert (eeprom.SETTINGS_FIELDS[got_field], got_reason) == (field, reason)
    if not reason.startswith("out of range"):  # (that one can be 25: cut to 24 on the wire)
        assert len(got_reason) <= 24  # it travels in the 'S' answer's 24 characters


def test_a_setting_the_build_does_not_honour_is_refused_with_a_reason():
    values = eeprom.defaults().as_dict()
    values["stick_angle_cdeg"] = 3000  # the law flies its compiled 22.91 deg whatever this says
    field, reason = eeprom.validate(values)
    assert (eeprom.SETTINGS_FIELDS[field], reason) == ("stick_angle_cdeg", "fixed by build: 2291")
    values = eeprom.defaults().as_dict()
    values["ch_adaptive"] = values["ch_throttle"]
    assert eeprom.validate(values)[1] == "channel used twice"


def _v1_image(**changes: int) -> bytes:
    # version 1's last byte, "reserved" (0), is version 2's "law"
    v1 = {k: SETTINGS_DEFAULTS.get(k, 0) for k in (sc.name for sc in SettingsV1.subcons)}
    v1.update(version=1, **changes)
    body = bytes([eeprom.EEPROM_MAGIC]) + SettingsV1.build(v1)
    c = eeprom.crc16(body)
    return body + bytes([c >> 8, c & 0xFF])


def test_a_version_1_eeprom_block_is_migrated_and_written_back(tmp_path):
    rig = _rig(tmp_path, _v1_image(stick_angle_cdeg=2500, ch_pos_hold=7), factory=0)
    rig.run_for(BOOT_S)
    log = [s for _, s in rig.log_lines()]
    assert any(s.startswith("settings v1 migrated to v3") for s in log), log
    assert not rig.fw.eeprom_defaults
    st = rig.fw.settings
    # the v1 block's unread stick scaling (the old default 25 deg) becomes the law's own
    assert (st.version, st.stick_angle_cdeg, st.ch_pos_hold, st.ada_controller) == (3, 2291, 7, 0)
    assert all(getattr(st, name) == 100 for name in GAIN_FIELDS)  # v1 -> v3: designed gains
    image = (tmp_path / "eeprom.bin").read_bytes()[: eeprom.IMAGE_SIZE]
    assert image == eeprom.make_image(st)


def test_a_damaged_version_1_block_or_an_unknown_version_is_refused(tmp_path):
    bad = bytearray(_v1_image())
    bad[5] ^= 1
    rig = _rig(tmp_path, bytes(bad))
    rig.run_for(BOOT_S)
    assert any("settings (version 1) CRC mismatch" in s for _, s in rig.log_lines())
    assert rig.fw.eeprom_defaults
    v9 = bytearray(_v1_image())
    v9[2] = 9
    rig = _rig(tmp_path, bytes(v9))
    rig.run_for(BOOT_S)
    assert any("settings version 9 unknown" in s for _, s in rig.log_lines())


# --- the switches and the telemetry on the running firmware ------------------------------


def test_serial_f_switches_adaptation_and_streams_ftc_status_within_budget():
    rig = _rig()
    tx = bytearray()
    rig.on_usart0_tx(tx.append)
    rig.run_for(BOOT_S)
    ftc = rig.fw.ftc
    assert ftc.serial_on and rig.fw.adaptive_out is not None
    rig.usart0_write(build_frame("f", interval=10, adapt=0))
    rig.run_for(0.2)
    assert not ftc.serial_on and not ftc.status & STATE_ENABLED
    start = len(tx)
    rig.usart0_write(build_frame("f", interval=10, adapt=255))
    rig.run_for(2.0)
    assert not ftc.serial_on  # 255 leaves the switch
    msgs = [m for m in _frames(bytes(tx[start:])) if m.command == "F"]
    assert 19 <= len(msgs) <= 21  # 10 Hz
    m = msgs[-1]
    assert list(m.lambda_q14) == [1 << 14] * 6 and m.rotor == 0  # disarmed: reset
    assert m.state & STATE_RC_ON and not m.state & STATE_SERIAL_ON
    rig.usart0_write(build_frame("f", interval=10, adapt=1))
    rig.run_for(0.2)
    assert ftc.serial_on and ftc.status & STATE_ENABLED
    # the budget: 34 bytes per frame at 10 Hz, under 6 % of the 57,600-baud line
    per_s = frame_length(spec_for("F").size) * 10
    assert per_s == 340 and per_s < 0.06 * BAUD_NOMINAL / 10


def test_rc_switch_channel_turns_adaptation_off_and_on(tmp_path):
    values = eeprom.defaults(eeprom.CONTROLLER_ADAPTIVE).as_dict()
    values["ch_adaptive"] = 6
    rig = _rig(tmp_path, eeprom.make_image(eeprom.Settings(values)))
    rig.set_rc_channels([0, 0, -1000, 0, -1000, -1000, -1000])
    rig.run_for(BOOT_S)
    assert rig.fw.settings.ch_adaptive == 6 and not rig.fw.eeprom_defaults
    assert not rig.fw.ftc.rc_on and not rig.fw.ftc.status & STATE_ENABLED
    rig.set_rc_channels([0, 0, -1000, 0, -1000, -1000, 1000])
    rig.run_for(0.2)
    assert rig.fw.ftc.rc_on and rig.fw.ftc.status & STATE_ENABLED


def test_the_ftc_status_message_round_trips():
    ftc = Ftc()
    _run_ftc(ftc, 40)
    fields = ftc.telemetry()
    dec = FrameDecoder()
    (frame,) = dec.feed(build_frame("F", fields))
    m = parse_frame(frame, "from_fc")
    assert {k: (list(v) if k == "lambda_q14" else v) for k, v in m.fields.items()
            if not k.startswith("_")} == fields  # fmt: skip


# --- fcemu fly --controller ------------------------------------------------------------


def test_fly_refuses_an_unknown_controller(capsys, tmp_path):
    rc = fcemu_main(["fly", "--scenario", "hover", "--controller", "lqr", "--out", str(tmp_path)])
    assert rc != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--controller must be one of" in err[0]


def _fly(controller: str, seconds: float) -> tuple[dict, list, list]:
    from emulator.testbed.flight import runner
    from emulator.testbed.flight.backend import RigBackend
    from emulator.testbed.flight.scenarios import get

    be = RigBackend(seed=2, controller=controller)
    mixers: list[tuple[int, ...]] = []
    outs: list = []

    def hook(_cycle, _inputs, state, _outputs, _next) -> None:
        mixers.append(tuple(getattr(state, n) for n in MIX_FIELDS))
        fw = be.rig.fw
        if fw.modes.in_air:
            outs.append(fw.adaptive_out)

    be.on_law_step(hook)
    try:
        res = runner.fly(be, get("hover"), seconds=seconds, seed=2)
    finally:
        be.close()
    return res.summary, mixers, outs


@pytest.mark.slow
def test_controller_choice_reaches_the_flown_mixer_and_the_gate():
    seconds = 9.0  # boot 3 s, arm, take-off: about 4 s in the air
    base, mix_b, out_b = _fly("baseline", seconds)
    assert base["controller"] == "baseline" and out_b and all(o is None for o in out_b)
    assert set(mix_b) == {tuple(LC.MIXERS[:24])}
    frozen, mix_f, out_f = _fly("adaptive-frozen", seconds)
    assert frozen["controller"] == "adaptive-frozen" and out_f
    # in the air, adaptation off: every estimate stays exactly 1, nothing adapts
    for o in out_f:
        assert [getattr(o, f"lam_q14_{i + 1}") for i in range(6)] == [1 << 14] * 6
        assert not o.flags & AFLAG_ADAPTED
    ada, mix_a, out_a = _fly("adaptive", seconds)
    assert ada["controller"] == "adaptive"
    assert any(o.flags & AFLAG_ADAPTED for o in out_a)
    assert any(m != tuple(LC.MIXERS[:24]) for m in mix_a)  # 3.42 from the estimates flies
    assert not ada["crashed"]


def test_the_stick_scaling_settings_are_what_the_law_flies():
    import math

    from firmware import law_constants as LC

    full_q12 = (LC.STICK_FULL * LC.STICK_TO_ANGLE_Q12) >> LC.STICK_TO_ANGLE_Q12_SHIFT
    assert eeprom.LAW_COMPILED["stick_angle_cdeg"] == round(math.degrees(full_q12 / 4096) * 100)
    yaw_q12 = (LC.STICK_FULL * LC.STICK_TO_YAW_RATE_Q12) >> LC.STICK_TO_YAW_RATE_Q12_SHIFT
    assert eeprom.LAW_COMPILED["stick_yaw_rate_cdeg_s"] == round(math.degrees(yaw_q12 / 4096) * 100)


# --- the live adaptive settings -----------------------------------------------------------


def _hover_frame(ftc: Ftc) -> int:
    """One adapted frame of ``ftc`` from a state with a rotor's deficit held in h(e): the
    change of rotor 3's estimate, Q16 (the unit's step 3.41 for the same inputs)."""
    from firmware.law.adaptive_structs import AdaptiveInputs

    st = adaptive_reset()
    st.frame = 1
    st.he_k, st.he_uk, st.he_un = 2, -900, 150
    for i in range(6):
        setattr(st, f"ulag_{i + 1}", HOVER_W2_Q4 * 10 >> 9)
    inp = AdaptiveInputs(wdot_q8=-2511, armed=1, in_air=1, enabled=1)
    for i in range(6):
        setattr(inp, f"u_q4_{i + 1}", HOVER_W2_Q4 * 10)
    _, new = adaptive_step(inp, st, ftc.table)
    return new.lam_q16_3 - st.lam_q16_3


def test_an_s_write_makes_the_adaptive_settings_live_and_a_refused_one_keeps_them(tmp_path):
    """Over the wire ('s', motors stopped): gamma 4/s, eps 300 RU, clamps 0.1..1.8 and
    abandonment 0.2 become the unit's table at once; the same frame then steps twice as far
    as with the factory gamma 2/s. A write breaking a rule is refused with its reason ('S')
    and the table stays."""
    rig = _rig()
    tx = bytearray()
    rig.on_usart0_tx(tx.append)
    rig.run_for(BOOT_S)
    ftc = rig.fw.ftc
    assert ftc.table == factory_table()
    factory_step = _hover_frame(ftc)
    values = rig.fw.settings.as_dict()
    values.update(
        ada_gamma_q8=1024,
        ada_eps_ru=300,
        ada_lambda_min_q14=1638,
        ada_lambda_max_q14=29491,
        ada_abandon_q14=3277,
    )
    rig.usart0_write(build_frame("s", values))
    rig.run_for(0.5)
    assert rig.fw.settings.ada_gamma_q8 == 1024
    assert ftc.table == adaptive_table(1024, 300, 1638, 29491, 3277)
    assert (ftc.table.tg, ftc.table.tg_shift, ftc.table.lambda_min_q16) == (8192, 14, 4 * 1638)
    step = _hover_frame(ftc)
    assert factory_step < 0 and abs(step - 2 * factory_step) <= 1
    start = len(tx)
    bad = dict(values, ada_abandon_q14=1000)  # below the lower clamp 1638: never abandoned
    rig.usart0_write(build_frame("s", bad))
    rig.run_for(0.3)
    answers = [m for m in _frames(bytes(tx[start:])) if m.command == "S"]
    assert answers and answers[-1].reason.strip() == "abandon not above min"
    assert eeprom.SETTINGS_FIELDS[answers[-1].field] == "ada_abandon_q14"
    assert ftc.table == adaptive_table(1024, 300, 1638, 29491, 3277)  # unchanged


def test_a_table_other_than_the_factory_one_is_charged_the_c_twins_extra_cycles():
    """The factory table (also with another abandonment threshold, which 3.41 does not
    read) costs what the compiled unit did; any other pays ADAPTIVE_OTHER_TABLE_EXTRA_CYCLES."""
    from firmware import costs

    ftc = Ftc()
    assert ftc.extra_cycles == 0
    for changes, extra in (
        ({}, 0),
        ({"ada_abandon_q14": 3000}, 0),
        ({"ada_gamma_q8": 256}, costs.ADAPTIVE_OTHER_TABLE_EXTRA_CYCLES),
        ({"ada_eps_ru": 700}, costs.ADAPTIVE_OTHER_TABLE_EXTRA_CYCLES),
        ({"ada_lambda_max_q14": 20000}, costs.ADAPTIVE_OTHER_TABLE_EXTRA_CYCLES),
    ):
        ftc.apply_settings(eeprom.Settings({**SETTINGS_DEFAULTS, **changes}))
        assert ftc.extra_cycles == extra, changes

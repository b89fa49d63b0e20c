"""The adaptive law with a reversible rotor (NOT THE HARDWARE, plant configuration (b)).

Fast: the glue's decision and signed mixing (``firmware.law.ftc``), and its setpoint map
against ``law_step``'s. The flights (marked slow, as tests/test_fly_closed_loop.py) check
the issue-16 criteria the trials meet (docs/control.md, "Reversible rotor and arm drop:
the criteria, measured"); the ones they do not meet are recorded there, not here.
"""

from __future__ import annotations

import random

import numpy as np
import pytest

from firmware import adaptive_constants as A
from firmware import law_constants as LC
from firmware.law.adaptive_structs import AdaptiveOutputs, FtcInputs
from firmware.law.ftc import (
    REV_MIX_FIELDS,
    battery_q14,
    ftc_frame,
    ftc_publish,
    ftc_reset,
    opposite_rotor,
    setpoint_of,
)
from firmware.law.step import MIX_FIELDS, law_reset, law_step
from firmware.law.structs import LawInputs


def _outputs(lam_q14: list[int], mixer: int = 1) -> AdaptiveOutputs:
    out = AdaptiveOutputs()
    for i, v in enumerate(lam_q14):
        setattr(out, f"lam_q14_{i + 1}", v)
    for n, name in enumerate(MIX_FIELDS):  # MIXERS[1]: propeller 1 abandoned
        setattr(out, name, LC.MIXERS[mixer * 24 + n])
    return out


def test_the_rotor_opposite_a_failing_one_goes_signed_below_the_threshold_only():
    fs = ftc_reset()
    fs.rev_rotor = 4
    below = A.REVERSE_BELOW_Q14 - 1
    ls, nfs = ftc_publish(_outputs([below, 16384, 16384, 16384, 16384, 16384]), law_reset(), fs)
    assert nfs.rev_on == 1
    assert [getattr(ls, f"mix_4_{j}") for j in range(4)] == [0, 0, 0, 0]  # law_step skips it
    assert [getattr(nfs, n) for n in REV_MIX_FIELDS] == [LC.MIXERS[24 + 12 + j] for j in range(4)]
    at = [A.REVERSE_BELOW_Q14] + [below] * 5  # only the opposite rotor's estimate counts
    ls, nfs = ftc_publish(_outputs(at), law_reset(), fs)
    assert nfs.rev_on == 0 and [getattr(nfs, n) for n in REV_MIX_FIELDS] == [0] * 4
    assert all(getattr(ls, n) == LC.MIXERS[24 + k] for k, n in enumerate(MIX_FIELDS))
    fs.rev_rotor = 0  # the hardware: never
    assert ftc_publish(_outputs([0] * 6), law_reset(), fs)[1].rev_on == 0
    assert [opposite_rotor(n) for n in range(1, 7)] == [4, 5, 6, 1, 2, 3]


def test_a_signed_command_reverses_the_rotor_and_reaches_the_unit():
    fs = ftc_reset()
    fs.rev_on, fs.rev_rotor = 1, 4
    fs.rev_m0, fs.rev_m1, fs.rev_m2, fs.rev_m3 = (LC.MIXERS[24 + 12 + j] for j in range(4))
    # hover collective (rotor 4 carries none with rotor 1 abandoned) and a pitch demand
    # either way: rotor 4 pushes one way for one and the other way for the other
    dirs = []
    for qdot in (-3000, 3000):
        inp = FtcInputs(armed=1, in_air=1, rc_ok=1, ch_adaptive=255, rev_rotor=4)
        inp.cmd_az_q8, inp.cmd_qdot_q8, inp.battery_mv = -2511, qdot, 15000
        for i in range(6):
            setattr(inp, f"w2_q4_{i + 1}", 3_000_000)
        ada, st = ftc_frame(inp, fs)
        assert st.rev_sp >= LC.SP_MIN_RUNNING and (ada.u_q4_4 < 0) == (st.rev_dir == 1)
        assert ada.u_q4_1 == 3_000_000  # the others are the law's
        assert ada.saturated == 0
        dirs.append(st.rev_dir)
    assert sorted(dirs) == [0, 1]
    inp.cmd_qdot_q8 = 32767  # beyond what the rotor can give: clipped, counts as saturated
    ada, st = ftc_frame(inp, fs)
    assert st.rev_sat == 1 and ada.saturated == 1 and abs(ada.u_q4_4) == LC.WSQ_MAX_Q4


def test_the_glue_setpoint_map_is_law_steps():
    """``setpoint_of`` gives, for each rotor's w2, exactly the setpoint ``law_step`` sends."""
    rng = random.Random(7)
    st = law_reset()
    n = 0
    for _ in range(300):
        inp = LawInputs(
            motors_running=1,
            in_air=1,
            stick_throttle=rng.randint(0, 1000),
            stick_roll=rng.randint(-1000, 1000),
            stick_pitch=rng.randint(-1000, 1000),
            gyro_yaw=rng.randint(-3000, 3000),
            battery_mv=rng.choice((0, 11000, 12000, 14800, 16500, 18000)),
        )
        out, st = law_step(inp, st)
        b = battery_q14(inp.battery_mv)
        for i in range(6):
            assert setpoint_of(getattr(out, f"w2_q4_{i + 1}"), b)[0] == getattr(
                out, f"motor{i + 1}"
            )
            n += 1
    assert n == 1800


def test_a_board_refuses_a_reversible_rotor_it_does_not_have():
    from firmware import main as fw_main

    with pytest.raises(ValueError, match="reversible_rotor must be 0..6"):
        fw_main.Firmware(None, fw_main.BuildOptions(reversible_rotor=7))


# --- flights (slow) -------------------------------------------------------------------
def _fly(name: str):
    from emulator.testbed.flight import backend, runner
    from emulator.testbed.flight.scenarios import get

    sc = get(name)
    kw = {"params": backend.plant_params(sc)} if sc.reversible_rotor else {}
    be = backend.RigBackend(seed=0, controller=sc.controller, **kw)
    try:
        res = runner.fly(be, sc, seed=0)
    finally:
        be.close()
    return res


def _position_error_at_end_m(res) -> float:
    tr = res.trajectory
    return float(np.linalg.norm(tr["pos_ned_m"][-1] - tr["target_ned_m"][-1]))


@pytest.fixture(scope="module")
def prop1_reversible():
    return _fly("fail-prop1-reversible-adaptive")


@pytest.mark.slow
def test_prop1_lost_the_reversible_rotor_4_reverses_and_the_vehicle_holds(prop1_reversible):
    """fail-prop1-reversible, adaptive, seed 0: rotor 4 runs in reverse (the only rotor that
    does), no crash, rotor 1 identified within 0.5 s, position within 0.5 m at t = 10 s
    (measured at bcf0ec1: 0.14 s, 0.02 m). Its tilt (31.4 deg) and estimates do not meet
    the issue (docs/control.md, "Reversible rotor and arm drop: the criteria, measured")."""
    res = prop1_reversible
    s = res.summary
    trial = res.trajectory["t_s"] >= res.scenario.trial_start_s + 1.0
    assert np.any(res.trajectory["rotor_rad_s"][trial, 3] < -50.0)  # reverse, not a stop
    assert np.all(res.trajectory["rotor_rad_s"][:, [0, 1, 2, 4, 5]] >= 0.0)
    assert not s["crashed"]
    assert s["identified_rotor"] == 1 and s["identified_at_s"] <= 0.5
    assert _position_error_at_end_m(res) < 0.5


@pytest.mark.slow
def test_prop2_lost_the_reversible_rotor_5_brings_the_vehicle_back_over_its_hold_point():
    """fail-prop2-reversible, adaptive, seed 0: no crash, horizontal position within 0.5 m
    at t = 10 s (0.10 m, 0.05-0.22 over seeds 0-4: scripts/criteria_table.py). Its height
    at that instant is the marginal part (seed 0: 0.5 m above the hold height while the
    mixer drops rotor 2 again; docs/control.md), and its tilt (32-36 deg) and estimates
    do not meet the issue."""
    res = _fly("fail-prop2-reversible-adaptive")
    assert not res.summary["crashed"]
    tr = res.trajectory
    err = tr["pos_ned_m"][-1] - tr["target_ned_m"][-1]
    assert float(np.hypot(err[0], err[1])) < 0.5


@pytest.mark.slow
@pytest.mark.parametrize("name", ["fail-prop1-armdrop-adaptive", "fail-prop2-armdrop-adaptive"])
def test_an_arm_drop_is_held_within_30_deg_and_half_a_metre(name):
    """Arm drop (c), adaptive, seed 0: no crash, tilt below 30 deg, position within 0.5 m at
    t = 10 s (measured at bcf0ec1: 22.3 / 21.0 deg, 0.01 / 0.02 m)."""
    res = _fly(name)
    assert not res.summary["crashed"]
    assert res.summary["max_tilt_deg"] < 30.0
    assert _position_error_at_end_m(res) < 0.5

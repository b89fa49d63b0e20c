"""The scripted pilot produces the firmware's stick commands and a sane timeline."""

from __future__ import annotations

import pytest

from emulator.testbed.flight import pilot
from emulator.testbed.flight.pilot import Keyframe, PilotBuilder, PilotTimeline, Sticks
from firmware import modes, rc
from protocol.messages import SETTINGS_DEFAULTS


def test_pilot_constants_agree_with_the_firmware():
    assert pilot.STICK_FULL == rc.STICK_MAX
    assert pilot.ARM_HOLD_S * 1000 > modes.STICK_HOLD_MS
    assert pilot.SPIN_UP_S * 1000 > modes.STARTING_MS


def test_arm_holds_the_start_motors_command_long_enough():
    tl = PilotBuilder().hold(2.0).arm().build()
    t_arm = tl.label_times()["arm"]
    # throughout the hold the firmware's start condition is true
    for k in range(0, int(pilot.ARM_HOLD_S * 100)):
        st = tl.sticks_at(t_arm + k / 100)
        assert st.throttle < modes.THROTTLE_LOW and st.yaw < -modes.YAW_FULL
    after = tl.sticks_at(t_arm + pilot.ARM_HOLD_S + 0.01)
    assert after.yaw == 0


def test_disarm_is_throttle_low_yaw_full_right():
    tl = PilotBuilder().arm().disarm().build()
    st = tl.sticks_at(tl.label_times()["disarm"] + 0.5)
    assert st.throttle < modes.THROTTLE_LOW and st.yaw > modes.YAW_FULL


def test_ramp_starts_at_the_current_instant_not_the_last_keyframe():
    b = PilotBuilder().hold(5.0).set(throttle=600, ramp_s=2.0)
    tl = b.build()
    assert tl.sticks_at(4.9).throttle == 0
    assert tl.sticks_at(5.0).throttle == 0
    assert tl.sticks_at(6.0).throttle == 300
    assert tl.sticks_at(7.0).throttle == 600
    assert tl.sticks_at(100.0).throttle == 600


def test_channels_follow_the_settings_assignment_and_throttle_scale():
    tl = PilotTimeline(
        [Keyframe(0.0, Sticks(roll=100, pitch=-200, yaw=300, throttle=250, alt_hold=True))]
    )
    ch = tl.channels_at(0.0)
    s = SETTINGS_DEFAULTS
    assert ch[s["ch_roll"]] == 100
    assert ch[s["ch_pitch"]] == -200
    assert ch[s["ch_yaw"]] == 300
    # the firmware's throttle() maps stick -1000..1000 to 0..1000
    assert (ch[s["ch_throttle"]] + rc.STICK_MAX) >> 1 == 250
    assert ch[s["ch_alt_hold"]] == pilot.SWITCH_ON
    assert ch[s["ch_pos_hold"]] == pilot.SWITCH_OFF
    assert len(ch) == rc.N_CHANNELS


def test_out_of_range_sticks_and_unordered_keyframes_are_refused():
    with pytest.raises(ValueError, match="roll"):
        Sticks(roll=1001)
    with pytest.raises(ValueError, match="throttle"):
        Sticks(throttle=-1)
    with pytest.raises(ValueError, match="order"):
        PilotTimeline([Keyframe(1.0, Sticks()), Keyframe(0.5, Sticks())])


def test_pilot_sticks_follow_the_timeline_on_the_cycle_clock():
    from emulator.testbed.flight.pilot import PilotSticks

    tl = PilotBuilder().hold(1.0).set(throttle=800).build()
    src = PilotSticks(tl, 20_000_000)
    s = SETTINGS_DEFAULTS
    assert src.channels_at_cycle(19_999_999)[s["ch_throttle"]] == -1000
    assert src.channels_at_cycle(20_000_000)[s["ch_throttle"]] == 600

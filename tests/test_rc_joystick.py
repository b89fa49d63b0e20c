"""`fcgs rc --joystick`: the evdev mapping of gamepad axes and buttons to sticks.

The machine has no /dev/input, so the mapping is tested on the events themselves
(the codes of linux/input-event-codes.h); opening a device needs python-evdev.
"""

from __future__ import annotations

from ground_station import joystick as js

PAD = {
    js.ABS_X: js.AxisRange(-32768, 32767, 128),
    js.ABS_Y: js.AxisRange(-32768, 32767, 128),
    js.ABS_RX: js.AxisRange(-32768, 32767, 128),
    js.ABS_RY: js.AxisRange(-32768, 32767, 128),
}


def test_axes_map_to_sticks_with_up_meaning_more_throttle_and_nose_up():
    m = js.Mapping(PAD)
    assert m.sticks.throttle == 50.0  # a self-centring throttle stick rests at mid
    m.event(js.EV_ABS, js.ABS_Y, -32768)  # left stick fully up
    m.event(js.EV_ABS, js.ABS_X, 32767)  # left stick right
    m.event(js.EV_ABS, js.ABS_RX, -32768)  # right stick left
    m.event(js.EV_ABS, js.ABS_RY, -32768)  # right stick up
    s = m.sticks
    assert (s.throttle, s.yaw, s.roll, s.pitch) == (100.0, 100.0, -100.0, 100.0)
    m.event(js.EV_ABS, js.ABS_RX, 60)  # inside the flat zone: centred
    assert abs(m.sticks.roll) < 0.01


def test_buttons_give_the_stick_commands_and_toggle_the_holds():
    m = js.Mapping(PAD)
    assert m.event(js.EV_KEY, js.BTN_SOUTH, 1) == "arm"
    assert m.event(js.EV_KEY, js.BTN_SOUTH, 0) is None  # release
    assert m.event(js.EV_KEY, js.BTN_EAST, 1) == "disarm"
    m.event(js.EV_KEY, js.BTN_NORTH, 1)
    m.event(js.EV_KEY, js.BTN_WEST, 1)
    assert m.sticks.alt_hold and m.sticks.pos_hold
    m.event(js.EV_KEY, js.BTN_NORTH, 1)
    assert not m.sticks.alt_hold


def test_a_missing_device_is_one_line(tmp_path):
    import subprocess
    import sys

    res = subprocess.run(
        [sys.executable, "-m", "ground_station", "rc", "/dev/null", "--joystick",
         str(tmp_path / "event9")],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert res.returncode == 1 and res.stderr.count("\n") == 1, res.stderr
    assert "--joystick needs python-evdev" in res.stderr or "cannot open" in res.stderr

"""The battery limit (thesis 5.2.2 "warnings and/or limits"): a latched, in-air-only
descent below ``cells x BATTERY_LIMIT_MV_PER_CELL``, and the ``low-battery-air`` flight.

The bounds come from the firmware's own constants: the limit's filter is
``LOW_BATTERY_MS``, the descent 0.25 m/s (``FALLBACK_SINK_THROTTLE`` /
``LIMIT_SINK_MM_PER_MS_SHIFT``), the touchdown rule two windows of
``FALLBACK_TOUCHDOWN_MS``; 3.0 V per cell is the damage level of 5.2.2.
"""

from __future__ import annotations

import pytest

from firmware import eeprom, modes

LIMIT_MV = 4 * modes.BATTERY_LIMIT_MV_PER_CELL


class _Clock:
    """A settable millisecond counter in place of firmware.timing.Timing."""

    def __init__(self) -> None:
        self.ms = 0

    def stopwatch_start(self) -> int:
        return self.ms

    def stopwatch_ms(self, start: int) -> int:
        return (self.ms - start) & 0xFFFF


def _run(m: modes.Modes, clock: _Clock, ms: int, **kw) -> None:
    args = dict(
        rc_ok=True, throttle=0, yaw=0, battery_mv=16000, cells=4, settings=eeprom.defaults()
    )
    args.update(kw)
    end = clock.ms + ms
    while clock.ms < end:
        clock.ms += 8
        m.step(**args)


def _airborne(clock: _Clock) -> modes.Modes:
    m = modes.Modes(clock)
    _run(m, clock, 1100, yaw=-1000)  # start held
    _run(m, clock, 600)  # starting -> running
    _run(m, clock, 1000, throttle=600)  # in the air by the throttle
    assert m.mode == modes.MODE_RUNNING and m.in_air
    return m


def test_limit_needs_one_second_below_it_in_the_air_then_latches_until_the_motors_stop():
    clock = _Clock()
    m = _airborne(clock)
    _run(m, clock, modes.LOW_BATTERY_MS - 16, throttle=600, battery_mv=LIMIT_MV - 1)
    assert not m.battery_limit and m.low_battery is False  # both filters still running
    _run(m, clock, 32, throttle=600, battery_mv=LIMIT_MV - 1)
    assert m.battery_limit and m.low_battery
    # the voltage recovers as the current falls: the limit stays
    _run(m, clock, 3000, throttle=600, battery_mv=16000)
    assert m.battery_limit and not m.low_battery
    # on the ground (throttle down 2 s), stop command: motors stop, limit cleared
    _run(m, clock, modes.ON_GROUND_MS + 16, throttle=0)
    _run(m, clock, 1100, throttle=0, yaw=1000)
    _run(m, clock, 300)
    assert m.mode == modes.MODE_INHIBITED and not m.battery_limit


def test_a_brief_sag_below_the_limit_does_not_trip_it():
    clock = _Clock()
    m = _airborne(clock)
    for _ in range(5):  # 0.5 s sags (a climb), 0.5 s recovered
        _run(m, clock, 500, throttle=600, battery_mv=LIMIT_MV - 200)
        _run(m, clock, 500, throttle=600, battery_mv=LIMIT_MV + 200)
    assert not m.battery_limit


def test_on_the_ground_the_limit_never_trips_but_a_start_is_refused_below_it():
    clock = _Clock()
    m = modes.Modes(clock)
    _run(m, clock, 3000, yaw=-1000, battery_mv=LIMIT_MV - 1)  # start held 3 s
    assert m.mode == modes.MODE_INHIBITED and not m.battery_limit
    assert m.limit_start_refused >= 2  # refused, and refused again after a new hold
    _run(m, clock, 1100, yaw=-1000, battery_mv=LIMIT_MV)  # at the limit: accepted
    assert m.mode in (modes.MODE_STARTING, modes.MODE_RUNNING)
    _run(m, clock, 600, battery_mv=LIMIT_MV - 1)
    _run(m, clock, 3000, throttle=200, battery_mv=LIMIT_MV - 1)  # running, not in the air
    assert m.mode == modes.MODE_RUNNING and not m.in_air and not m.battery_limit


def test_under_the_limit_no_vision_take_off_is_accepted_and_the_height_target_sinks():
    clock = _Clock()
    m = _airborne(clock)
    _run(m, clock, 1100, throttle=600, battery_mv=LIMIT_MV - 1)
    assert m.battery_limit
    hover_d = -1250  # 1.25 m up, mm down
    m.vision_step(True, 1, hover_d, hover_d, 0, 600, 1250)  # first valid frame: starts
    assert m.limit_target_d_mm(hover_d) == hover_d
    for _ in range(128):  # one second, 7.8 ms frames (8 ms here)
        clock.ms += 8
        m.step(True, 600, 0, LIMIT_MV - 1, 4, eeprom.defaults())
        m.vision_step(True, 1, hover_d, hover_d, 0, 600, 1250)
    sunk = m.limit_target_d_mm(hover_d) - hover_d
    assert sunk == (128 * 8) >> modes.LIMIT_SINK_MM_PER_MS_SHIFT  # 256 mm in 1.024 s
    # the vision computer's own, lower target still wins
    assert m.limit_target_d_mm(hover_d + 1000) == hover_d + 1000
    # the touchdown, then a take-off bit: refused
    for _ in range(3 * modes.FALLBACK_TOUCHDOWN_MS // 8 + 2):
        clock.ms += 8
        m.step(True, 600, 0, LIMIT_MV - 1, 4, eeprom.defaults())
        m.vision_step(True, 1, 0, 0, 0, 600, 0)  # on the ground: the altitude stays 0
    assert m.limit_landed and not m.in_air
    m.vision_step(True, 1 | modes.B_TAKEOFF, 0, -1000, 0, 600, 0)
    assert not m.in_air and not m.vision_air


@pytest.mark.slow
def test_low_battery_air_warns_then_descends_lands_and_idles_before_3_volts_per_cell():
    from emulator.testbed.flight import runner
    from emulator.testbed.flight.backend import RigBackend, plant_params
    from emulator.testbed.flight.scenarios import get

    sc = get("low-battery-air")
    be = RigBackend(seed=0, sensor_noise=sc.sensor_noise, params=plant_params(sc))
    fw = be.rig.fw
    frames: list[tuple[float, int, bool, bool, bool, int, bool]] = []
    inner = fw.law_hook

    def hook(inputs, state, out, new_state) -> None:
        mo = fw.modes
        frames.append(
            (
                be.rig.mcu.cycles / 20e6,
                inputs.battery_mv,
                mo.low_battery,
                mo.battery_limit,
                mo.limit_landed,
                mo.mode,
                mo.in_air,
            )
        )
        if inner is not None:
            inner(inputs, state, out, new_state)

    fw.law_hook = hook
    try:
        res = runner.fly(be, sc, seed=0)
    finally:
        be.close()
    s = res.summary
    assert not s["crashed"], s["crash"]
    t0 = sc.trial_start_s
    warn_t = next(f[0] for f in frames if f[2])
    limit_t = next(f[0] for f in frames if f[3])
    landed_t = next(f[0] for f in frames if f[4])
    assert warn_t < limit_t, "the warning comes first"
    assert t0 < limit_t < t0 + 10.0, "the limit trips in the trial"
    # the descent: from about 1.25 m at 0.25 m/s (5 s), the touchdown rule at most two
    # windows after the feet touch
    assert landed_t - limit_t < 1.25 / 0.25 + 2 * modes.FALLBACK_TOUCHDOWN_MS / 1000 + 1.0
    # latched from the trip until the motors stop; never airborne again after landing
    after = [f for f in frames if f[0] >= limit_t and f[5] == modes.MODE_RUNNING]
    assert all(f[3] for f in after)
    assert not any(f[6] for f in frames if f[0] > landed_t)
    assert frames[-1][5] != modes.MODE_RUNNING, "the pilot stopped the motors"
    # touched down gently (the plant's truth), and before 3.0 V per cell under load
    (td,) = s["touchdowns"]
    assert td["vertical_m_s"] < 0.5 and td["horizontal_m_s"] < 0.1
    assert min(f[1] for f in frames if f[5] == modes.MODE_RUNNING) > 4 * 3000

"""The plant never raises or produces non-finite numbers, whatever the inputs do."""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import plant
from plant import sensors
from plant.params import HEXA_XL as P

GD = P.gyro_board_divider_ratio
setpoints = st.lists(st.integers(0, 255), min_size=6, max_size=6)
events = st.one_of(
    st.builds(
        plant.RotorEffectiveness,
        st.floats(0.0, 0.4),
        st.integers(1, 6),
        st.floats(0.0, 1.5),
    ),
    st.builds(
        plant.BodyAcceleration,
        st.floats(0.0, 0.4),
        st.floats(0.0, 0.3),
        st.tuples(*[st.floats(-10.0, 10.0)] * 3),
    ),
    st.builds(
        plant.AngularAcceleration,
        st.floats(0.0, 0.4),
        st.floats(0.0, 0.3),
        st.tuples(*[st.floats(-20.0, 20.0)] * 3),
    ),
    st.builds(
        plant.Wind,
        st.floats(0.0, 0.4),
        st.tuples(*[st.floats(-15.0, 15.0)] * 3),
        st.floats(0.0, 0.3),
    ),
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    start_altitude=st.sampled_from([None, 0.5, 3.0, 8.0]),
    schedule=st.lists(events, max_size=4),
    commands=st.lists(setpoints, min_size=1, max_size=5),
    bias=st.tuples(st.floats(0.0, 5.0), st.floats(0.0, 5.0)),
)
def test_random_inputs_keep_the_plant_finite_and_the_outputs_on_their_rails(
    start_altitude, schedule, commands, bias
):
    pos = None if start_altitude is None else (0.0, 0.0, -start_altitude)
    hx = plant.Hexacopter(P, seed=0, initial_position_m=pos)
    hx.set_pressure_bias(*bias)
    for e in schedule:
        hx.schedule(e)
    for k, sp in enumerate(commands):
        hx.set_motor_setpoints(sp)
        hx.advance_to(0.1 * (k + 1))
        volts = hx.sensor_volts(hx.time_s + 0.5 * hx.dt_s)
        assert all(math.isfinite(x) for x in volts)
        assert all(
            P.gyro_rail_low_v * GD - 1e-9 <= volts[ch] <= P.gyro_rail_high_v * GD + 1e-9
            for ch in (sensors.GYRO_ROLL, sensors.GYRO_PITCH, sensors.GYRO_YAW)
        )
        assert all(
            P.accel_rail_low_v <= volts[ch] <= P.accel_rail_high_v
            for ch in (sensors.ACC_X, sensors.ACC_Y, sensors.ACC_Z)
        )
        assert P.pressure_amp_rail_low_v <= volts[sensors.PRESSURE] <= P.pressure_amp_rail_high_v
        t = hx.truth
        assert all(math.isfinite(x) for x in (*t.position_m, *t.velocity_m_s, *t.euler_rad))
        assert all(w >= 0.0 for w in t.rotor_speed_rad_s)
        assert t.crashed == bool(t.crash_reason)

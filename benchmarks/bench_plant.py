"""Speed of the plant: one RK4 step, the sensor read-out, and the real-time factor.

Run: python3 -m pytest benchmarks/bench_plant.py --benchmark-enable
The real-time factor is emulated seconds per wall second at the default
1 kHz rate; it is printed and stored in the benchmark's extra_info.
"""

from __future__ import annotations

import time

import plant
from plant.dynamics import make_derivative
from plant.params import HEXA_XL, hover_rotor_speed_rad_s

W_HOVER = hover_rotor_speed_rad_s(HEXA_XL)


def hovering() -> plant.Hexacopter:
    hx = plant.Hexacopter(HEXA_XL, seed=0, initial_position_m=(0.0, 0.0, -10.0))
    hx.set_state([0.0] * 8 + [-10.0, 0.0, 0.0, 0.0], [W_HOVER] * 6)
    hx.set_motor_setpoints([125] * 6)
    hx.advance_to(0.1)
    return hx


def test_bench_plant_step_in_flight(benchmark):
    hx = hovering()
    benchmark.pedantic(hx.step, rounds=4000, iterations=1, warmup_rounds=100)
    st = benchmark.stats.stats
    for name, per_step_s in (("min", st.min), ("median", st.median)):
        benchmark.extra_info[f"real_time_factor_at_1kHz_{name}"] = hx.dt_s / per_step_s
        print(
            f"\nplant step in flight ({name}): {per_step_s * 1e6:.1f} us"
            f" -> {hx.dt_s / per_step_s:.1f}x real time"
        )


def test_bench_plant_step_resting_on_ground(benchmark):
    hx = plant.Hexacopter(HEXA_XL, seed=0)
    hx.advance_to(0.1)
    benchmark.pedantic(hx.step, rounds=4000, iterations=1, warmup_rounds=100)
    benchmark.extra_info["real_time_factor_at_1kHz"] = hx.dt_s / benchmark.stats.stats.median


def test_bench_sensor_volts(benchmark):
    hx = hovering()
    t = hx.time_s + 0.4 * hx.dt_s
    benchmark.pedantic(hx.sensor_volts, args=(t,), rounds=20000, iterations=1, warmup_rounds=100)


def test_bench_derivative(benchmark):
    hx = hovering()
    f = make_derivative(HEXA_XL)
    args = (list(hx._s), list(hx._om), list(hx._omd), list(hx._h))
    benchmark.pedantic(f, args=args, rounds=20000, iterations=1, warmup_rounds=100)


def test_bench_one_emulated_second_with_adc_sampling(benchmark):
    """What the rig does: 1000 plant steps and 10,000 sensor reads per emulated second."""
    hx = hovering()

    def one_second():
        for _ in range(1000):
            hx.step()
            t0 = hx.time_s
            for k in range(10):
                hx.sensor_volts(t0 + k * 1e-4)

    benchmark.pedantic(one_second, rounds=3, iterations=1)
    st = benchmark.stats.stats
    benchmark.extra_info["real_time_factor_min"] = 1.0 / st.min
    benchmark.extra_info["real_time_factor_median"] = 1.0 / st.median
    print(
        f"\nplant + 10 kHz sensor reads: {1.0 / st.min:.1f}x real time (best of 3),"
        f" {1.0 / st.median:.1f}x (median) at {time.strftime('%H:%M')}"
    )


def test_bench_sensor_volts_one_channel(benchmark):
    """What the rig's ADC does per conversion: one channel (plant.sensors.Sensors.volts)."""
    hx = hovering()
    t = hx.time_s + 0.4 * hx.dt_s
    read = hx.sensors.volts
    benchmark.pedantic(read, args=(7, t), rounds=20000, iterations=1, warmup_rounds=100)

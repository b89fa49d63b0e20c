"""The generated integer law flies the check model (firmware.design.checksim) in closed loop.

These are design-verification flights on a minimal rigid-body model with the
plant's parameters and sensor noise, not the plant itself (the full closed loop
through the emulator is the flight command's business).
"""

from __future__ import annotations

import math

import numpy as np

from firmware.design.checksim import CheckSim, Pilot, takeoff_then
from firmware.law import FLAG_RANGE, FLAG_TOP, LawInputs, law_reset, law_step

FRAME_HZ = 128
G = 9.80665


def fly(pilot: Pilot, seconds: float, event=None, seed: int = 3) -> np.ndarray:
    """Columns: t, pos n e d, vel n e d, roll pitch yaw (deg), flags."""
    sim = CheckSim(seed=seed)
    st = law_reset()
    rows = []
    for k in range(int(seconds * FRAME_HZ)):
        t = k / FRAME_HZ
        if event is not None:
            event(t, sim)
        fields = sim.sensor_inputs()
        fields.update(pilot(t, sim))
        out, st = law_step(LawInputs(**fields), st)
        sim.step([out.motor1, out.motor2, out.motor3, out.motor4, out.motor5, out.motor6])
        rows.append((t, *sim.pos, *sim.vel, *np.degrees(sim.att), out.flags))
    return np.array(rows)


def at(log: np.ndarray, t0: float, t1: float = 1e9) -> np.ndarray:
    return log[(log[:, 0] >= t0) & (log[:, 0] < t1)]


def altitude_hold(t: float, sim: CheckSim) -> dict[str, int]:
    return {"stick_throttle": 560 if t < 2.5 else 500, "alt_hold": int(t >= 2.5)}


def position_hold(t: float, sim: CheckSim) -> dict[str, int]:
    return {"pos_valid": 1, "target_d_mm": -2000, **sim.truth_position_mm()}


def test_hover_in_altitude_hold_with_sensor_noise_stays_level_and_at_altitude():
    log = fly(takeoff_then(altitude_hold), 40.0)
    steady = at(log, 8.0)
    tilt = np.hypot(steady[:, 7], steady[:, 8])
    assert tilt.max() < 2.0
    alt = -steady[:, 3]
    assert alt.max() - alt.min() < 0.4 and alt.min() > 0.5
    assert abs(alt[-1] - alt[0]) < 0.2
    assert not np.any(steady[:, 10].astype(int) & (FLAG_RANGE | FLAG_TOP))


def transit(lateral_mm_s: int, vertical_mm_s: int) -> Pilot:
    def pilot(t: float, sim: CheckSim) -> dict[str, int]:
        cmd = position_hold(t, sim)
        if t >= 5.0:
            cmd.update(
                target_n_mm=4000,
                target_e_mm=2000,
                target_d_mm=-3000,
                transit_xy_mm_s=lateral_mm_s,
                transit_z_mm_s=vertical_mm_s,
            )
        return cmd

    return takeoff_then(pilot)


def arrival_time(log: np.ndarray, radius_m: float = 0.2) -> float:
    err = np.sqrt((log[:, 1] - 4) ** 2 + (log[:, 2] - 2) ** 2 + (log[:, 3] + 3) ** 2)
    inside = err < radius_m
    # first time after which it stays inside
    last_out = np.nonzero(~inside)[0]
    return float(log[last_out[-1] + 1, 0]) if len(last_out) < len(log) else math.inf


def test_transit_of_figure_6_17_flies_at_the_speeds_set_by_error_saturation():
    log = fly(transit(1000, 500), 20.0)
    moving = at(log, 5.5, 7.5)
    north_speed, up_speed = moving[:, 4].max(), -moving[:, 6].min()
    assert 0.9 < north_speed < 1.3
    assert 0.4 < up_speed < 0.65
    assert arrival_time(log) < 13.0
    end = log[-1]
    assert math.dist(end[1:4], (4.0, 2.0, -3.0)) < 0.05


def test_faster_transit_of_figure_6_18_arrives_sooner():
    slow, fast = fly(transit(1000, 500), 16.0), fly(transit(2850, 1000), 16.0)
    assert at(fast, 5.5, 8)[:, 4].max() > at(slow, 5.5, 8)[:, 4].max() + 0.5
    assert arrival_time(fast) < arrival_time(slow)


def test_sustained_half_g_along_x_is_rejected_by_position_hold_excursion_pinned():
    def push(t: float, sim: CheckSim) -> None:
        if t >= 5.0:
            sim.dist_acc_body[0] = 0.5 * G

    log = fly(takeoff_then(position_hold), 30.0, event=push)
    excursion = at(log, 5.0)[:, 1].max()
    # regression pin, not a derived bound: 2.92 m measured on this check model
    # (18 December 2026); the band catches a loop that no longer reacts or reacts wrongly
    assert 1.0 < excursion < 4.0
    assert abs(log[-1, 1]) < 0.3  # and came back
    # Holding still against a body-x push D = m g / 2 needs, from the balance of
    # thrust, push and weight in the earth frame (the push tilts with the body),
    # sin(pitch) = D / (m g): pitch = asin(0.5) = 30 deg, not atan(0.5).
    assert abs(abs(log[-1, 8]) - math.degrees(math.asin(0.5))) < 1.0


def test_roll_acceleration_disturbance_of_figure_6_13_settles():
    def push(t: float, sim: CheckSim) -> None:
        if t >= 5.0:
            sim.dist_ang[0] = math.radians(20)

    log = fly(takeoff_then(altitude_hold), 12.0, event=push)
    assert np.abs(at(log, 5.0)[:, 7]).max() < 1.0
    assert np.abs(at(log, 8.0)[:, 7]).max() < 0.25


def test_yaw_acceleration_disturbance_of_figure_6_15_settles():
    def push(t: float, sim: CheckSim) -> None:
        if t >= 5.0:
            sim.dist_ang[2] = math.radians(5)

    log = fly(takeoff_then(altitude_hold), 25.0, event=push)
    yaw = at(log, 5.0)[:, 9]
    assert np.abs(yaw).max() < 3.0
    assert np.abs(at(log, 20.0)[:, 9]).max() < 0.5

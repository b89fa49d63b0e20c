"""Summary figures measured on synthetic trajectories whose answers are known by construction."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from emulator.testbed.flight import summary
from emulator.testbed.flight.plots import plot_trials
from emulator.testbed.flight.scenarios import SettleSpec, get
from emulator.testbed.flight.summary import (
    RunCounters,
    error_signal,
    format_summary,
    json_ready,
    settling_time_s,
    summarize,
    tilt_deg,
)


def _traj(t: np.ndarray, roll_deg: np.ndarray, north: np.ndarray, target=True) -> dict:
    n = len(t)
    pos = np.zeros((n, 3))
    pos[:, 0] = north
    pos[:, 2] = -1.5
    euler = np.zeros((n, 3))
    euler[:, 0] = np.radians(roll_deg)
    tgt = np.tile([0.0, 0.0, -1.5], (n, 1)) if target else np.full((n, 3), np.nan)
    return {
        "t_s": t,
        "pos_ned_m": pos,
        "vel_ned_m_s": np.zeros((n, 3)),
        "euler_rad": euler,
        "rates_rad_s": np.zeros((n, 3)),
        "motor_setpoint": np.full((n, 6), 120.0),
        "target_ned_m": tgt,
    }


def _counters() -> RunCounters:
    return RunCounters(22.5, 2.25, 0, 30000, 0.12, {})


def test_settling_time_is_from_the_event_to_the_last_exit_from_the_band():
    t = np.arange(0.0, 10.0, 0.01)
    err = np.where(t < 3.0, 1.0, 0.0)
    err[(t > 4.0) & (t < 4.5)] = 0.5  # a late excursion defines the settling time
    assert settling_time_s(t, err, 0.1, 1.0) == pytest.approx(3.5, abs=0.011)
    assert settling_time_s(t, np.zeros_like(t), 0.1, 1.0) == 0.0
    assert settling_time_s(t, np.ones_like(t), 0.1, 1.0) is None
    nan_end = np.zeros_like(t)
    nan_end[-1] = np.nan
    assert settling_time_s(t, nan_end, 0.1, 1.0) is None


def test_tilt_combines_roll_and_pitch():
    e = np.radians([[30.0, 0.0, 50.0], [0.0, -20.0, 0.0], [30.0, 40.0, 0.0]])
    got = tilt_deg(e)
    assert got[0] == pytest.approx(30.0) and got[1] == pytest.approx(20.0)
    assert got[2] == pytest.approx(
        math.degrees(math.acos(math.cos(math.radians(30)) * math.cos(math.radians(40))))
    )


def test_summary_of_a_disturbance_trial_reports_tilt_error_and_settling():
    sc = get("dist-x")
    t0 = sc.trial_start_s
    t = np.arange(0.0, sc.default_seconds, 1 / 128)
    rel = t - t0
    # displaced 0.3 m at the event, decaying with a 1 s time constant; tilt peak 12 deg
    north = np.where(rel > 1.0, 0.3 * np.exp(-(rel - 1.0)) * (rel - 1.0) * math.e, 0.0)
    roll = np.where(rel > 1.0, 12.0 * np.exp(-(rel - 1.0)), 0.0)
    s = summarize(sc, _traj(t, roll, north), _counters())
    assert s["max_tilt_deg"] == pytest.approx(12.0, abs=0.1)
    assert s["max_position_error_m"] == pytest.approx(0.3, abs=0.002)
    assert not s["crashed"]
    assert s["rtf"] == pytest.approx(10.0)
    # analytic: 0.3 e x exp(-x) <= 0.1 for the last time at x where it crosses, x > 1
    x = np.linspace(1.0, 9.0, 200001)
    last = x[np.nonzero(0.3 * math.e * x * np.exp(-x) > 0.1)[0][-1]]
    assert s["settling_s"]["horizontal"] == pytest.approx(last, abs=0.01)
    text = format_summary(s)
    assert "settling (horizontal" in text and "dist-x" in text
    json.dumps(json_ready(s), allow_nan=False)


def test_a_flip_counts_as_a_crash_and_angle_errors_are_relative_to_before_the_event():
    sc = get("fail-prop1")
    t = np.arange(0.0, sc.default_seconds, 0.01)
    roll = np.where(t > sc.trial_start_s + 1.0, 120.0, 0.0)
    s = summarize(sc, _traj(t, roll, np.zeros_like(t)), _counters())
    assert s["crashed"]
    spec = SettleSpec("roll", "roll", 1.0, 1.0)
    tr = _traj(t, np.full_like(t, 5.0), np.zeros_like(t))
    assert np.allclose(error_signal(tr, spec, sc.trial_start_s), 0.0)


def test_plot_writes_a_png(tmp_path):
    sc = get("dist-roll")
    t = np.arange(0.0, sc.default_seconds, 0.05)
    tr = _traj(t, np.sin(t), np.zeros_like(t))
    path = plot_trials([("baseline", tr, "--")], sc.trial_start_s, "test", tmp_path / "f.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _flight(sc, t: np.ndarray, height: np.ndarray, vel: np.ndarray) -> dict:
    """A trajectory that takes off from rest (height 0 at t = 0) with the given height (m)
    and NED velocity (n, 3)."""
    tr = _traj(t, np.zeros_like(t), np.zeros_like(t), target=False)
    tr["pos_ned_m"][:, 2] = -0.2 - height  # rest height 0.2 m (the cg on its legs)
    tr["vel_ned_m_s"] = vel
    return tr


def test_a_crash_reports_its_time_after_the_trial_start_and_its_cause():
    sc = get("fail-prop1")
    t0 = sc.trial_start_s
    t = np.arange(0.0, sc.default_seconds, 0.01)
    roll = np.where(t >= t0 + 2.5, 100.0, np.where(t >= t0 + 1.0, 30.0, 0.0))
    s = summarize(sc, _traj(t, roll, np.zeros_like(t)), _counters())
    assert s["crashed"]
    assert s["crash"]["after_trial_s"] == pytest.approx(2.5, abs=0.011)
    assert "tilted over past 80 deg" in s["crash"]["cause"]
    assert s["crash_after_trial_s"] == s["crash"]["after_trial_s"]
    assert s["crash_cause"] == s["crash"]["cause"]
    assert "2.50 s after the trial start: tilted over" in format_summary(s)


def test_the_plants_crash_reason_and_time_are_the_cause_when_they_come_first():
    sc = get("fail-prop1")
    t0 = sc.trial_start_s
    t = np.arange(0.0, sc.default_seconds, 0.01)
    roll = np.where(t >= t0 + 3.0, 100.0, 0.0)
    counters = RunCounters(22.5, 2.25, 0, 30000, 0.12, {
        "plant_crashed_at_s": t0 + 2.0, "crash_reason": "flip: a propeller struck the ground",
    })  # fmt: skip
    s = summarize(sc, _traj(t, roll, np.zeros_like(t)), counters, plant_crashed=True)
    assert s["crash"]["after_trial_s"] == pytest.approx(2.0)
    assert s["crash"]["cause"] == "the plant: flip: a propeller struck the ground"


def test_a_sideways_touchdown_faster_than_the_tip_speed_is_a_crash_and_a_slow_one_is_not():
    sc = get("takeoff-land")
    t0 = sc.trial_start_s
    t = np.arange(0.0, sc.default_seconds, 0.01)
    height = np.clip(np.minimum(t - 5.0, t0 + 20.0 - t), 0.0, 1.0)  # up at 5 s, down at t0+20
    for speed, crashed in ((summary.CRASH_TOUCHDOWN_HORIZONTAL_M_S * 1.2, True),
                           (summary.CRASH_TOUCHDOWN_HORIZONTAL_M_S * 0.5, False)):  # fmt: skip
        vel = np.zeros((len(t), 3))
        vel[:, 1] = speed
        vel[:, 2] = 0.4
        s = summarize(sc, _flight(sc, t, height, vel), _counters())
        assert len(s["touchdowns"]) == 1
        td = s["touchdowns"][0]
        assert td["after_trial_s"] == pytest.approx(20.0 - summary.GROUND_CONTACT_M, abs=0.02)
        assert td["horizontal_m_s"] == pytest.approx(speed)
        assert td["vertical_m_s"] == pytest.approx(0.4)
        assert s["crashed"] is crashed
        if crashed:
            assert "sideways" in s["crash"]["cause"]
            assert s["crash"]["t_s"] == pytest.approx(td["t_s"])


def test_a_trial_without_an_altitude_hold_reports_no_altitude_error():
    sc = get("takeoff-land")
    assert not sc.holds_altitude and get("hover").holds_altitude
    t = np.arange(0.0, sc.default_seconds, 0.05)
    height = np.clip(np.minimum(t - 5.0, sc.trial_start_s + 20.0 - t), 0.0, 1.0)
    s = summarize(sc, _flight(sc, t, height, np.zeros((len(t), 3))), _counters())
    assert math.isnan(s["max_altitude_error_m"]) and s["max_altitude_error_after_event_m"] is None
    assert math.isnan(s["max_position_error_m"])  # no position target either
    assert json_ready(s)["max_altitude_error_m"] is None


def test_maxima_after_the_event_exclude_a_larger_pre_event_transient():
    sc = get("dist-roll")
    t0 = sc.trial_start_s
    t = np.arange(0.0, sc.default_seconds, 0.01)
    rel = t - t0
    roll = np.where((rel >= 0.2) & (rel < 0.5), 3.0, 0.0) + np.where(rel >= 1.0, 1.0, 0.0)
    s = summarize(sc, _traj(t, roll, np.zeros_like(t)), _counters())
    assert s["event_s"] == 1.0
    assert s["max_tilt_deg"] == pytest.approx(3.0)
    assert s["max_tilt_after_event_deg"] == pytest.approx(1.0)
    assert s["max_tilt_whole_run_deg"] == pytest.approx(3.0)
    hover = summarize(get("hover"), _traj(t, roll, np.zeros_like(t)), _counters())
    assert hover["event_s"] is None and hover["max_tilt_after_event_deg"] is None


def test_settling_states_say_never_left_settled_or_not_settled_with_units():
    sc = get("dist-roll")
    t0 = sc.trial_start_s
    t = np.arange(0.0, sc.default_seconds, 0.01)
    rel = t - t0
    roll = np.where((rel >= 1.0) & (rel < 3.0), 5.0, 0.0)  # leaves the 1 deg band for 2 s
    north = np.full_like(t, 0.5)  # 0.5 m from the target to the end
    s = summarize(sc, _traj(t, roll, north), _counters())
    roll_d, hor_d = s["settling"]["roll"], s["settling"]["horizontal"]
    assert roll_d["state"] == "settled" and roll_d["unit"] == "deg"
    assert roll_d["s"] == pytest.approx(2.0, abs=0.011)
    assert hor_d["state"] == "not settled" and hor_d["s"] is None and hor_d["unit"] == "m"
    calm = summarize(sc, _traj(t, np.zeros_like(t), np.zeros_like(t)), _counters())
    assert calm["settling"]["roll"]["state"] == "never left the band"
    text = format_summary(s)
    assert "settling (roll, band 1 deg): 2.00 s after the event" in text
    assert "settling (horizontal, band 0.1 m): not settled by the end" in text
    assert "never left the band" in format_summary(calm)


def test_the_summary_states_the_boot_time_and_the_trial_seconds():
    sc = get("dist-roll")
    t = np.arange(0.0, sc.default_seconds, 0.05)
    c = RunCounters(sc.trial_start_s + 4.0, 1.0, 0, 30000, 0.12, {})
    s = summarize(sc, _traj(t, np.zeros_like(t), np.zeros_like(t)), c)
    assert s["boot_s"] == sc.trial_start_s and s["trial_seconds"] == pytest.approx(4.0)
    assert f"({sc.trial_start_s:.1f} s boot, take-off and settle + 4.0 s trial)" in format_summary(
        s
    )


def test_the_touchdown_tip_speed_is_where_the_plants_airframe_tips_over():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "touchdown_tip_speed.py"
    spec = importlib.util.spec_from_file_location("touchdown_tip_speed", path)
    assert spec is not None and spec.loader is not None
    tip = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tip)
    v = summary.CRASH_TOUCHDOWN_HORIZONTAL_M_S
    headings = [2 * math.pi * k / 12 for k in range(12)]
    assert not any(tip.flips(0.97 * v, h, 0.5) for h in headings)
    assert tip.flips(1.03 * v, 0.0, 0.5)

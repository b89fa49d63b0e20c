"""Summary figures measured on synthetic trajectories whose answers are known by construction."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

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

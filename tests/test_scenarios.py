"""The scenario registry covers the thesis's trials and `fcemu scenarios` lists it."""

from __future__ import annotations

import math

import pytest

from emulator.testbed.cli import main as fcemu_main
from emulator.testbed.flight.scenarios import G_M_S2, SCENARIOS, UnknownScenario, get


def test_every_figure_of_6_7_to_6_18_has_a_scenario():
    figures = {s.figure for s in SCENARIOS.values()}
    assert {f"6.{k}" for k in range(7, 19)} <= figures
    for name in ("hover", "attitude-steps", "takeoff-land"):
        assert name in SCENARIOS


def test_every_scenario_has_a_description_and_a_trial_start_after_arming():
    for s in SCENARIOS.values():
        assert s.description and "\n" not in s.description
        labels = s.pilot.label_times()
        assert labels["arm"] < labels["takeoff"] < s.trial_start_s
        assert s.default_seconds > s.trial_start_s


def test_trial_events_match_the_thesis_captions():
    ev = get("dist-z").events[0]
    assert ev.t_s == 1.0 and ev.axis == "z" and ev.accel_m_s2 == pytest.approx(-0.5 * G_M_S2)
    assert math.degrees(get("dist-yaw18").events[0].accel_rad_s2) == pytest.approx(18.0)
    assert get("fail-prop1").events[0].propeller == 1
    assert get("fail-prop1").events[0].effectiveness == 0.0
    partial = {e.propeller: e.effectiveness for e in get("fail-partial").events}
    assert partial == {1: 0.7, 2: 0.8, 3: 0.9, 5: 1.1, 6: 1.2}
    fast = get("transit-fast").vision
    assert fast.transit_xy_m_s == 2.85 and fast.transit_z_m_s == 1.0
    assert fast.waypoints[0].offset_ned_m == (4.0, 2.0, -1.0)


def test_unknown_scenario_names_the_known_ones():
    with pytest.raises(UnknownScenario, match="known: hover"):
        get("nope")


def test_fcemu_scenarios_lists_each_with_its_description(capsys):
    assert fcemu_main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    head, out, foot = lines[0], lines[1:-1], lines[-1]
    assert head.split()[:4] == ["name", "figure", "boot", "trial"]
    assert "'fcemu fly --seconds' counts the trial" in foot
    assert len(out) == len(SCENARIOS)
    for line, s in zip(out, SCENARIOS.values(), strict=True):
        assert line.startswith(s.name) and s.description in line
        assert f"{s.trial_start_s:6.1f} s {s.trial_s:6.1f} s" in line

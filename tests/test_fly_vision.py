"""The vision stand-in sends well-formed 'b' frames with truth quantised to the wire units."""

from __future__ import annotations

import math

import pytest

from emulator.testbed.flight.vision import (
    FLAG_POSITION,
    FLAG_TARGET,
    FLAG_VELOCITY,
    VisionComputer,
    VisionPlan,
    Waypoint,
)
from protocol.framing import ADDR_FC, FrameDecoder
from protocol.messages import parse_frame


def _decode(data: bytes):
    frames = FrameDecoder().feed(data)
    assert len(frames) == 1
    return parse_frame(frames[0])


def test_frame_carries_truth_in_millimetres_to_the_flightctrl():
    vc = VisionComputer(VisionPlan(hold_s=-100.0), trial_start_s=0.0)
    msg = _decode(vc.frame(0.0, (1.2346, -0.5, -1.5), (0.1, 0.0, -0.2), (0.0, 0.0, 0.0)))
    assert msg.command == "b" and msg.address == ADDR_FC
    assert list(msg.position_mm) == [1235, -500, -1500]
    assert list(msg.velocity_mm_s) == [100, 0, -200]
    assert msg.flags == FLAG_POSITION | FLAG_VELOCITY | FLAG_TARGET
    assert list(msg.target_mm) == [1235, -500, -1500]  # held where it was engaged


def test_before_engagement_frames_flow_but_nothing_is_valid():
    vc = VisionComputer(VisionPlan(hold_s=-4.0), trial_start_s=10.0)
    msg = _decode(vc.frame(5.0, (1.0, 2.0, -1.0), (0.1, 0.0, -0.2), (0.0, 0.0, 0.0)))
    assert msg.flags == 0
    assert list(msg.velocity_mm_s) == [0, 0, 0] and list(msg.target_mm) == [0, 0, 0]
    assert _decode(vc.frame(6.0, (1.0, 2.0, -1.0), (0, 0, 0), (0, 0, 0))).flags & FLAG_POSITION


def test_target_is_the_hold_point_then_the_waypoint_offset():
    plan = VisionPlan(hold_s=-1.0, waypoints=(Waypoint(1.0, (4.0, 2.0, -1.0)),))
    vc = VisionComputer(plan, trial_start_s=10.0)
    vc.frame(8.0, (0.0, 0.0, -1.0), (0, 0, 0), (0, 0, 0))
    assert vc.hold_point_ned_m is None
    m = _decode(vc.frame(9.0, (0.1, 0.2, -1.5), (0, 0, 0), (0, 0, 0)))
    assert m.flags & FLAG_TARGET and list(m.target_mm) == [100, 200, -1500]
    m = _decode(vc.frame(11.5, (0.3, 0.2, -1.5), (0, 0, 0), (0, 0, 0)))
    assert list(m.target_mm) == [4100, 2200, -2500]


def test_sequence_wraps_at_256_and_values_saturate_at_int16():
    vc = VisionComputer(VisionPlan(send_attitude=True), trial_start_s=0.0)
    seqs = []
    for _ in range(258):
        m = _decode(vc.frame(10.0, (40.0, -40.0, 0.0), (0, 0, 0), (math.pi, 0, -3 * math.pi)))
        seqs.append(m.sequence)
    assert seqs[255] == 255 and seqs[256] == 0
    assert list(m.position_mm) == [32767, -32768, 0]
    assert abs(m.attitude_cdeg[0]) == 18000 and abs(m.attitude_cdeg[2]) == 18000
    assert vc.frames_sent == 258


def test_rate_outside_the_plausible_range_is_refused():
    with pytest.raises(ValueError, match="rate"):
        VisionPlan(rate_hz=0.1)

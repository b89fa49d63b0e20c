"""The vision computer: engages position hold as the FlightCtrl reports it, marks stale poses
invalid, sends at most 60 'b' per second, renews 'i', and carries the estimate's age."""

from __future__ import annotations

from protocol.framing import FrameDecoder
from protocol.messages import build_frame, parse_frame
from vision.camera import CameraFrame
from vision.computer import InAirHold, VisionComputer


def _status(comp: VisionComputer, requests: int, t: float) -> None:
    comp.on_fc_bytes(
        build_frame("E", mode=2, requests=requests, altitude_setpoint_mm=0, sequence=1), t
    )


def _imu(comp: VisionComputer, frame: int, t: float) -> None:
    comp.on_fc_bytes(
        build_frame("I", frame=frame, count=2, gyro_q12=[0, 0, 0], acc_q12=[0, 0, 0]), t
    )


def _run(comp: VisionComputer, t0: float, t1: float, rate: int, imu: bool = True):
    """Frames of a still camera at 1 m and 'I' at 64 Hz from t0 to t1; the 'b' sent."""
    out = []
    k = round(t0 * rate)
    f = round(t0 * 64)
    t = t0
    while t < t1:
        t_cam, t_imu = k / rate, f / 64
        if t_cam <= t_imu:
            t = t_cam
            comp.on_camera(CameraFrame(k, round(t * 1e9), (0.0, 0.0, -1.1), (1.0, 0.0, 0.0, 0.0)))
            k += 1
        else:
            t = t_imu
            if imu:
                _imu(comp, (2 * f) & 0xFFFF, t)
            f += 1
        data = comp.poll(t)
        out += [(t, parse_frame(fr)) for fr in FrameDecoder().feed(data)]
    return out


def test_hold_engages_only_in_air_with_the_pilots_switch_and_releases_with_it():
    comp = VisionComputer(60, InAirHold(), seed=2)
    b = [m for _, m in _run(comp, 0.0, 1.0, 60) if m.command == "b"]
    assert b and all(m.flags == 0 for m in b)  # on the ground: nothing valid
    _status(comp, 4, 1.0)  # in air, no hold requested
    b = [m for _, m in _run(comp, 1.0, 1.5, 60) if m.command == "b"]
    assert all(m.flags == 0 for m in b)
    _status(comp, 5, 1.5)  # in air + position hold
    b = [m for _, m in _run(comp, 1.5, 2.5, 60) if m.command == "b"]
    assert all(m.flags == 0x0F for m in b[2:])  # position, velocity, attitude, target
    targets = {tuple(m.target_mm) for m in b[2:]}
    assert (
        len(targets) == 1 and abs(next(iter(targets))[2] + 1200) < 60
    )  # cg 0.1 m above the camera
    ages = [m.age_ms for m in b[2:]]
    assert all(0 <= a < 40 for a in ages) and sum(ages) / len(ages) > 3  # newest 'I's state
    _status(comp, 4, 2.5)  # switch released
    b = [m for _, m in _run(comp, 2.5, 3.0, 60) if m.command == "b"]
    assert all(m.flags == 0 for m in b[2:])


def test_a_camera_that_stops_makes_the_estimate_invalid_within_the_stale_time():
    comp = VisionComputer(60, InAirHold(), seed=2)
    _status(comp, 5, 0.0)
    _run(comp, 0.0, 1.0, 60)
    # no camera frames for 1 s: only 'I' arrives; the last poses' 'b' were already sent
    out = []
    for f in range(64, 128):
        _imu(comp, 2 * f, f / 64)
        out += [(f / 64, fr) for fr in FrameDecoder().feed(comp.poll(f / 64))]
    # after the last pose's release (latency 39.7 ms): no frame, no estimate
    assert not [fr for t, fr in out if fr.command == "b" and t > 1.05]
    b = [m for _, m in _run(comp, 2.0, 2.5, 60) if m.command == "b"]
    assert comp.counters["reinitialised"] == 1 and b[-1].flags & 1


def test_at_120_hz_every_second_estimate_is_sent_and_i_is_renewed():
    comp = VisionComputer(120, InAirHold(), seed=1)
    out = _run(comp, 0.0, 5.0, 120)
    assert 600 <= comp.counters["camera_frames"] <= 601
    assert 295 <= sum(m.command == "b" for _, m in out) <= 300
    renew = [t for t, m in out if m.command == "i"]
    assert len(renew) == 3 and all(m.interval == 2 for _, m in out if m.command == "i")

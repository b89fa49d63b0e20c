"""``fcemu fly --vision model``: the vision computer of ``fcgs vision`` flies the scenarios in memory."""

from __future__ import annotations

import bisect

import numpy as np
import pytest

from emulator.testbed.flight import runner
from emulator.testbed.flight.scenarios import get
from protocol.framing import FrameDecoder
from protocol.messages import parse_frame

backend = pytest.importorskip("emulator.testbed.flight.backend")


def _fly(seconds: float, seed: int = 0, **kw):
    be = backend.RigBackend(seed=seed)
    try:
        return runner.fly(be, get("hover"), seconds=seconds, seed=seed, vision="model", **kw)
    finally:
        be.close()


def test_model_vision_is_deterministic_and_the_firmware_streams_imu(tmp_path):
    a = _fly(4.0)
    b = _fly(4.0)
    assert bytes(a.tx_bytes) == bytes(b.tx_bytes) and a.tx_cycles == b.tx_cycles
    files = runner.write_result(a, tmp_path)
    with np.load(files["vision_estimates"]) as z:
        assert len(z["t_s"]) == a.summary["vision_frames"] and z["pos_ned_m"].shape[1] == 3
    # the flight's part of the capture (after it, the runner asks for the debug labels)
    n = bisect.bisect_right(a.tx_cycles, round(4.0 * a.f_cpu))
    frames = [parse_frame(f) for f in FrameDecoder().feed(bytes(a.tx_bytes[:n]))]
    cmds = [m.command for m in frames]
    # 'I' at 64 Hz once subscribed, 'E' for every 'b', DebugOut at 10 Hz (the line budget)
    imu = [m for m in frames if m.command == "I"]
    assert len(imu) >= 150  # from the end of boot (about 1 s) on
    # no frame is lost: each 'I' averages the frames since the previous one (2, or more
    # when it waited behind a DebugOut)
    assert all((y.frame - x.frame) & 0xFFFF == y.count for x, y in zip(imu, imu[1:], strict=False))
    assert all(m.count >= 2 for m in imu) and sum(m.count == 2 for m in imu) > len(imu) // 2
    # every 'b' after boot is answered (the FlightCtrl listens from about 0.7 s on)
    assert a.summary["vision_frames"] - 60 <= cmds.count("E") <= a.summary["vision_frames"]
    assert 15 <= cmds.count("D") <= 40  # at most 10 Hz over 4 s
    c = a.summary["vision_counters"]
    assert 240 <= c["camera_frames"] <= 241 and c["imu_received"] == cmds.count("I")
    assert a.summary["serial"]["answers_dropped"] == 0


@pytest.mark.slow
def test_hover_on_the_vision_model_holds_position_and_survives_a_vision_outage():
    """Hold engages at 12 s, the trial starts at 18 s (the scenario's trial_start_s); the
    camera sees nothing from t = 1 to 2 s of the trial clock; 5 s of trial are flown."""
    t0 = get("hover").trial_start_s
    res = _fly(t0 + 5.0, vision_outages=((1.0, 2.0),))
    s = res.summary
    assert not s["crashed"] and s["overruns"] == 0
    # before the outage: issue 17's hover criterion on the vision model (RMS under 0.1 m;
    # the 60 s hover of docs/vision.md measures it over the whole minute)
    tr = res.trajectory
    tt = tr["t_s"] - t0
    err = np.linalg.norm(tr["pos_ned_m"] - tr["target_ned_m"], axis=1)
    before = (tt >= 0.0) & (tt < 1.0)
    assert float(np.sqrt(np.mean(err[before] ** 2))) < 0.1
    # through the outage and the EKF's re-initialisation (a new map: its origin and scale
    # error move the estimate): a regression bound, not a derived one (0.21 m at its
    # largest, measured 2026-12-18; the RMS over the 5 s, 0.11 m, is no criterion)
    assert float(err[tt >= 0.0].max()) < 0.3
    assert s["vision_estimate_rms_m"] < 0.06
    # the EKF's estimate is better than the tracker's raw poses (VIS-4)
    assert s["vision_estimate_rms_m"] < s["vision_raw_rms_m"]
    assert s["vision_counters"]["lost"] >= 55 and s["vision_counters"]["reinitialised"] == 1
    law = res.law_trace.arrays()
    t = law["cycle"] / 20e6
    valid = law["LawInputs.pos_valid"]
    # valid before the outage; the FlightCtrl loses the position within the EKF's stale
    # time (0.3 s) + the latency + one main-loop frame; valid again after recovery
    assert np.all(valid[(t > t0 + 0.5) & (t < t0 + 1.0)] == 1)
    off = t[(t > t0 + 1.0) & (valid == 0)]
    assert off.size and off[0] - (t0 + 1.0) <= 0.3 + 0.04 + 1 / 60 + 1 / 128 + 0.01
    assert np.all(valid[(t > t0 + 4.0)] == 1)
    # attitude held without position: tilt stays small through the outage
    assert s["max_tilt_deg"] < 5.0
    # the line budget of docs/protocol.md, measured over the trial: under 80 % each way
    load = s["serial_load"]
    assert 0.40 < load["to_fc"] < 0.80 and 0.40 < load["from_fc"] < 0.80, load


@pytest.mark.slow
def test_imu_stream_carries_the_body_rates_and_the_ekf_attitude_follows_the_truth():
    """dist-roll to 2 s into its trial (a 20 deg/s^2 roll push from t = 1 s): the 'I' gyro
    means match the plant's body rates (units and signs), the EKF's roll and pitch the
    truth to a fraction of a degree."""
    be = backend.RigBackend(seed=0)
    try:
        r = runner.fly(be, get("dist-roll"), seconds=14.0, seed=0, vision="model")
    finally:
        be.close()
    data = bytes(r.tx_bytes)
    imu = []
    start = 0
    for end, byte in enumerate(data):
        if byte == 13:
            for fr in FrameDecoder().feed(data[data.rfind(b"#", start, end) : end + 1]):
                m = parse_frame(fr)
                if m.command == "I":
                    imu.append((r.tx_cycles[end] / 20e6, [v / 4096 for v in m.gyro_q12]))
            start = end
    t = np.array([x[0] for x in imu])
    gyro = np.array([x[1] for x in imu])
    tr = r.trajectory
    for k in (0, 1):  # p, q: the roll push and the hover's corrections
        ref = np.interp(t - 0.01, tr["t_s"], tr["rates_rad_s"][:, k])
        assert np.corrcoef(gyro[:, k], ref)[0, 1] > 0.98
        assert abs(np.dot(gyro[:, k], ref) / np.dot(ref, ref) - 1.0) < 0.05
    est = r.vision_estimates
    ok = (est["flags"] & 1) == 1
    for k in (0, 1):
        ref = np.interp(est["t_s"][ok], tr["t_s"], tr["euler_rad"][:, k])
        assert np.degrees(np.sqrt(np.mean((est["euler_rad"][ok][:, k] - ref) ** 2))) < 0.5


def test_fly_vision_options_are_checked_before_the_flight(capsys):
    from emulator.testbed.cli import main as fcemu_main

    for argv, message in (
        (["--vision", "external"], "--vision external needs --pty and --camera-port"),
        (["--vision", "model", "--latency", "2000"], "--latency must be 0..1000 ms"),
        (["--camera-rate", "50"], "--camera-rate must be 30, 60 or 120"),
    ):
        assert fcemu_main(["fly", "--scenario", "hover", "--quiet", *argv]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0]

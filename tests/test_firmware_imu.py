"""'i' subscribes to 'I' ImuData: means of the gyro rates and accelerations every N frames."""

from __future__ import annotations

from protocol.messages import MESSAGES
from tests.test_firmware_runtime import booted


def test_imu_subscription_streams_means_at_the_interval_and_lapses():
    rig, c = booted()
    c.send("i", interval=2)
    rig.run_for(1.0)
    imu = [(t, m) for t, m in c.frames if m.command == "I"]
    assert 62 <= len(imu) <= 66  # 64 Hz for 1 s
    assert all(
        (b.frame - a.frame) & 0xFFFF == b.count == 2
        for (_, a), (_, b) in zip(imu, imu[1:], strict=False)
    )
    last = imu[-1][1]
    # resting level on the ground: rates near 0 rad/s, specific force deviation near 0 g
    assert all(abs(v) < 0.05 * 4096 for v in last.gyro_q12)
    assert all(abs(v) < 0.1 * 4096 for v in last.acc_q12)
    assert rig.fw.serial.imu_sent == len(imu)
    # no renewal: the subscription lapses after 4 s
    rig.run_for(4.5)
    n = len([m for _, m in c.frames if m.command == "I"])
    rig.run_for(0.5)
    assert len([m for _, m in c.frames if m.command == "I"]) == n
    assert rig.fw.serial.imu_interval == 0


def test_an_interval_beyond_half_a_second_is_refused_and_zero_stops():
    rig, c = booted()
    before = rig.fw.serial.invalid
    c.send("i", interval=65)
    rig.run_for(0.2)
    assert rig.fw.serial.invalid == before + 1 and rig.fw.serial.imu_interval == 0
    c.send("i", interval=4)
    rig.run_for(0.3)
    c.send("i", interval=0)
    rig.run_for(0.05)
    n = len([m for _, m in c.frames if m.command == "I"])
    rig.run_for(0.3)
    assert n > 0 and len([m for _, m in c.frames if m.command == "I"]) == n
    assert MESSAGES[("I", "from_fc")].size == 15

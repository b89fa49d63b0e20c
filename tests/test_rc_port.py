"""The R/C port of `fcemu run --rc` and its codec: S.Bus frames from outside become the
board receiver's sticks, and a silent port reaches the firmware as a lost R/C link."""

from __future__ import annotations

import os
import time

import pytest

from emulator.devices.rc import encode_sbus_frame
from emulator.host.bridges import run_paced
from emulator.host.rc_port import LINK_TIMEOUT_S, RcPort
from emulator.testbed.rig import Rig
from ground_station.sticks import Sticks, frame
from protocol import sbus
from protocol.messages import SETTINGS_DEFAULTS


def test_the_shared_codec_writes_the_receiver_models_bytes_and_reads_them_back():
    for seed in range(20):
        counts = [(seed * 211 + k * 389) % 2048 for k in range(16)]
        flags = seed % 16
        data = sbus.encode(counts, flags)
        assert data == encode_sbus_frame(counts, flags)
        assert sbus.decode(data) == (tuple(counts), flags)
    with pytest.raises(ValueError, match="outside 0..2047"):
        sbus.encode([2048] + [0] * 15)


def test_frame_sync_skips_garbage_and_a_false_header():
    good = sbus.encode([992] * 16)
    sync = sbus.FrameSync()
    # junk, a false header (0x0F whose 25th byte is not 0x00), then two frames split
    stream = b"\x01\x02" + b"\x0f" + b"\x55" * 30 + good + good
    out = sync.feed(stream[:40]) + sync.feed(stream[40:])
    assert [f.channels for f in out] == [(992,) * 16, (992,) * 16]
    assert sync.frames == 2 and sync.resyncs >= 1 and sync.garbage > 0


def test_stick_percentages_arrive_as_the_firmwares_stick_units():
    counts = sbus.decode(frame(Sticks(roll=25, pitch=-50, yaw=100, throttle=40, alt_hold=True)))
    ch = [round((c - 992) * 1000 / 800) for c in counts.channels]
    assert ch[SETTINGS_DEFAULTS["ch_roll"]] == 250
    assert ch[SETTINGS_DEFAULTS["ch_pitch"]] == -500
    assert ch[SETTINGS_DEFAULTS["ch_yaw"]] == 1000
    assert ch[SETTINGS_DEFAULTS["ch_throttle"]] == -200  # 40 % of 0..1000 is 400 -> -200
    assert ch[SETTINGS_DEFAULTS["ch_alt_hold"]] == 1000
    assert ch[SETTINGS_DEFAULTS["ch_pos_hold"]] == -1000


def _fly(rig: Rig, port: RcPort, fd: int, sticks: Sticks | None, seconds: float) -> None:
    """Send ``sticks`` every 14 ms (None: nothing) for ``seconds`` of emulated time."""
    for _ in range(round(seconds / 0.014)):
        if sticks is not None:
            os.write(fd, frame(sticks))
        run_paced(rig.mcu, 0.014, [port], speed=None)  # type: ignore[list-item]


def test_sticks_through_the_port_arm_the_firmware_and_silence_is_a_lost_link():
    rig = Rig(seed=0)
    rig.run_until(0.001)
    port = RcPort(lambda: rig.mcu.cycles)
    assert rig.board.sbus is not None
    rig.board.sbus.sticks = port
    fd = os.open(port.name, os.O_WRONLY)
    try:
        assert port.signal_lost(rig.mcu.cycles)  # no transmitter yet
        _fly(rig, port, fd, Sticks(), 1.0)
        fw = rig.fw
        assert not fw.modes.rc_lost and fw.rc.channels[3] == 0
        _fly(rig, port, fd, Sticks(yaw=-100), 1.5)  # the start-motors stick command
        assert fw.rc.channels[3] == -1000 and fw.modes.mode in (1, 2)  # starting / running
        _fly(rig, port, fd, Sticks(yaw=0), 0.7)
        assert fw.modes.mode == 2 and max(rig.board.setpoints()) > 0
        # the transmitter goes off: the receiver flags its frames lost after the port's
        # timeout, the firmware's R/C signal times out after failsafe_timeout_ms, and on
        # the ground the motors stop at once
        _fly(rig, port, fd, None, LINK_TIMEOUT_S + SETTINGS_DEFAULTS["failsafe_timeout_ms"] / 1000)
        assert fw.modes.rc_lost and fw.rc.sbus_lost_frames > 0
        _fly(rig, port, fd, None, 0.5)
        assert fw.modes.mode == 0 and max(rig.board.setpoints()) == 0
        # the transmitter is back: the pilot has the sticks again
        _fly(rig, port, fd, Sticks(roll=50), 0.2)
        assert not fw.modes.rc_lost and fw.rc.channels[0] == 500
        assert port.counters()["garbage_bytes"] == 0
    finally:
        os.close(fd)
        port.close()


def test_a_frame_the_transmitter_flags_failsafe_counts_as_a_lost_link():
    cycles = [0]
    port = RcPort(lambda: cycles[0])
    fd = os.open(port.name, os.O_WRONLY)
    try:
        os.write(fd, frame(Sticks()))
        port.poll()
        assert not port.signal_lost(0)
        assert port.signal_lost(round(LINK_TIMEOUT_S * 20_000_000))  # stale
        os.write(fd, sbus.encode([992] * 16, sbus.FLAG_FAILSAFE))
        port.poll()
        assert port.signal_lost(0) and port.counters()["frames_flagged_lost"] == 1
    finally:
        os.close(fd)
        port.close()


def test_with_the_ppm_receiver_the_port_drives_the_timer1_capture_path():
    rig = Rig(seed=0, rc_receiver="ppm")
    rig.run_until(0.8)  # initialised, settings loaded
    rig.fw.settings.rc_receiver = 0  # the FlightCtrl set to a PPM receiver
    port = RcPort(lambda: rig.mcu.cycles)
    assert rig.board.ppm is not None
    rig.board.ppm.sticks = port
    fd = os.open(port.name, os.O_WRONLY)
    try:
        _fly(rig, port, fd, Sticks(roll=50, pitch=-30, throttle=40), 0.3)
        fw = rig.fw
        assert not fw.modes.rc_lost and fw.rc.ppm_errors == 0
        assert fw.rc.channels[:4] == [500, -300, -200, 0]  # 1750, 1350, 1300, 1500 us
        _fly(rig, port, fd, None, LINK_TIMEOUT_S + 0.6)  # silent port: the line goes idle
        assert fw.modes.rc_lost
    finally:
        os.close(fd)
        port.close()


def test_the_tcp_port_takes_frames_from_one_client():
    import socket

    port = RcPort(lambda: 0, "tcp")
    try:
        host, _, num = port.name.removeprefix("socket://").rpartition(":")
        with socket.create_connection((host, int(num)), timeout=5) as client:
            client.sendall(frame(Sticks(yaw=-100)))
            for _ in range(200):
                port.poll()
                if port.counters()["frames"]:
                    break
                time.sleep(0.01)
        assert port.counters()["frames"] == 1
        assert port.channels_us(0)[SETTINGS_DEFAULTS["ch_yaw"]] == 1000
    finally:
        port.close()

"""The camera port of the emulated world: true camera pose at the frame times, bounded queue."""

from __future__ import annotations

import contextlib
import math
import socket
import subprocess
import sys
import time

import pytest

from emulator.testbed.camera import CameraPort, CameraPortError
from vision.camera import (
    FRAME,
    HEADER,
    CameraDecoder,
    CameraFrame,
    CameraStreamError,
    euler_to_quaternion,
    quaternion_to_euler,
    rotate,
)
from vision.params import CAMERA_OFFSET_BODY_M

F_CPU = 20_000_000


class _Clock:
    """A minimal scheduler standing in for the emulator's (cycle-ordered callbacks)."""

    def __init__(self) -> None:
        self.now = 0
        self.events: list[tuple[int, object]] = []

    def schedule(self, cycle: int, fn) -> None:
        self.events.append((cycle, fn))

    def run_until(self, cycle: int) -> None:
        while True:
            due = [e for e in self.events if e[0] <= cycle]
            if not due:
                break
            e = min(due, key=lambda e: e[0])
            self.events.remove(e)
            self.now = e[0]
            e[1](0)
        self.now = cycle


def _port(clock: _Clock, rate: int = 60, max_queued: int = 120) -> CameraPort:
    def truth():
        t = clock.now / F_CPU
        return (t, 2.0 * t, -1.0), (0.0, 0.0, 0.5)

    return CameraPort(
        clock.schedule, lambda: clock.now, F_CPU, truth, rate_hz=rate, max_queued=max_queued
    )


def _connect(port: CameraPort) -> socket.socket:
    s = socket.create_connection((port.host, port.port), timeout=2)
    for _ in range(100):
        port.poll()
        if port.clients:
            break
        time.sleep(0.01)
    return s


def _read_frames(s: socket.socket, port: CameraPort, want: int) -> list[CameraFrame]:
    dec = CameraDecoder()
    out: list[CameraFrame] = []
    s.settimeout(0.05)
    end = time.monotonic() + 5
    while len(out) < want and time.monotonic() < end:
        port.poll()
        with contextlib.suppress(TimeoutError):
            out += dec.feed(s.recv(65536))
    assert dec.header is not None and dec.header.rate_hz == port.rate_hz
    return out


def test_frames_come_at_the_frame_times_with_the_camera_pose():
    clock = _Clock()
    port = _port(clock, rate=120)
    s = _connect(port)
    port.start()
    clock.run_until(F_CPU // 2)  # 0.5 s emulated: frames 0..60
    frames = _read_frames(s, port, 61)
    s.close()
    port.close()
    assert [f.sequence for f in frames] == list(range(61))
    for f in frames:
        assert abs(f.t_ns - f.sequence * 1e9 / 120) < 100  # to the cycle (50 ns)
        q = euler_to_quaternion(0.0, 0.0, 0.5)
        off = rotate(q, CAMERA_OFFSET_BODY_M)
        t = f.t_ns / 1e9
        assert f.position_ned_m == pytest.approx(
            (t + off[0], 2 * t + off[1], -1 + off[2]), abs=1e-6
        )
        assert quaternion_to_euler(f.quaternion_wxyz) == pytest.approx((0, 0, 0.5), abs=1e-12)
        assert f.dropped == 0


def test_a_client_that_does_not_read_loses_the_oldest_frames_and_is_told():
    clock = _Clock()
    port = _port(clock, rate=30, max_queued=10)
    s = _connect(port)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    port.start()
    # 100 s of frames without polling: the queue stays at 10 frames
    clock.run_until(100 * F_CPU)
    assert port.dropped == 3001 - 10
    frames = _read_frames(s, port, 10)
    s.close()
    port.close()
    assert [f.sequence for f in frames] == list(range(2991, 3001))
    assert frames[-1].dropped == 2991


def test_a_foreign_stream_is_refused_and_a_bad_rate_is_an_error():
    with pytest.raises(CameraStreamError):
        CameraDecoder().feed(b"X" * HEADER.size)
    with pytest.raises(CameraPortError):
        _port(_Clock(), rate=50)
    assert FRAME.size == 76 and HEADER.size == 32


def test_euler_and_quaternion_round_trip():
    for e in [(0.1, -0.2, 3.0), (-1.0, 0.5, -2.0)]:
        assert quaternion_to_euler(euler_to_quaternion(*e)) == pytest.approx(e, abs=1e-12)
    q = euler_to_quaternion(0.0, 0.0, math.pi / 2)
    assert rotate(q, (1.0, 0.0, 0.0)) == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)


def test_fcemu_run_prints_the_camera_address_and_streams_frames():
    proc = subprocess.Popen(
        [sys.executable, "-m", "emulator", "run", "--tcp", "127.0.0.1:0", "--speed", "4",
         "--seconds", "2", "--camera-port", "0", "--camera-rate", "30"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout.readline().startswith("serial: socket://")
        cam = proc.stdout.readline().strip()
        assert cam.startswith("camera: 127.0.0.1:")
        host, port = cam.split(": ", 1)[1].rsplit(":", 1)
        s = socket.create_connection((host, int(port)), timeout=10)
        dec = CameraDecoder()
        frames: list[CameraFrame] = []
        s.settimeout(10)
        while len(frames) < 10:
            data = s.recv(4096)
            if not data:
                break
            frames += dec.feed(data)
        s.close()
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert dec.header is not None and dec.header.rate_hz == 30
    seqs = [f.sequence for f in frames]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    # resting level on the ground: the camera is near z = 0 (feet on the ground), level
    roll, pitch, _ = quaternion_to_euler(frames[-1].quaternion_wxyz)
    assert abs(roll) < 0.02 and abs(pitch) < 0.02
    assert -0.3 < frames[-1].position_ned_m[2] < 0.1
    gaps = [b.t_ns - a.t_ns for a, b in zip(frames, frames[1:], strict=False)]
    assert all(abs(g - 1e9 / 30) < 100 for g in gaps)
    assert "camera:" in err and "frames sent" in err


def test_bad_camera_options_are_one_line_errors():
    for opts in (["--camera-rate", "50", "--camera-port", "0"], ["--camera-port", "x"]):
        r = subprocess.run(
            [sys.executable, "-m", "emulator", "run", "--tcp", "127.0.0.1:0", "--seconds", "0.1",
             *opts],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr

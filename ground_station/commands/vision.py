"""``fcgs vision URL --camera HOST:PORT``: the vision computer as its own process.

Information: the Mac of the Hexamac ran PTAM on the camera and sent its estimates
to the FlightCtrl over USART0 (thesis 4.4, 5.4). This command is that program: it
reads the camera port of the emulated world (``fcemu run --camera-port``, format in
docs/vision.md), runs the very code ``fcemu fly`` runs in memory
(``vision.computer.VisionComputer``: PTAM error model, EKF on the FlightCtrl's 'I',
'b' estimates with their age) and talks to the FlightCtrl over any serial link
(a pty, ``socket://`` or a USB adapter) through ``ground_station.link``.

Clock: the camera's frames carry their emulated capture time; between frames "now"
is the last frame's time plus the wall time since it arrived, times ``--speed``
(the emulator's pacing: 1 = real time). Position hold engages when the FlightCtrl
reports "in air" ('E' bit 2) and holds the position estimated then.

Ends at Ctrl-C, after ``--seconds`` of camera time, or when the camera stream
ends, with one summary line on stderr; a camera port that cannot be reached or
that speaks another format, or a serial link that cannot be opened, is a one-line
error and exit status 1. A link that vanishes later is reported and retried.
"""

from __future__ import annotations

import argparse
import math
import select
import socket
import sys
import time
from collections.abc import Callable

from ground_station.link import Link, LinkError, Received
from protocol.cli_support import CliError
from vision.camera import RATES_HZ, CameraDecoder, CameraFrame, CameraStreamError
from vision.computer import InAirHold, Targets, VisionComputer

NAME = "vision"
HELP = "be the vision computer: camera port in, 'b' estimates out on the serial link"
DESCRIPTION = """\
Read the emulated camera (fcemu run --camera-port) at HOST:PORT, model PTAM's
tracking errors, fuse them with the FlightCtrl's IMU stream in an EKF and send
the estimates ('b') to the FlightCtrl at URL (a device path, a pty, or a pyserial
URL such as socket://localhost:5760). docs/vision.md has the model and its
parameters.

examples:
  fcemu run --pty --link ./fc --camera-port 5770      # terminal 1
  fcgs vision ./fc --camera 127.0.0.1:5770             # terminal 2"""
CONNECT_TIMEOUT_S = 5.0
POLL_S = 0.001
"""Longest wait for camera or serial input per loop, s."""


def _hostport(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) <= 65535:
        raise CliError(f"--camera expects HOST:PORT, got {text!r}")
    return host, int(port)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("url", help="serial device path or pyserial URL of the FlightCtrl")
    add_computer_arguments(parser)


def add_computer_arguments(parser: argparse.ArgumentParser) -> None:
    """The vision computer's options (shared with ``fcgs mission``)."""
    parser.add_argument("--camera", required=True, metavar="HOST:PORT", help="the camera port")
    parser.add_argument(
        "--rate",
        metavar="HZ",
        help="frames per second to track: 30, 60 or 120, at most the camera's (default: "
        "the camera's rate; a lower rate takes every n-th frame)",
    )
    parser.add_argument(
        "--latency", metavar="MS", help="capture to pose, ms (default: one frame + 23 ms)"
    )
    parser.add_argument("--seed", default="0", metavar="N", help="seed of the error model")
    parser.add_argument(
        "--speed", default="1", metavar="X", help="the emulator's pacing (default 1 = real time)"
    )
    parser.add_argument("--seconds", metavar="S", help="stop after S seconds of camera time")
    parser.add_argument(
        "--no-imu", action="store_true", help="do not subscribe to 'I' (poses only, no EKF IMU)"
    )


def _number(option: str, text: str | None, lo: float, hi: float) -> float | None:
    if text is None:
        return None
    try:
        v = float(text)
    except ValueError:
        raise CliError(f"{option} expects a number, got {text!r}") from None
    if not (math.isfinite(v) and lo <= v <= hi):
        raise CliError(f"{option} must be in {lo:g}..{hi:g}, got {text}")
    return v


def run(args: argparse.Namespace) -> int:
    serve(args, InAirHold(), NAME)
    return 0


def serve(
    args: argparse.Namespace,
    targets: Targets,
    name: str,
    finished: Callable[[], bool] | None = None,
) -> tuple[str, VisionComputer]:
    """Run the vision computer with ``targets`` until Ctrl-C, ``--seconds``, the end of
    the camera stream or ``finished()``; returns how it ended and the computer."""
    host, port = _hostport(args.camera)
    rate = None
    if args.rate is not None:
        if not str(args.rate).isdigit() or int(args.rate) not in RATES_HZ:
            raise CliError(f"--rate must be 30, 60 or 120, got {args.rate}")
        rate = int(args.rate)
    latency_ms = _number("--latency", args.latency, 0, 1000)
    speed = _number("--speed", args.speed, 1e-3, 1e3) or 1.0
    seconds = _number("--seconds", args.seconds, 1e-3, 1e7)
    try:
        seed = int(args.seed, 0)
    except ValueError:
        raise CliError(f"--seed expects an integer, got {args.seed!r}") from None
    if not 0 <= seed < 2**32:
        raise CliError(f"--seed must be in 0..{2**32 - 1}, got {args.seed}")

    try:
        cam = socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S)
    except OSError as exc:
        raise CliError(
            f"cannot connect to the camera at {host}:{port}: {exc.strerror or exc}"
        ) from None
    dec = CameraDecoder()
    cam.settimeout(CONNECT_TIMEOUT_S)
    try:
        while dec.header is None:
            data = cam.recv(4096)
            if not data:
                raise CliError(f"camera at {host}:{port} closed before its header")
            first = dec.feed(data)
    except (TimeoutError, CameraStreamError, OSError) as exc:
        cam.close()
        raise CliError(f"camera at {host}:{port}: {exc}") from None
    cam_rate = dec.header.rate_hz
    rate = rate or cam_rate
    if cam_rate % rate:
        cam.close()
        raise CliError(f"--rate {rate} does not divide the camera's {cam_rate} Hz")
    step = cam_rate // rate
    cam.setblocking(False)

    comp = VisionComputer(
        rate,
        targets,
        latency_s=None if latency_ms is None else latency_ms / 1000.0,
        seed=seed,
        offset_body_m=dec.header.offset_body_m,
        use_imu=not args.no_imu,
    )
    clock = _Clock(speed)

    def now() -> float:
        return clock.now()

    def feed(frames: list[CameraFrame]) -> None:
        for f in frames:
            clock.frame(f.t_s)
            if f.sequence % step == 0:
                comp.on_camera(f)

    link = Link(args.url, read_timeout_s=0.0)
    try:
        link.open()
    except LinkError as exc:
        cam.close()
        raise CliError(str(exc)) from None
    link.on(None, lambda rec: _on_fc(comp, rec, now()))
    print(
        f"fcgs {name}: camera {host}:{port} at {cam_rate} Hz (tracking {rate} Hz), "
        f"latency {comp.latency_s * 1000:.1f} ms, seed {seed}, link {args.url}",
        file=sys.stderr,
        flush=True,
    )
    feed(first)
    how = "stopped"
    try:
        while True:
            ready, _, _ = select.select([cam], [], [], POLL_S)
            if ready:
                try:
                    data = cam.recv(65536)
                except BlockingIOError:
                    data = b""
                except OSError:
                    how = "camera lost"
                    break
                if ready and not data:
                    how = "camera stream ended"
                    break
                feed(dec.feed(data))
            link.poll()
            t = now()
            due = comp.next_release_s()
            if due is not None and t >= due or comp.counters["b_sent"] == 0:
                out = comp.poll(t)
                if out:
                    link.send_raw(out)
            if seconds is not None and clock.t0 is not None and t - clock.t0 >= seconds:
                break
            if finished is not None and finished():
                how = "finished"
                break
    except KeyboardInterrupt:
        how = "interrupted"
    except CameraStreamError as exc:
        how = f"camera stream broken ({exc})"
    finally:
        cam.close()
        link.close()
    c = comp.counters
    print(
        f"fcgs {name}: {how}; {c['camera_frames']} frames tracked, {c['lost']} lost, "
        f"{c['poor']} poor, {c['b_sent']} estimates sent, {c['imu_received']} IMU samples, "
        f"{c['status_received']} status answers, {c['reinitialised']} re-initialisations",
        file=sys.stderr,
        flush=True,
    )
    return how, comp


class _Clock:
    """Emulated time as the camera tells it: the last frame's capture time plus the wall
    time since it arrived, times the emulator's pacing ``speed``."""

    def __init__(self, speed: float) -> None:
        self.speed = speed
        self.t: float | None = None
        self.t0: float | None = None
        self.wall = 0.0

    def frame(self, t_s: float) -> None:
        self.t, self.wall = t_s, time.monotonic()
        if self.t0 is None:
            self.t0 = t_s

    def now(self) -> float:
        if self.t is None:
            return 0.0
        return self.t + (time.monotonic() - self.wall) * self.speed


def _on_fc(comp: VisionComputer, rec: Received, t_s: float) -> None:
    if rec.message is not None:
        comp.on_fc_message(rec.message, t_s)

"""``fcgs rc PORT``: the pilot's transmitter: S.Bus frames from a stick script, the keyboard
or a joystick, to the emulator's R/C port (``fcemu run --rc pty``) or a real receiver line."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Callable
from dataclasses import replace

from ground_station.sticks import ScriptError, Sticks, frame, load_script
from protocol import sbus
from protocol.cli_support import CliError

NAME = "rc"
HELP = "be the R/C transmitter: send S.Bus frames from a stick script, the keyboard or a joystick"
DESCRIPTION = """\
Open PORT (the `rc:` path `fcemu run --rc pty` printed, a socket:// URL for
`--rc tcp:PORT`, or a serial device, set to 100,000 baud 8E2) and send an S.Bus
frame every 14 ms with the sticks of:

  --script FILE   a stick script (.toml or .csv; times in seconds and stick
                  positions in percent; docs/ground_station.md, "fcgs rc"):
                  played once, then the transmitter goes off (the FlightCtrl
                  sees the R/C link lost)
  --keyboard      a terminal UI: w/s throttle, a/d yaw, arrow keys pitch and
                  roll, c centre, m arm, n disarm, 1 altitude hold, 2 position
                  hold, x transmitter off/on, q quit
  --joystick DEV  a gamepad or joystick (Linux evdev, /dev/input/eventN):
                  left stick yaw and throttle, right stick roll and pitch,
                  A arm, B disarm, Y altitude hold, X position hold

While the script says `lost` (or the keyboard's x) no frames are sent, as with
a transmitter switched off. --speed X plays the script X times faster and sends
frames X times as often, to match `fcemu run --speed X`."""

#: Arming gesture: throttle bottom, yaw full left (stop: full right), held this long, s.
#: The firmware needs 1.0 s (``firmware/modes.py``); the margin covers frame timing.
GESTURE_S = 1.5
THROTTLE_STEP = 5.0
STICK_STEP = 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("port", help="R/C port: pty path, socket://HOST:PORT or serial device")
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--script", metavar="FILE", help="play a stick script (.toml or .csv)")
    src.add_argument("--keyboard", action="store_true", help="terminal UI (curses)")
    src.add_argument("--joystick", metavar="DEV", help="evdev device, e.g. /dev/input/event3")
    parser.add_argument(
        "--ramp", action="store_true", help="with --script: move linearly between points"
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="script seconds per wall second and frames sent per 14 ms (default 1)",
    )
    parser.add_argument(
        "--quiet", action="store_true", help="with --script: no progress line on stderr"
    )


class Transmitter:
    """Sends the S.Bus frame of the current sticks every frame period (none while lost)."""

    def __init__(self, url: str, speed: float = 1.0) -> None:
        import serial

        try:
            self.port = serial.serial_for_url(
                url,
                baudrate=sbus.BAUD,
                parity=serial.PARITY_EVEN,
                stopbits=serial.STOPBITS_TWO,
                timeout=0,
                write_timeout=1.0,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise CliError(f"cannot open {url}: {exc}") from None
        self.url = url
        self.period_s = sbus.FRAME_PERIOD_S / speed
        self.frames = 0
        self._next = time.monotonic()

    def due(self) -> float:
        """Seconds until the next frame is due (<= 0: now)."""
        return self._next - time.monotonic()

    def send(self, sticks: Sticks) -> None:
        """Send one frame (nothing while ``lost``) and schedule the next."""
        import serial

        self._next += self.period_s
        late = time.monotonic() - self._next
        if late > self.period_s:  # a stall (suspended, loaded machine): do not burst
            self._next = time.monotonic() + self.period_s
        if sticks.lost:
            return
        try:
            self.port.write(frame(sticks))
        except (serial.SerialException, OSError) as exc:
            raise CliError(f"{self.url}: {exc}") from None
        self.frames += 1

    def close(self) -> None:
        with contextlib.suppress(Exception):  # closing a vanished port
            self.port.close()


def run(args: argparse.Namespace) -> int:
    if not 0 < args.speed < 1000:
        raise CliError(f"--speed {args.speed} must be a number above 0 and below 1000")
    if args.ramp and not args.script:
        raise CliError("--ramp needs --script")
    script = None
    if args.script:
        try:
            script = load_script(args.script, ramp=args.ramp or None)
        except ScriptError as exc:
            raise CliError(str(exc)) from None
    joystick = None
    if args.joystick:
        from ground_station.joystick import Joystick, JoystickError

        try:
            joystick = Joystick(args.joystick)
        except JoystickError as exc:
            raise CliError(str(exc)) from None
    if args.keyboard and not (sys.stdin.isatty() and sys.stdout.isatty()):
        raise CliError("--keyboard needs a terminal (run it in one, or in tmux)")
    tx = Transmitter(args.port, args.speed)
    try:
        if script is not None:
            _play(tx, script, args.speed, quiet=args.quiet)
        elif joystick is not None:
            _joystick(tx, joystick)
        else:
            from ground_station.rc_ui import run_keyboard

            run_keyboard(tx)
    except KeyboardInterrupt:
        pass
    finally:
        tx.close()
        if joystick is not None:
            joystick.close()
    print(f"rc: {tx.frames} S.Bus frames sent to {args.port}", file=sys.stderr)
    return 0


def _play(tx: Transmitter, script: object, speed: float, quiet: bool = False) -> None:
    from ground_station.sticks import StickScript

    assert isinstance(script, StickScript)
    start = time.monotonic()
    shown = -1
    while True:
        t = (time.monotonic() - start) * speed
        if t > script.duration_s:
            break
        s = script.at(t)
        tx.send(s)
        if not quiet and int(t) != shown:
            shown = int(t)
            print(
                f"rc: t {t:6.1f} s  throttle {s.throttle:5.1f} %  roll {s.roll:+6.1f}"
                f"  pitch {s.pitch:+6.1f}  yaw {s.yaw:+6.1f}  alt {int(s.alt_hold)}"
                f"  pos {int(s.pos_hold)}{'  LOST' if s.lost else ''}",
                file=sys.stderr,
                flush=True,
            )
        wait = tx.due()
        if wait > 0:
            time.sleep(wait)


class Gestures:
    """The arm / disarm stick commands as a timed override of throttle and yaw."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self.kind: str | None = None
        self.since = 0.0

    def start(self, kind: str) -> None:
        """``kind``: "arm" or "disarm"."""
        self.kind, self.since = kind, self.clock()

    def apply(self, sticks: Sticks) -> Sticks:
        """The sticks with the gesture in progress (if any) laid over them."""
        if self.kind is None:
            return sticks
        if self.clock() - self.since >= GESTURE_S:
            self.kind = None
            return sticks
        return replace(sticks, throttle=0.0, yaw=-100.0 if self.kind == "arm" else 100.0)

    def left_s(self) -> float:
        return max(0.0, GESTURE_S - (self.clock() - self.since)) if self.kind else 0.0


def _joystick(tx: Transmitter, joystick: object) -> None:
    from ground_station.joystick import Joystick, JoystickError

    assert isinstance(joystick, Joystick)
    gestures = Gestures()
    print(f"rc: joystick {joystick.name}; Ctrl-C ends", file=sys.stderr, flush=True)
    while True:
        try:
            actions = joystick.read()
        except JoystickError as exc:
            raise CliError(str(exc)) from None
        for action in actions:
            if action in ("arm", "disarm"):
                gestures.start(action)
        tx.send(gestures.apply(joystick.sticks))
        wait = tx.due()
        if wait > 0:
            joystick.wait(wait)

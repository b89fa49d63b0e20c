"""``fcemu run``: the emulated FlightCtrl on a virtual serial port, resting on the ground.

Prints ``serial: <path>`` as its first line (flushed), then serves any serial
client (pty or TCP) in real time (or ``--speed`` times real time) until
stopped; Ctrl-C ends cleanly with a short summary on stderr.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from protocol.cli_support import CliError

NAME = "run"
HELP = "run the emulated FlightCtrl on a virtual serial port (pty or TCP)"
UART_READY_S = 0.001
"""Emulated time run before the port is offered (the firmware enables USART0 at ~40 us)."""
DESCRIPTION = """\
Run the emulated FlightCtrl v2.1 with the hexacopter resting on the ground and
serve its USART0 (the MikroKopter serial protocol, 57,600 baud) to any serial
software. The first line printed is `serial: <path>`: open that path (or the
socket:// URL) with your tool, e.g. pyserial or `fcgs log`.

examples:
  fcemu run --pty                       # real time, until Ctrl-C
  fcemu run --pty --link /tmp/fc --eeprom fc.eep
  fcemu run --tcp 127.0.0.1:5760 --seconds 60 --speed 4"""


def _hostport(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return v


def _speed(text: str) -> float:
    if text in ("max", "0"):
        return 0.0
    return _positive(text)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="serve a pseudo-terminal (default)")
    where.add_argument(
        "--tcp", type=_hostport, metavar="HOST:PORT", help="serve TCP instead (one client)"
    )
    parser.add_argument("--link", metavar="PATH", help="also make PATH a symlink to the pty")
    parser.add_argument(
        "--speed",
        type=_speed,
        default=1.0,
        metavar="X",
        help="emulated seconds per wall second (default 1 = real time; 'max' = unpaced)",
    )
    parser.add_argument(
        "--seconds", type=_positive, metavar="S", help="stop after S emulated seconds"
    )
    parser.add_argument(
        "--eeprom", metavar="FILE", help="EEPROM image file (4096 bytes; created if missing)"
    )
    parser.add_argument("--vcd", metavar="FILE", help="write a VCD trace of the run")
    parser.add_argument("--seed", type=int, default=0, metavar="N", help="plant seed (default 0)")
    parser.add_argument(
        "--receiver",
        choices=("sbus", "ppm"),
        default="sbus",
        help="which R/C receiver model is connected (default sbus)",
    )
    parser.add_argument(
        "--log", action="store_true", help="print the emulator log (init steps, warnings) on stderr"
    )


def run(args: argparse.Namespace) -> int:
    from emulator.host.bridges import BridgeError, PtyBridge, TcpBridge, run_paced
    from emulator.testbed.rig import Rig

    if args.link and args.tcp:
        raise CliError("--link only applies to --pty")
    eeprom = Path(args.eeprom) if args.eeprom else None
    if eeprom is not None and eeprom.exists() and not eeprom.is_file():
        raise CliError(f"--eeprom {eeprom}: not a regular file")
    if eeprom is not None and not os.access(eeprom.parent if str(eeprom.parent) else ".", os.W_OK):
        raise CliError(f"--eeprom {eeprom}: directory {eeprom.parent} is missing or not writable")

    log_sink = None
    if args.log:

        def log_sink(cycle: int, msg: str) -> None:
            print(f"[{cycle / 20_000_000:10.4f}] {msg}", file=sys.stderr, flush=True)

    try:
        rig = Rig(seed=args.seed, eeprom_path=eeprom, rc_receiver=args.receiver, log_sink=log_sink)
    except Exception as exc:  # EEPROM image of the wrong size, unreadable file...
        raise CliError(f"cannot start the rig: {exc}") from None
    tracer = None
    if args.vcd:
        from emulator.host.vcd import VcdTracer

        try:
            tracer = VcdTracer(rig.mcu, args.vcd, rig.board)
        except OSError as exc:
            raise CliError(f"--vcd {args.vcd}: {exc.strerror}") from None
    # the port appears once the firmware's USART0 is listening (init step 3, < 1 ms),
    # so a client that talks at once is heard, as it would be by a powered board
    rig.run_until(UART_READY_S)
    try:
        if args.tcp:
            bridge = TcpBridge(rig.mcu.usart0, *args.tcp)
            name = bridge.url
        else:
            bridge = PtyBridge(rig.mcu.usart0, args.link)
            name = str(bridge.link or bridge.path)
    except (BridgeError, OSError) as exc:
        if tracer is not None:
            tracer.close()
        raise CliError(f"cannot open the serial endpoint: {exc}") from None
    print(f"serial: {name}", flush=True)

    stop = {"flag": False}

    def on_term(_sig: int, _frame: object) -> None:
        stop["flag"] = True

    old = signal.signal(signal.SIGTERM, on_term)
    interrupted = False
    try:
        run_paced(
            rig.mcu,
            args.seconds,
            [bridge],
            speed=args.speed or None,
            should_stop=lambda: stop["flag"],
        )
    except KeyboardInterrupt:
        interrupted = True
    finally:
        signal.signal(signal.SIGTERM, old)
        bridge.close()
        if tracer is not None:
            tracer.close()
    c = rig.counters()
    print(
        f"fcemu run: {'interrupted' if interrupted else 'stopped'} after {rig.time_s:.2f} s "
        f"emulated; {c['loops']} main loops, {c['overruns']} overruns, worst loop "
        f"{c['loop_max_us']} us, {c['serial_errors']} serial errors",
        file=sys.stderr,
        flush=True,
    )
    return 0

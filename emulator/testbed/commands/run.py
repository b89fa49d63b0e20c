"""``fcemu run``: the emulated FlightCtrl on a virtual serial port, resting on the ground.

Prints ``serial: <path>`` as its first line (flushed; with ``--rc``, ``rc: <path>`` of
the R/C port as its second, ``emulator/host/rc_port.py``), then serves any serial
client (pty or TCP) in real time (or ``--speed`` times real time) until
stopped; Ctrl-C ends cleanly with a short summary on stderr: the firmware's
counters and every serial drop (host bytes the link could not hold, receiver
overruns, bytes the host did not read, requests left unanswered). Option
values are checked in ``run`` (one line, status 1; see ``_args``), output
destinations before the rig starts; an error during the run (an EEPROM image
or VCD that cannot be written) stops it with the summary and one error line.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emulator.testbed.commands import _args
from protocol.cli_support import CliError

if TYPE_CHECKING:
    from emulator.host.bridges import Bridge
    from emulator.host.vcd import VcdTracer
    from emulator.testbed.rig import Rig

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
  fcemu run --pty --params fc.toml      # boot from these settings (fcgs params save)
  fcemu run --tcp 127.0.0.1:5760 --seconds 60 --speed 4
  fcemu run --pty --rc pty              # sticks from outside: fcgs rc <the rc: path>"""


def _hostport(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise CliError(f"--tcp expects HOST:PORT, got {text!r}")
    return host, int(port)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    _args.allow_negative_numbers(parser)
    parser.add_argument("--pty", action="store_true", help="serve a pseudo-terminal (default)")
    parser.add_argument("--tcp", metavar="HOST:PORT", help="serve TCP instead (one client)")
    parser.add_argument(
        "--link",
        metavar="PATH",
        help="also make PATH a symlink to the pty (taken over from a live emulator, with a "
        "notice; removed at exit only if it still points to this pty)",
    )
    parser.add_argument(
        "--link-overflow",
        choices=("drop", "block"),
        default="drop",
        help="host bytes beyond what the real link holds (4,352): 'drop' and count them "
        "(default) or 'block' the writer (left in the pty / socket)",
    )
    parser.add_argument(
        "--speed",
        default="1",
        metavar="X",
        help=f"emulated seconds per wall second, >= {_args.MIN_SPEED:g} (default 1 = real "
        "time; 'max' = unpaced)",
    )
    parser.add_argument("--seconds", metavar="S", help="stop after S emulated seconds")
    parser.add_argument(
        "--eeprom", metavar="FILE", help="EEPROM image file (4096 bytes; created if missing)"
    )
    add_params_argument(parser, "run")
    parser.add_argument(
        "--vcd",
        metavar="FILE",
        help="write VCD traces of the run: FILE the pins (1 us, for PulseView/sigrok), "
        "FILE's .cpu.vcd sibling the handlers, TWI and setpoints (10 ns, for GTKWave)",
    )
    parser.add_argument(
        "--seed", default="0", metavar="N", help=f"plant seed, 0..{_args.SEED_MAX} (default 0)"
    )
    parser.add_argument(
        "--receiver",
        choices=("sbus", "ppm"),
        default="sbus",
        help="which R/C receiver model is connected (default sbus)",
    )
    parser.add_argument(
        "--rc",
        metavar="pty|tcp:PORT",
        help="take the receiver's sticks from S.Bus frames on a pty or TCP port (printed as "
        "`rc: <path>` after the serial line; docs/emulator.md, 'R/C port'); without it the "
        "sticks rest (throttle closed)",
    )
    parser.add_argument(
        "--log", action="store_true", help="print the emulator log (init steps, warnings) on stderr"
    )
    add_camera_arguments(parser)


def add_params_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """``--params FILE`` (shared with ``fcemu fly``)."""
    parser.add_argument(
        "--params",
        type=Path,
        metavar="FILE",
        help="settings file (TOML, as 'fcgs params save' writes; all fields or some): the "
        f"EEPROM the firmware boots from holds the factory settings with these fields; a "
        f"block the firmware would refuse is refused before the {what} with its reason "
        "(docs/ground_station.md, 'fcgs params')",
    )


def load_params(path: Path, controller: str = "baseline", law: str = "hexamac") -> Any:
    """The ``--params`` file put into ``controller``'s and ``law``'s factory settings and
    checked (``emulator.testbed.params.load``); :class:`CliError` with the reason."""
    from emulator.testbed import params as params_mod

    try:
        return params_mod.load(path, controller, law)
    except params_mod.ParamsError as exc:
        raise CliError(f"--params {exc}") from None


def describe_params(params: Any) -> str:
    """``FILE: a = 1, b = 2`` (or ``FILE: the factory settings``) for a note."""
    changed = ", ".join(f"{k} = {v}" for k, v in params.changed.items())
    return f"{params.path}: {changed or 'the factory settings'}"


def add_camera_arguments(parser: argparse.ArgumentParser) -> None:
    """``--camera-port`` and ``--camera-rate`` (shared with ``fcemu fly``)."""
    parser.add_argument(
        "--camera-port",
        metavar="PORT",
        help="also serve the camera (true camera pose per frame, docs/vision.md) on TCP "
        "127.0.0.1:PORT; 0 picks a free port, printed as 'camera: HOST:PORT'",
    )
    parser.add_argument(
        "--camera-rate",
        default="60",
        metavar="HZ",
        help="camera frames per emulated second: 30, 60 or 120 (thesis table 5.5; default 60)",
    )


def camera_options(args: argparse.Namespace) -> tuple[int | None, int]:
    """``(port or None, rate Hz)`` from ``--camera-port`` / ``--camera-rate``, checked."""
    from vision.camera import RATES_HZ

    rate_text = str(args.camera_rate)
    if not rate_text.isdigit() or int(rate_text) not in RATES_HZ:
        raise CliError(f"--camera-rate must be 30, 60 or 120, got {rate_text}")
    if args.camera_port is None:
        return None, int(rate_text)
    port_text = str(args.camera_port)
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise CliError(f"--camera-port expects a TCP port 0..65535, got {port_text}")
    return int(port_text), int(rate_text)


def _warn(msg: str) -> None:
    print(f"fcemu run: warning: {msg}", file=sys.stderr, flush=True)


def link_report(bridge: Bridge, rig: Rig) -> str:
    """The link's and the firmware's drop counts, for the exit line."""
    b = bridge.counters()
    ser = rig.fw.serial
    return (
        f"link: {b['bytes_from_host']} bytes in, {b['bytes_dropped']} dropped (link buffer "
        f"full), {b['rx_overruns']} lost to overrun (DOR), {b['bytes_to_host']} bytes out, "
        f"{b['tx_dropped']} unread; {ser.frames_ok} requests acted on, "
        f"{ser.answers_dropped} unanswered (answer queue full)"
    )


def rig_f_cpu() -> int:
    from emulator.testbed.rig import F_CPU

    return int(F_CPU)


def camera_report(camera: Any) -> str:
    """The camera port's counts, for the exit line."""
    c = camera.counters()
    return (
        f"; camera: {c['camera_frames_sent']} frames sent, {c['camera_frames_dropped']} "
        f"dropped (client too slow), {c['camera_clients']} clients"
    )


def run(args: argparse.Namespace) -> int:
    from emulator.chip.eeprom import EepromImageError
    from emulator.host.bridges import BridgeError, PtyBridge, TcpBridge, run_paced
    from emulator.testbed.rig import Rig

    if args.pty and args.tcp:
        raise CliError("--pty and --tcp exclude each other")
    if args.link and args.tcp:
        raise CliError("--link only applies to --pty")
    tcp = _hostport(args.tcp) if args.tcp else None
    rc_kind, rc_port_no = _rc_spec(args.rc) if args.rc else (None, 0)
    seconds = _args.seconds("--seconds", args.seconds)
    speed = _args.speed("--speed", args.speed)
    seed = _args.seed("--seed", args.seed)
    eeprom = Path(args.eeprom) if args.eeprom else None
    if eeprom is not None:
        _args.check_output_file("--eeprom", eeprom)
    if args.vcd:
        from emulator.host.vcd import cpu_path

        _args.check_output_file("--vcd", Path(args.vcd))
        _args.check_output_file("--vcd", cpu_path(args.vcd))
    eeprom_existed = eeprom is not None and eeprom.exists()
    camera_port, camera_rate = camera_options(args)
    params = load_params(args.params) if args.params is not None else None

    log_sink = None
    if args.log:

        def log_sink(cycle: int, msg: str) -> None:
            print(f"[{cycle / 20_000_000:10.4f}] {msg}", file=sys.stderr, flush=True)

    try:
        rig = Rig(
            seed=seed,
            eeprom_path=eeprom,
            rc_receiver=args.receiver,
            log_sink=log_sink,
            eeprom_image=params.image() if params is not None else None,
        )
    except Exception as exc:  # EEPROM image of the wrong size, unreadable file...
        raise CliError(f"cannot start the rig: {exc}") from None
    tracer = None
    if args.vcd:
        from emulator.host.vcd import VcdTracer

        try:
            tracer = VcdTracer(rig.mcu, args.vcd, rig.board)
        except OSError as exc:
            raise CliError(f"--vcd {exc.filename or args.vcd}: {exc.strerror}") from None
    # the port appears once the firmware's USART0 is listening (init step 3, < 1 ms),
    # so a client that talks at once is heard, as it would be by a powered board
    try:
        rig.run_until(UART_READY_S)
        bridge: Bridge
        if tcp is not None:
            bridge = TcpBridge(rig.mcu.usart0, *tcp, overflow=args.link_overflow)
            name = bridge.url
        else:
            bridge = PtyBridge(rig.mcu.usart0, args.link, overflow=args.link_overflow)
            name = str(bridge.link or bridge.path)
    except (BridgeError, OSError, EepromImageError) as exc:
        _close_tracer(tracer)
        raise CliError(f"cannot open the serial endpoint: {exc}") from None
    camera = None
    if camera_port is not None:
        from emulator.testbed.camera import CameraPort, CameraPortError

        def truth() -> tuple[tuple[float, ...], tuple[float, ...]]:
            tr = rig.plant.truth
            return tr.position_m, tr.euler_rad

        try:
            camera = CameraPort(
                rig.mcu.schedule,
                lambda: rig.mcu.cycles,
                rig_f_cpu(),
                truth,
                rate_hz=camera_rate,
                port=camera_port,
            )
        except CameraPortError as exc:
            bridge.close()
            _close_tracer(tracer)
            raise CliError(str(exc)) from None
        camera.start()
    rc_port = None
    if rc_kind is not None:
        from emulator.host.rc_port import RcPort, RcPortError

        try:
            rc_port = RcPort(lambda: rig.mcu.cycles, rc_kind, port=rc_port_no)
        except RcPortError as exc:
            bridge.close()
            if camera is not None:
                camera.close()
            _close_tracer(tracer)
            raise CliError(f"--rc: {exc}") from None
        receiver = rig.board.sbus or rig.board.ppm
        assert receiver is not None  # the rig always connects one
        receiver.sticks = rc_port
    print(f"serial: {name}", flush=True)
    if camera is not None:
        print(f"camera: {camera.address}", flush=True)
    if rc_port is not None:
        print(f"rc: {rc_port.name}", flush=True)
    if params is not None:
        print(f"fcemu run: settings {describe_params(params)}", file=sys.stderr, flush=True)
    if isinstance(bridge, PtyBridge) and bridge.took_over:
        _warn(f"--link {bridge.link} pointed to {bridge.took_over}, a live pty; it now points here")

    stop = {"flag": False}
    notice = {"eeprom": False}

    def on_term(_sig: int, _frame: object) -> None:
        stop["flag"] = True

    def should_stop() -> bool:
        if not notice["eeprom"] and rig.fw is not None and rig.fw.eeprom_defaults:
            notice["eeprom"] = True
            if eeprom_existed and not args.log:
                problem = next(
                    (m for _, m in rig.mcu.log_lines if "factory defaults" in m), "not valid"
                )
                _warn(f"--eeprom {eeprom}: {problem.removeprefix('WARNING: ')} (rewritten)")
        return stop["flag"]

    old = signal.signal(signal.SIGTERM, on_term)
    wall0, emulated0 = time.monotonic(), rig.time_s
    interrupted = False
    failure: str | None = None
    try:
        ports: list[Any] = [bridge]
        if camera is not None:
            ports.append(camera)
        if rc_port is not None:
            ports.append(rc_port)
        run_paced(rig.mcu, seconds, ports, speed=speed, should_stop=should_stop)
    except KeyboardInterrupt:
        interrupted = True
    except EepromImageError as exc:
        failure = str(exc)
    except OSError as exc:  # the VCD trace's disk filled up, the pty failed...
        failure = f"{exc.filename or 'I/O'}: {exc.strerror or exc}"
    finally:
        signal.signal(signal.SIGTERM, old)
        bridge.close()
        if camera is not None:
            camera.close()
        if rc_port is not None:
            rc_port.close()
        closed = _close_tracer(tracer)
        if failure is None and closed is not None:
            failure = closed
    c = rig.counters()
    how = "failed" if failure else "interrupted" if interrupted else "stopped"
    print(
        f"fcemu run: {how} after {rig.time_s:.2f} s "
        f"emulated; {c['loops']} main loops, {c['overruns']} overruns, worst loop "
        f"{c['loop_max_us']} us, {c['serial_errors']} serial errors; {link_report(bridge, rig)}"
        + (camera_report(camera) if camera is not None else "")
        + (_rc_report(rc_port.counters()) if rc_port is not None else "")
        + _pace_report(rig.time_s - emulated0, time.monotonic() - wall0),
        file=sys.stderr,
        flush=True,
    )
    if failure:
        raise CliError(failure)
    return 0


def _rc_spec(text: str) -> tuple[str, int]:
    """``--rc pty`` or ``--rc tcp:PORT`` -> (kind, port)."""
    if text == "pty":
        return "pty", 0
    kind, sep, port = text.partition(":")
    if kind == "tcp" and sep and port.isdigit() and 0 <= int(port) <= 65535:
        return "tcp", int(port)
    raise CliError(f"--rc expects 'pty' or 'tcp:PORT', got {text!r}")


def _pace_report(emulated_s: float, wall_s: float) -> str:
    """How the run kept pace: a client paced by wall time (``fcgs rc --script``) needs to
    know when the emulator fell behind real time."""
    factor = emulated_s / wall_s if wall_s > 0 else 0.0
    return f"; {factor:.2f}x real time ({wall_s:.1f} s wall)"


def _rc_report(c: dict[str, int]) -> str:
    return (
        f"; rc: {c['frames']} S.Bus frames in, {c['frames_flagged_lost']} flagged lost,"
        f" {c['garbage_bytes']} bytes skipped"
    )


def _close_tracer(tracer: VcdTracer | None) -> str | None:
    """Close the VCD trace; the error as one line if it could not be finished."""
    if tracer is None:
        return None
    try:
        tracer.close()
    except OSError as exc:
        return f"--vcd {exc.filename or 'trace'}: {exc.strerror or exc} (the trace is incomplete)"
    return None

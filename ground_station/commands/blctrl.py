"""``fcgs blctrl PORT get|set``: the BL-Ctrl motor controllers' parameters, through the FlightCtrl."""

from __future__ import annotations

import argparse

from ground_station.link import Link, LinkError
from protocol.cli_support import CliError
from protocol.messages import BlCtrlResult, build_payload

NAME = "blctrl"
HELP = "read and write the BL-Ctrls' parameters through the FlightCtrl ('u'/'w' -> 'W')"
DESCRIPTION = """\
Thesis 5.2.3: the FlightCtrl can "get and set each of the motor controller
parameters". Each BL-Ctrl (motors 1..6 on the TWI bus) holds a current limit (A),
a temperature limit (deg C), a maximum setpoint (0..255) and a bit configuration.
The FlightCtrl forwards them only while the motors are off.

  get [MOTOR ...]            read back what each BL-Ctrl holds ('u' -> 'W'; default: all six)
  set MOTOR NAME=VALUE ...   read the motor's parameters, change the named ones, write
                             them ('w'); the FlightCtrl reads them back and the answer
                             says whether the BL-Ctrl now holds what was written

NAME is current_limit_a, temperature_limit_c, max_setpoint or bitconfig (0..255 each).
Exit status 1 when a BL-Ctrl is absent, does not answer, holds other values than
written (mismatch), the read back is damaged (checksum), or the motors run.

examples:
  fcgs blctrl /tmp/fc get
  fcgs blctrl /tmp/fc set 3 max_setpoint=200 current_limit_a=30"""

FIELDS = ("current_limit_a", "temperature_limit_c", "max_setpoint", "bitconfig")
UNITS = {"current_limit_a": " A", "temperature_limit_c": " C", "max_setpoint": "", "bitconfig": ""}
RESULT_NAMES = {v: k for k, v in BlCtrlResult.items()}
RESULT_TEXT = {
    "absent": "not found at boot",
    "nack": "did not answer on the bus",
    "refused_running": "refused: the motors are running",
    "invalid": "invalid request",
    "mismatch": "holds other values than written",
    "checksum": "read back with a wrong checksum",
}
PARAM_ROUND_WAIT_FACTOR = 3
"""The 'W' answer follows one or two TWI rounds of the FlightCtrl (one 7.8 ms frame
each) after the request; waited for this many ``--timeout`` periods, once (a repeated
'w' would write again)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("url", metavar="PORT", help="serial device path or pyserial URL")
    parser.add_argument(
        "--timeout", type=float, default=1.0, metavar="S", help="seconds per request (default 1)"
    )
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    p = sub.add_parser("get", help="print what the BL-Ctrls hold (default: all six)")
    p.add_argument("motors", nargs="*", type=int, metavar="MOTOR", help="1..6")
    p = sub.add_parser("set", help="change parameters of one BL-Ctrl")
    p.add_argument("motor", type=int, metavar="MOTOR", help="1..6")
    p.add_argument("assignments", nargs="+", metavar="NAME=VALUE", help="decimal 0..255")


def _motor(n: int) -> int:
    if not 1 <= n <= 6:
        raise CliError(f"motor {n} is not one of 1..6")
    return n - 1


def _assignment(text: str) -> tuple[str, int]:
    name, sep, value = text.partition("=")
    if not sep or name not in FIELDS:
        raise CliError(f"{text!r}: expected NAME=VALUE with NAME one of {', '.join(FIELDS)}")
    try:
        v = int(value, 10)
    except ValueError:
        raise CliError(f"{text!r}: {value!r} is not a decimal integer") from None
    if not 0 <= v <= 255:
        raise CliError(f"{text!r}: {v} is outside 0..255")
    return name, v


def format_params(motor: int, params: dict[str, int]) -> str:
    """``motor N: current_limit_a 30 A, ...`` (motor 1..6)."""
    return f"motor {motor}: " + ", ".join(f"{f} {params[f]}{UNITS[f]}" for f in FIELDS)


def _ask(link: Link, command: str, payload: bytes, motor0: int, timeout_s: float, attempts: int):
    rec = link.request(
        command,
        payload,
        "W",
        timeout_s=timeout_s,
        attempts=attempts,
        accept=lambda r: r.message is not None and r.message.fields["params"]["motor"] == motor0,
    )
    assert rec.message is not None
    f = rec.message.fields
    return RESULT_NAMES.get(int(f["result"]), str(f["result"])), {
        n: int(f["params"][n]) for n in FIELDS
    }


def read_params(link: Link, motor0: int, timeout_s: float) -> tuple[str, dict[str, int]]:
    """('ok' or the failure's name, the parameters) of BL-Ctrl ``motor0`` (0..5) by 'u'."""
    return _ask(link, "u", build_payload("u", motor=motor0), motor0, timeout_s, 3)


def run(args: argparse.Namespace) -> int:
    if not args.timeout > 0:
        raise CliError(f"--timeout {args.timeout} must be positive")
    wait = PARAM_ROUND_WAIT_FACTOR * args.timeout
    if args.action == "get":
        motors = [_motor(n) for n in args.motors] or list(range(6))
    else:
        motor0 = _motor(args.motor)
        changes = dict(_assignment(a) for a in args.assignments)
    status = 0
    try:
        with Link(args.url, reconnect=False) as link:
            if args.action == "get":
                for m in motors:
                    result, params = read_params(link, m, wait)
                    if result == "ok":
                        print(format_params(m + 1, params))
                    else:
                        print(f"motor {m + 1}: {RESULT_TEXT.get(result, result)}")
                        status = 1
                return status
            result, before = read_params(link, motor0, wait)
            if result != "ok":
                print(f"motor {motor0 + 1}: {RESULT_TEXT.get(result, result)}")
                return 1
            block = {**before, **changes}
            payload = build_payload("w", motor=motor0, **block)
            result, after = _ask(link, "w", payload, motor0, wait, 1)
    except LinkError as exc:
        raise CliError(str(exc)) from None
    changed = ", ".join(f"{n} {before[n]} -> {block[n]}" for n in FIELDS if before[n] != block[n])
    print(f"motor {motor0 + 1}: {changed or 'no change'}")
    if result == "ok":
        print(f"written and read back: {format_params(motor0 + 1, after)}")
        return 0
    print(f"motor {motor0 + 1}: {RESULT_TEXT.get(result, result)}")
    if result == "mismatch":
        print(f"read back: {format_params(motor0 + 1, after)}")
    return 1

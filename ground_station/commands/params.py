"""``fcgs params PORT get|set|save|load``: the FlightCtrl's settings block over the serial link."""

from __future__ import annotations

import argparse
from typing import Any

from ground_station.commands._common import write_output
from ground_station.commands.version import format_version
from ground_station.link import Link, LinkError
from protocol.cli_support import CliError
from protocol.messages import SETTINGS_LIMITS, SettingsResult, build_payload
from protocol.settings_file import (
    FIELDS,
    SettingsFileError,
    check_names,
    format_line,
    format_settings_file,
    parse_assignment,
    read_settings_file,
    wire_range,
)

NAME = "params"
HELP = "read and write the FlightCtrl's settings ('q' -> 'Q', 's' -> 'S'): get, set, save, load"
DESCRIPTION = """\
The FlightCtrl's tunables live in its EEPROM settings block (versioned, with a
CRC; protocol.messages.Settings, docs/protocol.md). This command reads it with
'q' (answer 'Q') and writes it with 's' (answer 'S': accepted, or refused with
the offending field and the reason). PORT is a device path or pyserial URL, as
for the other fcgs commands (the serial: line of fcemu run).

  get [NAME ...]         print every field, or the named ones: NAME = value  # meaning
  set NAME=VALUE ...     read the block, change the fields, write it, read it back;
                         prints the changes and 'accepted', or 'refused: FIELD: REASON'
                         (exit status 1; the block read back is unchanged)
  save FILE              the block as a settings file (TOML; header: block version
                         and the FlightCtrl's version answer)
  load FILE              a settings file (all fields or some): checked here against
                         the protocol's limits first, then written like set

The FlightCtrl checks what this command cannot know (channels used twice, idle
below maximum, the fields fixed by its build) and answers with its reason; it
refuses every write while the motors run. An accepted block takes effect at
once and is in the EEPROM when the 'S' answer comes.

examples:
  fcgs params /tmp/fc get failsafe_throttle
  fcgs params /tmp/fc set failsafe_throttle=400 failsafe_timeout_ms=800
  fcgs params /tmp/fc save fc.toml; fcgs params /tmp/fc load fc.toml"""

WRITE_WAIT_FACTOR = 3
"""The 'S' answer to an accepted 's' comes after the EEPROM write (one byte per 7.8 ms
main-loop frame, at most 39 bytes: 0.3 s); it is awaited for this many ``--timeout``
periods, once (a second 's' would start a second write)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("url", metavar="PORT", help="serial device path or pyserial URL")
    timeout_help = "seconds to wait per request (default 1; the write's answer: 3x that)"
    parser.add_argument("--timeout", type=float, default=1.0, metavar="S", help=timeout_help)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--timeout", type=float, default=argparse.SUPPRESS, metavar="S", help=timeout_help
    )
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    fmt = argparse.RawDescriptionHelpFormatter
    p = sub.add_parser(
        "get",
        parents=[common],
        formatter_class=fmt,
        help="print the settings (every field, or the named ones)",
    )
    p.add_argument("names", nargs="*", metavar="NAME", help="fields to print (default: all)")
    p = sub.add_parser(
        "set", parents=[common], formatter_class=fmt, help="change fields and write the block ('s')"
    )
    p.add_argument("assignments", nargs="+", metavar="NAME=VALUE", help="decimal integers")
    p = sub.add_parser(
        "save",
        parents=[common],
        formatter_class=fmt,
        help="write the block to a settings file (TOML)",
    )
    p.add_argument("file", metavar="FILE", help="output file (written whole or not at all)")
    p = sub.add_parser(
        "load",
        parents=[common],
        formatter_class=fmt,
        help="write the fields of a settings file to the FlightCtrl",
    )
    p.add_argument("file", metavar="FILE", help="settings file (as save writes it)")


def run(args: argparse.Namespace) -> int:
    if not args.timeout > 0:
        raise CliError(f"--timeout {args.timeout} must be positive")
    changes: dict[str, int] = {}
    try:
        if args.action == "get":
            check_names(args.names)
        elif args.action == "set":
            for text in args.assignments:
                name, value = parse_assignment(text)
                changes[name] = value
        elif args.action == "load":
            changes = read_settings_file(args.file)
    except SettingsFileError as exc:
        raise CliError(str(exc)) from None
    if args.action == "set":
        for name, value in changes.items():
            kind, lo, hi = wire_range(name)
            if not lo <= value <= hi:  # cannot travel: refused here, with the FlightCtrl's text
                limit = SETTINGS_LIMITS[name]
                print(
                    f"refused: {name}: out of range {limit[0]}..{limit[1]}"
                    f" (not sent: {value} does not fit the field, {kind})"
                )
                return 1
    try:
        with Link(args.url, reconnect=False) as link:
            if args.action == "get":
                block = read_block(link, args.timeout)
                for name in args.names or FIELDS:
                    print(format_line(name, block[name]))
                return 0
            if args.action == "save":
                return _save(link, args)
            return _write(link, changes, args.timeout)
    except LinkError as exc:
        raise CliError(str(exc)) from None


def read_block(link: Link, timeout_s: float) -> dict[str, int]:
    """The active settings block ('q' 0 -> 'Q'), field -> value."""
    rec = link.request("q", build_payload("q", index=0), "Q", timeout_s=timeout_s)
    assert rec.message is not None
    return {name: int(rec.message.fields[name]) for name in FIELDS}


def _save(link: Link, args: argparse.Namespace) -> int:
    block = read_block(link, args.timeout)
    try:
        version = format_version(link.version(timeout_s=args.timeout).fields)
    except LinkError:
        version = "FlightCtrl version: no answer to 'v'"
    header = [
        f"Hexamac FlightCtrl settings block, version {block['version']}"
        " (protocol.messages.Settings, docs/protocol.md)",
        f"read from {args.url} by fcgs params save; {version}",
        "load with: fcgs params PORT load FILE, fcemu run --params FILE, fcemu fly --params FILE",
        "",
    ]
    text = format_settings_file(block, header)
    write_output(args.file, lambda f: f.write(text))
    print(f"saved {len(block)} fields to {args.file}")
    return 0


def _diff(a: dict[str, int], b: dict[str, int]) -> str:
    return ", ".join(f"{n} {a[n]} -> {b[n]}" for n in FIELDS if a[n] != b[n])


def _write(link: Link, changes: dict[str, int], timeout_s: float) -> int:
    """Read the block, apply ``changes``, write it with 's', report the 'S' answer, and
    check by reading back that the block is what was written (accepted) or what it was
    before (refused). Returns the exit status: 0 accepted, 1 refused."""
    before = read_block(link, timeout_s)
    block = {**before, **changes}
    rec = link.request(
        "s",
        build_payload("s", block),
        "S",
        timeout_s=WRITE_WAIT_FACTOR * timeout_s,
        attempts=1,
    )
    reply: Any = rec.message
    after = read_block(link, timeout_s)
    if reply.result == SettingsResult["accepted"]:
        if after != block:
            raise CliError(f"accepted, but the block read back differs: {_diff(block, after)}")
        for name in FIELDS:
            if before[name] != block[name]:
                print(f"{name}: {before[name]} -> {block[name]}")
        print("accepted")
        return 0
    if after != before:
        raise CliError(f"refused, but the block read back changed: {_diff(before, after)}")
    field = int(reply.field)
    where = f"{FIELDS[field]}: " if field < len(FIELDS) else ""
    print(f"refused: {where}{reply.reason}")
    return 1

"""Shared plumbing for the two console programs (``fcemu`` and ``fcgs``).

It lives in ``protocol`` (the leaf package both sides may import) so that the
emulator and the ground station share it without crossing the import rules of
``docs/architecture.md``; it has nothing to do with the wire format.

Each subcommand is one module in a ``commands`` package that defines::

    NAME: str                       # the subcommand word
    HELP: str                       # one line for ``--help``
    def add_arguments(parser: argparse.ArgumentParser) -> None: ...
    def run(args: argparse.Namespace) -> int: ...   # exit status

Modules are discovered, so adding a subcommand never edits the CLI itself,
and only subcommands that exist are listed.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import pkgutil
import sys
from collections.abc import Sequence
from importlib import metadata
from types import ModuleType


def package_version() -> str:
    """Installed distribution version of ``hexamac`` (or the source tree's)."""
    try:
        return metadata.version("hexamac")
    except metadata.PackageNotFoundError:  # running from a source tree
        return "0+unknown"


def discover(package: str) -> list[ModuleType]:
    """Import every subcommand module of ``package``, sorted by NAME."""
    pkg = importlib.import_module(package)
    mods = []
    for info in pkgutil.iter_modules(pkg.__path__):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{package}.{info.name}")
        if hasattr(mod, "NAME") and hasattr(mod, "run"):
            mods.append(mod)
    return sorted(mods, key=lambda m: m.NAME)


def build_parser(prog: str, description: str, package: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description=description,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"{prog} {package_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod in discover(package):
        p = sub.add_parser(
            mod.NAME,
            help=mod.HELP,
            description=getattr(mod, "DESCRIPTION", mod.HELP),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def run_cli(prog: str, description: str, package: str, argv: Sequence[str] | None) -> int:
    parser = build_parser(prog, description, package)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        status = int(args._run(args) or 0)
        sys.stdout.flush()  # here, not at exit, so that a failure is reported like any other
        return status
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        silence_stdout()
        return 0
    except CliError as exc:
        print(f"{prog} {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        # An I/O error no subcommand anticipated (typically stdout on a full disk:
        # ``> /dev/full``): still one line, no traceback.
        if exc.filename:
            where = f"{exc.filename}: "
        else:
            where = "cannot write stdout: " if _stdout_broken() else ""
        print(f"{prog} {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        silence_stdout()
        return 1
    except MemoryError:
        print(f"{prog} {args.command}: error: out of memory", file=sys.stderr)
        return 1


def _stdout_broken() -> bool:
    """True when flushing stdout fails (so it was stdout that could not be written)."""
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        return True
    return False


def silence_stdout() -> None:
    """Point file descriptor 1 at /dev/null after a failed write to stdout.

    The interpreter flushes ``sys.stdout`` once more at exit; with the output
    broken (a full disk, a closed pipe) that flush would print a second error
    with a traceback-like "Exception ignored" message.
    """
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


class CliError(Exception):
    """A user-facing error: printed as one line, no traceback, exit status 1."""

"""Helpers shared by the offline ``fcgs`` subcommands (not a subcommand: leading underscore)."""

from __future__ import annotations

import contextlib
import os
import stat
import sys
import tempfile
from collections.abc import Callable
from typing import IO, Any

from ground_station.capture import (
    CaptureContents,
    CaptureError,
    parse_capture,
    read_bounded,
    read_capture,
)
from protocol.cli_support import CliError


def load(path: str, prog: str) -> CaptureContents:
    """Read a capture or raw byte file (``-``: stdin); report skipped ranges on stderr."""
    try:
        if path == "-":
            if sys.stdin.isatty():
                raise CaptureError("stdin is a terminal; pipe or redirect a capture to it")
            contents = parse_capture(read_bounded(sys.stdin.buffer, "stdin"))
        else:
            contents = read_capture(path)
    except CaptureError as exc:
        raise CliError(str(exc)) from None
    report_skipped(contents, prog)
    return contents


def report_skipped(contents: CaptureContents, prog: str) -> None:
    """One stderr line per damaged range, then a total: exactly what was not replayed."""
    for s in contents.skipped:
        print(f"{prog}: capture: {s.describe()}", file=sys.stderr)
    if contents.skipped:
        print(
            f"{prog}: capture: {len(contents.records)} intact records replayed;"
            f" {contents.skipped_bytes} of {contents.total_bytes} bytes skipped"
            f" in {len(contents.skipped)} ranges",
            file=sys.stderr,
        )


def write_output(path: str, write: Callable[[IO[str]], object]) -> None:
    """Write a text output file whole or not at all (see :func:`write_output_bytes`)."""
    _write(path, write, "w")


def write_output_bytes(path: str, data: bytes) -> None:
    """Write a binary output file whole or not at all (see :func:`_write`)."""
    _write(path, lambda f: f.write(data), "wb")


def _write(path: str, write: Callable[[IO[Any]], object], mode_str: str) -> None:
    """Write a text output file whole or not at all; :class:`CliError` on failure.

    A regular file (or a new one) is written to a temporary file beside it and
    renamed over the target only once complete, so a full disk leaves the old
    file (or none) and no temporary behind. Anything else (``/dev/stdout``, a
    FIFO, ``/dev/full``) is written directly.
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        regular = True
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask  # what open() would have given a new file
    except OSError as exc:
        raise CliError(f"cannot write {path}: {exc.strerror or exc}") from None
    else:
        regular = stat.S_ISREG(st.st_mode)
        mode = stat.S_IMODE(st.st_mode)
    try:
        if not regular:
            with open(path, mode_str, **_text(mode_str)) as f:
                write(f)
            return
        directory = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(prefix=".", suffix=".tmp", dir=directory)
        try:
            with os.fdopen(fd, mode_str, **_text(mode_str)) as f:
                write(f)
            os.chmod(tmp, mode)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except OSError as exc:
        raise CliError(f"cannot write {path}: {exc.strerror or exc}") from None


def _text(mode_str: str) -> dict[str, Any]:
    return {} if "b" in mode_str else {"newline": ""}

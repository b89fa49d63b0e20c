"""Argument checks shared by the ``fcemu`` commands: one style for every range error.

Options are parsed as text by argparse and checked here, so that a value out of
range is one line on stderr and exit status 1 (``protocol.cli_support.CliError``),
never argparse's usage text and status 2, and never a traceback from a value
that converts but overflows later (``inf``, ``1e-300``). ``allow_negative_numbers``
makes the parser read ``--seconds -inf`` as a value, so the check can refuse it.

Output destinations are checked before a run starts (``check_output_file``,
``check_output_dir``): a run that cannot write its results is refused up front.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
from pathlib import Path

from protocol.cli_support import CliError

SEED_MAX = 2**32 - 1
"""Largest plant / noise seed (the plant seeds numpy's generator with a uint32)."""
MIN_SPEED = 1e-3
"""Slowest pacing accepted: 1 emulated ms per wall second."""
MAX_SECONDS = 1e7
"""Longest run accepted, emulated seconds (about 116 days)."""

_NUMBER_LIKE = re.compile(r"^-(\d|\.\d|inf|infinity|nan)", re.IGNORECASE)


def allow_negative_numbers(parser: argparse.ArgumentParser) -> None:
    """Let ``parser`` take ``-inf``, ``-1``, ``-nan`` as option values (checked later)."""
    parser._negative_number_matcher = _NUMBER_LIKE  # type: ignore[attr-defined]


def number(option: str, text: str) -> float:
    """``text`` as a float, or a one-line ``CliError``."""
    try:
        return float(text)
    except ValueError:
        raise CliError(f"{option} expects a number, got {text!r}") from None


def seconds(option: str, text: str | None) -> float | None:
    """A positive, finite duration up to :data:`MAX_SECONDS` (None stays None)."""
    if text is None:
        return None
    v = number(option, text)
    if not (math.isfinite(v) and 0 < v <= MAX_SECONDS):
        raise CliError(
            f"{option} must be a positive number of seconds up to {MAX_SECONDS:g}, got {text}"
        )
    return v


def speed(option: str, text: str, allow_max: bool = True) -> float | None:
    """Pacing factor (emulated / wall seconds) >= :data:`MIN_SPEED`; ``max`` -> None."""
    if allow_max and text == "max":
        return None
    v = number(option, text)
    if not (math.isfinite(v) and v >= MIN_SPEED):
        hint = " ('max' runs unpaced)" if allow_max else ""
        raise CliError(f"{option} must be a finite number >= {MIN_SPEED:g}{hint}, got {text}")
    return v


def seed(option: str, text: str) -> int:
    """An integer seed in 0..:data:`SEED_MAX`."""
    try:
        v = int(text, 0)
    except ValueError:
        raise CliError(f"{option} expects an integer, got {text!r}") from None
    if not 0 <= v <= SEED_MAX:
        raise CliError(f"{option} must be in 0..{SEED_MAX}, got {text}")
    return v


def _probe(directory: Path, option: str, shown: Path) -> None:
    """Create and remove a small file in ``directory``: writable, not full."""
    probe = directory / f".fcemu-probe-{os.getpid()}.tmp"
    try:
        with open(probe, "wb") as fh:
            fh.write(b"\0" * 512)
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as exc:
        raise CliError(
            f"{option} {shown}: directory {directory} is not writable ({exc.strerror})"
        ) from None
    finally:
        with contextlib.suppress(OSError):
            probe.unlink()


def check_output_file(option: str, path: Path) -> None:
    """``path`` can be written: a regular file or a new name in a writable directory."""
    if path.exists() and not path.is_file():
        raise CliError(f"{option} {path}: not a regular file")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise CliError(f"{option} {path}: directory {parent} is missing or not writable")
    _probe(parent, option, path)


def check_output_dir(option: str, path: Path) -> None:
    """``path`` is (or can be made) a writable directory; it is created."""
    if path.exists() and not path.is_dir():
        raise CliError(f"{option} {path} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"{option} {path}: cannot create the directory ({exc.strerror})") from None
    _probe(path, option, path)

"""Locate the tools the flash-equivalence run needs, with a clear error if one is missing.

Needed: ``avr-gcc`` (Debian ``gcc-avr``) with avr-libc's headers, a host C
compiler (``cc``/``gcc``) and libsimavr's headers and library (Debian
``simavr`` and ``libsimavr-dev``). ``scripts/setup.sh`` installs them.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

INSTALL_HINT = (
    "install them with `bash scripts/setup.sh` "
    "(or `apt-get install gcc-avr avr-libc simavr libsimavr-dev`)"
)

AVR_LIBC_HEADER = Path("/usr/lib/avr/include/avr/io.h")
SIMAVR_HEADER_DIRS = (Path("/usr/include/simavr"), Path("/usr/local/include/simavr"))


class ToolchainError(RuntimeError):
    """A tool the flash-equivalence run needs is missing or failed."""


@dataclass(frozen=True)
class Toolchain:
    """Paths of the tools found."""

    avr_gcc: str
    host_cc: str
    simavr_include: Path  # the directory that holds ``simavr/sim_avr.h``


def find_toolchain() -> Toolchain:
    """Find every tool, or raise :class:`ToolchainError` naming all that are missing."""
    missing: list[str] = []
    avr_gcc = shutil.which("avr-gcc")
    if avr_gcc is None:
        missing.append("avr-gcc (Debian package gcc-avr)")
    # avr-gcc may know another sysroot; only complain about Debian's layout
    debian_avr_gcc = avr_gcc is not None and Path(avr_gcc).resolve().parent == Path("/usr/bin")
    if debian_avr_gcc and not AVR_LIBC_HEADER.exists():
        missing.append(f"avr-libc headers ({AVR_LIBC_HEADER}; Debian package avr-libc)")
    host_cc = shutil.which("cc") or shutil.which("gcc")
    if host_cc is None:
        missing.append("a host C compiler (cc or gcc)")
    include = next((d.parent for d in SIMAVR_HEADER_DIRS if (d / "sim_avr.h").exists()), None)
    if include is None:
        missing.append("libsimavr headers (simavr/sim_avr.h; Debian package libsimavr-dev)")
    if missing:
        raise ToolchainError(
            "flash-equivalence needs tools that are not installed: "
            + "; ".join(missing)
            + "; "
            + INSTALL_HINT
        )
    assert avr_gcc is not None and host_cc is not None and include is not None
    return Toolchain(avr_gcc=avr_gcc, host_cc=host_cc, simavr_include=include)

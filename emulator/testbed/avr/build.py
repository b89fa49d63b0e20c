"""Build the simavr host runner and the AVR harness ELF, cached by content hash.

Both products live under ``firmware/avr/build/`` (git-ignored), in a directory
named after a hash of every input (sources, generated header, flags, constant
overrides), so a build happens only when something changed and two variants
(e.g. the deliberately altered constant of the tests) never overwrite each
other.

The AVR flags are those of a real FlightCtrl build: ``-mmcu=atmega1284p
-DF_CPU=20000000UL -Os``, C99, every warning an error.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import re
import shutil
import subprocess
import tempfile
from collections.abc import Mapping
from pathlib import Path

from emulator.testbed.avr.toolchain import Toolchain, ToolchainError, find_toolchain

MCU = "atmega1284p"
F_CPU_HZ = 20_000_000
AVR_CFLAGS: tuple[str, ...] = (
    f"-mmcu={MCU}",
    f"-DF_CPU={F_CPU_HZ}UL",
    "-Os",
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-Werror",
)
HOST_CFLAGS: tuple[str, ...] = ("-O2", "-std=gnu99", "-Wall", "-Wextra", "-Werror")
HOST_LIBS: tuple[str, ...] = ("-lsimavr",)

RUNNER_SOURCE = "runner/hexamac_simavr.c"
CODEC_SOURCES = ("harness.c", "mk_codec.c", "handlers.c")
"""Always linked: the harness, the MK codec and the handlers' C twins (handlers.c)."""
LAW_SOURCES = ("law.c",)
LAW_CONSTANTS_HEADER = "law_constants.h"
LAW_HEADERS: dict[str, str] = {
    "hexamac": LAW_CONSTANTS_HEADER,
    "thesis": "law_constants_thesis.h",
    "thesis-printed": "law_constants_thesis_printed.h",
}
"""The generated header of each law (``firmware.design.gains.LAWS``); the chosen one is
staged as ``law_constants.h``, the name ``law.c`` includes."""
ADAPTIVE_SOURCES = ("adaptive.c", "ftc.c")
"""The adaptive law of chapter 3 (firmware/law/adaptive.py's twin) and its FlightCtrl glue
(firmware/law/ftc.py's twin), linked with the law."""
ADAPTIVE_HEADERS = ("adaptive.h", "adaptive_constants.h", "ftc.h")


def avr_source_dir() -> Path:
    """``firmware/avr/`` of this source tree (found without importing ``firmware``)."""
    spec = importlib.util.find_spec("firmware")
    if spec is None or not spec.submodule_search_locations:
        raise ToolchainError("cannot locate the firmware package (is hexamac installed?)")
    return Path(next(iter(spec.submodule_search_locations))) / "avr"


def build_root() -> Path:
    """Where build products go: ``$HEXAMAC_AVR_BUILD`` or ``firmware/avr/build``."""
    env = os.environ.get("HEXAMAC_AVR_BUILD")
    return Path(env) if env else avr_source_dir() / "build"


def _digest(parts: list[bytes]) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(len(p).to_bytes(8, "little"))
        h.update(p)
    return h.hexdigest()[:16]


def _new_build_dir(prefix: str) -> Path:
    """A fresh staging directory under :func:`build_root` (a clear error if it cannot be made)."""
    root = build_root()
    try:
        root.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=prefix, dir=root))
    except OSError as exc:
        raise ToolchainError(
            f"cannot write build products under {root} ({exc.strerror or exc}); "
            "point HEXAMAC_AVR_BUILD at a writable directory"
        ) from None


def _run(cmd: list[str], what: str) -> None:
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        msg = (res.stderr or res.stdout).strip()
        raise ToolchainError(f"{what} failed ({' '.join(cmd[:1])}):\n{msg}")


def _publish(tmp: Path, final: Path) -> None:
    """Move a finished build directory into place (another process may have won)."""
    try:
        tmp.rename(final)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
        if not final.exists():
            raise


def build_runner(tc: Toolchain | None = None) -> Path:
    """Compile ``firmware/avr/runner/hexamac_simavr.c`` against libsimavr; return the binary."""
    tc = tc or find_toolchain()
    src = avr_source_dir() / RUNNER_SOURCE
    key = _digest([src.read_bytes(), " ".join(HOST_CFLAGS + HOST_LIBS).encode()])
    final = build_root() / f"runner-{key}"
    exe = final / "hexamac_simavr"
    if exe.exists():
        return exe
    tmp = _new_build_dir("runner-tmp-")
    cmd = [tc.host_cc, *HOST_CFLAGS, f"-I{tc.simavr_include}", "-o", str(tmp / exe.name), str(src)]
    _run([*cmd, *HOST_LIBS], "building the simavr runner")
    _publish(tmp, final)
    return exe


_DEFINE = re.compile(r"^(\s*#\s*define\s+)([A-Za-z_][A-Za-z0-9_]*)(\s+)(.+?)\s*$", re.M)


def patch_constants(header: str, overrides: Mapping[str, int]) -> str:
    """``header`` with the value of each ``#define NAME value`` in ``overrides`` replaced.

    Raises :class:`ValueError` naming any constant the header does not define.
    """
    seen: set[str] = set()

    def sub(m: re.Match[str]) -> str:
        name = m.group(2)
        if name not in overrides:
            return m.group(0)
        seen.add(name)
        return f"{m.group(1)}{name}{m.group(3)}({int(overrides[name])})"

    out = _DEFINE.sub(sub, header)
    missing = sorted(set(overrides) - seen)
    if missing:
        raise ValueError(f"{LAW_CONSTANTS_HEADER} defines no {', '.join(missing)}")
    return out


def law_sources_present(law: str = "hexamac") -> bool:
    """Whether the C law and the generated constants header of ``law`` exist."""
    d = avr_source_dir()
    return all(
        (d / s).exists()
        for s in (*LAW_SOURCES, LAW_HEADERS[law], *ADAPTIVE_SOURCES, *ADAPTIVE_HEADERS)
    )


def build_harness(
    with_law: bool = False,
    *,
    law: str = "hexamac",
    constant_overrides: Mapping[str, int] | None = None,
    tc: Toolchain | None = None,
    reversible_rotor: int = 0,
) -> Path:
    """Compile the AVR harness; return its ELF.

    ``with_law`` links the C law in (``law.c``, with the record layouts and
    constants of the generated header of ``law`` (``LAW_HEADERS``: ``law_constants.h``
    for hexamac, ``law_constants_thesis.h`` ...), staged as ``law_constants.h``) and
    the adaptive law (``adaptive.c``, ``adaptive_constants.h``; harness requests 'a',
    'A', 'B', 'Q') with its FlightCtrl glue (``ftc.c``; requests 'g', 'G', 'P').
    ``constant_overrides`` builds a variant with those header values replaced (for the
    test that an altered constant is caught). ``reversible_rotor`` 1..6 builds the
    firmware option of that name (NOT THE HARDWARE: ``-DHX_REVERSIBLE_ROTOR``, the
    direction marker in handlers.c's TWI round); 0, the default, is the hardware build.
    Sources are staged into the build directory, so a patched header never touches the
    tree.
    """
    if not 0 <= reversible_rotor <= 6:
        raise ValueError(f"reversible_rotor must be 0..6, got {reversible_rotor}")
    tc = tc or find_toolchain()
    src_dir = avr_source_dir()
    if law not in LAW_HEADERS:
        raise ValueError(f"law must be one of {', '.join(LAW_HEADERS)}, got {law!r}")
    if constant_overrides and not with_law:
        raise ValueError("constant overrides need the law (with_law=True)")
    if law != "hexamac" and not with_law:
        raise ValueError("a law's constants need the law (with_law=True)")
    names = list(CODEC_SOURCES) + ["mk_codec.h", "handlers.h"]
    if with_law:
        if not law_sources_present(law):
            raise ToolchainError(
                f"the C law is not there: need {', '.join(LAW_SOURCES)} and "
                f"{LAW_HEADERS[law]} in {src_dir}"
            )
        names += [*LAW_SOURCES, "law.h", LAW_CONSTANTS_HEADER]
        names += [*ADAPTIVE_SOURCES, *ADAPTIVE_HEADERS]
    files: dict[str, bytes] = {
        n: (src_dir / (LAW_HEADERS[law] if n == LAW_CONSTANTS_HEADER else n)).read_bytes()
        for n in names
    }
    if constant_overrides:
        text = files[LAW_CONSTANTS_HEADER].decode()
        files[LAW_CONSTANTS_HEADER] = patch_constants(text, constant_overrides).encode()
    defines = [f"-DHARNESS_HAVE_LAW={1 if with_law else 0}"]
    if reversible_rotor:
        defines.append(f"-DHX_REVERSIBLE_ROTOR={reversible_rotor}")
    parts = [n.encode() + b"\0" + files[n] for n in sorted(files)]
    parts.append(" ".join(AVR_CFLAGS + tuple(defines)).encode())
    key = _digest(parts)
    final = build_root() / f"harness-{key}"
    elf = final / "harness.elf"
    if elf.exists():
        return elf
    tmp = _new_build_dir("harness-tmp-")
    for n, data in files.items():
        (tmp / n).write_bytes(data)
    c_files = [str(tmp / n) for n in names if n.endswith(".c")]
    _run([tc.avr_gcc, *AVR_CFLAGS, *defines, "-o", str(tmp / elf.name), *c_files], "avr-gcc")
    _publish(tmp, final)
    return elf

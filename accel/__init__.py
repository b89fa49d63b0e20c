"""The compiled build of the hot modules: mypyc output, used only when it matches the sources.

Information
-----------
The emulator, the firmware and the plant are plain Python, and plain Python is
the reference: every behaviour is defined by the ``.py`` files. For speed the
modules on the closed loop's hot path (``COMPILED``) can also be compiled by
mypyc into C extensions (``python3 -m accel build``; ``scripts/setup.sh`` does
it). mypyc compiles the same source text; nothing is written twice.

The build lives outside the source tree, in ``build/accel/`` (ignored by git),
with a manifest that records the SHA-256 of every source it was compiled from.
``enable()`` (called by the ``__init__`` of each package that has compiled
modules, so before any of them can be imported) puts a finder in front of
``sys.meta_path`` that serves the compiled modules, but only if

* the manifest exists and was made for this interpreter (extension suffix),
* every listed source file still has the recorded hash (a file edited since
  the build makes the *whole* build unusable: mypyc links the modules of one
  build into one library whose modules call each other directly, so mixing
  compiled and interpreted members is not possible),
* none of the compiled modules has already been imported from source, and
* ``HEXAMAC_INTERPRETED`` is not set to a non-empty value other than ``0``.

Otherwise everything runs interpreted, which is always correct, only slower;
``status()`` says which and why (``fcemu fly`` prints it and writes it to
``summary.json``). Both modes give byte-identical output; ``tests/test_accel.py``
flies the same hover both ways and compares the bytes.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parent.parent
"""The repository (the directory holding the packages)."""

BUILD_DIR = ROOT / "build" / "accel"
"""Where ``python3 -m accel build`` puts the extensions and ``manifest.json``."""

MANIFEST = BUILD_DIR / "manifest.json"
MANIFEST_FORMAT = 1
GROUP_NAME = "hexamac"
"""mypyc group name: the shared library is the module ``hexamac__mypyc``."""

ENV_INTERPRETED = "HEXAMAC_INTERPRETED"
"""Set to 1 to run the interpreted sources even when a fresh build exists."""

COMPILED: tuple[str, ...] = (
    # the chip (core: scheduler, interrupts, main program; its peripherals; the
    # assembly), the board, devices, the rig
    "emulator.chip.core",
    "emulator.chip.mcu",
    "emulator.chip.reset",
    "emulator.chip.watchdog",
    "emulator.chip.timers",
    "emulator.chip.adc",
    "emulator.chip.usart",
    "emulator.chip.twi",
    "emulator.devices.board",
    "emulator.chip.gpio",
    "emulator.chip.eeprom",
    "emulator.devices.blctrl",
    "emulator.devices.rc",
    "emulator.testbed.rig",
    # firmware runtime and the integer law
    "firmware.main",
    "firmware.law.step",
    "firmware.adc",
    "firmware.uart",
    "firmware.mk_serial",
    "firmware.motors",
    "firmware.rc",
    "firmware.timing",
    "firmware.modes",
    "firmware.cint",
    "firmware.debug",
    "firmware.indicators",
    "firmware.board",
    # plant
    "plant.hexacopter",
    "plant.sensors",
    "plant.dynamics",
    "plant.rotor",
    "plant.motor",
    "plant.battery",
    # flight harness: the callbacks the emulator loop calls during ``fcemu fly``
    # (tick schedule, TX capture, law trace, stick source, vision frames)
    "emulator.testbed.flight.runner",
    "emulator.testbed.flight.backend",
    "emulator.testbed.flight.pilot",
    "emulator.testbed.flight.vision",
    "emulator.testbed.flight.recording",
)
"""The modules compiled (dotted names; sources are ``ROOT/<name with / >.py``).

Chosen from the profile of the strict-mode hover (``docs/accel.md``): the
modules whose code runs per event, and the flight harness's modules whose
callbacks run inside the emulator loop (a profile put them at about 15 % of an
interpreted flight's wall time). Package ``__init__`` modules, the command line,
the flight harness's scenarios, summary and plots (run once per flight), the
ground station and ``plant.events`` stay interpreted (the events are few, and
their constructors accept any sequence of numbers, which a compiled
``tuple[float, float, float]`` field would refuse with a TypeError)."""


@dataclass(frozen=True)
class Status:
    """Which code runs: ``mode`` is ``"compiled"`` or ``"interpreted"``; ``reason`` says why."""

    mode: str
    reason: str

    def __str__(self) -> str:
        return f"{self.mode} ({self.reason})"


_status: Status | None = None


def source_path(module: str) -> Path:
    """The ``.py`` file of a dotted module name of ours."""
    return ROOT.joinpath(*module.split(".")).with_suffix(".py")


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def ext_suffix() -> str:
    """This interpreter's extension-module suffix (e.g. ``.cpython-311-x86_64-linux-gnu.so``)."""
    return importlib.machinery.EXTENSION_SUFFIXES[0]


def read_manifest(path: Path = MANIFEST) -> dict[str, object] | None:
    """The build manifest, or None if there is none or it cannot be read as one."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def check_build(
    manifest: dict[str, object] | None, build_dir: Path = BUILD_DIR
) -> tuple[dict[str, Path], str]:
    """Validate a manifest against the current sources.

    Returns ``(table, reason)``: ``table`` maps module name -> extension file for
    every module of the build (empty if the build cannot be used, with
    ``reason`` saying why).
    """
    if manifest is None:
        return {}, "no compiled build (python3 -m accel build makes one)"
    if manifest.get("format") != MANIFEST_FORMAT:
        return {}, "compiled build has an unknown manifest format; rebuild it"
    if manifest.get("ext_suffix") != ext_suffix():
        return {}, f"compiled build is for another interpreter ({manifest.get('ext_suffix')})"
    built_for = manifest.get("python")
    if built_for is not None and built_for != sys.version.split()[0]:
        # (3.11.2 and 3.11.7 share the extension suffix, but mypyc's C uses CPython's
        # internals: a build is used only by the interpreter version that made it)
        return {}, f"compiled build is for Python {built_for}, this is {sys.version.split()[0]}"
    modules = manifest.get("modules")
    if not isinstance(modules, dict) or not modules:
        return {}, "compiled build lists no modules; rebuild it"
    table: dict[str, Path] = {}
    for name, entry in modules.items():
        if not isinstance(entry, dict):
            return {}, f"compiled build: bad manifest entry for {name}"
        so = build_dir / str(entry.get("extension", ""))
        if not so.is_file():
            return {}, f"compiled build is incomplete ({so.name} missing); rebuild it"
        src = entry.get("source")
        if src is not None:
            path = ROOT / str(src)
            try:
                digest = sha256_file(path)
            except OSError:
                return {}, f"compiled build is stale ({src} is gone); rebuild it"
            if digest != entry.get("sha256"):
                return {}, f"compiled build is stale ({src} changed since the build); rebuild it"
        table[str(name)] = so
    where = build_dir.relative_to(ROOT) if build_dir.is_relative_to(ROOT) else build_dir
    return table, f"mypyc build of {len(table)} modules in {where}"


class CompiledFinder(importlib.abc.MetaPathFinder):
    """Serves the modules of a validated build from their extension files."""

    def __init__(self, table: dict[str, Path]) -> None:
        self.table = dict(table)

    def find_spec(
        self, fullname: str, path: object = None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        so = self.table.get(fullname)
        if so is None:
            return None
        loader = importlib.machinery.ExtensionFileLoader(fullname, str(so))
        return importlib.util.spec_from_file_location(fullname, so, loader=loader)


def _interpreted_requested() -> bool:
    value = os.environ.get(ENV_INTERPRETED, "")
    return value not in ("", "0")


def enable() -> Status:
    """Use the compiled build if it is usable (idempotent; see the module docstring)."""
    global _status
    if _status is not None:
        return _status
    if _interpreted_requested():
        _status = Status("interpreted", f"{ENV_INTERPRETED} is set")
        return _status
    table, reason = check_build(read_manifest())
    if table:
        early = sorted(n for n in COMPILED if n in sys.modules)
        if early:
            table, reason = {}, f"{early[0]} was imported before the compiled build was enabled"
    if not table:
        _status = Status("interpreted", reason)
        return _status
    sys.meta_path.insert(0, CompiledFinder(table))
    _status = Status("compiled", reason)
    return _status


def status() -> Status:
    """The mode in use (enabling the build first if nothing has asked yet)."""
    return _status if _status is not None else enable()

"""The ATmega1284p's 4 KB EEPROM, with write timing, backed by an image file.

Information
-----------
Reading: set EEAR, write EERE; EEDR holds the byte at once (the 4-cycle CPU halt of a read
is not modelled). Writing: set EEAR and EEDR, write EEMPE, then within 4 cycles write EEPE
(with EEMPE written 0 or, as ``sbi EECR,EEPE`` does, still 1); writing both at once
without a preceding EEMPE write does nothing;
the cell is programmed after 3.4 ms (erase + write, EEPM = 00) or 1.8 ms (erase only /
write only), during which EEPE reads 1 and further writes are ignored. ``EE_READY`` is a
level interrupt: pending whenever EEPE is 0 (enable with EERIE).

The image is a file of exactly 4,096 bytes; each completed write is persisted atomically
(temporary file + rename), so the image survives restarts. A missing file starts erased
(0xFF) and is created on the first write; a file of another size is refused with
``EepromImageError``.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Final

from emulator.chip import iom1284p as io
from emulator.chip.core import Core, vector_bit

EEPROM_ERASE_OR_WRITE_ONLY_CYCLES: Final = 36_000
"""Erase-only or write-only time, 1.8 ms, in CPU cycles."""
EEMPE_WINDOW_CYCLES: Final = 4
"""EEPE must be written within 4 cycles of EEMPE."""


class EepromImageError(Exception):
    """The EEPROM image file is unusable (clear message for the user)."""


def load_image(path: Path | None) -> bytearray:
    """Read an EEPROM image (4,096 bytes) or return an erased one if ``path`` is missing."""
    if path is None or not path.exists():
        return bytearray(b"\xff" * io.EEPROM_SIZE)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise EepromImageError(f"cannot read EEPROM image {path}: {exc.strerror}") from None
    if len(data) != io.EEPROM_SIZE:
        raise EepromImageError(
            f"EEPROM image {path} has {len(data)} bytes, expected {io.EEPROM_SIZE}"
        )
    return bytearray(data)


class Eeprom:
    """EEPROM cells and the EEAR / EEDR / EECR registers."""

    __slots__ = (
        "_core",
        "path",
        "data",
        "eear",
        "eedr",
        "eecr",
        "_mpe_at",
        "_ev",
        "_vbit",
        "writes",
    )

    def __init__(self, core: Core, path: Path | str | None = None) -> None:
        self._core = core
        self.path = Path(path) if path is not None else None
        self.data = load_image(self.path)
        self._vbit = vector_bit("EE_READY")
        self.writes = 0
        self.reset()
        reg = core.register
        reg("EEAR", self.read_eear, self.write_eear)
        reg("EEARL", self.read_eearl, self.write_eearl)
        reg("EEARH", self.read_eearh, self.write_eearh)
        reg("EEDR", self.read_eedr, self.write_eedr)
        reg("EECR", self.read_eecr, self.write_eecr)

    def reset(self) -> None:
        """Register reset (cells keep their contents)."""
        self.eear = 0
        self.eedr = 0
        self.eecr = 0
        self._mpe_at = -(1 << 60)
        self._ev = -1
        self._core.raise_irq(self._vbit)  # ready
        self._core.enable_irq(self._vbit, False)

    def busy(self) -> bool:
        return self._ev >= 0

    def read_eear(self) -> int:
        return self.eear

    def write_eear(self, v: int) -> None:
        self.eear = v & (io.EEPROM_SIZE - 1)

    def read_eearl(self) -> int:
        return self.eear & 0xFF

    def write_eearl(self, v: int) -> None:
        self.write_eear(self.eear & 0xF00 | v & 0xFF)

    def read_eearh(self) -> int:
        return self.eear >> 8

    def write_eearh(self, v: int) -> None:
        self.write_eear(self.eear & 0xFF | (v & 0x0F) << 8)

    def read_eedr(self) -> int:
        return self.eedr

    def write_eedr(self, v: int) -> None:
        self.eedr = v & 0xFF

    def read_eecr(self) -> int:
        v = self.eecr & 0x38
        if self._core.now - self._mpe_at <= EEMPE_WINDOW_CYCLES:
            v |= 1 << io.EEMPE
        if self._ev >= 0:
            v |= 1 << io.EEPE
        return v

    def write_eecr(self, v: int) -> None:
        core = self._core
        now = core.now
        busy = self._ev >= 0
        if not busy:
            self.eecr = v & 0x38  # EEPM1:0 and EERIE
        else:
            self.eecr = (self.eecr & 0x30) | (v & 0x08)
        core.enable_irq(self._vbit, bool(v & (1 << io.EERIE)))
        if v & (1 << io.EERE) and not busy:
            self.eedr = self.data[self.eear]
        if v & (1 << io.EEPE):
            if not busy and now - self._mpe_at <= EEMPE_WINDOW_CYCLES:
                mode = (self.eecr >> io.EEPM0) & 3
                t = io.EEPROM_WRITE_CYCLES if mode == 0 else EEPROM_ERASE_OR_WRITE_ONLY_CYCLES
                self._ev = core.schedule(now + t, self._done)
                core.clear_irq(self._vbit)
            self._mpe_at = -(1 << 60)
        elif v & (1 << io.EEMPE):
            self._mpe_at = now

    def _done(self, seq: int) -> None:
        if seq != self._ev:
            return
        self._ev = -1
        mode = (self.eecr >> io.EEPM0) & 3
        a = self.eear
        if mode == 0:
            self.data[a] = self.eedr
        elif mode == 1:
            self.data[a] = 0xFF
        elif mode == 2:
            self.data[a] &= self.eedr
        self.writes += 1
        self.persist()
        self._core.raise_irq(self._vbit)

    def persist(self) -> None:
        """Write the image file atomically (no-op without a path)."""
        if self.path is None:
            return
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            tmp.write_bytes(bytes(self.data))
            os.replace(tmp, self.path)
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp.unlink()  # no half-written temporary left behind (the image is intact)
            raise EepromImageError(
                f"cannot write EEPROM image {self.path}: {exc.strerror}"
            ) from None

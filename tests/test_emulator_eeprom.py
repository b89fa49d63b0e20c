"""EEPROM: write timing (EEMPE/EEPE sequence, 3.4 ms), read, image persisted across a new
Mcu, bad image refused."""

from __future__ import annotations

import pytest

from emulator.chip import iom1284p as io
from emulator.chip.eeprom import EepromImageError
from emulator.chip.mcu import Mcu


def _write(m: Mcu, addr: int, value: int) -> None:
    m.EEAR = addr
    m.EEDR = value
    m.EECR = 1 << io.EEMPE
    m.EECR = 1 << io.EEPE


def _read(m: Mcu, addr: int) -> int:
    m.EEAR = addr
    m.EECR = 1 << io.EERE
    return m.EEDR


def test_write_completes_after_3_4_ms_and_survives_restart(tmp_path):
    img = tmp_path / "eeprom.bin"
    m = Mcu(eeprom_path=img)
    assert _read(m, 100) == 0xFF  # erased
    _write(m, 100, 0x5A)
    assert m.EECR & (1 << io.EEPE)
    m.run_for(io.EEPROM_WRITE_CYCLES - 1)
    assert m.EECR & (1 << io.EEPE)
    m.run_for(1)
    assert not m.EECR & (1 << io.EEPE)
    assert _read(m, 100) == 0x5A
    again = Mcu(eeprom_path=img)
    assert _read(again, 100) == 0x5A
    assert img.stat().st_size == io.EEPROM_SIZE


def test_eepe_without_eempe_does_not_write():
    m = Mcu()
    m.EEAR = 5
    m.EEDR = 1
    m.EECR = 1 << io.EEPE
    m.run_for(io.EEPROM_WRITE_CYCLES + 1)
    assert _read(m, 5) == 0xFF


def test_eeprom_contents_survive_watchdog_reset():
    m = Mcu()
    m.boot(lambda mcu: None)
    _write(m, 7, 42)
    m.run_for(io.EEPROM_WRITE_CYCLES)
    m.reset(io.WDRF)
    assert _read(m, 7) == 42


def test_wrong_size_image_is_refused_with_clear_message(tmp_path):
    img = tmp_path / "short.bin"
    img.write_bytes(b"\x00" * 100)
    with pytest.raises(EepromImageError, match="100 bytes, expected 4096"):
        Mcu(eeprom_path=img)


def test_eepe_written_with_eempe_still_set_programs_like_sbi():
    m = Mcu()
    m.EEAR = 9
    m.EEDR = 0x33
    m.EECR = 1 << io.EEMPE
    m.EECR = (1 << io.EEMPE) | (1 << io.EEPE)  # EECR |= _BV(EEPE)
    m.run_for(io.EEPROM_WRITE_CYCLES)
    assert _read(m, 9) == 0x33


def test_eempe_and_eepe_in_one_write_do_not_program():
    m = Mcu()
    m.EEAR = 10
    m.EEDR = 0x44
    m.EECR = (1 << io.EEMPE) | (1 << io.EEPE)
    m.run_for(io.EEPROM_WRITE_CYCLES)
    assert _read(m, 10) == 0xFF

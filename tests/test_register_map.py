"""The firmware's copies of the register map and the board wiring agree with the emulator's (and the plant's)."""

from __future__ import annotations

import pytest

from emulator.chip import iom1284p as emu_io
from emulator.devices import board as emu_board
from firmware import board as fw_board
from firmware import iom1284p as fw_io
from plant.params import HEXA_XL


def _int_names(mod: object) -> dict[str, int]:
    return {
        k: v
        for k, v in vars(mod).items()
        if k.isupper() and isinstance(v, int) and not isinstance(v, bool)
    }


def test_every_register_bit_the_firmware_names_has_the_emulators_position():
    fw = _int_names(fw_io)
    emu = _int_names(emu_io)
    assert len(fw) > 100
    missing = sorted(set(fw) - set(emu))
    assert missing == []
    wrong = {k: (fw[k], emu[k]) for k in fw if fw[k] != emu[k]}
    assert wrong == {}


@pytest.mark.parametrize(
    "name",
    [
        n
        for n, v in vars(fw_board).items()
        if n.isupper() and isinstance(v, int | tuple) and hasattr(emu_board, n)
    ],
)
def test_board_wiring_matches_the_emulators_board(name):
    assert getattr(fw_board, name) == getattr(emu_board, name)


def test_the_board_mirror_covers_every_adc_channel_and_pin():
    names = {n for n in vars(fw_board) if n.startswith(("ADC_", "PIN_"))}
    for n in names:
        assert hasattr(emu_board, n) or n.startswith("PIN_RXD") or n.startswith("PIN_TXD"), n
    assert fw_board.blctrl_write_address(5) == emu_board.blctrl_write_address(5) == 0x5C


def test_battery_divider_is_the_plants():
    assert round(1 / HEXA_XL.battery_divider_ratio) == fw_board.BATTERY_DIVIDER
    assert abs(fw_board.BATTERY_DIVIDER * HEXA_XL.battery_divider_ratio - 1) < 1e-9

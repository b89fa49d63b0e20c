"""The ATmega1284p's reset logic: MCUSR and the reset sequence.

Information
-----------
A reset (external, or the watchdog's) returns every register and peripheral to its reset
state, drops the handlers and the main program, sets its cause bit in MCUSR and starts
the program again at its entry (``Mcu.boot``). EEPROM cells, the board and its devices
(R/C receivers, BL-Ctrls, bridges) carry on. MCUSR powers up with PORF set; software
clears a flag by writing 0 to it and cannot set one.

The units reset are those added with ``add`` (the assembled chip adds the ports, the
peripherals and the watchdog), in the order they were added.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

from emulator.chip import iom1284p as io
from emulator.chip.core import Core

_WDRF: Final = 1 << io.WDRF


class ResetLogic:
    """MCUSR and the chip's reset sequence."""

    __slots__ = ("_core", "_mcusr", "_units")

    def __init__(self, core: Core) -> None:
        self._core = core
        self._mcusr = 1 << io.PORF
        self._units: list[Callable[[], None]] = []
        core.register("MCUSR", self.read_mcusr, self.write_mcusr)

    def add(self, reset: Callable[[], None]) -> None:
        """Reset a unit (its ``reset``) at every chip reset, after the units added before."""
        self._units.append(reset)

    def read_mcusr(self) -> int:
        """Reset cause flags (JTRF WDRF BORF EXTRF PORF)."""
        return self._mcusr

    def write_mcusr(self, v: int) -> None:
        self._mcusr &= v & 0x1F  # a flag is cleared by writing 0, never set

    def watchdog_flag(self) -> bool:
        """WDRF is set (it forces the watchdog's WDE on)."""
        return bool(self._mcusr & _WDRF)

    def reset(self, cause_bit: int = io.EXTRF) -> None:
        """Reset the chip and re-enter the program; ``cause_bit`` is the MCUSR bit to set
        (``WDRF`` for a watchdog reset)."""
        core = self._core
        core.reset_cpu()
        for reset in self._units:
            reset()
        self._mcusr |= 1 << cause_bit
        core.reenter(f"reset ({'watchdog' if cause_bit == io.WDRF else 'external'})")

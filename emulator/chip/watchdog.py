"""The ATmega1284p watchdog timer: WDTCSR, the ``wdr`` instruction, interrupt and reset.

Information
-----------
The watchdog runs on its own 128 kHz oscillator; a timeout is 2K..1024K of its cycles
(WDP3..0: 16 ms .. 8 s), here converted to CPU cycles. It is on when WDE or WDIE is set;
``wdr`` restarts the timeout. At a timeout with WDIE set, WDIF sets (the WDT interrupt);
with WDE also set ("interrupt and reset" mode) WDIE is then cleared, so the next timeout
resets. With only WDE set a timeout resets the chip (through ``on_reset``, wired by the
assembled chip to its reset sequence, with cause ``WDRF``).

Changing WDE or the prescaler needs the timed sequence: a write with WDCE and WDE set
opens the change window, and the next WDTCSR write may change them (the window lasts
until that write, not 4 cycles). WDE may always be set; WDRF in MCUSR forces WDE on.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

from emulator.chip import iom1284p as io
from emulator.chip.core import Core, vector_bit

_WDIF: Final = 1 << io.WDIF
_WDIE: Final = 1 << io.WDIE
_WDCE: Final = 1 << io.WDCE
_WDE: Final = 1 << io.WDE
_CHANGE_BITS: Final = _WDE | 0x27
"""The bits the timed sequence protects: WDE and WDP3..0."""


class Watchdog:
    """The watchdog timer and its register WDTCSR.

    ``reset_flag_set``: wired by the chip to the reset logic (is WDRF set in MCUSR?).
    ``on_reset(cause_bit)``: the chip's reset, called at a timeout in reset mode.
    """

    __slots__ = (
        "_core",
        "_wdtcsr",
        "_change_enabled",
        "_ev",
        "_vbit",
        "_fire_cb",
        "reset_flag_set",
        "on_reset",
    )

    def __init__(self, core: Core) -> None:
        self._core = core
        self._vbit = vector_bit("WDT")
        self._fire_cb: Callable[[int], None] = self._fire
        self.reset_flag_set: Callable[[], bool] = _no_reset_flag
        self.on_reset: Callable[[int], None] | None = None
        self.reset()
        core.register("WDTCSR", self.read_wdtcsr, self.write_wdtcsr)

    def reset(self) -> None:
        """Reset state: off (WDTCSR 0), no timeout pending, no change window open."""
        self._wdtcsr = 0
        self._ev = -1
        self._change_enabled = False

    def read_wdtcsr(self) -> int:
        """WDTCSR: WDIF WDIE WDP3 WDCE WDE WDP2..0."""
        return self._wdtcsr

    def write_wdtcsr(self, v: int) -> None:
        v &= 0xFF
        core = self._core
        old = self._wdtcsr
        if v & _WDIF:  # writing 1 clears the flag
            old &= ~_WDIF
            core.clear_irq(self._vbit)
        if self._change_enabled:
            new = (old & ~_CHANGE_BITS) | (v & _CHANGE_BITS)
            self._change_enabled = False
        else:
            new = old | (v & _WDE)  # WDE may be set, not cleared
        if v & _WDCE and v & _WDE:
            self._change_enabled = True
        new = (new & ~_WDIE) | (v & _WDIE)
        if self.reset_flag_set():
            new |= _WDE  # WDRF overrides WDE
        self._wdtcsr = new & ~_WDCE
        core.enable_irq(self._vbit, bool(self._wdtcsr & _WDIE))
        self.wdr()

    def timeout_cycles(self) -> int:
        """Current timeout in CPU cycles: 2K..1024K cycles of the 128 kHz oscillator."""
        w = self._wdtcsr
        wdp = (w & 7) | ((w >> io.WDP3) & 1) << 3
        wdp = min(wdp, 9)
        return (2048 << wdp) * io.F_CPU // 128_000

    def wdr(self) -> None:
        """The ``wdr`` instruction: restart the timeout."""
        if self._wdtcsr & (_WDE | _WDIE):
            core = self._core
            self._ev = core.schedule(core.now + self.timeout_cycles(), self._fire_cb)
        else:
            self._ev = -1

    def _fire(self, seq: int) -> None:
        if seq != self._ev:
            return
        w = self._wdtcsr
        if w & _WDIE:
            self._wdtcsr |= _WDIF
            self._core.raise_irq(self._vbit)
            if w & _WDE:
                self._wdtcsr &= ~_WDIE  # interrupt and reset mode: next is reset
                self._core.enable_irq(self._vbit, False)
            self.wdr()
        elif w & _WDE and self.on_reset is not None:
            self.on_reset(io.WDRF)


def _no_reset_flag() -> bool:
    return False

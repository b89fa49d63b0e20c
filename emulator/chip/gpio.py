"""GPIO ports A..D of the ATmega1284p (DDRx, PORTx, PINx).

Information
-----------
An output pin (DDR bit 1) drives its PORT bit; an input pin reads what the board drives
on it, or its pull-up level (PORT bit) when nothing drives it. Writing 1 to a PINx bit
toggles the PORTx bit (datasheet "Toggling the Pin"). The ``output_observers`` are called
with the port letter and the new output levels (``PORT & DDR``) whenever those change,
which is how the board sees LEDs and the buzzer and how VCD tracing records them.
"""

from __future__ import annotations

from collections.abc import Callable

from emulator.chip.core import Core

PortObserver = Callable[[str, int], None]
"""Called as ``fn(letter, out_levels)`` with the pins driven high as a bit mask."""


class Port:
    """One 8-bit I/O port (``letter`` "A".."D"), with its registers DDRx, PORTx, PINx."""

    __slots__ = ("letter", "ddr", "port", "ext_level", "ext_driven", "output_observers", "_out")

    def __init__(self, core: Core, letter: str) -> None:
        self.letter = letter
        self.output_observers: list[PortObserver] = []
        self.ext_level = 0
        self.ext_driven = 0
        self.reset()
        core.register("DDR" + letter, self.read_ddr, self.write_ddr)
        core.register("PORT" + letter, self.read_port, self.write_port)
        core.register("PIN" + letter, self.pin, self.write_pin)

    def reset(self) -> None:
        """Reset state: all pins inputs, pull-ups off. (The observers are not told: the
        levels they last saw stay theirs until the program drives the pins again.)"""
        self.ddr = 0
        self.port = 0
        self._out = 0

    def read_ddr(self) -> int:
        return self.ddr

    def read_port(self) -> int:
        return self.port

    def pin(self) -> int:
        """PINx: output pins read their PORT level, driven inputs the external level,
        undriven inputs their pull-up (PORT bit)."""
        d = self.ddr
        return (
            (self.port & d)
            | (self.ext_level & self.ext_driven & ~d)
            | (self.port & ~self.ext_driven & ~d)
        ) & 0xFF

    def write_ddr(self, v: int) -> None:
        self.ddr = v & 0xFF
        self._changed()

    def write_port(self, v: int) -> None:
        self.port = v & 0xFF
        self._changed()

    def write_pin(self, v: int) -> None:
        self.port ^= v & 0xFF
        self._changed()

    def drive(self, bit: int, level: int | None) -> None:
        """The board drives input pin ``bit`` to ``level`` (0/1), or releases it (None)."""
        m = 1 << bit
        if level is None:
            self.ext_driven &= ~m
        else:
            self.ext_driven |= m
            if level:
                self.ext_level |= m
            else:
                self.ext_level &= ~m

    def output_levels(self) -> int:
        """Bit mask of pins configured as outputs and driven high."""
        return self.port & self.ddr

    def _changed(self) -> None:
        out = self.port & self.ddr
        if out != self._out:
            self._out = out
            for fn in self.output_observers:
                fn(self.letter, out)

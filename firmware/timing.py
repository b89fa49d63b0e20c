"""Timing unit: the 10 kHz TIMER2 tick, the millisecond counter, wait / delay / stopwatch.

Information: TIMER2 runs in CTC mode with prescaler 8 and ``OCR2A = 249``, so
it matches every ``8 * 250 = 2000`` CPU cycles, 10 kHz at 20 MHz. Its handler
has the highest priority of all (table 5.4) and does almost nothing: it counts
ten ticks into one millisecond. The millisecond counter is a wrapping
``uint16_t`` (65.5 s period); delays compare with the sign of the 16-bit
difference, so they work across the wrap as long as they are shorter than
32.7 s.

* ``wait_ms`` blocks the calling code (the main program sleeps until the
  delay has passed);
* ``set_delay`` / ``check_delay`` do not block: set a deadline, ask later;
* ``stopwatch_start`` / ``stopwatch_ms`` measure elapsed milliseconds.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any, Final

from firmware import costs
from firmware.cint import wrapu16
from firmware.iom1284p import CS21, OCIE2A, WGM21, bv

TIMER2_PRESCALER: Final = 8
TIMER2_OCR: Final = 249
"""Compare value: period = (249 + 1) * 8 = 2000 cycles = 100 us."""
TICKS_PER_MS: Final = 10
_COST_TICK: Final[int] = costs.COST_ISR_TIMER2_TICK
_COST_MS: Final[int] = costs.COST_ISR_TIMER2_MS
"""The handler's costs as ``Final`` module constants (C statics when compiled by mypyc)."""


class Timing:
    """State of the timing unit (the C file's globals)."""

    def __init__(self, mcu: Any) -> None:
        self.mcu = mcu
        self.ms: int = 0
        """Millisecond counter, uint16_t, wraps."""
        self.ticks: int = 0
        """10 kHz ticks into the current millisecond, 0..9."""
        self.isr_cycles: int = 0
        """Cycles spent in handlers since the last main-loop accounting (uint32_t)."""

    def init(self) -> None:
        """Initialisation step 2: start TIMER2 in CTC mode at 10 kHz."""
        m = self.mcu
        m.TCCR2A = bv(WGM21)
        m.OCR2A = TIMER2_OCR
        m.TIMSK2 = bv(OCIE2A)
        m.set_vector("TIMER2_COMPA", self.isr_tick)
        m.TCCR2B = bv(CS21)

    def isr_tick(self) -> int:
        """TIMER2_COMPA: count ticks; every 10th tick advances the ms counter."""
        t = self.ticks + 1
        if t >= TICKS_PER_MS:
            self.ticks = 0
            self.ms = wrapu16(self.ms + 1)
            self.isr_cycles += _COST_MS
            return _COST_MS
        self.ticks = t
        self.isr_cycles += _COST_TICK
        return _COST_TICK

    def set_delay(self, ms: int) -> int:
        """Deadline ``ms`` milliseconds from now (uint16_t), for :meth:`check_delay`."""
        return wrapu16(self.ms + ms)

    def check_delay(self, deadline: int) -> bool:
        """True once the deadline has passed (sign of the 16-bit difference)."""
        return (wrapu16(deadline - self.ms) & 0x8000) != 0 or deadline == self.ms

    def stopwatch_start(self) -> int:
        """Start a stopwatch: the current ms counter."""
        return self.ms

    def stopwatch_ms(self, start: int) -> int:
        """Milliseconds elapsed since ``start`` (0..65535)."""
        return wrapu16(self.ms - start)

    def wait_ms(self, ms: int) -> Generator[Any, None, None]:
        """Block the main program for ``ms`` milliseconds (sleeping between interrupts)."""
        deadline = self.set_delay(ms)
        while not self.check_delay(deadline):
            yield self.mcu.SLEEP

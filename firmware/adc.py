"""ADC unit: interrupt-driven sampling of the eight sensor channels into ring arrays.

Information (thesis 5.3.2, interrupt 5): each conversion-complete interrupt
stores the sample, selects the next channel and starts the next conversion,
so the converter never waits for the main program. The six high-priority
sensors (three gyros, pressure, accelerometer x and y) keep 12-sample rings;
the two low-priority ones (accelerometer z, battery) keep 4-sample rings. The
channel schedule below visits the high-priority channels 12 times and the
others 4 times in every 80 conversions, spread uniformly, so all rings are
completely refreshed every 80 samples.

Rate: the ADC runs with the external 3.0 V reference and prescaler 128
(156.25 kHz ADC clock, inside the datasheet's 50-200 kHz range for full
10-bit resolution), so an auto-triggered conversion takes 13.5 ADC clocks =
1,728 CPU cycles from its trigger (the input is sampled 2 ADC clocks after it).
Conversions are paced by hardware: auto-trigger on TIMER1 compare match B
(``ADTS = 101``). TIMER1 runs free at 2.5 MHz for the PPM capture; the
handler advances ``OCR1B`` by ``ADC_TRIGGER_TICKS`` = 244 ticks (1,952 CPU
cycles) and clears ``OCF1B``, whose next rising edge resets the ADC prescaler
and starts the next conversion. The sample rate is therefore
20 MHz / 1,952 = 10.25 kHz and a full refresh of the rings 80 samples later,
128.1 Hz (thesis: about 10.2 kHz and 128 Hz). The spacing is uniform however
late the handler runs, as long as it re-arms ``OCR1B`` within 1,952 - 1,728 =
224 cycles of the conversion's end; later, the trigger it would set has
passed, and the handler skips to the next slot of the same grid (``missed``)
rather than wait 26 ms for TIMER1 to wrap. ``tests/test_firmware_adc.py``
measures both rates in emulated time.

Each ring keeps a running sum (``uint16_t``; 12 * 1023 = 12276 fits), updated
in the handler by subtracting the sample it overwrites, so the main loop's
step 3 only copies eight sums. Sums of the 4-sample rings are reported times
three, so every channel's sum is on the same 12-sample scale (ADC counts x 12).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Final

from firmware import board, costs
from firmware.cint import wrapu8, wrapu16
from firmware.iom1284p import ADATE, ADEN, ADIE, ADPS0, ADPS1, ADPS2, ADTS0, ADTS2, OCF1B, bv

if TYPE_CHECKING:
    from emulator.chip.mcu import Mcu  # typing only: the chip (docs/architecture.md)
    from firmware.timing import Timing

HIGH_PRIORITY_CHANNELS = (
    board.ADC_GYRO_ROLL,
    board.ADC_GYRO_PITCH,
    board.ADC_GYRO_YAW,
    board.ADC_ACC_X,
    board.ADC_ACC_Y,
    board.ADC_PRESSURE,
)
LOW_PRIORITY_CHANNELS = (board.ADC_ACC_Z, board.ADC_BATTERY)
HIGH_RING_SIZE: Final = 12
LOW_RING_SIZE: Final = 4
SUM_SCALE: Final = HIGH_RING_SIZE
LOW_RING_SCALE: Final = 3
"""Factor bringing a 4-sample sum to the 12-sample scale."""
"""Every reported sum is in units of ADC counts x 12 (one 12-sample ring)."""


def _schedule() -> tuple[int, ...]:
    """The 80-entry channel order: 4 blocks of (6 high, acc z, 6 high, battery, 6 high)."""
    out: list[int] = []
    for _ in range(4):
        out += HIGH_PRIORITY_CHANNELS
        out.append(LOW_PRIORITY_CHANNELS[0])
        out += HIGH_PRIORITY_CHANNELS
        out.append(LOW_PRIORITY_CHANNELS[1])
        out += HIGH_PRIORITY_CHANNELS
    return tuple(out)


SCHEDULE: Final[tuple[int, ...]] = _schedule()
"""Channel converted at each of the 80 positions of one full refresh."""
SAMPLES_PER_REFRESH: Final[int] = len(SCHEDULE)
ADC_PRESCALER_BITS: Final[int] = bv(ADPS2) | bv(ADPS1) | bv(ADPS0)
"""Prescaler 128: 20 MHz / 128 = 156.25 kHz ADC clock."""
ADC_TRIGGER_TICKS: Final = 244
"""TIMER1 ticks (0.4 us, prescaler 8) between conversions: 1,952 CPU cycles, 10.25 kHz."""
OCF1B_MASK: Final[int] = bv(OCF1B)
ADCSRA_RUN: Final[int] = bv(ADEN) | bv(ADATE) | bv(ADIE) | ADC_PRESCALER_BITS
RING_SIZE: Final[tuple[int, ...]] = tuple(
    HIGH_RING_SIZE if ch in HIGH_PRIORITY_CHANNELS else LOW_RING_SIZE
    for ch in range(board.N_ADC_CHANNELS)
)
"""Ring length of each channel (index = ADC channel)."""
_COST_HIGH: Final[int] = costs.COST_ISR_ADC_HIGH
_COST_HIGH_WRAP: Final[int] = costs.COST_ISR_ADC_HIGH_WRAP
_COST_LOW: Final[int] = costs.COST_ISR_ADC_LOW
_COST_LOW_WRAP: Final[int] = costs.COST_ISR_ADC_LOW_WRAP
_COST_REFRESH: Final[int] = costs.COST_ISR_ADC_REFRESH
_COST_SKIP: Final[int] = costs.COST_ISR_ADC_SKIP
"""Extra cycles per trigger slot skipped because it had already passed."""
"""Module constants are ``Final`` (mypyc keeps them in C statics instead of looking them
up in a module dict), the handler's measured path costs too."""


class Adc:
    """Ring arrays, running sums and the conversion-complete handler."""

    def __init__(self, mcu: Any, timing: Timing) -> None:
        self.mcu = mcu
        self.timing = timing
        self.rings: list[list[int]] = [[0] * RING_SIZE[ch] for ch in range(board.N_ADC_CHANNELS)]
        self.ring_pos: list[int] = [0] * board.N_ADC_CHANNELS
        self.sums: list[int] = [0] * board.N_ADC_CHANNELS
        """Running sum of each ring, ADC counts (not yet scaled to 12 samples)."""
        self.sched_pos: int = 0
        self.refreshes: int = 0
        """Completed 80-sample refreshes, uint8_t, wraps."""
        self.samples: int = 0
        """Samples stored, uint16_t, wraps (for rate measurement)."""
        self.trigger: int = 0
        """TIMER1 count of the next conversion trigger (the OCR1B value), uint16_t."""
        self.missed: int = 0
        """Trigger slots skipped because the handler ran after them, uint16_t."""

    def init(self) -> None:
        """Initialisation step 8: AREF reference, first channel, start conversions."""
        m = self.mcu
        m.set_vector("ADC", self.isr_complete)
        m.DIDR0 = 0xFF
        m.ADMUX = SCHEDULE[0]
        m.ADCSRB = bv(ADTS2) | bv(ADTS0)
        self.trigger = wrapu16(m.TCNT1 + ADC_TRIGGER_TICKS)
        m.OCR1B = self.trigger
        m.TIFR1 = OCF1B_MASK
        m.ADCSRA = ADCSRA_RUN

    def isr_complete(self) -> int:
        """ADC: store the sample, select the next channel, arm the trigger of the next conversion."""
        m: Mcu = self.mcu  # typed: the register accesses are native calls when compiled
        value: int = m.ADC  # typed: native arithmetic below when compiled
        pos = self.sched_pos
        ch = SCHEDULE[pos]
        ring = self.rings[ch]
        positions = self.ring_pos
        rp = positions[ch]
        sums = self.sums
        sums[ch] = wrapu16(sums[ch] - ring[rp] + value)
        ring[rp] = value
        rp += 1
        high = RING_SIZE[ch] == HIGH_RING_SIZE
        if rp >= RING_SIZE[ch]:
            positions[ch] = 0
            cost = _COST_HIGH_WRAP if high else _COST_LOW_WRAP
        else:
            positions[ch] = rp
            cost = _COST_HIGH if high else _COST_LOW
        pos += 1
        if pos >= SAMPLES_PER_REFRESH:
            pos = 0
            self.refreshes = wrapu8(self.refreshes + 1)
            cost = _COST_REFRESH
        self.sched_pos = pos
        self.samples = wrapu16(self.samples + 1)
        m.ADMUX = SCHEDULE[pos]
        trigger = wrapu16(self.trigger + ADC_TRIGGER_TICKS)
        now: int = m.TCNT1
        while wrapu16(now - trigger) < 0x8000:
            # TCNT1 is already at or past this trigger (the handler was held off by
            # others): its compare match is gone and would come back only after TIMER1
            # wraps (26 ms); skip to the next slot of the same grid instead.
            trigger = wrapu16(trigger + ADC_TRIGGER_TICKS)
            self.missed = wrapu16(self.missed + 1)
            cost += _COST_SKIP
        self.trigger = trigger
        m.OCR1B = trigger
        m.TIFR1 = OCF1B_MASK
        self.timing.isr_cycles += cost
        return cost

    def scaled_sums(self) -> list[int]:
        """Step 3 copy: the 8 ring sums on the 12-sample scale (ADC counts x 12), index = channel.

        Read with interrupts disabled, as the C copies a multi-byte value an ISR writes.
        """
        m = self.mcu
        m.cli()
        out = self.copy_sums()
        m.sei()
        return out

    def copy_sums(self) -> list[int]:
        """The copy of :meth:`scaled_sums` without its ``cli``/``sei``: for a caller that
        declares the critical section's cycles itself (main-loop step 3)."""
        return [
            s if RING_SIZE[ch] == HIGH_RING_SIZE else s * LOW_RING_SCALE
            for ch, s in enumerate(self.sums)
        ]

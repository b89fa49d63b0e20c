"""The ATmega1284p ADC: 8 single-ended channels, 10 bits, input sampled at sample-and-hold.

Information
-----------
A conversion starts when ``ADSC`` is written 1 with ``ADEN`` set (the datasheet starts
it at the next ADC clock edge, up to one ADC clock later: not modelled), or, in
free-running mode, right after the previous one. At the start the
multiplexer channel and the reference are latched; the input voltage is sampled at the
sample-and-hold instant, 1.5 ADC clocks after the start (13.5 for the first conversion
after ``ADEN`` was set). The result is available, ``ADIF`` set and ``ADSC`` cleared 13 ADC
clocks after the start (25 for the first conversion). The ADC clock is
``F_CPU / prescaler`` (ADPS2:0). (Datasheet, "Prescaling and Conversion Timing" and its
table "ADC Conversion Time"; ``tests/test_emulator_adc.py`` checks each figure.)

Result: ``floor(V_in * 1024 / V_ref)`` clipped to 0..1023, ``ADLAR`` left-adjusts it.
The reference is chosen by REFS1:0: AREF (the board's 3.0 V), AVCC, 1.1 V or 2.56 V.
Channel voltages come from ``volts_source(channel, cycle)``, wired by the board.

Auto trigger (ADATE): free running (ADTS = 000) starts the next conversion as one ends
(a normal conversion). TIMER1 compare match B (ADTS = 101): each rising edge of OCF1B
(the flag must be cleared for the next edge, as on the chip) resets the ADC prescaler
and starts a conversion at once; the input is sampled 2 ADC clocks after the edge and the
result is ready 13.5 ADC clocks after it (the first conversion after ADEN: 13.5 and 25).
An edge during a conversion is ignored. The datasheet's three CPU cycles of trigger
synchronisation logic are not modelled.

Sampling: the input is read through ``volts_source(channel, cycle)`` with the
sample-and-hold cycle. When ``Core.quiet_through`` shows that nothing can run before that
instant, it is read at the conversion start as of that cycle (same value: nothing can
change the input or observe the ADC in between); otherwise an event at the instant reads
it.

Not modelled (raise ``UnsupportedMode``): differential / gain channels, the other
auto-trigger sources.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

from emulator.chip import iom1284p as io
from emulator.chip.core import Core, UnsupportedMode, vector_bit

VoltsSource = Callable[[int, int], float]
"""``volts(channel, cycle) -> V``: the analog input of ADC channel 0..7 at a CPU cycle."""

INTERNAL_BANDGAP_V: Final = 1.1
"""Internal 1.1 V reference and MUX = 0b11110 input (datasheet nominal), volts."""
INTERNAL_2V56_V: Final = 2.56
"""Internal 2.56 V reference, volts."""
_PRESCALERS: Final = io.ADC_PRESCALERS
"""ADPS2:0 -> division factor, in a C static when compiled (``io`` is a module lookup)."""
_ADSC_BIT: Final = 1 << io.ADSC
_ADEN_BIT: Final = 1 << io.ADEN
_CONV_CYCLES: Final[tuple[int, ...]] = tuple(
    io.ADC_CONVERSION_CLOCKS * d for d in io.ADC_PRESCALERS
)
"""CPU cycles of a normal conversion for each ADPS2:0 value."""
_ADTS_TIMER1_COMPB: Final = 5
"""ADCSRB ADTS2:0 for the TIMER1 compare match B trigger."""
_MUX_BANDGAP: Final = 0x1E
_MUX_GND: Final = 0x1F


def _zero(_channel: int, _cycle: int) -> float:
    return 0.0


class Adc:
    """The ADC. ``aref_volts`` / ``avcc_volts`` are set by the board.

    Wires (docs/emulator.md, "Hooks"): ``volts_source(channel, cycle)``, the analog inputs
    (the board's); ``on_conversion(cycle, mux, code)`` at each sample-and-hold (tests;
    ``cycle`` is the sample-and-hold instant);
    ``on_trigger_select(on)`` when the TIMER1 compare-B auto trigger is switched on or
    off (the chip wires it to ``Timer.need_compare_b``, and TIMER1's ``on_compare_b`` to
    ``compare_b_edge``).
    """

    __slots__ = (
        "_core",
        "admux",
        "adcsra",
        "adcsrb",
        "didr0",
        "result",
        "volts_source",
        "aref_volts",
        "avcc_volts",
        "_busy",
        "_ev",
        "_first",
        "_pending_code",
        "_vbit",
        "conversions",
        "on_conversion",
        "on_trigger_select",
        "_trigger_on",
        "_aden_at",
        "_sh_ev",
        "_sh_at",
        "_mux",
        "_vref_v",
        "_done_cb",
        "_sample_cb",
        "_slot",
    )

    def __init__(self, core: Core, aref_volts: float = 3.0, avcc_volts: float = 5.0) -> None:
        self._core = core
        self.aref_volts = aref_volts
        self.avcc_volts = avcc_volts
        self.volts_source: VoltsSource = _zero
        self._vbit = vector_bit("ADC")
        self.conversions = 0
        self.on_conversion: Callable[[int, int, int], None] | None = None
        self.on_trigger_select: Callable[[bool], None] | None = None
        self._trigger_on = False
        """The TIMER1 compare-B trigger is connected (``on_trigger_select(True)`` sent)."""
        # event callbacks bound once (a bound method made per event is a generic attribute
        # lookup and an allocation in compiled code)
        self._done_cb: Callable[[int], None] = self._done
        self._sample_cb: Callable[[int], None] = self._sample_event
        self._slot = -1
        """The core event slot of the conversion-end events (``use_event_slot``), -1: heap."""
        self.reset()
        reg = core.register
        reg("ADMUX", self.read_admux, self.write_admux)
        reg("ADCSRA", self.read_adcsra, self.write_adcsra)
        reg("ADCSRB", self.read_adcsrb, self.write_adcsrb)
        reg("ADC", self.read_adc)
        reg("ADCW", self.read_adc)
        reg("ADCL", self.read_adcl)
        reg("ADCH", self.read_adch)
        reg("DIDR0", self.read_didr0, self.write_didr0)

    def use_event_slot(self) -> None:
        """Schedule conversion ends in a core event slot (``Core.claim_event_slot``), if one
        is free, instead of the heap: one conversion runs at a time, so there is one live
        conversion-end event (``_ev``), as a slot requires; ~10,000 per second here."""
        self._slot = self._core.claim_event_slot()

    def reset(self) -> None:
        """Reset state: disabled, registers 0, any conversion abandoned."""
        self.admux = self.adcsra = self.adcsrb = self.didr0 = 0
        self.result = 0
        self._busy = False
        self._ev = -1
        self._first = True
        self._pending_code = 0
        self._aden_at = 0
        self._sh_ev = -1
        self._sh_at = 0
        self._mux = 0
        self._vref_v = self.aref_volts
        self._select_trigger(False)
        self._core.clear_irq(self._vbit)
        self._core.enable_irq(self._vbit, False)

    # --- timing -------------------------------------------------------------------------
    def adc_clock_cycles(self) -> int:
        """CPU cycles per ADC clock (the ADPS2:0 division factor)."""
        return io.ADC_PRESCALERS[self.adcsra & 7]

    def conversion_cycles(self, first: bool = False) -> int:
        """CPU cycles of a conversion started by ``ADSC`` (13 ADC clocks, 25 for the first;
        an auto-triggered one takes 13.5)."""
        n = io.ADC_FIRST_CONVERSION_CLOCKS if first else io.ADC_CONVERSION_CLOCKS
        return n * io.ADC_PRESCALERS[self.adcsra & 7]

    def _vref(self) -> float:
        refs = self.admux >> 6
        if refs == 0:
            return self.aref_volts
        if refs == 1:
            return self.avcc_volts
        if refs == 2:
            return INTERNAL_BANDGAP_V
        return INTERNAL_2V56_V

    def _start(self, now: int, auto: bool = False) -> None:
        """Start a conversion at cycle ``now`` (the current cycle, or a later one that
        ``Core.quiet_through`` has shown nothing can happen before); ``auto``: started by
        the TIMER1 compare-B trigger (prescaler reset at ``now``)."""
        mux = self.admux & 0x1F
        if mux >= 8 and mux not in (_MUX_BANDGAP, _MUX_GND):
            raise UnsupportedMode(f"ADC: differential/gain input MUX={mux:#04x} is not modelled")
        self._mux = mux  # channel and reference are locked at the start
        self._vref_v = self._vref() if self.admux & 0xC0 else self.aref_volts
        div = _PRESCALERS[self.adcsra & 7]
        if self._first:
            self._first = False
            sh = io.ADC_FIRST_SH_HALF_CLOCKS * div >> 1
            n = io.ADC_FIRST_CONVERSION_CLOCKS * div
        elif auto:
            sh = io.ADC_AUTO_SH_HALF_CLOCKS * div >> 1
            n = io.ADC_AUTO_CONVERSION_HALF_CLOCKS * div >> 1
        else:
            sh = io.ADC_NORMAL_SH_HALF_CLOCKS * div >> 1
            n = _CONV_CYCLES[self.adcsra & 7]
        core = self._core
        self._busy = True
        t_sh = now + sh
        self._sh_at = t_sh
        if core.quiet_through(t_sh):
            self._sh_ev = -1
            self._sample(t_sh)  # as of t_sh: nothing can run before it
        else:
            self._sh_ev = core.schedule(t_sh, self._sample_cb)
        k = self._slot
        if k >= 0:
            self._ev = core.schedule_slot(k, now + n, self._done_cb)
        else:
            self._ev = core.schedule(now + n, self._done_cb)

    def _sample(self, cycle: int) -> None:
        """Sample-and-hold at ``cycle``: convert the latched channel's voltage."""
        mux = self._mux
        if mux < 8:
            v = self.volts_source(mux, cycle)
        elif mux == _MUX_BANDGAP:
            v = INTERNAL_BANDGAP_V
        else:
            v = 0.0
        code = int(v * 1024.0 / self._vref_v)
        if code < 0:
            code = 0
        elif code > 1023:
            code = 1023
        self._pending_code = code
        if self.on_conversion is not None:
            self.on_conversion(cycle, mux, code)

    def _sample_event(self, seq: int) -> None:
        if seq != self._sh_ev:
            return
        self._sh_ev = -1
        self._sample(self._core.now)

    def _done(self, seq: int) -> None:
        if seq != self._ev:
            return
        code = self._pending_code
        self.result = code << 6 if self.admux & (1 << io.ADLAR) else code
        self.conversions += 1
        core = self._core
        core.raise_irq(self._vbit)
        if self.adcsra & (1 << io.ADATE) and not self.adcsrb & 7:  # free running
            self._start(core.now)
        else:
            self._busy = False
            self._ev = -1

    # --- registers ----------------------------------------------------------------------
    def read_admux(self) -> int:
        return self.admux

    def write_admux(self, v: int) -> None:
        self.admux = v & 0xFF

    def read_adc(self) -> int:
        """ADC (ADCH:ADCL, also ADCW), read-only."""
        return self.result

    def read_adcl(self) -> int:
        return self.result & 0xFF

    def read_adch(self) -> int:
        return self.result >> 8

    def read_didr0(self) -> int:
        return self.didr0

    def write_didr0(self, v: int) -> None:
        self.didr0 = v & 0xFF

    def read_adcsrb(self) -> int:
        return self.adcsrb

    def read_adcsra(self) -> int:
        v = self.adcsra & ~((1 << io.ADSC) | (1 << io.ADIF))
        if self._busy:
            v |= 1 << io.ADSC
        if self._core.irq_flags(self._vbit):
            v |= 1 << io.ADIF
        return v

    def write_adcsra(self, v: int) -> None:
        v &= 0xFF
        if (v & ~_ADSC_BIT) == self.adcsra:  # hot path: same configuration, (re)start only
            if v & _ADSC_BIT and not self._busy:
                self._start(self._core.now)
            return
        core = self._core
        if v & (1 << io.ADIF):  # writing 1 clears the flag
            core.clear_irq(self._vbit)
        was_enabled = self.adcsra & (1 << io.ADEN)
        self.adcsra = v & ~((1 << io.ADSC) | (1 << io.ADIF))
        core.enable_irq(self._vbit, bool(v & (1 << io.ADIE)))
        if not v & (1 << io.ADEN):
            self._busy = False  # disabling aborts a conversion in progress
            self._ev = -1
            self._sh_ev = -1
            self._first = True
            self._configure_trigger()
            return
        if not was_enabled:
            self._first = True
            self._aden_at = core.now
        self._configure_trigger()
        if v & (1 << io.ADSC) and not self._busy:
            self._start(core.now)

    def write_adcsrb(self, v: int) -> None:
        self.adcsrb = v & 0x47
        self._configure_trigger()

    def _configure_trigger(self) -> None:
        ts = self.adcsrb & 7
        auto = self.adcsra & (1 << io.ADATE) and self.adcsra & (1 << io.ADEN)
        if auto and ts not in (0, _ADTS_TIMER1_COMPB):
            raise UnsupportedMode(f"ADC: auto-trigger source ADTS={ts:03b} is not modelled")
        self._select_trigger(bool(auto and ts == _ADTS_TIMER1_COMPB))

    def _select_trigger(self, on: bool) -> None:
        """Connect or disconnect the TIMER1 compare-B trigger (only on a change: the
        timer reschedules its events when told)."""
        if on != self._trigger_on:
            self._trigger_on = on
            if self.on_trigger_select is not None:
                self.on_trigger_select(on)

    def compare_b_edge(self, rising: bool) -> None:
        """TIMER1 compare match B: on a rising OCF1B the prescaler is reset and a conversion
        starts at once (an edge during a conversion is ignored)."""
        if not rising or self._busy or not self.adcsra & _ADEN_BIT:
            return
        now = self._core.now
        self._aden_at = now  # prescaler reset: ADC clock edges count from the trigger
        self._start(now, auto=True)

"""TIMER0/1/2/3 of the ATmega1284p: counting, compare match, overflow, input capture, PWM duty.

Information
-----------
A timer counts prescaled CPU clocks. The emulator never ticks it: it keeps the cycle at
which the counter next wraps and, for each interrupt source, the cycle at which its flag
next sets, and schedules a core event only for sources whose interrupt is enabled (other
flags are brought up to date lazily when ``TIFRn`` is read or the source is enabled).
``TCNTn`` is computed from the cycle count on read.

Supported waveform modes: normal, CTC (TOP = OCRnA, and ICRn for 16-bit), fast PWM (all
TOPs). Phase-correct modes give a PWM duty (for the pressure-bias outputs) but no counter
events. The prescaler phase is taken to start when the clock select is written (the AVR
prescaler is free running, a difference of < 1 prescaled tick at start).

A flag is set at the end of the timer clock period in which TCNT equals the compare
value; with CTC, prescaler 8 and OCR2A = 249 this gives a period of (249 + 1) * 8 = 2,000
CPU cycles.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

from emulator.chip import iom1284p as io
from emulator.chip.core import Core, UnsupportedMode

__all__ = ["ICNC_DELAY_CYCLES", "STALE_BATCH", "Timer", "UnsupportedMode"]

_INF: Final = 1 << 61
"""Time of an event that never comes. Below 2**62 so that mypyc keeps it (and every time
compared with it) a native short int; 2**61 cycles are 3,600 years at 20 MHz."""
# equal to the TIFR bit numbers
_SRC_OVF: Final = 0
_SRC_COMPA: Final = 1
_SRC_COMPB: Final = 2
_COMPB_BIT: Final = 1 << _SRC_COMPB
ICNC_DELAY_CYCLES: Final = 4
"""Input-capture noise canceller: the edge must be stable for 4 samples (4 CPU cycles)."""


STALE_BATCH: Final = 64
"""Replaced compare-B events dropped from the scheduler heap in one batch (the ADC
pacing replaces one per sample; each batch is one pass over the heap)."""


class Timer:
    """One AVR timer/counter (8-bit TIMER0/2 or 16-bit TIMER1/3).

    Register attributes (``tccra``, ``tccrb``, ``ocra``...) hold written values; the timer
    declares its registers (``TCCRnA`` ...) to the core, read and written through the
    ``read_*`` / ``write_*`` methods.

    Wires (docs/emulator.md, "Hooks"): ``on_config_change()`` after any change of mode,
    clock or compare value (the board's PWM filter); ``on_compare_b(rising)`` at every
    compare match B while ``need_compare_b(True)`` is in force (the ADC's auto trigger).
    """

    __slots__ = (
        "_core",
        "_all_bits",
        "name",
        "bits16",
        "_max",
        "_prescalers",
        "tccra",
        "tccrb",
        "tccrc",
        "ocra",
        "ocrb",
        "icr",
        "timsk",
        "_vec",
        "_vbit",
        "_capt_vec",
        "_p",
        "_top",
        "_pwm",
        "_stopped_count",
        "_wrap_t",
        "_wrap_from",
        "_next",
        "_period",
        "_ev",
        "_handlers",
        "on_config_change",
        "_icp_level",
        "_icp_ev",
        "_forced",
        "on_compare_b",
        "_top_is_ocra",
        "_tifr_clear",
        "_stale_b",
        "_slot",
    )

    def __init__(
        self,
        core: Core,
        name: str,
        bits16: bool,
        prescalers: tuple[int, ...],
        vec_ovf: int,
        vec_compa: int,
        vec_compb: int,
        vec_capt: int = 0,
    ) -> None:
        self._core = core
        self.name = name
        self.bits16 = bits16
        self._max = 0xFFFF if bits16 else 0xFF
        self._prescalers = prescalers
        self._vec = (vec_ovf, vec_compa, vec_compb)
        self._vbit = (1 << vec_ovf, 1 << vec_compa, 1 << vec_compb)
        self._capt_vec = vec_capt
        # interrupt bits cleared by writing v to TIFRn, by v & 0x3F
        self._tifr_clear = tuple(
            sum(1 << (vec_ovf, vec_compa, vec_compb)[s] for s in range(3) if v & (1 << s))
            | ((1 << vec_capt) if vec_capt and v & (1 << io.ICF1) else 0)
            for v in range(64)
        )
        self._handlers = (self._ev_ovf, self._ev_compa, self._ev_compb)
        """The event callbacks per source, bound once (a bound method made per event is a
        generic attribute lookup and an allocation in compiled code)."""
        self._all_bits = sum(self._vbit) | ((1 << vec_capt) if vec_capt else 0)
        self.on_config_change: Callable[[], None] | None = None
        self.on_compare_b: Callable[[bool], None] | None = None
        self._forced = 0
        """Sources (bits as in TIMSK) whose events are scheduled although their interrupt
        is off: compare B while ``need_compare_b`` is in force."""
        self._ev = [-1, -1, -1]
        self._stale_b: list[int] = []
        """Seqs of compare-B events replaced by an OCRnB write (still in the heap)."""
        self._slot = [-1, -1, -1]
        """Per source (overflow, compare A, compare B): the core event slot its events go to
        (``use_event_slot``), -1: the heap."""
        self.reset()
        self._declare_registers()

    def _declare_registers(self) -> None:
        """The timer's registers, by datasheet name, to the core's register file."""
        n = self.name[-1]
        reg = self._core.register
        reg(f"TCCR{n}A", self.read_tccra, self.write_tccra)
        reg(f"TCCR{n}B", self.read_tccrb, self.write_tccrb)
        if self.bits16:
            reg(f"TCCR{n}C", self.read_tccrc, self.write_tccrc)
        reg(f"TCNT{n}", self.count, self.write_tcnt)
        reg(f"OCR{n}A", self.read_ocra, self.write_ocra)
        reg(f"OCR{n}B", self.read_ocrb, self.write_ocrb)
        if self.bits16:
            reg(f"ICR{n}", self.read_icr, self.write_icr)
        reg(f"TIMSK{n}", self.read_timsk, self.write_timsk)
        reg(f"TIFR{n}", self.read_tifr, self.write_tifr)

    def use_event_slot(self, source: int) -> None:
        """Schedule the events of ``source`` (0 overflow, 1 compare A, 2 compare B) in an
        core event slot (``Core.claim_event_slot``) instead of its heap, if one is free: no
        heap traffic, and an OCRnx write replaces the pending event instead of leaving a
        cancelled one in the heap (TIMER1 compare B, which the ADC pacing moves at
        10 kHz; the TIMER2 tick). A source keeps one live event, as a slot requires."""
        self._slot[source] = self._core.claim_event_slot()

    def _sched(self, s: int, t: int) -> int:
        """``Core.schedule`` of source ``s``'s event at ``t`` (in its slot, if it has one)."""
        k = self._slot[s]
        if k >= 0:
            return self._core.schedule_slot(k, t, self._handlers[s])
        return self._core.schedule(t, self._handlers[s])

    def reset(self) -> None:
        """Power-on / watchdog reset state: all registers 0, stopped, events invalidated."""
        self.tccra = self.tccrb = self.tccrc = 0
        self.ocra = self.ocrb = self.icr = 0
        self.timsk = 0
        self._p = 0
        self._top = self._max
        self._pwm = False
        self._top_is_ocra = False
        self._stopped_count = 0
        self._wrap_t = _INF
        self._wrap_from = self._max
        self._next = [_INF, _INF, _INF]
        self._period = [0, 0, 0]
        self._ev = [-1, -1, -1]
        self._icp_level = 1
        self._icp_ev = -1
        core = self._core
        core.clear_irq(self._all_bits)
        core.enable_irq(self._all_bits, False)
        if self.on_config_change is not None:
            self.on_config_change()

    # --- mode decoding ------------------------------------------------------------------
    def _wgm(self) -> int:
        if self.bits16:
            return ((self.tccrb >> 3) & 3) << 2 | (self.tccra & 3)
        return ((self.tccrb >> 3) & 1) << 2 | (self.tccra & 3)

    def _decode(self) -> tuple[int, bool, bool]:
        """(TOP, fast-PWM?, phase-correct?) for the current WGM bits."""
        w = self._wgm()
        if not self.bits16:
            table = {
                0: (0xFF, False, False),
                1: (0xFF, False, True),
                2: (self.ocra, False, False),
                3: (0xFF, True, False),
                5: (self.ocra, False, True),
                7: (self.ocra, True, False),
            }
        else:
            table = {
                0: (0xFFFF, False, False),
                1: (0xFF, False, True),
                2: (0x1FF, False, True),
                3: (0x3FF, False, True),
                4: (self.ocra, False, False),
                5: (0xFF, True, False),
                6: (0x1FF, True, False),
                7: (0x3FF, True, False),
                8: (self.icr, False, True),
                9: (self.ocra, False, True),
                10: (self.icr, False, True),
                11: (self.ocra, False, True),
                12: (self.icr, False, False),
                14: (self.icr, True, False),
                15: (self.ocra, True, False),
            }
        if w not in table:
            raise UnsupportedMode(f"{self.name}: waveform generation mode {w} is reserved")
        return table[w]

    # --- counter ------------------------------------------------------------------------
    def count(self) -> int:
        """Current TCNTn value computed from the cycle count."""
        p = self._p
        if not p:
            return self._stopped_count
        now = self._core.now
        if now >= self._wrap_t:
            n = (self._top + 1) * p
            k = (now - self._wrap_t) // n + 1
            self._wrap_t += k * n
            self._wrap_from = self._top
        r = (self._wrap_t - now + p - 1) // p
        return self._wrap_from + 1 - r

    def _tick_start(self) -> int:
        """Cycle at which the current count value began (keeps the prescaler phase)."""
        p = self._p
        now = self._core.now
        r = (self._wrap_t - now + p - 1) // p
        return self._wrap_t - r * p

    def _rebase(self, c: int, t_c: int) -> None:
        """Recompute wrap and flag times given count ``c`` starting at cycle ``t_c``."""
        p = self._p
        for s in range(3):
            if self._ev[s] >= 0:
                self._ev[s] = -1
        if not p:
            self._stopped_count = c
            self._wrap_t = _INF
            self._next = [_INF, _INF, _INF]
            return
        top = self._top
        wrap_from = top if c <= top else self._max
        self._wrap_from = wrap_from
        self._wrap_t = t_c + (wrap_from + 1 - c) * p
        n = (top + 1) * p
        tov_value = top if self._pwm else self._max
        for s, value in ((0, tov_value), (1, self.ocra), (2, self.ocrb)):
            if c <= value <= wrap_from:
                t = t_c + (value + 1 - c) * p
            elif value <= top:
                t = self._wrap_t + (value + 1) * p
            else:
                t = _INF
            self._next[s] = t
            self._period[s] = n if value <= top else 0
            if (self.timsk | self._forced) & (1 << s) and t < _INF:
                self._ev[s] = self._sched(s, t)

    def _reconfigure(self, keep_phase: bool = True) -> None:
        c = self.count()
        t_c = self._tick_start() if (keep_phase and self._p) else self._core.now
        self._catch_up()
        top, fast, pc = self._decode()
        self._top = top
        self._pwm = fast or pc
        self._top_is_ocra = self._wgm() in ((9, 11, 15, 4) if self.bits16 else (2, 5, 7))
        cs = self.tccrb & 7
        p = self._prescalers[cs]
        if cs and not p:
            raise UnsupportedMode(f"{self.name}: external clock source (CS={cs}) is not modelled")
        if pc and p and (self.timsk & 7):
            raise UnsupportedMode(f"{self.name}: interrupts in phase-correct PWM mode")
        if p != self._p:
            t_c = self._core.now
        self._p = p
        self._rebase(c, t_c)
        if self.on_config_change is not None:
            self.on_config_change()

    # --- events -------------------------------------------------------------------------
    def _fire(self, s: int) -> None:
        """Source ``s``'s flag sets now (its live event): raise it, schedule the next."""
        self._core.raise_irq(self._vbit[s])
        per = self._period[s]
        if per:
            t = self._next[s] + per
            self._next[s] = t
            self._ev[s] = self._sched(s, t)
        else:
            self._next[s] = _INF
            self._ev[s] = -1

    def _ev_ovf(self, seq: int) -> None:
        if seq == self._ev[0]:
            self._fire(0)

    def _ev_compa(self, seq: int) -> None:
        if seq == self._ev[1]:
            self._fire(1)

    def _ev_compb(self, seq: int) -> None:
        if seq != self._ev[2]:
            return
        rising = not self._core.irq_flags(self._vbit[2])
        self._fire(2)
        if self._forced & _COMPB_BIT and self.on_compare_b is not None:
            self.on_compare_b(rising)

    def need_compare_b(self, on: bool) -> None:
        """Whether ``on_compare_b`` is to be called at every compare match B (``rising``:
        OCFnB went from 0 to 1), even while OCIEnB is off: the timer then schedules
        compare-B events it would otherwise only compute when TIFRn is read."""
        if on:
            self._forced |= _COMPB_BIT
        else:
            self._forced &= ~_COMPB_BIT
        if self._p:
            self._reconfigure()

    def _catch_up(self) -> None:
        """Set flags of sources (enabled or not) whose time has passed without an event."""
        core = self._core
        now = core.now
        for s in range(3):
            t = self._next[s]
            if t <= now and self._ev[s] < 0:
                core.raise_irq(self._vbit[s])
                per = self._period[s]
                if per:
                    k = (now - t) // per + 1
                    self._next[s] = t + k * per
                else:
                    self._next[s] = _INF

    # --- register access ----------------------------------------------------------------
    def read_tccra(self) -> int:
        return self.tccra

    def read_tccrb(self) -> int:
        return self.tccrb

    def read_tccrc(self) -> int:
        return self.tccrc

    def read_ocra(self) -> int:
        return self.ocra

    def read_ocrb(self) -> int:
        return self.ocrb

    def read_icr(self) -> int:
        return self.icr

    def read_timsk(self) -> int:
        return self.timsk

    def write_tccrc(self, v: int) -> None:
        self.tccrc = v & 0xC0  # FOCnA, FOCnB (force output compare: not modelled)

    def write_tccra(self, v: int) -> None:
        self.tccra = v & 0xFF
        self._reconfigure()

    def write_tccrb(self, v: int) -> None:
        self.tccrb = v & (0xDF if self.bits16 else 0x0F)
        self._reconfigure()

    def write_ocra(self, v: int) -> None:
        self.ocra = v & self._max
        if self._top_is_ocra or not self._p:
            self._reconfigure()
        else:
            self._retarget(1, self.ocra)

    def write_ocrb(self, v: int) -> None:
        self.ocrb = v & self._max
        if not self._p:
            self._reconfigure()
        else:
            self._retarget(2, self.ocrb)

    def _retarget(self, s: int, value: int) -> None:
        """A new compare value for source ``s`` of a running timer whose TOP does not
        depend on it: recompute only that source's next flag time (the ADC pacing's
        ``OCR1B += n``, ~10,000 times per emulated second)."""
        core = self._core
        now = core.now
        if self._next[s] <= now and self._ev[s] < 0:  # passed unobserved: flag it
            core.raise_irq(self._vbit[s])
        p = self._p
        if now >= self._wrap_t:
            self.count()  # advance the wrap time past now
        wt = self._wrap_t
        r = (wt - now + p - 1) // p
        c = self._wrap_from + 1 - r  # current count ...
        t_c = wt - r * p  # ... and the cycle it began
        top = self._top
        if c <= value <= self._wrap_from:
            t = t_c + (value + 1 - c) * p
        elif value <= top:
            t = self._wrap_t + (value + 1) * p
        else:
            t = _INF
        self._next[s] = t
        self._period[s] = (top + 1) * p if value <= top else 0
        old = self._ev[s]
        self._ev[s] = -1
        if s == _SRC_COMPB and old >= 0 and self._slot[s] < 0:
            # the replaced event stays in the heap until dropped in a batch (in a slot
            # the new event replaces it)
            stale = self._stale_b
            stale.append(old)
            if len(stale) >= STALE_BATCH:
                core.drop_events(set(stale))
                stale.clear()
        if (self.timsk | self._forced) & (1 << s) and t < _INF:
            self._ev[s] = self._sched(s, t)
        if self.on_config_change is not None:
            self.on_config_change()

    def write_icr(self, v: int) -> None:
        self.icr = v & 0xFFFF
        self._reconfigure()

    def write_tcnt(self, v: int) -> None:
        self._catch_up()
        self._rebase(v & self._max, self._core.now)

    def read_tifr(self) -> int:
        self._catch_up()
        f = self._core.irq_flags(self._all_bits)
        v = 0
        for s in range(3):
            if f & self._vbit[s]:
                v |= 1 << s
        if self._capt_vec and f & (1 << self._capt_vec):
            v |= 1 << io.ICF1
        return v

    def write_tifr(self, v: int) -> None:
        """Writing 1 to a flag bit clears it."""
        now = self._core.now
        nx = self._next
        if nx[0] <= now or nx[1] <= now or nx[2] <= now:
            self._catch_up()
        self._core.clear_irq(self._tifr_clear[v & 0x3F])  # ICF1 bit 5, OCFnB..TOVn 2..0

    def write_timsk(self, v: int) -> None:
        self._catch_up()
        mask = 0x27 if self._capt_vec else 0x07
        self.timsk = v & mask
        core = self._core
        for s in range(3):
            core.enable_irq(self._vbit[s], bool(self.timsk & (1 << s)))
        if self._capt_vec:
            core.enable_irq(1 << self._capt_vec, bool(self.timsk & (1 << io.ICIE1)))
        self._reconfigure()

    # --- input capture (16-bit timers) --------------------------------------------------
    def set_icp(self, level: int) -> None:
        """The ICPn pin changes to ``level`` (0/1) at the current cycle.

        The edge selected by ICESn copies TCNTn into ICRn and sets ICFn; with ICNCn the
        capture happens 4 cycles later and a level not held for 4 cycles is filtered.
        """
        level = 1 if level else 0
        if level == self._icp_level:
            return
        self._icp_level = level
        if self.tccrb & (1 << io.ICNC1):
            if self._icp_ev >= 0:  # the previous edge did not last 4 samples: filtered
                self._icp_ev = -1
                return
            self._icp_ev = self._core.schedule(self._core.now + ICNC_DELAY_CYCLES, self._ev_icnc)
        else:
            self._capture(level)

    def _ev_icnc(self, seq: int) -> None:
        if seq != self._icp_ev:
            return
        self._icp_ev = -1
        self._capture(self._icp_level)

    def _capture(self, level: int) -> None:
        rising = bool(self.tccrb & (1 << io.ICES1))
        if bool(level) != rising:
            return
        self.icr = self.count()
        self._core.raise_irq(1 << self._capt_vec)

    # --- PWM output ---------------------------------------------------------------------
    def pwm_duty(self, channel: str) -> float | None:
        """Fraction of time output OCnA/OCnB is high in a PWM mode (0.0..1.0).

        Returns None when the channel's compare output is disconnected (COMnx = 0) or the
        timer is not in a PWM mode (the pin is then an ordinary port pin).
        """
        com = (self.tccra >> (6 if channel == "A" else 4)) & 3
        if not self._pwm or com == 0 or not self._p:
            return None
        top, fast, _pc = self._decode()
        ocr = self.ocra if channel == "A" else self.ocrb
        if top <= 0 or com == 1:
            # COMnx = 1 is "toggle on match" (OCnA only, special WGM); treated as no PWM
            return None if com == 1 else 0.0
        duty = min(ocr + 1, top + 1) / (top + 1) if fast else min(ocr, top) / top
        if com == 3:
            duty = 1.0 - duty
        return duty

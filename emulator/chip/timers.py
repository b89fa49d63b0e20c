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
from typing import TYPE_CHECKING, Final

from emulator.chip import iom1284p as io

if TYPE_CHECKING:
    from emulator.chip.mcu import Mcu

_INF: Final = 1 << 61
"""Time of an event that never comes. Below 2**62 so that mypyc keeps it (and every time
compared with it) a native short int; 2**61 cycles are 3,600 years at 20 MHz."""
# equal to the TIFR bit numbers
_SRC_OVF: Final = 0
_SRC_COMPA: Final = 1
_SRC_COMPB: Final = 2
ICNC_DELAY_CYCLES: Final = 4
"""Input-capture noise canceller: the edge must be stable for 4 samples (4 CPU cycles)."""


STALE_BATCH: Final = 64
"""Replaced compare-B events dropped from the scheduler heap in one batch (the ADC
pacing replaces one per sample; each batch is one pass over the heap)."""


class UnsupportedMode(Exception):
    """A register configuration the emulator does not model (clear message for the user)."""


class Timer:
    """One AVR timer/counter (8-bit TIMER0/2 or 16-bit TIMER1/3).

    Register attributes (``tccra``, ``tccrb``, ``ocra``...) hold written values; the Mcu
    exposes them under datasheet names and routes writes through the ``write_*`` methods.
    """

    __slots__ = (
        "_mcu",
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
        "compb_listener",
        "_top_is_ocra",
        "_tifr_clear",
        "_stale_b",
        "_slot",
    )

    def __init__(
        self,
        mcu: Mcu,
        name: str,
        bits16: bool,
        prescalers: tuple[int, ...],
        vec_ovf: int,
        vec_compa: int,
        vec_compb: int,
        vec_capt: int = 0,
    ) -> None:
        self._mcu = mcu
        self.name = name
        self.bits16 = bits16
        self._max = 0xFFFF if bits16 else 0xFF
        self._prescalers = prescalers
        self._vec = (vec_ovf, vec_compa, vec_compb)
        self._vbit = (1 << vec_ovf, 1 << vec_compa, 1 << vec_compb)
        self._capt_vec = vec_capt
        # flag bits (in Mcu._flags) cleared by writing v to TIFRn, by v & 0x3F
        self._tifr_clear = tuple(
            sum(1 << (vec_ovf, vec_compa, vec_compb)[s] for s in range(3) if v & (1 << s))
            | ((1 << vec_capt) if vec_capt and v & (1 << io.ICF1) else 0)
            for v in range(64)
        )
        self._handlers = (self._ev_ovf, self._ev_compa, self._ev_compb)
        """The event callbacks per source, bound once (a bound method made per event is a
        generic attribute lookup and an allocation in compiled code)."""
        self.on_config_change: Callable[[], None] | None = None
        self.compb_listener: Callable[[bool], None] | None = None
        self._forced = 0
        self._ev = [-1, -1, -1]
        self._stale_b: list[int] = []
        """Seqs of compare-B events replaced by an OCRnB write (still in the heap)."""
        self._slot = [-1, -1, -1]
        """Per source (overflow, compare A, compare B): the MCU event slot its events go to
        (``use_event_slot``), -1: the heap."""
        self.reset()

    def use_event_slot(self, source: int) -> None:
        """Schedule the events of ``source`` (0 overflow, 1 compare A, 2 compare B) in an
        MCU event slot (``Mcu.claim_event_slot``) instead of its heap, if one is free: no
        heap traffic, and an OCRnx write replaces the pending event instead of leaving a
        cancelled one in the heap (TIMER1 compare B, which the ADC pacing moves at
        10 kHz; the TIMER2 tick). A source keeps one live event, as a slot requires."""
        self._slot[source] = self._mcu.claim_event_slot()

    def _sched(self, s: int, t: int) -> int:
        """``Mcu.schedule`` of source ``s``'s event at ``t`` (compare B: maybe the slot)."""
        k = self._slot[s]
        if k >= 0:
            return self._mcu.schedule_slot(k, t, self._handlers[s])
        return self._mcu.schedule(t, self._handlers[s])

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
        m = self._mcu
        for b in self._vbit:
            m._flags &= ~b
            m._enables &= ~b
        if self._capt_vec:
            m._flags &= ~(1 << self._capt_vec)
            m._enables &= ~(1 << self._capt_vec)
        m._pending = m._flags & m._enables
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
        now = self._mcu._now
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
        now = self._mcu._now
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
        t_c = self._tick_start() if (keep_phase and self._p) else self._mcu._now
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
            t_c = self._mcu._now
        self._p = p
        self._rebase(c, t_c)
        if self.on_config_change is not None:
            self.on_config_change()

    # --- events -------------------------------------------------------------------------
    def _fire(self, s: int, seq: int) -> None:
        if seq != self._ev[s]:
            return
        m = self._mcu
        m._flags |= self._vbit[s]
        m._pending = m._flags & m._enables
        per = self._period[s]
        if per:
            t = self._next[s] + per
            self._next[s] = t
            self._ev[s] = self._sched(s, t)
        else:
            self._next[s] = _INF
            self._ev[s] = -1

    def _ev_ovf(self, seq: int) -> None:
        self._fire(0, seq)

    def _ev_compa(self, seq: int) -> None:
        self._fire(1, seq)

    def _ev_compb(self, seq: int) -> None:
        # hot path (the ADC's auto-trigger, ~10,000/s): inlined _fire for source 2
        if seq != self._ev[2]:
            return
        m = self._mcu
        b = self._vbit[2]
        f = m._flags
        was_set = f & b
        f |= b
        m._flags = f
        m._pending = f & m._enables
        per = self._period[2]
        if per:
            t = self._next[2] + per
            self._next[2] = t
            self._ev[2] = self._sched(2, t)
        else:
            self._next[2] = _INF
            self._ev[2] = -1
        if self.compb_listener is not None:
            self.compb_listener(not was_set)

    def set_compb_listener(self, listener: Callable[[bool], None] | None) -> None:
        """Call ``listener(rising)`` at every compare match B (an auto-trigger source),
        ``rising`` telling whether OCFnB went from 0 to 1. Schedules compare-B events even
        while OCIEnB is off."""
        self.compb_listener = listener
        if listener is None:
            self._forced &= ~(1 << _SRC_COMPB)
        else:
            self._forced |= 1 << _SRC_COMPB
        if self._p:
            self._reconfigure()

    def _catch_up(self) -> None:
        """Set flags of sources (enabled or not) whose time has passed without an event."""
        m = self._mcu
        now = m._now
        for s in range(3):
            t = self._next[s]
            if t <= now and self._ev[s] < 0:
                m._flags |= self._vbit[s]
                per = self._period[s]
                if per:
                    k = (now - t) // per + 1
                    self._next[s] = t + k * per
                else:
                    self._next[s] = _INF
        m._pending = m._flags & m._enables

    # --- register access ----------------------------------------------------------------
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
        v &= self._max
        self.ocrb = v
        p = self._p
        if not p:
            self._reconfigure()
            return
        # _retarget(2, v) inlined: the ADC pacing writes OCR1B ~10,000 times per second
        m = self._mcu
        now = m._now
        nx = self._next
        if nx[2] <= now and self._ev[2] < 0:  # passed unobserved: flag it
            m._flags |= self._vbit[2]
            m._pending = m._flags & m._enables
        if now >= self._wrap_t:
            self.count()  # advance the wrap time past now
        wt = self._wrap_t
        wrap_from = self._wrap_from
        r = (wt - now + p - 1) // p
        c = wrap_from + 1 - r  # current count ...
        top = self._top
        if c <= v <= wrap_from:
            t = wt - r * p + (v + 1 - c) * p  # ... from the cycle it began
        elif v <= top:
            t = wt + (v + 1) * p
        else:
            t = _INF
        nx[2] = t
        self._period[2] = (top + 1) * p if v <= top else 0
        old = self._ev[2]
        k = self._slot[2]
        if k >= 0:
            if (self.timsk | self._forced) & 4 and t < _INF:  # 4: 1 << _SRC_COMPB
                self._ev[2] = m.schedule_slot(k, t, self._handlers[2])  # replaces the old one
            else:
                self._ev[2] = -1
            if self.on_config_change is not None:
                self.on_config_change()
            return
        if old >= 0:  # the replaced event stays in the heap until dropped in a batch
            stale = self._stale_b
            stale.append(old)
            if len(stale) >= STALE_BATCH:
                m.drop_events(set(stale))
                stale.clear()
        if (self.timsk | self._forced) & 4 and t < _INF:  # 4: 1 << _SRC_COMPB
            self._ev[2] = m.schedule(t, self._handlers[2])
        else:
            self._ev[2] = -1
        if self.on_config_change is not None:
            self.on_config_change()

    def _retarget(self, s: int, value: int) -> None:
        """A new compare value for source ``s`` of a running timer whose TOP does not
        depend on it: recompute only that source's next flag time (fast path of
        ``OCR1B += n`` in a handler)."""
        m = self._mcu
        now = m._now
        if self._next[s] <= now and self._ev[s] < 0:  # passed unobserved: flag it
            m._flags |= self._vbit[s]
            m._pending = m._flags & m._enables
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
        self._ev[s] = -1
        if (self.timsk | self._forced) & (1 << s) and t < _INF:
            self._ev[s] = self._sched(s, t)
        if self.on_config_change is not None:
            self.on_config_change()

    def write_icr(self, v: int) -> None:
        self.icr = v & 0xFFFF
        self._reconfigure()

    def write_tcnt(self, v: int) -> None:
        self._catch_up()
        self._rebase(v & self._max, self._mcu._now)

    def read_tifr(self) -> int:
        self._catch_up()
        f = self._mcu._flags
        v = 0
        for s in range(3):
            if f & self._vbit[s]:
                v |= 1 << s
        if self._capt_vec and f & (1 << self._capt_vec):
            v |= 1 << io.ICF1
        return v

    def write_tifr(self, v: int) -> None:
        """Writing 1 to a flag bit clears it."""
        m = self._mcu
        now = m._now
        nx = self._next
        if nx[0] <= now or nx[1] <= now or nx[2] <= now:
            self._catch_up()
        f = m._flags & ~self._tifr_clear[v & 0x3F]  # ICF1 is bit 5, OCFnB..TOVn bits 2..0
        m._flags = f
        m._pending = f & m._enables

    def write_timsk(self, v: int) -> None:
        self._catch_up()
        mask = 0x27 if self._capt_vec else 0x07
        self.timsk = v & mask
        m = self._mcu
        for s in range(3):
            b = self._vbit[s]
            if self.timsk & (1 << s):
                m._enables |= b
            else:
                m._enables &= ~b
        if self._capt_vec:
            b = 1 << self._capt_vec
            if self.timsk & (1 << io.ICIE1):
                m._enables |= b
            else:
                m._enables &= ~b
        m._pending = m._flags & m._enables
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
            self._icp_ev = self._mcu.schedule(self._mcu._now + ICNC_DELAY_CYCLES, self._ev_icnc)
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
        m = self._mcu
        m._flags |= 1 << self._capt_vec
        m._pending = m._flags & m._enables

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

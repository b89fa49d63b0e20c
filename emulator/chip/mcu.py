"""The ATmega1284p core: cycle-time scheduler, interrupt controller, main-program runner.

Information
-----------
Time is the integer CPU cycle count at ``F_CPU`` = 20 MHz. Every peripheral event is a
callback in one heap of ``(cycle, seq, callback)`` (the pattern of simavr's cycle
timers); nothing polls. ``seq`` is unique and increasing: it breaks ties in scheduling
order and is passed to the callback, which compares it with the event it expects so that
cancelling an event is just forgetting its ``seq``. Beside the heap are ``N_EVENT_SLOTS``
event slots (``claim_event_slot``, ``schedule_slot``), each holding the one live event of
a source that fires thousands of times a second (TIMER1 compare B, which the ADC pacing
moves; the TIMER2 tick; the ADC's conversion end; the TWI): a slot's event takes part in
the same ``(cycle, seq)`` order, and a new one replaces the pending one, so these events
cost no heap push, pop or tuple, and a moved one leaves no cancelled entry behind.

Interrupts follow the datasheet: one flag per vector (kept as one bit per vector number
in ``_flags``), an enable bit (``_enables``), the global I flag. When the CPU is free, I is
set and some ``flag & enable`` bit is set, the lowest vector number is served: hardware
clears the flags that the datasheet clears on entry, I is cleared, the handler runs (its
register writes happen at this dispatch instant) and returns its body's cost in cycles.
The CPU is then busy for ``INT_RESPONSE_CYCLES + VECTOR_JMP_CYCLES + cost + RETI_CYCLES``
(plus ``SLEEP_WAKE_EXTRA_CYCLES`` when the interrupt woke the CPU); RETI sets I, and at
least ``MIN_MAIN_CYCLES_AFTER_RETI`` cycle of main program runs before the next handler.
Handlers never nest.

The main program is a generator: ``yield n`` declares that the code after the yield costs
``n`` cycles of main-program time; it is resumed once that much CPU time has been left
over by handlers. ``yield mcu.SLEEP`` (the instance's attribute: on the compiled class ``Mcu.SLEEP`` is
a descriptor) parks it until the next handler returns.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Generator
from operator import attrgetter
from pathlib import Path
from typing import Any, Final, cast

from emulator.chip import iom1284p as io
from emulator.chip.adc import Adc
from emulator.chip.eeprom import Eeprom
from emulator.chip.gpio import Port
from emulator.chip.timers import Timer
from emulator.chip.twi import Twi
from emulator.chip.usart import Usart

_INF: Final = 1 << 61
"""Time of an event that never comes. Below 2**62 so that mypyc keeps it (and every time
compared with it) a native short int; 2**61 cycles are 3,600 years at 20 MHz."""
_heappush: Final = heapq.heappush
_heappop: Final = heapq.heappop
"""Module constants are ``Final``: mypyc then inlines them (or keeps them in a C static)
instead of looking them up in the module dict at every use."""


class McuError(Exception):
    """A program misused the MCU interface (unknown vector, bad yield, missing handler)."""


class _Sleep:
    """The ``sleep`` instruction sentinel (``yield mcu.SLEEP``)."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "SLEEP"


SLEEP = _Sleep()


class WakeOn:
    """``yield mcu.wake_on("TIMER3_COMPA", ...)``: sleep until one of these handlers has
    returned. Equivalent to ``while not flag: yield mcu.SLEEP`` when ``flag`` is set only
    by those handlers (resuming and sleeping again costs no emulated cycles), but the
    generator is not resumed after the other handlers: a pure speed-up."""

    __slots__ = ("mask", "names")

    def __init__(self, mask: int, names: tuple[str, ...]) -> None:
        self.mask = mask
        self.names = names

    def __repr__(self) -> str:
        return f"WakeOn{self.names}"


_ST_NONE: Final = 0
_ST_RUN: Final = 1
_ST_SLEEP: Final = 2
_ST_ENDED: Final = 3

# Vectors whose flag the hardware clears when the interrupt is taken (datasheet: "cleared
# by hardware when executing the corresponding interrupt handling vector").
_AUTOCLEAR_VECTORS = (
    "INT0",
    "INT1",
    "INT2",
    "PCINT0",
    "PCINT1",
    "PCINT2",
    "PCINT3",
    "TIMER2_COMPA",
    "TIMER2_COMPB",
    "TIMER2_OVF",
    "TIMER1_CAPT",
    "TIMER1_COMPA",
    "TIMER1_COMPB",
    "TIMER1_OVF",
    "TIMER0_COMPA",
    "TIMER0_COMPB",
    "TIMER0_OVF",
    "USART0_TX",
    "ANALOG_COMP",
    "ADC",
    "USART1_TX",
    "TIMER3_CAPT",
    "TIMER3_COMPA",
    "TIMER3_COMPB",
    "TIMER3_OVF",
)
AUTOCLEAR_MASK: Final[int] = sum(1 << io.VECTORS[n] for n in _AUTOCLEAR_VECTORS)
"""Bit mask (bit = vector number) of flags cleared by hardware on interrupt entry."""

N_EVENT_SLOTS: Final = 4
"""Event slots beside the heap (``Mcu.claim_event_slot``)."""

IRQ_OVERHEAD_CYCLES: Final[int] = io.INT_RESPONSE_CYCLES + io.VECTOR_JMP_CYCLES + io.RETI_CYCLES
"""CPU cycles an interrupt costs in addition to its handler body (13)."""

Handler = Callable[[], int]
MainProgram = Generator[Any, None, None]


class Stats:
    """CPU accounting, all in CPU cycles.

    ``count[v]`` / ``cycles[v]``: dispatches of vector number ``v`` and the CPU cycles they
    took including entry and exit latency. ``main_busy_cycles``: declared cost of main
    pieces completed. ``sleep_cycles``: time parked in ``SLEEP`` (up to the last wake-up;
    use ``Mcu.sleep_cycles_now()`` for the running total).
    """

    __slots__ = ("count", "cycles", "main_busy_cycles", "sleep_cycles", "resets", "start_cycle")

    def __init__(self) -> None:
        self.count: list[int] = [0] * io.N_VECTORS
        self.cycles: list[int] = [0] * io.N_VECTORS
        self.main_busy_cycles = 0
        self.sleep_cycles = 0
        self.resets = 0
        self.start_cycle = 0

    def by_name(self) -> dict[str, tuple[int, int]]:
        """``{vector name: (dispatch count, cycles)}`` for every vector that ran."""
        return {
            io.VECTOR_NAMES[v]: (self.count[v], self.cycles[v])
            for v in range(1, io.N_VECTORS)
            if self.count[v]
        }

    def handler_cycles(self) -> int:
        """Total CPU cycles spent in interrupt handlers (with latency)."""
        return sum(self.cycles)


class Mcu:
    """The emulated ATmega1284p. See docs/mcu_interface.md for the contract."""

    SLEEP = SLEEP
    F_CPU = io.F_CPU

    # Slots make the hot loop's attribute access cheaper; __dict__ keeps the object open
    # for attributes a rig may attach.
    __slots__ = (
        "__dict__",
        "_now", "_heap", "_seq", "_flags", "_enables", "_pending", "_i", "_in_handler",
        "_handler_end", "_irq_ok_at", "_handlers", "_main", "_main_state", "_main_done",
        "_main_remaining", "_main_piece", "_sleep_since", "_entry", "stats", "log_lines",
        "log_sink", "on_dispatch", "on_main_piece", "on_iflag", "ports", "_pa", "_pb", "_pc", "_pd",
        "timer0", "timer1", "timer2", "timer3", "adc", "usart0", "usart1", "twi", "eeprom",
        "_peripherals", "_mcusr", "_wdtcsr", "_wd_change_enabled", "_wd_ev",
        "_wd_timeout_reset", "_wake_mask", "_cur_vec", "_wake_cache", "_run_end",
        "_slot_t", "_slot_seq", "_slot_fn", "_slot_k", "_slots_claimed",
        "_s0_t", "_s0_seq", "_s0_fn", "_s1_t", "_s1_seq", "_s1_fn",
        "_s2_t", "_s2_seq", "_s2_fn", "_s3_t", "_s3_seq", "_s3_fn",
    )  # fmt: skip

    def __init__(self, eeprom_path: Path | str | None = None, event_slots: bool = True) -> None:
        """``eeprom_path``: the EEPROM image file (None: in memory, erased).
        ``event_slots``: False puts every event in the heap (for tests that compare)."""
        self._now = 0
        self._heap: list[tuple[int, Any, Callable[[Any], None]]] = []
        """Events ``(cycle, seq, callback)``. The seq is typed ``Any`` so that compiled code
        passes the tuple's int object straight to the callback (an ``int`` would be unboxed
        from the tuple and boxed again, an allocation per event)."""
        self._seq = 0
        self._run_end = -1
        """The ``end`` of the ``run_until`` in progress (-1 outside one)."""
        # the event slots (schedule_slot): slot k's event is _sk_t (_INF: none), _sk_seq,
        # _sk_fn; separate attributes, not lists, so that compiled code keeps them native
        self._s0_t = self._s1_t = self._s2_t = self._s3_t = _INF
        self._s0_seq = self._s1_seq = self._s2_seq = self._s3_seq = 0
        self._s0_fn: Callable[[int], None] = _no_event
        self._s1_fn: Callable[[int], None] = _no_event
        self._s2_fn: Callable[[int], None] = _no_event
        self._s3_fn: Callable[[int], None] = _no_event
        self._slots_claimed = 0 if event_slots else N_EVENT_SLOTS
        self._slot_t = _INF
        """The first slot event in (cycle, seq) order: its cycle (_INF: none), seq, callback
        and slot; the loop compares only it with the heap's first."""
        self._slot_seq = 0
        self._slot_fn: Callable[[int], None] = _no_event
        self._slot_k = 0
        self._flags = 0
        self._enables = 0
        self._pending = 0
        self._i = False
        self._in_handler = False
        self._handler_end = 0
        self._irq_ok_at = 0
        self._handlers: list[Handler | None] = [None] * io.N_VECTORS
        self._main: MainProgram | None = None
        self._main_state = _ST_NONE
        self._main_done = _INF
        self._main_remaining = 0
        self._main_piece = 0
        self._sleep_since = 0
        self._wake_mask = -1
        self._cur_vec = 0
        self._wake_cache: dict[tuple[str, ...], WakeOn] = {}
        self._entry: Callable[[Mcu], object] | None = None
        self.stats = Stats()
        self.log_lines: list[tuple[int, str]] = []
        self.log_sink: Callable[[int, str], None] | None = None
        # trace hooks (None when tracing is off; see emulator/host/vcd.py)
        self.on_dispatch: Callable[[int, int, int], None] | None = None
        self.on_main_piece: Callable[[int, int], None] | None = None
        """``on_main_piece(cycle, cost)`` when a main piece starts (cost 0: SLEEP)."""
        self.on_iflag: Callable[[int, bool], None] | None = None
        """``on_iflag(cycle, level)`` on ``sei`` / ``cli`` (dispatch and RETI change I
        too; ``on_dispatch(vector, start, end)`` reports those)."""
        # peripherals
        self.ports = {c: Port(c) for c in "ABCD"}
        self._pa, self._pb, self._pc, self._pd = (self.ports[c] for c in "ABCD")
        v = io.VECTORS
        self.timer0 = Timer(
            self, "TIMER0", False, io.TIMER01_PRESCALERS,
            v["TIMER0_OVF"], v["TIMER0_COMPA"], v["TIMER0_COMPB"],
        )  # fmt: skip
        self.timer1 = Timer(
            self, "TIMER1", True, io.TIMER01_PRESCALERS,
            v["TIMER1_OVF"], v["TIMER1_COMPA"], v["TIMER1_COMPB"], v["TIMER1_CAPT"],
        )  # fmt: skip
        self.timer2 = Timer(
            self, "TIMER2", False, io.TIMER2_PRESCALERS,
            v["TIMER2_OVF"], v["TIMER2_COMPA"], v["TIMER2_COMPB"],
        )  # fmt: skip
        self.timer3 = Timer(
            self, "TIMER3", True, io.TIMER01_PRESCALERS,
            v["TIMER3_OVF"], v["TIMER3_COMPA"], v["TIMER3_COMPB"], v["TIMER3_CAPT"],
        )  # fmt: skip
        # the four sources that fire most (about 10,000/s each; the TWI ~6,000/s) get the
        # event slots: OCR1B paces the ADC (its event moves at every conversion), the
        # TIMER2 tick, the ADC's conversion end (below) and the TWI (below)
        self.timer1.use_event_slot(2)  # compare B
        self.timer2.use_event_slot(1)  # compare A
        self.adc = Adc(self)
        self.usart0 = Usart(self, 0)
        self.usart1 = Usart(self, 1)
        self.twi = Twi(self)
        self.adc.use_event_slot()
        self.twi.use_event_slot()
        self.eeprom = Eeprom(self, eeprom_path)
        self._peripherals: list[Any] = [
            self.timer0,
            self.timer1,
            self.timer2,
            self.timer3,
            self.adc,
            self.usart0,
            self.usart1,
            self.twi,
            self.eeprom,
        ]
        self._mcusr = 1 << io.PORF
        self._wdtcsr = 0
        self._wd_change_enabled = False
        self._wd_ev = -1
        self._wd_timeout_reset = False

    # === time and scheduling ===========================================================
    @property
    def cycles(self) -> int:
        """CPU cycles since power-on at F_CPU (20 MHz)."""
        return self._now

    def schedule(self, cycle: int, callback: Callable[[int], None]) -> int:
        """Call ``callback(seq)`` at absolute ``cycle``; returns ``seq`` (the event id).

        Events at the same cycle run in scheduling order. To cancel, the owner forgets the
        returned ``seq`` and ignores a callback whose argument differs from it.
        """
        s = self._seq + 1
        self._seq = s
        now = self._now
        _heappush(self._heap, (cycle if cycle > now else now, s, callback))
        return s

    def claim_event_slot(self) -> int:
        """Reserve one of the ``N_EVENT_SLOTS`` event slots for a source that keeps at most
        one live event (each new one cancels the one before it): returns the slot number
        for ``schedule_slot``, or -1 when all are taken (the source then uses ``schedule``;
        both give the same order and effects)."""
        k = self._slots_claimed
        if k >= N_EVENT_SLOTS:
            return -1
        self._slots_claimed = k + 1
        return k

    def schedule_slot(self, k: int, cycle: int, callback: Callable[[int], None]) -> int:
        """``schedule`` in event slot ``k`` (from ``claim_event_slot``): the event replaces
        the slot's pending one, which its owner has cancelled by then (the owner keeps one
        live event; the one replaced is one its callback would ignore). Order among all
        events is still (cycle, seq): the slots take part in it like heap entries.
        Returns the seq, as ``schedule`` does.
        """
        s = self._seq + 1
        self._seq = s
        now = self._now
        t = cycle if cycle > now else now
        if k == 0:
            self._s0_t = t
            self._s0_seq = s
            self._s0_fn = callback
        elif k == 1:
            self._s1_t = t
            self._s1_seq = s
            self._s1_fn = callback
        elif k == 2:
            self._s2_t = t
            self._s2_seq = s
            self._s2_fn = callback
        elif k == 3:
            self._s3_t = t
            self._s3_seq = s
            self._s3_fn = callback
        else:
            raise McuError(f"no event slot {k} (0..{N_EVENT_SLOTS - 1})")
        if k == self._slot_k:
            self._find_first_slot()  # the first one was replaced: it may be later now
        elif t < self._slot_t:  # (a tie keeps the pending first: its seq is smaller)
            self._slot_t = t
            self._slot_seq = s
            self._slot_fn = callback
            self._slot_k = k
        return s

    def _find_first_slot(self) -> None:
        """Point ``_slot_*`` at the first slot event in (cycle, seq) order."""
        bt = self._s0_t
        bs = self._s0_seq
        bk = 0
        t = self._s1_t
        if t < bt or (t == bt and self._s1_seq < bs):
            bt = t
            bs = self._s1_seq
            bk = 1
        t = self._s2_t
        if t < bt or (t == bt and self._s2_seq < bs):
            bt = t
            bs = self._s2_seq
            bk = 2
        t = self._s3_t
        if t < bt or (t == bt and self._s3_seq < bs):
            bt = t
            bs = self._s3_seq
            bk = 3
        self._slot_t = bt
        self._slot_seq = bs
        self._slot_k = bk
        if bk == 0:
            self._slot_fn = self._s0_fn
        elif bk == 1:
            self._slot_fn = self._s1_fn
        elif bk == 2:
            self._slot_fn = self._s2_fn
        else:
            self._slot_fn = self._s3_fn

    def _pop_slot(self) -> None:
        """Empty the slot of the first slot event (which the loop is about to run)."""
        k = self._slot_k
        if k == 0:
            self._s0_t = _INF
        elif k == 1:
            self._s1_t = _INF
        elif k == 2:
            self._s2_t = _INF
        else:
            self._s3_t = _INF
        self._find_first_slot()

    def _next_event(self) -> int:
        """Cycle of the next event, heap or slot (_INF: none)."""
        heap = self._heap
        th = heap[0][0] if heap else _INF
        ts = self._slot_t
        return ts if ts < th else th

    def drop_events(self, seqs: set[int]) -> None:
        """Remove the heap events whose ``seq`` is in ``seqs``: events their owners have
        cancelled (the callback would ignore them), so the heap stays small.

        Unobservable: the events left keep their ``(cycle, seq)`` keys and so their order,
        and a cancelled event's only effect would have been to advance ``cycles`` to its
        own time, which the next event or ``run_until``'s end does anyway. The list is
        changed in place (``run_until`` holds it).
        """
        heap = self._heap
        heap[:] = [e for e in heap if e[1] not in seqs]
        heapq.heapify(heap)

    def quiet_through(self, t: int) -> bool:
        """Whether nothing can run in the MCU after the current event up to and including
        cycle ``t`` (>= now) of the ``run_until`` in progress: no other event due by ``t``,
        no interrupt pending, no RETI and no main piece due by ``t``.

        For a peripheral's event callback: when it holds, work the peripheral would
        schedule for ``t`` can be done at once, as of ``t``, with the same effects, since
        nothing runs in between that could observe or change the difference (the plant and
        the other devices only change in events). False outside ``run_until``.
        """
        if t > self._run_end:
            return False
        if self._next_event() <= t:
            return False
        if self._pending:
            return False
        if self._in_handler:
            return self._handler_end > t
        return self._main_done > t

    def run_until(self, end: int) -> None:
        """Advance emulated time to cycle ``end``, running every event, handler and main
        piece due up to and including it."""
        # The hot loop: heap events, interrupt dispatch, RETI and main-piece completion
        # are all handled inline here (no per-event method calls besides the callbacks).
        heap = self._heap
        pop = _heappop
        inf = _INF
        handlers = self._handlers
        stats = self.stats
        count = stats.count
        cycles = stats.cycles
        overhead = IRQ_OVERHEAD_CYCLES
        autoclear = AUTOCLEAR_MASK
        st_run = _ST_RUN
        st_sleep = _ST_SLEEP
        wake_extra = io.SLEEP_WAKE_EXTRA_CYCLES
        after_reti = io.MIN_MAIN_CYCLES_AFTER_RETI
        seq: Any  # the heap's int object, passed to the callback as it is (see _heap)
        fn: Callable[[Any], None]
        self._run_end = end
        while True:
            # the next event: the heap's first or the slot's, whichever is first in
            # (cycle, seq) order
            ts = self._slot_t
            if heap:
                th = heap[0][0]
                slot = ts < th or (ts == th and self._slot_seq < heap[0][1])
                if slot:
                    th = ts
            else:
                th = ts
                slot = True
            if self._in_handler:
                tc = self._handler_end
                if th <= tc:
                    if th > end:
                        break
                    self._now = th
                    if slot:
                        fn = self._slot_fn
                        seq = self._slot_seq
                        self._pop_slot()
                    else:
                        _, seq, fn = pop(heap)
                    fn(seq)
                    continue
                if tc > end:
                    break
                # RETI
                self._now = tc
                self._in_handler = False
                self._i = True
                self._irq_ok_at = tc + after_reti
                st = self._main_state
                if st == st_run:
                    self._main_done = tc + self._main_remaining
                elif st == st_sleep:
                    if self._wake_mask >> self._cur_vec & 1:
                        self._main_state = st_run
                        self._resume_main()
                    else:
                        self._sleep_since = tc
                continue
            tc = self._main_done
            if self._pending and self._i:
                ti = self._irq_ok_at
                now = self._now
                if ti < now:
                    ti = now
            else:
                ti = inf
            if th <= tc and th <= ti:
                if th > end:
                    break
                self._now = th
                if slot:
                    fn = self._slot_fn
                    seq = self._slot_seq
                    self._pop_slot()
                else:
                    _, seq, fn = pop(heap)
                fn(seq)
            elif tc <= ti:
                if tc > end:
                    break
                self._now = tc
                stats.main_busy_cycles += self._main_piece
                self._resume_main()
            else:
                if ti > end:
                    break
                # interrupt dispatch
                self._now = ti
                p = self._pending
                b = p & -p
                v = b.bit_length() - 1
                if b & autoclear:
                    f = self._flags & ~b
                    self._flags = f
                    self._pending = f & self._enables
                self._i = False
                st = self._main_state
                extra = 0
                if st == st_run:
                    self._main_remaining = tc - ti
                    self._main_done = inf
                elif st == st_sleep:
                    extra = wake_extra
                    stats.sleep_cycles += ti - self._sleep_since
                h = handlers[v]
                if h is None:
                    self._no_handler(v)
                self._in_handler = True
                ret: object = h()  # type: ignore[misc]
                if type(ret) is not int:  # not ``__class__``: a generic attribute lookup
                    self._bad_cost(v, ret)
                cost = cast(int, ret)  # typed: the sums below are native int arithmetic
                if cost < 0:
                    self._bad_cost(v, cost)
                total = overhead + extra + cost
                he = ti + total
                # not ``count[v] += 1``: mypyc compiles an augmented item assignment generically
                count[v] = count[v] + 1
                cycles[v] = cycles[v] + total
                if self.on_dispatch is not None:
                    self.on_dispatch(v, ti, he)
                if he <= end and (not heap or heap[0][0] > he) and self._slot_t > he:
                    # nothing happens before the handler ends: RETI now (same as above)
                    self._now = he
                    self._in_handler = False
                    self._i = True
                    self._irq_ok_at = he + after_reti
                    st = self._main_state
                    if st == st_run:
                        self._main_done = he + self._main_remaining
                    elif st == st_sleep:
                        if self._wake_mask >> v & 1:
                            self._main_state = st_run
                            self._resume_main()
                        else:
                            self._sleep_since = he
                else:
                    self._handler_end = he
                    self._cur_vec = v
        self._run_end = -1
        if end > self._now:
            self._now = end

    @staticmethod
    def _no_handler(v: int) -> None:
        raise McuError(
            f"interrupt {io.VECTOR_NAMES[v]} enabled and pending but no handler is "
            "registered (on the chip it would jump to __bad_interrupt and reset)"
        )

    @staticmethod
    def _bad_cost(v: int, cost: object) -> None:
        raise McuError(f"handler {io.VECTOR_NAMES[v]} returned {cost!r}, not a cycle count")

    def run_for(self, n_cycles: int) -> None:
        """Advance emulated time by ``n_cycles`` CPU cycles."""
        if n_cycles < 0:
            raise McuError(f"run_for: negative duration {n_cycles}")
        self.run_until(self._now + n_cycles)

    def run_seconds(self, seconds: float) -> None:
        """Advance emulated time by ``seconds`` (rounded to whole cycles)."""
        self.run_for(round(seconds * io.F_CPU))

    # === interrupts ====================================================================
    def set_vector(self, name: str, handler: Handler) -> None:
        """Register ``handler`` (returns its body cost in cycles) for vector ``name``."""
        v = io.VECTORS.get(name)
        if v is None or v == 1:
            raise McuError(f"unknown interrupt vector {name!r} (use e.g. 'TIMER2_COMPA')")
        if not callable(handler):
            raise McuError(f"handler for {name} is not callable")
        self._handlers[v] = handler

    def sei(self) -> None:
        """Set the global interrupt flag; the next instruction runs before any interrupt."""
        if not self._i:
            self._i = True
            if self._irq_ok_at < self._now + 1:
                self._irq_ok_at = self._now + 1
            if self.on_iflag is not None:
                self.on_iflag(self._now, True)

    def cli(self) -> None:
        """Clear the global interrupt flag."""
        if self._i and self.on_iflag is not None:
            self.on_iflag(self._now, False)
        self._i = False

    @property
    def SREG(self) -> int:  # noqa: N802 (datasheet name)
        """Status register; only bit 7 (I) is modelled."""
        return 0x80 if self._i else 0

    @SREG.setter
    def SREG(self, v: int) -> None:  # noqa: N802
        if v & 0x80:
            self.sei()
        else:
            self.cli()

    @property
    def in_handler(self) -> bool:
        """True while an interrupt handler occupies the CPU."""
        return self._in_handler

    # === main program ==================================================================
    def run_main(self, gen: MainProgram) -> None:
        """Start the main program generator now (its code up to the first yield runs at
        the current cycle)."""
        if not hasattr(gen, "send"):
            raise McuError("run_main expects a generator (a function containing 'yield')")
        self._main = gen
        self._main_state = _ST_RUN
        self._main_piece = 0
        if self._in_handler:
            self._main_remaining = 0
            self._main_done = _INF
        else:
            self._resume_main()

    def _resume_main(self) -> None:
        gen = self._main
        now = self._now
        try:
            y = gen.send(None)  # type: ignore[union-attr]
        except StopIteration:
            self._main_state = _ST_ENDED
            self._main_done = _INF
            self._main_piece = 0
            return
        if y is SLEEP or type(y) is WakeOn:
            self._main_state = _ST_SLEEP
            self._wake_mask = -1 if y is SLEEP else y.mask  # type: ignore[union-attr]
            self._main_done = _INF
            self._main_piece = 0
            self._sleep_since = now
            if self.on_main_piece is not None:
                self.on_main_piece(now, 0)
        elif type(y) is int and y > 0:
            self._main_done = now + y
            self._main_piece = y
            if self.on_main_piece is not None:
                self.on_main_piece(now, y)
        else:
            raise McuError(
                f"main program yielded {y!r}; expected a positive int, mcu.SLEEP or mcu.wake_on()"
            )

    def wake_on(self, *names: str) -> WakeOn:
        """A sleep that ends only after a handler of one of the vectors ``names`` returns
        (``yield mcu.wake_on("TIMER3_COMPA")``); see ``WakeOn``."""
        w = self._wake_cache.get(names)
        if w is None:
            if not names:
                raise McuError("wake_on needs at least one vector name")
            mask = 0
            for n in names:
                v = io.VECTORS.get(n)
                if v is None or v == 1:
                    raise McuError(f"unknown interrupt vector {n!r}")
                mask |= 1 << v
            w = WakeOn(mask, names)
            self._wake_cache[names] = w
        return w

    @property
    def main_sleeping(self) -> bool:
        """True while the main program is parked in SLEEP."""
        return self._main_state == _ST_SLEEP

    def sleep_cycles_now(self) -> int:
        """Total sleep cycles including the current sleep, if any."""
        s = self.stats.sleep_cycles
        if self._main_state == _ST_SLEEP and not self._in_handler:
            s += self._now - self._sleep_since
        return s

    def cpu_load(self) -> float:
        """Fraction of elapsed cycles since the last reset not spent sleeping."""
        elapsed = self._now - self.stats.start_cycle
        if elapsed <= 0:
            return 0.0
        return 1.0 - self.sleep_cycles_now() / elapsed

    # === program entry and reset =======================================================
    def boot(self, entry: Callable[[Mcu], object]) -> None:
        """Load a program: ``entry(mcu)`` is its reset vector, called now and again after
        every watchdog reset (it registers handlers and calls ``run_main``)."""
        self._entry = entry
        entry(self)

    def reset(self, cause_bit: int = io.EXTRF) -> None:
        """Reset the chip (EEPROM and the board's devices survive) and re-enter the program.

        ``cause_bit`` is the MCUSR bit to set (WDRF for a watchdog reset).
        """
        self._flags = 0
        self._enables = 0
        self._pending = 0
        self._i = False
        self._in_handler = False
        self._handlers[:] = [None] * io.N_VECTORS  # in place: run_until holds the list
        self._main = None
        self._main_state = _ST_NONE
        self._main_done = _INF
        self._main_piece = 0
        for p in self.ports.values():
            p.reset()
            p._changed()
        for per in self._peripherals:
            per.reset()
        self._wdtcsr = 0
        self._wd_ev = -1
        self._wd_change_enabled = False
        self._wd_timeout_reset = False
        self._mcusr |= 1 << cause_bit
        self.stats.resets += 1
        self.stats.start_cycle = self._now
        self.stats.sleep_cycles = 0
        self.log(f"reset ({'watchdog' if cause_bit == io.WDRF else 'external'})")
        if self._entry is not None:
            self._entry(self)

    # === watchdog ======================================================================
    @property
    def MCUSR(self) -> int:  # noqa: N802
        """Reset cause flags (JTRF WDRF BORF EXTRF PORF); a flag is cleared by writing 0."""
        return self._mcusr

    @MCUSR.setter
    def MCUSR(self, v: int) -> None:  # noqa: N802
        self._mcusr &= v & 0x1F

    @property
    def WDTCSR(self) -> int:  # noqa: N802
        """Watchdog control: WDIF WDIE WDP3 WDCE WDE WDP2..0."""
        return self._wdtcsr

    @WDTCSR.setter
    def WDTCSR(self, v: int) -> None:  # noqa: N802
        v &= 0xFF
        old = self._wdtcsr
        if v & (1 << io.WDIF):
            old &= ~(1 << io.WDIF)
            self._flags &= ~(1 << io.VECTORS["WDT"])
        change_bits = (1 << io.WDE) | 0x27  # WDE and WDP3..0
        if self._wd_change_enabled:
            new = (old & ~change_bits) | (v & change_bits)
            self._wd_change_enabled = False
        else:
            new = old | (v & (1 << io.WDE))  # WDE may be set, not cleared
        if v & (1 << io.WDCE) and v & (1 << io.WDE):
            self._wd_change_enabled = True
        new = (new & ~(1 << io.WDIE)) | (v & (1 << io.WDIE))
        if self._mcusr & (1 << io.WDRF):
            new |= 1 << io.WDE  # WDRF overrides WDE
        self._wdtcsr = new & ~(1 << io.WDCE)
        if self._wdtcsr & (1 << io.WDIE):
            self._enables |= 1 << io.VECTORS["WDT"]
        else:
            self._enables &= ~(1 << io.VECTORS["WDT"])
        self._pending = self._flags & self._enables
        self.wdr()

    def watchdog_timeout_cycles(self) -> int:
        """Current watchdog timeout in CPU cycles: 2K..1024K cycles of the 128 kHz oscillator."""
        w = self._wdtcsr
        wdp = (w & 7) | ((w >> io.WDP3) & 1) << 3
        wdp = min(wdp, 9)
        return (2048 << wdp) * io.F_CPU // 128_000

    def wdr(self) -> None:
        """The ``wdr`` instruction: restart the watchdog timeout."""
        if self._wdtcsr & ((1 << io.WDE) | (1 << io.WDIE)):
            self._wd_ev = self.schedule(self._now + self.watchdog_timeout_cycles(), self._wd_fire)
        else:
            self._wd_ev = -1

    def _wd_fire(self, seq: int) -> None:
        if seq != self._wd_ev:
            return
        w = self._wdtcsr
        if w & (1 << io.WDIE):
            self._wdtcsr |= 1 << io.WDIF
            self._flags |= 1 << io.VECTORS["WDT"]
            self._pending = self._flags & self._enables
            if w & (1 << io.WDE):
                self._wdtcsr &= ~(1 << io.WDIE)  # interrupt and reset mode: next is reset
                self._enables &= ~(1 << io.VECTORS["WDT"])
            self.wdr()
        elif w & (1 << io.WDE):
            self.reset(io.WDRF)

    # === hot registers ===============================================================
    # The registers a handler touches thousands of times per emulated second are
    # properties of the class body, which mypyc compiles to native getters and setters;
    # the rest are installed by ``_def`` below (same behaviour, one Python-level
    # property object and lambda per register).
    @property
    def ADC(self) -> int:  # noqa: N802 (datasheet names, here and below)
        """ADC register (ADCH:ADCL), read-only."""
        return self.adc.result

    @ADC.setter
    def ADC(self, v: int) -> None:  # noqa: N802
        _ro(self, v)

    @property
    def ADMUX(self) -> int:  # noqa: N802
        """ADMUX register"""
        return self.adc.admux

    @ADMUX.setter
    def ADMUX(self, v: int) -> None:  # noqa: N802
        self.adc.admux = v & 0xFF

    @property
    def OCR1B(self) -> int:  # noqa: N802
        """OCR1B register (the ADC pacing writes it ~10,000 times per emulated second)"""
        return self.timer1.ocrb

    @OCR1B.setter
    def OCR1B(self, v: int) -> None:  # noqa: N802
        self.timer1.write_ocrb(v)

    @property
    def TIFR1(self) -> int:  # noqa: N802
        """TIFR1 register"""
        return self.timer1.read_tifr()

    @TIFR1.setter
    def TIFR1(self, v: int) -> None:  # noqa: N802
        self.timer1.write_tifr(v)

    @property
    def TCNT1(self) -> int:  # noqa: N802
        """TCNT1 register"""
        return self.timer1.count()

    @TCNT1.setter
    def TCNT1(self, v: int) -> None:  # noqa: N802
        self.timer1.write_tcnt(v)

    @property
    def ICR1(self) -> int:  # noqa: N802
        """ICR1 register"""
        return self.timer1.icr

    @ICR1.setter
    def ICR1(self, v: int) -> None:  # noqa: N802
        self.timer1.write_icr(v)

    @property
    def TCNT3(self) -> int:  # noqa: N802
        """TCNT3 register"""
        return self.timer3.count()

    @TCNT3.setter
    def TCNT3(self, v: int) -> None:  # noqa: N802
        self.timer3.write_tcnt(v)

    @property
    def TWSR(self) -> int:  # noqa: N802
        """TWSR register"""
        return self.twi.read_twsr()

    @TWSR.setter
    def TWSR(self, v: int) -> None:  # noqa: N802
        self.twi.write_twsr(v)

    @property
    def TWDR(self) -> int:  # noqa: N802
        """TWDR register"""
        return self.twi.twdr

    @TWDR.setter
    def TWDR(self, v: int) -> None:  # noqa: N802
        self.twi.write_twdr(v)

    @property
    def TWCR(self) -> int:  # noqa: N802
        """TWCR register"""
        return self.twi.read_twcr()

    @TWCR.setter
    def TWCR(self, v: int) -> None:  # noqa: N802
        self.twi.write_twcr(v)

    @property
    def UCSR0A(self) -> int:  # noqa: N802
        """UCSR0A register"""
        return self.usart0.read_ucsra()

    @UCSR0A.setter
    def UCSR0A(self, v: int) -> None:  # noqa: N802
        self.usart0.write_ucsra(v)

    @property
    def UCSR0B(self) -> int:  # noqa: N802
        """UCSR0B register"""
        return self.usart0.ucsrb

    @UCSR0B.setter
    def UCSR0B(self, v: int) -> None:  # noqa: N802
        self.usart0.write_ucsrb(v)

    @property
    def UDR0(self) -> int:  # noqa: N802
        """UDR0 register"""
        return self.usart0.read_udr()

    @UDR0.setter
    def UDR0(self, v: int) -> None:  # noqa: N802
        self.usart0.write_udr(v)

    @property
    def UCSR1A(self) -> int:  # noqa: N802
        """UCSR1A register"""
        return self.usart1.read_ucsra()

    @UCSR1A.setter
    def UCSR1A(self, v: int) -> None:  # noqa: N802
        self.usart1.write_ucsra(v)

    @property
    def UDR1(self) -> int:  # noqa: N802
        """UDR1 register"""
        return self.usart1.read_udr()

    @UDR1.setter
    def UDR1(self, v: int) -> None:  # noqa: N802
        self.usart1.write_udr(v)

    # === services ======================================================================
    def log(self, message: str) -> None:
        """A line on the emulator log, stamped with the current cycle."""
        self.log_lines.append((self._now, message))
        if self.log_sink is not None:
            self.log_sink(self._now, message)


# --- register attributes (datasheet names) ---------------------------------------------
def _no_event(_seq: int) -> None:
    """The empty slot's callback (never called: the empty slot's cycle is _INF)."""


def _def(name: str, getter: Callable[[Mcu], int], setter: Callable[[Mcu, int], None]) -> None:
    """Install register ``name`` as a property, unless the class body defines it (the
    hot registers above)."""
    if name not in vars(Mcu):
        setattr(Mcu, name, property(getter, setter, doc=f"{name} register"))


def _ro(_m: Mcu, _v: int) -> None:
    raise McuError("register is read-only")


for _c in "ABCD":

    def _mk_port(c: str) -> None:
        attr = "_p" + c.lower()
        g = attrgetter(attr)
        _def("DDR" + c, attrgetter(attr + ".ddr"), lambda m, v: g(m).write_ddr(v))
        _def("PORT" + c, attrgetter(attr + ".port"), lambda m, v: g(m).write_port(v))
        _def("PIN" + c, lambda m: g(m).pin(), lambda m, v: g(m).write_pin(v))

    _mk_port(_c)

for _n in "0123":

    def _mk_timer(n: str) -> None:
        attr = "timer" + n
        g = attrgetter(attr)
        _def("TCCR" + n + "A", attrgetter(attr + ".tccra"),
             lambda m, v: g(m).write_tccra(v))  # fmt: skip
        _def("TCCR" + n + "B", attrgetter(attr + ".tccrb"),
             lambda m, v: g(m).write_tccrb(v))  # fmt: skip
        _def("TCNT" + n, lambda m: g(m).count(),
             lambda m, v: g(m).write_tcnt(v))  # fmt: skip
        _def("OCR" + n + "A", attrgetter(attr + ".ocra"),
             lambda m, v: g(m).write_ocra(v))  # fmt: skip
        _def("OCR" + n + "B", attrgetter(attr + ".ocrb"),
             lambda m, v: g(m).write_ocrb(v))  # fmt: skip
        _def("TIMSK" + n, attrgetter(attr + ".timsk"),
             lambda m, v: g(m).write_timsk(v))  # fmt: skip
        _def("TIFR" + n, lambda m: g(m).read_tifr(),
             lambda m, v: g(m).write_tifr(v))  # fmt: skip
        if n in "13":
            _def("TCCR" + n + "C", attrgetter(attr + ".tccrc"),
                 lambda m, v: setattr(g(m), "tccrc", v & 0xC0))  # fmt: skip
            _def("ICR" + n, attrgetter(attr + ".icr"),
                 lambda m, v: g(m).write_icr(v))  # fmt: skip

    _mk_timer(_n)

for _n in "01":

    def _mk_usart(n: str) -> None:
        attr = "usart" + n
        g = attrgetter(attr)
        _def("UCSR" + n + "A", lambda m: g(m).read_ucsra(),
             lambda m, v: g(m).write_ucsra(v))  # fmt: skip
        _def("UCSR" + n + "B", attrgetter(attr + ".ucsrb"),
             lambda m, v: g(m).write_ucsrb(v))  # fmt: skip
        _def("UCSR" + n + "C", attrgetter(attr + ".ucsrc"),
             lambda m, v: g(m).write_ucsrc(v))  # fmt: skip
        _def("UBRR" + n, attrgetter(attr + ".ubrr"),
             lambda m, v: g(m).write_ubrr(v))  # fmt: skip
        _def("UBRR" + n + "L", lambda m: g(m).ubrr & 0xFF,
             lambda m, v: g(m).write_ubrr(g(m).ubrr & 0xF00 | v & 0xFF))  # fmt: skip
        _def("UBRR" + n + "H", lambda m: g(m).ubrr >> 8,
             lambda m, v: g(m).write_ubrr(g(m).ubrr & 0xFF | (v & 0x0F) << 8))  # fmt: skip
        _def("UDR" + n, lambda m: g(m).read_udr(),
             lambda m, v: g(m).write_udr(v))  # fmt: skip

    _mk_usart(_n)

del _c, _n


def _set_didr0(m: Mcu, v: int) -> None:
    m.adc.didr0 = v & 0xFF


def _set_twbr(m: Mcu, v: int) -> None:
    m.twi.twbr = v & 0xFF


def _set_twar(m: Mcu, v: int) -> None:
    m.twi.twar = v & 0xFF


def _set_eear(m: Mcu, v: int) -> None:
    m.eeprom.eear = v & (io.EEPROM_SIZE - 1)


def _set_eedr(m: Mcu, v: int) -> None:
    m.eeprom.eedr = v & 0xFF


_def("ADCSRA", lambda m: m.adc.read_adcsra(), lambda m, v: m.adc.write_adcsra(v))
_def("ADCSRB", attrgetter("adc.adcsrb"), lambda m, v: m.adc.write_adcsrb(v))
_def("ADCW", attrgetter("adc.result"), _ro)
_def("ADCL", lambda m: m.adc.result & 0xFF, _ro)
_def("ADCH", lambda m: m.adc.result >> 8, _ro)
_def("DIDR0", attrgetter("adc.didr0"), _set_didr0)
_def("TWBR", attrgetter("twi.twbr"), _set_twbr)
_def("TWAR", attrgetter("twi.twar"), _set_twar)
_def("EEAR", attrgetter("eeprom.eear"), _set_eear)
_def(
    "EEARL",
    lambda m: m.eeprom.eear & 0xFF,
    lambda m, v: _set_eear(m, m.eeprom.eear & 0xF00 | v & 0xFF),
)
_def(
    "EEARH",
    lambda m: m.eeprom.eear >> 8,
    lambda m, v: _set_eear(m, m.eeprom.eear & 0xFF | (v & 0x0F) << 8),
)
_def("EEDR", attrgetter("eeprom.eedr"), _set_eedr)
_def("EECR", lambda m: m.eeprom.read_eecr(), lambda m, v: m.eeprom.write_eecr(v))

"""The ATmega1284p's core: cycle-time scheduler, interrupt controller, main-program runner
and register file. It knows no peripheral.

Information
-----------
Time is the integer CPU cycle count at ``F_CPU`` = 20 MHz (``Core.now``). Every
peripheral event is a callback in one heap of ``(cycle, seq, callback)`` (the pattern of
simavr's cycle timers); nothing polls. ``seq`` is unique and increasing: it breaks ties in
scheduling order and is passed to the callback, which compares it with the event it
expects so that cancelling an event is just forgetting its ``seq``. Beside the heap are
``N_EVENT_SLOTS`` event slots (``claim_event_slot``, ``schedule_slot``), each holding the
one live event of a source that fires thousands of times a second: a slot's event takes
part in the same ``(cycle, seq)`` order, and a new one replaces the pending one, so these
events cost no heap push, pop or tuple, and a moved one leaves no cancelled entry behind.

Interrupts follow the datasheet: one flag per vector, an enable bit per vector, the global
I flag. A peripheral raises, clears and enables its vectors through ``raise_irq``,
``clear_irq`` and ``enable_irq`` (arguments are masks with bit ``v`` for vector number
``v``: ``vector_bit(name)``) and reads its flags with ``irq_flags``. When the CPU is free,
I is set and some vector is flagged and enabled, the lowest vector number is served:
hardware clears the flags that the datasheet clears on entry, I is cleared, the handler
runs (its register writes happen at this dispatch instant) and returns its body's cost in
cycles. The CPU is then busy for ``INT_RESPONSE_CYCLES + VECTOR_JMP_CYCLES + cost +
RETI_CYCLES`` (plus ``SLEEP_WAKE_EXTRA_CYCLES`` when the interrupt woke the CPU); RETI
sets I, and at least ``MIN_MAIN_CYCLES_AFTER_RETI`` cycle of main program runs before the
next handler. Handlers never nest.

The main program is a generator: ``yield n`` declares that the code after the yield costs
``n`` cycles of main-program time; it is resumed once that much CPU time has been left
over by handlers. ``yield mcu.atomic(n)`` is the same for a multi-cycle instruction: no
interrupt is served before it completes. ``yield mcu.SLEEP`` (the instance's attribute:
on the compiled class ``Mcu.SLEEP`` is a descriptor) parks it until the next handler
returns. A critical section is ``mcu.cli()``, ``yield n``, ``mcu.sei()``: I is clear for
those ``n`` cycles, so interrupts wait for them (and one instruction after SEI).

Wake-up: the ``SLEEP_WAKE_EXTRA_CYCLES`` penalty is charged only to an interrupt that
arrives while the CPU is really asleep. After a RETI the CPU runs at least one main
instruction (``MIN_MAIN_CYCLES_AFTER_RETI``) before it can sleep again, so an interrupt
pending at RETI, or arriving in that instruction, is served awake, without it.

Registers: each peripheral declares its own with ``register(name, read, write)``; the
assembled chip (``emulator.chip.mcu.Mcu``) turns every declared register into an attribute
of the datasheet's name. The chip's reset sequence is ``emulator.chip.reset``; the core
supplies its two ends (``reset_cpu``, ``reenter``).

Speed: ``run_until`` is the hot loop of the whole emulator (about 70,000 events and
35,000 interrupts per emulated second in the closed loop). It handles events, dispatch,
RETI and main-piece completion inline, and the event slots are four sets of plain
attributes (``_s0_t`` .. ``_s3_fn``) rather than a list, because the compiled build
(mypyc, ``docs/accel.md``) keeps typed attributes as native machine words while a list
of ints would box every cycle count. That section ("event slots") is the only
hand-unrolled code of the core.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Generator
from typing import Any, Final, cast

from emulator.chip import iom1284p as io

_INF: Final = 1 << 61
"""Time of an event that never comes. Below 2**62 so that mypyc keeps it (and every time
compared with it) a native short int; 2**61 cycles are 3,600 years at 20 MHz."""
_heappush: Final = heapq.heappush
_heappop: Final = heapq.heappop
"""Module constants are ``Final``: mypyc then inlines them (or keeps them in a C static)
instead of looking them up in the module dict at every use."""


class McuError(Exception):
    """A program misused the MCU interface (unknown vector, bad yield, missing handler)."""


class UnsupportedMode(Exception):
    """A register configuration the emulator does not model (clear message for the user)."""


class _Sleep:
    """The ``sleep`` instruction sentinel (``yield mcu.SLEEP``)."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "SLEEP"


SLEEP = _Sleep()


class Atomic:
    """``yield mcu.atomic(n)``: ``n`` cycles of main program that no interrupt splits, a
    multi-cycle instruction (datasheet: an interrupt that occurs during a multi-cycle
    instruction is served after the instruction completes). A plain ``yield n`` piece is
    preempted at any cycle."""

    __slots__ = ("cycles",)

    def __init__(self, cycles: int) -> None:
        self.cycles = cycles

    def __repr__(self) -> str:
        return f"Atomic({self.cycles})"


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
"""Event slots beside the heap (``Core.claim_event_slot``)."""

IRQ_OVERHEAD_CYCLES: Final[int] = io.INT_RESPONSE_CYCLES + io.VECTOR_JMP_CYCLES + io.RETI_CYCLES
"""CPU cycles an interrupt costs in addition to its handler body (13)."""

Handler = Callable[[], int]
MainProgram = Generator[Any, None, None]
RegisterRead = Callable[[], int]
"""A register's read: its current value."""
RegisterWrite = Callable[[int], None]
"""A register's write: the value the program writes (the peripheral masks it)."""


def vector_bit(name: str) -> int:
    """The interrupt mask bit of vector ``name`` (``1 << vector number``), for
    ``raise_irq`` and the other interrupt methods."""
    v = io.VECTORS.get(name)
    if v is None or v == 1:
        raise McuError(f"unknown interrupt vector {name!r}")
    return 1 << v


def _no_event(_seq: int) -> None:
    """The empty slot's callback (never called: the empty slot's cycle is _INF)."""


class Stats:
    """CPU accounting, all in CPU cycles.

    ``count[v]`` / ``cycles[v]``: dispatches of vector number ``v`` and the CPU cycles they
    took including entry and exit latency. ``main_busy_cycles``: declared cost of main
    pieces completed. ``sleep_cycles``: time parked in ``SLEEP`` (up to the last wake-up;
    use ``Core.sleep_cycles_now()`` for the running total).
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


class Core:
    """The CPU side of the ATmega1284p: time, events, interrupts, the main program, the
    register file. See docs/mcu_interface.md for the program's contract and the
    peripherals' interface."""

    SLEEP = SLEEP
    F_CPU = io.F_CPU

    # Slots make the hot loop's attribute access cheaper (interpreted).
    __slots__ = (
        "now", "_heap", "_seq", "_flags", "_enables", "_pending", "_i", "_in_handler",
        "_handler_end", "_irq_ok_at", "_handlers", "_main", "_main_state", "_main_done",
        "_main_remaining", "_main_piece", "_sleep_since", "_entry", "stats", "log_lines",
        "log_observers", "dispatch_observers", "main_piece_observers", "iflag_observers",
        "_wake_mask", "_cur_vec", "_wake_cache", "_run_end", "_reg_read", "_reg_write",
        "_slot_t", "_slot_seq", "_slot_fn", "_slot_k", "_slots_claimed",
        "_s0_t", "_s0_seq", "_s0_fn", "_s1_t", "_s1_seq", "_s1_fn",
        "_s2_t", "_s2_seq", "_s2_fn", "_s3_t", "_s3_seq", "_s3_fn",
    )  # fmt: skip

    def __init__(self, event_slots: bool = True) -> None:
        """``event_slots``: False puts every event in the heap (for tests that compare)."""
        self.now = 0
        """The current CPU cycle (read it, never write it; ``cycles`` is the same value)."""
        self._heap: list[tuple[int, Any, Callable[[Any], None]]] = []
        """Events ``(cycle, seq, callback)``. The seq is typed ``Any`` so that compiled code
        passes the tuple's int object straight to the callback (an ``int`` would be unboxed
        from the tuple and boxed again, an allocation per event)."""
        self._seq = 0
        self._run_end = -1
        """The ``end`` of the ``run_until`` in progress (-1 outside one)."""
        # the event slots (see "event slots" below)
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
        """Interrupt flags, bit ``v`` for vector number ``v`` (only the core writes it)."""
        self._enables = 0
        """Interrupt enables, same bits."""
        self._pending = 0
        """``_flags & _enables``, kept up to date by every method that changes either."""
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
        self._entry: Callable[[Any], object] | None = None
        self._reg_read: dict[str, RegisterRead] = {}
        self._reg_write: dict[str, RegisterWrite] = {}
        self.stats = Stats()
        self.log_lines: list[tuple[int, str]] = []
        # observers (docs/emulator.md, "Hooks"): empty unless someone watches
        self.log_observers: list[Callable[[int, str], None]] = []
        """``fn(cycle, message)`` for every log line as it is written."""
        self.dispatch_observers: list[Callable[[int, int, int], None]] = []
        """``fn(vector, start, end)`` at every interrupt dispatch (end: end of its RETI)."""
        self.main_piece_observers: list[Callable[[int, int], None]] = []
        """``fn(cycle, cost)`` when a main piece starts (cost 0: SLEEP)."""
        self.iflag_observers: list[Callable[[int, bool], None]] = []
        """``fn(cycle, level)`` on ``sei`` / ``cli`` (dispatch and RETI change I too;
        the dispatch observers see those)."""
        self.register("SREG", self._read_sreg, self._write_sreg)

    # === time and scheduling ===========================================================
    @property
    def cycles(self) -> int:
        """CPU cycles since power-on at F_CPU (20 MHz)."""
        return self.now

    def schedule(self, cycle: int, callback: Callable[[int], None]) -> int:
        """Call ``callback(seq)`` at absolute ``cycle``; returns ``seq`` (the event id).

        Events at the same cycle run in scheduling order. To cancel, the owner forgets the
        returned ``seq`` and ignores a callback whose argument differs from it.
        """
        s = self._seq + 1
        self._seq = s
        now = self.now
        _heappush(self._heap, (cycle if cycle > now else now, s, callback))
        return s

    # --- event slots ------------------------------------------------------------------
    # Four replaceable events beside the heap, for the sources that fire most (about
    # 10,000 times per emulated second each). Unrolled into plain attributes because the
    # compiled build keeps those native (see the module docstring); the order they give
    # is the heap's (cycle, seq) order, which tests/test_emulator_event_slot.py checks
    # against Core(event_slots=False).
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
        now = self.now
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

    # --- end of the event slots --------------------------------------------------------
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
                    self.now = th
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
                self.now = tc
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
                    # the CPU is awake after RETI: it runs at least one main instruction
                    # before it can be asleep again (the wake-up penalty needs real sleep)
                    if self._main_state == st_sleep:
                        self._sleep_since = tc + after_reti
                continue
            tc = self._main_done
            if self._pending and self._i:
                ti = self._irq_ok_at
                now = self.now
                if ti < now:
                    ti = now
            else:
                ti = inf
            if th <= tc and th <= ti:
                if th > end:
                    break
                self.now = th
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
                self.now = tc
                stats.main_busy_cycles += self._main_piece
                self._resume_main()
            else:
                if ti > end:
                    break
                # interrupt dispatch
                self.now = ti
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
                    ss = self._sleep_since
                    if ti > ss:  # the interrupt came while the CPU was really asleep
                        extra = wake_extra
                        stats.sleep_cycles += ti - ss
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
                if self.dispatch_observers:
                    for ob in self.dispatch_observers:
                        ob(v, ti, he)
                if he <= end and (not heap or heap[0][0] > he) and self._slot_t > he:
                    # nothing happens before the handler ends: RETI now (same as above)
                    self.now = he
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
                        if self._main_state == st_sleep:  # awake for one instruction first
                            self._sleep_since = he + after_reti
                else:
                    self._handler_end = he
                    self._cur_vec = v
        self._run_end = -1
        if end > self.now:
            self.now = end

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
        self.run_until(self.now + n_cycles)

    def run_seconds(self, seconds: float) -> None:
        """Advance emulated time by ``seconds`` (rounded to whole cycles)."""
        self.run_for(round(seconds * io.F_CPU))

    # === interrupt controller ==========================================================
    # The peripherals' interface: ``bits`` is a mask of vector bits (``vector_bit``).
    def raise_irq(self, bits: int) -> None:
        """Set the interrupt flags ``bits`` (a peripheral's event has happened)."""
        f = self._flags | bits
        self._flags = f
        self._pending = f & self._enables

    def clear_irq(self, bits: int) -> None:
        """Clear the interrupt flags ``bits`` (the program or the peripheral cleared them)."""
        f = self._flags & ~bits
        self._flags = f
        self._pending = f & self._enables

    def enable_irq(self, bits: int, on: bool) -> None:
        """Set (``on``) or clear the interrupt enable bits ``bits``."""
        e = self._enables | bits if on else self._enables & ~bits
        self._enables = e
        self._pending = self._flags & e

    def irq_flags(self, bits: int) -> int:
        """The flags among ``bits`` that are set (0: none)."""
        return self._flags & bits

    # The program's interface.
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
            if self._irq_ok_at < self.now + 1:
                self._irq_ok_at = self.now + 1
            if self.iflag_observers:
                for ob in self.iflag_observers:
                    ob(self.now, True)

    def cli(self) -> None:
        """Clear the global interrupt flag."""
        if self._i and self.iflag_observers:
            for ob in self.iflag_observers:
                ob(self.now, False)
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

    def _read_sreg(self) -> int:
        return 0x80 if self._i else 0

    def _write_sreg(self, v: int) -> None:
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
        now = self.now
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
            if self.main_piece_observers:
                for ob in self.main_piece_observers:
                    ob(now, 0)
        elif type(y) is int and y > 0:
            self._main_done = now + y
            self._main_piece = y
            if self.main_piece_observers:
                for ob in self.main_piece_observers:
                    ob(now, y)
        elif type(y) is Atomic and y.cycles > 0:  # type: ignore[union-attr]
            n = cast(int, y.cycles)  # type: ignore[union-attr]
            self._main_done = now + n
            self._main_piece = n
            if self._irq_ok_at < now + n:  # no interrupt before the instruction completes
                self._irq_ok_at = now + n
            if self.main_piece_observers:
                for ob in self.main_piece_observers:
                    ob(now, n)
        else:
            raise McuError(
                f"main program yielded {y!r}; expected a positive int, mcu.SLEEP or mcu.wake_on()"
            )

    def atomic(self, cycles: int) -> Atomic:
        """A main piece of ``cycles`` that interrupts wait for (``yield mcu.atomic(4)``: a
        4-cycle instruction); see ``Atomic``."""
        if type(cycles) is not int or cycles <= 0:
            raise McuError(f"atomic: {cycles!r} is not a positive cycle count")
        return Atomic(cycles)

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
        if self._main_state == _ST_SLEEP and not self._in_handler and self.now > self._sleep_since:
            s += self.now - self._sleep_since
        return s

    def cpu_load(self) -> float:
        """Fraction of elapsed cycles since the last reset not spent sleeping."""
        elapsed = self.now - self.stats.start_cycle
        if elapsed <= 0:
            return 0.0
        return 1.0 - self.sleep_cycles_now() / elapsed

    # === register file =================================================================
    def register(self, name: str, read: RegisterRead, write: RegisterWrite | None = None) -> None:
        """Declare I/O register ``name`` (the datasheet's) with its read and write
        (``write`` None: read-only, a write raises ``McuError``). Called by each peripheral
        for its own registers; the assembled chip makes them attributes."""
        if name in self._reg_read:
            raise McuError(f"register {name} declared twice")
        self._reg_read[name] = read
        self._reg_write[name] = write if write is not None else _read_only(name)

    def register_names(self) -> list[str]:
        """The declared registers, in declaration order."""
        return list(self._reg_read)

    def read_register(self, name: str) -> int:
        """Read register ``name`` (``mcu.read_register("TCNT2")`` is ``mcu.TCNT2``)."""
        return self._reg_read[name]()

    def write_register(self, name: str, value: int) -> None:
        """Write register ``name`` (``mcu.write_register("OCR2A", 9)`` is ``mcu.OCR2A = 9``)."""
        self._reg_write[name](value)

    # === the two ends of a reset (the sequence is emulator.chip.reset) ==================
    def reset_cpu(self) -> None:
        """Reset the CPU: flags, enables and I cleared, handlers and main program dropped."""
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

    def reenter(self, message: str) -> None:
        """After a reset: restart the CPU accounting, log ``message`` and call the
        program's entry again (``boot``)."""
        self.stats.resets += 1
        self.stats.start_cycle = self.now
        self.stats.sleep_cycles = 0
        self.log(message)
        if self._entry is not None:
            self._entry(self)

    # === services ======================================================================
    def log(self, message: str) -> None:
        """A line on the emulator log, stamped with the current cycle."""
        self.log_lines.append((self.now, message))
        if self.log_observers:
            for ob in self.log_observers:
                ob(self.now, message)


def _read_only(name: str) -> RegisterWrite:
    def write(_v: int) -> None:
        raise McuError(f"register {name} is read-only")

    return write

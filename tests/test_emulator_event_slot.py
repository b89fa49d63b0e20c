"""The MCU's replaceable event slot (TIMER1 compare B): same order and effects as the heap."""

from __future__ import annotations

from emulator import iom1284p as io
from emulator.mcu import Mcu


def test_slot_and_heap_events_at_one_cycle_run_in_scheduling_order():
    m = Mcu()
    order: list[str] = []
    m.schedule(500, lambda _s: order.append("heap 1"))
    m.schedule_slot(500, lambda _s: order.append("slot"))
    m.schedule(500, lambda _s: order.append("heap 2"))
    m.schedule(499, lambda _s: order.append("heap 0"))
    m.run_until(1000)
    assert order == ["heap 0", "heap 1", "slot", "heap 2"]


def test_a_new_slot_event_replaces_the_pending_one():
    m = Mcu()
    seen: list[tuple[int, int]] = []
    first = m.schedule_slot(300, lambda s: seen.append((m.cycles, s)))
    second = m.schedule_slot(700, lambda s: seen.append((m.cycles, s)))
    assert second == first + 1
    m.run_until(1000)
    assert seen == [(700, second)]


def test_a_slot_event_scheduled_in_the_past_runs_at_once():
    m = Mcu()
    seen: list[int] = []
    m.run_until(100)
    m.schedule_slot(50, lambda _s: seen.append(m.cycles))
    m.run_until(100)
    assert seen == [100]


def _ocr1b_load(slot: bool) -> tuple[list[tuple[int, int]], list[int], list[int], int]:
    """TIMER1 compare-B interrupts whose handler moves OCR1B (as the ADC pacing does) under
    a TIMER2 tick: every handler entry (vector, cycle), the cycle of every compare-B event
    (as the ADC's trigger sees it) and the core's counters."""
    m = Mcu()
    if not slot:
        m.timer1._b_slot = False  # heap events (cancelled ones dropped in batches)
    entries: list[tuple[int, int]] = []
    matches: list[int] = []
    m.timer1.set_compb_listener(lambda _rising: matches.append(m.cycles))

    def compb() -> int:
        entries.append((io.VECTORS["TIMER1_COMPB"], m.cycles))
        m.OCR1B = (m.OCR1B + 97 + (m.cycles % 5)) & 0xFFFF
        return 40

    def tick() -> int:
        entries.append((io.VECTORS["TIMER2_COMPA"], m.cycles))
        if m.cycles % 3 == 0:
            m.OCR1B = (m.OCR1B + 11) & 0xFFFF  # a second move before the match
        return 30

    m.set_vector("TIMER1_COMPB", compb)
    m.set_vector("TIMER2_COMPA", tick)
    m.sei()
    m.OCR2A = 99
    m.TCCR2A = 2
    m.TIMSK2 = 1 << io.OCIE2A
    m.TCCR2B = 1
    m.OCR1B = 50
    m.TIMSK1 = 1 << io.OCIE1B
    m.TCCR1B = 1
    for _ in range(50):
        m.run_for(1013)
    return entries, matches, list(m.stats.count), m.cycles


def test_timer1_compare_b_in_the_slot_dispatches_exactly_as_through_the_heap():
    with_slot = _ocr1b_load(slot=True)
    with_heap = _ocr1b_load(slot=False)
    assert sum(1 for v, _ in with_slot[0] if v == io.VECTORS["TIMER1_COMPB"]) > 100
    assert len(with_slot[1]) > 100
    assert with_slot == with_heap


def test_a_slot_event_due_inside_a_handler_runs_before_the_woken_main_program():
    """The shortcut RETI (nothing due before the handler ends) must see the slot too:
    the slot event at 150 falls inside the handler (100..~320), so it runs before the
    RETI wakes the sleeping main program."""
    m = Mcu()
    log: list[tuple[str, int]] = []
    adc = io.VECTORS["ADC"]
    m.set_vector("ADC", lambda: 200)

    def raise_adc(_seq: int) -> None:
        m._flags |= 1 << adc
        m._enables |= 1 << adc
        m._pending = m._flags & m._enables

    def main():
        while True:
            yield m.SLEEP  # the instance's (a native class's attribute, compiled)
            log.append(("main", m.cycles))
            m._enables = m._pending = 0

    m.sei()
    m.run_main(main())
    m.schedule(100, raise_adc)
    m.schedule_slot(150, lambda _s: log.append(("slot", m.cycles)))
    m.run_until(2000)
    assert [what for what, _ in log] == ["slot", "main"]
    assert log[0][1] == 150

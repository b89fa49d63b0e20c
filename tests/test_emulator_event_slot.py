"""The MCU's event slots (TIMER1 compare B, the TIMER2 tick, the ADC's conversion end, the
TWI): the same order and effects as the heap."""

from __future__ import annotations

import pytest

from emulator.chip import iom1284p as io
from emulator.chip.mcu import N_EVENT_SLOTS, Mcu, McuError


def test_slot_and_heap_events_at_one_cycle_run_in_scheduling_order():
    m = Mcu()
    order: list[str] = []
    m.schedule(500, lambda _s: order.append("heap 1"))
    m.schedule_slot(2, 500, lambda _s: order.append("slot 2"))
    m.schedule_slot(0, 500, lambda _s: order.append("slot 0"))
    m.schedule(500, lambda _s: order.append("heap 2"))
    m.schedule_slot(3, 499, lambda _s: order.append("slot 3"))
    m.schedule(499, lambda _s: order.append("heap 0"))
    m.schedule_slot(1, 501, lambda _s: order.append("slot 1"))
    m.run_until(1000)
    assert order == ["slot 3", "heap 0", "heap 1", "slot 2", "slot 0", "heap 2", "slot 1"]


@pytest.mark.parametrize("early", [False, True])
@pytest.mark.parametrize("order", [(0, 2, 1), (2, 0, 1), (1, 2, 0), (2, 1, 0)])
def test_slot_events_at_one_cycle_run_in_scheduling_order_whichever_slots_hold_them(
    order: tuple[int, int, int], early: bool
):
    """Ties go by seq whether the first slot event was set when scheduled or found again
    after an earlier slot event ran (slot 3's, when ``early``)."""
    m = Mcu()
    ran: list[int] = []
    for k in order:
        m.schedule_slot(k, 500, lambda _s, k=k: ran.append(k))
    if early:
        m.schedule_slot(3, 400, lambda _s: ran.append(3))
    m.run_until(1000)
    assert ran == ([3] if early else []) + list(order)


def test_a_new_slot_event_replaces_the_pending_one_of_its_slot_only():
    m = Mcu()
    seen: list[tuple[str, int, int]] = []
    first = m.schedule_slot(1, 300, lambda s: seen.append(("1a", m.cycles, s)))
    other = m.schedule_slot(2, 400, lambda s: seen.append(("2", m.cycles, s)))
    second = m.schedule_slot(1, 700, lambda s: seen.append(("1b", m.cycles, s)))
    assert second == other + 1 == first + 2
    m.run_until(1000)
    assert seen == [("2", 400, other), ("1b", 700, second)]


def test_replacing_the_first_slot_event_with_a_later_one_lets_the_others_go_first():
    m = Mcu()
    seen: list[str] = []
    m.schedule_slot(0, 100, lambda _s: seen.append("0 early"))
    m.schedule_slot(3, 200, lambda _s: seen.append("3"))
    m.schedule_slot(0, 300, lambda _s: seen.append("0 late"))
    m.run_until(150)
    assert seen == []
    m.run_until(1000)
    assert seen == ["3", "0 late"]


def test_a_slot_event_scheduled_in_the_past_runs_at_once():
    m = Mcu()
    seen: list[int] = []
    m.run_until(100)
    m.schedule_slot(0, 50, lambda _s: seen.append(m.cycles))
    m.run_until(100)
    assert seen == [100]


def test_the_four_busiest_sources_hold_the_slots_and_no_fifth_is_given():
    m = Mcu()
    assert N_EVENT_SLOTS == 4
    assert sorted([m.timer1._slot[2], m.timer2._slot[1], m.adc._slot, m.twi._slot]) == [0, 1, 2, 3]
    assert m.claim_event_slot() == -1
    with pytest.raises(McuError, match="no event slot"):
        m.schedule_slot(N_EVENT_SLOTS, 10, lambda _s: None)
    heap_only = Mcu(event_slots=False)
    assert (heap_only.timer1._slot[2], heap_only.timer2._slot[1]) == (-1, -1)
    assert (heap_only.adc._slot, heap_only.twi._slot) == (-1, -1)


def _ocr1b_load(slot: bool) -> tuple[list[tuple[int, int]], list[int], list[int], int]:
    """TIMER1 compare-B interrupts whose handler moves OCR1B (as the ADC pacing does) under
    a TIMER2 tick: every handler entry (vector, cycle), the cycle of every compare-B event
    (as the ADC's trigger sees it) and the core's counters. ``slot`` False: every event in
    the heap (cancelled compare-B events dropped in batches)."""
    m = Mcu(event_slots=slot)
    entries: list[tuple[int, int]] = []
    matches: list[int] = []
    m.timer1.on_compare_b = lambda _rising: matches.append(m.cycles)
    m.timer1.need_compare_b(True)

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


def test_timer_events_in_slots_dispatch_exactly_as_through_the_heap():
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
        m.raise_irq(1 << adc)
        m.enable_irq(1 << adc, True)

    def main():
        while True:
            yield m.SLEEP  # the instance's (a native class's attribute, compiled)
            log.append(("main", m.cycles))
            m.enable_irq(1 << adc, False)

    m.sei()
    m.run_main(main())
    m.schedule(100, raise_adc)
    m.schedule_slot(0, 150, lambda _s: log.append(("slot", m.cycles)))
    m.run_until(2000)
    assert [what for what, _ in log] == ["slot", "main"]
    assert log[0][1] == 150


def _adc_and_twi_load(slots: bool) -> tuple[list[tuple[int, int]], list[int], list[int], int]:
    """The ADC auto-triggered by TIMER1 compare B (its handler moves OCR1B and the channel,
    as the firmware's pacing does), a TIMER2 tick and TWI transfers to an absent slave, all
    at once: every handler entry (vector, cycle), every conversion result and the counters.
    """
    m = Mcu(event_slots=slots)
    m.adc.volts_source = lambda ch, cycle: (ch + 1) * 0.3 + (cycle % 977) * 1e-4
    entries: list[tuple[int, int]] = []
    results: list[int] = []
    adc_v, twi_v, tick_v = (io.VECTORS[n] for n in ("ADC", "TWI", "TIMER2_COMPA"))

    def adc() -> int:
        entries.append((adc_v, m.cycles))
        results.append(m.ADC)
        m.ADMUX = (m.ADMUX + 1) & 7
        m.OCR1B = (m.OCR1B + 500) & 0xFFFF  # 4,000 cycles: longer than a first conversion
        m.TIFR1 = 1 << io.OCF1B
        return 60

    def twi() -> int:
        entries.append((twi_v, m.cycles))
        status = m.TWSR & 0xF8
        if status in (io.TW_START, io.TW_REP_START):
            m.TWDR = 0x52
            m.TWCR = (1 << io.TWINT) | (1 << io.TWEN) | (1 << io.TWIE)
        else:  # address NACK: stop, then start again
            m.TWCR = (1 << io.TWINT) | (1 << io.TWEN) | (1 << io.TWSTO) | (1 << io.TWSTA)
            m.TWCR = (1 << io.TWINT) | (1 << io.TWEN) | (1 << io.TWIE) | (1 << io.TWSTA)
        return 45

    def tick() -> int:
        entries.append((tick_v, m.cycles))
        return 30

    m.set_vector("ADC", adc)
    m.set_vector("TWI", twi)
    m.set_vector("TIMER2_COMPA", tick)
    m.sei()
    m.OCR2A = 249
    m.TCCR2A = 2
    m.TIMSK2 = 1 << io.OCIE2A
    m.TCCR2B = 2
    m.TCCR1B = 2  # TIMER1 at F_CPU / 8
    m.OCR1B = 244
    m.ADCSRB = 5  # auto trigger on TIMER1 compare match B
    m.ADCSRA = (1 << io.ADEN) | (1 << io.ADATE) | (1 << io.ADIE) | 7
    m.TWBR = 17
    m.TWCR = (1 << io.TWINT) | (1 << io.TWEN) | (1 << io.TWIE) | (1 << io.TWSTA)
    for _ in range(40):
        m.run_for(5003)
    return entries, results, list(m.stats.count), m.cycles


def test_adc_and_twi_events_in_slots_dispatch_exactly_as_through_the_heap():
    with_slots = _adc_and_twi_load(slots=True)
    with_heap = _adc_and_twi_load(slots=False)
    vectors = {v for v, _ in with_slots[0]}
    assert vectors == {io.VECTORS[n] for n in ("ADC", "TWI", "TIMER2_COMPA")}
    assert len(with_slots[1]) >= 40
    assert with_slots == with_heap

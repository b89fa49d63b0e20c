"""The ATmega1284p core: timer periods from registers, interrupt priority and latency,
no nesting, preemptible main program, SLEEP, watchdog reset."""

from __future__ import annotations

import pytest

from emulator.chip import iom1284p as io
from emulator.chip.mcu import IRQ_OVERHEAD_CYCLES, Mcu, McuError


def _start_timer2_tick(m: Mcu) -> None:
    m.TCCR2A = 1 << io.WGM21  # CTC
    m.OCR2A = 249
    m.TIMSK2 = 1 << io.OCIE2A
    m.TCCR2B = 1 << io.CS21  # prescaler 8


def test_timer2_ctc_prescaler8_ocr249_ticks_every_2000_cycles():
    m = Mcu()
    times: list[int] = []

    def tick() -> int:
        times.append(m.cycles)
        return 20

    m.set_vector("TIMER2_COMPA", tick)
    _start_timer2_tick(m)
    m.sei()
    m.run_for(20_001)
    assert times == [2000 * k for k in range(1, 11)]
    assert m.stats.count[io.VECTORS["TIMER2_COMPA"]] == 10


@pytest.mark.parametrize("cs,prescaler", [(1, 1), (2, 8), (3, 64), (4, 256), (5, 1024)])
def test_timer3_ctc_period_follows_prescaler_and_ocr(cs, prescaler):
    m = Mcu()
    times: list[int] = []
    m.set_vector("TIMER3_COMPA", lambda: times.append(m.cycles) or 10)
    m.OCR3A = 1219
    m.TIMSK3 = 1 << io.OCIE3A
    m.TCCR3B = (1 << io.WGM32) | cs
    m.sei()
    m.run_for(3 * 1220 * prescaler)
    assert times == [1220 * prescaler * k for k in (1, 2, 3)]


def test_tcnt2_is_computed_from_cycles():
    m = Mcu()
    _start_timer2_tick(m)
    m.run_for(8 * 100 + 3)
    assert m.TCNT2 == 100
    m.run_for(8 * 150)
    assert m.TCNT2 == 0  # wrapped at OCR2A = 249 -> 0 after 250 counts


def test_timer_flags_set_without_interrupt_enable_and_clear_by_writing_one():
    m = Mcu()
    m.TCCR2A = 1 << io.WGM21
    m.OCR2A = 9
    m.TCCR2B = 1 << io.CS20
    m.run_for(5)
    assert not m.TIFR2 & (1 << io.OCF2A)
    m.run_for(10)
    assert m.TIFR2 & (1 << io.OCF2A)
    m.TIFR2 = 1 << io.OCF2A
    assert not m.TIFR2 & (1 << io.OCF2A)


def test_pending_interrupts_are_served_in_vector_order_without_nesting():
    m = Mcu()
    order: list[tuple[str, int, bool]] = []
    for name in ("TIMER3_COMPA", "TIMER2_COMPA", "TIMER1_COMPA"):
        m.set_vector(name, lambda n=name: order.append((n, m.cycles, m.in_handler)) or 100)
    # all three compare matches at cycle 100 with I clear, then sei
    m.OCR1A = 99
    m.OCR2A = 99
    m.OCR3A = 99
    m.TIMSK1 = 1 << io.OCIE1A
    m.TIMSK2 = 1 << io.OCIE2A
    m.TIMSK3 = 1 << io.OCIE3A
    m.TCCR2A = 1 << io.WGM21
    m.TCCR1B = (1 << io.WGM12) | 1
    m.TCCR2B = 1
    m.TCCR3B = (1 << io.WGM32) | 1
    m.run_for(150)
    m.TCCR1B = m.TCCR2B = m.TCCR3B = 0  # stop: the flags stay set
    assert order == []
    m.sei()
    m.run_for(1000)
    per = IRQ_OVERHEAD_CYCLES + 100
    assert [o[0] for o in order[:3]] == ["TIMER2_COMPA", "TIMER1_COMPA", "TIMER3_COMPA"]
    # dispatched back to back: one main instruction cycle after each RETI
    t0 = order[0][1]
    assert t0 == 151  # sei at 150: one instruction, then the interrupt
    assert order[1][1] == t0 + per + io.MIN_MAIN_CYCLES_AFTER_RETI
    assert order[2][1] == order[1][1] + per + io.MIN_MAIN_CYCLES_AFTER_RETI


def test_long_handler_delays_other_handlers_and_main_program():
    m = Mcu()
    seen: list[tuple[str, int]] = []

    def t3() -> int:
        seen.append(("T3", m.cycles))
        m.TCCR3B = 0  # one shot
        return 5000

    def t2() -> int:
        seen.append(("T2", m.cycles))
        m.TCCR2B = 0
        return 10

    m.set_vector("TIMER3_COMPA", t3)
    m.set_vector("TIMER2_COMPA", t2)
    m.OCR3A = 999  # at 1000
    m.TIMSK3 = 1 << io.OCIE3A
    m.TCCR3B = (1 << io.WGM32) | 1
    m.OCR2A = 199  # 200 x 8 = at 1600
    m.TCCR2A = 1 << io.WGM21
    m.TIMSK2 = 1 << io.OCIE2A
    m.TCCR2B = 2

    done: list[int] = []

    def main():
        yield 3000
        done.append(m.cycles)
        while True:
            yield m.SLEEP

    m.sei()
    m.run_main(main())
    m.run_for(9000)
    t3_end = 1000 + IRQ_OVERHEAD_CYCLES + 5000
    assert seen[0] == ("T3", 1000)
    assert seen[1] == ("T2", t3_end + 1)  # waited for the long handler
    t2_end = t3_end + 1 + IRQ_OVERHEAD_CYCLES + 10
    # main got 1000 cycles before T3, 1 cycle between the handlers, the rest after T2
    assert done == [t2_end + (3000 - 1000 - 1)]


def test_sleep_parks_main_until_a_handler_returns():
    m = Mcu()
    wake: list[int] = []
    m.set_vector("TIMER2_COMPA", lambda: 50)
    _start_timer2_tick(m)

    def main():
        m.sei()
        for _ in range(3):
            yield m.SLEEP
            wake.append(m.cycles)
        while True:
            yield m.SLEEP

    m.run_main(main())
    m.run_for(7000)
    end = IRQ_OVERHEAD_CYCLES + io.SLEEP_WAKE_EXTRA_CYCLES + 50
    assert wake == [2000 + end, 4000 + end, 6000 + end]
    assert m.stats.main_busy_cycles == 0
    # after each RETI the CPU runs one main instruction awake before it sleeps again
    assert m.cpu_load() == pytest.approx(3 * (end + io.MIN_MAIN_CYCLES_AFTER_RETI) / 7000)


def test_main_program_effects_apply_when_the_piece_completes():
    m = Mcu()
    stamps: list[int] = []

    def main():
        yield 100
        stamps.append(m.cycles)
        yield 250
        stamps.append(m.cycles)

    m.run_main(main())
    m.run_for(1000)
    assert stamps == [100, 350]
    assert m.stats.main_busy_cycles == 350


def test_bad_yield_and_unknown_vector_give_clear_errors():
    m = Mcu()
    with pytest.raises(McuError, match="unknown interrupt vector"):
        m.set_vector("TIMER9_COMPA", lambda: 1)

    def main():
        yield 1.5

    with pytest.raises(McuError, match="positive int"):
        m.run_main(main())


def test_enabled_interrupt_without_handler_is_reported():
    m = Mcu()
    _start_timer2_tick(m)
    m.sei()
    with pytest.raises(McuError, match="no handler"):
        m.run_for(3000)


def test_watchdog_not_reset_resets_chip_and_reenters_program():
    m = Mcu()
    boots: list[int] = []

    def entry(mcu: Mcu) -> None:
        boots.append(mcu.cycles)
        if len(boots) == 1:
            mcu.WDTCSR = (1 << io.WDCE) | (1 << io.WDE)
            mcu.WDTCSR = 1 << io.WDE  # shortest timeout: 2K cycles of 128 kHz = 16 ms

    m.boot(entry)
    m.run_for(400_000)
    assert boots == [0, 320_000]
    assert m.MCUSR & (1 << io.WDRF)


def test_watchdog_kept_alive_by_wdr_does_not_reset():
    m = Mcu()
    boots: list[int] = []

    def entry(mcu: Mcu) -> None:
        boots.append(mcu.cycles)
        mcu.WDTCSR = (1 << io.WDCE) | (1 << io.WDE)
        mcu.WDTCSR = 1 << io.WDE

        def main():
            while True:
                yield 100_000
                mcu.wdr()

        mcu.run_main(main())

    m.boot(entry)
    m.run_for(2_000_000)
    assert boots == [0]


def test_gpio_outputs_notify_listeners_and_pin_reads_levels():
    m = Mcu()
    seen: list[tuple[str, int]] = []
    m.ports["B"].output_observers.append(lambda c, v: seen.append((c, v)))
    m.DDRB = 0x03
    m.PORTB = 0x02
    m.PINB = 0x03  # toggle both
    assert seen == [("B", 0x02), ("B", 0x01)]
    m.ports["D"].drive(6, 1)
    assert m.PIND & (1 << 6)
    assert m.PINB == 0x01


def test_handlers_registered_after_a_watchdog_reset_are_the_ones_dispatched():
    m = Mcu()
    calls: list[tuple[int, int]] = []

    def entry(mcu: Mcu) -> None:
        gen = mcu.stats.resets
        mcu.set_vector("TIMER2_COMPA", lambda: calls.append((gen, mcu.cycles)) or 10)
        _start_timer2_tick(mcu)
        if gen == 0:
            mcu.WDTCSR = (1 << io.WDCE) | (1 << io.WDE)
            mcu.WDTCSR = 1 << io.WDE  # reset at 320,000 cycles
        mcu.sei()

    m.boot(entry)
    m.run_for(330_000)
    assert m.stats.resets == 1
    after = [c for c in calls if c[1] > 320_000]
    assert after and all(gen == 1 for gen, _ in after)


def test_wake_on_resumes_main_only_after_the_named_handler():
    m = Mcu()
    resumed: list[int] = []
    m.set_vector("TIMER2_COMPA", lambda: 10)
    m.set_vector("TIMER3_COMPA", lambda: 10)
    _start_timer2_tick(m)  # every 2,000 cycles
    m.OCR3A = 4999  # every 5,000 cycles
    m.TIMSK3 = 1 << io.OCIE3A
    m.TCCR3B = (1 << io.WGM32) | 1

    def main():
        while True:
            yield m.wake_on("TIMER3_COMPA")
            resumed.append(m.cycles)

    m.sei()
    m.run_main(main())
    m.run_for(16_000)
    end = IRQ_OVERHEAD_CYCLES + io.SLEEP_WAKE_EXTRA_CYCLES + 10
    # at 10,000 TIMER2 (lower vector) runs first without waking main; TIMER3 follows one
    # cycle after its RETI, served while the CPU is awake for that instruction: no wake-up
    # penalty for it (the datasheet's +5 is for an interrupt that arrives in sleep)
    awake = end - io.SLEEP_WAKE_EXTRA_CYCLES
    assert resumed == [5000 + end, 10_000 + end + 1 + awake, 15_000 + end]
    with pytest.raises(McuError, match="unknown interrupt vector"):
        m.wake_on("NOPE")


@pytest.mark.parametrize("new_ocr,expect", [(2000, 2001), (500, 65536 + 501)])
def test_ocr_write_on_running_timer_retargets_the_next_match(new_ocr, expect):
    m = Mcu()
    hits: list[int] = []
    m.set_vector("TIMER1_COMPA", lambda: hits.append(m.cycles) or 10)
    m.OCR1A = 60_000
    m.TIMSK1 = 1 << io.OCIE1A
    m.TCCR1B = 1  # normal mode, prescaler 1
    m.sei()
    m.run_for(1000)
    m.OCR1A = new_ocr
    m.run_for(70_000)
    assert hits[0] == expect


def test_mcusr_flags_clear_by_writing_zero_and_cannot_be_set_by_software():
    m = Mcu()
    assert m.MCUSR == 1 << io.PORF
    m.MCUSR = 0xFF
    assert m.MCUSR == 1 << io.PORF
    m.MCUSR = 0
    assert m.MCUSR == 0
    m.reset(io.WDRF)
    assert m.MCUSR == 1 << io.WDRF


def test_sei_inside_a_handler_does_not_let_another_handler_nest():
    m = Mcu()
    log: list[tuple[str, int]] = []

    def slow() -> int:
        log.append(("T3", m.cycles))
        m.sei()  # would allow nesting on the chip; the contract has none
        m.TCCR3B = 0
        return 10_000

    m.set_vector("TIMER3_COMPA", slow)
    m.set_vector("TIMER2_COMPA", lambda: log.append(("T2", m.cycles)) or 10)
    m.OCR3A = 99
    m.TIMSK3 = 1 << io.OCIE3A
    m.TCCR3B = (1 << io.WGM32) | 1  # T3 at 100
    _start_timer2_tick(m)  # T2 at 2,000, during T3's 10,000-cycle body
    m.sei()
    m.run_for(12_000)
    assert log[0] == ("T3", 100)
    assert log[1] == ("T2", 100 + IRQ_OVERHEAD_CYCLES + 10_000 + 1)


# --- datasheet timing of critical sections, wake-up and multi-cycle instructions ----------
def _raise_at(m: Mcu, cycle: int, vector: str) -> None:
    """Flag ``vector`` (enabled) at ``cycle``, as a peripheral's event would."""
    from emulator.chip.mcu import vector_bit

    bit = vector_bit(vector)
    m.enable_irq(bit, True)
    m.schedule(cycle, lambda _s: m.raise_irq(bit))


def test_an_interrupt_in_a_critical_section_waits_for_its_cycles_and_one_instruction_after_sei():
    # datasheet: with I clear the flag is remembered; after SEI the next instruction runs
    # before any pending interrupt
    m = Mcu()
    served: list[int] = []
    m.set_vector("INT0", lambda: served.append(m.cycles) or 20)

    def main():
        yield 100
        m.cli()
        yield 500  # the critical section: cycles 100 .. 600 with I clear
        m.sei()
        yield 50

    m.sei()
    m.run_main(main())
    _raise_at(m, 300, "INT0")
    m.run_for(2000)
    assert served == [601]


def test_the_wake_up_penalty_is_charged_only_to_an_interrupt_that_arrives_in_sleep():
    m = Mcu()
    served: list[tuple[str, int]] = []
    m.set_vector("INT0", lambda: served.append(("INT0", m.cycles)) or 40)
    m.set_vector("INT1", lambda: served.append(("INT1", m.cycles)) or 40)

    def main():
        while True:
            yield m.SLEEP

    m.sei()
    m.run_main(main())
    _raise_at(m, 1000, "INT0")  # wakes a sleeping CPU: + 5 cycles
    _raise_at(m, 1010, "INT1")  # pending at INT0's RETI: served after one main instruction
    m.run_for(3000)
    int0_end = 1000 + IRQ_OVERHEAD_CYCLES + io.SLEEP_WAKE_EXTRA_CYCLES + 40
    assert served == [("INT0", 1000), ("INT1", int0_end + io.MIN_MAIN_CYCLES_AFTER_RETI)]
    v0, v1 = io.VECTORS["INT0"], io.VECTORS["INT1"]
    assert m.stats.cycles[v0] == IRQ_OVERHEAD_CYCLES + io.SLEEP_WAKE_EXTRA_CYCLES + 40
    assert m.stats.cycles[v1] == IRQ_OVERHEAD_CYCLES + 40  # the CPU was awake


def test_a_handler_that_does_not_wake_the_main_program_leaves_the_cpu_awake_for_a_pending_one():
    m = Mcu()
    m.set_vector("INT0", lambda: 40)
    m.set_vector("INT1", lambda: 40)
    m.set_vector("TIMER3_COMPA", lambda: 10)

    def main():
        while True:
            yield m.wake_on("TIMER3_COMPA")

    m.sei()
    m.run_main(main())
    _raise_at(m, 1000, "INT0")
    _raise_at(m, 1010, "INT1")
    m.run_for(3000)
    assert m.stats.cycles[io.VECTORS["INT1"]] == IRQ_OVERHEAD_CYCLES + 40


def test_a_multi_cycle_instruction_completes_before_an_interrupt_is_served():
    # datasheet: an interrupt that occurs during a multi-cycle instruction is served after
    # the instruction completes; a plain piece of main program is preempted at once
    for atomic, expect in ((True, 104), (False, 102)):
        m = Mcu()
        served: list[int] = []
        m.set_vector("INT0", lambda served=served, m=m: served.append(m.cycles) or 20)

        def main(m=m, atomic=atomic):
            yield 100
            yield m.atomic(4) if atomic else 4  # e.g. a 4-cycle CALL
            yield 100

        m.sei()
        m.run_main(main())
        _raise_at(m, 102, "INT0")
        m.run_for(1000)
        assert served == [expect], atomic
    with pytest.raises(McuError):
        Mcu().atomic(0)

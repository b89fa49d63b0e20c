"""ADC: conversion time from the prescaler, first-conversion length, channel latched at the
conversion start and the input sampled at sample-and-hold, auto-trigger timing (prescaler
reset at the trigger, sample-and-hold 2 ADC clocks and the result 13.5 ADC clocks after it),
10-bit result against the 3 V reference, free running (datasheet table "ADC Conversion
Time")."""

from __future__ import annotations

import pytest

from emulator.chip import iom1284p as io
from emulator.chip.mcu import Mcu, vector_bit

_START = (1 << io.ADEN) | (1 << io.ADSC) | (1 << io.ADIE)


def _mcu_with_volts(volts: dict[int, float]) -> Mcu:
    m = Mcu()
    m.adc.volts_source = lambda ch, _cycle: volts[ch]
    return m


@pytest.mark.parametrize("adps,div", [(2, 4), (5, 32), (6, 64), (7, 128)])
def test_first_conversion_takes_25_adc_clocks_then_13(adps, div):
    m = _mcu_with_volts({0: 1.0})
    done: list[int] = []

    def isr() -> int:
        done.append(m.cycles)
        m.ADCSRA = _START | adps
        return 30

    m.set_vector("ADC", isr)
    m.sei()
    m.ADCSRA = _START | adps
    m.run_for(25 * div + 2 * 13 * div + 1)
    assert done[0] == 25 * div
    assert done[1] == 25 * div + 13 * div  # restarted at dispatch: 13 ADC clocks later


def test_result_is_floor_of_volts_times_1024_over_3v_clipped():
    for v, code in ((0.0, 0), (1.5, 512), (2.9999, 1023), (3.5, 1023), (-0.2, 0), (1.0, 341)):
        m = _mcu_with_volts({3: v})
        m.ADMUX = 3
        m.ADCSRA = (1 << io.ADEN) | (1 << io.ADSC) | 7
        m.run_for(25 * 128)
        assert m.ADCSRA & (1 << io.ADIF)
        assert code == m.ADC, v


def test_channel_is_latched_at_the_start_and_the_input_sampled_at_sample_and_hold():
    seen: list[tuple[int, int]] = []

    def volts(ch: int, cycle: int) -> float:
        seen.append((ch, cycle))
        return 0.3 * ch

    m = Mcu()
    m.adc.volts_source = volts
    m.ADMUX = 2
    m.ADCSRA = (1 << io.ADEN) | (1 << io.ADSC) | 7
    m.run_for(50)
    m.ADMUX = 5  # changing the mux mid-conversion affects only the next conversion
    m.run_for(25 * 128)
    # first conversion: sample-and-hold 13.5 ADC clocks after the start (datasheet table)
    assert seen == [(2, 27 * 128 // 2)]
    assert int(0.6 * 1024 / 3.0) == m.ADC


def test_a_normal_conversion_samples_its_input_1_5_adc_clocks_after_the_start():
    step_at = 25 * 64 + 40  # the input steps between the start and sample-and-hold
    m = Mcu()
    m.adc.volts_source = lambda _ch, cycle: 2.0 if cycle >= step_at else 0.5
    sampled: list[int] = []
    m.adc.on_conversion = lambda cycle, _mux, _code: sampled.append(cycle)
    m.ADCSRA = (1 << io.ADEN) | (1 << io.ADSC) | 6  # first conversion, ADC clock F_CPU/64
    m.run_for(25 * 64)
    m.ADCSRA = (1 << io.ADEN) | (1 << io.ADSC) | 6  # a normal one, started at 25 * 64
    m.run_for(13 * 64)
    assert sampled[1] == 25 * 64 + 96  # 1.5 ADC clocks of 64 cycles
    assert int(2.0 * 1024 / 3.0) == m.ADC  # the value at sample-and-hold, not at the start


def test_adsc_reads_one_during_conversion_and_adlar_left_adjusts():
    m = _mcu_with_volts({0: 1.5})
    m.ADMUX = 1 << io.ADLAR
    m.ADCSRA = (1 << io.ADEN) | (1 << io.ADSC) | 7
    assert m.ADCSRA & (1 << io.ADSC)
    m.run_for(25 * 128)
    assert not m.ADCSRA & (1 << io.ADSC)
    assert m.ADC == 512 << 6
    assert m.ADCH == (512 << 6) >> 8


def test_free_running_mode_converts_back_to_back_every_13_clocks():
    m = _mcu_with_volts({0: 1.0})
    m.ADCSRA = (1 << io.ADEN) | (1 << io.ADSC) | (1 << io.ADATE) | 6
    m.run_for(25 * 64 + 10 * 13 * 64)
    assert m.adc.conversions == 11


def test_adif_cleared_by_writing_one():
    m = _mcu_with_volts({0: 1.0})
    m.ADCSRA = (1 << io.ADEN) | (1 << io.ADSC) | 7
    m.run_for(25 * 128)
    assert m.ADCSRA & (1 << io.ADIF)
    m.ADCSRA = (1 << io.ADEN) | (1 << io.ADIF) | 7
    assert not m.ADCSRA & (1 << io.ADIF)


def test_auto_trigger_resets_the_prescaler_samples_after_2_clocks_and_ends_after_13_5():
    m = _mcu_with_volts({0: 1.0})
    samples: list[int] = []
    entries: list[int] = []
    m.adc.on_conversion = lambda cycle, mux, code: samples.append(cycle)

    def isr() -> int:
        entries.append(m.cycles)
        m.OCR1B = (m.OCR1B + 244) & 0xFFFF  # next trigger 244 * 8 = 1,952 cycles later
        m.TIFR1 = 1 << io.OCF1B  # clear the flag: the next match is a rising edge
        return 60

    m.set_vector("ADC", isr)
    m.sei()
    m.ADCSRB = 0b101  # ADTS: TIMER1 compare match B
    m.ADCSRA = (1 << io.ADEN) | (1 << io.ADATE) | (1 << io.ADIE) | 6  # ADC clock F_CPU/64
    m.OCR1B = 243
    m.TCCR1B = 2  # normal mode, prescaler 8
    m.run_for(10 * 1952 + 100)
    # compare match at 244 * 8 * k cycles; the first conversion after ADEN samples at 13.5
    # ADC clocks and ends at 25; every later one samples 2 ADC clocks (128 cycles) after
    # the trigger and ends 13.5 clocks (864 cycles) after it. 1952 is not a multiple of 64:
    # the ADC clock restarts at each trigger (prescaler reset), not on the ADEN grid.
    assert samples == [1952 + 864] + [1952 * k + 128 for k in range(2, 10)]
    assert entries == [1952 + 25 * 64] + [1952 * k + 864 for k in range(2, 10)]


def test_auto_trigger_needs_the_flag_cleared_between_matches():
    m = _mcu_with_volts({0: 1.0})
    m.ADCSRB = 0b101
    m.ADCSRA = (1 << io.ADEN) | (1 << io.ADATE) | 7
    m.OCR1B = 99
    m.TCCR1B = 1  # overflow period 65,536 cycles
    m.run_for(3 * 65536)
    assert m.adc.conversions == 1  # OCF1B never cleared: only the first edge triggers


def _auto_triggered_run(
    quiet: bool, busy_main: bool
) -> tuple[list[tuple[int, int, int]], list[int]]:
    """Compare-B paced conversions under a timer interrupt load (and optionally a busy main
    program) that change the channel, so that anything running between a trigger and its
    start shows in the started channel; returns every start and ADC ISR entry."""
    m = Mcu()
    m.adc.volts_source = lambda ch, cycle: 0.5 + (cycle % 997) / 997.0  # time-dependent input
    if not quiet:
        # a no-op event every 16 cycles: every trigger-to-start window (<= 64 cycles)
        # holds an event, so Mcu.quiet_through is never true and every start is scheduled
        # (no-op events change nothing else: see Mcu.drop_events)
        def busy(_seq: int) -> None:
            m.schedule(m.cycles + 16, busy)

        m.schedule(16, busy)
    starts: list[tuple[int, int, int]] = []
    entries: list[int] = []
    m.adc.on_conversion = lambda cycle, mux, code: starts.append((cycle, mux, code))

    def adc_isr() -> int:
        entries.append(m.cycles)
        m.ADMUX = (m.ADMUX + 1) & 7
        m.OCR1B = (m.OCR1B + 244) & 0xFFFF
        m.TIFR1 = 1 << io.OCF1B
        return 60

    def tick_isr() -> int:
        m.ADMUX ^= 4  # an interrupt in the trigger-to-start window changes the channel
        return 45

    m.set_vector("ADC", adc_isr)
    m.set_vector("TIMER2_COMPA", tick_isr)
    m.sei()
    m.OCR2A = 37
    m.TCCR2A = 2  # CTC
    m.TIMSK2 = 1 << io.OCIE2A
    m.TCCR2B = 2  # /8: a tick every 304 cycles, sometimes inside a (<= 64-cycle) trigger window
    m.ADCSRB = 0b101
    m.ADCSRA = (1 << io.ADEN) | (1 << io.ADATE) | (1 << io.ADIE) | 6
    m.OCR1B = 243
    m.TCCR1B = 2
    if busy_main:

        def main():
            while True:
                m.ADMUX ^= 2  # so does main code that runs in the window
                yield 151

        m.run_main(main())
    for _ in range(200):  # many run_until ends, some inside a trigger window
        m.run_for(977)
    return starts, entries


@pytest.mark.parametrize("busy_main", [False, True])
def test_starting_at_once_when_nothing_can_run_before_the_adc_clock_edge_changes_nothing(
    busy_main: bool,
):
    fast = _auto_triggered_run(quiet=True, busy_main=busy_main)
    slow = _auto_triggered_run(quiet=False, busy_main=busy_main)
    assert len(fast[0]) > 90
    assert fast == slow


def test_quiet_through_is_false_outside_run_until_and_when_anything_is_due():
    m = Mcu()
    assert not m.quiet_through(m.cycles + 10)  # not inside run_until
    seen: list[tuple[bool, bool, bool]] = []

    def probe(_seq: int) -> None:
        now = m.cycles
        seen.append(
            (m.quiet_through(now + 50), m.quiet_through(now + 100), m.quiet_through(now + 5000))
        )

    m.schedule(1000, probe)
    m.schedule(1100, lambda _s: None)  # another event 100 cycles after the probe
    m.run_until(3000)
    # 50 cycles: quiet; 100: the other event is due then; 5000: beyond this run_until's end
    assert seen == [(True, False, False)]


def test_quiet_through_is_false_while_an_interrupt_is_pending():
    m = Mcu()
    seen: list[bool] = []
    m.set_vector("ADC", lambda: 10)

    def probe(_seq: int) -> None:
        bit = vector_bit("ADC")
        m.raise_irq(bit)
        m.enable_irq(bit, True)
        seen.append(m.quiet_through(m.cycles + 20))
        m.clear_irq(bit)
        m.enable_irq(bit, False)

    m.schedule(500, probe)
    m.run_until(2000)
    assert seen == [False]

"""ADC unit on the emulated chip: ring sizes, sample rate and ring refresh rate, measured in emulated time."""

from __future__ import annotations

from emulator.testbed.rig import F_CPU, Rig
from firmware import adc, board


def _rig_after_boot() -> Rig:
    rig = Rig(seed=5)
    rig.run_until(0.8)
    return rig


def test_sampling_runs_at_about_10_2_khz_and_refreshes_rings_at_about_128_hz():
    rig = _rig_after_boot()
    a = rig.fw.adc
    s0, r0, c0, m0 = a.samples, a.refreshes, rig.mcu.cycles, a.missed
    rig.run_for(1.0)
    seconds = (rig.mcu.cycles - c0) / F_CPU
    samples = (a.samples - s0) & 0xFFFF
    missed = (a.missed - m0) & 0xFFFF
    refreshes = (a.refreshes - r0) & 0xFF
    rate = samples / seconds
    # the trigger grid: TIMER1 compare B every 244 ticks (1,952 cycles); every slot of it
    # is either sampled or counted as skipped (the handler ran after it had passed)
    slots = seconds * F_CPU / (adc.ADC_TRIGGER_TICKS * 8)
    assert abs(samples + missed - slots) <= 2
    # a slot is skipped only when handlers of higher priority hold the ADC handler off past
    # the next trigger (the slack after a 13.5-clock conversion is 224 cycles): rare
    assert missed < 0.005 * slots
    assert 10_100 < rate < 10_300
    assert 127 <= refreshes <= 129
    assert abs(refreshes - samples / adc.SAMPLES_PER_REFRESH) <= 1


def test_rings_hold_12_and_4_samples_of_the_right_channels():
    rig = _rig_after_boot()
    a = rig.fw.adc
    assert [len(r) for r in a.rings] == [adc.RING_SIZE[ch] for ch in range(8)]
    assert len(a.rings[board.ADC_GYRO_ROLL]) == 12 and len(a.rings[board.ADC_ACC_Z]) == 4
    assert len(a.rings[board.ADC_BATTERY]) == 4
    for ch in range(8):
        assert a.sums[ch] == sum(a.rings[ch])  # running sums stay exact
    # the battery ring reads the divider (15-17 V / 11 on a 3 V, 10-bit ADC)
    assert all(480 < v < 600 for v in a.rings[board.ADC_BATTERY])
    # level at rest: acc z sits 1 g (0.6 V, ~205 counts) below acc x and y
    x = sum(a.rings[board.ADC_ACC_X]) / 12
    z = sum(a.rings[board.ADC_ACC_Z]) / 4
    assert 170 < x - z < 240


def test_the_converter_walks_the_80_entry_schedule_without_skipping():
    rig = _rig_after_boot()
    seen: list[int] = []
    rig.mcu.adc.on_conversion = lambda cycle, mux, code: seen.append(mux & 7)
    rig.run_for(0.05)
    assert len(seen) > 2 * adc.SAMPLES_PER_REFRESH
    n = adc.SAMPLES_PER_REFRESH
    offsets = [
        o for o in range(n) if all(ch == adc.SCHEDULE[(j + o) % n] for j, ch in enumerate(seen))
    ]
    assert offsets  # (the schedule repeats every 20 samples: 4 alignments fit)

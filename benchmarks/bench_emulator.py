"""Real-time factor of the emulator core under the FlightCtrl interrupt load.

The load is ``emulator/testbed/testprog.py`` on the FlightCtrl board: 10 kHz TIMER2 tick, ADC
restarted from its handler (~12 kHz), USART0 streaming at 58,140 baud from its UDRE
handler, S.Bus frames into USART1, a TWI round to six BL-Ctrls every 128 Hz frame and a
main loop of declared-cost pieces (~33,000 interrupts per emulated second). Reported:
emulated seconds per wall second (``extra_info['rtf']``, from the fastest round), and
the same for a bare 100 kHz timer interrupt (the per-interrupt cost of the core).

Run: python3 -m pytest benchmarks/bench_emulator.py --benchmark-enable
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any

from emulator.chip import iom1284p as io
from emulator.chip.mcu import Mcu
from emulator.devices.board import FlightCtrlBoard
from emulator.devices.rc import ScriptedSticks
from emulator.testbed.testprog import make_entry

EMULATED_S = 1.0


def _full_load() -> Mcu:
    m = Mcu()
    board = FlightCtrlBoard(m, sticks=ScriptedSticks(), rc="sbus")
    board.adc_source = lambda ch, _c: 0.3 * ch
    entry, _st = make_entry()
    m.boot(entry)
    return m


def test_bench_full_flightctrl_interrupt_load(benchmark):
    def setup() -> tuple[tuple[Mcu], dict[str, Any]]:
        return (_full_load(),), {}

    def run(m: Mcu) -> Mcu:
        m.run_seconds(EMULATED_S)
        return m

    m = benchmark.pedantic(run, setup=setup, rounds=5, iterations=1)
    interrupts = sum(m.stats.count)
    benchmark.extra_info["emulated_s"] = EMULATED_S
    benchmark.extra_info["interrupts"] = interrupts
    if benchmark.stats is not None:
        best = benchmark.stats.stats.min
        benchmark.extra_info["rtf"] = round(EMULATED_S / best, 2)
        benchmark.extra_info["ns_per_interrupt"] = round(best / interrupts * 1e9)
    assert interrupts > 30_000


def test_bench_bare_timer_interrupt_100khz(benchmark):
    def setup() -> tuple[tuple[Mcu], dict[str, Any]]:
        m = Mcu()
        m.set_vector("TIMER2_COMPA", lambda: 40)
        m.TCCR2A = 1 << io.WGM21
        m.OCR2A = 24  # 25 x 8 = 200 cycles
        m.TIMSK2 = 1 << io.OCIE2A
        m.TCCR2B = 1 << io.CS21

        def main() -> Generator[Any, None, None]:
            while True:
                yield m.SLEEP

        m.sei()
        m.run_main(main())
        return (m,), {}

    def run(m: Mcu) -> Mcu:
        m.run_seconds(EMULATED_S)
        return m

    m = benchmark.pedantic(run, setup=setup, rounds=5, iterations=1)
    n = m.stats.count[io.VECTORS["TIMER2_COMPA"]]
    if benchmark.stats is not None:
        best = benchmark.stats.stats.min
        benchmark.extra_info["rtf"] = round(EMULATED_S / best, 2)
        benchmark.extra_info["ns_per_interrupt"] = round(best / n * 1e9)
    assert n == 100_000

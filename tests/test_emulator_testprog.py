"""The FlightCtrl-load test program runs every peripheral at its rate on the board."""

from __future__ import annotations

from emulator.chip.mcu import Mcu
from emulator.devices.board import FlightCtrlBoard
from emulator.devices.rc import ScriptedSticks
from emulator.testbed.testprog import TX_FRAME, make_entry


def _run(seconds: float) -> tuple[Mcu, FlightCtrlBoard, object]:
    m = Mcu()
    board = FlightCtrlBoard(m, sticks=ScriptedSticks(), rc="sbus")
    board.adc_source = lambda ch, _c: 0.3 * ch
    board.motors[4].telemetry = lambda i, c: (2.0, 30.0)
    entry, st = make_entry()
    m.boot(entry)
    m.run_seconds(seconds)
    return m, board, st


def test_full_load_program_keeps_every_peripheral_at_its_rate():
    m, board, st = _run(1.0)
    assert st.ticks == 10_000 and st.ms == 1000
    assert st.frames == 127 and st.overruns == 0  # the 128th tick is at 1.000 s + 4 cycles
    assert st.twi_rounds == st.frames
    assert board.setpoints() == [st.setpoint] * 6
    assert st.telemetry[4] == (20, 255, 30)
    # ADC restarted from its handler: 13 x 128 cycles + interrupt latency per sample
    assert 11_500 < st.adc_count < 12_100
    assert st.adc_samples == [int(0.3 * ch * 1024 / 3.0) for ch in range(8)]
    # UART at full line rate: one byte per 3,440 cycles
    assert m.usart0.bytes_sent == 20_000_000 // 3440
    assert st.tx_bytes - m.usart0.bytes_sent in (1, 2)  # in the shift register / buffer
    assert st.sbus_bytes == 72 * 25 and st.sbus_errors == 0
    assert m.usart1.overruns == 0 and m.stats.resets == 0
    assert 0.5 < m.cpu_load() < 0.8


def test_full_load_program_output_is_deterministic():
    outs = []
    for _ in range(2):
        m = Mcu()
        FlightCtrlBoard(m, sticks=ScriptedSticks(), rc="sbus")
        entry, _st = make_entry()
        m.boot(entry)
        got = bytearray()
        m.usart0.tx_observers.append(got.append)
        m.run_seconds(0.2)
        outs.append((bytes(got), m.stats.by_name()))
    assert outs[0] == outs[1]
    assert outs[0][0][: len(TX_FRAME)] == TX_FRAME


def test_wake_on_gives_exactly_the_same_run_as_sleep_polling():
    results = []
    for use in (False, True):
        m = Mcu()
        FlightCtrlBoard(m, sticks=ScriptedSticks(), rc="sbus")
        entry, st = make_entry(use_wake_on=use)
        m.boot(entry)
        got = bytearray()
        m.usart0.tx_observers.append(got.append)
        m.run_seconds(0.3)
        results.append(
            (
                bytes(got),
                m.stats.by_name(),
                m.stats.main_busy_cycles,
                m.sleep_cycles_now(),
                st.frames,
            )
        )
    assert results[0] == results[1]

"""VCD tracing: both files parse with a VCD reader; TXD0 transitions decode back to the
bytes sent in either; handlers, TWI, setpoints and LEDs appear in the CPU file; the pins
file holds only one-bit wires at 1 us; tracing off leaves no hooks."""

from __future__ import annotations

import shutil
import subprocess

import pytest
from vcd.reader import TokenKind, tokenize

from emulator.chip.mcu import Mcu
from emulator.devices.board import FlightCtrlBoard
from emulator.devices.rc import ScriptedSticks
from emulator.host.vcd import PIN_CYCLES_PER_TICK, TICKS_PER_CYCLE, VcdTracer, cpu_path
from emulator.testbed.testprog import make_entry


def _parse(path) -> tuple[dict[str, str], dict[str, list[tuple[int, object]]]]:
    """(id -> dotted name, id -> [(time, value)])."""
    names: dict[str, str] = {}
    changes: dict[str, list[tuple[int, object]]] = {}
    scope: list[str] = []
    t = 0
    with open(path, "rb") as f:
        for tok in tokenize(f):
            k = tok.kind
            if k is TokenKind.SCOPE:
                scope.append(tok.scope.ident)
            elif k is TokenKind.UPSCOPE:
                scope.pop()
            elif k is TokenKind.VAR:
                names[tok.var.id_code] = ".".join([*scope, tok.var.reference])
            elif k is TokenKind.CHANGE_TIME:
                t = tok.time_change
            elif k in (TokenKind.CHANGE_SCALAR, TokenKind.CHANGE_VECTOR, TokenKind.CHANGE_STRING):
                ch = tok.data
                changes.setdefault(ch.id_code, []).append((t, ch.value))
    return names, changes


def _series(names, changes, name):
    ident = next(i for i, n in names.items() if n == name)
    return changes.get(ident, [])


def _decode_uart(edges: list[tuple[int, object]], bit_ticks: int) -> bytes:
    """Decode 8N1 bytes from (time, level) transitions of an idle-high line."""
    level_at = sorted((t, int(v)) for t, v in edges)

    def level(t: int) -> int:
        lv = 1
        for tt, v in level_at:
            if tt > t:
                break
            lv = v
        return lv

    out = bytearray()
    i = 0
    while i < len(level_at):
        t0, v = level_at[i]
        if v != 0:
            i += 1
            continue
        byte = sum(level(t0 + (k + 1) * bit_ticks + bit_ticks // 2) << k for k in range(8))
        assert level(t0 + 9 * bit_ticks + bit_ticks // 2) == 1  # stop bit
        out.append(byte)
        end = t0 + 10 * bit_ticks
        while i < len(level_at) and level_at[i][0] < end:
            i += 1
    return bytes(out)


def test_vcd_parses_and_txd0_decodes_to_the_bytes_sent(tmp_path):
    path = tmp_path / "trace.vcd"
    m = Mcu()
    board = FlightCtrlBoard(m, sticks=ScriptedSticks(), rc="sbus")
    sent = bytearray()
    m.usart0.tx_observers.append(sent.append)
    entry, st = make_entry()
    with VcdTracer(m, path, board):
        m.boot(entry)
        m.run_seconds(0.05)
    names, changes = _parse(cpu_path(path))
    txd = _series(names, changes, "usart0.TXD0")
    got = _decode_uart(txd, 344 * TICKS_PER_CYCLE)
    assert len(sent) > 100
    assert got[: len(sent)] == bytes(sent)
    # the pins file: the same bytes at 1 us (edges rounded down to the microsecond)
    pin_names, pin_changes = _parse(path)
    pin_txd = _series(pin_names, pin_changes, "usart0.TXD0")
    assert _decode_uart(pin_txd, 344 // PIN_CYCLES_PER_TICK)[: len(sent)] == bytes(sent)
    # the timer tick handler shows as pulses of 13 + 40 cycles every 2,000 cycles
    tick = _series(names, changes, "isr.TIMER2_COMPA")
    rises = [t for t, v in tick if str(v) == "1"]
    assert [b - a for a, b in zip(rises, rises[1:], strict=False)][:5] == [2000 * 5] * 5
    sp = _series(names, changes, "motors.setpoint0")
    assert sp and int(sp[-1][1]) == board.motors[0].setpoint
    assert {int(v) for _t, v in _series(names, changes, "twi.event")} >= {1, 2, 3, 4}
    assert _series(names, changes, "twi.ack")
    assert _series(names, changes, "usart1.RXD1")  # S.Bus bits
    assert _series(pin_names, pin_changes, "usart1.RXD1")


def test_the_pins_file_has_only_one_bit_wires_and_no_strings(tmp_path):
    path = tmp_path / "p.vcd"
    m = Mcu()
    board = FlightCtrlBoard(m, sticks=ScriptedSticks(), rc="sbus")
    entry, _st = make_entry()
    with VcdTracer(m, path, board):
        m.boot(entry)
        m.run_seconds(0.01)
    head = path.read_text().split("$enddefinitions")[0]
    assert "$timescale 1 us $end" in head
    decls = [ln.split() for ln in head.splitlines() if ln.startswith("$var")]
    assert {(d[1], d[2]) for d in decls} == {("wire", "1")}
    assert sorted(d[4] for d in decls) == sorted(
        ["TXD0", "RXD0", "TXD1", "RXD1", "led_green", "led_red", "buzzer"]
    )
    cpu_head = cpu_path(path).read_text().split("$enddefinitions")[0]
    assert "string" not in cpu_head and "$timescale 10 ns $end" in cpu_head


def test_leds_appear_in_the_trace(tmp_path):
    path = tmp_path / "leds.vcd"
    m = Mcu()
    board = FlightCtrlBoard(m)
    with VcdTracer(m, path, board):
        m.DDRB = 0x03
        m.PORTB = 0x02
        m.run_for(100)
        m.PORTB = 0x00
        m.run_for(100)
    names, changes = _parse(cpu_path(path))
    green = _series(names, changes, "board.led_green")
    assert [(t, int(v)) for t, v in green] == [(0, 1), (100 * TICKS_PER_CYCLE, 0)]
    names, changes = _parse(path)
    green = _series(names, changes, "board.led_green")
    assert [(t, int(v)) for t, v in green] == [(0, 1), (100 // PIN_CYCLES_PER_TICK, 0)]


def test_tracing_off_by_default_and_detached_after_close(tmp_path):
    m = Mcu()
    assert not m.dispatch_observers and not m.main_piece_observers and not m.iflag_observers
    tr = VcdTracer(m, tmp_path / "x.vcd")
    assert m.dispatch_observers
    tr.close()
    assert not m.dispatch_observers and not m.usart0.tx_frame_observers
    m.sei()
    m.run_for(10)  # no hook left behind to fail on a closed file


def test_a_ppm_receivers_pulse_train_is_in_both_files(tmp_path):
    path = tmp_path / "ppm.vcd"
    m = Mcu()
    board = FlightCtrlBoard(m, sticks=ScriptedSticks(), rc="ppm")
    assert board.ppm is not None
    original = board.ppm.pin
    with VcdTracer(m, path, board):
        m.run_seconds(0.05)
    assert board.ppm.pin is original  # unhooked on close
    for file, per_us in ((path, 1), (cpu_path(path), 100)):
        names, changes = _parse(file)
        ppm = _series(names, changes, "board.PPM")
        falls = [t for t, v in ppm if str(v) == "0"]
        # 8 centred channels: falling edges 1500 us apart, frames 22.5 ms apart
        assert [b - a for a, b in zip(falls, falls[1:], strict=False)][:8] == [1500 * per_us] * 8
        assert falls[9] - falls[0] == 22_500 * per_us


@pytest.mark.skipif(
    shutil.which("vcd2fst") is None or shutil.which("fst2vcd") is None,
    reason="GTKWave's vcd2fst/fst2vcd are not installed (Debian package gtkwave)",
)
def test_gtkwaves_reader_takes_both_files_and_keeps_txd0(tmp_path):
    path = tmp_path / "trace.vcd"
    m = Mcu()
    board = FlightCtrlBoard(m, sticks=ScriptedSticks(), rc="sbus")
    sent = bytearray()
    m.usart0.tx_observers.append(sent.append)
    entry, _st = make_entry()
    with VcdTracer(m, path, board):
        m.boot(entry)
        m.run_seconds(0.02)
    assert len(sent) > 20
    for file, bit_ticks in ((path, 344 // PIN_CYCLES_PER_TICK), (cpu_path(path), 344 * 5)):
        fst, back = tmp_path / "t.fst", tmp_path / "back.vcd"
        subprocess.run(["vcd2fst", str(file), str(fst)], check=True, capture_output=True)
        with open(back, "wb") as out:
            subprocess.run(["fst2vcd", str(fst)], check=True, stdout=out, stderr=subprocess.PIPE)
        names, changes = _parse(back)
        got = _decode_uart(_series(names, changes, "usart0.TXD0"), bit_ticks)
        assert got[: len(sent)] == bytes(sent), file.name

"""VCD tracing of the emulated chip and board (pyvcd), for GTKWave or PulseView.

Information
-----------
``VcdTracer(mcu, path, board)`` adds itself to the core's and the peripherals' observer
lists (docs/emulator.md, "Hooks") and writes, at CPU-cycle resolution (timescale 10 ns; one 20 MHz cycle = 5 ticks):

* ``isr.<VECTOR>``: 1 while that handler occupies the CPU (entry to end of RETI);
* ``cpu.I``: the global interrupt flag; ``main.piece``: declared cost (cycles) of the
  main-program piece in progress, 0 while it sleeps;
* ``usart0.TXD0`` / ``usart0.RXD0`` (and USART1): pin levels at bit accuracy;
* ``twi.byte`` and ``twi.event`` (start, stop, addr, write, read; ``+``/``-`` = ACK/NACK);
* ``motors.setpoint<i>``: BL-Ctrl setpoints as they are acknowledged;
* ``board.led_green``, ``board.led_red``, ``board.buzzer``.

Tracing is off unless a tracer is created: the core then only finds its observer lists
empty. Some hooks report future changes (a UART frame's bits, a handler's end); changes
are kept in a heap and written in time order once the emulated clock has passed them.
Call ``close()`` (or use ``with``) to flush and finish the file.
"""

from __future__ import annotations

import contextlib
import heapq
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from vcd import VCDWriter

from emulator.chip import iom1284p as io

if TYPE_CHECKING:
    from emulator.chip.mcu import Mcu
    from emulator.devices.board import FlightCtrlBoard

TICKS_PER_CYCLE = 5
"""VCD time units (10 ns) per CPU cycle at 20 MHz."""
_FLUSH_EVERY = 512


class VcdTracer:
    """Writes a VCD file of the chip's activity. Attach before running."""

    def __init__(self, mcu: Mcu, path: str | Path, board: FlightCtrlBoard | None = None) -> None:
        self._mcu = mcu
        self._file: TextIO = open(path, "w", encoding="ascii")  # noqa: SIM115 (closed in close)
        self._w = VCDWriter(self._file, timescale="10 ns", date="emulated", version="hexamac")
        w = self._w
        self._pending: list[tuple[int, int, Any, Any]] = []
        self._seq = 0
        self._isr = {
            v: w.register_var("isr", name, "wire", size=1, init=0)
            for name, v in io.VECTORS.items()
            if v != 1
        }
        self._iflag = w.register_var("cpu", "I", "wire", size=1, init=0)
        self._piece = w.register_var("main", "piece", "integer", size=32, init=0)
        self._detach: list[tuple[list[Any], Any]] = []
        for n, usart in ((0, mcu.usart0), (1, mcu.usart1)):
            txd = w.register_var(f"usart{n}", f"TXD{n}", "wire", size=1, init=1)
            rxd = w.register_var(f"usart{n}", f"RXD{n}", "wire", size=1, init=1)
            self._listen(usart.tx_frame_observers, self._frame_fn(txd))
            self._listen(usart.rx_frame_observers, self._frame_fn(rxd))
        self._twi_byte = w.register_var("twi", "byte", "integer", size=8, init=0)
        self._twi_event = w.register_var("twi", "event", "string", init="idle")
        self._listen(mcu.twi.bus_observers, self._on_twi)
        self._setpoints = []
        self._leds = {}
        if board is not None:
            for dev in board.motors:
                var = w.register_var("motors", f"setpoint{dev.motor}", "integer", size=8, init=0)
                self._setpoints.append(var)
                self._listen(dev.setpoint_observers, self._on_setpoint)
            from emulator.devices import board as b

            for name, pin in (
                ("led_green", b.PIN_LED_GREEN),
                ("led_red", b.PIN_LED_RED),
                ("buzzer", b.PIN_BUZZER),
            ):
                self._leds[pin] = w.register_var("board", name, "wire", size=1, init=0)
            for letter in {p[0] for p in self._leds}:
                self._listen(mcu.ports[letter].output_observers, self._on_port)
        self._listen(mcu.dispatch_observers, self._on_dispatch)
        self._listen(mcu.main_piece_observers, self._on_piece)
        self._listen(mcu.iflag_observers, self._on_iflag)
        self._add(mcu.cycles, self._iflag, 1 if mcu.SREG & 0x80 else 0)
        self._closed = False
        self._last_t = 0

    def _listen(self, observers: list[Any], fn: Any) -> None:
        observers.append(fn)
        self._detach.append((observers, fn))

    # --- change queue -----------------------------------------------------------------------
    def _add(self, cycle: int, var: Any, value: Any) -> None:
        self._seq += 1
        heapq.heappush(self._pending, (cycle, self._seq, var, value))
        if len(self._pending) > _FLUSH_EVERY:
            self._flush(self._mcu.cycles - 1)

    def _flush(self, upto: int | None) -> None:
        pend = self._pending
        w = self._w
        while pend and (upto is None or pend[0][0] <= upto):
            cycle, _s, var, value = heapq.heappop(pend)
            t = cycle * TICKS_PER_CYCLE
            w.change(var, t, value)
            self._last_t = t

    # --- hooks ------------------------------------------------------------------------------
    def _on_dispatch(self, vector: int, start: int, end: int) -> None:
        var = self._isr[vector]
        self._add(start, var, 1)
        self._add(start, self._iflag, 0)
        self._add(end, var, 0)
        self._add(end, self._iflag, 1)

    def _on_piece(self, cycle: int, cost: int) -> None:
        self._add(cycle, self._piece, cost)

    def _on_iflag(self, cycle: int, level: bool) -> None:
        self._add(cycle, self._iflag, 1 if level else 0)

    def _frame_fn(self, var: Any) -> Any:
        def on_frame(start: int, bit_cycles: int, bits: tuple[int, ...]) -> None:
            last = 1
            for k, b in enumerate(bits):
                if b != last:
                    self._add(start + k * bit_cycles, var, b)
                    last = b
            if last != 1:
                self._add(start + len(bits) * bit_cycles, var, 1)

        return on_frame

    def _on_twi(self, cycle: int, kind: str, value: int, ack: bool) -> None:
        self._add(cycle, self._twi_event, f"{kind}{'+' if ack else '-'}")
        if kind in ("addr", "write", "read"):
            self._add(cycle, self._twi_byte, value)

    def _on_setpoint(self, motor: int, value: int, cycle: int) -> None:
        self._add(cycle, self._setpoints[motor], value)

    def _on_port(self, letter: str, out: int) -> None:
        cyc = self._mcu.cycles
        for (pl, bit), var in self._leds.items():
            if pl == letter:
                self._add(cyc, var, out >> bit & 1)

    # --- end --------------------------------------------------------------------------------
    def close(self) -> None:
        """Flush every change and close the file (removes itself from every observer list)."""
        if self._closed:
            return
        self._closed = True
        m = self._mcu
        for observers, fn in self._detach:
            if fn in observers:
                observers.remove(fn)
        try:
            self._flush(None)
            self._w.close(max(m.cycles * TICKS_PER_CYCLE, self._last_t))
            self._file.close()
        except OSError:  # disk full: the file is released all the same, the error raised
            with contextlib.suppress(OSError):
                self._file.close()
            raise

    def __enter__(self) -> VcdTracer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""VCD tracing of the emulated chip and board (pyvcd): two files, for logic analysers
(PulseView / sigrok-cli) and waveform viewers (GTKWave).

Information
-----------
``VcdTracer(mcu, path, board)`` adds itself to the core's and the peripherals' observer
lists (docs/emulator.md, "Hooks") and writes two IEEE 1364 VCD files:

* ``path``, the *pins* file, what a logic analyser clipped to the board records:
  ``usart0.TXD0`` / ``usart0.RXD0`` (the MikroKopter link, 58,140 baud 8N1),
  ``usart1.TXD1`` / ``usart1.RXD1`` (RXD1: the S.Bus receiver after the board's
  inverter, 100,000 baud 8E2), ``board.led_green``, ``board.led_red``,
  ``board.buzzer`` and, with a PPM receiver, ``board.PPM`` (its sum signal on ICP1). One-bit ``wire`` variables only, timescale 1 us (the change at
  cycle c is written at ``c // 20`` us). sigrok's VCD input turns the timescale into
  its sample rate, so 1 us means 1 MHz: 17.2 samples per bit at 58,140 baud, 10 per
  S.Bus bit, and a minute of trace is 60 M samples of one byte (7 channels), which
  PulseView holds in about 60 MB. At the old 10 ns it was 6 G samples of 6 bytes.
* :func:`cpu_path` (``run.vcd`` -> ``run.cpu.vcd``), the *CPU* file, at CPU-cycle
  resolution (timescale 10 ns; one 20 MHz cycle = 5 ticks): ``isr.<VECTOR>`` (1 while
  that handler occupies the CPU, entry to end of RETI), ``cpu.I`` (the global
  interrupt flag), ``main.piece`` (``integer``: declared cost in cycles of the
  main-program piece in progress, 0 while it sleeps), the four UART pins again (to
  line them up with the handlers), ``twi.byte`` (``integer``) with ``twi.event``
  (``reg [2:0]``, a code of :data:`TWI_EVENT_CODES`) and ``twi.ack`` (1 ACK, 0 NACK),
  ``motors.setpoint<i>`` (``integer``, as acknowledged) and the board's LEDs.

Only standard VCD types are written: the former ``string`` variable ``twi.event``
("start+", "addr-", ...) made sigrok's importer skip its values with warnings and is
now a 3-bit code plus the ACK wire. sigrok-cli 0.7 imports the one-bit wires of
either file and leaves out multi-bit ones; GTKWave shows all of them.

Tracing is off unless a tracer is created: the core then only finds its observer lists
empty. Some hooks report future changes (a UART frame's bits, a handler's end); changes
are kept in a heap and written in time order once the emulated clock has passed them.
Call ``close()`` (or use ``with``) to flush and finish both files.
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
"""CPU file: VCD time units (10 ns) per CPU cycle at 20 MHz."""
PIN_CYCLES_PER_TICK = io.F_CPU // 1_000_000
"""Pins file: CPU cycles per VCD time unit (1 us)."""
TWI_EVENT_CODES: dict[str, int] = {
    "idle": 0,
    "start": 1,
    "stop": 2,
    "addr": 3,
    "write": 4,
    "read": 5,
    "buserror": 6,
}
"""``twi.event`` values in the CPU file (the TWI unit's observer kinds)."""


def cpu_path(path: str | Path) -> Path:
    """The CPU file that goes with the pins file ``path``: ``run.vcd`` -> ``run.cpu.vcd``."""
    p = Path(path)
    stem = p.name[: -len(".vcd")] if p.name.endswith(".vcd") else p.name
    return p.with_name(f"{stem}.cpu.vcd")


_FLUSH_EVERY = 512


class VcdTracer:
    """Writes a VCD file of the chip's activity. Attach before running."""

    def __init__(self, mcu: Mcu, path: str | Path, board: FlightCtrlBoard | None = None) -> None:
        self._mcu = mcu
        self.path = Path(path)
        self.cpu_path = cpu_path(path)
        self._files: list[TextIO] = []
        self._files.append(open(self.path, "w", encoding="ascii"))  # noqa: SIM115 (close)
        try:
            self._files.append(open(self.cpu_path, "w", encoding="ascii"))  # noqa: SIM115
        except OSError:
            self._files[0].close()
            raise
        pins = VCDWriter(self._files[0], timescale="1 us", date="emulated", version="hexamac")
        w = VCDWriter(self._files[1], timescale="10 ns", date="emulated", version="hexamac")
        self._writers = (pins, w)
        self._w = w
        self._pending: list[tuple[int, int, int, Any, Any]] = []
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
            pair = []
            for name in (f"TXD{n}", f"RXD{n}"):
                pair.append(
                    (
                        w.register_var(f"usart{n}", name, "wire", size=1, init=1),
                        pins.register_var(f"usart{n}", name, "wire", size=1, init=1),
                    )
                )
            self._listen(usart.tx_frame_observers, self._frame_fn(pair[0]))
            self._listen(usart.rx_frame_observers, self._frame_fn(pair[1]))
        self._twi_byte = w.register_var("twi", "byte", "integer", size=8, init=0)
        self._twi_event = w.register_var("twi", "event", "reg", size=3, init=0)
        self._twi_ack = w.register_var("twi", "ack", "wire", size=1, init=0)
        self._listen(mcu.twi.bus_observers, self._on_twi)
        self._setpoints = []
        self._ppm: tuple[Any, Any] | None = None
        self._leds: dict[tuple[str, int], tuple[Any, Any]] = {}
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
                self._leds[pin] = (
                    w.register_var("board", name, "wire", size=1, init=0),
                    pins.register_var("board", name, "wire", size=1, init=0),
                )
            for letter in {p[0] for p in self._leds}:
                self._listen(mcu.ports[letter].output_observers, self._on_port)
            if board.ppm is not None:  # the PPM sum signal on ICP1 (idle high)
                ppm_vars = (
                    w.register_var("board", "PPM", "wire", size=1, init=1),
                    pins.register_var("board", "PPM", "wire", size=1, init=1),
                )
                self._ppm = (board.ppm, board.ppm.pin)
                receiver_pin = board.ppm.pin

                def ppm_pin(level: int) -> None:
                    self._add(mcu.cycles, ppm_vars[0], level, ppm_vars[1])
                    receiver_pin(level)

                board.ppm.pin = ppm_pin
        self._listen(mcu.dispatch_observers, self._on_dispatch)
        self._listen(mcu.main_piece_observers, self._on_piece)
        self._listen(mcu.iflag_observers, self._on_iflag)
        self._add(mcu.cycles, self._iflag, 1 if mcu.SREG & 0x80 else 0)
        self._closed = False
        self._last_cycle = 0

    def _listen(self, observers: list[Any], fn: Any) -> None:
        observers.append(fn)
        self._detach.append((observers, fn))

    # --- change queue -----------------------------------------------------------------------
    def _add(self, cycle: int, var: Any, value: Any, pin: Any = None) -> None:
        """Queue a change of a CPU-file variable (and of its twin ``pin`` in the pins file)."""
        self._seq += 1
        heapq.heappush(self._pending, (cycle, self._seq, 1, var, value))
        if pin is not None:
            self._seq += 1
            heapq.heappush(self._pending, (cycle, self._seq, 0, pin, value))
        if len(self._pending) > _FLUSH_EVERY:
            self._flush(self._mcu.cycles - 1)

    def _flush(self, upto: int | None) -> None:
        pend = self._pending
        pins, w = self._writers
        while pend and (upto is None or pend[0][0] <= upto):
            cycle, _s, which, var, value = heapq.heappop(pend)
            if which:
                w.change(var, cycle * TICKS_PER_CYCLE, value)
            else:
                pins.change(var, cycle // PIN_CYCLES_PER_TICK, value)
            self._last_cycle = cycle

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

    def _frame_fn(self, vars: tuple[Any, Any]) -> Any:
        var, pin = vars

        def on_frame(start: int, bit_cycles: int, bits: tuple[int, ...]) -> None:
            last = 1
            for k, b in enumerate(bits):
                if b != last:
                    self._add(start + k * bit_cycles, var, b, pin)
                    last = b
            if last != 1:
                self._add(start + len(bits) * bit_cycles, var, 1, pin)

        return on_frame

    def _on_twi(self, cycle: int, kind: str, value: int, ack: bool) -> None:
        self._add(cycle, self._twi_event, TWI_EVENT_CODES.get(kind, 7))
        self._add(cycle, self._twi_ack, 1 if ack else 0)
        if kind in ("addr", "write", "read"):
            self._add(cycle, self._twi_byte, value)

    def _on_setpoint(self, motor: int, value: int, cycle: int) -> None:
        self._add(cycle, self._setpoints[motor], value)

    def _on_port(self, letter: str, out: int) -> None:
        cyc = self._mcu.cycles
        for (pl, bit), (var, pin) in self._leds.items():
            if pl == letter:
                self._add(cyc, var, out >> bit & 1, pin)

    # --- end --------------------------------------------------------------------------------
    def close(self) -> None:
        """Flush every change and close both files (removes itself from every observer list)."""
        if self._closed:
            return
        self._closed = True
        m = self._mcu
        for observers, fn in self._detach:
            if fn in observers:
                observers.remove(fn)
        if self._ppm is not None:
            receiver, pin = self._ppm
            receiver.pin = pin
        try:
            self._flush(None)
            end = max(m.cycles, self._last_cycle)
            self._writers[0].close(end // PIN_CYCLES_PER_TICK)
            self._writers[1].close(end * TICKS_PER_CYCLE)
            for f in self._files:
                f.close()
        except OSError:  # disk full: the files are released all the same, the error raised
            for f in self._files:
                with contextlib.suppress(OSError):
                    f.close()
            raise

    def __enter__(self) -> VcdTracer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

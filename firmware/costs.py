"""The firmware's cycle-cost table: what each handler path and main-loop step costs, CPU cycles.

Information: the emulator does not execute AVR instructions; the firmware
tells it what its code costs (``docs/mcu_interface.md``). Every figure below is
an *estimate* of the avr-gcc ``-Os`` code for that path, made by counting the
work the path does: an interrupt handler's prologue/epilogue (pushing and
popping the registers it uses, ~2 cycles per register each way plus ``SREG``),
2 cycles per SRAM load/store, 1 per 8-bit ALU operation, ~4 per 16-bit and ~8
per 32-bit add, 2 cycles per ``mul`` and ~30 for a 16x16->32 multiply, ~200 for
a 32-bit division, 3-4 per loop iteration of overhead. The emulator adds the
chip's own interrupt entry and ``reti`` latency on top of a handler's cost.

The estimation and control-law costs (main-loop steps 5 and 6) and the MK
codec costs are replaced by the figures measured on simavr once
``firmware/cycle_costs_measured.py`` exists (written by the flash-equivalence
run, ``python3 -m emulator.testbed.avr.costs``): ``COST_STEP5_ESTIMATE`` and
``COST_STEP6_LAW`` are taken from there; the frame encoder's fixed and
per-payload-byte costs follow from its empty-frame and DebugOut figures
(``MK_ENCODE_EMPTY_CYCLES``, ``MK_ENCODE_DEBUG_OUT_CYCLES``), and the
decoder's per-byte cost from ``MK_DECODE_DEBUG_OUT_CYCLES`` over the 94 bytes
of a DebugOut frame on the wire.
"""

from __future__ import annotations

# --- interrupt handlers (body, prologue and epilogue included) ---------------
COST_ISR_TIMER2_TICK = 28
"""10 kHz tick that does not complete a millisecond: push 4 registers, count down."""
COST_ISR_TIMER2_MS = 44
"""10 kHz tick that completes a millisecond: also a 16-bit increment of the ms counter."""
COST_ISR_TIMER1_CAPT = 70
"""PPM edge: read ICR1, 16-bit subtract, compare with the sync gap, scale, store."""
COST_ISR_USART0_RX = 38
"""Byte received: read UDR0, bounds check, store in the frame buffer."""
COST_ISR_USART0_RX_EOF = 52
"""Byte received that is the end-of-frame ``'\\r'``: also flag the frame and swap buffers."""
COST_ISR_USART0_RX_DROP = 30
"""Byte received while no buffer is free, or cut off an over-long frame: counted and dropped."""
COST_ISR_USART0_UDRE = 36
"""Transmit buffer empty: load the next byte of the current frame."""
COST_ISR_USART0_UDRE_NEXT = 56
"""Transmit buffer empty at the end of a frame: switch to the next prepared frame, or stop."""
COST_ISR_ADC = 96
"""Sample complete: read ADC, 16-bit ring-sum update (subtract oldest, add newest), store,
advance the ring index and the 80-entry channel schedule, write ADMUX, restart."""
COST_ISR_TWI = 64
"""TWI state-machine step (one status code): read TWSR, switch, load TWDR / store, write TWCR."""
COST_ISR_TWI_END = 84
"""TWI step that finishes one motor's exchange and addresses the next (or stops the bus)."""
COST_ISR_USART1_RX = 42
"""Serial R/C byte: read UDR1, frame-gap check against the ms counter, store, flag at 25 bytes."""
COST_ISR_TIMER3_128HZ = 40
"""128 Hz tick: release the main program, count overruns."""
COST_ISR_TIMER3_INDICATORS = 70
"""128 Hz tick that also updates LEDs and buzzer (every 16th tick, 8 Hz)."""

# --- initialisation ----------------------------------------------------------
COST_INIT_STEP = 400
"""Register set-up of one initialisation step (a few dozen ``out``/``sts``)."""
COST_EEPROM_READ_BYTE = 12
"""One EEPROM byte read (EERE stalls the CPU 4 cycles) with the loop around it."""
COST_CRC_BYTE = 30
"""CRC-16 update for one byte (table-less, 8 shift/xor rounds, 16-bit)."""

# --- main-loop steps (section 5.3.1), fixed part + per-item part -----------
COST_STEP1_IDLE = 20
"""Step 1 with no frame flagged."""
COST_STEP1_PER_BYTE = 45
"""Step 1 per received frame byte: checksum and base-64 decode."""
COST_STEP1_COMMAND = 600
"""Step 1 acting on one decoded frame (switch on address/command, copy, validate)."""
COST_STEP2_IDLE = 20
"""Step 2 with no serial R/C frame flagged (PPM needs no decoding)."""
COST_STEP2_SBUS = 1400
"""Step 2 decoding one 25-byte S.Bus frame into 16 11-bit channels and scaling them."""
COST_STEP3_SENSORS = 900
"""Step 3: copy 8 ring sums with interrupts off, remove neutrals, battery scaling."""
COST_STEP4_MODES = 450
"""Step 4: stick commands, mode state machine, in-air heuristic, failsafe, battery."""
COST_STEP5_ESTIMATE = 6000
"""Step 5 estimate until measured on simavr (see the module docstring)."""
COST_STEP6_LAW = 9000
"""Step 6 estimate until measured on simavr (see the module docstring)."""
COST_STEP6_ADAPTIVE = 28849 + 400
"""Step 6, the adaptive law when it flies (``ada_controller`` 1): ``adaptive_step``'s worst
case on simavr (adaptive.c at 8cded3c, docs/control.md "C twin and cost on simavr":
28,849 cycles, mixer stage 5) plus an estimate of 400 for the measured-rate pipeline,
the gates and the 24-entry mixer copy of ``firmware/ftc.py`` (not measured)."""
COST_STEP6_ADAPTIVE_DISARMED = 2771 + 400
"""Step 6, the adaptive law while disarmed (it resets): the unit's simavr cost of that
path (2,771 cycles, the same table) plus the same 400 for ``firmware/ftc.py``."""
COST_STEP56_INHIBITED = 150
"""Steps 5 and 6 while no control law is linked in (setpoints held at 0)."""
COST_STEP7_TWI_START = 120
"""Step 7: copy six setpoints, write TWCR with TWSTA."""
COST_STEP8_IDLE = 40
"""Step 8 with nothing to send or the next-frame buffer still full."""
COST_STEP8_FRAME_BASE = 300
"""Step 8 assembling one frame: header, request bookkeeping, first-byte load."""
COST_STEP8_PER_PAYLOAD_BYTE = 25
"""Step 8 per payload byte: copy, base-64 encode (4/3 characters), checksum."""
COST_STEP_ACCOUNTING = 80
"""End of the main loop: read TCNT3, worst case, handler-load bookkeeping."""
COST_EEPROM_WRITE_BYTE = 60
"""Start one EEPROM byte write (EEMPE/EEPE sequence) from the write queue."""

try:  # measured law costs replace the estimates once the flash-equivalence run wrote them
    from firmware import cycle_costs_measured as _measured  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - depends on whether the AVR run has happened
    _measured = None

DEBUG_OUT_PAYLOAD_BYTES = 66
DEBUG_OUT_WIRE_BYTES = 94
"""A DebugOut frame: 66 payload bytes, 88 characters + 6 framing bytes on the wire."""

if _measured is not None:  # pragma: no cover - depends on whether the AVR run has happened
    COST_STEP5_ESTIMATE = int(getattr(_measured, "COST_STEP5_ESTIMATE", COST_STEP5_ESTIMATE))
    COST_STEP6_LAW = int(getattr(_measured, "COST_STEP6_LAW", COST_STEP6_LAW))
    _enc0 = getattr(_measured, "MK_ENCODE_EMPTY_CYCLES", None)
    _enc66 = getattr(_measured, "MK_ENCODE_DEBUG_OUT_CYCLES", None)
    _dec = getattr(_measured, "MK_DECODE_DEBUG_OUT_CYCLES", None)
    if _enc0 is not None and _enc66 is not None:
        COST_STEP8_FRAME_BASE = int(_enc0) + COST_STEP8_IDLE
        COST_STEP8_PER_PAYLOAD_BYTE = (int(_enc66) - int(_enc0)) // DEBUG_OUT_PAYLOAD_BYTES
    if _dec is not None:
        COST_STEP1_PER_BYTE = int(_dec) // DEBUG_OUT_WIRE_BYTES

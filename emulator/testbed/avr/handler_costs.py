"""Measured cycles of every interrupt-handler path and of main-loop steps 2, 3, 4 and 7.

``firmware/avr/handlers.c`` holds the C twins of the firmware's handlers
(``firmware/timing.py``, ``adc.py``, ``uart.py``, ``rc.py``, ``motors.py``,
``main.py``'s TIMER3 handler with ``indicators.py``) and of main-loop steps 2
(S.Bus decode / PPM frame), 3 (sensor sums), 4 (modes) and 7 (TWI round start). The
harness's request ``'H'`` puts the C state in the one that makes one *path*
run, times the call with TIMER1 at clk/1 and checks that the path did what it
is named for. Each path here is ``(name, number, arguments)``: the number is
``handlers.c``'s ``P_*``; the arguments are data values for paths whose cycle
count depends on data (the 32-bit divisions of the handler load, the S.Bus and
PPM scaling), and the cost of such a path is its maximum over
them (a sweep of the whole input range where it is small).

What a figure is: a handler's cycles from its first instruction (the
prologue) to its ``reti`` excluded, which is what a handler's declared cost
means to the emulator (it adds the interrupt response, the vector ``jmp`` and
``reti``: ``docs/mcu_interface.md``). The harness calls the path through a
function pointer (``icall``, 3 cycles) and the handler's ``reti`` returns (5);
both are removed by subtracting the same measurement of an empty handler that
is only ``reti``. A main-loop step's figure is, likewise, its body without the
call and ``ret``.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from emulator.testbed.avr.runner import AvrHarness, HarnessError

_ONE = (0,)

#: (table name, handlers.c path number, arguments); the table entry is COST_<name>
PATHS: tuple[tuple[str, int, Sequence[int]], ...] = (
    ("ISR_TIMER2_TICK", 1, _ONE),
    ("ISR_TIMER2_MS", 2, _ONE),
    ("ISR_ADC_HIGH", 10, (0, 1023)),
    ("ISR_ADC_HIGH_WRAP", 11, (0, 1023)),
    ("ISR_ADC_LOW", 12, (0, 1023)),
    ("ISR_ADC_LOW_WRAP", 13, (0, 1023)),
    ("ISR_ADC_REFRESH", 14, (0, 1023)),
    ("ISR_ADC_HIGH_SKIP", 15, (0, 1023)),
    ("ISR_USART0_RX", 20, _ONE),
    ("ISR_USART0_RX_START", 21, _ONE),
    ("ISR_USART0_RX_RESTART", 22, _ONE),
    ("ISR_USART0_RX_EOF", 23, _ONE),
    ("ISR_USART0_RX_GARBAGE", 24, _ONE),
    ("ISR_USART0_RX_OVERFLOW", 25, _ONE),
    ("ISR_USART0_RX_OVERLONG", 26, _ONE),
    ("ISR_USART0_UDRE", 30, _ONE),
    ("ISR_USART0_UDRE_NEXT", 31, _ONE),
    ("ISR_USART0_UDRE_STOP", 32, _ONE),
    ("ISR_USART1_RX", 40, _ONE),
    ("ISR_USART1_RX_GAP", 41, _ONE),
    ("ISR_USART1_RX_ERROR", 42, _ONE),
    ("ISR_USART1_RX_FRAME", 43, _ONE),
    ("ISR_USART1_RX_BAD", 44, _ONE),
    ("ISR_USART1_RX_FULL", 45, _ONE),
    ("ISR_TIMER1_CAPT_CHANNEL", 50, (2000, 3750, 5500)),
    ("ISR_TIMER1_CAPT_SYNC_IDLE", 52, _ONE),
    ("ISR_TIMER1_CAPT_ERROR", 53, _ONE),
    ("ISR_TIMER1_CAPT_IGNORED", 54, _ONE),
    ("ISR_TWI_START", 60, _ONE),
    ("ISR_TWI_REP_START", 61, _ONE),
    ("ISR_TWI_MT_SLA_ACK", 62, _ONE),
    ("ISR_TWI_MT_DATA_ACK", 63, _ONE),
    ("ISR_TWI_MT_DATA_ACK_READ", 64, _ONE),
    ("ISR_TWI_MT_SLA_NACK_NEXT", 65, _ONE),
    ("ISR_TWI_MT_SLA_NACK_STOP", 66, _ONE),
    ("ISR_TWI_MT_DATA_NACK_NEXT", 67, _ONE),
    ("ISR_TWI_MT_DATA_NACK_STOP", 68, _ONE),
    ("ISR_TWI_MR_SLA_NACK_NEXT", 69, _ONE),
    ("ISR_TWI_MR_SLA_NACK_STOP", 70, _ONE),
    ("ISR_TWI_MR_SLA_ACK", 71, _ONE),
    ("ISR_TWI_MR_DATA_ACK", 72, (0, 1, 2, 3)),
    ("ISR_TWI_MR_DATA_NACK_NEXT", 73, _ONE),
    ("ISR_TWI_MR_DATA_NACK_STOP", 74, _ONE),
    ("ISR_TWI_ARB_LOST", 75, _ONE),
    ("ISR_TWI_BUS_ERROR", 76, _ONE),
    ("ISR_TWI_MR_DATA_NACK_STOP_PARAMS", 77, _ONE),
    ("ISR_TWI_MR_DATA_NACK_STOP_PARAM_READ", 78, _ONE),
    ("ISR_TIMER3_128HZ", 80, (*range(0, 39062, 61), 39062)),
    ("ISR_TIMER3_OVERRUN", 81, (*range(0, 39062, 61), 39062)),
    ("ISR_TIMER3_INDICATORS", 82, (*range(0, 39062, 61), 39062)),
    ("ISR_TIMER3_INDICATORS_BEEP", 83, (*range(0, 39062, 61), 39062)),
    ("ISR_TIMER3_INDICATORS_OVERRUN", 84, (*range(0, 39062, 61), 39062)),
    ("ISR_TIMER3_INDICATORS_BEEP_OVERRUN", 85, (*range(0, 39062, 61), 39062)),
    ("STEP2_IDLE", 90, _ONE),
    ("STEP2_SBUS", 91, tuple(range(0, 2048, 7))),
    ("STEP2_SBUS_LOST", 92, _ONE),
    ("STEP2_PPM", 93, tuple(range(4, 17))),
    ("STEP3_SENSORS", 100, tuple(range(0, 12277, 97))),
    ("STEP7_TWI_START", 110, tuple(range(64))),
    ("STEP7_TWI_BUSY", 111, _ONE),
    ("LOAD_PERMILLE", 120, (*range(0, 39062, 61), 39062)),
    ("STEP_ACCOUNTING", 121, tuple(range(0, 19531, 37))),
    ("STEP3_CRITICAL", 130, _ONE),
    ("STEP1_IDLE", 150, (0, 1)),
    ("STEP8_IDLE", 160, (0, 1)),
    ("STEP4_MODES", 140, tuple(scene | t << 4 for scene in range(16) for t in (0, 1, 777, 4095))),
    ("LOAD_PERMILLE_CRITICAL", 131, _ONE),
)
"""Every measured path. TIMER3's argument is its handler-load input (``isr_cycles`` / 4,
0 .. a whole frame); the S.Bus argument seeds the 16 channel values; step 3's seeds the
ring sums; step 7's is the set of BL-Ctrls that answered."""

PPM_SYNC_FRAME_PATH = 51
"""TIMER1 capture at a sync gap that completes a frame: cost by the frame's channel count."""
PPM_MIN_CHANNELS = 4
PPM_MAX_CHANNELS = 16


def _requests(path: int, args: Sequence[int]) -> list[tuple[str, bytes]]:
    return [("H", struct.pack("<BH", path, a)) for a in args]


def _timed(harness: AvrHarness, name: str, path: int, args: Sequence[int]) -> list[int]:
    out = []
    for arg, raw in zip(args, harness.call_many(_requests(path, args)), strict=True):
        cycles, ok = struct.unpack("<IB", raw)
        if ok != 1:
            raise HarnessError(f"handler path {name} (arg {arg}) did not take its path")
        out.append(cycles)
    return out


def measure(harness: AvrHarness) -> dict[str, int | tuple[int, ...]]:
    """``COST_<path>`` for every path (its worst case over its arguments), CPU cycles."""
    (empty,) = _timed(harness, "EMPTY", 0, _ONE)
    out: dict[str, int | tuple[int, ...]] = {}
    for name, path, args in PATHS:
        out[f"COST_{name}"] = max(_timed(harness, name, path, args)) - empty
    # a skipped trigger slot: the extra cycles of one pass of the skip loop
    out["COST_ISR_ADC_SKIP"] = int(out.pop("COST_ISR_ADC_HIGH_SKIP")) - int(
        out["COST_ISR_ADC_HIGH"]
    )
    counts = range(PPM_MIN_CHANNELS, PPM_MAX_CHANNELS + 1)
    sync = _timed(harness, "ISR_TIMER1_CAPT_SYNC_FRAME", PPM_SYNC_FRAME_PATH, counts)
    out["COST_ISR_TIMER1_CAPT_SYNC_FRAME"] = tuple(c - empty for c in sync)
    out["HANDLER_CALL_RETURN_CYCLES"] = empty
    return out


DOCS: dict[str, str] = {
    "COST_ISR_TIMER2_TICK": "TIMER2_COMPA, a tick inside a millisecond.",
    "COST_ISR_TIMER2_MS": "TIMER2_COMPA, the tick that completes a millisecond.",
    "COST_ISR_ADC_HIGH": "ADC, a 12-sample ring, no wrap of its index.",
    "COST_ISR_ADC_HIGH_WRAP": "ADC, a 12-sample ring whose index wraps to 0.",
    "COST_ISR_ADC_LOW": "ADC, a 4-sample ring, no wrap of its index.",
    "COST_ISR_ADC_LOW_WRAP": "ADC, a 4-sample ring whose index wraps to 0.",
    "COST_ISR_ADC_REFRESH": "ADC, the 80th sample (ring wraps and the schedule restarts).",
    "COST_ISR_ADC_SKIP": (
        "ADC, extra per trigger slot skipped because TCNT1 had passed it (one skip-loop pass)."
    ),
    "COST_ISR_USART0_RX": "USART0_RX, a byte stored inside a frame.",
    "COST_ISR_USART0_RX_START": "USART0_RX, the '#' that opens a frame.",
    "COST_ISR_USART0_RX_RESTART": "USART0_RX, a '#' inside a frame (the partial one abandoned).",
    "COST_ISR_USART0_RX_EOF": "USART0_RX, the '\\\\r' that completes a frame.",
    "COST_ISR_USART0_RX_GARBAGE": "USART0_RX, a byte outside any frame (counted, dropped).",
    "COST_ISR_USART0_RX_OVERFLOW": "USART0_RX, a byte for a full ring (frame dropped).",
    "COST_ISR_USART0_RX_OVERLONG": "USART0_RX, a byte past RX_FRAME_MAX (frame cut).",
    "COST_ISR_USART0_UDRE": "USART0_UDRE, the next byte of the frame.",
    "COST_ISR_USART0_UDRE_NEXT": "USART0_UDRE, end of a frame, the next one starts.",
    "COST_ISR_USART0_UDRE_STOP": "USART0_UDRE, end of a frame, nothing more (UDRIE0 off).",
    "COST_ISR_USART1_RX": "USART1_RX, an S.Bus byte inside a frame.",
    "COST_ISR_USART1_RX_GAP": "USART1_RX, the first byte after a 2 ms gap.",
    "COST_ISR_USART1_RX_ERROR": "USART1_RX, a byte with a framing or parity error.",
    "COST_ISR_USART1_RX_FRAME": "USART1_RX, the 25th byte of a good frame (copied, flagged).",
    "COST_ISR_USART1_RX_BAD": "USART1_RX, the 25th byte of a bad frame (counted).",
    "COST_ISR_USART1_RX_FULL": "USART1_RX, a byte after the 25th (ignored).",
    "COST_ISR_TIMER1_CAPT_CHANNEL": "TIMER1_CAPT, a channel period stored (0.8..2.2 ms).",
    "COST_ISR_TIMER1_CAPT_SYNC_IDLE": "TIMER1_CAPT, a sync gap that completes no frame.",
    "COST_ISR_TIMER1_CAPT_ERROR": "TIMER1_CAPT, an out-of-range period (counted).",
    "COST_ISR_TIMER1_CAPT_IGNORED": "TIMER1_CAPT, a period while waiting for the sync gap.",
    "COST_ISR_TIMER1_CAPT_SYNC_FRAME": (
        "TIMER1_CAPT, a sync gap completing a frame, indexed by channel count - 4 (4..16)."
    ),
    "COST_ISR_TWI_START": "TWI 0x08 START: SLA+W out.",
    "COST_ISR_TWI_REP_START": "TWI 0x10 REPEATED START: SLA+R out.",
    "COST_ISR_TWI_MT_SLA_ACK": "TWI 0x18 SLA+W acknowledged: first data byte out.",
    "COST_ISR_TWI_MT_DATA_ACK": "TWI 0x28 data acknowledged: next data byte out.",
    "COST_ISR_TWI_MT_DATA_ACK_READ": "TWI 0x28 data acknowledged, all sent: REPEATED START.",
    "COST_ISR_TWI_MT_SLA_NACK_NEXT": "TWI 0x20 SLA+W not acknowledged: next motor.",
    "COST_ISR_TWI_MT_SLA_NACK_STOP": "TWI 0x20 SLA+W not acknowledged: STOP, round over.",
    "COST_ISR_TWI_MT_DATA_NACK_NEXT": "TWI 0x30 data not acknowledged: next motor.",
    "COST_ISR_TWI_MT_DATA_NACK_STOP": "TWI 0x30 data not acknowledged: STOP, round over.",
    "COST_ISR_TWI_MR_SLA_NACK_NEXT": "TWI 0x48 SLA+R not acknowledged: next motor.",
    "COST_ISR_TWI_MR_SLA_NACK_STOP": "TWI 0x48 SLA+R not acknowledged: STOP, round over.",
    "COST_ISR_TWI_MR_SLA_ACK": "TWI 0x40 SLA+R acknowledged: receive with ACK.",
    "COST_ISR_TWI_MR_DATA_ACK": (
        "TWI 0x50 data received (worst of ACK / NACK next, telemetry or parameter read)."
    ),
    "COST_ISR_TWI_MR_DATA_NACK_NEXT": "TWI 0x58 last telemetry byte: stored, next motor.",
    "COST_ISR_TWI_MR_DATA_NACK_STOP": "TWI 0x58 last telemetry byte: stored, STOP, round over.",
    "COST_ISR_TWI_ARB_LOST": "TWI 0x38 arbitration lost: restart the motor.",
    "COST_ISR_TWI_BUS_ERROR": "TWI 0x00 bus error or unexpected status: STOP.",
    "COST_ISR_TWI_MR_DATA_NACK_STOP_PARAMS": "TWI 0x58 ending a parameter write round.",
    "COST_ISR_TWI_MR_DATA_NACK_STOP_PARAM_READ": (
        "TWI 0x58 ending a parameter read round (the four parameters and the checksum)."
    ),
    "COST_ISR_TIMER3_128HZ": "TIMER3_COMPA, no overrun.",
    "COST_ISR_TIMER3_OVERRUN": "TIMER3_COMPA while the main loop is still busy (overrun).",
    "COST_ISR_TIMER3_INDICATORS": "TIMER3_COMPA with the 8 Hz indicator update.",
    "COST_ISR_TIMER3_INDICATORS_BEEP": "TIMER3_COMPA with the indicator update of a queued beep.",
    "COST_ISR_TIMER3_INDICATORS_OVERRUN": "TIMER3_COMPA, indicators, overrun.",
    "COST_ISR_TIMER3_INDICATORS_BEEP_OVERRUN": "TIMER3_COMPA, indicators with a beep, overrun.",
    "COST_STEP2_IDLE": "Main-loop step 2 with no S.Bus frame flagged.",
    "COST_STEP2_SBUS": "Step 2 decoding and scaling one S.Bus frame (worst over channel data).",
    "COST_STEP2_SBUS_LOST": "Step 2 with a flagged frame the receiver marked lost.",
    "COST_STEP2_PPM": "Step 2 taking and scaling a new PPM frame (worst over 4..16 channels).",
    "COST_STEP3_SENSORS": "Step 3: ring sums copied with interrupts off, neutrals, battery mV.",
    "COST_STEP7_TWI_START": "Step 7: missing BL-Ctrls, six setpoints, TWCR START.",
    "COST_STEP7_TWI_BUSY": "Step 7 while the previous round still runs (skipped).",
    "COST_LOAD_PERMILLE": "Start of the loop: last frame's handler load in permille (division).",
    "COST_STEP_ACCOUNTING": "End of the loop: loop time in us, its maximum, loop count.",
    "COST_STEP4_MODES": (
        "Step 4: R/C check, sticks, mode machine, in-air, failsafe, battery warning, hold switch, "
        "indicator patterns, battery limit, vision take-off / touchdown / fallback (worst of 16 "
        "situations)."
    ),
    "COST_STEP1_IDLE": (
        "Step 1 with no frame: subscription lapse and motor-test checks (worst: both lapse)."
    ),
    "COST_STEP8_IDLE": (
        "Step 8 sending nothing: DebugOut cadence, slot and queue checks (worst of two)."
    ),
    "COST_STEP3_CRITICAL": (
        "Step 3's critical section (cli .. sei: the 8 ring sums), timed as its own function."
    ),
    "COST_LOAD_PERMILLE_CRITICAL": "The loop start's critical section (cli .. sei: a uint32_t).",
    "HANDLER_CALL_RETURN_CYCLES": "icall + reti of the empty handler, removed from each figure.",
}

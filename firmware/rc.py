"""R/C unit: PPM capture on TIMER1 and the serial (S.Bus) receiver on USART1.

Information: the FlightCtrl reads either kind of receiver (settings field
``rc_receiver``: 0 PPM, 1 S.Bus); both are always listened to, only the
selected one feeds the pilot commands.

PPM: the receiver's sum signal drives ICP1. TIMER1 runs free (normal mode)
with prescaler 8, 2.5 MHz, so one tick is 0.4 us and the 16-bit counter wraps
after 26.2 ms, longer than a PPM frame. The capture handler takes the time
between rising edges: a gap longer than 3 ms is the frame sync; a width of
0.8..2.2 ms is the next channel, converted by a simple offset (1.5 ms ->
0) and scale (+-0.5 ms -> +-1000). Any other width is counted as an error
and the rest of that frame is ignored until the next sync.

S.Bus: 100,000 baud, 8 data bits, even parity, 2 stop bits (the board
inverts the signal, so USART1 sees it upright). A frame is 25 bytes: 0x0F,
22 bytes carrying 16 channels of 11 bits LSB first, a flag byte (bit 2 frame
lost, bit 3 failsafe) and 0x00. The handler stores bytes; a silence of 2 ms or
more between bytes starts a new frame; the 25th byte flags the frame for the
main program, which decodes it (main-loop step 2). Bytes with a framing or
parity error void the frame they belong to. Channel counts are 0.625 us each
(992 = 1.5 ms); 1.0..2.0 ms (192..1792) is scaled to -1000..1000, the same
stick range as PPM. A frame the receiver marks "frame lost" (or "failsafe")
carries stale values: it is counted but does not refresh the R/C signal, so a
lost link is detected after the settings' ``failsafe_timeout_ms``.

Units of the outputs (the control law's inputs): ``sticks`` -1000..1000 for
roll, pitch and yaw, ``throttle`` 0..1000, switches as -1000..1000.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Final

from firmware import costs
from firmware.cint import clamp, div, wrapu8, wrapu16
from firmware.iom1284p import (
    CS11,
    FE1,
    ICES1,
    ICIE1,
    ICNC1,
    RXCIE1,
    RXEN1,
    U2X1,
    UCSZ10,
    UCSZ11,
    UPE1,
    UPM11,
    USBS1,
    bv,
)

if TYPE_CHECKING:
    from emulator.chip.mcu import Mcu  # typing only: the chip (docs/architecture.md)
    from firmware.timing import Timing

N_CHANNELS: Final = 16
STICK_MAX: Final = 1000
"""Full stick deflection in stick units (the law's R/C input scale)."""

# PPM (TIMER1 ticks of 0.4 us)
PPM_TICKS_PER_MS: Final = 2500
PPM_SYNC_MIN_TICKS: Final = 3 * PPM_TICKS_PER_MS
PPM_WIDTH_MIN_TICKS: Final = 2000
"""0.8 ms: shortest accepted channel period."""
PPM_WIDTH_MAX_TICKS: Final = 5500
"""2.2 ms: longest accepted channel period."""
PPM_CENTRE_TICKS: Final = 3750
"""1.5 ms: stick centre."""
PPM_HALF_RANGE_TICKS: Final = 1250
"""0.5 ms: full deflection either way."""
PPM_MIN_CHANNELS: Final = 4
"""A PPM frame with fewer channels than this is not used."""

# S.Bus (USART1)
SBUS_UBRR: Final = 24
"""UBRR1 with U2X1: 20 MHz / (8 * (24 + 1)) = 100,000 baud exactly."""
SBUS_FRAME_BYTES: Final = 25
SBUS_START: Final = 0x0F
SBUS_END: Final = 0x00
SBUS_GAP_MS: Final = 2
SBUS_FLAG_FRAME_LOST: Final = 0x04
SBUS_FLAG_FAILSAFE: Final = 0x08
SBUS_CENTRE: Final = 992
SBUS_HALF_RANGE: Final = 800
"""Counts of full deflection: 0.5 ms at 0.625 us per count."""

RECEIVER_PPM: Final = 0
RECEIVER_SBUS: Final = 1
_FE1_UPE1_MASK: Final[int] = bv(FE1) | bv(UPE1)
_COST_CAPT_CHANNEL: Final[int] = costs.COST_ISR_TIMER1_CAPT_CHANNEL
_COST_CAPT_SYNC_IDLE: Final[int] = costs.COST_ISR_TIMER1_CAPT_SYNC_IDLE
_COST_CAPT_ERROR: Final[int] = costs.COST_ISR_TIMER1_CAPT_ERROR
_COST_CAPT_IGNORED: Final[int] = costs.COST_ISR_TIMER1_CAPT_IGNORED
_COST_CAPT_SYNC_FRAME: Final[tuple[int, ...]] = costs.COST_ISR_TIMER1_CAPT_SYNC_FRAME
"""Indexed by the completed frame's channel count minus ``PPM_MIN_CHANNELS``."""
_COST_USART1_RX: Final[int] = costs.COST_ISR_USART1_RX
_COST_USART1_RX_GAP: Final[int] = costs.COST_ISR_USART1_RX_GAP
_COST_USART1_RX_ERROR: Final[int] = costs.COST_ISR_USART1_RX_ERROR
_COST_USART1_RX_FRAME: Final[int] = costs.COST_ISR_USART1_RX_FRAME
_COST_USART1_RX_BAD: Final[int] = costs.COST_ISR_USART1_RX_BAD
_COST_USART1_RX_FULL: Final[int] = costs.COST_ISR_USART1_RX_FULL
"""Module constants are ``Final`` (C statics when compiled by mypyc), the handlers' costs too."""


def sbus_unpack_channels(frame: bytes | list[int]) -> list[int]:
    """The 16 11-bit channel values (0..2047) of a 25-byte S.Bus frame, LSB first."""
    out = []
    bits = 0
    nbits = 0
    i = 1
    for _ in range(N_CHANNELS):
        while nbits < 11:
            bits |= frame[i] << nbits
            nbits += 8
            i += 1
        out.append(bits & 0x7FF)
        bits >>= 11
        nbits -= 11
    return out


def sbus_to_stick(value: int) -> int:
    """S.Bus channel value (0..2047) -> stick units, saturated to -1000..1000."""
    return clamp(div((value - SBUS_CENTRE) * STICK_MAX, SBUS_HALF_RANGE), -STICK_MAX, STICK_MAX)


def ppm_to_stick(width_ticks: int) -> int:
    """PPM channel period (TIMER1 ticks) -> stick units, saturated to -1000..1000."""
    return clamp(
        div((width_ticks - PPM_CENTRE_TICKS) * STICK_MAX, PPM_HALF_RANGE_TICKS),
        -STICK_MAX,
        STICK_MAX,
    )


class Rc:
    """Both receivers' state: PPM capture, S.Bus buffer, the decoded channels."""

    def __init__(self, mcu: Any, timing: Timing) -> None:
        self.mcu = mcu
        self.timing = timing
        # PPM (written by the capture handler)
        self.ppm_last_edge: int = 0
        self.ppm_index: int = 0xFF
        """Channel the next period belongs to; 0xFF = waiting for the sync gap."""
        self.ppm_work: list[int] = [0] * N_CHANNELS
        self.ppm_channels: list[int] = [0] * N_CHANNELS
        """Last complete PPM frame: channel periods, TIMER1 ticks (step 2 scales them; the
        handler does no division, which would hold off the ADC handler: docs/firmware.md)."""
        self.ppm_count: int = 0
        """Channels of the last complete frame."""
        self.ppm_frames: int = 0
        """Complete PPM frames, uint8_t, wraps."""
        self.ppm_errors: int = 0
        """Out-of-range PPM periods, uint16_t."""
        # S.Bus (written by the USART1 handler)
        self.sbus_buf: list[int] = [0] * SBUS_FRAME_BYTES
        self.sbus_ready: list[int] = [0] * SBUS_FRAME_BYTES
        self.sbus_pos: int = 0
        self.sbus_bad: bool = False
        self.sbus_last_byte_ms: int = 0
        self.sbus_flagged: bool = False
        self.sbus_errors: int = 0
        """Frames dropped (bad start/end byte, framing or parity error), uint16_t."""
        self.sbus_frames: int = 0
        """Good S.Bus frames decoded, uint16_t."""
        self.sbus_lost_frames: int = 0
        """Frames the receiver itself marked 'frame lost', uint16_t."""
        self.sbus_channels: list[int] = [0] * N_CHANNELS
        self.sbus_failsafe: bool = False
        # main-program view
        self.channels: list[int] = [0] * N_CHANNELS
        """Channels of the selected receiver, stick units -1000..1000."""
        self.last_frame_ms: int = 0
        self.have_frame: bool = False
        self._ppm_seen: int = 0

    def init(self) -> None:
        """Initialisation step 5: PPM capture on TIMER1 and USART1 at S.Bus settings."""
        m = self.mcu
        m.set_vector("TIMER1_CAPT", self.isr_ppm_capture)
        m.set_vector("USART1_RX", self.isr_serial_rx)
        m.TCCR1A = 0
        m.TCCR1B = bv(ICNC1) | bv(ICES1) | bv(CS11)
        m.TIMSK1 = bv(ICIE1)
        m.UBRR1 = SBUS_UBRR
        m.UCSR1A = bv(U2X1)
        m.UCSR1C = bv(UPM11) | bv(USBS1) | bv(UCSZ11) | bv(UCSZ10)
        m.UCSR1B = bv(RXCIE1) | bv(RXEN1)

    # --- handlers ---------------------------------------------------------------
    def isr_ppm_capture(self) -> int:
        """TIMER1_CAPT: period since the previous rising edge -> next channel."""
        edge: int = self.mcu.ICR1  # typed: native arithmetic below when compiled
        width = wrapu16(edge - self.ppm_last_edge)
        self.ppm_last_edge = edge
        cost = _COST_CAPT_IGNORED
        if width >= PPM_SYNC_MIN_TICKS:
            cost = _COST_CAPT_SYNC_IDLE
            if self.ppm_index != 0xFF and self.ppm_index >= PPM_MIN_CHANNELS:
                self.ppm_channels[: self.ppm_index] = self.ppm_work[: self.ppm_index]
                self.ppm_count = self.ppm_index
                self.ppm_frames = wrapu8(self.ppm_frames + 1)
                cost = _COST_CAPT_SYNC_FRAME[self.ppm_index - PPM_MIN_CHANNELS]
            self.ppm_index = 0
        elif self.ppm_index != 0xFF:
            if PPM_WIDTH_MIN_TICKS <= width <= PPM_WIDTH_MAX_TICKS and self.ppm_index < N_CHANNELS:
                self.ppm_work[self.ppm_index] = width
                self.ppm_index += 1
                cost = _COST_CAPT_CHANNEL
            else:
                self.ppm_errors = wrapu16(self.ppm_errors + 1)
                self.ppm_index = 0xFF
                cost = _COST_CAPT_ERROR
        self.timing.isr_cycles += cost
        return cost

    def isr_serial_rx(self) -> int:
        """USART1_RX: store an S.Bus byte; flag the frame at its 25th byte."""
        m: Mcu = self.mcu  # typed: the register accesses are native calls when compiled
        status: int = m.UCSR1A  # typed: native arithmetic below when compiled
        byte: int = m.UDR1
        now = self.timing.ms
        cost = _COST_USART1_RX
        gap = self.timing.stopwatch_ms(self.sbus_last_byte_ms) >= SBUS_GAP_MS
        if gap:
            self.sbus_pos = 0
            self.sbus_bad = False
            cost = _COST_USART1_RX_GAP
        self.sbus_last_byte_ms = now
        if status & _FE1_UPE1_MASK:
            self.sbus_bad = True
            if not gap:
                cost = _COST_USART1_RX_ERROR
        pos = self.sbus_pos
        if pos >= SBUS_FRAME_BYTES:
            cost = _COST_USART1_RX_FULL
        else:
            self.sbus_buf[pos] = byte
            pos += 1
            self.sbus_pos = pos
            if pos == SBUS_FRAME_BYTES:
                if (
                    not self.sbus_bad
                    and self.sbus_buf[0] == SBUS_START
                    and self.sbus_buf[SBUS_FRAME_BYTES - 1] == SBUS_END
                ):
                    # swap the buffers instead of copying 25 bytes in the handler
                    self.sbus_ready, self.sbus_buf = self.sbus_buf, self.sbus_ready
                    self.sbus_flagged = True
                    cost = _COST_USART1_RX_FRAME
                else:
                    self.sbus_errors = wrapu16(self.sbus_errors + 1)
                    cost = _COST_USART1_RX_BAD
        self.timing.isr_cycles += cost
        return cost

    # --- main-loop step 2 --------------------------------------------------------
    def process(self, receiver: int) -> int:
        """Main-loop step 2: decode a flagged S.Bus frame; take the selected receiver's channels.

        Returns the step's cycle cost.
        """
        cost = costs.COST_STEP2_IDLE
        if self.sbus_flagged:
            self.sbus_flagged = False
            frame = self.sbus_ready
            flags = frame[SBUS_FRAME_BYTES - 2]
            self.sbus_failsafe = (flags & SBUS_FLAG_FAILSAFE) != 0
            lost = (flags & SBUS_FLAG_FRAME_LOST) != 0
            if lost:
                self.sbus_lost_frames = wrapu16(self.sbus_lost_frames + 1)
            cost = costs.COST_STEP2_SBUS_LOST
            if not self.sbus_failsafe and not lost:
                self.sbus_channels = [sbus_to_stick(v) for v in sbus_unpack_channels(frame)]
                self.sbus_frames = wrapu16(self.sbus_frames + 1)
                if receiver == RECEIVER_SBUS:
                    self.channels = list(self.sbus_channels)
                    self.last_frame_ms = self.timing.ms
                    self.have_frame = True
                cost = costs.COST_STEP2_SBUS
        if receiver == RECEIVER_PPM and self.ppm_frames != self._ppm_seen:
            cost += costs.COST_STEP2_PPM - costs.COST_STEP2_IDLE
            self.mcu.cli()
            self._ppm_seen = self.ppm_frames
            n = self.ppm_count
            widths = self.ppm_channels[:n]
            self.mcu.sei()
            self.channels = [ppm_to_stick(w) for w in widths] + [0] * (N_CHANNELS - n)
            self.last_frame_ms = self.timing.ms
            self.have_frame = True
        return cost

    def signal_ok(self, timeout_ms: int) -> bool:
        """A frame of the selected receiver arrived within ``timeout_ms`` milliseconds."""
        return self.have_frame and self.timing.stopwatch_ms(self.last_frame_ms) < timeout_ms

    def stick(self, channel: int) -> int:
        """Channel ``channel`` in stick units -1000..1000."""
        return self.channels[channel] if 0 <= channel < N_CHANNELS else 0

    def throttle(self, channel: int) -> int:
        """Channel ``channel`` as throttle, 0..1000 (stick -1000 -> 0, +1000 -> 1000)."""
        return (self.stick(channel) + STICK_MAX) >> 1

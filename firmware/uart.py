"""USART0 unit: the MikroKopter serial link's byte level (receive ring, transmit frames).

Information: USART0 runs at 57,600 baud nominal: ``UBRR0 = 42`` with ``U2X0``
gives 20 MHz / (8 * 43) = 58,140 baud (+0.9 %), 8N1, so a byte takes
10 / 58,140 s = 172 us.

Receive (thesis interrupt 3): the handler is the link's only framing pass.
It copies each byte of a frame (``'#'`` .. ``'\\r'``) into a 256-byte ring
and flags the frame complete when it sees ``'\\r'``. It keeps only whole
frames: a byte outside a frame (before any ``'#'``) is garbage and counted;
a ``'#'`` inside a frame abandons the partial one (counted ``truncated``) by
moving the write index back to its start; a frame longer than
``RX_FRAME_MAX`` bytes, the firmware's frame buffer, is cut the same way
(counted ``overlong``) and the rest of it skipped up to the next ``'#'``; a
frame that does not fit in the ring is dropped (``overflow``). At the
``'\\r'`` the handler writes the frame's length (bytes on the wire, ``'#'``
and ``'\\r'`` included, at most ``RX_FRAME_MAX``) over the ``'#'`` that
opened it: the slot of the start byte, which every frame has, becomes a
length prefix, so the ring's capacity is the same. The main program (step 1)
takes complete frames out of the ring by that length, never scanning for a
delimiter again, so the handler never waits for it and the main loop never
sees a partial frame. ``firmware.mk_serial`` decodes the frame it is given
(checksum, address, command, payload) without looking for frame boundaries.

Transmit (thesis interrupt 4): main-loop step 8 encodes a whole frame into
the *next* slot; the data-register-empty handler (``USART0_UDRE``) loads one
byte per interrupt and, at the end of a frame, switches to the next slot if
one is ready, so back-to-back frames leave at the line rate. When nothing is
left it disables its own interrupt.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Final

from firmware import costs
from firmware.cint import wrapu16
from firmware.iom1284p import RXCIE0, RXEN0, TXEN0, U2X0, UCSZ00, UCSZ01, UDRIE0, bv

if TYPE_CHECKING:
    from emulator.chip.mcu import Mcu  # typing only: the chip (docs/architecture.md)
    from firmware.timing import Timing

UBRR0_VALUE: Final = 42
"""With U2X0: 20 MHz / (8 * (42 + 1)) = 58,140 baud."""
RX_RING_SIZE: Final = 256
RX_FRAME_MAX: Final = 96
"""Longest frame accepted, bytes on the wire: the largest request (the 63-byte settings
block 's', version 3, 90 bytes on the wire) with room to spare. (80 before version 3,
whose 27 gain bytes made the block 27 bytes longer.)"""
START: Final = 0x23
END: Final = 0x0D
_UDRIE0_MASK: Final[int] = bv(UDRIE0)
_COST_RX: Final[int] = costs.COST_ISR_USART0_RX
_COST_RX_START: Final[int] = costs.COST_ISR_USART0_RX_START
_COST_RX_RESTART: Final[int] = costs.COST_ISR_USART0_RX_RESTART
_COST_RX_EOF: Final[int] = costs.COST_ISR_USART0_RX_EOF
_COST_RX_GARBAGE: Final[int] = costs.COST_ISR_USART0_RX_GARBAGE
_COST_RX_OVERFLOW: Final[int] = costs.COST_ISR_USART0_RX_OVERFLOW
_COST_RX_OVERLONG: Final[int] = costs.COST_ISR_USART0_RX_OVERLONG
_COST_UDRE: Final[int] = costs.COST_ISR_USART0_UDRE
_COST_UDRE_NEXT: Final[int] = costs.COST_ISR_USART0_UDRE_NEXT
_COST_UDRE_STOP: Final[int] = costs.COST_ISR_USART0_UDRE_STOP
"""The handlers' costs as ``Final`` module constants (C statics when compiled by mypyc)."""


class Uart:
    """USART0: receive ring of whole frames and the two transmit slots."""

    def __init__(self, mcu: Any, timing: Timing) -> None:
        self.mcu = mcu
        self.timing = timing
        self.ring: list[int] = [0] * RX_RING_SIZE
        self.head: int = 0
        """Next write position (handler)."""
        self.frame_start: int = 0
        self.committed: int = 0
        """End of the last complete frame (handler writes, main reads)."""
        self.tail: int = 0
        """Next read position (main program)."""
        self.in_frame: bool = False
        self.frame_len: int = 0
        self.frames_flagged: int = 0
        """Frames completed by the handler, uint16_t."""
        self.garbage: int = 0
        self.truncated: int = 0
        self.overlong: int = 0
        self.overflow: int = 0
        """Receive error counters, uint16_t each."""
        # transmit
        self.tx_frame: bytes = b""
        self.tx_pos: int = 0
        self.tx_next: bytes = b""
        self.tx_active: bool = False
        self.tx_frames: int = 0
        """Frames completely handed to the shift register, uint16_t."""

    def init(self) -> None:
        """Initialisation step 3: baud rate, 8N1, receiver and transmitter on."""
        m = self.mcu
        m.set_vector("USART0_RX", self.isr_rx)
        m.set_vector("USART0_UDRE", self.isr_udre)
        m.UBRR0 = UBRR0_VALUE
        m.UCSR0A = bv(U2X0)
        m.UCSR0C = bv(UCSZ01) | bv(UCSZ00)
        m.UCSR0B = bv(RXCIE0) | bv(RXEN0) | bv(TXEN0)

    # --- receive -----------------------------------------------------------------
    def isr_rx(self) -> int:
        """USART0_RX: store the byte; flag a frame on '\\r'."""
        m: Mcu = self.mcu  # typed: the register read is a native call when compiled
        b: int = m.UDR0  # typed: native comparisons below when compiled
        cost = _COST_RX
        if b == START:
            cost = _COST_RX_START
            if self.in_frame:
                self.truncated = wrapu16(self.truncated + 1)
                self.head = self.frame_start
                cost = _COST_RX_RESTART
            self.in_frame = True
            self.frame_start = self.head
            self.frame_len = 0
        elif not self.in_frame:
            self.garbage = wrapu16(self.garbage + 1)
            self.timing.isr_cycles += _COST_RX_GARBAGE
            return _COST_RX_GARBAGE
        nxt = (self.head + 1) & (RX_RING_SIZE - 1)
        if nxt == self.tail:
            self.overflow = wrapu16(self.overflow + 1)
            self.head = self.frame_start
            self.in_frame = False
            cost = _COST_RX_OVERFLOW
        elif self.frame_len >= RX_FRAME_MAX:
            self.overlong = wrapu16(self.overlong + 1)
            self.head = self.frame_start
            self.in_frame = False
            cost = _COST_RX_OVERLONG
        else:
            self.ring[self.head] = b
            self.head = nxt
            self.frame_len += 1
            if b == END:
                self.in_frame = False
                self.ring[self.frame_start] = self.frame_len  # the '#' slot: length prefix
                self.committed = nxt
                self.frames_flagged = wrapu16(self.frames_flagged + 1)
                cost = _COST_RX_EOF
        self.timing.isr_cycles += cost
        return cost

    def take_frame(self) -> bytes | None:
        """Main program: the oldest complete frame ('#' .. '\\r'), or None.

        The frame is copied out by the length the handler stored in its first
        slot (no second search for ``'\\r'``); the copy starts with ``'#'`` again.
        """
        t = self.tail
        if t == self.committed:
            return None
        ring = self.ring
        n: int = ring[t]
        out = bytearray(n)
        out[0] = START
        for i in range(1, n):
            out[i] = ring[(t + i) & (RX_RING_SIZE - 1)]
        self.tail = (t + n) & (RX_RING_SIZE - 1)
        return bytes(out)

    # --- transmit ----------------------------------------------------------------
    def can_queue(self) -> bool:
        """The next-frame slot is free (step 8 may encode a frame)."""
        return not self.tx_next

    def queue_frame(self, frame: bytes) -> None:
        """Step 8: hand a complete encoded frame to the transmitter."""
        m = self.mcu
        m.cli()
        if not self.tx_active:
            self.tx_frame = frame
            self.tx_pos = 1
            self.tx_active = True
            m.UDR0 = frame[0]
            m.UCSR0B = m.UCSR0B | bv(UDRIE0)
        else:
            self.tx_next = frame
        m.sei()

    def isr_udre(self) -> int:
        """USART0_UDRE: next byte; at the end of a frame the next prepared frame, or stop."""
        m: Mcu = self.mcu  # typed: the register accesses are native calls when compiled
        if self.tx_pos < len(self.tx_frame):
            m.UDR0 = self.tx_frame[self.tx_pos]
            self.tx_pos += 1
            self.timing.isr_cycles += _COST_UDRE
            return _COST_UDRE
        self.tx_frames = wrapu16(self.tx_frames + 1)
        if self.tx_next:
            self.tx_frame = self.tx_next
            self.tx_next = b""
            m.UDR0 = self.tx_frame[0]
            self.tx_pos = 1
            self.timing.isr_cycles += _COST_UDRE_NEXT
            return _COST_UDRE_NEXT
        self.tx_frame = b""
        self.tx_pos = 0
        self.tx_active = False
        m.UCSR0B = m.UCSR0B & ~_UDRIE0_MASK & 0xFF
        self.timing.isr_cycles += _COST_UDRE_STOP
        return _COST_UDRE_STOP

    def rx_errors(self) -> int:
        """All receive-side drops of the byte level, uint16_t."""
        return wrapu16(self.garbage + self.truncated + self.overlong + self.overflow)

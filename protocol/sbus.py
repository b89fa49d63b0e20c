"""Futaba S.Bus frames: the byte format the FlightCtrl's USART1 receives.

Information
-----------
An S.Bus receiver sends a 25-byte frame every 14 ms (7 ms in its fast mode) at
100,000 baud, 8 data bits, even parity, 2 stop bits, on an inverted line (the
FlightCtrl board inverts it back before RXD1):

====== =========================================================================
byte   content
====== =========================================================================
0      header 0x0F
1..22  16 channels of 11 bits each, packed LSB first (channel 0 in bits 0..10)
23     flags: bit 0 digital channel 17, bit 1 digital channel 18, bit 2 frame
       lost (the receiver missed the radio's last packet), bit 3 failsafe (the
       receiver has lost the radio for its failsafe time)
24     footer 0x00
====== =========================================================================

Channel counts are 0.625 us of pulse width each, offset 880 us: 192 = 1000 us,
992 = 1500 us (centre), 1792 = 2000 us; the FlightCtrl scales 192..1792 to stick
units -1000..1000 (``firmware/rc.py``).

This module is the shared codec of both sides that may not import each other:
``fcgs rc`` (``ground_station``) encodes the frames it sends and the emulator's
R/C port (``emulator/host/rc_port.py``) decodes them. The board's receiver model
(``emulator/devices/rc.py``) keeps its own encoder, since the device room imports
only the chip; ``tests/test_rc_port.py`` proves the two write the same bytes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Final, NamedTuple

FRAME_BYTES: Final = 25
CHANNELS: Final = 16
HEADER: Final = 0x0F
FOOTER: Final = 0x00
BAUD: Final = 100_000
FRAME_PERIOD_S: Final = 0.014
"""The receiver's frame period in normal mode, s."""
FLAG_CH17: Final = 0x01
FLAG_CH18: Final = 0x02
FLAG_FRAME_LOST: Final = 0x04
FLAG_FAILSAFE: Final = 0x08
COUNT_MAX: Final = 2047
COUNT_MIN_STICK: Final = 192
"""1000 us: full negative deflection (throttle closed, switch off)."""
COUNT_CENTRE: Final = 992
"""1500 us: stick centred."""
COUNT_MAX_STICK: Final = 1792
"""2000 us: full positive deflection (throttle full, switch on)."""
US_OFFSET: Final = 880
"""Pulse width of count 0, us; each count adds 0.625 us (5/8)."""


class SbusFrame(NamedTuple):
    """A decoded frame: 16 channel counts (0..2047) and the flags byte."""

    channels: tuple[int, ...]
    flags: int

    @property
    def lost(self) -> bool:
        """The receiver flags the frame lost or failsafe: its channels are stale."""
        return bool(self.flags & (FLAG_FRAME_LOST | FLAG_FAILSAFE))


def encode(channels: Sequence[int], flags: int = 0) -> bytes:
    """One 25-byte frame from 16 channel counts (0..2047) and the flags byte.

    ValueError if there are not 16 channels or a count is outside 0..2047.
    """
    if len(channels) != CHANNELS:
        raise ValueError(f"S.Bus carries {CHANNELS} channels, not {len(channels)}")
    acc = 0
    for k, c in enumerate(channels):
        if not 0 <= c <= COUNT_MAX:
            raise ValueError(f"S.Bus channel {k} count {c} outside 0..{COUNT_MAX}")
        acc |= c << (11 * k)
    return bytes([HEADER]) + acc.to_bytes(22, "little") + bytes([flags & 0xFF, FOOTER])


def decode(frame: bytes) -> SbusFrame:
    """Inverse of :func:`encode`; ValueError if ``frame`` is not a 25-byte S.Bus frame."""
    if len(frame) != FRAME_BYTES or frame[0] != HEADER or frame[-1] != FOOTER:
        raise ValueError("not an S.Bus frame (25 bytes, 0x0F ... 0x00)")
    acc = int.from_bytes(frame[1:23], "little")
    return SbusFrame(tuple((acc >> (11 * k)) & COUNT_MAX for k in range(CHANNELS)), frame[23])


def count_to_us(count: int) -> float:
    """Pulse width in microseconds of a channel count (880 + 0.625 x count)."""
    return US_OFFSET + count * 5 / 8


def us_to_count(us: float) -> int:
    """Channel count of a pulse width in microseconds, rounded, clipped to 0..2047."""
    c = round((us - US_OFFSET) * 8 / 5)
    return 0 if c < 0 else COUNT_MAX if c > COUNT_MAX else c


def stick_to_count(permille: int) -> int:
    """Stick units -1000..1000 (the firmware's scale) to a count, 192..1792 exactly:
    0.8 counts per unit (rounded)."""
    if not -1000 <= permille <= 1000:
        raise ValueError(f"stick {permille} outside -1000..1000")
    return COUNT_CENTRE + round(permille * 4 / 5)


class FrameSync:
    """Finds S.Bus frames in a byte stream: a 0x0F header, 23 bytes, a 0x00 footer.

    A candidate whose footer is wrong is dropped one byte at a time (the next 0x0F
    may be the real header), counted in ``resyncs``; bytes before a header are
    counted in ``garbage``.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.frames = 0
        self.garbage = 0
        self.resyncs = 0

    def feed(self, data: bytes) -> list[SbusFrame]:
        """The complete frames found in what has arrived so far."""
        buf = self._buf
        buf += data
        out: list[SbusFrame] = []
        while True:
            start = buf.find(HEADER)
            if start < 0:
                self.garbage += len(buf)
                buf.clear()
                break
            if start:
                self.garbage += start
                del buf[:start]
            if len(buf) < FRAME_BYTES:
                break
            if buf[FRAME_BYTES - 1] != FOOTER:
                self.resyncs += 1
                del buf[:1]
                continue
            out.append(decode(bytes(buf[:FRAME_BYTES])))
            del buf[:FRAME_BYTES]
            self.frames += 1
        return out

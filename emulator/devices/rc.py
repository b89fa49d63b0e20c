"""R/C receivers and the stick input that drives them.

Information
-----------
A *stick source* gives, for any emulated cycle, the channel values in microseconds of
pulse width (1000..2000 us nominal, 1500 centre) and whether the radio link is lost.
``ScriptedSticks`` is a timeline of keyframes (held or ramped) plus "signal lost"
intervals; an interactive source can implement the same two methods later.

``SbusReceiver`` (Futaba S.Bus): every 14 ms a 25-byte frame at 100,000 baud 8E2:
0x0F, 16 channels x 11 bits packed LSB first (22 bytes), a flags byte (bit 0/1 digital
channels 17/18, bit 2 frame lost, bit 3 failsafe) and 0x00. Channel counts map to
microseconds as ``us = 880 + 0.625 * count`` (1000 us = 192, 1500 us = 992, 2000 us =
1792). The wire is inverted (idle low); the receiver emits wire levels and the board's
inverter restores UART polarity. While the link is lost frames keep coming with the
frame-lost flag and the last good channel values; once the loss has lasted
``failsafe_after_s`` (a model choice, default 1.0 s) the failsafe flag is set too.

``PpmReceiver``: a PPM sum signal on one pin: 8 channels, each the time between two
successive falling edges (a fixed 400 us low pulse, then high for the rest of the
channel's width), then a sync gap to complete the 22.5 ms frame. Without link the line
stays idle (high).
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Final, Protocol

from emulator.chip import iom1284p as io
from emulator.chip.usart import frame_bits

if TYPE_CHECKING:
    from emulator.chip.mcu import Mcu

RC_US_MIN: Final = 800
RC_US_MAX: Final = 2200
"""Accepted stick values in microseconds (outside: ValueError)."""
RC_US_CENTER: Final = 1500
SBUS_CHANNELS: Final = 16
SBUS_FRAME_PERIOD_S: Final = 0.014
SBUS_FRAME_BYTES: Final = 25
SBUS_BAUD: Final = 100_000
SBUS_HEADER: Final = 0x0F
SBUS_FOOTER: Final = 0x00
SBUS_FLAG_FRAME_LOST: Final = 0x04
SBUS_FLAG_FAILSAFE: Final = 0x08
SBUS_US_OFFSET: Final = 880.0
SBUS_US_PER_COUNT: Final = 0.625
PPM_CHANNELS: Final = 8
PPM_FRAME_S: Final = 0.0225
PPM_PULSE_S: Final = 0.0004


class StickSource(Protocol):
    """Stick input for R/C receivers."""

    def channels_us(self, cycle: int) -> Sequence[int]:
        """Channel pulse widths in microseconds at ``cycle`` (at least 16 values)."""
        ...

    def signal_lost(self, cycle: int) -> bool:
        """True while the radio link is lost at ``cycle``."""
        ...


class ScriptedSticks:
    """A scripted stick timeline.

    ``keyframes``: ``[(t_seconds, {channel: us, ...}), ...]`` in increasing time; a
    keyframe changes only the channels it names. ``ramp``: if True, values move linearly
    from one keyframe to the next, else they step at each keyframe. ``lost``:
    ``[(t_start_s, t_end_s), ...]`` intervals without radio link. Channels not set sit
    at 1500 us, except those in ``initial``.
    """

    def __init__(
        self,
        keyframes: Sequence[tuple[float, dict[int, int]]] = (),
        lost: Sequence[tuple[float, float]] = (),
        ramp: bool = False,
        initial: dict[int, int] | None = None,
        n_channels: int = SBUS_CHANNELS,
    ) -> None:
        base = [RC_US_CENTER] * n_channels
        for ch, us in (initial or {}).items():
            base[self._check(ch, us, n_channels)] = us
        times: list[int] = []
        frames: list[list[int]] = []
        last_t = -1.0
        cur = list(base)
        for t, values in keyframes:
            if t < last_t:
                raise ValueError(f"stick keyframes must be in time order ({t} after {last_t})")
            last_t = t
            for ch, us in values.items():
                cur[self._check(ch, us, n_channels)] = us
            times.append(round(t * io.F_CPU))
            frames.append(list(cur))
        self._base = base
        self._times = times
        self._frames = frames
        self._ramp = ramp
        for a, b in lost:
            if b < a:
                raise ValueError(f"signal-lost interval ({a}, {b}) ends before it starts")
        self._lost = [(round(a * io.F_CPU), round(b * io.F_CPU)) for a, b in lost]

    @staticmethod
    def _check(ch: int, us: int, n: int) -> int:
        if not 0 <= ch < n:
            raise ValueError(f"stick channel {ch} outside 0..{n - 1}")
        if not RC_US_MIN <= us <= RC_US_MAX:
            raise ValueError(f"stick value {us} us outside {RC_US_MIN}..{RC_US_MAX} us")
        return ch

    def channels_us(self, cycle: int) -> list[int]:
        i = bisect_right(self._times, cycle)
        if i == 0:
            if self._ramp and self._times:
                return self._interp(self._base, self._frames[0], 0, self._times[0], cycle)
            return self._base
        if not self._ramp or i == len(self._times):
            return self._frames[i - 1]
        return self._interp(
            self._frames[i - 1], self._frames[i], self._times[i - 1], self._times[i], cycle
        )

    @staticmethod
    def _interp(a: list[int], b: list[int], ta: int, tb: int, t: int) -> list[int]:
        if tb <= ta:
            return b
        return [x + (y - x) * (t - ta) // (tb - ta) for x, y in zip(a, b, strict=True)]

    def signal_lost(self, cycle: int) -> bool:
        return any(a <= cycle < b for a, b in self._lost)


def us_to_sbus(us: int) -> int:
    """Microseconds to an 11-bit S.Bus channel count (clipped to 0..2047)."""
    c = round((us - SBUS_US_OFFSET) / SBUS_US_PER_COUNT)
    return 0 if c < 0 else 2047 if c > 2047 else c


def encode_sbus_frame(counts: Sequence[int], flags: int) -> bytes:
    """One 25-byte S.Bus frame from 16 11-bit channel counts and the flags byte."""
    if len(counts) < SBUS_CHANNELS:
        raise ValueError("S.Bus needs 16 channel values")
    acc = 0
    for k in range(SBUS_CHANNELS):
        acc |= (counts[k] & 0x7FF) << (11 * k)
    return bytes([SBUS_HEADER]) + acc.to_bytes(22, "little") + bytes([flags & 0xFF, SBUS_FOOTER])


def decode_sbus_frame(frame: bytes) -> tuple[list[int], int]:
    """Inverse of ``encode_sbus_frame``: (16 channel counts, flags)."""
    if len(frame) != SBUS_FRAME_BYTES or frame[0] != SBUS_HEADER:
        raise ValueError("not an S.Bus frame")
    acc = int.from_bytes(frame[1:23], "little")
    return [(acc >> (11 * k)) & 0x7FF for k in range(SBUS_CHANNELS)], frame[23]


_SBUS_WIRE_LEVELS = tuple(tuple(1 - x for x in frame_bits(b, 8, "E", 2)) for b in range(256))
"""Inverted wire levels of each byte's 8E2 frame (start bit first), computed once."""

WireSink = Callable[[tuple[int, ...], int], None]
"""``sink(wire_levels, bit_cycles)``: one UART frame as levels on the wire."""


class SbusReceiver:
    """A Futaba S.Bus receiver sending frames on a wire (inverted UART levels)."""

    def __init__(
        self,
        mcu: Mcu,
        sticks: StickSource,
        wire: WireSink,
        phase_s: float = 0.0,
        failsafe_after_s: float = 1.0,
    ) -> None:
        self._mcu = mcu
        self.sticks = sticks
        self.wire = wire
        self.period_cycles = round(SBUS_FRAME_PERIOD_S * io.F_CPU)
        self.bit_cycles = io.F_CPU // SBUS_BAUD
        self.failsafe_after_cycles = round(failsafe_after_s * io.F_CPU)
        self.frames_sent = 0
        self.corrupt_parity_next = 0
        """Number of upcoming bytes to send with a wrong parity bit (fault injection)."""
        self._lost_since: int | None = None
        self._last_counts = [us_to_sbus(RC_US_CENTER)] * SBUS_CHANNELS
        self._next = round(phase_s * io.F_CPU)
        mcu.schedule(self._next, self._frame)

    def _frame(self, _seq: int) -> None:
        now = self._mcu.cycles
        flags = 0
        if self.sticks.signal_lost(now):
            if self._lost_since is None:
                self._lost_since = now
            flags |= SBUS_FLAG_FRAME_LOST
            if now - self._lost_since >= self.failsafe_after_cycles:
                flags |= SBUS_FLAG_FAILSAFE
        else:
            self._lost_since = None
            self._last_counts = [us_to_sbus(u) for u in self.sticks.channels_us(now)[:16]]
        frame = encode_sbus_frame(self._last_counts, flags)
        wire = self.wire
        bc = self.bit_cycles
        for b in frame:
            if self.corrupt_parity_next > 0:
                self.corrupt_parity_next -= 1
                bits = frame_bits(b, 8, "E", 2)
                bits = bits[:9] + (bits[9] ^ 1,) + bits[10:]
                wire(tuple(1 - x for x in bits), bc)  # inverted wire
            else:
                wire(_SBUS_WIRE_LEVELS[b], bc)
        self.frames_sent += 1
        self._next += self.period_cycles
        self._mcu.schedule(self._next, self._frame)


PinSink = Callable[[int], None]
"""``sink(level)``: the signal changes to ``level`` at the current cycle."""


class PpmReceiver:
    """A receiver's PPM sum output (8 channels)."""

    def __init__(self, mcu: Mcu, sticks: StickSource, pin: PinSink, phase_s: float = 0.0) -> None:
        self._mcu = mcu
        self.sticks = sticks
        self.pin = pin
        self.frame_cycles = round(PPM_FRAME_S * io.F_CPU)
        self.pulse_cycles = round(PPM_PULSE_S * io.F_CPU)
        self.frames_sent = 0
        self._edges: list[tuple[int, int]] = []
        self._k = 0
        self._frame_start = round(phase_s * io.F_CPU)
        mcu.schedule(self._frame_start, self._begin_frame)

    def _begin_frame(self, _seq: int) -> None:
        m = self._mcu
        t = m.cycles
        self._frame_start = t
        edges: list[tuple[int, int]] = []
        if not self.sticks.signal_lost(t):
            us = self.sticks.channels_us(t)
            per_us = io.F_CPU // 1_000_000
            for k in range(PPM_CHANNELS + 1):
                edges.append((t, 0))
                edges.append((t + self.pulse_cycles, 1))
                if k < PPM_CHANNELS:
                    t += us[k] * per_us
            self.frames_sent += 1
        self._edges = edges
        self._k = 0
        for when, _level in edges:
            m.schedule(when, self._edge)
        m.schedule(self._frame_start + self.frame_cycles, self._begin_frame)

    def _edge(self, _seq: int) -> None:
        _when, level = self._edges[self._k]
        self._k += 1
        self.pin(level)

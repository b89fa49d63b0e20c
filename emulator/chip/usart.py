"""USART0 / USART1 of the ATmega1284p in asynchronous mode, timed at the bit level.

Information
-----------
Baud: one bit lasts ``16 * (UBRR + 1)`` CPU cycles, or ``8 * (UBRR + 1)`` with U2X
(UBRR0 = 42 with U2X0: 344 cycles, 58,140 baud; a 10-bit 8N1 frame is 3,440 cycles).
A frame is 1 start bit, 5..8 data bits LSB first, an optional parity bit (UPM1:0) and 1 or
2 stop bits (USBS).

Transmitter: writing UDRn fills the transmit buffer; when the shift register is idle the
byte moves there at once and ``UDRE`` stays set, otherwise ``UDRE`` clears until the
current frame ends. At the end of a frame's last stop bit the byte is handed to the
``tx_observers`` (the host sees it as it leaves the shift register; ``tx_sinks`` is the
same list under its former name); then the next buffered byte starts, or ``TXC`` sets.

Receiver: the line delivers frames either as bytes from a host (sent in the receiver's own
format and bit time, back to back, queued like the host's buffer) or as explicit bit
levels at the sender's bit time (``send_bits``: another baud, a wrong parity bit or a
missing stop bit). The receiver samples each of its bits at the bit centre of its own bit
time and completes at the centre of the first stop bit, checking parity (``UPE``) and the
stop bit (``FE``). The receive buffer is a 2-frame FIFO plus the shift register: a frame
that completes with the FIFO full waits in the shift register, and if another start bit
arrives meanwhile that frame is lost and ``DOR`` is set on the next frame read. ``FE``,
``DOR`` and ``UPE`` describe the frame at the head of the FIFO (read UCSRnA before UDRn).

Not modelled (``UnsupportedMode``): synchronous / SPI modes, 9-bit characters,
multi-processor communication mode.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Final

from emulator.chip import iom1284p as io
from emulator.chip.core import Core, UnsupportedMode, vector_bit

TxObserver = Callable[[int], None]
"""Called with each transmitted byte at the cycle its last stop bit ends."""
FrameObserver = Callable[[int, int, tuple[int, ...]], None]
"""``fn(start_cycle, bit_cycles, bit_levels)`` for each frame on a line (tracing)."""


def frame_bits(byte: int, data_bits: int, parity: str, stop_bits: int) -> tuple[int, ...]:
    """Line levels of one asynchronous frame: start, data LSB first, parity, stop bits.

    ``parity`` is ``"N"``, ``"E"`` or ``"O"``.
    """
    bits = [0]
    ones = 0
    for k in range(data_bits):
        b = (byte >> k) & 1
        ones += b
        bits.append(b)
    if parity == "E":
        bits.append(ones & 1)
    elif parity == "O":
        bits.append((ones & 1) ^ 1)
    bits.extend([1] * stop_bits)
    return tuple(bits)


_UCSZ2_BIT: Final = 1 << io.UCSZ2
SAMPLE_MEMO_MAX: Final = 4096
"""Bound on a receiver's memo of sampled frames (garbage on the line cannot grow it further)."""


class Usart:
    """One USART (``n`` = 0 or 1).

    Observers (docs/emulator.md, "Hooks"): ``tx_observers`` (``fn(byte)`` as each byte's
    last stop bit ends: bridges, the rig, tests), ``tx_frame_observers`` and
    ``rx_frame_observers`` (``fn(start_cycle, bit_cycles, levels)`` per frame on the TXD /
    RXD line: the VCD tracer).
    """

    __slots__ = (
        "_sample_memo",
        "_core",
        "n",
        "ucsra",
        "ucsrb",
        "ucsrc",
        "ubrr",
        "_v_rx",
        "_v_udre",
        "_v_tx",
        "_tdr",
        "_tdr_full",
        "_tx_shift",
        "_shift_busy",
        "_tx_ev",
        "_fifo",
        "_shift",
        "_dor_next",
        "_line_queue",
        "_line_free_at",
        "_line_ev",
        "_rx_ev",
        "_rx_frame",
        "tx_observers",
        "tx_frame_observers",
        "rx_frame_observers",
        "_all_bits",
        "bytes_sent",
        "bytes_received",
        "overruns",
        "_geom",
        "_tx_done_cb",
    )

    def __init__(self, core: Core, n: int) -> None:
        self._core = core
        self.n = n
        self._sample_memo: dict[tuple[object, ...], tuple[int, int]] = {}
        self._v_rx = vector_bit(f"USART{n}_RX")
        self._v_udre = vector_bit(f"USART{n}_UDRE")
        self._v_tx = vector_bit(f"USART{n}_TX")
        self._all_bits = self._v_rx | self._v_udre | self._v_tx
        self.tx_observers: list[TxObserver] = []
        self.tx_frame_observers: list[FrameObserver] = []
        self.rx_frame_observers: list[FrameObserver] = []
        self._line_queue: deque[tuple[tuple[int, ...] | None, int, int]] = deque()
        self._line_free_at = 0
        self._line_ev = -1
        self.bytes_sent = 0
        self.bytes_received = 0
        self.overruns = 0
        self._tx_done_cb: Callable[[int], None] = self._tx_done
        """Bound once (a bound method made per byte is a generic lookup and an allocation
        in compiled code)."""
        self.reset()
        reg = core.register
        reg(f"UCSR{n}A", self.read_ucsra, self.write_ucsra)
        reg(f"UCSR{n}B", self.read_ucsrb, self.write_ucsrb)
        reg(f"UCSR{n}C", self.read_ucsrc, self.write_ucsrc)
        reg(f"UBRR{n}", self.read_ubrr, self.write_ubrr)
        reg(f"UBRR{n}L", self.read_ubrrl, self.write_ubrrl)
        reg(f"UBRR{n}H", self.read_ubrrh, self.write_ubrrh)
        reg(f"UDR{n}", self.read_udr, self.write_udr)

    @property
    def core(self) -> Core:
        """The core this USART belongs to (its clock: ``core.now``)."""
        return self._core

    @property
    def tx_sinks(self) -> list[TxObserver]:
        """The former name of ``tx_observers`` (the same list)."""
        return self.tx_observers

    def reset(self) -> None:
        """Reset state: UCSRnA = 0x20 (UDRE), UCSRnC = 0x06 (8N1), disabled. Frames on the
        line keep arriving (the sender does not know the chip was reset)."""
        self.ucsra = 0
        self.ucsrb = 0
        self.ucsrc = 0x06
        self.ubrr = 0
        self._geom = (16, 10, 8, "N", 1)  # UBRR 0, 8N1 (what _update_geom gives)
        self._tdr = 0
        self._tdr_full = False
        self._tx_shift = 0
        self._shift_busy = False
        self._tx_ev = -1
        self._fifo: deque[tuple[int, int]] = deque()  # (data, error bits FE|DOR|UPE)
        self._shift: tuple[int, int] | None = None
        self._dor_next = False
        self._rx_ev = -1
        self._rx_frame: tuple[tuple[int, ...] | None, int, int] | None = None
        core = self._core
        core.clear_irq(self._v_rx | self._v_tx)
        core.raise_irq(self._v_udre)
        core.enable_irq(self._all_bits, False)

    # --- format -------------------------------------------------------------------------
    def bit_cycles(self) -> int:
        """CPU cycles per bit from UBRRn and U2Xn."""
        return (8 if self.ucsra & (1 << io.U2X) else 16) * (self.ubrr + 1)

    def baud(self) -> float:
        """Actual baud rate, bits/s."""
        return io.F_CPU / self.bit_cycles()

    def data_bits(self) -> int:
        size = ((self.ucsrc >> 1) & 3) | (self.ucsrb & (1 << io.UCSZ2))
        if size > 3:
            raise UnsupportedMode(f"USART{self.n}: character size code {size} (9-bit) ")
        return 5 + size

    def parity(self) -> str:
        upm = (self.ucsrc >> 4) & 3
        if upm == 1:
            raise UnsupportedMode(f"USART{self.n}: UPM = 01 is reserved")
        return ("N", "N", "E", "O")[upm]

    def stop_bits(self) -> int:
        return 2 if self.ucsrc & (1 << io.USBS) else 1

    def frame_cycles(self) -> int:
        """CPU cycles of one transmitted frame (start + data + parity + stop bits)."""
        n = 1 + self.data_bits() + (self.parity() != "N") + self.stop_bits()
        return n * self.bit_cycles()

    def _update_geom(self) -> None:
        """Cache (bit cycles, frame bits, data bits, parity, stop bits) after a config write."""
        nd, par, sb = self.data_bits(), self.parity(), self.stop_bits()
        self._geom = (self.bit_cycles(), 1 + nd + (par != "N") + sb, nd, par, sb)

    # --- transmitter --------------------------------------------------------------------
    def write_udr(self, v: int) -> None:
        if not self.ucsrb & (1 << io.TXEN):
            return
        v &= 0xFF
        if not self._shift_busy:
            self._start_tx(v)
        else:
            self._tdr = v
            self._tdr_full = True
            self._core.clear_irq(self._v_udre)

    def _start_tx(self, v: int) -> None:
        core = self._core
        self._shift_busy = True
        self._tx_shift = v
        bc, nbits, nd, par, sb = self._geom
        self._tx_ev = core.schedule(core.now + nbits * bc, self._tx_done_cb)
        if self.tx_frame_observers:
            bits = frame_bits(v, nd, par, sb)
            for fn in self.tx_frame_observers:
                fn(core.now, bc, bits)

    def _tx_done(self, seq: int) -> None:
        if seq != self._tx_ev:
            return
        self.bytes_sent += 1
        byte = self._tx_shift
        for fn in self.tx_observers:
            fn(byte)
        if self._tdr_full:
            self._tdr_full = False
            self._core.raise_irq(self._v_udre)
            self._shift_busy = False
            self._start_tx(self._tdr)
        else:
            self._shift_busy = False
            self._tx_ev = -1
            self._core.raise_irq(self._v_tx)

    # --- receiver: line input -----------------------------------------------------------
    def host_write(self, data: bytes, bit_cycles: int | None = None) -> None:
        """Bytes from a host, sent back to back: in the receiver's own frame format and
        bit time (``bit_cycles`` None), or as 8N1 frames at ``bit_cycles`` per bit (a host
        at its own baud, e.g. 347 cycles for 57,600 baud against the chip's 344)."""
        q = self._line_queue
        if bit_cycles is None:
            for b in data:
                q.append((None, b, 0))
        else:
            if bit_cycles <= 0:
                raise ValueError("bit_cycles must be positive")
            for b in data:
                q.append((frame_bits(b, 8, "N", 1), 0, bit_cycles))
        self._kick_line()

    def send_bits(self, bits: tuple[int, ...], bit_cycles: int) -> None:
        """One frame of explicit line levels (start bit first) at ``bit_cycles`` per bit."""
        if not bits or bits[0] != 0:
            raise ValueError("a frame must begin with a start bit (level 0)")
        self._line_queue.append((tuple(bits), 0, bit_cycles))
        self._kick_line()

    def host_queued(self) -> int:
        """Frames queued on the line that have not started yet (the host's buffer; a
        bridge bounds it by what the real link holds)."""
        return len(self._line_queue)

    def line_busy(self) -> bool:
        """True while frames are queued or being received."""
        return bool(self._line_queue) or self._line_free_at > self._core.now

    def _kick_line(self) -> None:
        if self._line_ev < 0 and self._line_queue:
            core = self._core
            t = self._line_free_at if self._line_free_at > core.now else core.now
            self._line_ev = core.schedule(t, self._line_start)

    def _line_start(self, seq: int) -> None:
        if seq != self._line_ev:
            return
        self._line_ev = -1
        bits, byte, sender_bc = self._line_queue.popleft()
        core = self._core
        now = core.now
        own_bc, nbits, nd, par, sb = self._geom
        if bits is None:  # host byte in the receiver's own format: no sampling needed
            sender_bc = own_bc
            self._line_free_at = now + nbits * own_bc
            if self.rx_frame_observers:
                lv = frame_bits(byte, nd, par, sb)
                for fn in self.rx_frame_observers:
                    fn(now, own_bc, lv)
        else:
            self._line_free_at = now + len(bits) * sender_bc
            for fn in self.rx_frame_observers:
                fn(now, sender_bc, bits)
        if self.ucsrb & (1 << io.RXEN):
            if self._shift is not None and len(self._fifo) >= 2:
                self._shift = None  # overrun: the waiting frame is lost
                self._dor_next = True
                self.overruns += 1
            n_rx = nbits - sb + 1  # the receiver checks the first stop bit only
            self._rx_frame = (bits, sender_bc, own_bc) if bits is not None else (None, byte, 0)
            self._rx_ev = core.schedule(now + n_rx * own_bc - own_bc // 2, self._rx_done)
        if self._line_queue:
            self._line_ev = core.schedule(self._line_free_at, self._line_start)

    def _rx_done(self, seq: int) -> None:
        if seq != self._rx_ev:
            return
        self._rx_ev = -1
        bits, sender_bc, own_bc = self._rx_frame  # type: ignore[misc]
        if bits is None:  # a host byte sent in our own format
            data = sender_bc
            err = 0
        else:
            data, err = self._sample(bits, sender_bc, own_bc)
        if self._dor_next:
            err |= 1 << io.DOR
            self._dor_next = False
        self.bytes_received += 1
        entry = (data, err)
        if len(self._fifo) < 2:
            self._fifo.append(entry)
        else:
            self._shift = entry
        self._core.raise_irq(self._v_rx)

    def _sample(self, bits: tuple[int, ...], sender_bc: int, own_bc: int) -> tuple[int, int]:
        """Sample a frame at the receiver's bit centres: (data, FE|UPE error bits).

        A pure function of the levels, both bit times and the frame format registers,
        memoised (S.Bus sends the same few byte frames over and over)."""
        key = (bits, sender_bc, own_bc, self.ucsrc, self.ucsrb & _UCSZ2_BIT)
        memo = self._sample_memo
        r = memo.get(key)
        if r is None:
            r = self._sample_levels(bits, sender_bc, own_bc)
            if len(memo) < SAMPLE_MEMO_MAX:
                memo[key] = r
        return r

    def _sample_levels(self, bits: tuple[int, ...], sender_bc: int, own_bc: int) -> tuple[int, int]:
        nd = self.data_bits()
        par = self.parity()
        n_rx = 1 + nd + (par != "N") + 1
        if sender_bc == own_bc:
            lv = bits[:n_rx] + (1,) * (n_rx - len(bits))
        else:
            nb = len(bits)
            lv = tuple(
                bits[i] if (i := ((2 * k + 1) * own_bc) // (2 * sender_bc)) < nb else 1
                for k in range(n_rx)
            )
        data = 0
        for k in range(nd):
            data |= lv[1 + k] << k
        err = 0
        if par != "N":
            ones = bin(data).count("1")
            expect = (ones & 1) if par == "E" else (ones & 1) ^ 1
            if lv[1 + nd] != expect:
                err |= 1 << io.UPE
        if lv[n_rx - 1] != 1:
            err |= 1 << io.FE
        return data, err

    def read_udr(self) -> int:
        """Pop the FIFO head (0 if empty, as the chip returns stale data)."""
        if not self._fifo:
            return 0
        data, _err = self._fifo.popleft()
        if self._shift is not None:
            self._fifo.append(self._shift)
            self._shift = None
        if not self._fifo:
            self._core.clear_irq(self._v_rx)
        return data

    # --- control registers --------------------------------------------------------------
    def read_ucsra(self) -> int:
        f = self._core.irq_flags(self._all_bits)
        v = self.ucsra & ((1 << io.U2X) | (1 << io.MPCM))
        if f & self._v_rx:
            v |= 1 << io.RXC
        if f & self._v_tx:
            v |= 1 << io.TXC
        if f & self._v_udre:
            v |= 1 << io.UDRE
        if self._fifo:
            v |= self._fifo[0][1]
        return v

    def write_ucsra(self, v: int) -> None:
        if v & (1 << io.MPCM):
            raise UnsupportedMode(f"USART{self.n}: multi-processor communication mode")
        self.ucsra = v & ((1 << io.U2X) | (1 << io.MPCM))
        self._update_geom()
        if v & (1 << io.TXC):
            self._core.clear_irq(self._v_tx)

    def write_ucsrb(self, v: int) -> None:
        v &= 0xFF
        old = self.ucsrb
        self.ucsrb = v & ~(1 << io.RXB8)
        core = self._core
        for bit, vb in ((io.RXCIE, self._v_rx), (io.UDRIE, self._v_udre), (io.TXCIE, self._v_tx)):
            core.enable_irq(vb, bool(v & (1 << bit)))
        if old & (1 << io.RXEN) and not v & (1 << io.RXEN):
            self._fifo.clear()  # disabling the receiver flushes the buffer
            self._shift = None
            self._rx_ev = -1
            core.clear_irq(self._v_rx)
        if v & ((1 << io.RXEN) | (1 << io.TXEN)):
            self._update_geom()  # validates the format now: a clear error, not a later crash

    def write_ucsrc(self, v: int) -> None:
        v &= 0xFF
        if v >> 6:
            raise UnsupportedMode(f"USART{self.n}: synchronous / master SPI modes (UMSEL)")
        self.ucsrc = v
        self._update_geom()

    def write_ubrr(self, v: int) -> None:
        self.ubrr = v & 0x0FFF
        self._update_geom()

    def read_ucsrb(self) -> int:
        return self.ucsrb

    def read_ucsrc(self) -> int:
        return self.ucsrc

    def read_ubrr(self) -> int:
        return self.ubrr

    def read_ubrrl(self) -> int:
        return self.ubrr & 0xFF

    def write_ubrrl(self, v: int) -> None:
        self.write_ubrr(self.ubrr & 0xF00 | v & 0xFF)

    def read_ubrrh(self) -> int:
        return self.ubrr >> 8

    def write_ubrrh(self, v: int) -> None:
        self.write_ubrr(self.ubrr & 0xFF | (v & 0x0F) << 8)

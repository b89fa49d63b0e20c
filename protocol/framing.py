"""MikroKopter serial framing: encoder, checksums and a streaming decoder.

A frame on the wire (see ``docs/protocol.md``)::

    '#'  address  command  payload-chars...  checksum-chars  '\\r'

* ``address`` byte is ``'a' + address`` (0 any, 1 FlightCtrl, 2 NaviCtrl,
  3 MK3Mag, 5 BL-Ctrl, 6 on-board vision computer).
* the payload is cut into 3-byte groups (the last one zero-padded) and each
  group becomes four characters carrying 6 bits each, offset by ``'='`` (61),
  so every payload character lies in 61..124 and never equals ``'#'`` (35) or
  ``'\\r'`` (13).
* checksum ``"mk"`` (default): the sum of every byte from ``'#'`` through the
  last payload character, modulo 4096, as two characters ``'=' + sum // 64``,
  ``'=' + sum % 64``. Checksum ``"crc16"``: CRC-16/CCITT-FALSE (polynomial
  0x1021, initial value 0xFFFF, no reflection, no final xor) over the same
  bytes, as three characters carrying 6, 6 and 4 bits.

The 6-bit payload code is base64 with a different alphabet, so encoding and
decoding use :mod:`binascii` behind a byte translation: both run at C speed.
"""

from __future__ import annotations

import binascii
from dataclasses import asdict, dataclass
from typing import NamedTuple

import crcmod.predefined
import numpy as np

__all__ = [
    "ADDR_ANY",
    "ADDR_BLCTRL",
    "ADDR_FC",
    "ADDR_MK3MAG",
    "ADDR_NC",
    "ADDR_VISION",
    "CHECKSUMS",
    "DEFAULT_MAX_FRAME_BYTES",
    "BAUD_NOMINAL",
    "BITS_PER_BYTE",
    "DecoderCounters",
    "Frame",
    "FrameDecoder",
    "checksum_chars",
    "decode_payload",
    "encode_frame",
    "encode_payload",
    "frame_length",
    "max_frame_rate_hz",
]

START = 0x23  # '#'
END = 0x0D  # '\r'
OFFSET = 0x3D  # '=': the 6-bit character offset
ADDR_BASE = 0x61  # 'a'

ADDR_ANY = 0
ADDR_FC = 1
ADDR_NC = 2
ADDR_MK3MAG = 3
ADDR_BLCTRL = 5
ADDR_VISION = 6

BAUD_NOMINAL = 57_600
BITS_PER_BYTE = 10  # start + 8 data + stop (8N1)

#: Frame sizes a decoder accepts by default: a 255-byte payload (340
#: characters plus the 7 framing bytes of the longer checksum) fits.
DEFAULT_MAX_FRAME_BYTES = 512

#: Checksum name -> number of checksum characters on the wire.
CHECKSUMS: dict[str, int] = {"mk": 2, "crc16": 3}

_B64 = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/"
_MK = bytes(range(OFFSET, OFFSET + 64))
_TO_B64 = bytearray(b"!" * 256)  # '!' marks a character that is no 6-bit code
for _v in range(64):
    _TO_B64[OFFSET + _v] = _B64[_v]
_TO_B64 = bytes(_TO_B64)
_FROM_B64 = bytes.maketrans(_B64, _MK)

_crc16 = crcmod.predefined.mkPredefinedCrcFun("crc-ccitt-false")

#: Bytes from which :meth:`FrameDecoder.feed` may locate and check the frames
#: of its input all at once with numpy (``_feed_batch``) instead of one by one:
#: below it, numpy's per-call overhead costs more than the Python loop.
BATCH_MIN_BYTES = 256
#: ... and it does when the piece holds a '\r' at least every this many bytes
#: on average: many short frames, where the loop's cost per frame dominates.
#: Ordinary streams (DebugOut frames are 94 bytes) are faster in the loop, and
#: so are floods of '#' (counted in bulk by ``_count_cut_off``). Measured on
#: 4 KiB pieces (``benchmarks/bench_protocol.py``): the loop decodes DebugOut
#: frames at about 1.3x the batch's speed, the batch 6-byte frames at about 5x
#: the loop's.
BATCH_FRAME_SPACING = 32
#: Largest piece the batched path takes at once (bounds its working arrays:
#: about 20 bytes of index per input byte).
BATCH_WINDOW_BYTES = 1 << 18


class Frame(NamedTuple):
    """One decoded frame.

    ``payload`` is the decoded bytes, padding included (a multiple of 3 long);
    receivers know each message's size and ignore the rest.
    """

    address: int
    command: str
    payload: bytes


def encode_payload(payload: bytes) -> bytes:
    """Encode ``payload`` into 6-bit characters (4 per 3-byte group, zero-padded)."""
    if not payload:
        return b""
    pad = -len(payload) % 3
    if pad:
        payload = bytes(payload) + b"\x00" * pad
    return binascii.b2a_base64(payload, newline=False).translate(_FROM_B64)


def decode_payload(chars: bytes) -> bytes:
    """Decode 6-bit payload characters back into bytes (a multiple of 3 long).

    Raises ``ValueError`` when the length is not a multiple of 4 or a character
    lies outside 61..124.
    """
    if len(chars) % 4:
        raise ValueError(f"payload of {len(chars)} characters is not a multiple of 4")
    t = chars.translate(_TO_B64)
    if b"!" in t:
        raise ValueError("payload character outside 61..124")
    return binascii.a2b_base64(t)


def checksum_chars(body: bytes, checksum: str = "mk") -> bytes:
    """Checksum characters for ``body`` ('#' through the last payload character)."""
    if checksum == "mk":
        s = sum(body) & 0xFFF
        return bytes((OFFSET + (s >> 6), OFFSET + (s & 0x3F)))
    if checksum == "crc16":
        c = _crc16(body)
        return bytes((OFFSET + (c >> 10), OFFSET + ((c >> 4) & 0x3F), OFFSET + (c & 0x0F)))
    raise ValueError(f"unknown checksum {checksum!r}; choose one of {sorted(CHECKSUMS)}")


def encode_frame(address: int, command: str, payload: bytes = b"", checksum: str = "mk") -> bytes:
    """A complete frame: '#', address char, command, encoded payload, checksum, '\\r'."""
    if not 0 <= address <= 25:
        raise ValueError(f"address {address} outside 0..25")
    if len(command) != 1 or not command.isascii() or not command.isalpha():
        raise ValueError(f"command must be one ASCII letter, not {command!r}")
    body = bytes((START, ADDR_BASE + address, ord(command))) + encode_payload(payload)
    return body + checksum_chars(body, checksum) + b"\r"


def frame_length(payload_bytes: int, checksum: str = "mk") -> int:
    """Bytes on the wire of a frame carrying ``payload_bytes`` bytes."""
    return 4 + CHECKSUMS[checksum] + 4 * -(-payload_bytes // 3)


def max_frame_rate_hz(payload_bytes: int, baud: int = BAUD_NOMINAL, checksum: str = "mk") -> float:
    """Highest rate at which back-to-back frames of this payload fit the line (8N1)."""
    return baud / (BITS_PER_BYTE * frame_length(payload_bytes, checksum))


@dataclass
class DecoderCounters:
    """What a :class:`FrameDecoder` has seen.

    * ``frames``: frames delivered (checksum verified).
    * ``checksum_errors``: complete frames dropped for a wrong checksum.
    * ``overlong``: frames dropped for exceeding ``max_frame_bytes`` (the rest of
      such a frame, up to its '\\r' or the next '#', is skipped, not counted as garbage).
    * ``malformed``: complete frames with a valid shape missing (too short,
      payload not a multiple of 4 characters, characters outside the code, a
      bad address or command byte).
    * ``truncated``: frames cut off by the next '#' before their '\\r'.
    * ``garbage_bytes``: bytes outside any frame (before a '#').
    * ``bytes``: every byte fed.
    """

    frames: int = 0
    checksum_errors: int = 0
    overlong: int = 0
    malformed: int = 0
    truncated: int = 0
    garbage_bytes: int = 0
    bytes: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)

    @property
    def dropped(self) -> int:
        """Frames that were dropped for any reason."""
        return self.checksum_errors + self.overlong + self.malformed + self.truncated


class FrameDecoder:
    """Streaming MikroKopter frame decoder.

    ``feed(data)`` takes any chunking (a byte at a time or megabytes) and
    returns the frames completed by it. The decoder resynchronises on every
    '#': a '#' inside a frame abandons that frame (counted ``truncated``) and
    starts a new one. A frame longer than ``max_frame_bytes`` is dropped
    (``overlong``) and the rest of it, up to its '\\r' or the next '#', is skipped;
    frames and counters are the same however the bytes are chunked.
    """

    __slots__ = ("checksum", "max_frame_bytes", "counters", "_buf", "_nchk", "_skipping")

    def __init__(self, checksum: str = "mk", max_frame_bytes: int = DEFAULT_MAX_FRAME_BYTES):
        if checksum not in CHECKSUMS:
            raise ValueError(f"unknown checksum {checksum!r}; choose one of {sorted(CHECKSUMS)}")
        nchk = CHECKSUMS[checksum]
        if max_frame_bytes < 4 + nchk:
            raise ValueError(f"max_frame_bytes must be at least {4 + nchk}")
        self.checksum = checksum
        self.max_frame_bytes = max_frame_bytes
        self.counters = DecoderCounters()
        self._nchk = nchk
        self._buf = b""  # bytes of the frame in progress, starting with '#'
        self._skipping = False  # inside an over-long frame, waiting for its '\r' or a '#'

    def reset(self) -> None:
        """Forget any partial frame (counters are kept)."""
        self._buf = b""
        self._skipping = False

    @property
    def pending(self) -> int:
        """Bytes of the frame in progress."""
        return len(self._buf)

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Consume ``data`` (any bytes-like object); return every frame it completed, in order.

        The work is linear in the bytes fed, whatever they hold. Pieces of at
        least :data:`BATCH_MIN_BYTES` dense with short frames
        (:data:`BATCH_FRAME_SPACING`) are decoded in batch: every '#' and
        '\\r' is located at once and, with the ``"mk"`` checksum, every
        complete frame's checksum is checked at once from a prefix sum, so only
        frames that pass cost Python work (a stream of tiny bad frames costs no
        more per byte than ordinary frames). Other pieces take the byte-string
        loop; both paths give the same frames and counters.
        """
        if not isinstance(data, bytes):
            data = bytes(data)
        self.counters.bytes += len(data)
        out: list[Frame] = []
        n = len(data)
        if n <= BATCH_WINDOW_BYTES:
            self._feed(data, out)
        else:
            for w in range(0, n, BATCH_WINDOW_BYTES):
                self._feed(data[w : w + BATCH_WINDOW_BYTES], out)
        return out

    def _feed(self, data: bytes, out: list[Frame]) -> None:
        """Decode one piece into ``out`` (``counters.bytes`` already counted)."""
        c = self.counters
        if not data:
            return
        pos = 0
        n = len(data)
        if self._skipping:
            # the rest of an over-long frame: up to its '\r', or a new '#'
            h = data.find(b"#")
            r = data.find(b"\r", 0, h if h >= 0 else n)
            if r >= 0:
                pos = r + 1
            elif h >= 0:
                pos = h
            else:
                return
            self._skipping = False
        buf = self._buf
        if buf:
            data = buf + data
            n = len(data)
            self._buf = b""
        if n - pos >= BATCH_MIN_BYTES and (data.count(b"\r", pos) * BATCH_FRAME_SPACING > n - pos):
            self._feed_batch(data, pos, out)
            return
        maxlen = self.max_frame_bytes
        append = out.append
        verify = self._verify
        find = data.find
        cr = 0  # the first '\r' after pos (n: none in data); searched again only once passed
        while pos < n:
            if data[pos] != START:
                h = find(b"#", pos)
                if h < 0:
                    c.garbage_bytes += n - pos
                    return
                c.garbage_bytes += h - pos
                pos = h
            # data[pos] == '#': a frame starts here
            if cr <= pos:
                cr = find(b"\r", pos + 1)
                if cr < 0:
                    cr = n
            if find(b"#", pos + 1, cr) >= 0:
                # More '#' before the '\r': each but the last starts a frame cut off
                # by the next '#' (over-long if that is more than maxlen bytes on).
                pos = self._count_cut_off(data, pos, data.rfind(b"#", pos, cr))
            if cr == n:
                # neither '\r' nor '#' follows: the frame continues in the next data
                self._hold(data, pos)
                return
            if cr + 1 - pos > maxlen:
                c.overlong += 1
            else:
                frame = verify(data[pos:cr])
                if frame is not None:
                    append(frame)
            pos = cr + 1

    def _hold(self, data: bytes, pos: int) -> None:
        """Keep the unfinished frame ``data[pos:]`` for the next piece (or skip it if over-long)."""
        if len(data) - pos > self.max_frame_bytes:
            self.counters.overlong += 1
            self._skipping = True
        else:
            self._buf = data[pos:]

    def _feed_batch(self, data: bytes, pos: int, out: list[Frame]) -> None:
        """:meth:`_feed`'s loop for ``data[pos:]``, every frame located and checked at once.

        From each '#' at ``h``, with ``nh`` the next '#' (or the end) and ``cr``
        the next '\\r' (or the end): the frame is complete when ``cr < nh``
        (the bytes from ``cr + 1`` to ``nh`` are garbage), cut off when
        ``nh < cr`` (``truncated``, or ``overlong`` when ``nh - h`` exceeds
        ``max_frame_bytes``), and held for the next piece when it is the last
        and no '\\r' follows. With the ``"mk"`` checksum the sum of a body is
        a difference of two prefix sums.
        """
        c = self.counters
        maxlen = self.max_frame_bytes
        nchk = self._nchk
        n = len(data)
        a = np.frombuffer(data, dtype=np.uint8)
        seg = a[pos:]
        hashes = np.flatnonzero(seg == START)
        if hashes.size == 0:
            c.garbage_bytes += n - pos
            return
        hashes += pos
        first = int(hashes[0])
        c.garbage_bytes += first - pos
        crs = np.flatnonzero(seg == END) + pos
        nh = np.empty_like(hashes)
        nh[:-1] = hashes[1:]
        nh[-1] = n
        if crs.size:
            k = np.searchsorted(crs, hashes)
            cr = crs[np.minimum(k, crs.size - 1)]
            cr[k >= crs.size] = n
        else:
            cr = np.full_like(hashes, n)
        complete = cr < nh
        cut = nh < cr
        if cut.any():
            dist = (nh - hashes)[cut]
            long_cut = int(np.count_nonzero(dist > maxlen))
            c.overlong += long_cut
            c.truncated += int(dist.size) - long_cut
        if not complete[-1]:
            # the last '#' with no '\r' after it: the frame continues in the next piece
            self._hold(data, int(hashes[-1]))
        if not complete.any():
            return
        h = hashes[complete]
        e = cr[complete]
        c.garbage_bytes += int((nh[complete] - e - 1).sum())
        length = e - h  # raw length without the '\r'
        over = length + 1 > maxlen
        c.overlong += int(np.count_nonzero(over))
        shaped = ~over & (length >= 3 + nchk) & ((length - 3 - nchk) % 4 == 0)
        c.malformed += int(np.count_nonzero(~over & ~shaped))
        h = h[shaped]
        e = e[shaped]
        if h.size == 0:
            return
        if nchk == 2:
            csum = np.zeros(n + 1, dtype=np.int64)
            np.cumsum(a, out=csum[1:])
            s = (csum[e - 2] - csum[h]) & 0xFFF
            ok = (a[e - 2] == OFFSET + (s >> 6)) & (a[e - 1] == OFFSET + (s & 0x3F))
            c.checksum_errors += int(h.size - np.count_nonzero(ok))
            finish = self._finish
            for hh, ee in zip(h[ok].tolist(), e[ok].tolist(), strict=True):
                frame = finish(data[hh:ee])
                if frame is not None:
                    out.append(frame)
        else:
            verify = self._verify
            for hh, ee in zip(h.tolist(), e.tolist(), strict=True):
                frame = verify(data[hh:ee])
                if frame is not None:
                    out.append(frame)

    def _count_cut_off(self, data: bytes, pos: int, last: int) -> int:
        """Count the frames started by the '#' in ``data[pos:last]``; returns ``last``.

        Each of them ends at the next '#': ``truncated``, or ``overlong`` when that
        '#' is more than ``max_frame_bytes`` on. In bulk, at C speed: from a '#' at
        ``p``, every '#' up to the last one within ``max_frame_bytes`` of ``p`` is
        a truncated frame, and a '#' with none within that distance is over-long;
        every two steps advance by more than ``max_frame_bytes``.
        """
        c = self.counters
        maxlen = self.max_frame_bytes
        cut = data.count(b"#", pos, last)
        p = pos
        while p < last:
            r = data.rfind(b"#", p + 1, min(p + maxlen, last) + 1)
            if r < 0:
                c.overlong += 1
                cut -= 1
                p = data.find(b"#", p + 1, last + 1)
            else:
                p = r
        c.truncated += cut
        return last

    def _verify(self, raw: bytes) -> Frame | None:
        """Check one frame without its '\\r'; count and drop it if bad."""
        c = self.counters
        nchk = self._nchk
        if len(raw) < 3 + nchk or (len(raw) - 3 - nchk) % 4:
            c.malformed += 1
            return None
        body = raw[:-nchk]
        if nchk == 2:
            s = sum(body) & 0xFFF
            ok = raw[-2] == OFFSET + (s >> 6) and raw[-1] == OFFSET + (s & 0x3F)
        else:
            ok = raw[-nchk:] == checksum_chars(body, self.checksum)
        if not ok:
            c.checksum_errors += 1
            return None
        return self._finish(raw)

    def _finish(self, raw: bytes) -> Frame | None:
        """The frame of ``raw`` (well shaped, checksum verified), or None if malformed."""
        c = self.counters
        addr = raw[1] - ADDR_BASE
        cmd = raw[2]
        t = raw[3 : -self._nchk].translate(_TO_B64)
        if not 0 <= addr <= 25 or not (65 <= cmd <= 90 or 97 <= cmd <= 122) or b"!" in t:
            c.malformed += 1
            return None
        c.frames += 1
        return Frame(addr, chr(cmd), binascii.a2b_base64(t) if t else b"")

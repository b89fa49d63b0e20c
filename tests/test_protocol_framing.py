"""MikroKopter framing: exact bytes, round trips, fuzzing and resynchronisation."""

from __future__ import annotations

import math

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from protocol.framing import (
    CHECKSUMS,
    FrameDecoder,
    decode_payload,
    encode_frame,
    encode_payload,
    frame_length,
    max_frame_rate_hz,
)

PAYLOAD_66 = bytes((7 * i + 3) & 255 for i in range(66))

# Worked by hand from PROTOCOL.md (payload bytes 0xA1, 0xA2, ... to address 1);
# e.g. one byte 0xA1 = 101000|01 0000|0000 00|000000 -> 40,16,0,0 -> "eM==",
# and the mk sum 35+98+100+101+77+61+61 = 533 = 8*64 + 21 -> "ER".
HAND_WORKED = [
    (0, "v", "mk", b"#bv@x\r"),
    (0, "v", "crc16", b"#bvU>@\r"),
    (1, "d", "mk", b"#bdeM==ER\r"),
    (1, "d", "crc16", b"#bdeM==HSA\r"),
    (2, "d", "mk", b"#bdeWE=Ed\r"),
    (2, "d", "crc16", b"#bdeWE=G@C\r"),
    (3, "d", "mk", b"#bdeWG`FI\r"),
    (3, "d", "crc16", b"#bdeWG`nMI\r"),
    (4, "d", "mk", b"#bdeWG`f===Jf\r"),
    (4, "d", "crc16", b"#bdeWG`f===BmE\r"),
]
FRAME_66 = {
    "mk": b"#bD=meNC>ycHPMxMabMRrvbXDJw]U_LbfsagxGvmI\\KrZp`wlDu|mUJB>i_GP=tLaRIQrf^WCzs"
    b"\\UOHafc]fwwrlILG?h\r",
    "crc16": b"#bD=meNC>ycHPMxMabMRrvbXDJw]U_LbfsagxGvmI\\KrZp`wlDu|mUJB>i_GP=tLaRIQrf^WCzs"
    b"\\UOHafc]fwwrlILGooE\r",
}


@pytest.mark.parametrize("n,cmd,checksum,expected", HAND_WORKED)
def test_encoder_produces_hand_worked_bytes(n, cmd, checksum, expected):
    assert encode_frame(1, cmd, bytes(range(0xA1, 0xA1 + n)), checksum) == expected


@pytest.mark.parametrize("checksum", sorted(CHECKSUMS))
def test_encoder_produces_hand_worked_debugout_frame(checksum):
    assert encode_frame(1, "D", PAYLOAD_66, checksum) == FRAME_66[checksum]
    assert len(FRAME_66[checksum]) == frame_length(66, checksum)


@pytest.mark.parametrize("n,cmd,checksum,expected", HAND_WORKED)
def test_decoder_accepts_hand_worked_bytes(n, cmd, checksum, expected):
    (frame,) = FrameDecoder(checksum).feed(expected)
    payload = bytes(range(0xA1, 0xA1 + n))
    assert frame.address == 1 and frame.command == cmd
    assert frame.payload == payload + b"\0" * (-n % 3)


def test_payload_characters_never_collide_with_start_or_end():
    chars = encode_payload(bytes(range(256)))
    assert min(chars) >= 61 and max(chars) <= 124


def test_max_rate_table_of_protocol_md_follows_from_encoded_lengths():
    # 57,600 baud, 10 bits per byte; the thesis truncates to whole hertz.
    assert [math.floor(max_frame_rate_hz(n)) for n in (1, 3, 4, 6, 7, 9, 22, 24)] == [
        576, 576, 411, 411, 320, 320, 151, 151,
    ]  # fmt: skip
    assert round(max_frame_rate_hz(66), 1) == 61.3


def test_bad_arguments_are_refused_with_a_reason():
    with pytest.raises(ValueError, match="address"):
        encode_frame(26, "v")
    with pytest.raises(ValueError, match="letter"):
        encode_frame(1, "vv")
    with pytest.raises(ValueError, match="checksum"):
        encode_frame(1, "v", checksum="xor")
    with pytest.raises(ValueError, match="multiple of 4"):
        decode_payload(b"===")


checksums = st.sampled_from(sorted(CHECKSUMS))
payloads = st.binary(max_size=255)
letters = st.sampled_from("abdtqsvwADEHQSVWR")


def chunked(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    out, prev = [], 0
    for p in points + [len(data)]:
        out.append(data[prev:p])
        prev = p
    return out


@settings(max_examples=300)
@given(st.integers(0, 25), letters, payloads, checksums, st.lists(st.integers(0, 10_000)))
def test_decode_of_encode_is_identity_for_any_chunking(addr, cmd, payload, checksum, cuts):
    wire = encode_frame(addr, cmd, payload, checksum)
    dec = FrameDecoder(checksum)
    frames = [f for part in chunked(wire, cuts) for f in dec.feed(part)]
    assert len(frames) == 1
    f = frames[0]
    assert (f.address, f.command) == (addr, cmd)
    assert f.payload[: len(payload)] == payload and not any(f.payload[len(payload) :])
    assert dec.counters.frames == 1 and dec.counters.dropped == 0


def test_byte_at_a_time_equals_one_feed():
    wire = b"".join(encode_frame(1, "D", PAYLOAD_66) for _ in range(20)) + b"junk#bv@x\r"
    a, b = FrameDecoder(), FrameDecoder()
    one = a.feed(wire)
    many = [f for i in range(len(wire)) for f in b.feed(wire[i : i + 1])]
    assert one == many and a.counters == b.counters


@settings(max_examples=300)
@given(st.binary(max_size=2000), checksums)
def test_random_streams_never_raise_and_only_yield_verified_frames(data, checksum):
    dec = FrameDecoder(checksum)
    for f in dec.feed(data):
        # a yielded frame re-encodes to bytes that were really on the line
        assert encode_frame(f.address, f.command, f.payload, checksum) in data
    c = dec.counters
    assert c.bytes == len(data)


@settings(max_examples=200)
@given(
    st.lists(st.tuples(st.integers(0, 25), letters, payloads), min_size=1, max_size=5),
    checksums,
    st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=8),
    st.lists(st.tuples(st.integers(0, 10**6), st.binary(max_size=5)), max_size=4),
)
def test_mutated_streams_never_yield_an_unverified_frame(frames, checksum, flips, inserts):
    wire = bytearray(b"".join(encode_frame(a, c, p, checksum) for a, c, p in frames))
    for pos, val in flips:
        wire[pos % len(wire)] = val
    for pos, blob in inserts:
        wire[pos % (len(wire) + 1) : pos % (len(wire) + 1)] = blob
    data = bytes(wire)
    for f in FrameDecoder(checksum).feed(data):
        assert encode_frame(f.address, f.command, f.payload, checksum) in data


@pytest.mark.parametrize("checksum", sorted(CHECKSUMS))
def test_every_single_byte_corruption_of_a_valid_frame_is_rejected(checksum):
    wire = encode_frame(1, "D", PAYLOAD_66, checksum)
    for pos in range(len(wire)):
        for val in range(256):
            if val == wire[pos]:
                continue
            bad = bytearray(wire)
            bad[pos] = val
            frames = FrameDecoder(checksum).feed(bytes(bad))
            if val == 0x0D:
                # An inserted '\r' ends the frame early; the shorter frame passes only
                # if its own checksum verifies (probability ~2**-12), and is then a
                # different, shorter frame that the message layer rejects by size.
                assert all(len(f.payload) < 66 for f in frames)
            else:
                assert frames == [], (pos, val)


@settings(max_examples=300)
@given(st.binary(max_size=600), checksums)
def test_decoder_recovers_the_next_valid_frame_after_any_garbage(garbage, checksum):
    good = encode_frame(1, "V", bytes(range(10)), checksum)
    dec = FrameDecoder(checksum)
    frames = dec.feed(garbage + good)
    assert frames and frames[-1].command == "V" and frames[-1].payload[:10] == bytes(range(10))


def test_drops_are_counted_by_kind():
    good = encode_frame(1, "v")
    bad_sum = bytearray(good)
    bad_sum[-2] ^= 1
    dec = FrameDecoder(max_frame_bytes=64)
    stream = (
        b"noise"  # 5 garbage bytes
        + bytes(bad_sum)  # checksum error
        + b"#bD" + b"=" * 100 + b"\r"  # over-long
        + b"#bvX"  # truncated by the next '#'
        + b"#bv===\r"  # malformed: payload not a multiple of 4
        + good
    )  # fmt: skip
    frames = dec.feed(stream)
    c = dec.counters
    assert [f.command for f in frames] == ["v"]
    assert (c.frames, c.checksum_errors, c.overlong, c.truncated, c.malformed) == (1, 1, 1, 1, 1)
    assert c.garbage_bytes == 5


def test_overlong_frame_is_skipped_to_its_end_then_bytes_are_garbage_again():
    dec = FrameDecoder(max_frame_bytes=32)
    assert dec.feed(b"#bD" + b"=" * 40) == []
    assert dec.feed(b"=" * 1000) == []
    assert dec.pending == 0
    assert dec.feed(b"=\rjunk") == []
    (f,) = dec.feed(encode_frame(1, "v"))
    assert f.command == "v" and dec.counters.overlong == 1
    assert dec.counters.garbage_bytes == 4


@settings(max_examples=300)
@given(
    st.lists(
        st.one_of(
            st.tuples(st.integers(0, 25), letters, st.binary(max_size=40)).map(
                lambda t: encode_frame(*t)
            ),
            st.binary(max_size=30),
            st.just(b"#bD" + b"=" * 40 + b"\r"),
        ),
        max_size=8,
    ),
    st.lists(st.integers(0, 10_000)),
)
def test_frames_and_counters_do_not_depend_on_chunking(parts, cuts):
    data = b"".join(parts)
    whole = FrameDecoder(max_frame_bytes=32)
    frames_whole = whole.feed(data)
    pieces = FrameDecoder(max_frame_bytes=32)
    frames_pieces = [f for part in chunked(data, cuts) for f in pieces.feed(part)]
    bytewise = FrameDecoder(max_frame_bytes=32)
    frames_bytes = [f for i in range(len(data)) for f in bytewise.feed(data[i : i + 1])]
    assert frames_whole == frames_pieces == frames_bytes
    assert whole.counters == pieces.counters == bytewise.counters


@pytest.mark.parametrize("kind", [bytes, bytearray, memoryview])
def test_feed_accepts_any_bytes_like_object(kind):
    frame = encode_frame(1, "D", PAYLOAD_66)
    dec = FrameDecoder()
    got = dec.feed(kind(b"junk" + frame + frame[:10])) + dec.feed(kind(frame[10:]))
    assert [f.payload[:66] for f in got] == [PAYLOAD_66, PAYLOAD_66]
    assert dec.counters.garbage_bytes == 4 and dec.counters.truncated == 0


def test_a_flood_of_start_bytes_is_counted_as_truncated_frames_in_bulk():
    dec = FrameDecoder(max_frame_bytes=16)
    frame = encode_frame(1, "V")
    # 1000 '#' (999 cut off by the next, the last one cut off by the frame),
    # then gaps of exactly 16 (truncated) and 17 bytes (over-long)
    data = b"#" * 1000 + b"#" + b"a" * 15 + b"#" + b"a" * 16 + frame
    assert dec.feed(data) == [(1, "V", b"")]
    assert dec.counters.truncated == 1001
    assert dec.counters.overlong == 1
    # the same with no '\r' at all: the last '#' stays pending
    dec = FrameDecoder(max_frame_bytes=16)
    assert dec.feed(b"#" * 5000) == []
    assert dec.counters.truncated == 4999 and dec.pending == 1


_PIECES = st.one_of(
    st.tuples(st.integers(0, 25), letters, st.binary(max_size=40)).map(lambda t: encode_frame(*t)),
    st.tuples(st.integers(0, 25), letters, st.binary(max_size=40)).map(
        lambda t: encode_frame(*t, checksum="crc16")
    ),
    st.binary(max_size=30),
    st.sampled_from([b"#", b"\r", b"#aa==\r", b"#bv@y\r", b"#b\r", b"#bD" + b"=" * 40 + b"\r"]),
    st.integers(0, 40).map(lambda k: b"#" + b"a" * k),  # cut off near max_frame_bytes
)


@settings(max_examples=300)
@example([b"#aaaaaaa", b"#bv@x\r"], "mk", 7, [])  # cut off one byte past max_frame_bytes
@example([b"#aaaaaa", b"#bv@x\r"], "mk", 7, [])  # ... and exactly at it
@example([b"#aa==\r"] * 3 + [b"x#bv@x\rjunk"], "mk", 512, [4])  # garbage after a frame
@given(
    st.lists(_PIECES, max_size=12),
    st.sampled_from(sorted(CHECKSUMS)),
    st.sampled_from([7, 16, 32, 512]),
    st.lists(st.integers(0, 600)),
)
def test_batched_and_byte_loop_paths_give_the_same_frames_and_counters(
    parts, checksum, maxlen, cuts
):
    """The numpy path (``_feed_batch``) is an optimisation only: same frames, same counts."""
    from protocol import framing

    data = b"".join(parts)
    results = []
    for batch_min, window in ((10**9, 10**9), (0, 10**9), (0, 37), (64, 101)):
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(framing, "BATCH_MIN_BYTES", batch_min)
            mp.setattr(framing, "BATCH_FRAME_SPACING", 10**9)  # batch whenever long enough
            mp.setattr(framing, "BATCH_WINDOW_BYTES", window)
            dec = FrameDecoder(
                checksum=checksum, max_frame_bytes=max(maxlen, 4 + CHECKSUMS[checksum])
            )
            frames = [f for part in chunked(data, cuts) for f in dec.feed(part)]
        results.append((frames, dec.counters, dec.pending))
    assert all(r == results[0] for r in results[1:])


def test_a_stream_of_tiny_bad_frames_is_checked_in_batch():
    """Each 6-byte frame is well shaped with a wrong checksum; all are counted, none delivered."""
    good = encode_frame(1, "V")
    dec = FrameDecoder()
    got = dec.feed(b"#aa==\r" * 10_000 + good + b"#aa==\r" * 3)
    assert got == [(1, "V", b"")]
    assert dec.counters.checksum_errors == 10_003 and dec.counters.frames == 1
    assert dec.counters.garbage_bytes == 0 and dec.counters.malformed == 0

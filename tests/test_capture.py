"""The capture format: round trip, layout, and recovery from truncation and corruption."""

from __future__ import annotations

import io
import struct

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from ground_station.capture import (
    CAPTURE_MAGIC,
    EMULATOR_TX_MAGIC,
    HEADER_BYTES,
    RECORD_OVERHEAD_BYTES,
    RECORD_SYNC,
    CaptureError,
    CaptureWriter,
    Direction,
    crc32,
    encode_header,
    encode_record,
    parse_capture,
    raw_byte_time_ns,
    read_capture,
    timed_chunks,
)


def _capture(records: list[tuple[int, int, bytes]], start_unix_ns: int = 123) -> bytes:
    buf = io.BytesIO()
    w = CaptureWriter(buf, start_unix_ns=start_unix_ns)
    for direction, t_ns, data in records:
        w.write(direction, data, t_ns=t_ns)
    return buf.getvalue()


SAMPLE = [
    (Direction.TX, 0, b"#aa=>Y\r"),
    (Direction.RX, 1_000_000, b"#aA" + b"=" * 24 + b"xy\r"),
    (Direction.RX, 2_500_000, b"partial #a"),
    (Direction.RX, 2_600_000, b""),
    (Direction.RX, 3_000_000, bytes(range(256))),
]


def test_records_round_trip_with_time_direction_and_offset():
    blob = _capture(SAMPLE)
    got = parse_capture(blob)
    assert not got.raw and got.skipped == []
    assert got.header is not None and got.header.start_unix_ns == 123
    assert got.header.baud == 57_600
    assert [(r.direction, r.t_ns, r.data) for r in got.records] == SAMPLE
    assert got.records[0].offset == HEADER_BYTES
    assert got.records[1].offset == HEADER_BYTES + RECORD_OVERHEAD_BYTES + len(SAMPLE[0][2])


def test_header_layout_is_the_documented_bytes():
    h = encode_header(start_unix_ns=0x0102030405060708, baud=57_600)
    assert len(h) == HEADER_BYTES == 32
    assert h[:8] == CAPTURE_MAGIC == b"\x89HXCAP\r\n"
    assert h[8:10] == b"\x01\x00"  # version 1
    assert h[10:12] == b"\x20\x00"  # header length 32
    assert h[12:16] == struct.pack("<I", 57_600)
    assert h[16:24] == bytes([8, 7, 6, 5, 4, 3, 2, 1])
    assert h[24:28] == b"\0\0\0\0"
    assert h[28:32] == struct.pack("<I", crc32(h[:28]))


def test_record_layout_is_the_documented_bytes():
    r = encode_record(Direction.TX, 0x1122, b"abc")
    assert r[:2] == RECORD_SYNC == b"\xa5\x5a"
    assert r[2] == 1 and r[3] == 0
    assert r[4:12] == struct.pack("<Q", 0x1122)
    assert r[12:16] == b"\x03\0\0\0"
    assert r[16:19] == b"abc"
    assert r[19:23] == struct.pack("<I", crc32(r[:19]))
    assert len(r) == RECORD_OVERHEAD_BYTES + 3


def test_crc32_is_the_standard_iso_hdlc_check_value():
    assert crc32(b"123456789") == 0xCBF43926


def test_crc32_agrees_with_crcmods_crc32_on_any_bytes():
    import random

    import crcmod.predefined

    reference = crcmod.predefined.mkPredefinedCrcFun("crc-32")
    rnd = random.Random(3)
    for n in (0, 1, 2, 3, 19, 20, 255, 4096, 100_001):
        data = rnd.randbytes(n)
        assert crc32(data) == reference(data)


def test_writer_flushes_each_record_before_returning(tmp_path):
    path = tmp_path / "c.hxcap"
    w = CaptureWriter(path)
    w.write(Direction.RX, b"one")
    # Another reader sees the record while the writer is still open.
    assert [r.data for r in read_capture(path).records] == [b"one"]
    w.write(Direction.RX, b"two")
    assert [r.data for r in read_capture(path).records] == [b"one", b"two"]
    w.close()


def test_writer_times_come_from_its_clock_relative_to_start():
    ticks = iter([1_000, 1_250, 9_000])
    buf = io.BytesIO()
    w = CaptureWriter(buf, clock=lambda: next(ticks), start_unix_ns=0)
    assert w.write(Direction.RX, b"a") == 250
    assert w.write(Direction.RX, b"b") == 8_000
    assert [r.t_ns for r in parse_capture(buf.getvalue()).records] == [250, 8_000]


def test_every_truncation_keeps_every_complete_record_and_reports_the_tail():
    blob = _capture(SAMPLE)
    ends = []
    pos = HEADER_BYTES
    for _d, _t, data in SAMPLE:
        pos += RECORD_OVERHEAD_BYTES + len(data)
        ends.append(pos)
    for cut in range(HEADER_BYTES, len(blob) + 1):
        got = parse_capture(blob[:cut])
        complete = sum(1 for e in ends if e <= cut)
        assert [r.data for r in got.records] == [d for _x, _t, d in SAMPLE[:complete]]
        last_end = ends[complete - 1] if complete else HEADER_BYTES
        if cut == last_end:
            assert got.skipped == []
        else:
            assert len(got.skipped) == 1
            s = got.skipped[0]
            assert (s.offset, s.length) == (last_end, cut - last_end)
            assert "cut off" in s.reason


def test_truncated_header_is_reported_not_raised():
    blob = _capture(SAMPLE)
    got = parse_capture(blob[:20])
    assert got.records == [] and not got.raw
    assert got.skipped[0].length == 20 and "header" in got.skipped[0].reason


def test_every_single_bit_flip_loses_at_most_the_damaged_record():
    blob = _capture(SAMPLE[:3])
    sizes = [RECORD_OVERHEAD_BYTES + len(d) for _x, _t, d in SAMPLE[:3]]
    starts = [HEADER_BYTES + sum(sizes[:i]) for i in range(3)]
    for i in range(len(blob)):
        for bit in (0, 3, 7):
            bad = bytearray(blob)
            bad[i] ^= 1 << bit
            got = parse_capture(bytes(bad))
            datas = [r.data for r in got.records]
            if i < HEADER_BYTES:
                assert datas == [d for _x, _t, d in SAMPLE[:3]]
                assert got.skipped and "header" in got.skipped[0].reason
                continue
            hit = max(k for k in range(3) if starts[k] <= i)
            assert datas == [d for k, (_x, _t, d) in enumerate(SAMPLE[:3]) if k != hit]
            assert len(got.skipped) == 1
            assert got.skipped[0].offset == starts[hit]
            assert got.skipped[0].length == sizes[hit]


def test_garbage_between_records_is_skipped_exactly():
    a = encode_record(Direction.RX, 1, b"first")
    b = encode_record(Direction.RX, 2, b"second")
    junk = b"\xa5\x5a\x00garbage\xa5"
    blob = encode_header(0) + a + junk + b
    got = parse_capture(blob)
    assert [r.data for r in got.records] == [b"first", b"second"]
    assert len(got.skipped) == 1
    assert got.skipped[0].offset == HEADER_BYTES + len(a)
    assert got.skipped[0].length == len(junk)
    assert got.skipped_bytes == len(junk)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400), st.integers(min_value=0, max_value=600))
# Found by hypothesis on a fresh clone: the noise turns the file into an
# emulator capture, whose 16-byte header the accounting below did not know.
@example(noise=EMULATOR_TX_MAGIC, where=0)
def test_arbitrary_damage_never_raises_and_never_invents_records(noise, where):
    blob = bytearray(_capture(SAMPLE))
    where = min(where, len(blob))
    blob[where : where + len(noise)] = noise
    got = parse_capture(bytes(blob))
    if got.raw:  # the noise destroyed the magic: the file is plain serial bytes
        assert [r.data for r in got.records] == [bytes(blob)]
        return
    if blob.startswith(EMULATOR_TX_MAGIC):  # the noise made it the emulator's own capture
        # every byte is the header, a timed data byte, its 8-byte timestamp, or skipped
        timed = sum(len(r.data) for r in got.records)
        assert b"".join(r.data for r in got.records) == bytes(blob[16 : 16 + timed])
        assert 16 + 9 * timed + got.skipped_bytes == len(blob) or got.skipped[0].offset == 0
        return
    originals = {(d, t, x) for d, t, x in SAMPLE}
    for r in got.records:
        # Any record that verifies is either an original or one the noise carried in full.
        assert (r.direction, r.t_ns, r.data) in originals or encode_record(
            r.direction, r.t_ns, r.data
        ) in bytes(noise)
    covered = sum(RECORD_OVERHEAD_BYTES + len(r.data) for r in got.records) + got.skipped_bytes
    assert covered + HEADER_BYTES == len(blob) or got.skipped[:1] and got.skipped[0].offset == 0


def test_bit_flipped_magic_is_still_read_as_a_damaged_capture():
    bad = bytearray(_capture(SAMPLE))
    bad[3] ^= 0x10
    got = parse_capture(bytes(bad))
    assert not got.raw
    assert [r.data for r in got.records] == [d for _x, _t, d in SAMPLE]
    assert "header CRC" in got.skipped[0].reason


def test_plain_serial_bytes_are_a_raw_capture_with_line_rate_times():
    raw = b"#aD" + b"=" * 88 + b"AB\r" + b"#aV==\r"
    got = parse_capture(raw)
    assert got.raw and got.header is None
    chunks = list(timed_chunks(got))
    assert b"".join(c for _t, c in chunks) == raw
    assert [c[-1:] for _t, c in chunks] == [b"\r", b"\r"]
    assert chunks[0][0] == raw_byte_time_ns(93)
    assert chunks[1][0] == raw_byte_time_ns(len(raw) - 1)


def test_raw_byte_time_is_ten_bits_per_byte_at_57600_baud():
    assert raw_byte_time_ns(5760) == 1_000_000_000


def test_timed_chunks_select_one_direction():
    got = parse_capture(_capture(SAMPLE))
    assert [d for _t, d in timed_chunks(got, Direction.TX)] == [SAMPLE[0][2]]
    assert len(list(timed_chunks(got, Direction.RX))) == 4


def test_unreadable_file_is_a_clear_error(tmp_path):
    with pytest.raises(CaptureError, match="cannot read"):
        read_capture(tmp_path / "missing.hxcap")


def test_unknown_version_is_refused_with_its_number():
    head = bytearray(encode_header(0))
    head[8] = 9
    head[28:32] = struct.pack("<I", crc32(bytes(head[:28])))
    with pytest.raises(CaptureError, match="version 9"):
        parse_capture(bytes(head))


def test_the_emulators_own_capture_is_read_with_its_cpu_clock(tmp_path):
    recording = pytest.importorskip("emulator.testbed.flight.recording")
    frames = [b"#aD" + b"=" * 8 + b"AB\r", b"#aV==\r"]
    data = b"".join(frames)
    cycles = [1000 + 3440 * i for i in range(len(data))]  # one byte per 3,440 cycles
    path = tmp_path / "serial_tx.hxraw"
    recording.write_raw_capture(path, data, cycles, 20_000_000)
    got = read_capture(path)
    assert not got.raw and got.skipped == []
    assert [r.data for r in got.records] == frames
    last = [len(frames[0]) - 1, len(data) - 1]
    assert [r.t_ns for r in got.records] == [cycles[i] * 50 for i in last]  # 50 ns per cycle
    # Cut short: the bytes whose timestamps survive are kept, the rest reported.
    blob = path.read_bytes()
    cut = parse_capture(blob[: -8 * 7])
    assert b"".join(r.data for r in cut.records) == data[: len(data) - 7]
    assert "timestamps for" in cut.skipped[0].reason


def test_forged_record_heads_claiming_long_records_do_not_hide_the_next_record():
    # each head claims a record running far past the real one after it: all are
    # rejected by their CRC (checked in one batch, not one long CRC each)
    forged = b"".join(
        struct.pack("<2sBBQI", RECORD_SYNC, 0, 0, 0, 40_000 - 16 * k) for k in range(500)
    )
    real = encode_record(Direction.RX, 5, b"after the forgery")
    blob = _capture(SAMPLE[:1]) + forged + real + bytes(40_000) + real
    got = parse_capture(blob)
    assert [r.data for r in got.records] == [SAMPLE[0][2]] + [b"after the forgery"] * 2
    assert got.skipped[0].offset == HEADER_BYTES + RECORD_OVERHEAD_BYTES + len(SAMPLE[0][2])
    assert got.skipped[0].length == len(forged)
    assert got.skipped[0].reason == "record CRC mismatch"


def test_forged_heads_between_intact_records_cost_one_range_each():
    parts = []
    for k in range(50):
        parts.append(encode_record(Direction.TX, k, b"ok %d" % k))
        parts.append(struct.pack("<2sBBQI", RECORD_SYNC, 1, 0, 0, 100_000))
    blob = _capture([]) + b"".join(parts) + bytes(100_000)
    got = parse_capture(blob)
    assert [r.data for r in got.records][:50] == [b"ok %d" % k for k in range(50)]
    assert [s.length for s in got.skipped[:49]] == [16] * 49


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 700), st.binary(min_size=1, max_size=40)), max_size=6),
    st.lists(st.integers(0, 700), max_size=4),
)
def test_batched_resynchronisation_finds_exactly_what_the_direct_walk_finds(edits, forged):
    import ground_station.capture as cap

    blob = bytearray(_capture(SAMPLE * 3))
    for where, noise in edits:
        blob[where:where] = noise
    for where in forged:  # heads claiming records that run to (or past) the end
        blob[where:where] = struct.pack("<2sBBQI", RECORD_SYNC, 0, 0, 0, len(blob) - where)
    direct = parse_capture(bytes(blob))
    saved = cap._DIRECT_CRC_ALLOWANCE_BYTES
    cap._DIRECT_CRC_ALLOWANCE_BYTES = -(1 << 40)  # no budget: batched from the first failure
    try:
        batched = parse_capture(bytes(blob))
    finally:
        cap._DIRECT_CRC_ALLOWANCE_BYTES = saved
    assert batched.records == direct.records
    assert batched.skipped == direct.skipped

"""The C MK codec on the ATmega1284p (simavr) equals protocol.framing byte for byte.

* the AVR encoder's frames equal ``encode_frame``'s for random payloads,
  addresses, commands and both checksums, and it rejects what Python rejects;
* the AVR streaming decoder accepts exactly the frames the Python decoder
  accepts, with the same counters, for random and mutated streams.

These tests need avr-gcc and simavr; without them they FAIL (not skip) with
the reason, so CI cannot pass without the flash-equivalence check.
"""

from __future__ import annotations

import random
from collections.abc import Iterator

import pytest

from emulator.testbed.avr.build import build_harness
from emulator.testbed.avr.runner import AvrHarness, HarnessRefused, parse_decode_reply
from emulator.testbed.avr.toolchain import ToolchainError
from protocol.framing import CHECKSUMS, FrameDecoder, encode_frame

pytestmark = pytest.mark.avr

LETTERS = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz"


@pytest.fixture(scope="module")
def avr() -> Iterator[AvrHarness]:
    try:
        elf = build_harness()
    except ToolchainError as exc:
        pytest.fail(f"flash-equivalence toolchain unavailable: {exc}", pytrace=False)
    with AvrHarness(elf, max_cycles=10**10) as h:
        yield h


def random_payload(rng: random.Random) -> bytes:
    n = rng.choice([0, 1, 2, 3, 4, 5, 6, rng.randrange(0, 256)])
    kind = rng.random()
    if kind < 0.1:
        return b"\xff" * n
    if kind < 0.2:
        return b"\x00" * n
    return rng.randbytes(n)


@pytest.mark.parametrize("checksum", sorted(CHECKSUMS))
def test_avr_encoder_frames_equal_python_for_random_payloads(avr: AvrHarness, checksum: str):
    rng = random.Random(f"encode-{checksum}")
    cases = [(rng.randrange(26), rng.choice(LETTERS), random_payload(rng)) for _ in range(600)]
    cases += [(0, "a", b""), (25, "Z", b"\xff" * 255), (1, "v", b"\x00"), (6, "b", b"\x01\x02")]
    replies = avr.call_many(avr.encode_request(a, c, p, checksum) for a, c, p in cases)
    for (a, c, p), raw in zip(cases, replies, strict=True):
        assert raw[4:] == encode_frame(a, c, p, checksum), (a, c, p)


@pytest.mark.parametrize(
    "address,command", [(26, "v"), (255, "v"), (1, "1"), (1, "@"), (1, "["), (1, "\r")]
)
def test_avr_encoder_rejects_what_python_rejects(avr: AvrHarness, address: int, command: str):
    with pytest.raises(ValueError):
        encode_frame(address, command, b"x")
    with pytest.raises(HarnessRefused):
        avr.encode(address, command, b"x")


def test_avr_encoder_cycle_count_grows_with_payload(avr: AvrHarness):
    _, short = avr.encode(1, "v", b"")
    _, long = avr.encode(1, "D", bytes(66))
    assert 0 < short < long


def mutate(rng: random.Random, stream: bytearray) -> bytearray:
    """Damage a stream the ways a serial line does (and some it does not)."""
    s = bytearray(stream)
    for _ in range(rng.randrange(0, 6)):
        if not s:
            break
        op = rng.randrange(7)
        i = rng.randrange(len(s))
        if op == 0:
            s[i] ^= 1 << rng.randrange(8)  # bit flip
        elif op == 1:
            del s[i]  # lost byte
        elif op == 2:
            s.insert(i, rng.randrange(256))  # spurious byte
        elif op == 3:
            s.insert(i, 0x23)  # stray '#'
        elif op == 4:
            s.insert(i, 0x0D)  # stray '\r'
        elif op == 5:
            del s[i:]  # cut off
        else:
            s[i] = rng.choice(b"#\r=|a")
    return s


def random_stream(rng: random.Random, checksum: str) -> bytes:
    out = bytearray()
    for _ in range(rng.randrange(1, 8)):
        r = rng.random()
        if r < 0.55:
            out += encode_frame(
                rng.randrange(26), rng.choice(LETTERS), random_payload(rng), checksum
            )
        elif r < 0.7:
            other = "crc16" if checksum == "mk" else "mk"
            out += encode_frame(rng.randrange(26), rng.choice(LETTERS), random_payload(rng), other)
        elif r < 0.85:
            out += rng.randbytes(rng.randrange(1, 40))
        else:  # hand-made shapes: short, odd lengths, bad address or command
            body = bytes([0x23, rng.randrange(256), rng.randrange(256)])
            body += bytes(rng.randrange(0x3D, 0x7D) for _ in range(rng.randrange(0, 9)))
            out += body + bytes(rng.randrange(0x3D, 0x7D) for _ in range(3)) + b"\r"
    return bytes(mutate(rng, out) if rng.random() < 0.7 else out)


def python_bytewise(stream: bytes, checksum: str, max_frame_bytes: int):
    d = FrameDecoder(checksum=checksum, max_frame_bytes=max_frame_bytes)
    frames = [tuple(f) for b in stream for f in d.feed(bytes((b,)))]
    return frames, d.counters.as_dict()


@pytest.mark.parametrize("checksum", sorted(CHECKSUMS))
@pytest.mark.parametrize("max_frame_bytes", [7, 40, 512])
def test_avr_decoder_accepts_exactly_what_python_accepts(
    avr: AvrHarness, checksum: str, max_frame_bytes: int
):
    rng = random.Random(f"decode-{checksum}-{max_frame_bytes}")
    streams = [random_stream(rng, checksum) for _ in range(150)]
    streams = [s[: avr.info.request_max] for s in streams]
    requests: list[tuple[str, bytes]] = []
    for s in streams:
        requests.append(
            ("R", bytes((0 if checksum == "mk" else 1,)) + max_frame_bytes.to_bytes(2, "little"))
        )
        requests.append(("F", s))
    replies = list(avr.call_many(requests))
    accepted = 0
    for s, raw in zip(streams, replies[1::2], strict=True):
        got = parse_decode_reply(raw)
        frames, counters = python_bytewise(s, checksum, max_frame_bytes)
        assert got.frames == frames, s
        assert got.counters == counters, s
        # the frames do not depend on how the stream is chunked
        whole = FrameDecoder(checksum=checksum, max_frame_bytes=max_frame_bytes).feed(s)
        assert [tuple(f) for f in whole] == got.frames
        accepted += len(frames)
    assert accepted > 0  # the generator does produce valid frames


def test_avr_decoder_keeps_state_across_feeds(avr: AvrHarness):
    stream = encode_frame(1, "D", bytes(range(66))) + b"xx" + encode_frame(2, "v", b"", "mk")
    avr.decoder_reset("mk", 512)
    first = avr.decoder_feed(stream[:30])
    second = avr.decoder_feed(stream[30:])
    frames, counters = python_bytewise(stream, "mk", 512)
    assert first.frames + second.frames == frames
    assert second.counters == counters


@pytest.mark.parametrize("checksum,max_frame_bytes", [("mk", 5), ("crc16", 6), ("nope", 512)])
def test_avr_decoder_refuses_bad_configuration_like_python(
    avr: AvrHarness, checksum: str, max_frame_bytes: int
):
    with pytest.raises(ValueError):
        FrameDecoder(checksum=checksum, max_frame_bytes=max_frame_bytes)
    code = {"mk": 0, "crc16": 1}.get(checksum, 7)
    with pytest.raises(HarnessRefused):
        avr.call("R", bytes((code,)) + max_frame_bytes.to_bytes(2, "little"))

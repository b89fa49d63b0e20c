"""The simavr runner and the AVR harness: timing, wire protocol, toolchain checks, build.

Needs avr-gcc and simavr; without them the tests FAIL (not skip) with the
reason, so that CI cannot go green without the flash-equivalence check.
"""

from __future__ import annotations

import re
from collections.abc import Iterator

import pytest

from emulator.testbed.avr import build, toolchain
from emulator.testbed.avr.runner import (
    SYNC_REQUEST,
    AvrHarness,
    HarnessError,
    HarnessRefused,
    frame_request,
)
from emulator.testbed.avr.toolchain import ToolchainError

pytestmark = pytest.mark.avr


@pytest.fixture(scope="module")
def avr() -> Iterator[AvrHarness]:
    try:
        elf = build.build_harness()
    except ToolchainError as exc:
        pytest.fail(f"flash-equivalence toolchain unavailable: {exc}", pytrace=False)
    with AvrHarness(elf, max_cycles=10**10) as h:
        yield h


@pytest.mark.parametrize("which,cycles", [(0, 1000), (1, 100_000), (2, 300_000)])
def test_timer1_counts_known_delays_exactly_including_overflows(avr, which, cycles):
    # __builtin_avr_delay_cycles(N) takes exactly N cycles; 300000 spans 4 overflows
    assert avr.delay_cycles(which) == cycles


def test_info_reports_calibrated_timer_and_buffers(avr):
    assert avr.info.version == 1
    assert 0 < avr.info.overflow_cost_cycles < 100
    assert avr.info.request_max >= 1024


def test_request_with_bad_checksum_is_refused_and_the_link_stays_in_step(avr):
    good = frame_request("T", b"\x00")
    bad = good[:-1] + bytes(((good[-1] + 1) & 0xFF,))
    avr._write(bad)
    with pytest.raises(HarnessRefused, match="bad checksum"):
        avr._read_reply("T")
    assert avr.delay_cycles(0) == 1000


def test_unknown_request_and_bad_argument_are_refused(avr):
    with pytest.raises(HarnessRefused, match="unknown request"):
        avr.call("?")
    with pytest.raises(HarnessRefused, match="bad argument"):
        avr.call("T", b"\x09")
    with pytest.raises(HarnessRefused, match="bad length"):
        avr.call("T", b"")


def test_overlong_request_is_refused_without_losing_sync(avr):
    with pytest.raises(HarnessRefused, match="too long"):
        avr.call("F", bytes(avr.info.request_max + 1))
    assert avr.delay_cycles(0) == 1000


def test_bytes_before_a_request_are_skipped(avr):
    avr._write(b"noise\x00\xff" + frame_request("T", b"\x00"))
    assert int.from_bytes(avr._read_reply("T"), "little") == 1000
    assert SYNC_REQUEST not in b"noise\x00\xff"


def test_pipelined_requests_answer_in_order(avr):
    replies = avr.call_many([("T", bytes((i % 2,))) for i in range(50)])
    assert [int.from_bytes(r, "little") for r in replies] == [1000, 100_000] * 25


def test_missing_tools_are_named_with_the_install_command(monkeypatch):
    monkeypatch.setattr(toolchain.shutil, "which", lambda name: None)
    monkeypatch.setattr(toolchain, "SIMAVR_HEADER_DIRS", ())
    with pytest.raises(ToolchainError) as exc:
        toolchain.find_toolchain()
    msg = str(exc.value)
    for needed in ("avr-gcc", "gcc-avr", "libsimavr-dev", "scripts/setup.sh"):
        assert needed in msg


def test_toolchain_is_installed_on_this_machine():
    # CI must run the flash-equivalence tests for real: a missing tool is a failure
    try:
        toolchain.find_toolchain()
    except ToolchainError as exc:
        pytest.fail(str(exc), pytrace=False)


def test_patch_constants_replaces_one_value_and_refuses_unknown_names():
    header = "#define A (1) /* int16_t: a */\n#define B (2L) /* int32_t: b */\n"
    out = build.patch_constants(header, {"B": -7})
    assert "#define A (1) /* int16_t: a */" in out
    assert re.search(r"#define B\s+\(-7\)", out)
    with pytest.raises(ValueError, match="C"):
        build.patch_constants(header, {"C": 1})


def test_builds_are_cached_by_content():
    first = build.build_harness()
    assert build.build_harness() == first
    assert first.is_relative_to(build.build_root())


def test_a_bad_elf_is_a_clear_error(tmp_path):
    bogus = tmp_path / "not.elf"
    bogus.write_bytes(b"this is no ELF")
    with pytest.raises(HarnessError, match="cannot read ELF"):
        AvrHarness(bogus)

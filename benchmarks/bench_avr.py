"""Throughput of the flash-equivalence run on simavr (pytest-benchmark).

Run: ``python3 -m pytest benchmarks/bench_avr.py --benchmark-enable``.
Reports law steps per wall second through the whole path (Python law,
pipelined USART0 requests, simavr executing the AVR harness) and the
emulated AVR law cycles per wall second, in ``extra_info``.
"""

from __future__ import annotations

import pytest

import firmware.law as law_module
from emulator.testbed.avr import equiv
from emulator.testbed.avr.build import build_harness
from emulator.testbed.avr.runner import AvrHarness
from protocol.framing import encode_frame

VECTORS = 1000


@pytest.fixture(scope="module")
def avr():
    with AvrHarness(build_harness(with_law=True)) as h:
        yield h


def test_bench_law_steps_through_simavr(benchmark, avr):
    law = equiv.Law(law_module)
    cases = equiv.random_cases(law, VECTORS, seed=5)

    def run() -> equiv.EquivReport:
        rep = equiv.EquivReport()
        equiv.compare(law, avr, cases, rep)
        return rep

    rep = benchmark.pedantic(run, rounds=3, iterations=1)
    assert rep.mismatches == 0
    mean_s = benchmark.stats.stats.mean
    benchmark.extra_info["law_steps_per_s"] = round(VECTORS / mean_s)
    benchmark.extra_info["avr_law_cycles_per_s"] = round(VECTORS * rep.cycles_mean / mean_s)


def test_bench_avr_decoder_debug_out_stream(benchmark, avr):
    stream = encode_frame(1, "D", bytes(range(66))) * 20  # 1,860 bytes, under the request limit
    avr.decoder_reset("mk", 512)

    res = benchmark.pedantic(avr.decoder_feed, args=(stream,), rounds=5, iterations=1)
    assert len(res.frames) == 20
    benchmark.extra_info["host_bytes_per_s"] = round(len(stream) / benchmark.stats.stats.mean)
    benchmark.extra_info["avr_cycles_per_byte"] = round(res.cycles / len(stream), 1)

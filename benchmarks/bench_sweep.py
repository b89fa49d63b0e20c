"""Sweep throughput: emulated flight-seconds per wall-second with 1 and with 2 workers.

The same ``RUNS`` runs (hover, dist-x and fail-partial in turn, seeds and +-10 % plant
variation drawn from the sweep seed, each ``SECONDS`` emulated seconds) are flown by
``fcemu sweep``'s driver on a LocalCluster of 1, then of 2 worker processes, each
into a fresh results directory. Throughput = the emulated seconds flown / the wall
time of the whole invocation (cluster start and shutdown included). The figure
depends on the build in use (``accel.status()``) and on what else runs on the
machine; docs/sweeps.md records measured figures with their conditions.

Run: python3 -m pytest benchmarks/bench_sweep.py --benchmark-enable -s
(HEXAMAC_BENCH_SWEEP_RUNS=N, HEXAMAC_BENCH_SWEEP_SECONDS=S to change the size).
"""

from __future__ import annotations

import os
import platform
import sys
from pathlib import Path

import accel
from emulator.testbed.sweep import spec as sp
from emulator.testbed.sweep.driver import run_sweep

RUNS = int(os.environ.get("HEXAMAC_BENCH_SWEEP_RUNS", "8"))
SECONDS = float(os.environ.get("HEXAMAC_BENCH_SWEEP_SECONDS", "18"))


def _spec(tmp: Path) -> sp.SweepSpec:
    f = tmp / "bench.toml"
    f.write_text(
        "[sweep]\n"
        'name = "bench"\n'
        'scenarios = ["hover", "dist-x", "fail-partial"]\n'
        'sampling = "random"\n'
        f"samples = {RUNS}\nseconds = {SECONDS}\nseed = 2026\ntimeout_s = 3600\n"
    )
    return sp.load(f)


def test_bench_sweep_throughput_one_and_two_workers(benchmark, tmp_path):
    spec = _spec(tmp_path)
    results: dict[int, float] = {}

    def both() -> None:
        for n in (1, 2):
            out = run_sweep(spec, tmp_path / f"w{n}-{len(results)}", workers=n, progress=False)
            assert out.flown == RUNS and out.failed == 0
            results[n] = out.throughput

    benchmark.pedantic(both, rounds=1, iterations=1)
    ratio = results[2] / results[1]
    benchmark.extra_info.update(
        runs=RUNS,
        seconds=SECONDS,
        throughput_1=round(results[1], 3),
        throughput_2=round(results[2], 3),
        ratio=round(ratio, 3),
        build=str(accel.status()),
        python=f"{platform.python_version()} ({sys.executable})",
        cpus=os.cpu_count(),
    )
    print(
        f"\nsweep of {RUNS} runs x {SECONDS:g} s: {results[1]:.2f} flight-s/s with 1 worker,"
        f" {results[2]:.2f} with 2 ({ratio:.2f}x); {accel.status()};"
        f" Python {platform.python_version()} ({sys.executable}); {os.cpu_count()} CPUs"
    )
    assert ratio > 1.0

"""Real-time factor of the closed-loop hover in strict mode (target >= 10x on one core).

Strict mode: every interrupt dispatched individually; debug stream on (50 Hz), six
BL-Ctrls on TWI, the plant at its real step, the vision computer at its plan rate.
The figure is emulated seconds / wall seconds of 60 s of the ``hover`` scenario's
trial (plus its boot, arming and take-off), best, median and worst of ``ROUNDS``
flights, on this machine.

The figure is for the build in use (``accel.status()``: the mypyc build of
``docs/accel.md`` when it is up to date, else the interpreted sources); it is
printed and stored in the benchmark's extra_info. For the interpreted figure:
HEXAMAC_INTERPRETED=1 python3 -m pytest benchmarks/bench_flight.py --benchmark-enable -s

Run: OPENBLAS_NUM_THREADS=1 python3 -m pytest benchmarks/bench_flight.py --benchmark-enable -s
Profile: python3 -m cProfile -s cumtime -m emulator fly --scenario hover --strict --quiet
(``docs/flight.md`` says where the time goes).
"""

from __future__ import annotations

import platform
import sys

import pytest

import accel
from emulator.testbed.flight import runner
from emulator.testbed.flight.scenarios import get

backend_mod = pytest.importorskip("emulator.testbed.flight.backend", reason="needs the rig")


ROUNDS = 3
"""Flights per run: the machines are shared, so one flight's wall time can be off by
tens of per cent; the best of three is the figure for an unloaded core, the median
and worst say how noisy the run was."""


def test_bench_hover_strict_real_time_factor(benchmark):
    sc = get("hover")

    def flight() -> dict:
        be = backend_mod.RigBackend(seed=0, sensor_noise=True, strict=True)
        try:
            return runner.fly(be, sc, seed=0).summary
        finally:
            be.close()

    summary = benchmark.pedantic(flight, rounds=ROUNDS, iterations=1)
    st = benchmark.stats.stats
    best = summary["sim_seconds"] / st.min
    median = summary["sim_seconds"] / st.median
    worst = summary["sim_seconds"] / st.max
    benchmark.extra_info["rtf"] = round(best, 2)
    benchmark.extra_info["rtf_median"] = round(median, 2)
    benchmark.extra_info["rtf_worst"] = round(worst, 2)
    benchmark.extra_info["sim_seconds"] = summary["sim_seconds"]
    benchmark.extra_info["build"] = str(accel.status())
    benchmark.extra_info["python"] = f"{platform.python_version()} ({sys.executable})"
    print(
        f"\nhover strict: {summary['sim_seconds']:.1f} emulated s, real-time factor"
        f" {best:.1f}x best, {median:.1f}x median, {worst:.1f}x worst of {ROUNDS} rounds"
        f" ({accel.status()}; Python {platform.python_version()}, {sys.executable})"
    )
    assert summary["sim_seconds"] == pytest.approx(sc.default_seconds)

"""Real-time factor of the firmware runtime on the rig: the FlightCtrl on the ground, serving.

The scenario of ``fcemu run``: plant resting on the ground at its 1 kHz step, ADC
sampling at 10.25 kHz, six BL-Ctrls on TWI every frame, S.Bus frames every 14 ms,
the debug stream subscribed at the line rate (61.9 frames/s). Measured: emulated
seconds / wall seconds of 10 s after boot, strict mode (every interrupt dispatched),
one round. The law runs when linked in (``firmware.law``).

Run: python3 -m pytest benchmarks/bench_firmware.py --benchmark-enable -s
"""

from __future__ import annotations

from emulator.testbed.rig import Rig
from protocol.messages import build_frame

SECONDS = 10.0


def test_bench_rig_on_ground_serving_debug_at_line_rate(benchmark):
    def setup():
        rig = Rig(seed=0)
        rig.run_until(0.8)
        sent = bytearray()
        rig.on_usart0_tx(sent.append)
        rig.usart0_write(build_frame("d", {"interval": 1}, address=1))
        return (rig, sent), {}

    def run(rig: Rig, sent: bytearray) -> None:
        for k in range(1, int(SECONDS / 2) + 1):  # renew before the 4 s lapse
            rig.run_until(0.8 + 2.0 * k)
            rig.usart0_write(build_frame("d", {"interval": 1}, address=1))

    benchmark.pedantic(run, setup=setup, rounds=1, iterations=1)
    rtf = SECONDS / benchmark.stats.stats.mean
    benchmark.extra_info["rtf"] = round(rtf, 2)
    print(f"\nrig on ground, debug at line rate: real-time factor {rtf:.1f}x")

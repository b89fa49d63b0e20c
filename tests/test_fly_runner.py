"""The flight runner's schedule and records, against a scripted stand-in for the rig.

The stand-in keeps the cycle clock and records what the runner asks of it; its
"FlightCtrl" echoes every byte it receives back on TX one frame time later and
its "law" steps at 128 Hz. Real closed-loop flights are in test_fly_closed_loop.py.
"""

from __future__ import annotations

import heapq
import json
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from emulator.testbed.flight import runner
from emulator.testbed.flight.recording import read_raw_capture
from emulator.testbed.flight.scenarios import PlantEventSpec, get
from firmware.law.structs import LawInputs, LawOutputs, LawState
from protocol.framing import FrameDecoder
from protocol.messages import parse_frame

F_CPU = 20_000_000
BYTE_CYCLES = 3440


class FakeBackend:
    f_cpu = F_CPU

    def __init__(self) -> None:
        self._now = 0
        self._heap: list[tuple[int, int, Callable[[int], None]]] = []
        self._seq = 0
        self.rx = bytearray()
        self.tx_sinks: list[Callable[[int], None]] = []
        self.law_hooks: list[Callable[..., None]] = []
        self.rc: list[tuple[int, Any]] = []
        self.events: list[tuple[PlantEventSpec, float]] = []
        self._tx_free = 0
        self.schedule(F_CPU // 128, self._law)

    @property
    def cycles(self) -> int:
        return self._now

    def schedule(self, cycle: int, fn: Callable[[int], None]) -> None:
        self._seq += 1
        heapq.heappush(self._heap, (max(cycle, self._now), self._seq, fn))

    def run_until(self, cycle: int) -> None:
        while self._heap and self._heap[0][0] <= cycle:
            c, s, fn = heapq.heappop(self._heap)
            self._now = c
            fn(s)
        self._now = cycle

    def usart0_write(self, data: bytes) -> None:
        self.rx += data
        for byte in data:  # echo, one byte time apart
            self._tx_free = max(self._tx_free, self._now) + BYTE_CYCLES
            self.schedule(self._tx_free, lambda _s, b=byte: [f(b) for f in self.tx_sinks])

    def on_usart0_tx(self, fn: Callable[[int], None]) -> None:
        self.tx_sinks.append(fn)

    def set_stick_source(self, source) -> None:
        self.rc.append((self._now, source))

    def on_law_step(self, fn: Callable[..., None]) -> None:
        self.law_hooks.append(fn)

    def _law(self, _s: int) -> None:
        k = self._now // (F_CPU // 128)
        out = LawOutputs(motor1=k % 256, phi_q12=4096 // 2)
        for f in self.law_hooks:
            f(self._now, LawInputs(stick_throttle=k % 1000), LawState(), out, LawState())
        self.schedule(self._now + F_CPU // 128, self._law)

    def schedule_plant_event(self, spec: PlantEventSpec, t_abs_s: float) -> None:
        self.events.append((spec, t_abs_s))

    def truth(self) -> dict[str, Any]:
        t = self._now / F_CPU
        return {
            "pos": (0.01 * t, 0.0, -1.0),
            "vel": (0.01, 0.0, 0.0),
            "euler": (0.0, 0.0, 0.0),
            "rates": (0.0, 0.0, 0.0),
            "rotor": (500.0,) * 6,
        }

    def fc_mode(self) -> int:
        return 2

    def plant_crashed(self) -> bool:
        return False

    def counters(self) -> tuple[int, int, float]:
        return (0, 40000, 0.1)


@pytest.fixture(scope="module")
def flown():
    b = FakeBackend()
    res = runner.fly(b, get("transit-fast"), seconds=16.0, seed=3)
    return b, res


def test_vision_frames_arrive_at_the_plan_rate_with_the_target(flown):
    b, res = flown
    frames = [parse_frame(f) for f in FrameDecoder().feed(bytes(b.rx))]
    vis = [m for m in frames if m.command == "b"]
    plan = get("transit-fast").vision
    assert len(vis) == pytest.approx(16.0 * plan.rate_hz, abs=1)
    assert [m.sequence for m in vis[:300]] == [k & 0xFF for k in range(300)]
    tgt = [m for m in vis if m.flags & 0x08]
    assert tgt, "the hold point is captured before the trial"
    assert res.summary["vision_frames"] == len(vis)


def test_debug_stream_is_subscribed_and_renewed_within_its_lapse(flown):
    b, _ = flown
    frames = [parse_frame(f) for f in FrameDecoder().feed(bytes(b.rx))]
    subs = [m for m in frames if m.command == "d"]
    *during, cancel = subs  # after the flight: cancelled, then the labels asked for
    assert during and all(m.interval == runner.DEBUG_INTERVAL_10MS for m in during)
    assert len(during) >= 16.0 / 4.0
    assert cancel.interval == 0
    after = frames[frames.index(cancel) + 1 :]
    assert [m.index for m in after if m.command == "a"] == list(range(32))
    assert not any(m.command == "a" for m in frames[: frames.index(cancel)])


def test_transit_speeds_go_over_the_link_after_engaging_and_are_resent_until_confirmed(
    flown,
):
    b, _ = flown  # the fake echoes what it receives, so no 'N' ever confirms the speeds
    frames = [parse_frame(f) for f in FrameDecoder().feed(bytes(b.rx))]
    first_engaged = next(i for i, m in enumerate(frames) if m.command == "b" and m.flags & 1)
    nav = [i for i, m in enumerate(frames) if m.command == "n"]
    assert nav and nav[0] == first_engaged + 1  # right behind the first engaged 'b'
    assert all((frames[i].transit_xy_mm_s, frames[i].transit_z_mm_s) == (2850, 1000) for i in nav)
    plan = get("transit-fast").vision
    between = [
        sum(1 for m in frames[a:c] if m.command == "b")
        for a, c in zip(nav[:-1], nav[1:], strict=True)
    ]
    assert between and all(n == round(0.5 * plan.rate_hz) for n in between)  # every 0.5 s


def test_pilot_is_handed_to_the_rig(flown):
    b, _ = flown
    assert len(b.rc) == 1
    src = b.rc[0][1]
    arm = get("transit-fast").pilot.label_times()["arm"]
    assert src.channels_at_cycle(round((arm + 0.5) * F_CPU))[3] == -1000  # yaw full left


def test_plant_events_are_placed_relative_to_the_trial_start():
    b = FakeBackend()
    sc = get("fail-partial")
    runner.fly(b, sc, seconds=1.0)
    assert len(b.events) == 5
    assert all(t == pytest.approx(sc.trial_start_s + 1.0) for _, t in b.events)


def test_records_are_written_and_consistent(flown, tmp_path):
    b, res = flown
    files = runner.write_result(res, tmp_path, plot=True)
    s = json.loads(files["summary"].read_text())
    for key in (
        "sim_seconds", "wall_seconds", "rtf", "max_tilt_deg", "max_position_error_m",
        "crashed", "overruns", "main_loop_max_cycles", "handler_load", "settling_s",
    ):  # fmt: skip
        assert key in s
    assert s["sim_seconds"] == 16.0
    cap = read_raw_capture(files["serial"])
    assert cap.data == bytes(b.rx[: len(cap.data)]) and len(cap.data) > 0
    with np.load(files["trajectory"]) as z:
        assert len(z["t_s"]) == pytest.approx(16.0 * runner.SAMPLE_HZ, abs=1)
        assert np.allclose(z["est_euler_rad"][-1, 0], 0.5)
    with np.load(files["law_trace"]) as z:
        assert len(z["cycle"]) == len(res.law_trace) == 16 * 128
    assert files["figure"].stat().st_size > 0


def test_same_scenario_same_bytes_on_a_deterministic_backend(tmp_path):
    digests = []
    for k in range(2):
        res = runner.fly(FakeBackend(), get("hover"), seconds=3.0)
        runner.write_result(res, tmp_path / str(k))
        digests.append(res.summary["serial_sha256"])
    assert digests[0] == digests[1]


def test_a_non_positive_length_is_refused():
    with pytest.raises(ValueError, match="positive"):
        runner.fly(FakeBackend(), get("hover"), seconds=0.0)

"""Performance work changed no emulated bit: pinned digests of a flight and of the core load.

The digests below were measured on the code *before* the strict-mode speed-ups
(commit d015e71, law cost 34,943 cycles): ``fcemu fly --scenario hover --seconds 18
--seed 3`` (the equivalent in-process call is ``_flight_digests``; the law's cost, which
the flash-equivalence work re-measures, is held at its value then) and one emulated second of
``emulator/testbed/testprog.py`` on the board (``_core_digest``). Each optimisation of the
emulator, firmware runtime or plant hot paths must leave them unchanged: they cover
the serial capture (every byte and its cycle), the trajectory (truth and estimates,
128 samples/s) and the law trace (every integer input, state and output), and for
the core every vector's dispatch count and cycles, busy/sleep time and the USART0
bytes with their cycles.

A deliberate change of emulated behaviour (a cost, a rate, an order, what the
firmware computes, the plant model) must update these values in the same commit,
with the reason in the commit message; a pure speed-up must never need to.

Re-pinned on 18 December 2026 (branch faithful, issue 18): every handler and most
main-loop steps now charge cycles measured on simavr, three handlers were shortened,
the ADC follows the datasheet's auto-trigger timing and the wake-up penalty applies
only in real sleep. The law's cost is still held at 34,943 cycles.

Re-pinned (issue 16, branch ftcwire): ``LawOutputs`` gained ``w2_q4_1..6`` (the law
trace's columns; alone it leaves the serial and trajectory digests as they were,
checked at b21aa74), and the settings block became version 2 (36 bytes: the EEPROM
image the firmware reads at boot and writes back to a blank EEPROM grows from 26 to 39
bytes, which shifts the main loop's timing in the first frames and so the sensor
sampling, the debug stream and the trajectory by LSBs). The core digest is unchanged.

Re-pinned once more when both landed together on main (18 December 2026): the
measured costs and chip timing of the first, the version-2 settings block and
``w2`` of the second, and the law's cost regenerated for ``law.c`` with ``w2``.

Serial digest re-pinned (issue 19, branch plots19): after the last sample the runner
cancels the debug subscription and asks for the 32 debug labels, so the capture gains
the firmware's 'A' answers (and one DebugOut already on its way) after the flight's
last byte. The capture up to the old end is byte and cycle identical (checked), and
the trajectory and law-trace digests are unchanged.

Re-pinned (issue 19, branch gains19): the law's 27 gains became settings (block version
3, 27 more bytes: the EEPROM image read at boot and written back to a blank EEPROM grows
from 39 to 66 bytes) and applying settings at boot now charges the gain table
(``costs.COST_LAW_SET_GAINS``, 18,122 cycles). Both shift the main loop's timing in the
first frames, so the sensor sampling and with it all three digests. The law itself
computes the same integers with every gain at 100 %: main at 0fc6a84 with only this
branch's law files (step.py reading its gain table, structs.py, laws.py,
firmware/law/__init__.py) gives all three old digests unchanged (checked).

Re-pinned once more (18 December 2026, the merge of the battery limit, the BL-Ctrl
parameter read-back and step 4's vision logic in its C twin with the gain settings):
step 4's measured cost moved from 267 to 606 cycles and the TWI handler paths by 1-2
cycles, which shift every frame's timing (sensor sampling, the debug stream) by LSBs;
the hover's firmware logic is unchanged (no battery limit, no vision flight in it). The
core digest is unchanged.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from emulator.chip.mcu import Mcu
from emulator.devices.board import FlightCtrlBoard
from emulator.devices.rc import ScriptedSticks
from emulator.testbed.flight import runner
from emulator.testbed.flight.recording import file_digest
from emulator.testbed.flight.scenarios import get
from emulator.testbed.testprog import make_entry
from firmware import costs as fw_costs

backend = pytest.importorskip("emulator.testbed.flight.backend")

FLIGHT_SECONDS = 18.0
"""Boot, calibration, arming, take-off and the first 2 s of the hover trial."""
FLIGHT_SEED = 3

PINNED_COST_STEP5_ESTIMATE = 0
PINNED_COST_STEP6_LAW = 34_943
"""``firmware/cycle_costs_measured.py`` at d015e71 (CPU cycles), when the digests were taken."""
PINNED_SERIAL_SHA256 = "64bc46c6f180cbb585792bf04f185b0036ea6b0410c433bb34762414313b1082"
PINNED_TRAJECTORY_SHA256 = "1529beb48f10656693bb460406d781a3a8f88b133b70f91dd6064361663b54b7"
PINNED_LAW_TRACE_SHA256 = "5c8ece3682f65c3310858c2f3ebf81a6604d73b0802d54a7dc98bad59864c9fa"
PINNED_CORE_SHA256 = "5e412a156e224a94f2e846325ccf858bb69596689969b6c2d0efe54f7275f154"


NEW_TRAJECTORY_COLUMNS = ("rotor_effectiveness_true",)
"""Columns added to trajectory.npz after the pin (issue 16): left out of the digest, so
the pin still covers every byte of every column it was taken over; the test checks
them on their own."""


def _npz_digest(path: Path, skip: tuple[str, ...] = ()) -> str:
    """SHA-256 over every array's name, dtype and bytes (the zip container has timestamps),
    except the arrays named in ``skip``."""
    h = hashlib.sha256()
    with np.load(path) as z:
        for name in sorted(n for n in z.files if n not in skip):
            a = z[name]
            h.update(name.encode())
            h.update(str(a.dtype).encode())
            h.update(str(a.shape).encode())
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _flight_digests(out_dir: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[str, str, str]:
    # The law's cost comes from the AVR measurement table, which the flash-equivalence
    # work regenerates whenever the C twin changes (a deliberate change of emulated
    # timing owned elsewhere); pin it to the value the digests were measured with, so
    # that this test sees only the emulator, the firmware runtime and the plant.
    monkeypatch.setattr(fw_costs, "COST_STEP5_ESTIMATE", PINNED_COST_STEP5_ESTIMATE)
    monkeypatch.setattr(fw_costs, "COST_STEP6_LAW", PINNED_COST_STEP6_LAW)
    # The hover as the digests were measured: position hold engaged 12 s after reset.
    # Issue 19's settled hover moved the trial start from 16 to 18 s and the engagement
    # from 4 to 6 s before it, which keeps that instant and every stick of the first
    # FLIGHT_SECONDS, so the digests still pin the same flight (asserted here).
    sc = get("hover")
    assert sc.vision is not None and sc.trial_start_s + sc.vision.hold_s == 12.0
    be = backend.RigBackend(seed=FLIGHT_SEED, sensor_noise=sc.sensor_noise, strict=True)
    try:
        res = runner.fly(be, sc, seconds=FLIGHT_SECONDS, seed=FLIGHT_SEED)
        # a normal flight never meets the BL-Ctrls' command timeout (512 ms): none stopped
        # its motor, and each motor, flying, runs on the byte the firmware wrote last
        motors = be.rig.blctrl
        assert [b.timeouts for b in motors] == [0] * 6
        assert [b.command for b in motors] == [b.setpoint for b in motors]
        assert min(b.command for b in motors) > 0
    finally:
        be.close()
    files = runner.write_result(res, out_dir)
    with np.load(files["trajectory"]) as z:  # a hover: every rotor fully effective throughout
        assert np.all(z["rotor_effectiveness_true"] == 1.0)
    return (
        file_digest(files["serial"]),
        _npz_digest(files["trajectory"], skip=NEW_TRAJECTORY_COLUMNS),
        _npz_digest(files["law_trace"]),
    )


def _core_digest(use_wake_on: bool) -> str:
    m = Mcu()
    board = FlightCtrlBoard(m, sticks=ScriptedSticks(), rc="sbus")
    board.adc_source = lambda ch, _c: 0.3 * ch
    tx = bytearray()
    m.usart0.tx_sinks.append(lambda b: tx.extend(bytes([b]) + m.cycles.to_bytes(8, "little")))
    entry, st = make_entry(use_wake_on=use_wake_on)
    m.boot(entry)
    m.run_seconds(1.0)
    state = (
        m.cycles,
        list(m.stats.count),
        list(m.stats.cycles),
        m.stats.main_busy_cycles,
        m.stats.sleep_cycles,
        st,
    )
    return hashlib.sha256(repr(state).encode() + bytes(tx)).hexdigest()


def test_hover_flight_capture_trajectory_and_law_trace_match_the_pre_optimisation_digests(
    tmp_path, monkeypatch
):
    serial, traj, law = _flight_digests(tmp_path / "f", monkeypatch)
    assert serial == PINNED_SERIAL_SHA256
    assert traj == PINNED_TRAJECTORY_SHA256
    assert law == PINNED_LAW_TRACE_SHA256


@pytest.mark.parametrize("use_wake_on", [False, True])
def test_core_under_the_flightctrl_load_matches_the_pre_optimisation_digest(use_wake_on):
    assert _core_digest(use_wake_on) == PINNED_CORE_SHA256


def test_plant_one_channel_read_equals_the_tuple_entry_and_draws_the_same_noise():
    """``sensor_volts_channel`` (the rig's ADC source) is ``sensor_volts(t)[k]`` bit for bit."""
    import plant
    from plant.params import HEXA_XL

    a = plant.Hexacopter(HEXA_XL, seed=11, initial_position_m=(0.0, 0.0, -2.0))
    b = plant.Hexacopter(HEXA_XL, seed=11, initial_position_m=(0.0, 0.0, -2.0))
    for h in (a, b):
        h.set_motor_setpoints([120, 130, 110, 125, 140, 105])
        h.set_pressure_bias(1.2, 0.4)
    k = 0
    for step in range(400):  # 4,400 reads: past a noise block (4,096 samples) refill
        for j in range(11):
            t_s = a.time_s + j * 0.9e-4
            ch = k % 8
            k += 1
            assert a.sensor_volts_channel(ch, t_s) == b.sensor_volts(t_s)[ch], (step, ch)
        a.step()
        b.step()
    assert a._ni == b._ni and a._noise == b._noise


def test_dropping_cancelled_events_leaves_the_order_of_the_others_unchanged():
    """``Mcu.drop_events`` (the timers' batch removal of replaced events) is unobservable."""
    import random

    def run(drop: bool) -> list[tuple[int, int]]:
        rng = random.Random(7)
        m = Mcu()
        seen: list[tuple[int, int]] = []
        live: set[int] = set()

        def cb(seq: int) -> None:
            if seq in live:
                seen.append((m.cycles, seq))

        seqs = [m.schedule(rng.randrange(0, 500), cb) for _ in range(400)]  # many ties
        cancelled = set(rng.sample(seqs, 250))
        live.update(s for s in seqs if s not in cancelled)
        if drop:
            m.drop_events(cancelled)
            assert len(m._heap) == 150
        m.run_until(1_000)
        return seen

    kept = run(False)
    assert len(kept) == 150
    assert run(True) == kept

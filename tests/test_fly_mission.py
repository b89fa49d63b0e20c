"""Vision-commanded flight in the closed loop: take-off, touchdown, take-off again, fallback.

One flight on the full rig (firmware, board, plant) with the vision computer in memory
(PTAM model, EKF) flying a short mission: one landing site visited twice, so two
vision-commanded take-offs and two landings with the throttle stick closed all along.
On the way two kinds of vision loss: the tracker losing the map for 1 s during the
first climb (the vision computer sends 'b' without a valid position), and the serial
link to the FlightCtrl cut for 0.8 s in the first hover over the site (the
FlightCtrl's stale timeout). About 36 s of emulated time.
"""

from __future__ import annotations

import numpy as np
import pytest

from emulator.testbed.flight import runner
from emulator.testbed.flight.scenarios import MISSION_LEG_S, mission_scenario
from emulator.testbed.rig import F_CPU
from firmware import mk_serial
from firmware import modes as fw_modes
from protocol.framing import FrameDecoder
from protocol.messages import parse_frame
from vision.mission import Mission, Site

backend = pytest.importorskip("emulator.testbed.flight.backend")

SITE = Site("A", 1.0, 0.5)
MISSION = Mission(sites=(SITE,), repeats=2, name="two-landings", settle_s=2.0)
TAKEOFF_S = 5.55
"""The first vision-commanded take-off, s after reset (the motors have run for 1 s)."""
SECONDS = TAKEOFF_S + 2 * MISSION_LEG_S
"""Two legs at the time a mission allows per landing (the circuit's legs took 10.3-16.8 s;
this flight's second leg took 7.1 s at main 0fc6a84 and 9.7 s after step 4's cost moved
from 267 to 606 cycles: the budget is the scenario's, not the last run's)."""
LINK_CUT_AFTER_S = 0.6
LINK_CUT_FOR_S = 0.8
"""The serial link to the FlightCtrl is cut ``LINK_CUT_AFTER_S`` after the vehicle first
comes within 5 cm of the site (truth), for ``LINK_CUT_FOR_S``: in the hover there."""
TRACK_LOSS_S = (-0.2, 0.8)
"""Tracking lost, s after the trial start (6.0 s): during the first climb (take-off at
5.55 s, when the motors have run for 1 s)."""
MODE_GROUND, MODE_ALT_HOLD, MODE_POSITION = 1, 3, 4
LINE_S_PER_BYTE = 10 / 58140


class _Cable:
    """The backend with its serial input (``usart0_write``) passed through ``write``: the
    flight writes to this wire, everything else is the backend's own. (The compiled
    ``RigBackend`` is a native class whose methods cannot be replaced on an instance.)"""

    def __init__(self, be: object, write: object) -> None:
        self._be = be
        self.usart0_write = write

    def __getattr__(self, name: str) -> object:
        return getattr(self._be, name)


@pytest.fixture(scope="module")
def flown():
    sc = mission_scenario(MISSION, "two-landings", "one site, two landings")
    be = backend.RigBackend(seed=0)
    writes: list[tuple[float, bytes]] = []
    write = be.usart0_write
    cut: list[float] = []

    def link(data: bytes) -> None:  # the cable from the vision computer
        t = be.cycles / be.f_cpu
        if not cut:
            pos = be.truth()["pos"]
            if np.hypot(pos[0] - SITE.north_m, pos[1] - SITE.east_m) < 0.05:
                cut.append(t + LINK_CUT_AFTER_S)
                cut.append(t + LINK_CUT_AFTER_S + LINK_CUT_FOR_S)
        if cut and cut[0] <= t < cut[1]:
            return
        writes.append((t, bytes(data)))
        write(data)

    cable = _Cable(be, link)
    boot_errors: list[int] = []

    def progress(t: float) -> None:  # the serial errors once the main loop runs (1 s)
        if t >= 1.0 and not boot_errors:
            boot_errors.append(be.rig.fw.serial.errors())

    try:
        res = runner.fly(
            cable, sc, seconds=SECONDS, seed=0, vision_outages=(TRACK_LOSS_S,), progress=progress
        )
        log = be.rig.log_lines()
        serial = dict(be.serial_counters())
        serial["boot_errors"] = boot_errors[0]
    finally:
        be.close()
    tr = res.law_trace.arrays()
    tr["t"] = tr["cycle"] / be.f_cpu
    return res, tr, writes, log, serial, (cut[0], cut[1])


def test_mission_lands_twice_within_0_2_m_and_takes_off_again_within_2_s(flown):
    res, *_ = flown
    s = res.summary
    assert s["mission_done"] and s["landings"] == 2 == s["landings_planned"]
    assert max(s["touchdown_errors_m"]) < 0.20
    assert len(s["takeoff_delays_s"]) == 1 and 0 < s["takeoff_delays_s"][0] <= 2.0
    assert not s["crashed"] and s["overruns"] == 0


def test_take_off_is_commanded_by_vision_with_the_throttle_stick_closed(flown):
    res, tr, _, log, _, _ = flown
    assert all(k.sticks.throttle == 0 for k in res.scenario.pilot.keyframes)  # closed throughout
    own = tr["LawOutputs.mode"] != MODE_ALT_HOLD  # (the fallback's altitude hold: mid stick)
    assert np.all(tr["LawInputs.stick_throttle"][own] == 0)
    takeoffs = [t for t, m in log if m == "vision take-off"]
    assert len(takeoffs) == 2
    # airborne (in_air) from the frame after each take-off request, position mode at once
    for t0 in takeoffs:
        k = np.searchsorted(tr["t"], t0)
        assert tr["LawInputs.in_air"][k + 1] == 1 and tr["LawOutputs.mode"][k + 1] == 4


def test_on_the_ground_after_a_vision_touchdown_motors_idle_and_integrators_held(flown):
    res, tr, _, log, _, _ = flown
    s = res.summary
    states = s["mission_states"]
    grounds = [t for t, st in states if st == "ground"]
    ends = [t for t, st in states if st in ("takeoff", "done") and t > grounds[0]]
    touch = [t for t, m in log if m.startswith("touchdown detected")]
    assert len(touch) == 2
    for t_td, t_end in zip(touch, ends[: len(touch)], strict=True):
        on = (tr["t"] > t_td + 0.01) & (tr["t"] < min(t_end, SECONDS))
        assert on.sum() > 20
        assert np.all(tr["LawInputs.in_air"][on] == 0)
        assert np.all(tr["LawOutputs.mode"][on] == MODE_GROUND)
        assert np.all(tr["LawOutputs.cmd_az_q8"][on] == 0)  # no collective: idle
        motors = np.stack([tr[f"LawOutputs.motor{i}"][on] for i in range(1, 7)])
        # the idle floor, plus what the attitude loop still asks for on the ground
        assert np.median(motors) <= 1.5 * motors.min()
        for name in ("int_roll", "int_pitch", "int_yaw", "int_z"):
            assert np.all(tr[f"LawOutputs.{name}"][on] == 0), name
    answers = [parse_frame(f) for f in FrameDecoder().feed(bytes(res.tx_bytes))]
    landed = [m for m in answers if m.command == "E" and m.requests & 64]
    assert landed  # 'E' bit 6: landed by vision


def test_link_cut_reverts_to_attitude_and_altitude_hold_within_one_frame_of_the_timeout(flown):
    res, tr, writes, log, _, link_cut = flown
    last_b = max(t + len(d) * LINE_S_PER_BYTE for t, d in writes if t < link_cut[0] and b"#bb" in d)
    after = tr["t"] > last_b
    fb = tr["t"][after & (tr["LawOutputs.mode"] == MODE_ALT_HOLD)][0]
    timeout = mk_serial.VISION_STALE_MS / 1000.0
    frame = 1 / 128
    # stopwatch started at the next step 1 (<= 1 frame), then within one frame of 500 ms
    assert timeout <= fb - last_b <= timeout + 2 * frame + 0.002
    cut = (tr["t"] > fb) & (tr["t"] < link_cut[1])
    assert np.all(tr["LawOutputs.mode"][cut] == MODE_ALT_HOLD)
    assert np.all(tr["LawInputs.alt_hold"][cut] == 1)
    assert np.all(tr["LawInputs.stick_throttle"][cut] == 500)  # mid stick: hold the height
    z = res.trajectory["pos_ned_m"][:, 2]
    t = res.trajectory["t_s"]
    held = (t > fb) & (t < link_cut[1])
    assert np.ptp(z[held]) < 0.3  # the height is held on the barometer
    back = tr["t"][(tr["t"] > link_cut[1]) & (tr["LawOutputs.mode"] == MODE_POSITION)][0]
    assert back - link_cut[1] < 0.1  # the next 'b' resumes position control
    assert any("vision lost in flight" in m for _, m in log)


def test_tracking_loss_is_reported_as_fallback_and_the_mission_resumes(flown):
    res, tr, _, log, _, _ = flown
    t0 = res.scenario.trial_start_s
    lo, hi = t0 + TRACK_LOSS_S[0], t0 + TRACK_LOSS_S[1]
    win = (tr["t"] > lo) & (tr["t"] < hi + 0.2)
    assert np.any(tr["LawOutputs.mode"][win] == MODE_ALT_HOLD)
    answers = [parse_frame(f) for f in FrameDecoder().feed(bytes(res.tx_bytes))]
    assert any(m.command == "E" and m.requests & 32 for m in answers)  # bit 5: fallback
    assert res.summary["mission_done"]


def test_no_serial_errors_after_boot(flown):
    res, _, _, _, serial, _ = flown
    assert serial["answers_dropped"] == 0 and serial["rx_overruns"] == 0
    # the 'b' frames of the first 0.7 s meet a FlightCtrl that is still initialising;
    # from the main loop on nothing is dropped
    assert serial["serial_errors"] == serial["boot_errors"]
    assert res.summary["serial_load"]["to_fc"] < 0.8 and res.summary["serial_load"]["from_fc"] < 0.8


def test_touchdown_rule_constants_fit_the_landing_convention():
    assert fw_modes.LAND_BELOW_MM > fw_modes.TOUCHDOWN_DEPTH_MM
    from vision.mission import LAND_BELOW_M

    assert round(LAND_BELOW_M * 1000) == fw_modes.LAND_BELOW_MM


@pytest.mark.slow
def test_long_vision_loss_in_a_hover_lands_by_the_rule_and_the_mission_climbs_again():
    """Tracking lost for 14 s in the hover over the site: altitude hold, then after
    ``FALLBACK_LAND_MS`` the descent, a touchdown found on the barometer, motors idle;
    when the tracker is back the mission climbs where the vehicle stands. About 28 s.

    Without vision the FlightCtrl has no position reference (docs/vision.md, "Vision
    lost"): the vehicle drifts at the speed it had for the 14 s, so whether the touchdown
    tips the airframe (a sideways speed over 0.63 m/s) depends on that drift, which any
    change of the emulated timing moves (0.41 m/s at f7b983e, 1.02 m/s after the gain
    settings merged). The only crash allowed is that sideways touchdown."""
    mission = Mission(sites=(SITE,), repeats=1, name="long-loss", settle_s=3.0)
    sc = mission_scenario(mission, "long-loss", "vision lost in the hover")
    loss = (3.8, 17.8)  # s after the trial start (6.0 s): from the hover over the site
    be = backend.RigBackend(seed=0)
    try:
        res = runner.fly(be, sc, seconds=28.0, seed=0, vision_outages=(loss,))
        log = be.rig.log_lines()
    finally:
        be.close()
    t0 = sc.trial_start_s
    lost = next(t for t, m in log if m.startswith("vision lost in flight"))
    sink = next(t for t, m in log if m.startswith("vision lost for 5 s"))
    touch = next(t for t, m in log if m.startswith("touchdown detected"))
    again = [t for t, m in log if m == "vision take-off"][1]
    assert t0 + loss[0] < lost < t0 + loss[0] + 0.5  # 0.3 s without a pose, + latency
    assert sink - lost == pytest.approx(fw_modes.FALLBACK_LAND_MS / 1000, abs=0.02)
    assert sink < touch < t0 + loss[1]  # landed on the barometer alone
    assert touch > again - 10 and again > t0 + loss[1]  # climbs once the tracker is back
    crash = res.summary["crash"]
    assert crash is None or "sideways" in crash["cause"], crash  # the drift's, see above
    (td, *_) = res.summary["touchdowns"]
    assert td["vertical_m_s"] < 0.5  # the rule's descent at 0.25 m/s, not a fall
    tr = res.law_trace.arrays()
    t = tr["cycle"] / F_CPU
    idle = (t > touch + 0.01) & (t < again)
    assert idle.sum() > 100 and np.all(tr["LawOutputs.cmd_az_q8"][idle] == 0)
    assert any(st == "takeoff" and ts > t0 + loss[1] for ts, st in res.summary["mission_states"])

"""Closed-loop flights on the full rig: hover quality, disturbance recovery, propeller loss,
and the integer law against its float reference over the flown traces.

Slow: each flight emulates 20-75 s of firmware, board and plant in strict mode. One flight
per module-scoped fixture serves several assertions. Measured figures are printed (-s) and
quoted in docs/flight.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from emulator.testbed.flight import runner
from emulator.testbed.flight.scenarios import SCENARIOS, get
from emulator.testbed.flight.summary import (
    CRASH_IMPACT_M_S,
    CRASH_TOUCHDOWN_HORIZONTAL_M_S,
    format_summary,
)

backend = pytest.importorskip("emulator.testbed.flight.backend")

pytestmark = pytest.mark.slow

AIRBORNE_M = 0.5
"""Height above the resting height that counts as flying, m (a copter that never took off
would trivially keep level)."""


PRE_EVENT_SPEED_M_S = 0.05
"""A settled hover moves less than this horizontally, m/s (it would take 2 s to cross the
0.1 m position band; measured 0.028 m/s on dist-roll, seed 0, against 0.3 m/s while the
position hold was still capturing its point)."""
PRE_EVENT_TILT_DEG = 0.5
"""...and tilts less than this, deg (measured 0.19 deg; 3.3 deg during the capture)."""


def _fly(name: str, seconds: float | None = None, seed: int = 0) -> runner.FlightResult:
    be = backend.RigBackend(seed=seed)
    try:
        res = runner.fly(be, get(name), seconds=seconds, seed=seed)
    finally:
        be.close()
    res.summary["crash_reason"] = be.crash_reason()
    print("\n" + format_summary(res.summary))
    return res


def _height_m(res: runner.FlightResult) -> np.ndarray:
    pos = res.trajectory["pos_ned_m"]
    return pos[0, 2] - pos[:, 2]


def _trial(res: runner.FlightResult) -> np.ndarray:
    return res.trajectory["t_s"] >= res.scenario.trial_start_s


@pytest.fixture(scope="module")
def hover() -> runner.FlightResult:
    return _fly("hover")


@pytest.fixture(scope="module")
def transit() -> runner.FlightResult:
    return _fly("transit-fast")


@pytest.fixture(scope="module")
def prop1_loss(tmp_path_factory) -> tuple[runner.FlightResult, dict]:
    res = _fly("fail-prop1")
    files = runner.write_result(res, tmp_path_factory.mktemp("fail-prop1"), plot=True)
    return res, files


def test_hover_60_s_with_noise_stays_level_at_altitude_without_overruns(hover):
    s = hover.summary
    win = _trial(hover)
    assert win.sum() >= 60 * runner.SAMPLE_HZ
    assert np.all(_height_m(hover)[win] > AIRBORNE_M), "the copter must be flying the whole trial"
    assert not s["crashed"], s.get("crash_reason")
    assert s["max_tilt_deg"] <= 2.0
    assert s["max_altitude_error_m"] <= 0.2
    assert s["overruns"] == 0


@pytest.mark.parametrize(
    "name",
    [n for n, sc in SCENARIOS.items() if n.startswith("dist-") and sc.expect_stable],
)
def test_disturbance_trial_settles_back_into_its_bands(name):
    sc = get(name)
    res = _fly(name)
    s = res.summary
    t = res.trajectory["t_s"]
    at_event = int(np.searchsorted(t, sc.trial_start_s + sc.events[0].t_s))
    assert _height_m(res)[at_event] > AIRBORNE_M, "the trial must start from hover"
    # ... from a settled hover: the position hold's capture transient (engaged 6 s before
    # the trial, 2 s after the pilot centres the throttle) is over before the trial starts,
    # so the pre-event second shows hover noise, not a transient larger than the response
    # (issue 19: before, dist-roll's pre-event tilt of 0.98 deg exceeded its response).
    pre = (t >= sc.trial_start_s) & (t < sc.trial_start_s + sc.events[0].t_s)
    vel = res.trajectory["vel_ned_m_s"][pre]
    assert np.hypot(vel[:, 0], vel[:, 1]).max() < PRE_EVENT_SPEED_M_S
    tilt = np.degrees(np.abs(res.trajectory["euler_rad"][pre, :2])).max()
    assert tilt < PRE_EVENT_TILT_DEG
    assert not s["crashed"], s.get("crash_reason")
    unsettled = {k: v for k, v in s["settling_s"].items() if v is None}
    assert not unsettled, f"not settled: {unsettled} (bands {s['settle_bands']})"


def test_yaw_18_deg_s2_disturbance_is_rejected_by_the_baseline_law():
    # The thesis calls its *adaptive* response to this push unstable (fig. 6.16,
    # THESIS_GAPS EXP-12); the baseline LQG is a stable design with yaw authority to
    # spare (18 deg/s^2 = 0.31 rad/s^2, well inside the mixer's yaw range), so the
    # baseline must ride it out and settle back into the scenario's yaw band.
    res = _fly("dist-yaw18", seconds=get("dist-yaw18").default_seconds)
    s = res.summary
    assert len(res.trajectory["t_s"]) == pytest.approx(
        get("dist-yaw18").default_seconds * runner.SAMPLE_HZ, abs=2
    )
    assert not s["crashed"], s.get("crash_reason")
    assert s["settling_s"]["yaw"] is not None, f"yaw not settled (bands {s['settle_bands']})"


def test_total_loss_of_propeller_1_without_reconfiguration_crashes(prop1_loss):
    # THESIS_GAPS 1.4.6: without rotor 1 the pitch balance needs (T2+T6)-(T3+T5) = 2 T4
    # and the yaw balance (T2+T6)-(T3+T5) = -T4, so hovering needs T4 = 0; the
    # hardware-faithful plant cannot reverse and the law keeps every running rotor at
    # or above idle (0.3 x hover speed), so no hover equilibrium exists and the
    # baseline with the nominal mixer must leave hover and crash.
    res, files = prop1_loss
    sc = res.scenario
    t = res.trajectory["t_s"]
    assert files["figure"].read_bytes()[:4] == b"\x89PNG"
    ev = sc.trial_start_s + sc.events[0].t_s
    tilt = np.degrees(np.abs(res.trajectory["euler_rad"][:, :2])).max(axis=1)
    assert tilt[(t >= sc.trial_start_s) & (t < ev)].max() < 5.0, "level hover before the loss"
    assert res.summary["crashed"] is True, "no hover equilibrium exists without rotor 1"
    assert res.summary["plant_crashed_at_s"] > ev


_REPLAYS: dict[str, tuple[dict[str, float], dict[str, float], int, int, object]] = {}
_CHAIN = {"_w_m_s": "w", "_z_m": "z", "_abias_m_s2": "abias", "_int_z_m_s": "int_z"}
"""Per-frame budgets of the carried altitude chain (``error_budget._budget``), RefState names."""


def _worst_vs_reference(name: str, res: runner.FlightResult):
    """Replay the flown trace through the float reference twice per frame: free running
    (its own state from reset) and state-synchronised (fed the integer law's carried state,
    ``Reference.state_from_law``). Returns (worst free-running, worst synchronised, frames,
    mode mismatches, envelope); cached per flight so both tests share one replay."""
    if name in _REPLAYS:
        return _REPLAYS[name]
    from firmware.design.error_budget import TRACKING_BOUNDS, Envelope, differences
    from firmware.design.reference import Reference
    from firmware.law.step import law_reset
    from firmware.law.structs import LawInputs, LawOutputs, LawState

    tr = res.law_trace.arrays()
    n = len(tr["cycle"])
    crash_s = res.summary.get("plant_crashed_at_s")
    if crash_s is not None:  # upside down on the ground is outside the law's domain
        n = int(np.searchsorted(tr["cycle"], round(crash_s * res.f_cpu)))

    def rows(prefix: str, cls):
        cols = [tr[f"{prefix}.{f}"] for f, _ in cls.FIELDS]
        return [cls(*(int(c[k]) for c in cols)) for k in range(n)]

    inputs, outputs = rows("LawInputs", LawInputs), rows("LawOutputs", LawOutputs)
    states, nexts = rows("LawState", LawState), rows("LawStateNext", LawState)
    assert states[0].values() == law_reset().values(), "the trace starts at the law's reset"
    ref = Reference()
    rs = ref.reset()
    free = dict.fromkeys(TRACKING_BOUNDS, 0.0)
    sync = dict.fromkeys(TRACKING_BOUNDS, 0.0)
    chain = dict.fromkeys(_CHAIN, 0.0)  # carried altitude-chain states, synchronised
    mode_mismatch = 0
    for inp, out, st, nxt in zip(inputs, outputs, states, nexts, strict=True):
        ro, rs = ref.step(inp, rs)
        mode_mismatch += out.mode != ro.mode
        for key, v in differences(out, ro).items():
            free[key] = max(free[key], v)
        rs0 = ref.state_from_law(st)
        ro1, rs1 = ref.step(inp, rs0)
        mode_mismatch += out.mode != ro1.mode
        for key, v in differences(out, ro1).items():
            sync[key] = max(sync[key], v)
        st1 = ref.state_from_law(nxt)
        # same anti-windup branch in both (else that frame differs by the integrator step)
        same_branch = (nxt.int_z_q7 != st.int_z_q7) == (rs1.int_z != rs0.int_z)
        switch = st.pos_src != (1 if inp.pos_valid else 0)  # z restarts at the measurement
        for key, field in _CHAIN.items():
            if field == "int_z" and not same_branch:
                continue
            slot = "_z_switch_m" if field == "z" and switch else key
            chain[slot] = max(chain.get(slot, 0.0), abs(getattr(st1, field) - getattr(rs1, field)))
    env = Envelope.of_trace(states + nexts[-1:], inputs)
    sync.update(chain)
    _REPLAYS[name] = (free, sync, n, mode_mismatch, env)
    return _REPLAYS[name]


@pytest.mark.parametrize("flight", ["hover", "transit"])
def test_integer_law_matches_the_float_reference_frame_by_frame_from_the_same_state(
    flight, request
):
    """Per-frame quantisation error over the flown trace, within the bounds derived from
    the Q-formats (``step_bounds``; the carried altitude-chain states within the per-frame
    budgets that the free-running bounds accumulate; docs/control.md)."""
    from firmware.design.error_budget import _budget

    _free, sync, frames, mode_mismatch, env = _worst_vs_reference(
        flight, request.getfixturevalue(flight)
    )
    bounds = _budget(env=env)
    print(f"\n{flight}: {frames} frames, worst synchronised {sync}, bounds {bounds}, {env}")
    assert frames > 10 * 128
    assert mode_mismatch == 0
    over = {k: v for k, v in sync.items() if v > bounds[k]}
    assert not over, f"beyond the derived per-frame bounds: {over} (bounds {bounds})"


@pytest.mark.parametrize("flight", ["hover", "transit"])
def test_integer_law_tracks_the_float_reference_over_the_flown_trace(flight, request):
    """Free running (each law from reset): roll/pitch within the complementary filter's
    contraction of the per-frame error; heading, yaw command, altitude, climb and collective
    within bounds that grow with the run length (``free_running_bounds``, docs/control.md);
    the rest within ``TRACKING_BOUNDS``."""
    from firmware.design.error_budget import free_running_bounds

    free, _sync, frames, mode_mismatch, env = _worst_vs_reference(
        flight, request.getfixturevalue(flight)
    )
    bounds = free_running_bounds(frames, env=env)
    print(f"\n{flight}: {frames} frames, worst free-running {free}, bounds {bounds}")
    assert frames > 10 * 128
    assert mode_mismatch == 0
    over = {k: v for k, v in free.items() if v > bounds[k]}
    assert not over, f"beyond the documented bounds: {over} (bounds {bounds})"


def test_pilot_arms_takes_off_holds_lands_and_disarms_by_stick():
    sc = get("takeoff-land")
    res = _fly("takeoff-land")
    tr = res.trajectory
    t, h, mode = tr["t_s"], _height_m(res), tr["fc_mode"]
    labels = sc.pilot.label_times()

    def at(label: str, after_s: float) -> int:
        return int(np.searchsorted(t, labels[label] + after_s))

    assert mode[at("arm", -0.1)] == 0 and mode[at("armed", 0.5)] == 2  # inhibited -> running
    hold = (t >= labels["trial"]) & (t < labels["descend"])
    assert np.all(h[hold] > AIRBORNE_M)
    # Altitude hold on the barometer. A regression band, not a derived bound: 0.25 m
    # peak to peak (std 0.067 m) measured on 18 December 2026 once every handler's cost
    # was measured (0.2 held before); the observer alone predicts 0.023 m std from the
    # baro noise, so other sources dominate the wander (not yet explained).
    assert np.ptp(h[hold]) < 0.35
    assert h[-1] < 0.05 and mode[-1] == 0  # landed and disarmed
    # One touchdown, reported with its speeds. The scripted pilot flies this trial without
    # a position hold and cannot see the drift (an uncorrected tilt of under a degree grows
    # it to metres per second over the 27 s in the air), so it touches down sideways; the
    # summary calls that a crash exactly when it exceeds the airframe's tip speed
    # (docs/flight.md, "What a summary says").
    (td,) = res.summary["touchdowns"]
    assert td["t_s"] > labels["descend"] and 0.0 < td["vertical_m_s"] < CRASH_IMPACT_M_S
    tipped = td["horizontal_m_s"] > CRASH_TOUCHDOWN_HORIZONTAL_M_S
    assert res.summary["crashed"] is tipped
    assert not tipped or "sideways" in res.summary["crash"]["cause"]


def test_roll_and_pitch_stick_steps_reach_the_commanded_angle():
    from protocol.messages import SETTINGS_DEFAULTS

    sc = get("attitude-steps")
    res = _fly("attitude-steps")
    tr = res.trajectory
    labels = sc.pilot.label_times()
    full_deg = SETTINGS_DEFAULTS["stick_angle_cdeg"] / 100
    for label, axis, stick in (("roll_step", 0, "roll"), ("pitch_step", 1, "pitch")):
        k = int(np.searchsorted(tr["t_s"], labels[label] + 1.5))
        commanded = full_deg * getattr(sc.pilot.sticks_at(labels[label] + 1.5), stick) / 1000
        got = np.degrees(tr["euler_rad"][k, axis])
        est = np.degrees(tr["est_euler_rad"][k, axis])
        print(f"\n{label}: commanded {commanded:.2f} deg, estimated {est:.2f}, flown {got:.2f}")
        # The law holds its own estimate at the command (the attitude loop's job) ...
        assert est == pytest.approx(commanded, rel=0.10)
        # ... while the truth may tilt further: tilted, the vehicle accelerates sideways,
        # the accelerometer then reads thrust along body z only ("level"), and the
        # complementary filter pulls its estimate towards level (roll: estimate 9.85 deg,
        # truth 12.0 deg for 9.16 commanded, seed 0, 18 December 2026). A regression band
        # around that estimator limitation, not a derived bound.
        assert got == pytest.approx(commanded, rel=0.35)
    assert not res.summary["crashed"]

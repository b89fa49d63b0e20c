"""The integer law tracks its float reference within the documented quantisation bounds.

Both receive the same LawInputs each frame; the integer law's setpoints fly the
check model (closed loop) or the inputs are scripted outright (open loop). Free running
(each law its own state from reset) the bounds are ``TRACKING_BOUNDS`` on these short
sequences; state-synchronised (the reference fed the integer law's carried state each
frame) they are ``step_bounds()``, derived from the Q-formats (docs/control.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from firmware import law_constants as C
from firmware.design import gains as G
from firmware.design.checksim import CheckSim, Pilot, takeoff_then
from firmware.design.error_budget import (
    TRACKING_BOUNDS,
    Envelope,
    _budget,
    differences,
    free_running_bounds,
    step_bounds,
)
from firmware.design.reference import Reference
from firmware.law import LawInputs, law_reset
from firmware.law.laws import LAW_NAMES, law_functions
from firmware.law.step import MIX_FIELDS

CHAIN_KEYS = {"_w_m_s": "w", "_z_m": "z", "_abias_m_s2": "abias", "_int_z_m_s": "int_z"}
"""Per-frame budgets of the carried altitude chain (``_budget``) and their RefState names."""

FRAME_HZ = 128


@pytest.fixture(scope="module")
def reference() -> Reference:
    return Reference()


FLOWN_LAWS = ("hexamac", "thesis")
"""The laws whose integer port is compared with its float reference. ``thesis-printed`` is
left out: its yaw loop oscillates at the frame rate on the check model too (docs/control.md,
"Why k_rdot is left out"), so both sides saturate and a tracking bound means nothing."""


@pytest.fixture(scope="module", params=FLOWN_LAWS)
def law_reference(request: pytest.FixtureRequest) -> Reference:
    """The float reference of each flown law (its own design: gains, switches)."""
    return Reference(G.design(law=request.param))


class Tracker:
    """Both comparisons at once: free running (``rs``) and state-synchronised."""

    def __init__(self, reference: Reference) -> None:
        self.ref = reference
        self.law_step, self.law_reset = law_functions(LAW_NAMES.index(reference.d.law))
        self.st, self.rs = self.law_reset(), reference.reset()
        self.free: dict[str, float] = dict.fromkeys(TRACKING_BOUNDS, 0.0)
        self.sync: dict[str, float] = dict.fromkeys(TRACKING_BOUNDS, 0.0)
        self.sync_chain: dict[str, float] = dict.fromkeys(CHAIN_KEYS, 0.0)
        self.int_flips = 0
        self.switches: list[float] = []
        self.states, self.inputs = [self.st], []
        self.modes: set[int] = set()

    def step(self, inp: LawInputs):
        st0 = self.st
        out, self.st = self.law_step(inp, st0)
        ro, self.rs = self.ref.step(inp, self.rs)
        rs0 = self.ref.state_from_law(st0)
        ro1, rs1 = self.ref.step(inp, rs0)
        st1 = self.ref.state_from_law(self.st)
        # the budgets hold while both take the same anti-windup branch; a frame where they
        # straddle the threshold differs by that frame's integrator step (counted, bounded)
        int_flip = (self.st.int_z_q7 != st0.int_z_q7) != (rs1.int_z != rs0.int_z)
        if int_flip:
            self.int_flips += 1
            zlim_m = C.Z_ERR_MAX_MM * 1e-3
            assert abs(st1.int_z - rs1.int_z) <= zlim_m / FRAME_HZ
        switch = st0.pos_src != (1 if inp.pos_valid else 0)  # z restarts at the measurement
        if switch:
            self.switches.append(abs(st1.z - rs1.z))
        for key, name in CHAIN_KEYS.items():
            if (key == "_int_z_m_s" and int_flip) or (key == "_z_m" and switch):
                continue
            a, b = getattr(st1, name), getattr(rs1, name)
            self.sync_chain[key] = max(self.sync_chain[key], abs(a - b))
        assert out.mode == ro.mode == ro1.mode
        self.modes.add(out.mode)
        for name, v in differences(out, ro).items():
            self.free[name] = max(self.free[name], v)
        for name, v in differences(out, ro1).items():
            self.sync[name] = max(self.sync[name], v)
        self.states.append(self.st)
        self.inputs.append(inp)
        return out

    def envelope(self) -> Envelope:
        return Envelope.of_trace(self.states, self.inputs)

    def step_bounds(self) -> dict[str, float]:
        return step_bounds(self.ref.d, env=self.envelope())

    def assert_chain_within_budget(self) -> None:
        """The carried altitude-chain states, one frame from the same state, within the
        per-frame budget that the free-running bounds accumulate."""
        budget = _budget(self.ref.d, env=self.envelope())
        over = {k: v for k, v in self.sync_chain.items() if v > budget[k]}
        assert not over, f"carried states beyond their per-frame budget: {over}"
        assert all(v <= budget["_z_switch_m"] for v in self.switches), self.switches


def worst_closed_loop(reference: Reference, pilot: Pilot, seconds: float, seed: int = 1):
    sim = CheckSim(seed=seed)
    tracker = Tracker(reference)
    for k in range(int(seconds * FRAME_HZ)):
        fields = sim.sensor_inputs()
        fields.update(pilot(k / FRAME_HZ, sim))
        out = tracker.step(LawInputs(**fields))
        sim.step([out.motor1, out.motor2, out.motor3, out.motor4, out.motor5, out.motor6])
    return tracker, sim


def hover_pilot(t: float, sim: CheckSim) -> dict[str, int]:
    if t < 2.5:
        return {"stick_throttle": 560}
    cmd = {"stick_throttle": 500, "alt_hold": 1}
    if 4 < t < 5:
        cmd["stick_roll"] = 300
    if 6 < t < 7:
        cmd["stick_pitch"] = -300
    if 8 < t < 9:
        cmd["stick_yaw"] = 400
    return cmd


def transit_pilot(t: float, sim: CheckSim) -> dict[str, int]:
    cmd = {"pos_valid": 1, "target_d_mm": -1500, **sim.truth_position_mm()}
    if t > 4:
        cmd.update(
            target_n_mm=4000,
            target_e_mm=2000,
            target_d_mm=-2500,
            transit_xy_mm_s=2850,
            transit_z_mm_s=1000,
        )
    return cmd


def assert_within_bounds(worst: dict[str, float], bounds: dict[str, float] | None = None) -> None:
    bounds = TRACKING_BOUNDS if bounds is None else bounds
    over = {k: v for k, v in worst.items() if v > bounds[k]}
    assert not over, f"beyond the bounds: {over} (bounds {bounds})"


def test_integer_law_tracks_reference_through_takeoff_hold_and_stick_steps(law_reference):
    tracker, sim = worst_closed_loop(law_reference, takeoff_then(hover_pilot), 11.0)
    assert_within_bounds(tracker.free)
    assert_within_bounds(tracker.sync, tracker.step_bounds())
    tracker.assert_chain_within_budget()
    assert tracker.modes >= {1, 2, 3}
    assert sim.pos[2] < -0.5  # it flew


def test_integer_law_tracks_reference_through_a_fast_transit(law_reference):
    tracker, sim = worst_closed_loop(law_reference, takeoff_then(transit_pilot), 12.0)
    assert_within_bounds(tracker.free)
    assert_within_bounds(tracker.sync, tracker.step_bounds())
    tracker.assert_chain_within_budget()
    assert 4 in tracker.modes
    assert np.hypot(sim.pos[0] - 4.0, sim.pos[1] - 2.0) < 1.0


def test_integer_law_tracks_reference_over_scripted_open_loop_inputs(law_reference):
    """Arbitrary (not physically consistent) inputs through every mode and the mixer hook."""
    rng = np.random.default_rng(7)
    tracker = Tracker(law_reference)
    gyro = np.zeros(3)
    for k in range(10 * FRAME_HZ):
        t = k / FRAME_HZ
        gyro = 0.98 * gyro + rng.normal(0, 25, 3)
        fields = {
            "gyro_roll": int(gyro[0]),
            "gyro_pitch": int(gyro[1]),
            "gyro_yaw": int(gyro[2]),
            "acc_x": int(rng.normal(0, 40)),
            "acc_y": int(rng.normal(0, 40)),
            "pressure": 6000 - int(40 * t) + int(rng.normal(0, 10)),
            "pressure_ground": 6000,
            "battery_mv": int(16_800 - 250 * t),
            "motors_running": int(t > 0.5),
            "in_air": int(t > 1.5),
            "alt_hold": int(3 < t < 5),
            "stick_throttle": 550 if t < 3 else 650,
            "stick_roll": int(400 * np.sin(t)),
            "stick_pitch": int(300 * np.cos(0.7 * t)),
            "stick_yaw": 200 if 2 < t < 4 else 0,
            "pos_valid": int(5 < t < 8),
            "pos_n_mm": int(300 * t),
            "pos_e_mm": int(-200 * t),
            "pos_d_mm": -1200,
            "target_n_mm": 3000,
            "target_e_mm": -500,
            "target_d_mm": -1500,
            "mixer_select": 3 if 8.5 < t < 8.6 else 0,
        }
        tracker.step(LawInputs(**fields))
    assert_within_bounds(tracker.free)
    assert_within_bounds(tracker.sync, tracker.step_bounds())
    tracker.assert_chain_within_budget()
    assert tracker.modes == {0, 1, 2, 3, 4}


def test_state_from_law_gives_the_unquantised_mixer_of_a_table_state(reference):
    for k in range(C.N_MIXERS):
        assert np.array_equal(reference.state_from_law(law_reset(k)).mix, reference.d.mixers[k])


def test_state_from_law_converts_a_mixer_outside_the_table_entry_by_entry(reference):
    st = law_reset()
    setattr(st, MIX_FIELDS[0], getattr(st, MIX_FIELDS[0]) + 1)
    mix = reference.state_from_law(st).mix
    per_lsb = 2.0 ** (8 - 4 - C.MIX_SHIFT_0)  # Q8 command in, (rad/s)^2 Q4 out
    assert mix[0, 0] == pytest.approx(getattr(st, MIX_FIELDS[0]) * per_lsb)
    assert np.allclose(mix[1:], reference.d.mixers[0][1:], rtol=1e-3, atol=1e-3)


def test_state_from_law_converts_every_carried_state_exactly(reference):
    st = law_reset()
    st.phi_q19, st.p_q12, st.qdot_q8, st.z_q7, st.w_q4 = 2**19, -4096, 512, -128_000, 160
    st.abias_q16, st.int_n_q7, st.cmd_az_q8, st.mode, st.pos_src = -65536, 1280, -2511, 3, 1
    rs = reference.state_from_law(st)
    assert (rs.phi, rs.rate[0], rs.acc[1], rs.z, rs.w) == (1.0, -1.0, 2.0, -1.0, 0.01)
    assert (rs.abias, rs.int_n, rs.cmd[0], rs.mode, rs.pos_src) == (-1.0, 0.01, -2511 / 256, 3, 1)


def test_a_reference_ten_percent_off_in_the_roll_gains_exceeds_the_derived_per_frame_bounds():
    """The synchronised comparison has teeth: a reference that is not the same law fails."""
    design = G.design()
    design.k_disc["roll"] = design.k_disc["roll"] * 1.1
    tracker, _ = worst_closed_loop(Reference(design), takeoff_then(hover_pilot), 6.0)
    bounds = tracker.step_bounds()
    assert tracker.sync["cmd_rp_rad_s2"] > bounds["cmd_rp_rad_s2"]


def test_free_running_bounds_grow_with_run_length_only_for_integrating_quantities():
    short, long = free_running_bounds(128), free_running_bounds(60 * 128)
    for key in ("angle_rad", "cmd_yaw_rad_s2", "cmd_az_m_s2"):  # heading, integrators, bias
        assert long[key] > short[key]
    for key in ("rate_rad_s", "ang_acc_rad_s2", "setpoint"):  # re-measured every frame
        assert long[key] == short[key] == TRACKING_BOUNDS[key]
    # one frame from the same (reset) state: the per-frame budget, plus the tilt term
    assert free_running_bounds(1)["cmd_az_m_s2"] >= step_bounds()["cmd_az_m_s2"]

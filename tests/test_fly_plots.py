"""The flight figures carry what a reader needs: markers, references, offsets, titles.

Synthetic trajectories whose content is known by construction; the figures'
matplotlib artists are inspected (lines by gid, texts), not only the PNG's existence.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest

from emulator.testbed.flight import plots
from emulator.testbed.flight.scenarios import get
from firmware import law_constants as C
from firmware.cint import mulsr

F_CPU = 20_000_000


def _traj(sc, t_rel: np.ndarray, target: bool = True) -> dict[str, np.ndarray]:
    """A hover at 1.5 m from ``sc``'s trial start - 2 s; times ``t_rel`` s since the trial start."""
    n = len(t_rel)
    pos = np.zeros((n, 3))
    pos[:, 2] = -1.5
    tgt = np.tile([0.0, 0.0, -1.5], (n, 1)) if target else np.full((n, 3), np.nan)
    return {
        "t_s": sc.trial_start_s + t_rel,
        "pos_ned_m": pos,
        "vel_ned_m_s": np.zeros((n, 3)),
        "euler_rad": np.zeros((n, 3)),
        "rates_rad_s": np.zeros((n, 3)),
        "motor_setpoint": np.tile(np.arange(125.0, 131.0), (n, 1)),
        "target_ned_m": tgt,
    }


def _t(start: float = -2.0, end: float = 10.0) -> np.ndarray:
    return np.arange(start, end, 1.0 / 128)


def _marker_lines(ax, kind: str) -> list[float]:
    return [ln.get_xdata()[0] for ln in ax.get_lines() if ln.get_gid() == f"marker:{kind}"]


def _texts(fig) -> str:
    return "\n".join(t.get_text() for ax in fig.axes for t in ax.texts)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def test_the_figure_of_a_crashed_run_marks_the_crash_with_its_time_and_cause():
    sc = get("fail-prop1")
    traj = _traj(sc, _t())
    summary = {
        "crashed": True,
        "crash": {"t_s": sc.trial_start_s + 1.9, "after_trial_s": 1.9, "cause": "tilt over 80 deg"},
    }
    crash = plots.crash_marker(summary, traj, sc.trial_start_s)
    assert crash is not None and crash.t_s == pytest.approx(1.9)
    fig = plots.trial_figure(
        [("baseline", traj, "--")], sc.trial_start_s, "t", event_s=1.0,
        markers=plots.scenario_markers(sc), crashes={"baseline": crash},
    )  # fmt: skip
    for ax in fig.axes:  # the strip and every panel
        assert _marker_lines(ax, "crash") == [pytest.approx(1.9)]
        assert _marker_lines(ax, "event") == [pytest.approx(1.0)]
    crash_texts = [t.get_text() for t in fig.axes[0].texts if t.get_gid() == "marker:crash"]
    assert len(crash_texts) == 1
    assert "1.90 s after the trial start" in crash_texts[0] and "tilt over 80 deg" in crash_texts[0]
    assert "propeller 1 at 0%" in _texts(fig)
    # every run crashed: the figure ends POST_CRASH_S after the crash, and says so
    assert fig.axes[-1].get_xlim()[1] == pytest.approx(1.9 + plots.POST_CRASH_S)
    assert "after the crash" in fig.axes[-1].get_xlabel()


def test_without_the_crash_field_the_crash_comes_from_the_plant_then_the_tilt():
    sc = get("fail-prop1")
    t0 = sc.trial_start_s
    traj = _traj(sc, _t())
    plant = {"crashed": True, "plant_crashed_at_s": t0 + 1.5, "crash_reason": "flip: x"}
    m = plots.crash_marker(plant, traj, t0)
    assert m is not None and m.t_s == pytest.approx(1.5) and "flip: x" in m.text
    tipped = dict(traj)
    euler = np.zeros_like(traj["euler_rad"])
    euler[_t() >= 2.25, 1] = np.radians(85.0)
    tipped["euler_rad"] = euler
    m = plots.crash_marker({"crashed": True}, tipped, t0)
    assert m is not None and m.t_s == pytest.approx(2.25) and "tilt over 80 deg" in m.text
    assert plots.crash_marker({"crashed": False, "crash": None}, traj, t0) is None
    assert plots.crash_marker(None, traj, t0) is None


def test_events_waypoints_and_pilot_actions_become_named_markers():
    partial = plots.scenario_markers(get("fail-partial"))
    ev = [m for m in partial if m.kind == "event"]
    assert len(ev) == 1 and ev[0].t_s == 1.0  # five changes at one instant: one line
    assert ev[0].text == "propellers 1,2,3,5,6 at 70/80/90/110/120 %"
    two = [
        m for m in plots.scenario_markers(get("fail-prop1-partial-then-total")) if m.kind == "event"
    ]
    assert [(m.t_s, m.text) for m in two] == [
        (1.0, "propeller 1 at 50%"),
        (4.0, "propeller 1 at 0%"),
    ]
    wp = [m for m in plots.scenario_markers(get("transit-fast")) if m.kind == "waypoint"]
    assert [(m.t_s, m.text) for m in wp] == [(1.0, "target +4 m N, +2 m E, +1 m up")]
    steps = plots.scenario_markers(get("attitude-steps"))
    pilot = {m.text: m.t_s for m in steps if m.kind == "pilot"}
    assert pilot["pilot: roll step"] == pytest.approx(1.0)
    assert pilot["pilot: arm"] < 0 and "pilot: pitch step" in pilot  # arming before the trial
    assert plots.first_event_s(get("attitude-steps")) == pytest.approx(1.0)
    assert plots.first_event_s(get("hover")) is None


def test_the_panels_start_a_short_hover_before_the_first_event():
    sc = get("fail-prop1-partial-then-total")
    traj = _traj(sc, _t(-6.0))  # the recording starts 6 s before the trial
    fig = plots.trial_figure([("baseline", traj, "--")], sc.trial_start_s, "t", event_s=4.0)
    lo, _ = fig.axes[-1].get_xlim()
    assert lo == pytest.approx(4.0 - plots.PRE_EVENT_S)
    att = fig.axes[1]
    assert min(ln.get_xdata().min() for ln in att.get_lines() if ln.get_gid() is None) >= lo - 1e-6


def test_the_motor_panel_shows_offsets_from_the_pre_event_hover():
    sc = get("fail-prop1")
    t = _t()
    traj = _traj(sc, t)
    mot = traj["motor_setpoint"].copy()
    mot[t >= 1.0, 0] += 40.0  # rotor 1 jumps at the event
    traj["motor_setpoint"] = mot
    fig = plots.trial_figure([("baseline", traj, "--")], sc.trial_start_s, "t", event_s=1.0)
    ax_mot = fig.axes[5]
    lines = {ln.get_gid(): ln for ln in ax_mot.get_lines() if str(ln.get_gid()).startswith("motor")}
    assert sorted(lines) == sorted(
        [f"motor{k}" for k in range(1, 7)] + [f"motor{k}-mean" for k in range(1, 7)]
    )
    for k in range(1, 7):
        x, y = lines[f"motor{k}"].get_xdata(), lines[f"motor{k}"].get_ydata()
        assert np.allclose(y[x < 1.0], 0.0)  # each rotor's own hover mean removed
        assert np.allclose(y[x >= 1.0], 40.0 if k == 1 else 0.0)
    x, y = lines["motor1-mean"].get_xdata(), lines["motor1-mean"].get_ydata()
    assert np.allclose(y[x < 1.0], 0.0)  # trailing: nothing moves before the event
    assert np.allclose(y[x >= 1.0 + plots.MOTOR_MEAN_SAMPLES / 128], 40.0)
    labels = ax_mot.get_legend_handles_labels()[1]
    assert "#1 (hover 125.0)" in labels and "#6 (hover 130.0)" in labels


def test_the_position_panel_draws_the_target_beside_the_position():
    sc = get("transit-fast")
    t = _t()
    traj = _traj(sc, t)
    traj["target_ned_m"][t >= 1.0] += [4.0, 2.0, -1.0]
    fig = plots.trial_figure([("baseline", traj, "--")], sc.trial_start_s, "t", event_s=1.0)
    refs = {
        ln.get_label(): ln
        for ax in fig.axes[2:4]  # horizontal position, height
        for ln in ax.get_lines()
        if ln.get_gid() == "reference"
    }
    assert set(refs) == {"north target", "east target", "up target"}
    x, north = refs["north target"].get_xdata(), refs["north target"].get_ydata()
    assert np.allclose(north[x < 1.0], 0.0) and np.allclose(north[x >= 1.0], 4.0)
    assert np.allclose(refs["up target"].get_ydata()[x >= 1.0], 1.0)  # 1 m up
    assert refs["up target"] in fig.axes[3].get_lines()


def test_law_references_are_the_laws_own_stick_command_where_it_uses_one():
    n = 6
    stick = np.array([0, 400, -400, 1000, 1200, 400], dtype=np.int16)
    mode = np.array([3, 3, 2, 3, 3, 4], dtype=np.uint8)  # the last: position, no stick command
    law = {
        "cycle": np.arange(1, n + 1, dtype=np.int64) * (F_CPU // 128),
        "LawOutputs.mode": mode,
        "LawInputs.stick_roll": stick,
        "LawInputs.stick_pitch": -stick,
        "LawStateNext.psi_ref_q19": np.zeros(n, dtype=np.int32),
        "LawOutputs.psi_q12": np.zeros(n, dtype=np.int16),
        "LawStateNext.z_ref_q7": np.full(n, -1500 * 128, dtype=np.int32),
        "LawStateNext.z_q7": np.full(n, -1400 * 128, dtype=np.int32),
    }
    ref = plots.law_references(law, F_CPU)
    want = [
        np.degrees(mulsr(max(-1000, min(1000, int(s))), C.STICK_TO_ANGLE_Q12, C.STICK_TO_ANGLE_Q12_SHIFT) / 4096.0)
        for s in stick[:5]
    ]  # fmt: skip
    assert np.allclose(ref["roll_cmd_deg"][:5], want)
    assert ref["roll_cmd_deg"][1] == pytest.approx(9.17, abs=0.01)  # 0.4 of full stick
    assert np.isnan(ref["roll_cmd_deg"][5]) and np.isnan(ref["alt_ref_m"][5])
    assert ref["alt_ref_m"][0] == pytest.approx(1.5) and np.isnan(ref["alt_ref_m"][2])
    assert ref["t_s"][0] == pytest.approx(1.0 / 128)


def test_ground_track_exists_for_a_position_scenario_and_not_for_attitude_steps():
    sc = get("transit-fast")
    t = _t()
    traj = _traj(sc, t)
    traj["target_ned_m"][t >= 1.0] += [4.0, 2.0, -1.0]
    traj["pos_ned_m"][:, 0] = np.clip(t - 1.0, 0.0, 4.0)  # flies north 1 m/s from the event
    fig = plots.ground_track_figure([("baseline", traj, "--")], sc.trial_start_s, "t", 1.0)
    assert fig is not None
    ax = fig.axes[0]
    track = [ln for ln in ax.get_lines() if ln.get_gid() == "track"]
    assert len(track) == 1 and track[0].get_ydata().max() == pytest.approx(4.0)
    stars = [
        (ln.get_xdata()[0], ln.get_ydata()[0]) for ln in ax.get_lines() if ln.get_gid() == "target"
    ]
    assert stars == [(0.0, 0.0), (2.0, 4.0)]  # the hold point, then the waypoint (east, north)
    assert ax.get_xlabel().startswith("east") and ax.get_ylabel().startswith("north")
    steps = get("attitude-steps")
    assert plots.ground_track_figure(
        [("baseline", _traj(steps, _t(), target=False), "--")], steps.trial_start_s, "t", 1.0
    ) is None  # fmt: skip


def test_the_title_names_scenario_controller_gains_seed_and_overrides():
    sc = get("fail-prop1")
    plain = plots.figure_title(
        sc, {"controller": "baseline", "seed": 0, "sim_seconds": sc.default_seconds}
    )
    assert plain.startswith("fail-prop1 (cf. thesis figure 6.7)")
    for part in (
        "controller baseline",
        "gains hexamac",
        "seed 0",
        "plant hardware",
        "overrides: none",
    ):
        assert part in plain
    s = {
        "controller": "adaptive", "seed": 7, "plant_variation_seed": 3, "sim_seconds": sc.trial_start_s + 4.0,
        "gain_set": "soft.params", "vision": "model", "vision_latency_ms": 40.0,
    }  # fmt: skip
    title = plots.figure_title(sc, s)
    for part in (
        "controller adaptive", "gains soft.params", "seed 7", "--controller adaptive",
        "--plant-variation 3", "--vision model (40 ms latency)", "--seconds 4 (trial of 10 s)",
    ):  # fmt: skip
        assert part in title
    rev = plots.figure_title(get("fail-prop1-reversible"), {"seed": 0})
    assert "plant reversible (NOT THE HARDWARE)" in rev


def test_a_run_that_ends_before_the_window_says_so_instead_of_drawing_empty_panels():
    sc = get("hover")
    traj = _traj(sc, np.arange(-sc.trial_start_s, -14.0, 1.0 / 128))  # 2 s after reset
    fig = plots.trial_figure([("baseline", traj, "--")], sc.trial_start_s, "t", event_s=None)
    notes = [t.get_text() for t in fig.axes[1].texts if t.get_gid() == "no-data"]
    assert len(notes) == 1 and "no sample in this window" in notes[0]


def test_the_overview_marks_arming_take_off_and_the_trial_start_from_reset():
    sc = get("fail-prop1")
    traj = _traj(sc, _t(-sc.trial_start_s))
    fig = plots.overview_figure(traj, "t", plots.scenario_markers(sc), sc.trial_start_s)
    texts = _texts(fig)
    assert "pilot: arm" in texts and "pilot: takeoff" in texts and "trial start (t = 0)" in texts
    arm = sc.pilot.label_times()["arm"]
    assert pytest.approx(arm) in _marker_lines(fig.axes[1], "pilot")
    assert "since reset" in fig.axes[-1].get_xlabel()


def test_a_short_flight_writes_figures_and_a_capture_that_carries_the_debug_labels(tmp_path):
    """2 s of a hover (no trial): the trial figure says so, the overview is written, no
    ground track (no target before the trial), and the capture ends with the firmware's
    32 'A' answers, so the replay names the channels; the flight itself ends at 2 s."""
    from emulator.testbed.flight import runner
    from emulator.testbed.flight.backend import RigBackend
    from firmware.debug import LABELS
    from ground_station.capture import read_capture
    from ground_station.debugstream import DebugTable

    sc = get("hover")
    be = RigBackend(seed=0, sensor_noise=sc.sensor_noise)
    try:
        res = runner.fly(be, sc, seconds=2.0, seed=0)
    finally:
        be.close()
    files = runner.write_result(res, tmp_path, plot=True)
    assert {"figure", "overview"} <= set(files) and "track" not in files
    assert res.trajectory["t_s"][-1] <= 2.0 and res.law_trace.cycles[-1] <= 2 * F_CPU
    assert res.summary["serial_tx_bytes"] == len(res.tx_bytes)
    contents = read_capture(files["serial"])
    assert "emulated" in contents.time_basis
    table, _ = DebugTable.from_capture(contents)
    assert table.labels == list(LABELS)
    assert table.rows and table.columns[1] == "Roll cdeg"
    # DebugOut stops with the flight: at most the one due within a 20 ms period after the
    # end, stamped with its last byte 16 ms (94 bytes) later
    assert table.rows[-1][0] <= (2.0 + 0.020 + 0.017) * 1e9

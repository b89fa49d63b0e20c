"""The summary of a flight: what ``summary.json`` holds, computed from the trajectory.

Information: every figure is measured on the recorded trajectory (truth from
the plant) or taken from the emulator's counters; nothing is estimated.

* ``max_tilt_deg``: largest angle between the body z axis and the vertical,
  ``acos(cos(roll) cos(pitch))``, over the trial window (trial start to end).
* ``max_position_error_m``: largest distance from the vision target in force
  over the trial window (for a transit this includes the commanded jump; see
  ``max_hold_error_m`` for the part before the first waypoint). NaN when the
  scenario has no target.
* ``max_altitude_error_m``: largest vertical distance from the altitude at the
  trial start (or the target's, when there is one).
* ``max_altitude_error_m`` is NaN (``null``) for a scenario whose trial holds no altitude
  (``Scenario.holds_altitude`` False: ``takeoff-land``), as the position error is for one
  without a position target.
* ``event_s``: the first event's time, s since the trial start (None without events);
  ``max_tilt_after_event_deg``, ``max_position_error_after_event_m``,
  ``max_altitude_error_after_event_m``: the same maxima from that event to the end
  (None without an event), so a pre-event transient cannot pass for the response;
  ``max_tilt_whole_run_deg``: the tilt maximum from reset to the end (take-off included).
* ``crashed``: the vehicle tipped past :data:`CRASH_TILT_DEG`, hit the ground faster than
  :data:`CRASH_IMPACT_M_S`, touched down faster sideways than
  :data:`CRASH_TOUCHDOWN_HORIZONTAL_M_S` (the speed that tips this airframe), has a
  non-finite state, or the plant says it crashed (ground level = the cg height at reset,
  where the vehicle rests on its legs). ``crash`` says when and why (the earliest of
  these): ``{"t_s": s since reset, "after_trial_s": s since the trial start, "cause":
  text}``, None without a crash; ``crash_after_trial_s`` and ``crash_cause`` repeat it as
  scalars for datasets. ``touchdowns``: every arrival at ground level after take-off
  (``t_s``, ``after_trial_s``, ``vertical_m_s`` down, ``horizontal_m_s``).
* settling times per :class:`~emulator.testbed.flight.scenarios.SettleSpec`: from the
  event to the last exit from the band, s; None if outside at the end; 0.0 if the
  error never left the band. ``settling`` gives each with its unit and a state that
  says which: ``{"s", "state": "never left the band" | "settled" | "not settled",
  "signal", "band", "unit"}``.
* ``boot_s``: emulated seconds from reset to the trial start (boot, arming, take-off and
  settle); ``trial_seconds``: emulated seconds flown after it.
* ``trial_reached``: the run lasted past the trial start. ``events`` lists the
  scenario's events that happened (their instant was reached), ``events_not_reached``
  those after the end of the run: a run too short for its trial does not report
  the trial's fault as if it had happened.
* ``serial``: what was dropped on USART0, counted where it was dropped (the runner
  fills it from the backend): host bytes the link could not hold (``link_dropped``,
  ``--pty`` only), bytes lost to receiver overrun (``rx_overruns``, DOR), requests
  the firmware left unanswered because its answer queue was full
  (``answers_dropped``), the firmware's error channel (``serial_errors``,
  DebugOut channel 30) and transmitted bytes nobody read (``tx_unread``).
* ``controller``: the law flown (``"baseline"``, ``"adaptive"``, ``"adaptive-frozen"``):
  the runner's word if it gives one, else the scenario's, else ``"adaptive"`` when the
  firmware gave adaptive outputs.
* ``plant_config``: ``"hardware"``, ``"reversible"`` (NOT THE HARDWARE: a rotor may
  reverse) or ``"arm-drop"`` (``Scenario.plant_config``).
* The adaptive law's figures (:func:`adaptive_summary`, from the per-frame
  ``adaptive_trace.npz``; all None when the firmware gave no adaptive outputs, i.e. the
  baseline law): ``lost_rotor``, ``identified_rotor``, ``identified_at_s``,
  ``lambda_hat_final``, ``lambda_below_0_2_at_s``, and against the plant's truth
  ``lambda_hat_abs_error_final`` (six) and ``lambda_hat_mean_abs_error_final``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from emulator.testbed.flight.scenarios import Scenario, SettleSpec, controller_of

CRASH_TILT_DEG = 80.0
"""Tilt beyond which the flight counts as crashed (deg)."""
CRASH_IMPACT_M_S = 2.0
"""Downward speed at ground level beyond which the flight counts as crashed (m/s)."""
GROUND_CONTACT_M = 0.05
"""Height above the resting height at reset below which the vehicle is at ground level (m)."""
AIRBORNE_M = 0.20
"""Height above the resting height at reset from which the vehicle has left the ground (m):
an arrival at ground level after that is a touchdown."""
CRASH_TOUCHDOWN_HORIZONTAL_M_S = 0.63
"""Horizontal speed at touchdown from which this airframe tips over (m/s). Measured on the
plant's own ground contact (three feet 0.12 m from the cg axis and 0.20 m below the cg,
Coulomb friction 0.8, ``plant.params``): dropped with its motors off at 0.5 m/s descent,
the airframe flips from 0.63 m/s towards an edge between two feet and from 0.92 m/s
towards a foot (``scripts/touchdown_tip_speed.py``, 12 headings, 18 December 2026; a test
checks the value against the plant)."""
UNITS = {"position": "m", "horizontal": "m", "altitude": "m"}
"""Unit of each settling signal's band (the angles are deg)."""


def tilt_deg(euler_rad: np.ndarray) -> np.ndarray:
    """Tilt from level, deg, of (n, 3) roll/pitch/yaw angles in rad."""
    c = np.cos(euler_rad[:, 0]) * np.cos(euler_rad[:, 1])
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def wrap_deg(a: np.ndarray) -> np.ndarray:
    """Angles wrapped into [-180, 180) deg."""
    return (a + 180.0) % 360.0 - 180.0


def _reference(traj: Mapping[str, np.ndarray], i0: int) -> np.ndarray:
    """(n, 3) reference position: the target where there is one, else the position at ``i0``."""
    pos = traj["pos_ned_m"]
    ref = np.array(traj["target_ned_m"], dtype=float, copy=True)
    missing = np.isnan(ref).any(axis=1)
    if len(pos):
        ref[missing] = pos[min(i0, len(pos) - 1)]
    return ref


def error_signal(traj: Mapping[str, np.ndarray], spec: SettleSpec, t0_s: float) -> np.ndarray:
    """The error ``spec`` bands (m or deg, >= 0), sample by sample; ``t0_s``: trial start."""
    t = traj["t_s"]
    event_t = t0_s + spec.after_s
    ie = int(np.searchsorted(t, event_t))
    pos = traj["pos_ned_m"]
    ref = _reference(traj, ie)
    if spec.signal == "position":
        return np.linalg.norm(pos - ref, axis=1)
    if spec.signal == "horizontal":
        return np.linalg.norm(pos[:, :2] - ref[:, :2], axis=1)
    if spec.signal == "altitude":
        return np.abs(pos[:, 2] - ref[:, 2])
    if spec.signal == "tilt":
        return tilt_deg(traj["euler_rad"])
    axis = {"roll": 0, "pitch": 1, "yaw": 2}[spec.signal]
    # Yaw is measured on the FlightCtrl's heading estimate when the trajectory has it:
    # with gyros alone the heading is unobservable, and the true heading drifts with the
    # gyro bias walk (0.02 deg/s/sqrt(s): about 1.6 deg, one sigma, over the 20 s after
    # a trial's event), a drift no law on these sensors can remove and that is not the
    # disturbance response (docs/flight.md, "Settling").
    source = "est_euler_rad" if axis == 2 and "est_euler_rad" in traj else "euler_rad"
    ang = np.degrees(traj[source][:, axis])
    before = ang[max(ie - 1, 0)] if len(ang) else 0.0
    return np.abs(wrap_deg(ang - before))


def settling_time_s(
    t_s: np.ndarray, err: np.ndarray, band: float, after_t_s: float
) -> float | None:
    """Time from ``after_t_s`` until ``err`` stays within ``band`` to the end, s.

    0.0 if it never leaves the band; None if it is outside at the last sample
    (or there is no sample after ``after_t_s``).
    """
    sel = t_s >= after_t_s
    if not np.any(sel):
        return None
    tt = t_s[sel]
    outside = ~(err[sel] <= band)  # NaN counts as outside
    if outside[-1]:
        return None
    if not np.any(outside):
        return 0.0
    last = int(np.nonzero(outside)[0][-1])
    return float(tt[last + 1] - after_t_s)


def touchdowns(traj: Mapping[str, np.ndarray], t0_s: float) -> list[dict[str, float]]:
    """Every arrival at ground level (below :data:`GROUND_CONTACT_M` above the rest height)
    after the vehicle was above :data:`AIRBORNE_M`: ``t_s`` (since reset),
    ``after_trial_s``, ``vertical_m_s`` (down, m/s) and ``horizontal_m_s`` at that sample."""
    pos = traj["pos_ned_m"]
    if not len(pos):
        return []
    vel = traj["vel_ned_m_s"]
    t = traj["t_s"]
    height = pos[0, 2] - pos[:, 2]
    out: list[dict[str, float]] = []
    airborne = False
    for i in range(len(t)):
        h = height[i]
        if not math.isfinite(h):
            break
        if h > AIRBORNE_M:
            airborne = True
        elif airborne and h < GROUND_CONTACT_M:
            airborne = False
            out.append(
                {
                    "t_s": float(t[i]),
                    "after_trial_s": float(t[i] - t0_s),
                    "vertical_m_s": float(vel[i, 2]),
                    "horizontal_m_s": float(np.hypot(vel[i, 0], vel[i, 1])),
                }
            )
    return out


def crash_of(
    traj: Mapping[str, np.ndarray],
    tilt: np.ndarray,
    t0_s: float,
    plant_crashed: bool,
    plant_crashed_at_s: float | None,
    plant_reason: str,
    landings: list[dict[str, float]],
) -> dict[str, Any] | None:
    """When and why the flight crashed (the earliest cause; see the module docstring)."""
    t = traj["t_s"]
    pos = traj["pos_ned_m"]
    found: list[tuple[float, str]] = []
    if plant_crashed:
        at = plant_crashed_at_s if plant_crashed_at_s is not None else (t[-1] if len(t) else 0.0)
        found.append((float(at), f"the plant: {plant_reason}" if plant_reason else "the plant"))
    if len(tilt):
        over = np.nonzero(tilt > CRASH_TILT_DEG)[0]
        if len(over):
            found.append((float(t[over[0]]), f"tilted over past {CRASH_TILT_DEG:g} deg"))
    if len(pos):
        height = pos[0, 2] - pos[:, 2]
        hit = np.nonzero(
            (height < GROUND_CONTACT_M) & (traj["vel_ned_m_s"][:, 2] > CRASH_IMPACT_M_S)
        )[0]
        if len(hit):
            v = float(traj["vel_ned_m_s"][hit[0], 2])
            found.append(
                (
                    float(t[hit[0]]),
                    f"hit the ground at {v:.1f} m/s (crash from {CRASH_IMPACT_M_S:g})",
                )
            )
        bad = np.nonzero(~np.isfinite(pos).all(axis=1))[0]
        if len(bad):
            found.append((float(t[bad[0]]), "the state diverged (non-finite position)"))
    for td in landings:
        if td["horizontal_m_s"] > CRASH_TOUCHDOWN_HORIZONTAL_M_S:
            found.append(
                (
                    td["t_s"],
                    f"touched down at {td['horizontal_m_s']:.2f} m/s sideways (the airframe tips"
                    f" from {CRASH_TOUCHDOWN_HORIZONTAL_M_S:g} m/s)",
                )
            )
            break
    if not found:
        return None
    at, cause = min(found, key=lambda f: f[0])
    return {"t_s": at, "after_trial_s": at - t0_s, "cause": cause}


def settling_detail(spec: SettleSpec, value: float | None) -> dict[str, Any]:
    """One settling time with its unit and what it means (``summary["settling"]``)."""
    if value is None:
        state = "not settled"
    elif value == 0.0:
        state = "never left the band"
    else:
        state = "settled"
    return {
        "s": value,
        "state": state,
        "signal": spec.signal,
        "band": spec.band,
        "unit": UNITS.get(spec.signal, "deg"),
    }


@dataclass
class RunCounters:
    """What the emulator and firmware counted during the run (filled by the runner)."""

    sim_seconds: float
    wall_seconds: float
    overruns: int
    main_loop_max_cycles: int
    handler_load: float
    extra: dict[str, Any]


IDENTIFY_LAMBDA_MAX = 0.9
"""A rotor counts as identified only while its lambda_hat is below this (it has
been seen losing effectiveness, not merely chosen by h(e) on noise)."""
IDENTIFY_HOLD_S = 0.25
"""...and only if h(e) keeps choosing it, with lambda_hat below IDENTIFY_LAMBDA_MAX,
for this long without a break (32 frames at 128 Hz)."""
LAMBDA_LOW = 0.2
"""The ``lambda_below_0_2_at_s`` threshold (issue 16: lambda_hat_k < 0.2)."""
Q14_ONE = 16384.0
"""lambda_hat = 1 in the firmware's Q14."""


def fault_of(scenario: Scenario) -> tuple[int, float] | None:
    """(rotor 1..6, time s since the trial start) of the scenario's first effectiveness
    fault (a ``propeller_effectiveness`` below 100 % or an ``arm_drop``); among faults at
    that instant, the rotor left with the lowest effectiveness. None without one."""
    faults = [
        (e.t_s, 0.0 if e.kind == "arm_drop" else e.effectiveness, e.propeller)
        for e in scenario.events
        if e.kind == "arm_drop" or (e.kind == "propeller_effectiveness" and e.effectiveness < 1)
    ]
    if not faults:
        return None
    t_first = min(f[0] for f in faults)
    _, _, rotor = min(f for f in faults if f[0] == t_first)
    return rotor, t_first


def adaptive_summary(
    scenario: Scenario, adaptive: Mapping[str, np.ndarray] | None
) -> dict[str, Any]:
    """The adaptive law's summary fields from its per-frame outputs (``adaptive_trace.npz``).

    * ``lost_rotor``: the rotor of :func:`fault_of` (None without a fault).
    * ``identified_rotor``: the first rotor j that, at or after the fault, h(e) chooses in
      every frame for at least :data:`IDENTIFY_HOLD_S` while lambda_hat_j stays below
      :data:`IDENTIFY_LAMBDA_MAX`; None if no rotor does (or no fault).
      ``identified_at_s``: s from the fault to the first frame of that run.
    * ``lambda_hat_final``: the six lambda_hat of the last frame (Q14 / 16384).
    * ``lambda_below_0_2_at_s``: s from the fault until lambda_hat of the fault rotor
      is below :data:`LAMBDA_LOW` and stays there to the end; None if it is not
      below at the end.

    All None when ``adaptive`` is None or empty (the baseline law has no such outputs).
    """
    out: dict[str, Any] = {
        "lost_rotor": None,
        "identified_rotor": None,
        "identified_at_s": None,
        "lambda_hat_final": None,
        "lambda_below_0_2_at_s": None,
    }
    fault = fault_of(scenario)
    out["lost_rotor"] = fault[0] if fault else None
    if adaptive is None or len(adaptive["t_s"]) == 0:
        return out
    t = np.asarray(adaptive["t_s"], dtype=float)
    lam = np.asarray(adaptive["lambda_q14"], dtype=float) / Q14_ONE
    rot = np.asarray(adaptive["rotor"], dtype=int)
    out["lambda_hat_final"] = [float(x) for x in lam[-1]]
    if fault is None:
        return out
    k, t_rel = fault
    tf = scenario.trial_start_s + t_rel
    i = int(np.searchsorted(t, tf - 1e-9))
    n = len(t)
    # runs of frames with the same chosen rotor j and lambda_hat_j below the threshold
    ok = np.zeros(n, dtype=bool)
    valid = (rot >= 1) & (rot <= 6)
    ok[valid] = lam[np.nonzero(valid)[0], rot[valid] - 1] < IDENTIFY_LAMBDA_MAX
    start = i
    while start < n:
        if not ok[start]:
            start += 1
            continue
        j = rot[start]
        end = start
        while end + 1 < n and ok[end + 1] and rot[end + 1] == j:
            end += 1
        if t[end] - t[start] >= IDENTIFY_HOLD_S - 1e-9:
            out["identified_rotor"] = int(j)
            out["identified_at_s"] = float(t[start] - tf)
            break
        start = end + 1
    below = lam[i:, k - 1] < LAMBDA_LOW
    if len(below) and below[-1]:
        above = np.nonzero(~below)[0]
        first = int(above[-1]) + 1 if len(above) else 0
        out["lambda_below_0_2_at_s"] = float(t[i + first] - tf)
    return out


def lambda_error_final(
    lambda_hat_final: list[float] | None, traj: Mapping[str, np.ndarray]
) -> dict[str, Any]:
    """``lambda_hat_abs_error_final``: per rotor |lambda_hat - true effectiveness| at the
    end (the last frame's estimate against the trajectory's last
    ``rotor_effectiveness_true``), and ``lambda_hat_mean_abs_error_final``, their mean
    (EXP-9's figure). None without adaptive outputs or without the truth column."""
    eff = traj.get("rotor_effectiveness_true")
    if lambda_hat_final is None or eff is None or not len(eff) or np.isnan(eff[-1]).any():
        return {"lambda_hat_abs_error_final": None, "lambda_hat_mean_abs_error_final": None}
    err = np.abs(np.asarray(lambda_hat_final) - eff[-1])
    return {
        "lambda_hat_abs_error_final": [float(x) for x in err],
        "lambda_hat_mean_abs_error_final": float(np.mean(err)),
    }


def summarize(
    scenario: Scenario,
    traj: Mapping[str, np.ndarray],
    counters: RunCounters,
    plant_crashed: bool = False,
    adaptive: Mapping[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    """The ``summary.json`` dictionary (see the module docstring)."""
    t = traj["t_s"]
    t0 = scenario.trial_start_s
    win = t >= t0
    euler = traj["euler_rad"]
    pos = traj["pos_ned_m"]
    tilt = tilt_deg(euler) if len(euler) else np.zeros(0)
    i0 = int(np.searchsorted(t, t0))
    ref = _reference(traj, i0) if len(pos) else np.zeros((0, 3))
    has_target = bool(np.any(~np.isnan(traj["target_ned_m"][win]).any(axis=1))) if len(t) else False

    def wmax(a: np.ndarray) -> float:
        a = a[win]
        return float(np.nanmax(a)) if len(a) and not np.all(np.isnan(a)) else math.nan

    pos_err = np.linalg.norm(pos - ref, axis=1) if len(pos) else np.zeros(0)
    first_wp = (
        min((w.t_s for w in scenario.vision.waypoints), default=None) if scenario.vision else None
    )
    hold_win = win & (t < t0 + first_wp) if first_wp is not None else win
    landings = touchdowns(traj, t0)
    crash = crash_of(
        traj,
        tilt,
        t0,
        plant_crashed,
        counters.extra.get("plant_crashed_at_s"),
        str(counters.extra.get("crash_reason") or ""),
        landings,
    )
    crashed = crash is not None  # crash_of checks every cause the docstring lists

    settling: dict[str, float | None] = {}
    detail: dict[str, dict[str, Any]] = {}
    for spec in scenario.settle:
        err = error_signal(traj, spec, t0)
        settling[spec.name] = settling_time_s(t, err, spec.band, t0 + spec.after_s)
        detail[spec.name] = settling_detail(spec, settling[spec.name])

    alt_err = np.abs(pos[:, 2] - ref[:, 2]) if len(pos) else np.zeros(0)
    event_s = min((e.t_s for e in scenario.events), default=None)
    after = (t >= t0 + event_s) if event_s is not None else np.zeros(len(t), dtype=bool)

    def amax(a: np.ndarray) -> float | None:
        if event_s is None:
            return None
        a = a[after]
        return float(np.nanmax(a)) if len(a) and not np.all(np.isnan(a)) else None

    rtf = counters.sim_seconds / counters.wall_seconds if counters.wall_seconds > 0 else math.inf
    out: dict[str, Any] = {
        "scenario": scenario.name,
        "figure": scenario.figure,
        "sim_seconds": counters.sim_seconds,
        "wall_seconds": counters.wall_seconds,
        "rtf": rtf,
        "trial_start_s": t0,
        "max_tilt_deg": wmax(tilt),
        "max_position_error_m": wmax(pos_err) if has_target else math.nan,
        "max_hold_error_m": (
            float(np.nanmax(pos_err[hold_win])) if has_target and np.any(hold_win) else math.nan
        ),
        "max_altitude_error_m": wmax(alt_err) if scenario.holds_altitude else math.nan,
        "event_s": event_s,
        "max_tilt_after_event_deg": amax(tilt),
        "max_position_error_after_event_m": amax(pos_err) if has_target else None,
        "max_altitude_error_after_event_m": amax(alt_err) if scenario.holds_altitude else None,
        "max_tilt_whole_run_deg": float(np.nanmax(tilt)) if len(tilt) else math.nan,
        "boot_s": t0,
        "trial_seconds": max(0.0, counters.sim_seconds - t0),
        "crashed": crashed,
        "crash": crash,
        "crash_after_trial_s": crash["after_trial_s"] if crash else None,
        "crash_cause": crash["cause"] if crash else None,
        "touchdowns": landings,
        "overruns": counters.overruns,
        "main_loop_max_cycles": counters.main_loop_max_cycles,
        "handler_load": counters.handler_load,
        "settling_s": settling,
        "settling": detail,
        "settle_bands": {s.name: {"signal": s.signal, "band": s.band} for s in scenario.settle},
        "trial_reached": counters.sim_seconds > t0,
        "events": [e.describe() for e in scenario.events if t0 + e.t_s <= counters.sim_seconds],
        "events_not_reached": [
            e.describe() for e in scenario.events if t0 + e.t_s > counters.sim_seconds
        ],
        "plant_config": scenario.plant_config,
    }
    out.update(adaptive_summary(scenario, adaptive))
    out.update(lambda_error_final(out["lambda_hat_final"], traj))
    out.update(counters.extra)
    named = controller_of(scenario)
    # a scenario named for the baseline but flown with adaptive outputs (a controller
    # chosen on the command line) reports "adaptive" unless the runner said which
    out.setdefault("controller", "adaptive" if named == "baseline" and adaptive else named)
    return out


def json_ready(obj: Any) -> Any:
    """Replace NaN / inf with None and numpy scalars with Python ones (strict JSON)."""
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_ready(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def format_summary(summary: Mapping[str, Any]) -> str:
    """A few readable lines for the terminal."""

    def f(key: str, fmt: str, unit: str = "") -> str:
        v = summary.get(key)
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return "n/a"
        return format(v, fmt) + unit

    lines = [
        f"scenario {summary['scenario']}"
        + (f" (figure {summary['figure']})" if summary.get("figure") else "")
        + (
            f"; law {summary['law']} (gains {summary.get('gain_set', '?')})"
            if summary.get("law")
            else ""
        ),
        f"  emulated {f('sim_seconds', '.1f', ' s')}"
        + (
            f" ({f('boot_s', '.1f', ' s')} boot, take-off and settle"
            f" + {f('trial_seconds', '.1f', ' s')} trial)"
            if summary.get("boot_s") is not None
            else ""
        )
        + f" in {f('wall_seconds', '.1f', ' s')}"
        f" wall: {f('rtf', '.1f', 'x')} real time"
        + (f" ({summary['build']} build)" if summary.get("build") else ""),
        f"  max tilt {f('max_tilt_deg', '.2f', ' deg')}, max position error"
        f" {f('max_position_error_m', '.3f', ' m')}, max altitude error"
        f" {f('max_altitude_error_m', '.3f', ' m')} (trial)",
    ]
    if summary.get("event_s") is not None:
        lines.append(
            f"  after the event (t={summary['event_s']:g} s): max tilt"
            f" {f('max_tilt_after_event_deg', '.2f', ' deg')}, max position error"
            f" {f('max_position_error_after_event_m', '.3f', ' m')}, max altitude error"
            f" {f('max_altitude_error_after_event_m', '.3f', ' m')}"
        )
    crash = summary.get("crash")
    if crash:
        shown = f"YES, {crash['after_trial_s']:.2f} s after the trial start: {crash['cause']}"
    else:
        shown = "YES" if summary.get("crashed") else "no"
    lines.append(
        f"  crashed: {shown}; overruns {summary.get('overruns')};"
        f" main loop max {summary.get('main_loop_max_cycles')} cycles;"
        f" handler load {f('handler_load', '.1%')}"
    )
    if summary.get("plant_config") not in (None, "hardware"):
        lines.append(f"  plant configuration: {summary['plant_config']}")
    if summary.get("lambda_hat_final") is not None:
        lam = ", ".join(f"{x:.2f}" for x in summary["lambda_hat_final"])
        ident = summary.get("identified_rotor")
        lines.append(
            f"  adaptive: lambda_hat at the end [{lam}]; identified rotor"
            f" {ident if ident is not None else 'none'}"
            + (f" {summary['identified_at_s']:.2f} s after the fault" if ident is not None else "")
            + (
                f"; lambda_hat_{summary['lost_rotor']} below {LAMBDA_LOW} from"
                f" {summary['lambda_below_0_2_at_s']:.2f} s"
                if summary.get("lambda_below_0_2_at_s") is not None
                else ""
            )
        )
    if summary.get("trial_reached") is False:
        lines.append(
            f"  WARNING: the run ends at {f('sim_seconds', '.1f', ' s')}, before the trial"
            f" starts at {f('trial_start_s', '.1f', ' s')}: no trial was flown"
            + (
                f" ({len(summary['events_not_reached'])} event(s) not reached)"
                if summary.get("events_not_reached")
                else ""
            )
        )
    elif summary.get("events_not_reached"):
        lines.append(
            f"  WARNING: {len(summary['events_not_reached'])} event(s) after the end of the run"
            " were not flown"
        )
    ser = summary.get("serial") or {}
    if any(ser.values()):
        lines.append(
            "  serial: " + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in sorted(ser.items()))
        )
    detail = summary.get("settling") or {}
    for name, value in (summary.get("settling_s") or {}).items():
        d = detail.get(name) or {}
        band = d.get("band", (summary.get("settle_bands") or {}).get(name, {}).get("band"))
        unit = d.get("unit", "")
        if value is None:
            shown = "not settled by the end"
        elif value == 0.0:
            shown = "never left the band"
        else:
            shown = f"{value:.2f} s after the event"
        band_txt = f"{band:g} {unit}".strip() if isinstance(band, int | float) else "?"
        lines.append(f"  settling ({name}, band {band_txt}): {shown}")
    return "\n".join(lines)

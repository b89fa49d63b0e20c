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
* ``crashed``: the vehicle tipped past :data:`CRASH_TILT_DEG` or hit the ground
  faster than :data:`CRASH_IMPACT_M_S` (ground level = the cg height at reset,
  where the vehicle rests on its legs), or the plant says it crashed.
* settling times per :class:`~emulator.testbed.flight.scenarios.SettleSpec`: from the
  event to the last exit from the band, s; None if outside at the end.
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
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from emulator.testbed.flight.scenarios import Scenario, SettleSpec

CRASH_TILT_DEG = 80.0
"""Tilt beyond which the flight counts as crashed (deg)."""
CRASH_IMPACT_M_S = 2.0
"""Downward speed at ground level beyond which the flight counts as crashed (m/s)."""
GROUND_CONTACT_M = 0.05
"""Height above the resting height at reset below which the vehicle is at ground level (m)."""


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
    ang = np.degrees(traj["euler_rad"][:, axis])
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


@dataclass
class RunCounters:
    """What the emulator and firmware counted during the run (filled by the runner)."""

    sim_seconds: float
    wall_seconds: float
    overruns: int
    main_loop_max_cycles: int
    handler_load: float
    extra: dict[str, Any]


def summarize(
    scenario: Scenario,
    traj: Mapping[str, np.ndarray],
    counters: RunCounters,
    plant_crashed: bool = False,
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
    height = (pos[0, 2] - pos[:, 2]) if len(pos) else np.zeros(0)  # above the rest height
    impact = (
        bool(np.any((height < GROUND_CONTACT_M) & (traj["vel_ned_m_s"][:, 2] > CRASH_IMPACT_M_S)))
        if len(pos)
        else False
    )
    crashed = bool(plant_crashed or impact or (len(tilt) and np.nanmax(tilt) > CRASH_TILT_DEG))
    crashed = crashed or bool(len(pos) and not np.all(np.isfinite(pos)))

    settling: dict[str, float | None] = {}
    for spec in scenario.settle:
        err = error_signal(traj, spec, t0)
        settling[spec.name] = settling_time_s(t, err, spec.band, t0 + spec.after_s)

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
        "max_altitude_error_m": wmax(np.abs(pos[:, 2] - ref[:, 2])) if len(pos) else math.nan,
        "crashed": crashed,
        "overruns": counters.overruns,
        "main_loop_max_cycles": counters.main_loop_max_cycles,
        "handler_load": counters.handler_load,
        "settling_s": settling,
        "settle_bands": {s.name: {"signal": s.signal, "band": s.band} for s in scenario.settle},
        "trial_reached": counters.sim_seconds > t0,
        "events": [e.describe() for e in scenario.events if t0 + e.t_s <= counters.sim_seconds],
        "events_not_reached": [
            e.describe() for e in scenario.events if t0 + e.t_s > counters.sim_seconds
        ],
    }
    out.update(counters.extra)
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
        + (f" (figure {summary['figure']})" if summary.get("figure") else ""),
        f"  emulated {f('sim_seconds', '.1f', ' s')} in {f('wall_seconds', '.1f', ' s')}"
        f" wall: {f('rtf', '.1f', 'x')} real time"
        + (f" ({summary['build']} build)" if summary.get("build") else ""),
        f"  max tilt {f('max_tilt_deg', '.2f', ' deg')}, max position error"
        f" {f('max_position_error_m', '.3f', ' m')}, max altitude error"
        f" {f('max_altitude_error_m', '.3f', ' m')}",
        f"  crashed: {'YES' if summary.get('crashed') else 'no'}; overruns {summary.get('overruns')};"
        f" main loop max {summary.get('main_loop_max_cycles')} cycles;"
        f" handler load {f('handler_load', '.1%')}",
    ]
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
    for name, value in (summary.get("settling_s") or {}).items():
        band = (summary.get("settle_bands") or {}).get(name, {}).get("band")
        shown = "not settled" if value is None else f"{value:.2f} s"
        lines.append(f"  settling ({name}, band {band}): {shown}")
    return "\n".join(lines)

"""PNG figures laid out like the thesis's figures 6.7-6.18 (matplotlib, Agg backend).

Information: the thesis's simulation figures show the response from steady
hover against time, ``t = 0`` at the trial start and the event at ``t = 1 s``,
with the adaptive controller solid and the non-adaptive baseline dashed. The
trial figure (:func:`plot_trials`) keeps that time axis (emulated seconds from
the trial start) and starts :data:`PRE_EVENT_S` before the first event, so the
pre-event hover is shown short. One panel per quantity, each with its reference:

* attitude (roll, pitch, yaw, deg) with the law's attitude command where it has
  one (roll and pitch from the sticks in the attitude modes; thin dotted, same
  colour) and its heading reference and heading estimate in every airborne mode;
* horizontal position and height from the hold point (the target at the trial
  start; without one, the position at the window start), m, with the target
  (the vision target; in altitude hold without a target, the law's altitude
  reference);
* body rates (deg/s);
* the six propeller commands as offsets from their mean over the pre-event
  hover (BL-Ctrl units; the legend gives each mean), so that six lines near
  125-131 become six lines near 0 that part where the event acts; every sample
  faint, a trailing mean over :data:`MOTOR_MEAN_SAMPLES` bold;
* with the adaptive law's outputs, lambda_hat per rotor (solid) against the
  plant's true effectiveness (dotted, same colour).

A strip above the panels names the markers (:func:`scenario_markers`): each
fault or disturbance, each waypoint and each labelled pilot action in the
window, and the crash (time and cause, :func:`crash_marker`) when the run
crashed; each is a vertical line on every panel. When every run crashed, the
figure ends :data:`POST_CRASH_S` after the crash. The title
(:func:`figure_title`) names the scenario, controller, gain set, seed, plant
configuration and the command-line overrides. One run is drawn solid; several
are told apart by line style (adaptive solid, baseline dashed, as in the thesis),
named in a legend above the figure. :func:`plot_ground_track` draws north
against east for runs with a position target; :func:`plot_overview` the whole
flight from reset.

References in the law's own frames (the heading estimate, the barometric
altitude) are drawn shifted by one constant, the offset between that frame and
the truth at the first sample they are drawn for, so that they sit on the
truth's axis; the shape is the law's. The attitude command is the law's own
(``phi_cmd = mulsr(stick, STICK_TO_ANGLE_Q12, STICK_TO_ANGLE_Q12_SHIFT)``,
``firmware/law/step.py``), recomputed from the traced stick inputs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from emulator.testbed.flight.scenarios import Scenario  # noqa: E402
from emulator.testbed.flight.summary import CRASH_TILT_DEG, tilt_deg  # noqa: E402

BASELINE_STYLE = "--"
"""Line style of the non-adaptive baseline (dashed, as in the thesis)."""
ADAPTIVE_STYLE = "-"
"""Line style of the adaptive law (solid, as in the thesis)."""
ROTOR_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
"""Colours of rotors 1..6 (motor and lambda_hat panels)."""
AXIS_COLOURS = ("tab:blue", "tab:orange", "tab:green")
"""Colours of the three axes (roll / north / p, pitch / east / q, yaw / up / r)."""
REFERENCE_STYLE: dict[str, Any] = {"linestyle": ":", "linewidth": 1.6, "alpha": 0.9}
"""How a reference or command is drawn: dotted, in its quantity's colour."""
PRE_EVENT_S = 1.0
"""Pre-event hover shown before the first event, s (the thesis's figures: event at 1 s)."""
POST_CRASH_S = 1.0
"""When every run crashed, the figure ends this long after the last crash, s: the
plant stops moving at a crash (docs/plant.md), so the rest of the run is flat."""
MARKER_STYLE: dict[str, dict[str, Any]] = {
    "event": {"color": "black", "linestyle": "-", "linewidth": 0.9},
    "waypoint": {"color": "tab:purple", "linestyle": "--", "linewidth": 0.9},
    "pilot": {"color": "tab:cyan", "linestyle": "-.", "linewidth": 0.9},
    "crash": {"color": "red", "linestyle": "-", "linewidth": 1.6},
}
"""Vertical-line style of each marker kind (gid ``marker:<kind>`` on every artist)."""
MODE_ATTITUDE = 2
MODE_ALT_HOLD = 3
MODE_POSITION = 4
"""The law's ``mode`` output (``firmware/law/step.py``): 2 attitude, 3 altitude hold,
4 position."""
Q19 = float(1 << 19)
Q7_MM = float(1 << 7) * 1000.0
"""``z_ref_q7`` / ``z_q7`` (mm, Q7) -> m."""
DEFAULT_GAIN_SET = "hexamac"
"""Name of the law's generated gains (``firmware/law_constants.py``) in the titles, when
the summary names no other gain set."""
GAIN_SET_KEYS = ("gain_set",)
"""Summary fields that may name the gain set flown (the first one present and a string).
(``params_file`` is not one: the settings a ``--params`` file changes hold no gains, the
law's are generated constants; the title lists it with the overrides.)"""


def style_of(controller: str) -> str:
    """Line style of a run flown by ``controller``: baseline dashed, the adaptive law solid."""
    return BASELINE_STYLE if controller == "baseline" else ADAPTIVE_STYLE


# --- what is marked ----------------------------------------------------------------------


@dataclass(frozen=True)
class Marker:
    """A vertical line on every panel: ``t_s`` s since the trial start, named ``text``.

    ``kind``: "event" (a fault or disturbance), "waypoint", "pilot" (a labelled stick
    action) or "crash" (see :data:`MARKER_STYLE`).
    """

    t_s: float
    text: str
    kind: str


def _event_text(sc: Scenario) -> list[tuple[float, str]]:
    """(t_s, text) per event time: the descriptions without their ``t=..s`` prefix, those
    at the same instant joined; effectiveness changes at one instant in one phrase."""
    by_t: dict[float, list[Any]] = {}
    for e in sc.events:
        by_t.setdefault(e.t_s, []).append(e)
    out = []
    for t, evs in sorted(by_t.items()):
        eff = [e for e in evs if e.kind == "propeller_effectiveness"]
        parts = []
        if len(eff) > 1:
            props = ",".join(str(e.propeller) for e in eff)
            pcts = "/".join(f"{e.effectiveness:.0%}".rstrip("%") for e in eff)
            parts.append(f"propellers {props} at {pcts} %")
        parts += [e.describe().split(" ", 1)[1] for e in evs if not (len(eff) > 1 and e in eff)]
        out.append((t, "; ".join(parts)))
    return out


def scenario_markers(sc: Scenario) -> list[Marker]:
    """Every marker of ``sc``, times in s since the trial start (negative before it):
    its events, its waypoints (offset north, east, up from the hold point) and its
    labelled pilot actions (arming, take-off, stick steps, landing; not the boot, the
    trial start or the end of the timeline)."""
    out = [Marker(t, text, "event") for t, text in _event_text(sc)]
    if sc.vision is not None:
        for w in sc.vision.waypoints:
            n, e, d = w.offset_ned_m
            out.append(Marker(w.t_s, f"target {n:+g} m N, {e:+g} m E, {-d:+g} m up", "waypoint"))
    t0 = sc.trial_start_s
    for label, t in sc.pilot.label_times().items():
        if label in ("boot", "trial", "end"):
            continue
        out.append(Marker(t - t0, f"pilot: {label.replace('_', ' ')}", "pilot"))
    return sorted(out, key=lambda m: m.t_s)


def first_event_s(sc: Scenario) -> float | None:
    """Time of the first event, waypoint or pilot action at or after the trial start, s
    since the trial start (None: the trial has none, e.g. the hover)."""
    times = [m.t_s for m in scenario_markers(sc) if m.t_s >= 0.0]
    return min(times) if times else None


def crash_marker(
    summary: Mapping[str, Any] | None,
    traj: Mapping[str, np.ndarray] | None,
    trial_start_s: float,
    run: str = "",
) -> Marker | None:
    """The crash of a run, or None if it did not crash.

    From ``summary["crash"]`` (``{"t_s", "after_trial_s", "cause"}``) when the summary
    has it; else, when ``summary["crashed"]``, from ``plant_crashed_at_s`` and
    ``crash_reason`` (the plant's word), else from the first sample of ``traj`` tilted
    beyond :data:`~emulator.testbed.flight.summary.CRASH_TILT_DEG`, else at the end of
    the trajectory with the time unknown. ``run`` names the run in the text.
    """
    if summary is None:
        return None
    who = f" of {run}" if run else ""
    crash = summary.get("crash")
    if isinstance(crash, Mapping):
        after = crash.get("after_trial_s")
        t = float(after) if after is not None else float(crash["t_s"]) - trial_start_s
        return Marker(
            t,
            f"crash{who} {t:.2f} s after the trial start: {crash.get('cause') or 'cause not given'}",
            "crash",
        )
    if not summary.get("crashed"):
        return None
    at = summary.get("plant_crashed_at_s")
    if at is not None:
        t = float(at) - trial_start_s
        cause = str(summary.get("crash_reason") or "the plant reports a crash")
        return Marker(t, f"crash{who} {t:.2f} s after the trial start: {cause}", "crash")
    if traj is not None and len(traj["t_s"]):
        tilt = tilt_deg(traj["euler_rad"])
        over = np.nonzero(tilt > CRASH_TILT_DEG)[0]
        if len(over):
            t = float(traj["t_s"][over[0]]) - trial_start_s
            return Marker(
                t,
                f"crash{who} {t:.2f} s after the trial start: tilt over {CRASH_TILT_DEG:g} deg",
                "crash",
            )
        t = float(traj["t_s"][-1]) - trial_start_s
        return Marker(t, f"crashed{who} (time not recorded; marked at the end)", "crash")
    return None


def figure_title(sc: Scenario, summary: Mapping[str, Any] | None, extra: str = "") -> str:
    """Two lines: scenario, thesis figure and description; controller, law, gain set, seed,
    plant configuration and the overrides of the scenario's defaults that the summary
    records (``--controller``, ``--law``, ``--plant-variation``, ``--vision``, ``--params``,
    ``--seconds``)."""
    s = summary or {}
    head = f"{sc.name}" + (f" (cf. thesis figure {sc.figure})" if sc.figure else "")
    head += f": {sc.description}"
    controller = str(s.get("controller") or sc.controller)
    gains = next(
        (str(s[k]) for k in GAIN_SET_KEYS if isinstance(s.get(k), str) and s.get(k)),
        DEFAULT_GAIN_SET,
    )
    law = s.get("law")
    parts = [f"controller {controller}"]
    if isinstance(law, str) and law:
        parts.append(f"law {law}")
    parts += [f"gains {gains}", f"seed {s.get('seed', '?')}"]
    plant = str(s.get("plant_config") or sc.plant_config)
    parts.append(f"plant {plant}" + (" (NOT THE HARDWARE)" if plant == "reversible" else ""))
    over = []
    if controller != sc.controller:
        over.append(f"--controller {controller}")
    if isinstance(law, str) and law and law != "hexamac":
        over.append(f"--law {law}")
    if s.get("plant_variation_seed") is not None:
        over.append(f"--plant-variation {s['plant_variation_seed']}")
    if s.get("vision") not in (None, "truth"):
        lat = s.get("vision_latency_ms")
        over.append(f"--vision {s['vision']}" + (f" ({lat:g} ms latency)" if lat else ""))
    if isinstance(s.get("params_file"), str):
        changed = s.get("params") or {}
        fields = ", ".join(f"{k} {v}" for k, v in changed.items()) if changed else "factory"
        over.append(f"--params {Path(s['params_file']).name} ({fields})")
    sim = s.get("sim_seconds")  # since reset; --seconds counts the trial
    if isinstance(sim, int | float) and not math.isclose(sim, sc.default_seconds, abs_tol=1e-6):
        over.append(f"--seconds {sim - sc.trial_start_s:g} (trial of {sc.trial_s:g} s)")
    parts.append("overrides: " + (", ".join(over) if over else "none"))
    if extra:
        parts.append(extra)
    return head + "\n" + " | ".join(parts)


# --- references from the law trace -------------------------------------------------------


def law_references(law: Mapping[str, np.ndarray], f_cpu_hz: int) -> dict[str, np.ndarray]:
    """The law's commands per law step, from ``law_trace.npz``'s arrays.

    ``t_s`` (emulated s since reset); ``roll_cmd_deg`` / ``pitch_cmd_deg``: the stick
    attitude command where the law uses it (modes attitude and altitude hold), NaN
    elsewhere; ``yaw_ref_deg``: the heading reference in the law's heading frame (NaN
    on the ground); ``yaw_est_deg``: the law's heading estimate; ``alt_ref_m`` /
    ``alt_obs_m``: the law's altitude reference and observer (up, m, the law's frame)
    in altitude hold, NaN elsewhere. Empty arrays when the trace has no rows.
    """
    from firmware import law_constants as C

    t = np.asarray(law["cycle"], dtype=np.int64) / float(f_cpu_hz)
    mode = np.asarray(law["LawOutputs.mode"], dtype=np.int64)
    att = (mode == MODE_ATTITUDE) | (mode == MODE_ALT_HOLD)
    k, sh = int(C.STICK_TO_ANGLE_Q12), int(C.STICK_TO_ANGLE_Q12_SHIFT)
    full = int(C.STICK_FULL)

    def cmd(stick: np.ndarray) -> np.ndarray:
        s = np.clip(np.asarray(stick, dtype=np.int64), -full, full)
        q12 = (s * k + (1 << (sh - 1))) >> sh  # mulsr of firmware/cint.py (no wrap: small)
        return np.where(att, np.degrees(q12 / 4096.0), np.nan)

    airborne = mode >= MODE_ATTITUDE
    hold = mode == MODE_ALT_HOLD
    return {
        "t_s": t,
        "roll_cmd_deg": cmd(law["LawInputs.stick_roll"]),
        "pitch_cmd_deg": cmd(law["LawInputs.stick_pitch"]),
        "yaw_ref_deg": np.where(
            airborne, np.degrees(law["LawStateNext.psi_ref_q19"] / Q19), np.nan
        ),
        "yaw_est_deg": np.degrees(np.asarray(law["LawOutputs.psi_q12"], dtype=float) / 4096.0),
        "alt_ref_m": np.where(hold, -np.asarray(law["LawStateNext.z_ref_q7"]) / Q7_MM, np.nan),
        "alt_obs_m": np.where(hold, -np.asarray(law["LawStateNext.z_q7"]) / Q7_MM, np.nan),
    }


def _aligned(ref: np.ndarray, law_frame: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """``ref`` (law frame) moved onto the truth's axis by the frame offset at its first
    finite sample (``truth - law_frame`` there): one constant, the shape unchanged."""
    ok = np.nonzero(np.isfinite(ref) & np.isfinite(law_frame) & np.isfinite(truth))[0]
    if not len(ok):
        return np.full_like(ref, np.nan)
    i = ok[0]
    return ref + (truth[i] - law_frame[i])


# --- the trial figure --------------------------------------------------------------------


def _window(
    runs: Sequence[tuple[str, Mapping[str, np.ndarray], str]],
    trial_start_s: float,
    anchor_s: float,
    pre_s: float,
    crashes: Sequence[Marker | None],
) -> tuple[float, float, bool]:
    """(start, end) of the time axis, s since the trial start, and whether the end was
    moved to :data:`POST_CRASH_S` after the last crash (every run crashed)."""
    lo = anchor_s - pre_s
    ends = [float(tr["t_s"][-1]) - trial_start_s for _, tr, _ in runs if len(tr["t_s"])]
    hi = max(ends) if ends else lo + 1.0
    clipped = False
    if crashes and all(c is not None for c in crashes):
        last = max(c.t_s for c in crashes if c is not None) + POST_CRASH_S
        clipped = last < hi
        hi = min(hi, last)
    return lo, max(hi, lo + 0.5), clipped


STRIP_ROW_IN = 0.2
"""Height of one row of the marker strip, inches."""


def _figure_with_strip(
    heights_in: Sequence[float], markers: Sequence[Marker], lo: float, hi: float
) -> tuple[Figure, Any, list[Any]]:
    """A figure of panels ``heights_in`` (inches) under a strip that names the markers
    in [lo, hi], one row each, at their times: (figure, strip axes, panel axes)."""
    n = max(1, len([m for m in markers if lo <= m.t_s <= hi]))
    strip_h = 0.15 + STRIP_ROW_IN * n
    hs = [strip_h, *heights_in]
    fig, axes = plt.subplots(
        len(hs), 1, figsize=(10.0, sum(hs) + 1.2), sharex=True,
        gridspec_kw={"height_ratios": hs},
    )  # fmt: skip
    return fig, axes[0], list(axes[1:])


def _draw_markers(
    strip: Any, axes: Sequence[Any], markers: Sequence[Marker], lo: float, hi: float
) -> None:
    """Each marker in [lo, hi] as a vertical line on every panel and named in ``strip``,
    one row per marker in time order (gid ``marker:<kind>`` on lines and texts)."""
    shown = sorted((m for m in markers if lo <= m.t_s <= hi), key=lambda m: m.t_s)
    for ax in [strip, *axes]:
        for m in shown:
            ax.axvline(m.t_s, gid=f"marker:{m.kind}", **MARKER_STYLE[m.kind])
    n = max(1, len(shown))
    for i, m in enumerate(shown):
        right = (m.t_s - lo) > 0.6 * (hi - lo)
        strip.text(
            m.t_s, n - i - 0.5, f" {m.text} ", ha="right" if right else "left",
            va="center", fontsize=7,
            color=MARKER_STYLE[m.kind]["color"], gid=f"marker:{m.kind}",
            fontweight="bold" if m.kind == "crash" else "normal",
        )  # fmt: skip
    strip.set_ylim(0, n)
    strip.set_yticks([])
    strip.set_ylabel("events", fontsize=7, rotation=0, ha="right", va="center")
    strip.tick_params(axis="x", length=0)
    if not shown:
        strip.text(0.5, 0.5, "no event in this window", transform=strip.transAxes,
                   ha="center", va="center", fontsize=7, color="grey")  # fmt: skip


def _fit_strip_texts(fig: Figure, strip: Any) -> None:
    """After the layout: a marker's name that runs past the strip's right end is put on
    the other side of its line, and one that then runs past the left end starts at it."""
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]  # Agg has one
    box = strip.get_window_extent(renderer)
    lo, _ = strip.get_xlim()
    for t in strip.texts:
        if not str(t.get_gid()).startswith("marker:"):
            continue
        ext = t.get_window_extent(renderer)
        if t.get_ha() == "left" and ext.x1 > box.x1:
            t.set_ha("right")
            ext = t.get_window_extent(renderer)
        if ext.x0 < box.x0:
            t.set_ha("left")
            t.set_x(lo)


def trial_figure(
    runs: Sequence[tuple[str, Mapping[str, np.ndarray], str]],
    trial_start_s: float,
    title: str,
    event_s: float | None = 1.0,
    adaptive: Mapping[str, Mapping[str, np.ndarray] | None] | None = None,
    markers: Sequence[Marker] = (),
    crashes: Mapping[str, Marker | None] | None = None,
    law: Mapping[str, np.ndarray] | None = None,
    f_cpu_hz: int = 20_000_000,
    pre_s: float = PRE_EVENT_S,
) -> Figure:
    """The trial figure of ``runs`` = [(label, trajectory, line style)] (not saved).

    ``event_s``: the first event, s since the trial start (the window starts ``pre_s``
    before it and the motor offsets are taken from the ``pre_s`` before it; None: the
    trial start). ``markers``: the scenario's (:func:`scenario_markers`); ``crashes``:
    per run label, its crash marker or None. ``law``: the first run's
    ``law_trace.npz`` arrays, for its references (``f_cpu_hz`` turns cycles into s).
    ``adaptive``: per run label, its ``adaptive_trace.npz`` arrays (or None); any run
    that has them adds the lambda_hat panel (estimate solid, truth dotted).
    """
    anchor = 0.0 if event_s is None else float(event_s)
    crash_list = [(crashes or {}).get(label) for label, _, _ in runs]
    lo, hi, clipped = _window(runs, trial_start_s, anchor, pre_s, crash_list if crashes else [])
    lam_runs = [(lb, a) for lb, a in (adaptive or {}).items() if a is not None and len(a["t_s"])]
    all_markers = list(markers) + [c for c in crash_list if c is not None]
    heights = [2.3, 2.0, 1.5, 2.0, 2.3] + ([2.0] if lam_runs else [])
    fig, strip, axes = _figure_with_strip(heights, all_markers, lo, hi)
    ax_att, ax_pos, ax_up, ax_rate, ax_mot = axes[:5]
    first = True
    drawn = 0
    held = False
    for _label, traj, style_of_run in runs:
        style = style_of_run if len(runs) > 1 else "-"  # the style tells runs apart
        t_all = traj["t_s"] - trial_start_s
        sel = (t_all >= lo - 1e-9) & (t_all <= hi + 1e-9)
        t = t_all[sel]
        if not len(t):
            continue
        drawn += 1
        euler = np.degrees(traj["euler_rad"][sel])
        pos = traj["pos_ned_m"][sel]
        tgt = traj["target_ned_m"][sel] if "target_ned_m" in traj else np.full_like(pos, np.nan)
        i0 = min(int(np.searchsorted(t, 0.0)), len(t) - 1)
        has_hold = bool(np.all(np.isfinite(tgt[i0])))
        held = held or has_hold
        origin = tgt[i0] if has_hold else pos[0]
        rel = pos - origin
        rates = np.degrees(traj["rates_rad_s"][sel])
        lw = 1.3
        for k, name in enumerate(("roll", "pitch", "yaw")):
            ax_att.plot(t, euler[:, k], style, color=AXIS_COLOURS[k], lw=lw,
                        label=name if first else None)  # fmt: skip
            ax_rate.plot(t, rates[:, k], style, color=AXIS_COLOURS[k], lw=lw,
                         label="pqr"[k] if first else None)  # fmt: skip
        for k, name in enumerate(("north", "east")):
            ax_pos.plot(t, rel[:, k], style, color=AXIS_COLOURS[k], lw=lw,
                        label=name if first else None)  # fmt: skip
        ax_up.plot(t, -rel[:, 2], style, color=AXIS_COLOURS[2], lw=lw,
                   label="up" if first else None)  # fmt: skip
        if first:
            trel = tgt - origin
            fin = np.all(np.isfinite(trel), axis=1)
            for ax, ks in ((ax_pos, (0, 1)), (ax_up, (2,))):
                if np.any(fin) and np.allclose(trel[fin][:, ks], 0.0, atol=1e-6):
                    ax.plot(t, np.where(fin, 0.0, np.nan), color="grey",
                            label="target (the hold point)", gid="reference",
                            **REFERENCE_STYLE)  # fmt: skip
                elif np.any(fin):
                    for k in ks:
                        v = -trel[:, 2] if k == 2 else trel[:, k]
                        ax.plot(t, v, color=AXIS_COLOURS[k],
                                label=f"{('north', 'east', 'up')[k]} target",
                                gid="reference", **REFERENCE_STYLE)  # fmt: skip
            if law is not None and len(law.get("cycle", ())):
                _draw_law_references(ax_att, ax_up, law, f_cpu_hz, traj, trial_start_s, lo, hi,
                                     origin_up=-origin[2], have_target=bool(np.any(fin)))  # fmt: skip
        mot = np.asarray(traj["motor_setpoint"][sel], dtype=float)
        if mot.ndim == 2 and mot.shape[1]:
            pre = (t >= anchor - pre_s - 1e-9) & (t < anchor)
            base = np.nanmean(mot[pre], axis=0) if np.any(pre) else mot[0]
            for k in range(min(mot.shape[1], 6)):
                off = mot[:, k] - base[k]
                ax_mot.plot(t, off, style, color=ROTOR_COLOURS[k], linewidth=0.5,
                            alpha=0.3, gid=f"motor{k + 1}")  # fmt: skip
                ax_mot.plot(
                    t, moving_mean(off, MOTOR_MEAN_SAMPLES), style, color=ROTOR_COLOURS[k],
                    linewidth=1.2, label=f"#{k + 1} (hover {base[k]:.1f})" if first else None,
                    gid=f"motor{k + 1}-mean",
                )  # fmt: skip
        first = False
    if lam_runs:
        _draw_lambda(axes[5], lam_runs, runs, trial_start_s, lo, hi)
    if not drawn:
        ends = [float(tr["t_s"][-1]) for _, tr, _ in runs if len(tr["t_s"])]
        ax_att.text(
            0.5, 0.5,
            f"no sample in this window: the run ends {max(ends, default=0.0):g} s after reset,"
            f" the window starts {trial_start_s + lo:g} s after reset",
            transform=ax_att.transAxes, ha="center", va="center", fontsize=8, gid="no-data",
        )  # fmt: skip
    where = "the hold point" if held else "the window start"
    ax_att.set_ylabel("attitude (deg)\ncommand dotted")
    dotted = "\ntarget dotted" if held else ""
    ax_pos.set_ylabel(f"horizontal position\nfrom {where} (m){dotted}")
    ax_up.set_ylabel(f"height from\n{where} (m)\n{'target' if held else 'reference'} dotted")
    ax_rate.set_ylabel("body rate (deg/s)")
    ax_mot.set_ylabel(
        "propeller command\nminus pre-event mean\n(BL-Ctrl units; faint: every\n"
        f"sample, bold: mean of the\nlast {1000 * MOTOR_MEAN_SAMPLES / 128:g} ms)"
    )
    ax_mot.axhline(0.0, color="grey", linewidth=0.5)
    axes[-1].set_xlabel(
        "emulated time from trial start (s)"
        + (
            f"; the figure ends {POST_CRASH_S:g} s after the crash (the plant stops)"
            if clipped
            else ""
        )
    )
    axes[-1].set_xlim(lo, hi)
    _draw_markers(strip, axes, all_markers, lo, hi)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    if len(runs) > 1:
        styles: list[Any] = [st for _, _, st in runs]  # matplotlib's stubs want a Literal
        handles = [Line2D([], [], color="black", linestyle=st) for st in styles]
        fig.legend(handles, [lb for lb, _, _ in runs], loc="upper right", fontsize=7,
                   ncol=len(runs), bbox_to_anchor=(0.99, 0.995))  # fmt: skip
    fig.suptitle(title, fontsize=8.5, x=0.01, ha="left")
    fig.tight_layout()
    _fit_strip_texts(fig, strip)
    return fig


MOTOR_MEAN_SAMPLES = 8
"""Trailing mean of the motor offsets drawn bold over the faint raw samples (samples at
128 Hz: 1/16 s): the setpoints are integers and toggle by 1-2 units at hover, which as
raw lines hides a response of a few units. Trailing, so that nothing moves before the
event; the price is a lag of half the window (31 ms)."""


def moving_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Trailing mean of ``x`` over its last ``n`` samples (fewer at the start)."""
    x = np.asarray(x, dtype=float)
    if n <= 1 or len(x) == 0:
        return x
    c = np.concatenate(([0.0], np.cumsum(x)))
    i = np.arange(1, len(x) + 1)
    j = np.maximum(i - n, 0)
    return (c[i] - c[j]) / (i - j)


def _draw_law_references(
    ax_att: Any,
    ax_up: Any,
    law: Mapping[str, np.ndarray],
    f_cpu_hz: int,
    traj: Mapping[str, np.ndarray],
    trial_start_s: float,
    lo: float,
    hi: float,
    origin_up: float,
    have_target: bool,
) -> None:
    """The law's attitude command, heading reference and estimate and (without a target)
    altitude reference, on the truth's axes (module docstring)."""
    ref = law_references(law, f_cpu_hz)
    tl = ref["t_s"] - trial_start_s
    sel = (tl >= lo - 1e-9) & (tl <= hi + 1e-9)
    if not np.any(sel):
        return
    t = tl[sel]
    tt = traj["t_s"]
    for k, key, name in ((0, "roll_cmd_deg", "roll"), (1, "pitch_cmd_deg", "pitch")):
        v = ref[key][sel]
        if np.any(np.isfinite(v)):
            ax_att.plot(t, v, color=AXIS_COLOURS[k], label=f"{name} command (sticks)",
                        gid="reference", **REFERENCE_STYLE)  # fmt: skip
    yaw_true = np.degrees(np.unwrap(traj["euler_rad"][:, 2]))
    yaw_t = np.interp(ref["t_s"][sel], tt, yaw_true)
    yaw_ref = ref["yaw_ref_deg"][sel]
    yaw_est = np.where(np.isfinite(yaw_ref), ref["yaw_est_deg"][sel], np.nan)
    yaw = _aligned(yaw_ref, yaw_est, yaw_t)
    if np.any(np.isfinite(yaw)):
        # the FC's heading estimate beside its reference: where the true yaw leaves both,
        # the heading estimate drifts (gyros alone), not the heading loop
        est = _aligned(yaw_est, yaw_est, yaw_t)
        ax_att.plot(t, est, color=AXIS_COLOURS[2], linestyle="-.", linewidth=0.8,
                    label="yaw, FC estimate", gid="estimate")  # fmt: skip
        ax_att.plot(t, yaw, color=AXIS_COLOURS[2], label="yaw reference (FC frame)",
                    gid="reference", **REFERENCE_STYLE)  # fmt: skip
    if not have_target:
        up_t = np.interp(ref["t_s"][sel], tt, -traj["pos_ned_m"][:, 2]) - origin_up
        alt = _aligned(ref["alt_ref_m"][sel], ref["alt_obs_m"][sel], up_t)
        if np.any(np.isfinite(alt)):
            ax_up.plot(t, alt, color=AXIS_COLOURS[2], label="altitude reference",
                        gid="reference", **REFERENCE_STYLE)  # fmt: skip


def _draw_lambda(
    ax: Any,
    lam_runs: Sequence[tuple[str, Mapping[str, np.ndarray]]],
    runs: Sequence[tuple[str, Mapping[str, np.ndarray], str]],
    trial_start_s: float,
    lo: float,
    hi: float,
) -> None:
    """lambda_hat per rotor (solid) and the plant's true effectiveness (dotted)."""
    truth_done = False
    by_label = {lb: tr for lb, tr, _ in runs}
    for j, (label, a) in enumerate(lam_runs):
        ta = a["t_s"] - trial_start_s
        sel = (ta >= lo - 1e-9) & (ta <= hi + 1e-9)
        lam = np.asarray(a["lambda_q14"], dtype=float)[sel] / 16384.0
        for k in range(6):
            ax.plot(ta[sel], lam[:, k], ADAPTIVE_STYLE, color=ROTOR_COLOURS[k], linewidth=0.9,
                    label=f"lambda_hat {k + 1}" if j == 0 else None)  # fmt: skip
        run = by_label.get(label)
        if run is not None and "rotor_effectiveness_true" in run and not truth_done:
            tt = run["t_s"] - trial_start_s
            st = (tt >= lo - 1e-9) & (tt <= hi + 1e-9)
            eff = run["rotor_effectiveness_true"][st]
            for k in range(6):
                ax.plot(tt[st], eff[:, k], ":", color=ROTOR_COLOURS[k], linewidth=1.2)
            truth_done = True
    ax.set_ylabel("lambda_hat (solid)\ntrue effectiveness (dotted)")
    ax.set_ylim(-0.05, 1.6)


def plot_trials(
    runs: Sequence[tuple[str, Mapping[str, np.ndarray], str]],
    trial_start_s: float,
    title: str,
    path: Path,
    event_s: float | None = 1.0,
    adaptive: Mapping[str, Mapping[str, np.ndarray] | None] | None = None,
    markers: Sequence[Marker] = (),
    crashes: Mapping[str, Marker | None] | None = None,
    law: Mapping[str, np.ndarray] | None = None,
    f_cpu_hz: int = 20_000_000,
) -> Path:
    """Write :func:`trial_figure` of ``runs`` to ``path`` (PNG), return the path."""
    fig = trial_figure(
        runs, trial_start_s, title, event_s=event_s, adaptive=adaptive, markers=markers,
        crashes=crashes, law=law, f_cpu_hz=f_cpu_hz,
    )  # fmt: skip
    return save_figure(fig, path)


def save_figure(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110, bbox_inches="tight", format="png")
    plt.close(fig)
    return Path(path)


def runs_by_label(
    runs: Sequence[tuple[str, Mapping[str, np.ndarray], str]],
) -> list[tuple[str, Mapping[str, np.ndarray]]]:
    """(label, trajectory) of each run."""
    return [(label, traj) for label, traj, _ in runs]


# --- the ground track --------------------------------------------------------------------


def has_position_target(traj: Mapping[str, np.ndarray], trial_start_s: float) -> bool:
    """True when the run had a position target at some sample from the trial start on."""
    if "target_ned_m" not in traj or not len(traj["t_s"]):
        return False
    win = traj["t_s"] >= trial_start_s
    return bool(np.any(np.all(np.isfinite(traj["target_ned_m"][win]), axis=1)))


def ground_track_figure(
    runs: Sequence[tuple[str, Mapping[str, np.ndarray], str]],
    trial_start_s: float,
    title: str,
    event_s: float | None = 1.0,
    markers: Sequence[Marker] = (),
    crashes: Mapping[str, Marker | None] | None = None,
    pre_s: float = PRE_EVENT_S,
) -> Figure | None:
    """North against east (m, from the hold point) over the trial figure's window, the
    targets, and where each marker and crash happened; None if no run has a target."""
    runs = [r for r in runs if has_position_target(r[1], trial_start_s)]
    if not runs:
        return None
    anchor = 0.0 if event_s is None else float(event_s)
    crash_list = [(crashes or {}).get(label) for label, _, _ in runs]
    lo, hi, clipped = _window(runs, trial_start_s, anchor, pre_s, crash_list if crashes else [])
    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    origin = None
    for j, (label, traj, style_of_run) in enumerate(runs):
        style = style_of_run if len(runs) > 1 else "-"
        t = traj["t_s"] - trial_start_s
        sel = (t >= lo - 1e-9) & (t <= hi + 1e-9)
        pos = traj["pos_ned_m"][sel]
        tgt = traj["target_ned_m"][sel]
        ts = t[sel]
        if not len(pos):
            continue
        if origin is None:
            ok = np.nonzero(np.all(np.isfinite(tgt), axis=1) & (ts >= 0.0))[0]
            origin = tgt[ok[0]] if len(ok) else pos[0]
        rel = pos - origin
        ax.plot(rel[:, 1], rel[:, 0], style, color="black", lw=1.2, label=label, gid="track")
        if j == 0:
            stars = _track_targets(ax, ts, tgt - origin)
            _track_seconds(ax, ts, rel, avoid=stars)
            for m in markers:  # waypoints are the targets' stars
                if lo <= m.t_s <= hi and m.kind != "waypoint":
                    i = min(int(np.searchsorted(ts, m.t_s)), len(rel) - 1)
                    c = MARKER_STYLE[m.kind]["color"]
                    ax.plot(rel[i, 1], rel[i, 0], "^", color=c, ms=7, zorder=4)
                    ax.annotate(f"{m.text} ({m.t_s:g} s)", (rel[i, 1], rel[i, 0]), fontsize=7,
                                color=c, xytext=(6, -4), textcoords="offset points")  # fmt: skip
        ax.plot(rel[0, 1], rel[0, 0], "o", color="black", ms=6, zorder=5,
                label=f"start ({lo:+.1f} s)" if j == 0 else None)  # fmt: skip
        ax.plot(rel[-1, 1], rel[-1, 0], "s", mfc="white", mec="black", ms=7, zorder=5,
                label=f"end ({ts[-1]:+.1f} s)" if j == 0 else None)  # fmt: skip
        c_m = (crashes or {}).get(label)
        if c_m is not None and lo <= c_m.t_s <= hi + 1e-9:
            i = min(int(np.searchsorted(ts, c_m.t_s)), len(rel) - 1)
            ax.plot(rel[i, 1], rel[i, 0], "X", color="red", ms=10, gid="marker:crash", zorder=6)
            ax.annotate(c_m.text, (rel[i, 1], rel[i, 0]), fontsize=7, color="red",
                        xytext=(6, -12), textcoords="offset points")  # fmt: skip
    ax.set_xlabel("east from hold point (m)")
    ax.set_ylabel("north from hold point (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(title + f"\nground track, {lo:+.1f} s to {hi:+.1f} s from the trial start",
                 fontsize=7.5, loc="left")  # fmt: skip
    fig.tight_layout()
    return fig


def _track_targets(ax: Any, t: np.ndarray, trel: np.ndarray) -> list[tuple[float, float]]:
    """Each target in force in the window as a star, named with the time it took effect;
    returns their (east, north)."""
    fin = np.all(np.isfinite(trel), axis=1)
    idx = np.nonzero(fin)[0]
    if not len(idx):
        return []
    starts = [idx[0]] + [i for i in idx[1:] if not np.allclose(trel[i], trel[i - 1], atol=1e-6)]
    for n, i in enumerate(starts):
        ax.plot(trel[i, 1], trel[i, 0], "*", color="tab:purple", ms=14, linestyle="none",
                gid="target", zorder=3, label="target" if n == 0 else None)  # fmt: skip
        n_, e_, d_ = trel[i]
        what = (
            "hold point"
            if np.allclose(trel[i], 0.0, atol=1e-6)
            else f"target from {t[i]:g} s\n({n_:+g} m N, {e_:+g} m E, {-d_:+g} m up)"
        )
        ax.annotate(what, (trel[i, 1], trel[i, 0]), fontsize=7, color="tab:purple",
                    xytext=(10, -6), textcoords="offset points", va="top", zorder=7,
                    bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none", "pad": 1})  # fmt: skip
    return [(float(trel[i, 1]), float(trel[i, 0])) for i in starts]


def _track_seconds(
    ax: Any, t: np.ndarray, rel: np.ndarray, avoid: Sequence[tuple[float, float]] = ()
) -> None:
    """A dot on the track at every whole second, labelled where the label does not crowd
    an earlier one or a point of ``avoid`` (east, north)."""
    span = float(np.ptp(rel[:, :2])) if len(rel) > 1 else 0.0
    gap = 0.06 * max(span, 1e-3)
    taken = list(avoid)
    for sec in np.arange(np.ceil(t[0]), np.floor(t[-1]) + 1.0):
        i = min(int(np.searchsorted(t, sec)), len(rel) - 1)
        x, y = float(rel[i, 1]), float(rel[i, 0])
        ax.plot(x, y, ".", color="grey", ms=5, zorder=2)
        if all(float(np.hypot(x - a, y - b)) > gap for a, b in taken):
            ax.annotate(f"{sec:g} s", (x, y), fontsize=6.5, color="dimgrey", xytext=(-4, 4),
                        textcoords="offset points", ha="right")  # fmt: skip
            taken.append((x, y))


def plot_ground_track(
    runs: Sequence[tuple[str, Mapping[str, np.ndarray], str]],
    trial_start_s: float,
    title: str,
    path: Path,
    event_s: float | None = 1.0,
    markers: Sequence[Marker] = (),
    crashes: Mapping[str, Marker | None] | None = None,
) -> Path | None:
    """Write :func:`ground_track_figure` to ``path``; None (nothing written) without a target."""
    fig = ground_track_figure(runs, trial_start_s, title, event_s, markers, crashes)
    return None if fig is None else save_figure(fig, path)


# --- the whole flight --------------------------------------------------------------------


def overview_figure(
    traj: Mapping[str, np.ndarray],
    title: str,
    markers: Sequence[Marker] = (),
    trial_start_s: float = 0.0,
    law: Mapping[str, np.ndarray] | None = None,
    f_cpu_hz: int = 20_000_000,
) -> Figure:
    """Whole flight from reset (emulated s): height with the law's estimate and altitude
    reference, attitude, and the six motor commands as their mean with the band from
    the lowest to the highest; ``markers`` (s since the trial start) on every panel,
    the trial start among them."""
    t = traj["t_s"]
    marks = [Marker(trial_start_s + m.t_s, m.text, m.kind) for m in markers]
    marks.append(Marker(trial_start_s, "trial start (t = 0)", "pilot"))
    lo, hi = (float(t[0]), float(t[-1])) if len(t) else (0.0, 1.0)
    fig, strip, axes = _figure_with_strip([2.2, 2.2, 2.2], marks, lo, hi)
    axes[0].plot(t, -traj["pos_ned_m"][:, 2], label="truth (up from reset)")
    if "est_alt_m" in traj:
        axes[0].plot(t, traj["est_alt_m"], "--", label="law's estimate (baro frame)")
    if law is not None and len(law.get("cycle", ())):
        ref = law_references(law, f_cpu_hz)
        axes[0].plot(ref["t_s"], ref["alt_ref_m"], color="tab:green",
                     label="law's altitude reference (alt hold)", **REFERENCE_STYLE)  # fmt: skip
    axes[0].set_ylabel("height (m)")
    e = np.degrees(traj["euler_rad"])
    for k, name in enumerate(("roll", "pitch", "yaw")):
        axes[1].plot(t, e[:, k], color=AXIS_COLOURS[k], label=name)
    if "est_euler_rad" in traj:
        ee = np.degrees(traj["est_euler_rad"])
        for k, name in enumerate(("roll", "pitch")):
            axes[1].plot(t, ee[:, k], ":", color=AXIS_COLOURS[k], label=f"{name} estimate")
    axes[1].set_ylabel("attitude (deg)")
    mot = np.asarray(traj["motor_setpoint"], dtype=float)
    if len(mot):
        axes[2].fill_between(t, mot.min(axis=1), mot.max(axis=1), color="tab:blue", alpha=0.3,
                             label="lowest to highest of the six")  # fmt: skip
        axes[2].plot(t, mot.mean(axis=1), color="tab:blue", lw=1.0, label="mean of the six")
    axes[2].set_ylabel("propeller commands\n(BL-Ctrl setpoints)")
    axes[2].set_xlabel("emulated time since reset (s)")
    _draw_markers(strip, axes, marks, lo, hi)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.suptitle(title, fontsize=8.5, x=0.01, ha="left")
    fig.tight_layout()
    _fit_strip_texts(fig, strip)
    return fig


def plot_overview(
    traj: Mapping[str, np.ndarray],
    title: str,
    path: Path,
    markers: Sequence[Marker] = (),
    trial_start_s: float = 0.0,
    law: Mapping[str, np.ndarray] | None = None,
    f_cpu_hz: int = 20_000_000,
) -> Path:
    """Write :func:`overview_figure` to ``path`` (PNG), return the path."""
    return save_figure(overview_figure(traj, title, markers, trial_start_s, law, f_cpu_hz), path)

"""PNG figures laid out like the thesis's figures 6.7-6.18 (matplotlib, Agg backend).

Information: the thesis's simulation figures show the response from steady
hover against time, ``t = 0`` at the trial start and the event at ``t = 1 s``,
with the adaptive controller solid and the non-adaptive baseline dashed.
Each figure here has the same time axis and one panel per quantity: attitude
(roll, pitch, yaw in deg), position (north, east, up in m, relative to the
hold point), angular rates (deg/s) and the six propeller commands (BL-Ctrl
setpoints). :func:`plot_trials` overlays several runs (the adaptive law solid,
the baseline dashed, same scenario and seed) and, when a run has the adaptive
law's outputs, adds a panel of lambda_hat per rotor (solid) against the plant's
true effectiveness (dotted, same colour).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

BASELINE_STYLE = "--"
"""Line style of the non-adaptive baseline (dashed, as in the thesis)."""
ADAPTIVE_STYLE = "-"
"""Line style of the adaptive law (solid, as in the thesis)."""
ROTOR_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
"""Colours of rotors 1..6 in the lambda_hat panel."""


def style_of(controller: str) -> str:
    """Line style of a run flown by ``controller``: baseline dashed, the adaptive law solid."""
    return BASELINE_STYLE if controller == "baseline" else ADAPTIVE_STYLE


def plot_trials(
    runs: Sequence[tuple[str, Mapping[str, np.ndarray], str]],
    trial_start_s: float,
    title: str,
    path: Path,
    event_s: float | None = 1.0,
    adaptive: Mapping[str, Mapping[str, np.ndarray] | None] | None = None,
) -> Path:
    """Write one figure of ``runs`` = [(label, trajectory, line style)], return its path.

    ``adaptive``: per run label, its ``adaptive_trace.npz`` arrays (or None); any run
    that has them adds the lambda_hat panel (estimate solid, truth dotted).
    """
    lam_runs = [(lb, a) for lb, a in (adaptive or {}).items() if a is not None and len(a["t_s"])]
    n_ax = 5 if lam_runs else 4
    fig, axes = plt.subplots(n_ax, 1, figsize=(8.0, 12.0 if lam_runs else 10.0), sharex=True)
    ax_att, ax_pos, ax_rate, ax_mot = axes[:4]
    colours = ("tab:blue", "tab:orange", "tab:green")
    for label, traj, style in runs:
        t = traj["t_s"] - trial_start_s
        sel = t >= -1.0
        t = t[sel]
        euler = np.degrees(traj["euler_rad"][sel])
        pos = traj["pos_ned_m"][sel]
        i0 = int(np.searchsorted(t, 0.0))
        origin = pos[min(i0, len(pos) - 1)] if len(pos) else np.zeros(3)
        rel = pos - origin
        rates = np.degrees(traj["rates_rad_s"][sel])
        for k, name in enumerate(("roll", "pitch", "yaw")):
            ax_att.plot(t, euler[:, k], style, color=colours[k], label=f"{name} ({label})")
            ax_rate.plot(t, rates[:, k], style, color=colours[k], label=f"{'pqr'[k]} ({label})")
        for k, name in enumerate(("north", "east")):
            ax_pos.plot(t, rel[:, k], style, color=colours[k], label=f"{name} ({label})")
        ax_pos.plot(t, -rel[:, 2], style, color=colours[2], label=f"up ({label})")
        mot = traj["motor_setpoint"][sel]
        first = label == runs[0][0]
        for k in range(min(mot.shape[1], 6) if mot.ndim == 2 else 0):
            ax_mot.plot(
                t, mot[:, k], style, color=ROTOR_COLOURS[k], linewidth=0.8,
                label=f"#{k + 1}" if first else None,
            )  # fmt: skip
    if lam_runs:
        ax_lam = axes[4]
        truth_done = False
        for label, a in lam_runs:
            ta = a["t_s"] - trial_start_s
            sel = ta >= -1.0
            lam = np.asarray(a["lambda_q14"], dtype=float)[sel] / 16384.0
            for k in range(6):
                ax_lam.plot(
                    ta[sel], lam[:, k], ADAPTIVE_STYLE, color=ROTOR_COLOURS[k], linewidth=0.9,
                    label=f"lambda_hat {k + 1} ({label})",
                )  # fmt: skip
            run = dict(runs_by_label(runs)).get(label)
            if run is not None and "rotor_effectiveness_true" in run and not truth_done:
                tt = run["t_s"] - trial_start_s
                st = tt >= -1.0
                eff = run["rotor_effectiveness_true"][st]
                for k in range(6):
                    ax_lam.plot(tt[st], eff[:, k], ":", color=ROTOR_COLOURS[k], linewidth=1.2)
                truth_done = True
        ax_lam.set_ylabel("lambda_hat (solid)\ntrue effectiveness (dotted)")
        ax_lam.set_ylim(-0.05, 1.6)
    ax_att.set_ylabel("attitude (deg)")
    ax_pos.set_ylabel("position from hold (m)")
    ax_rate.set_ylabel("body rate (deg/s)")
    ax_mot.set_ylabel("propeller command\n(BL-Ctrl setpoint)")
    axes[-1].set_xlabel("time from trial start (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if event_s is not None:
            ax.axvline(event_s, color="grey", linewidth=0.6)
        ax.legend(fontsize=6, ncol=3, loc="best")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def runs_by_label(
    runs: Sequence[tuple[str, Mapping[str, np.ndarray], str]],
) -> list[tuple[str, Mapping[str, np.ndarray]]]:
    """(label, trajectory) of each run."""
    return [(label, traj) for label, traj, _ in runs]


def plot_overview(traj: Mapping[str, np.ndarray], title: str, path: Path) -> Path:
    """Whole-flight figure: height, tilt and motor commands from reset (s)."""
    fig, axes = plt.subplots(3, 1, figsize=(8.0, 7.0), sharex=True)
    t = traj["t_s"]
    axes[0].plot(t, -traj["pos_ned_m"][:, 2], label="truth")
    if "est_alt_m" in traj:
        axes[0].plot(t, traj["est_alt_m"], "--", label="estimate")
    axes[0].set_ylabel("height (m)")
    e = np.degrees(traj["euler_rad"])
    for k, name in enumerate(("roll", "pitch", "yaw")):
        axes[1].plot(t, e[:, k], label=name)
    if "est_euler_rad" in traj:
        ee = np.degrees(traj["est_euler_rad"])
        for k, name in enumerate(("roll", "pitch")):
            axes[1].plot(t, ee[:, k], ":", label=f"{name} estimate")
    axes[1].set_ylabel("attitude (deg)")
    mot = traj["motor_setpoint"]
    for k in range(mot.shape[1]):
        axes[2].plot(t, mot[:, k], linewidth=0.8, label=f"#{k + 1}")
    axes[2].set_ylabel("setpoints")
    axes[2].set_xlabel("time since reset (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, loc="best")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)

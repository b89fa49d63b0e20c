"""The figures of a mission flight (thesis 6.3.2, figures 6.5 and 6.6), matplotlib Agg.

Information: ``fcemu fly --scenario circuit --plot`` writes, beside the usual figures,

* ``<scenario>-mission.png``: the top view (east right, north up, one scale on both
  axes): the true path (blue), the landing sites (squares, named), and every
  touchdown (a cross at the true cg when the FlightCtrl reported it, numbered, with
  its horizontal error in cm) inside a 0.20 m circle (the thesis's landing accuracy);
* ``<scenario>-estimates.png``: like figure 6.6, the vision computer's position
  estimates sent in 'b' (green) and the truth (blue), north, east and height against
  time, with the touchdowns marked.

Everything is read from the flight's records (``trajectory.npz``, the estimates, the
summary's ``touchdown_*`` lists); nothing is recomputed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vision.mission import Site  # noqa: E402

ACCURACY_M = 0.20
"""The thesis's landing accuracy (6.3.2, abstract 0.5), drawn around every site, m."""


def mission_figures(
    traj: Mapping[str, np.ndarray],
    estimates: Mapping[str, np.ndarray] | None,
    summary: Mapping[str, Any],
    sites: Sequence[Site],
    title: str,
    top_path: Path,
    time_path: Path,
) -> None:
    """Write the top view to ``top_path`` and the estimates against time to ``time_path``."""
    t = traj["t_s"]
    p = traj["pos_ned_m"]
    touch = list(summary.get("touchdown_s") or [])
    errs = list(summary.get("touchdown_errors_m") or [])
    fig, ax = plt.subplots(figsize=(7.5, 7.0))
    ax.plot(p[:, 1], p[:, 0], color="tab:blue", lw=0.8, label="path (truth)")
    for s in sites:
        ax.plot(s.east_m, s.north_m, "s", color="black", ms=7)
        ax.add_patch(
            plt.Circle((s.east_m, s.north_m), ACCURACY_M, fill=False, ls="--", color="grey")
        )
        ax.annotate(s.name, (s.east_m, s.north_m), xytext=(8, 8), textcoords="offset points")
    for k, (ts, e) in enumerate(zip(touch, errs, strict=False), 1):
        i = min(int(np.searchsorted(t, ts)), len(t) - 1)
        ax.plot(p[i, 1], p[i, 0], "x", color="tab:red", ms=7, mew=1.5)
        ax.annotate(
            f"{k}: {e * 100:.0f} cm",
            (p[i, 1], p[i, 0]),
            xytext=(8, -10 - 8 * ((k - 1) // max(1, len(sites)))),  # one row per circuit
            textcoords="offset points",
            fontsize=7,
            color="tab:red",
        )
    ax.plot([], [], "x", color="tab:red", label="touchdown (truth), error")
    ax.plot([], [], "s", color="black", label=f"landing site ({ACCURACY_M:.2f} m circle)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title, fontsize=7)
    fig.tight_layout()
    fig.savefig(top_path, dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    names = ("north (m)", "east (m)", "height (m)")
    sign = (1.0, 1.0, -1.0)
    for k, ax in enumerate(axes):
        ax.plot(t, sign[k] * p[:, k], color="tab:blue", lw=0.8, label="truth")
        if estimates is not None and len(estimates.get("t_s", ())):
            ok = (estimates["flags"] & 1) != 0
            te = np.where(ok, estimates["t_s"], np.nan)
            ax.plot(
                te,
                sign[k] * estimates["pos_ned_m"][:, k],
                color="tab:green",
                lw=0.8,
                label="vision estimate ('b')",
            )
        for ts in touch:
            ax.axvline(ts, color="tab:red", lw=0.5, ls=":")
        ax.set_ylabel(names[k])
        ax.grid(True, lw=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("emulated time since reset (s); dotted: touchdowns")
    axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(time_path, dpi=110)
    plt.close(fig)

"""``fcgs align RUN_DIR``: align a flight's vision estimates with its truth (Umeyama), RMS.

Information: the thesis compares PTAM with motion capture after aligning the two
tracks "algorithmically" (6.2.2: 2.4 cm RMS over 40 s). This command does that for a
``fcemu fly --vision model`` run directory: it reads ``vision_estimates.npz`` (every
estimate sent, with the time it is valid for) and ``trajectory.npz`` (the truth at
128 Hz), interpolates the truth at the estimates' times, finds the similarity
transform (scale, rotation, translation; ``vision.align.umeyama``) and prints the
RMS before and after it, over the whole run or the window ``--from``/``--to``
(emulated s). Only estimates with a valid position (flag bit 0) count.

``--plot PREFIX`` also draws the comparison as the thesis's figures 6.2-6.4 do
(``ground_station.alignplot``): truth blue, aligned estimate green, from the top,
side and front (``PREFIX-views.png``), in 3-D (``PREFIX-3d.png``) and against time
(``PREFIX-time.png``). A PREFIX that is an existing directory gets
``DIR/align-views.png`` and so on.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from protocol.cli_support import CliError
from vision.align import Similarity, umeyama

NAME = "align"
HELP = "align a run's vision estimates with its truth (Umeyama similarity) and print the RMS"
DESCRIPTION = __doc__

#: What the run's ``vision_estimates.npz`` holds: the vision computer's EKF output as
#: sent to the FlightCtrl in 'b' (docs/vision.md); the raw tracker poses are not recorded.
ESTIMATE_SOURCE = "EKF estimate ('b')"

#: Suffixes of the three ``--plot`` files (thesis figures 6.2, 6.3, 6.4).
PLOT_SUFFIXES = ("views", "3d", "time")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", help="output directory of 'fcemu fly --vision model'")
    parser.add_argument("--from", dest="t_from", type=float, metavar="S", help="window start, s")
    parser.add_argument("--to", dest="t_to", type=float, metavar="S", help="window end, s")
    parser.add_argument(
        "--plot",
        metavar="PREFIX",
        help=(
            "also write PREFIX-views.png (top/side/front, thesis fig. 6.2), PREFIX-3d.png "
            "(fig. 6.3) and PREFIX-time.png (north/east/height against time, fig. 6.4): "
            "truth blue, aligned estimate green; a PREFIX that is a directory gets "
            "DIR/align-*.png"
        ),
    )


@dataclass(frozen=True)
class Alignment:
    """A run's estimates aligned with its truth over a window.

    ``t_s`` (n,) the estimates' valid-for times, emulated s; ``estimate`` (n, 3) the
    estimates as sent, NED m; ``truth`` (n, 3) the truth interpolated at ``t_s``, NED m;
    ``aligned`` (n, 3) ``similarity.apply(estimate)``; ``raw_rms_m`` / ``rms_m`` the RMS
    of the 3-D error before / after the alignment, m.
    """

    t_s: np.ndarray
    estimate: np.ndarray
    truth: np.ndarray
    aligned: np.ndarray
    similarity: Similarity
    raw_rms_m: float
    rms_m: float

    @property
    def yaw_deg(self) -> float:
        """The rotation's heading part, deg."""
        r = self.similarity.rotation
        return math.degrees(math.atan2(r[1, 0], r[0, 0]))


def _load(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise CliError(f"{path}: not found (was the run flown with --vision model?)") from None
    except (OSError, ValueError) as exc:
        raise CliError(f"{path}: not a readable .npz ({exc})") from None


def align_run(run_dir: Path, t_from: float | None = None, t_to: float | None = None) -> Alignment:
    """Align the estimates of ``run_dir`` with its truth in ``[t_from, t_to]`` (s);
    :class:`CliError` (one line) when the files or arrays are missing or too few."""
    d = Path(run_dir)
    est = _load(d / "vision_estimates.npz")
    traj = _load(d / "trajectory.npz")
    try:
        te, pe, flags = est["t_s"], est["pos_ned_m"], est["flags"]
        tt, pt = traj["t_s"], traj["pos_ned_m"]
    except KeyError as exc:
        raise CliError(f"{d}: missing array {exc}") from None
    if pe.shape != (len(te), 3) or pt.shape != (len(tt), 3) or flags.shape != te.shape:
        raise CliError(f"{d}: pos_ned_m arrays must be (n, 3) beside their t_s")
    ok = (flags & 1) == 1
    if t_from is not None:
        ok &= te >= t_from
    if t_to is not None:
        ok &= te <= t_to
    ok &= (te >= tt[0]) & (te <= tt[-1]) if len(tt) else np.zeros_like(ok)
    if ok.sum() < 3:
        raise CliError(f"{d}: fewer than 3 valid estimates in the window")
    te, pe = te[ok], pe[ok]
    truth = np.stack([np.interp(te, tt, pt[:, k]) for k in range(3)], axis=1)
    raw = float(np.sqrt(((pe - truth) ** 2).sum(axis=1).mean()))
    sim = umeyama(pe, truth)
    aligned = sim.apply(pe)
    rms = float(np.sqrt(((aligned - truth) ** 2).sum(axis=1).mean()))
    return Alignment(te, pe, truth, aligned, sim, raw, rms)


def run_label(run_dir: Path) -> str:
    """The run's name for plot titles: the directory's name, with the scenario and seed
    from its ``summary.json`` where it has them."""
    d = Path(run_dir)
    name = d.resolve().name or str(d)
    try:
        summary = json.loads((d / "summary.json").read_text())
    except (OSError, ValueError):
        return name
    if not isinstance(summary, dict):
        return name
    parts = []
    if "scenario" in summary and summary["scenario"] != name:
        parts.append(f"scenario {summary['scenario']}")
    if "seed" in summary:
        parts.append(f"seed {summary['seed']}")
    return f"{name} ({', '.join(parts)})" if parts else name


def plot_paths(prefix: str) -> list[Path]:
    """The three ``--plot`` files for ``prefix`` (views, 3-D, time)."""
    p = Path(prefix)
    if p.is_dir():
        return [p / f"align-{s}.png" for s in PLOT_SUFFIXES]
    return [p.with_name(f"{p.name}-{s}.png") for s in PLOT_SUFFIXES]


def run(args: argparse.Namespace) -> int:
    d = Path(args.run_dir)
    al = align_run(d, args.t_from, args.t_to)
    sim, te = al.similarity, al.t_s
    print(
        f"{len(te)} estimates, {te[0]:.2f}..{te[-1]:.2f} s: RMS {al.raw_rms_m * 100:.2f} cm raw, "
        f"{al.rms_m * 100:.2f} cm aligned (scale {sim.scale:.4f}, yaw {al.yaw_deg:+.2f} deg, "
        f"translation {sim.translation[0]:+.3f} {sim.translation[1]:+.3f} "
        f"{sim.translation[2]:+.3f} m)"
    )
    if args.plot:
        from ground_station.alignplot import write_figures

        for path in write_figures(al, plot_paths(args.plot), run_label(d), ESTIMATE_SOURCE):
            print(f"  wrote {path}")
    return 0

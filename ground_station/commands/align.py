"""``fcgs align RUN_DIR``: align a flight's vision estimates with its truth (Umeyama), RMS.

Information: the thesis compares PTAM with motion capture after aligning the two
tracks "algorithmically" (6.2.2: 2.4 cm RMS over 40 s). This command does that for a
``fcemu fly --vision model`` run directory: it reads ``vision_estimates.npz`` (every
estimate sent, with the time it is valid for) and ``trajectory.npz`` (the truth at
128 Hz), interpolates the truth at the estimates' times, finds the similarity
transform (scale, rotation, translation; ``vision.align.umeyama``) and prints the
RMS before and after it, over the whole run or the window ``--from``/``--to``
(emulated s). Only estimates with a valid position (flag bit 0) count.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from protocol.cli_support import CliError
from vision.align import umeyama

NAME = "align"
HELP = "align a run's vision estimates with its truth (Umeyama similarity) and print the RMS"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", help="output directory of 'fcemu fly --vision model'")
    parser.add_argument("--from", dest="t_from", type=float, metavar="S", help="window start, s")
    parser.add_argument("--to", dest="t_to", type=float, metavar="S", help="window end, s")


def _load(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise CliError(f"{path}: not found (was the run flown with --vision model?)") from None
    except (OSError, ValueError) as exc:
        raise CliError(f"{path}: not a readable .npz ({exc})") from None


def run(args: argparse.Namespace) -> int:
    d = Path(args.run_dir)
    est = _load(d / "vision_estimates.npz")
    traj = _load(d / "trajectory.npz")
    try:
        te, pe, flags = est["t_s"], est["pos_ned_m"], est["flags"]
        tt, pt = traj["t_s"], traj["pos_ned_m"]
    except KeyError as exc:
        raise CliError(f"{d}: missing array {exc}") from None
    ok = (flags & 1) == 1
    if args.t_from is not None:
        ok &= te >= args.t_from
    if args.t_to is not None:
        ok &= te <= args.t_to
    ok &= (te >= tt[0]) & (te <= tt[-1]) if len(tt) else np.zeros_like(ok)
    if ok.sum() < 3:
        raise CliError(f"{d}: fewer than 3 valid estimates in the window")
    te, pe = te[ok], pe[ok]
    truth = np.stack([np.interp(te, tt, pt[:, k]) for k in range(3)], axis=1)
    raw = float(np.sqrt(((pe - truth) ** 2).sum(axis=1).mean()))
    sim = umeyama(pe, truth)
    err = sim.apply(pe) - truth
    rms = float(np.sqrt((err**2).sum(axis=1).mean()))
    yaw = math.degrees(math.atan2(sim.rotation[1, 0], sim.rotation[0, 0]))
    print(
        f"{len(te)} estimates, {te[0]:.2f}..{te[-1]:.2f} s: RMS {raw * 100:.2f} cm raw, "
        f"{rms * 100:.2f} cm aligned (scale {sim.scale:.4f}, yaw {yaw:+.2f} deg, "
        f"translation {sim.translation[0]:+.3f} {sim.translation[1]:+.3f} "
        f"{sim.translation[2]:+.3f} m)"
    )
    return 0

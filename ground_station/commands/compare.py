"""``fcgs compare RUN_A RUN_B``: two runs or two captures side by side, and where they differ.

Each argument is a run directory (``fcemu fly --out`` or ``fcemu sweep --only``:
``summary.json``, ``trajectory.npz``, ``serial_tx.hxraw``) or a capture file
(``fcgs log --capture``, the emulator's ``serial_tx.hxraw``, raw serial bytes).

For two run directories it prints the summaries' numbers beside each other
(A, B, B - A) and the trajectories' largest differences in position and
attitude over their common time span, with the first time they part by more
than 1 mm / 0.01 deg. For captures (or run directories, from their capture) it
compares the DebugOut channels: rows, and per channel the largest difference
over the common span. ``--plot [OUT.png]`` overlays the two (default compare.png).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ground_station.capture import CaptureError, read_capture
from ground_station.debugstream import DebugTable
from protocol.cli_support import CliError

NAME = "compare"
HELP = "overlay two runs or captures and report where they differ"
DESCRIPTION = __doc__

POS_TOL_M = 1e-3
ANGLE_TOL_DEG = 0.01


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_a", type=Path, metavar="RUN_A", help="run directory or capture")
    parser.add_argument("run_b", type=Path, metavar="RUN_B", help="run directory or capture")
    parser.add_argument(
        "--plot",
        nargs="?",
        const="compare.png",
        metavar="OUT.png",
        help="overlay plot (default file: compare.png)",
    )
    parser.add_argument(
        "--channels", nargs="+", metavar="CH", help="debug channels to compare (labels)"
    )


def _capture_path(p: Path) -> Path:
    if p.is_dir():
        f = p / "serial_tx.hxraw"
        if not f.exists():
            raise CliError(f"{p}: no serial_tx.hxraw")
        return f
    if not p.exists():
        raise CliError(f"{p}: no such file or directory")
    return p


def _debug(p: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    try:
        contents = read_capture(str(_capture_path(p)))
    except CaptureError as exc:
        raise CliError(str(exc)) from None
    table, _ = DebugTable.from_capture(contents)
    names = table.columns
    if not table.rows:
        return np.zeros(0), {}
    arr = np.asarray(table.rows, dtype=np.float64)
    t = arr[:, 0] / 1e9
    return t - t[0], {n: arr[:, i] for i, n in enumerate(names) if i > 0}


def _load_run(p: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    try:
        summary = json.loads((p / "summary.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise CliError(f"{p}: no readable summary.json ({exc})") from None
    traj: dict[str, np.ndarray] = {}
    f = p / "trajectory.npz"
    if f.exists():
        with np.load(f) as z:
            traj = {k: z[k] for k in z.files}
    return summary, traj


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or v is None:
        return None
    return float(v) if isinstance(v, int | float) else None


def compare_summaries(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """Lines: every numeric summary field of either, A, B and B - A."""
    lines = [f"  {'field':28s} {'A':>14s} {'B':>14s} {'B - A':>12s}"]
    flat_a = _flatten(a)
    flat_b = _flatten(b)
    for k in sorted(set(flat_a) | set(flat_b)):
        va, vb = _num(flat_a.get(k)), _num(flat_b.get(k))
        if va is None and vb is None:
            sa, sb = flat_a.get(k), flat_b.get(k)
            if isinstance(sa, bool) or isinstance(sb, bool):
                lines.append(
                    f"  {k:28s} {sa!s:>14s} {sb!s:>14s} {'' if sa == sb else 'differs':>12s}"
                )
            continue
        d = "" if va is None or vb is None else f"{vb - va:+.4g}"
        fa = "-" if va is None else f"{va:.6g}"
        fb = "-" if vb is None else f"{vb:.6g}"
        lines.append(f"  {k:28s} {fa:>14s} {fb:>14s} {d:>12s}")
    return lines


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        elif not isinstance(v, list):
            out[f"{prefix}{k}"] = v
    return out


def _on(t_src: np.ndarray, x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Columns of ``x`` (n, k) interpolated onto ``t``."""
    x = x.reshape(len(x), -1)
    return np.column_stack([np.interp(t, t_src, x[:, j]) for j in range(x.shape[1])])


def compare_trajectories(ta: dict[str, np.ndarray], tb: dict[str, np.ndarray]) -> list[str]:
    """Largest position and attitude differences over the common span, and when they part."""
    if "t_s" not in ta or "t_s" not in tb or not len(ta["t_s"]) or not len(tb["t_s"]):
        return ["  (no trajectories to compare)"]
    t0 = max(ta["t_s"][0], tb["t_s"][0])
    t1 = min(ta["t_s"][-1], tb["t_s"][-1])
    t = ta["t_s"][(ta["t_s"] >= t0) & (ta["t_s"] <= t1)]
    lines = [f"  common span {t0:.2f} .. {t1:.2f} s ({len(t)} samples)"]
    for key, scale, unit, tol in (
        ("pos_ned_m", 1.0, "m", POS_TOL_M),
        ("euler_rad", 180.0 / math.pi, "deg", ANGLE_TOL_DEG),
    ):
        if key not in ta or key not in tb:
            continue
        d = (_on(tb["t_s"], tb[key], t) - _on(ta["t_s"], ta[key], t)) * scale
        mag = np.linalg.norm(d, axis=1)
        parted = np.nonzero(mag > tol)[0]
        first = (
            f"first > {tol:g} {unit} at t = {t[parted[0]]:.3f} s" if len(parted) else "never parts"
        )
        lines.append(f"  {key:12s} max |B - A| {np.nanmax(mag):.4g} {unit}; {first}")
    return lines


def compare_debug(
    a: tuple[np.ndarray, dict[str, np.ndarray]],
    b: tuple[np.ndarray, dict[str, np.ndarray]],
    channels: list[str] | None,
) -> list[str]:
    (t_a, ca), (t_b, cb) = a, b
    lines = [f"  DebugOut rows: A {len(t_a)}, B {len(t_b)}"]
    if not len(t_a) or not len(t_b):
        return lines
    names = [n for n in ca if n in cb] if channels is None else channels
    t = t_a[t_a <= t_b[-1]]
    for n in names:
        if n not in ca or n not in cb:
            raise CliError(f"channel {n!r} is not in both captures")
        d = np.interp(t, t_b, cb[n]) - np.interp(t, t_a, ca[n])
        if np.any(d != 0):
            lines.append(f"  {n:24s} max |B - A| {np.max(np.abs(d)):.6g}")
    if len(lines) == 1:
        lines.append(f"  identical on all {len(names)} channels over the common span")
    return lines


def run(args: argparse.Namespace) -> int:
    a, b = args.run_a, args.run_b
    for p in (a, b):
        if not p.exists():
            raise CliError(f"{p}: no such file or directory")
    lines = [f"A: {a}", f"B: {b}"]
    runs = (
        a.is_dir()
        and b.is_dir()
        and (a / "summary.json").exists()
        and (b / "summary.json").exists()
    )
    ta = tb = None
    if runs:
        sa, ta = _load_run(a)
        sb, tb = _load_run(b)
        lines += [
            "summary:",
            *compare_summaries(sa, sb),
            "trajectory:",
            *compare_trajectories(ta, tb),
        ]
    da = db = None
    if (not a.is_dir() or (a / "serial_tx.hxraw").exists()) and (
        not b.is_dir() or (b / "serial_tx.hxraw").exists()
    ):
        da, db = _debug(a), _debug(b)
        lines += ["debug stream:", *compare_debug(da, db, args.channels)]
    print("\n".join(lines))
    if args.plot:
        _plot(Path(args.plot), ta, tb, da, db, args.channels)
        print(f"  wrote {args.plot}")
    return 0


def _plot(path: Path, ta: Any, tb: Any, da: Any, db: Any, channels: list[str] | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if ta is not None and tb is not None and "pos_ned_m" in ta:
        fig, axs = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
        for j, lab in enumerate("NED"):
            (ln,) = axs[0].plot(ta["t_s"], ta["pos_ned_m"][:, j], lw=0.9, label=f"{lab} A")
            axs[0].plot(
                tb["t_s"],
                tb["pos_ned_m"][:, j],
                "--",
                lw=0.9,
                color=ln.get_color(),
                label=f"{lab} B",
            )
        axs[0].set_ylabel("position, m")
        axs[0].legend(fontsize=7, ncol=3)
        for j, lab in enumerate(("roll", "pitch", "yaw")):
            (ln,) = axs[1].plot(
                ta["t_s"], np.degrees(ta["euler_rad"][:, j]), lw=0.9, label=f"{lab} A"
            )
            axs[1].plot(
                tb["t_s"], np.degrees(tb["euler_rad"][:, j]), "--", lw=0.9, color=ln.get_color()
            )
        axs[1].set_ylabel("attitude, deg (solid A, dashed B)")
        axs[1].set_xlabel("t, s")
        axs[1].legend(fontsize=7, ncol=3)
    else:
        (t_a, ca), (t_b, cb) = da, db
        names = channels or [n for n in ca if n in cb][:4]
        fig, axs = plt.subplots(
            len(names), 1, figsize=(11, 2.2 * len(names)), sharex=True, squeeze=False
        )
        for ax, n in zip(axs[:, 0], names, strict=True):
            ax.plot(t_a, ca[n], lw=0.9, label="A")
            ax.plot(t_b, cb[n], "--", lw=0.9, label="B")
            ax.set_ylabel(n, fontsize=8)
        axs[0, 0].legend(fontsize=7)
        axs[-1, 0].set_xlabel("t, s since the first DebugOut")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

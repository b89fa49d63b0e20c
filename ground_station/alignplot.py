"""Figures of ``fcgs align --plot``, laid out like the thesis's figures 6.2-6.4.

Information: the thesis shows a PTAM track against motion capture after the two were
aligned, "MoCap (blue) and PTAM (green)": from the top, side and front (figure 6.2), in
3-D (6.3) and against time in metres (6.4). Here the truth (the plant's cg position,
``trajectory.npz``, interpolated at the estimates' times: the very pairs the alignment
was fitted on) is blue and the estimate after the similarity transform is green. Axes
are north, east and height (up, = -down), m, in the truth's frame:

* :func:`views_figure`: top (east right, north up), side (north right, height up) and
  front (east right, height up), each with one scale on both axes;
* :func:`figure_3d`: the same tracks in 3-D, equal scales;
* :func:`time_figure`: north, east and height against time (emulated s), three panels.

Each title names the run, the estimate source, the aligned RMS and the similarity's
scale. Where the estimates have a gap (tracking lost), the lines break. Matplotlib's
Agg backend; each figure is rendered in memory and written whole
(``_common.write_output_bytes``), as ``fcgs replay --plot`` does.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from ground_station.commands._common import write_output_bytes  # noqa: E402
from protocol.cli_support import CliError  # noqa: E402

if TYPE_CHECKING:
    from ground_station.commands.align import Alignment

TRUTH_COLOUR = "tab:blue"
ESTIMATE_COLOUR = "tab:green"
TRUTH_LABEL = "truth (plant cg, trajectory.npz)"
ESTIMATE_LABEL = "estimate after the similarity transform"

#: A step between consecutive estimates longer than this many times the median step
#: is a gap (tracking lost, or estimates not valid): the lines are broken there.
GAP_FACTOR = 3.0


def _neu(ned: np.ndarray) -> np.ndarray:
    """(n, 3) NED m -> (n, 3) north, east, height (up) m."""
    out = np.array(ned, float)
    out[:, 2] = -out[:, 2]
    return out


def broken(t_s: np.ndarray, *tracks: np.ndarray) -> tuple[np.ndarray, ...]:
    """``t_s`` and the (n, 3) ``tracks`` with a NaN row inserted at every gap."""
    t = np.asarray(t_s, float)
    if len(t) < 2:
        return (t, *tracks)
    dt = np.diff(t)
    cut = np.flatnonzero(dt > GAP_FACTOR * float(np.median(dt))) + 1
    return (
        np.insert(t, cut, np.nan),
        *(np.insert(np.asarray(x, float), cut, np.nan, axis=0) for x in tracks),
    )


def title(al: Alignment, run: str, source: str) -> str:
    """The figures' title: the run, the source, the aligned RMS and the scale."""
    return (
        f"run {run}: {source} against the truth after a similarity transform (Umeyama)\n"
        f"{len(al.t_s)} estimates, {al.t_s[0]:.2f}-{al.t_s[-1]:.2f} s: aligned RMS "
        f"{al.rms_m * 100:.2f} cm (raw {al.raw_rms_m * 100:.2f} cm), "
        f"scale {al.similarity.scale:.4f}, yaw {al.yaw_deg:+.2f} deg"
    )


def _tracks(al: Alignment) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t, truth, est = broken(al.t_s, _neu(al.truth), _neu(al.aligned))
    return t, truth, est


#: (horizontal, vertical) column of north/east/height per view of figure 6.2.
VIEWS: tuple[tuple[str, int, int], ...] = (
    ("top view", 1, 0),
    ("side view (from the east)", 0, 2),
    ("front view (from the north)", 1, 2),
)
AXIS_NAMES = ("north (m)", "east (m)", "height (m)")


def _draw(ax: Axes, truth: Sequence[np.ndarray], est: Sequence[np.ndarray]) -> None:
    """The aligned estimate (green, thin, underneath) and the truth (blue, on top)."""
    ax.plot(*est, color=ESTIMATE_COLOUR, lw=0.7, alpha=0.85, label=ESTIMATE_LABEL, zorder=2)
    ax.plot(*truth, color=TRUTH_COLOUR, lw=1.6, label=TRUTH_LABEL, zorder=3)


def _finish(fig: Figure, al: Alignment, run: str, source: str) -> None:
    """Title, one legend for the figure under it, layout."""
    fig.suptitle(title(al, run, source), fontsize=10)
    handles, labels = fig.axes[0].get_legend_handles_labels()
    order = [labels.index(TRUTH_LABEL), labels.index(ESTIMATE_LABEL)]
    fig.legend(
        [handles[i] for i in order],
        [labels[i] for i in order],
        loc="upper center",
        bbox_to_anchor=(0.5, 0.93),
        ncol=2,
        fontsize=9,
        frameon=False,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.91))


def views_figure(al: Alignment, run: str, source: str) -> Figure:
    """Figure 6.2: top, side and front views, truth blue, aligned estimate green; each
    view has one scale on both axes (``aspect`` equal, the limits widened to fit)."""
    _t, truth, est = _tracks(al)
    fig, axes = plt.subplots(1, 3, figsize=(15, 6))
    for ax, (name, h, v) in zip(axes, VIEWS, strict=True):
        _draw(ax, (truth[:, h], truth[:, v]), (est[:, h], est[:, v]))
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(AXIS_NAMES[h])
        ax.set_ylabel(AXIS_NAMES[v])
        ax.set_title(name, fontsize=10)
        ax.grid(True, alpha=0.3)
    _finish(fig, al, run, source)
    return fig


def figure_3d(al: Alignment, run: str, source: str) -> Figure:
    """Figure 6.3: the two tracks in 3-D (east, north, height), one scale on all axes."""
    _t, truth, est = _tracks(al)
    fig = plt.figure(figsize=(9, 8.5))
    ax = fig.add_subplot(projection="3d")
    _draw(ax, (truth[:, 1], truth[:, 0], truth[:, 2]), (est[:, 1], est[:, 0], est[:, 2]))
    ax.set_aspect("equal")
    ax.set_xlabel(AXIS_NAMES[1], labelpad=10)
    ax.set_ylabel(AXIS_NAMES[0], labelpad=10)
    ax.set_zlabel(AXIS_NAMES[2], labelpad=14)
    _finish(fig, al, run, source)
    return fig


def time_figure(al: Alignment, run: str, source: str) -> Figure:
    """Figure 6.4: north, east and height against time, m, one panel each."""
    t, truth, est = _tracks(al)
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(11, 8))
    for k, ax in enumerate(axes):
        _draw(ax, (t, truth[:, k]), (t, est[:, k]))
        ax.set_ylabel(AXIS_NAMES[k])
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (emulated s from reset)")
    _finish(fig, al, run, source)
    return fig


#: The figure functions in the order of the ``--plot`` files (6.2, 6.3, 6.4).
FIGURES = (views_figure, figure_3d, time_figure)


def write_figures(al: Alignment, paths: Sequence[Path], run: str, source: str) -> list[Path]:
    """Render the three figures to PNG and write each whole to its path; the paths."""
    for make, path in zip(FIGURES, paths, strict=True):
        fig = make(al, run, source)
        image = io.BytesIO()
        try:
            fig.savefig(image, dpi=100, format="png")
        except ValueError as exc:
            raise CliError(f"cannot write {path}: {exc}") from None
        finally:
            plt.close(fig)
        write_output_bytes(str(path), image.getvalue())
    return list(paths)

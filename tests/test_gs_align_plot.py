"""``fcgs align RUN_DIR --plot PREFIX``: the figures 6.2-6.4 of an alignment."""

from __future__ import annotations

import math
import re

import matplotlib.pyplot as plt
import numpy as np
import pytest

from ground_station import alignplot
from ground_station.cli import main as fcgs
from ground_station.commands.align import ESTIMATE_SOURCE, align_run, plot_paths

SCALE, YAW_DEG, SHIFT = 0.7, 30.0, np.array([2.0, -1.0, 0.5])


def _rotation() -> np.ndarray:
    """A yaw of YAW_DEG followed by a 10 deg roll: a proper 3-D rotation."""
    y, r = math.radians(YAW_DEG), math.radians(10.0)
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    return rx @ rz


def _run_dir(path, flags=None):
    """A figure-eight truth at 128 Hz and, at 60 Hz, an estimate that is a scaled,
    rotated and shifted copy of it (what an unaligned map frame looks like)."""
    tt = np.arange(0, 10, 1 / 128)  # truth in NED, m
    truth = np.stack([1.5 * np.sin(tt / 2), np.sin(tt), -1.0 - 0.2 * np.sin(tt / 3)], axis=1)
    te = np.arange(0.5, 9.5, 1 / 60)
    at = np.stack([np.interp(te, tt, truth[:, k]) for k in range(3)], axis=1)
    est = SCALE * at @ _rotation().T + SHIFT
    np.savez(path / "trajectory.npz", t_s=tt, pos_ned_m=truth)
    f = np.ones(len(te), np.int64) if flags is None else flags(te)
    np.savez(path / "vision_estimates.npz", t_s=te, pos_ned_m=est, flags=f)
    return est


def test_plot_writes_the_three_figures_of_a_copy_that_aligns_to_zero_rms(tmp_path, capsys):
    _run_dir(tmp_path)
    prefix = tmp_path / "out" / "hover"
    prefix.parent.mkdir()
    assert fcgs(["align", str(tmp_path), "--plot", str(prefix)]) == 0
    out = capsys.readouterr().out
    m = re.search(r"RMS ([\d.]+) cm raw, ([\d.]+) cm aligned \(scale ([\d.]+)", out)
    assert m, out
    assert float(m[1]) > 50 and float(m[2]) == 0.0 and float(m[3]) == pytest.approx(1 / SCALE, 1e-3)
    names = ["hover-views.png", "hover-3d.png", "hover-time.png"]
    for name in names:
        data = (prefix.parent / name).read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) > 10_000
        assert f"wrote {prefix.parent / name}" in out


def test_the_green_line_is_the_transformed_estimate_and_lies_on_the_truth(tmp_path):
    raw = _run_dir(tmp_path)
    al = align_run(tmp_path)
    assert al.rms_m < 1e-9 and al.similarity.scale == pytest.approx(1 / SCALE)
    figs = [make(al, "synthetic", ESTIMATE_SOURCE) for make in alignplot.FIGURES]
    try:
        views, fig3d, timefig = figs
        for ax, (_name, h, v) in zip(views.axes, alignplot.VIEWS, strict=True):
            green, blue = ax.get_lines()
            assert green.get_color() == alignplot.ESTIMATE_COLOUR
            assert blue.get_color() == alignplot.TRUTH_COLOUR
            np.testing.assert_allclose(green.get_xydata(), blue.get_xydata(), atol=1e-9)
            # the truth, as north/east/height: not the raw (unaligned) estimate
            neu = al.truth * [1, 1, -1]
            np.testing.assert_allclose(blue.get_xdata(), neu[:, h])
            np.testing.assert_allclose(blue.get_ydata(), neu[:, v])
            assert np.abs(green.get_ydata() - (raw * [1, 1, -1])[:, v]).max() > 0.3
        # equal scales on both axes of each view, the top view first
        assert views.axes[0].get_title() == "top view"
        assert all(ax.get_aspect() == 1.0 for ax in views.axes)
        (ax3,) = fig3d.axes
        assert ax3.name == "3d" and ax3.get_aspect() == "equal"
        g3, b3 = ax3.get_lines()
        np.testing.assert_allclose(
            np.array(g3.get_data_3d()), np.array(b3.get_data_3d()), atol=1e-9
        )
        assert len(timefig.axes) == 3
        assert [ax.get_ylabel() for ax in timefig.axes] == list(alignplot.AXIS_NAMES)
        for ax in timefig.axes:
            green, blue = ax.get_lines()
            np.testing.assert_allclose(green.get_xdata(), al.t_s)
            np.testing.assert_allclose(green.get_ydata(), blue.get_ydata(), atol=1e-9)
        for fig in figs:
            title = fig.get_suptitle()
            assert "run synthetic" in title and ESTIMATE_SOURCE in title
            assert "aligned RMS 0.00 cm" in title and f"scale {1 / SCALE:.4f}" in title
    finally:
        for fig in figs:
            plt.close(fig)


def test_a_tracking_gap_breaks_the_lines(tmp_path):
    _run_dir(tmp_path, flags=lambda t: ((t < 4) | (t > 5)).astype(np.int64))
    al = align_run(tmp_path)
    fig = alignplot.time_figure(al, "gap", ESTIMATE_SOURCE)
    try:
        green, blue = fig.axes[0].get_lines()
        for line in (green, blue):
            y = np.asarray(line.get_ydata())
            assert np.isnan(y).sum() == 1  # one break, at the 1 s without estimates
            t = np.asarray(line.get_xdata())
            k = int(np.flatnonzero(np.isnan(y))[0])
            assert t[k - 1] < 4 and t[k + 1] > 5
    finally:
        plt.close(fig)


def test_a_directory_as_prefix_gets_align_pngs(tmp_path):
    assert [p.name for p in plot_paths(str(tmp_path))] == [
        "align-views.png",
        "align-3d.png",
        "align-time.png",
    ]
    assert plot_paths(str(tmp_path / "x"))[2] == tmp_path / "x-time.png"


@pytest.mark.parametrize(
    "damage",
    ["no estimates", "no truth array", "unwritable prefix"],
)
def test_a_bad_run_dir_or_prefix_is_a_one_line_error(tmp_path, capsys, damage):
    _run_dir(tmp_path)
    prefix = tmp_path / "fig"
    if damage == "no estimates":
        (tmp_path / "vision_estimates.npz").unlink()
    elif damage == "no truth array":
        np.savez(tmp_path / "trajectory.npz", t_s=np.arange(3.0))
    else:
        prefix = tmp_path / "missing" / "fig"
    assert fcgs(["align", str(tmp_path), "--plot", str(prefix)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fcgs align: error: "), err
    assert {"no estimates": "--vision model", "no truth array": "pos_ned_m"}.get(
        damage, "cannot write"
    ) in err[0]
    if damage != "unwritable prefix":
        assert not list(tmp_path.glob("fig-*.png"))

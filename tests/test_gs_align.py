"""``fcgs align RUN_DIR``: Umeyama alignment of a run's vision estimates with its truth."""

from __future__ import annotations

import re

import numpy as np

from ground_station.cli import main as fcgs
from vision.align import aligned_rms
from vision.calibration import camera_track
from vision.ptam import PtamModel


def _run_dir(tmp_path, seed: int = 0):
    ts, pos, quat = camera_track(60)
    m = PtamModel(seed)
    out = [
        m.track(i, float(t), tuple(p), tuple(q))
        for i, (t, p, q) in enumerate(zip(ts, pos, quat, strict=True))
    ]
    ok = [o.position_m is not None for o in out]
    est = np.array([o.position_m or (0.0, 0.0, 0.0) for o in out])
    np.savez(tmp_path / "trajectory.npz", t_s=ts, pos_ned_m=pos)
    np.savez(
        tmp_path / "vision_estimates.npz",
        t_s=ts,
        pos_ned_m=est,
        flags=np.array([1 if k else 0 for k in ok]),
    )
    return aligned_rms(est[ok], pos[ok])


def test_align_prints_the_aligned_rms_of_the_run(tmp_path, capsys):
    expected = _run_dir(tmp_path)
    assert fcgs(["align", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    m = re.search(r"RMS ([\d.]+) cm raw, ([\d.]+) cm aligned \(scale ([\d.]+)", out)
    assert m, out
    raw, aligned, scale = map(float, m.groups())
    assert aligned == round(expected * 100, 2) and raw > aligned
    assert abs(aligned - 2.4) <= 0.3
    assert abs(scale - 1 / PtamModel(0).scale) < 0.01
    # a window: the first 10 s only
    assert fcgs(["align", str(tmp_path), "--to", "10"]) == 0
    assert "0.00..10.00 s" in capsys.readouterr().out


def test_a_run_without_vision_estimates_is_a_one_line_error(tmp_path, capsys):
    assert fcgs(["align", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--vision model" in err[0]

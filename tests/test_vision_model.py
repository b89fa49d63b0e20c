"""The PTAM error model is calibrated (2.4 cm aligned RMS on the 40 s flight), deterministic
per seed, and behaves as the thesis describes; the Umeyama alignment is exact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vision import params as P
from vision.align import aligned_rms, umeyama
from vision.calibration import camera_track
from vision.ptam import LOST, POOR, PtamModel


def _run(seed: int, rate: int = 60, track=None):
    ts, pos, quat = track if track is not None else camera_track(rate)
    m = PtamModel(seed)
    out = [
        m.track(i, float(t), tuple(p), tuple(q))
        for i, (t, p, q) in enumerate(zip(ts, pos, quat, strict=True))
    ]
    return m, out, pos


def _aligned_rms_of(out, pos) -> float:
    ok = [i for i, o in enumerate(out) if o.position_m is not None]
    return aligned_rms(np.array([out[i].position_m for i in ok]), pos[ok])


def test_umeyama_recovers_a_synthetic_similarity_exactly():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(50, 3))
    ang = 0.7
    rot = np.array(
        [[math.cos(ang), -math.sin(ang), 0], [math.sin(ang), math.cos(ang), 0], [0, 0, 1]]
    )
    dst = 1.3 * src @ rot.T + np.array([1.0, -2.0, 0.5])
    sim = umeyama(src, dst)
    assert sim.scale == pytest.approx(1.3, abs=1e-12)
    assert sim.rotation == pytest.approx(rot, abs=1e-12)
    assert aligned_rms(src, dst) < 1e-12
    with pytest.raises(ValueError):
        umeyama(src[:2], dst[:2])


def test_calibrated_model_gives_2_4_cm_aligned_rms_on_the_40_s_flight():
    _, out, pos = _run(seed=0)
    assert _aligned_rms_of(out, pos) == pytest.approx(0.024, abs=0.003)
    # and not by luck of one seed: five seeds all within the band
    for seed in range(1, 6):
        _, out, pos = _run(seed)
        assert 0.021 <= _aligned_rms_of(out, pos) <= 0.027


def test_same_seed_same_bytes_other_seed_other_bytes():
    def track_bytes(seed: int) -> bytes:
        _, out, _ = _run(seed)
        return b"".join(
            np.array(
                [o.t_s, *(o.position_m or (0, 0, 0)), *(o.quaternion_wxyz or (0, 0, 0, 0))]
            ).tobytes()
            for o in out
        )

    assert track_bytes(7) == track_bytes(7)
    assert track_bytes(7) != track_bytes(8)


def test_without_alignment_the_marker_scale_and_yaw_errors_show():
    m, out, pos = _run(seed=0)
    raw = np.array([o.position_m for o in out]) - pos
    raw_rms = float(np.sqrt((raw**2).sum(axis=1).mean()))
    assert raw_rms > _aligned_rms_of(out, pos)
    ok = np.array([o.position_m for o in out])
    assert umeyama(ok, pos).scale == pytest.approx(1 / m.scale, rel=0.01)


def test_drift_grows_with_distance_from_the_map_origin():
    """Hovering still at 0.5 m and at 8 m from the origin: the slow error is larger far out."""

    def hover(x: float) -> float:
        n = 60 * 60
        ts = np.arange(n) / 60
        pos = np.tile([x, 0.0, -1.0], (n, 1))
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        errs = []
        for seed in range(4):
            m = PtamModel(seed, noise_scale=0.0)
            out = [
                m.track(i, float(t), tuple(p), tuple(q))
                for i, (t, p, q) in enumerate(zip(ts, pos, quat, strict=True))
            ]
            e = np.array([o.position_m for o in out if o.position_m]) - m.scale * pos[0]
            errs.append(float(e.std(axis=0).sum()))
        return float(np.mean(errs))

    assert hover(8.0) > 5 * hover(0.5)


def test_fast_rotation_makes_tracking_poor_then_lost_and_it_recovers():
    rate = 60
    n = 20 * rate
    ts = np.arange(n) / rate
    pos = np.tile([0.0, 0.0, -1.0], (n, 1))
    yaw = np.where((ts > 5) & (ts < 10), 3.0 * (ts - 5), np.where(ts >= 10, 15.0, 0.0))
    quat = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    _, out, _ = _run(3, track=(ts, pos, quat))
    states = [o.state for o in out]
    spin = states[6 * rate : 10 * rate]
    assert POOR in spin and LOST in spin
    assert all(o.position_m is None for o in out if o.state == LOST)
    assert states[-rate:] == ["good"] * rate  # recovered once the spin stopped
    assert P.default_latency_s(60) == pytest.approx(0.0397, abs=1e-4)


def test_noise_follows_the_camera_modes_resolution():
    """Table 5.5: 800x600 at 30 Hz, 640x480 at 60 Hz, 320x240 at 120 Hz (calibrated at 60)."""

    def rms(rate: int) -> float:
        ts, pos, quat = camera_track(rate)
        m = PtamModel(0, rate_hz=rate)
        out = [
            m.track(i, float(t), tuple(p), tuple(q))
            for i, (t, p, q) in enumerate(zip(ts, pos, quat, strict=True))
        ]
        return _aligned_rms_of(out, pos)

    r30, r60, r120 = rms(30), rms(60), rms(120)
    assert r30 < r60 < r120
    assert 1.7 < r120 / r60 < 2.1 and 0.75 < r30 / r60 < 0.9

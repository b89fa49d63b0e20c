"""Aligned RMS of the PTAM error model on the 40 s calibration flight, per seed (docs/vision.md).

Usage: ``python scripts/vision_calibration.py [SEEDS] [RATE_HZ]`` (default 30 seeds, 60 Hz).
Prints one line per seed (valid poses, tracking states, aligned RMS in cm, map scale)
and the mean, standard deviation and range: how ``vision.params.NOISE_XY_M`` was set.
"""

from __future__ import annotations

import sys

import numpy as np

from vision.align import aligned_rms
from vision.calibration import camera_track
from vision.ptam import PtamModel


def main(seeds: int = 30, rate_hz: int = 60) -> None:
    ts, pos, quat = camera_track(rate_hz)
    values = []
    for seed in range(seeds):
        m = PtamModel(seed, rate_hz=rate_hz)
        out = [
            m.track(i, float(t), tuple(p), tuple(q))
            for i, (t, p, q) in enumerate(zip(ts, pos, quat, strict=True))
        ]
        ok = [i for i, o in enumerate(out) if o.position_m is not None]
        rms = aligned_rms(np.array([out[i].position_m for i in ok]), pos[ok]) * 100
        values.append(rms)
        print(f"seed {seed:3d}: {len(ok)} poses, {m.frames}, {rms:.3f} cm, scale {m.scale:.4f}")
    v = np.array(values)
    print(
        f"aligned RMS over {seeds} seeds at {rate_hz} Hz: mean {v.mean():.3f} cm, "
        f"sd {v.std():.3f} cm, range {v.min():.3f}..{v.max():.3f} cm"
    )


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))

"""Similarity alignment of a pose track to the truth (Umeyama 1991) and the aligned RMS.

Information: PTAM's map has an arbitrary scale and orientation (thesis 4.3.1); the
thesis compares its track with motion capture after aligning it "algorithmically"
(6.2.2: 2.4 cm RMS over 40 s). :func:`umeyama` finds the scale s, rotation R and
translation t that minimise ``sum |dst_i - (s R src_i + t)|^2`` in closed form
(S. Umeyama, "Least-squares estimation of transformation parameters between two point
patterns", IEEE PAMI 13(4), 1991: SVD of the cross-covariance, with the reflection
guard). :func:`aligned_rms` is the RMS of the 3-D error after that alignment, m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Similarity:
    """``x -> scale * rotation @ x + translation`` (rotation 3x3, translation m)."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform an (N, 3) array of points."""
        return self.scale * np.asarray(points, float) @ self.rotation.T + self.translation


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> Similarity:
    """The least-squares similarity taking ``src`` (N, 3) onto ``dst`` (N, 3); N >= 3."""
    a = np.asarray(src, float)
    b = np.asarray(dst, float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 3:
        raise ValueError(f"need two (N, 3) tracks with N >= 3, got {a.shape} and {b.shape}")
    mu_a, mu_b = a.mean(axis=0), b.mean(axis=0)
    da, db = a - mu_a, b - mu_b
    cov = db.T @ da / len(a)
    u, d, vt = np.linalg.svd(cov)
    sgn = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sgn[2, 2] = -1.0
    rot = u @ sgn @ vt
    var_a = float((da**2).sum() / len(a))
    scale = float(np.trace(np.diag(d) @ sgn) / var_a) if with_scale and var_a > 0 else 1.0
    return Similarity(scale, rot, mu_b - scale * rot @ mu_a)


def aligned_rms(track: np.ndarray, truth: np.ndarray, with_scale: bool = True) -> float:
    """RMS of the 3-D distance between ``truth`` and the aligned ``track``, same units."""
    sim = umeyama(track, truth, with_scale)
    err = sim.apply(track) - np.asarray(truth, float)
    return float(np.sqrt((err**2).sum(axis=1).mean()))

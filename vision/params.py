"""Every parameter of the vision computer the thesis does not give, chosen once (docs/vision.md).

Information: the thesis gives the camera rates (table 5.5: 30, 60, 120 Hz), PTAM's
accuracy against motion capture (6.2.2: 2.4 cm RMS after alignment over a 40 s
segment), that drift grows with distance from the map origin (4.3.1, 4.4 footnote),
that the marker sets scale and yaw (4.3.2), and that tracking has "poor" and "lost"
states with recovery (4.2.3; thresholds not given). Everything else is here, with the
reasoning; docs/vision.md repeats the derivations for a newcomer. Units: SI (m, s,
rad) unless the name says otherwise.
"""

from __future__ import annotations

import math

DEG = math.pi / 180.0

# --- the camera mount ------------------------------------------------------------------
CAMERA_OFFSET_BODY_M = (0.0, 0.0, 0.10)
"""Optical centre from the centre of gravity, body frame, m [P]. The thesis gives the
camera's direction (down along body z, 5.4) but not its place; the Mac mini and the
camera hang under the centre plate, so 0.10 m below the cg is taken. The emulated
world's camera port uses it and announces it in its header."""

# --- timing -------------------------------------------------------------------------
PROCESSING_S = 0.023
"""PTAM tracking time per frame on the Mac mini's i7-2635QM [P]. Klein and Murray (2007)
report about 20 ms for tracking on a 2.66 GHz dual core; the 2.0 GHz i7 (5.4) with the
fiducial-marker and control threads of 4.3.2 is taken as 23 ms."""


def default_latency_s(rate_hz: float) -> float:
    """Capture to estimate, s: one frame (exposure and read-out; the capture thread grabs
    the latest frame, 4.3.2) plus :data:`PROCESSING_S`. 39.7 ms at 60 Hz."""
    return 1.0 / rate_hz + PROCESSING_S


# --- pose noise (calibrated) -----------------------------------------------------------
NOISE_XY_M = 0.0109
"""White position noise, north and east, 1 sigma per frame at 60 Hz (640x480). Calibrated so
that the aligned RMS of the model on the calibration flight (``vision.calibration``) is
2.4 cm (thesis 6.2.2); measured value and method in docs/vision.md
(``scripts/vision_calibration.py``)."""
RESOLUTION_NOISE_SCALE = {30: 640 / 800, 60: 1.0, 120: 640 / 320}
"""White-noise multiplier per camera rate [P]: table 5.5 ties the rate to the image size
(800x600 at 30 Hz, 640x480 at 60 Hz, 320x240 at 120 Hz) and a feature's position error
scales with the pixel size, so the noise scales with 640 / width. The calibration
(:data:`NOISE_XY_M`) is at 60 Hz: the thesis's "several centimeters at rates as fast
as 60 Hz" (6.2.3) puts its 2.4 cm at 60 Hz or below."""
NOISE_Z_RATIO = 1.5
"""Vertical (depth) noise / horizontal noise [P]: a camera looking down measures
depth from feature spread, which is less precise than the image-plane directions."""
ATTITUDE_NOISE_RAD = 0.5 * DEG
"""White attitude noise, 1 sigma per axis (rotation vector) [P]: about the position
noise divided by the feature depth (1.2 cm at 1.2 m gives 0.57 deg), rounded."""
POOR_NOISE_FACTOR = 2.0
"""Noise multiplier while tracking is "poor" [P] (fewer features found)."""

# --- map alignment with the marker (4.3.2) -----------------------------------------------
SCALE_ERROR_SIGMA = 0.02
"""1 sigma of the map's scale error from the marker, drawn once per run [P]: a 0.2 m
marker seen from 1 m spans about 85 px of 640 (75 deg field of view); one pixel of
corner error on each side gives sqrt(2)/85 = 1.7 %, rounded to 2 %."""
MARKER_YAW_SIGMA_RAD = 0.7 * DEG
"""1 sigma of the map's yaw error from the marker's sides, drawn once per run [P]:
one pixel over the 85-pixel side, atan(1/85) = 0.67 deg."""

# --- drift (4.3.1, 4.4 footnote) ----------------------------------------------------------
DRIFT_PER_M = 0.005
"""Drift, 1 sigma per axis, per metre of distance from the map origin [P]: bounded when
the distance is (4.4 footnote); 0.5 cm/m keeps a 2 m flight within the 2.4 cm budget."""
DRIFT_TAU_S = 20.0
"""Correlation time of the drift direction (Ornstein-Uhlenbeck) [P]: map errors change
as keyframes are added, every 20 frames or more (4.2.4), i.e. over seconds."""

# --- tracking quality (4.2.3; thresholds not given) ----------------------------------------
POOR_RATE_RAD_S = 1.5
"""Angular rate above which tracking is "poor" [P]: at 60 Hz the image then turns by
1.4 deg per frame, which smears features over the small search radius of the fine stage."""
POOR_FLOW_PER_S = 2.0
"""Horizontal speed / height above which tracking is "poor" [P] (image flow of two
image-heights per second)."""
LOST_RATE_GOOD_PER_S = 1.0 / 300.0
"""Rate of losing track while tracking is good, per s [P] (one loss in five minutes)."""
LOST_RATE_POOR_PER_S = 0.5
"""Rate of losing track while tracking is poor, per s [P]."""
RECOVERY_S = 0.5
"""Mean time to relocalise after a loss (the recovery of [47]), s [P]; recovery needs
tracking conditions that are not poor."""

# --- EKF (vision.ekf) ----------------------------------------------------------------
IMU_INTERVAL_FRAMES = 2
"""'i' interval: one 'I' per 2 main-loop frames (64 Hz) [P]; docs/protocol.md budget."""
GYRO_NOISE_RAD_S = 0.01
"""Gyro white noise in the EKF, rad/s per sample [P] (the plant's rate noise plus the
ADC step of 0.068 deg/s; the 'I' mean over 2 frames)."""
ACC_NOISE_M_S2 = 3.0
"""Accelerometer noise in the EKF, m/s^2 [P]: the plant's 0.6 g rotor vibration
(docs/plant.md) averaged over the 'I' mean of 24 ADC samples is about 1.2 m/s^2;
taken larger because vibration is not white."""
GYRO_BIAS_WALK = 1e-4
"""Gyro bias random walk, rad/s per sqrt(s) [P]."""
ACC_BIAS_WALK = 1e-2
"""Accelerometer bias random walk, m/s^2 per sqrt(s) [P]."""
EKF_STALE_S = 0.3
"""Without a vision pose for this long the EKF stops claiming a valid position [P]
(the FlightCtrl's own stale timeout is 500 ms, firmware.mk_serial.VISION_STALE_MS)."""

"""Error-state EKF of the vision computer: position, velocity, attitude, gyro and acc biases.

Information: the thesis runs "extended Kalman filtering on the vision computer" (4.4)
but gives no equations, states or noise values; this filter is the project's [P].

* Nominal state: position p and velocity v (NED m, m/s), attitude q (unit quaternion
  body -> NED), gyro bias b_g (rad/s) and accelerometer bias b_a (m/s^2, body).
  Error state (15): dp, dv, dtheta (body-frame small rotation), db_g, db_a.
* Prediction with each IMU sample (the FlightCtrl's 'I': mean rate and specific force
  over ``dt``): q <- q exp((w - b_g) dt), v <- v + (R (f - b_a) + g) dt, p <- p + v dt;
  covariance with F = [[0 I 0 0 0], [0 0 -R[f]x 0 -R], [0 0 -[w]x -I 0], 0, 0] to
  first order, noise from :mod:`vision.params`. Without IMU samples it predicts with
  constant velocity and a larger velocity noise.
* Updates with vision poses: position (3) and attitude (3, the rotation vector of
  q^-1 q_meas), noise from the PTAM model's (state-dependent) sigmas.

Numerical form: numpy float64; the covariance is symmetrised after each step.
"""

from __future__ import annotations

import numpy as np

from vision import params as P
from vision.quat import qexp, qlog, qmul, qrot, skew

G = 9.80665
"""Standard gravity, m/s^2 (down is +z in NED)."""
CV_ACCEL_NOISE = 3.0
"""Acceleration noise of the constant-velocity prediction (no IMU), m/s^2 [P]."""


class Ekf:
    """The filter; ``t_s`` is the time its state refers to (the caller's clock)."""

    def __init__(self) -> None:
        self.initialised = False
        self.t_s = 0.0
        self.p = np.zeros(3)
        self.v = np.zeros(3)
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.bg = np.zeros(3)
        self.ba = np.zeros(3)
        self.P = np.zeros((15, 15))
        self.updates = 0

    def copy(self) -> Ekf:
        e = Ekf()
        e.initialised, e.t_s, e.updates = self.initialised, self.t_s, self.updates
        e.p, e.v, e.q = self.p.copy(), self.v.copy(), self.q.copy()
        e.bg, e.ba, e.P = self.bg.copy(), self.ba.copy(), self.P.copy()
        return e

    def initialise(self, t_s: float, p: np.ndarray, q: np.ndarray) -> None:
        self.initialised = True
        self.t_s = t_s
        self.p = np.array(p, float)
        self.v = np.zeros(3)
        self.q = np.array(q, float) / np.linalg.norm(q)
        self.P = np.diag(
            [0.05**2] * 3 + [0.5**2] * 3 + [(2 * P.DEG) ** 2] * 3 + [0.02**2] * 3 + [0.5**2] * 3
        )

    def predict_imu(self, t_end_s: float, gyro: np.ndarray, acc: np.ndarray) -> None:
        """Propagate to ``t_end_s`` with a mean rate (rad/s) and specific force (m/s^2, body)."""
        dt = t_end_s - self.t_s
        if dt <= 0:
            return
        w = np.asarray(gyro, float) - self.bg
        f = np.asarray(acc, float) - self.ba
        R = qrot(self.q)
        a = R @ f + np.array([0.0, 0.0, G])
        self.p = self.p + self.v * dt + 0.5 * a * dt * dt
        self.v = self.v + a * dt
        self.q = qmul(self.q, qexp(w * dt))
        self.q /= np.linalg.norm(self.q)
        F = np.eye(15)
        F[0:3, 3:6] = np.eye(3) * dt
        F[3:6, 6:9] = -R @ skew(f) * dt
        F[3:6, 12:15] = -R * dt
        F[6:9, 6:9] = np.eye(3) - skew(w) * dt
        F[6:9, 9:12] = -np.eye(3) * dt
        Q = np.zeros((15, 15))
        Q[3:6, 3:6] = np.eye(3) * (P.ACC_NOISE_M_S2 * dt) ** 2
        Q[6:9, 6:9] = np.eye(3) * (P.GYRO_NOISE_RAD_S * dt) ** 2
        Q[9:12, 9:12] = np.eye(3) * P.GYRO_BIAS_WALK**2 * dt
        Q[12:15, 12:15] = np.eye(3) * P.ACC_BIAS_WALK**2 * dt
        self.P = F @ self.P @ F.T + Q
        self.P = 0.5 * (self.P + self.P.T)
        self.t_s = t_end_s

    def predict_cv(self, t_end_s: float) -> None:
        """Propagate to ``t_end_s`` with constant velocity and attitude (no IMU)."""
        dt = t_end_s - self.t_s
        if dt <= 0:
            return
        self.p = self.p + self.v * dt
        F = np.eye(15)
        F[0:3, 3:6] = np.eye(3) * dt
        Q = np.zeros((15, 15))
        Q[3:6, 3:6] = np.eye(3) * CV_ACCEL_NOISE**2 * dt
        Q[6:9, 6:9] = np.eye(3) * (0.5 * dt) ** 2
        self.P = F @ self.P @ F.T + Q
        self.P = 0.5 * (self.P + self.P.T)
        self.t_s = t_end_s

    def update_pose(
        self, p_meas: np.ndarray, q_meas: np.ndarray, sigma_p: np.ndarray, sigma_att: float
    ) -> None:
        """Fuse a vision pose (cg position NED m, attitude) with its 1-sigma noise."""
        r = np.concatenate([np.asarray(p_meas, float) - self.p, qlog(qmul(self._qinv(), q_meas))])
        H = np.zeros((6, 15))
        H[0:3, 0:3] = np.eye(3)
        H[3:6, 6:9] = np.eye(3)
        Rm = np.diag(np.concatenate([np.asarray(sigma_p, float) ** 2, [sigma_att**2] * 3]))
        S = H @ self.P @ H.T + Rm
        K = np.linalg.solve(S, H @ self.P).T
        dx = K @ r
        self.p = self.p + dx[0:3]
        self.v = self.v + dx[3:6]
        self.q = qmul(self.q, qexp(dx[6:9]))
        self.q /= np.linalg.norm(self.q)
        self.bg = self.bg + dx[9:12]
        self.ba = self.ba + dx[12:15]
        IKH = np.eye(15) - K @ H
        self.P = IKH @ self.P @ IKH.T + K @ Rm @ K.T
        self.P = 0.5 * (self.P + self.P.T)
        self.updates += 1

    def _qinv(self) -> np.ndarray:
        return np.array([self.q[0], -self.q[1], -self.q[2], -self.q[3]])

"""Float design of the law: LQR and Kalman gains per decoupled axis, limits, mixers.

Information: with the mixer (2.32) cancelling E, the linear model (2.25)
decouples into one chain per axis (2.28-2.31), each with the motor lag tau
(2.17) on the commanded acceleration, extended by the integrators of (2.36)
and, for position, the tilt-to-acceleration coupling of (2.29)/(2.30):

* roll / pitch / yaw (table 6.1): x = (pdot, p, phi, int phi), u = pdot_cmd;
* roll / pitch with position (table 6.2): x = (pdot, p, phi, v, y, int y),
  vdot = +g phi for roll (east), udot = -g theta for pitch (north);
* altitude (table 6.2): x = (w, z, int z), wdot = w_cmd (the table has no
  wdot gain, so the lag is left out of this axis' design).

The LQR weights below are the design inputs. They were chosen by fitting the
continuous-time LQR (R = 1) to tables 6.1 and 6.2 at tau = 0.05 s, so that at
this plant's parameters the continuous design reproduces the thesis gains; the
law uses the *discrete* LQR with the same weights at the 128 Hz frame
(Qd = Q T, Rd = R T), which differs from the table by the sampling effect
(printed by ``python3 -m firmware.design``; see docs/control.md).

The observers are steady-state Kalman filters in "current estimator" form
(predict with the previous command, correct with this frame's measurement):
x_bar = A x + B u_prev, x = x_bar + M (y - C x_bar), M = P C' (C P C' + R)^-1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from scipy.signal import cont2discrete

from firmware.design.physical import FRAME_HZ, RING_SUM, Physical, gather

T_S = 1.0 / FRAME_HZ
"""Frame period, s."""

# --------------------------------------------------------------------------- design choices
LQR_WEIGHTS: dict[str, tuple[float, ...]] = {
    "roll": (5.9225, 285.0, 1000.0, 22500.0),
    "pitch": (5.9225, 282.0, 2800.0, 14400.0),
    "yaw": (1.6506, 7.375, 12.5, 1.5625),
    "roll_pos": (5.9347, 278.86, 0.0, 82.738, 0.0, 35.95),
    "pitch_pos": (5.9347, 278.86, 0.0, 82.738, 0.0, 35.95),
    "alt": (20.01, 52.976, 2.9584),
}
"""Diagonal LQR state weights per axis (R = 1), see the module docstring."""

TABLE_GAINS: dict[str, tuple[float, ...]] = {
    "roll": (2.15, 30.0, 100.0, 150.0),
    "pitch": (2.15, 30.0, 100.0, 120.0),
    "yaw": (0.775, 5.0, 5.0, 1.25),
    "roll_pos": (2.15, 30.0, 100.0, 18.9, 15.0, 6.0),
    "pitch_pos": (2.15, 30.0, 100.0, 18.9, 15.0, 6.0),
    "alt": (6.1, 8.6, 1.72),
}
"""Thesis tables 6.1 and 6.2 (magnitudes as printed)."""

GAIN_NAMES: dict[str, tuple[str, ...]] = {
    "roll": ("k_pdot", "k_p", "k_phi", "k_phi_i"),
    "pitch": ("k_qdot", "k_q", "k_theta", "k_theta_i"),
    "yaw": ("k_rdot", "k_r", "k_psi", "k_psi_i"),
    "roll_pos": ("k_pdot", "k_p", "k_phi", "k_v", "k_y", "k_y_i"),
    "pitch_pos": ("k_qdot", "k_q", "k_theta", "k_u", "k_x", "k_x_i"),
    "alt": ("k_zdot", "k_z", "k_z_i"),
}

LAWS: tuple[str, ...] = ("hexamac", "thesis", "thesis-printed")
"""The laws the design tool generates (``firmware/law_constants.py``,
``law_constants_thesis.py``, ``law_constants_thesis_printed.py``; docs/control.md
"Two laws"):

* ``hexamac``: the discrete LQR at 128 Hz with the weights that reproduce the tables in
  continuous time (``k_disc``), the yaw axis designed with the rotors' spin-up reaction,
  plus the acceleration-bias feed-forward and the thrust-tilt compensation;
* ``thesis-printed``: tables 6.1 / 6.2 exactly as printed (:func:`thesis_gains`),
  applied unchanged at the 128 Hz frame, and the thesis's baseline: no bias
  feed-forward, no thrust-tilt compensation (observers, limits and mixer are shared).
  Its yaw loop limit-cycles at motor start on this plant (k_rdot, docs/control.md);
* ``thesis``: the same with the one table gain that cannot fly on this plant left out,
  k_rdot = 0 (:data:`THESIS_LEFT_OUT`); every other gain as printed.
"""

THESIS_LEFT_OUT: dict[str, tuple[int, ...]] = {"yaw": (0,)}
"""Gains of the tables the ``thesis`` law sets to 0 (axis: indices into ``TABLE_GAINS``):
yaw k_rdot. As printed (+0.775 on the yaw acceleration state) the yaw loop oscillates at
the frame's Nyquist rate from motor start, growing to the command clamp within a second,
and the vehicle never takes off (``thesis-printed``; tests/test_thesis_law.py flies it).
Zero leaves the angular-acceleration feedback out rather than inventing a value; the
other three yaw gains stay as printed."""

# Kalman design: noise levels (rms) the observers are tuned for.
ATT_PROCESS_RAD_S2 = 3.0
"""Per-frame random change of angular acceleration (disturbance torques), rad/s^2."""
ALT_PROCESS_M_S2 = 0.8
"""Unmodelled vertical acceleration, per frame, m/s^2 (gusts, thrust error)."""
ALT_BIAS_WALK_M_S2 = 0.002
"""Per-frame random walk of the vertical acceleration bias, m/s^2."""
POS_PROCESS_M_S2 = 1.0
"""Unmodelled horizontal acceleration (drag, attitude error), per frame, m/s^2."""
POS_BIAS_WALK_M_S2 = 0.01
"""Per-frame random walk of the horizontal acceleration bias, m/s^2."""
POS_BIAS_MAX_M_S2 = 6.0
"""Clamp of the horizontal acceleration bias, m/s^2 (a sustained 0.5 g fits)."""
POS_NOISE_M = 0.024
"""Position measurement noise, m rms (thesis 6.2.2: PTAM vs motion capture)."""

# Attitude estimate (2.6.4): accelerometer correction and washout time constants.
ACC_TAU_GROUND_S = 0.5
"""Accelerometer correction on the ground (motors off or not in the air), s."""
ACC_TAU_AIR_S = 8.0
"""Accelerometer correction in the air (vibration and drag make it weak), s."""
WASHOUT_TAU_S = 60.0
"""Attitude washout (high-pass towards level) in the air, s."""

# Pilot and limits.
STICK_FULL = 1000
"""Stick full deflection (LawInputs units)."""
THROTTLE_HOVER = 500
"""Throttle stick value that commands 1 g of thrust in attitude mode."""
ANGLE_CMD_MAX_RAD = 0.40
"""Roll / pitch command at full stick, rad."""
YAW_RATE_CMD_MAX_RAD_S = 1.5
"""Yaw-rate command at full stick, rad/s."""
CLIMB_RATE_MAX_M_S = 1.0
"""Altitude-hold climb rate at full throttle deflection from mid, m/s."""
THROTTLE_DEADBAND = 100
"""Throttle deflection from mid ignored in altitude hold (stick units)."""
ANGLE_ERR_MAX_RAD = 0.5
"""Saturation of roll / pitch attitude error, rad."""
YAW_ERR_MAX_RAD = 0.35
"""Saturation of heading error, rad."""
TRANSIT_XY_DEFAULT_M_S = 1.0
TRANSIT_Z_DEFAULT_M_S = 0.5
"""Default transit speeds (2.35) when LawInputs gives 0, m/s."""
POS_ERR_ABS_MAX_M = 8.0
"""Hard clamp of horizontal position error whatever the transit speed, m."""
Z_ERR_ABS_MAX_M = 4.0
"""Hard clamp of altitude error whatever the transit speed, m."""
INT_REGION_ANGLE_RAD = 0.10
INT_REGION_YAW_RAD = 0.10
INT_REGION_POS_M = 0.30
INT_REGION_Z_M = 0.30
"""Anti-windup regions: an integrator accumulates only while |error| is inside."""
INT_HOLD_SPEED_SHIFT = 2
"""Outside its region a position / altitude integrator holds only while the vehicle
approaches the target faster than transit speed / 2**this (1/4: see docs/control.md)."""
INT_MAX_ATT_RAD_S2 = 20.0
INT_MAX_YAW_RAD_S2 = 2.0
INT_MAX_POS_RAD_S2 = 50.0
INT_MAX_Z_M_S2 = 6.0
"""Integrator clamps, as the largest command each integrator may contribute (position:
enough to hold the ~27 deg tilt a sustained 0.5 g needs; altitude: 0.6 g)."""
CMD_MAX_RP_RAD_S2 = 60.0
CMD_MAX_YAW_RAD_S2 = 8.0
"""Angular-acceleration command saturation, rad/s^2."""
AZ_MAX_G = 2.5
"""Largest commanded thrust as specific force, g."""
OMEGA_IDLE_FRACTION = 0.30
"""Idle rotor speed while running, as a fraction of hover speed."""
OMEGA_CMD_MAX_FRACTION = 0.95
"""Largest commanded rotor speed, as a fraction of the speed at setpoint 255 and nominal battery."""
POS_INPUT_MAX_M = 1000.0
"""Position inputs are clamped to +-1 km (the Q7 observers then fit int32)."""
ALT_BIAS_MAX_M_S2 = 6.0
"""Clamp of the altitude observer's acceleration bias, m/s^2."""
TILT2_MAX_RAD2 = 0.5
"""Clamp of phi^2 + theta^2 in the thrust tilt compensation, rad^2."""
BATTERY_MIN_V_PER_CELL = 3.0
BATTERY_MAX_V_PER_CELL = 4.25
"""Battery compensation range (clamped outside), V per cell."""


@dataclass
class FloatDesign:
    """Every constant of the law in SI units (floats): the input to quantisation and
    the parameters of the float reference."""

    phys: Physical
    t_s: float = T_S
    k_table_model: dict[str, np.ndarray] = field(default_factory=dict)
    """Continuous LQR on the lag-only model of the thesis (reproduces tables 6.1 / 6.2)."""
    k_cont: dict[str, np.ndarray] = field(default_factory=dict)
    k_disc: dict[str, np.ndarray] = field(default_factory=dict)
    """The gains the law flies: the discrete LQR at 128 Hz (``hexamac``) or tables 6.1 /
    6.2 (``thesis``, ``thesis-printed``: :func:`thesis_gains`)."""
    poles: dict[str, np.ndarray] = field(default_factory=dict)
    att_a: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    att_b: np.ndarray = field(default_factory=lambda: np.zeros(2))
    att_m: dict[str, np.ndarray] = field(default_factory=dict)
    yaw_a: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    yaw_b: np.ndarray = field(default_factory=lambda: np.zeros(2))
    alt_a: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    alt_b: np.ndarray = field(default_factory=lambda: np.zeros(3))
    alt_m_baro: np.ndarray = field(default_factory=lambda: np.zeros(3))
    alt_m_pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    pos_a: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    pos_b: np.ndarray = field(default_factory=lambda: np.zeros(3))
    pos_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    mixers: list[np.ndarray] = field(default_factory=list)
    """Mixing matrices, 6x4 each: nominal pinv(E), then pinv(E diag(lambda)) with
    propeller i's effectiveness set to zero (eq. 3.42), i = 1..6."""
    omega_idle: float = 0.0
    omega_cmd_max: float = 0.0
    law: str = "hexamac"
    """Which of :data:`LAWS` ``k_disc`` and the two switches below are."""
    bias_feedforward: bool = True
    """Feed the observers' acceleration biases forward (the tilt that cancels the
    horizontal bias, the vertical bias in the collective); not in the thesis."""
    tilt_compensation: bool = True
    """Divide the collective by cos(phi) cos(theta) (to first order); not in the thesis."""

    @property
    def g(self) -> float:
        return self.phys.gravity_m_s2


def _lqr_c(a: np.ndarray, b: np.ndarray, q: np.ndarray) -> np.ndarray:
    p = sla.solve_continuous_are(a, b, q, np.eye(1))
    return (b.T @ p).ravel()


def _lqr_d(ad: np.ndarray, bd: np.ndarray, q: np.ndarray, r: float) -> np.ndarray:
    p = sla.solve_discrete_are(ad, bd, q, np.eye(1) * r)
    k = np.linalg.solve(bd.T @ p @ bd + r, bd.T @ p @ ad)
    return k.ravel()


def _kalman(ad: np.ndarray, c: np.ndarray, qn: np.ndarray, rn: float) -> np.ndarray:
    """Steady-state filter-form Kalman gain M of the current estimator."""
    p = sla.solve_discrete_are(ad.T, c.T, qn, np.eye(1) * rn)  # a-priori covariance
    s = c @ p @ c.T + rn
    return (p @ c.T / s).ravel()


def yaw_reaction_ratio(phys: Physical) -> float:
    """beta: instantaneous yaw acceleration per commanded rdot from the rotors' spin-up.

    The rotors' reaction (2.14), -sum d_i I_p omega_dot_i, is proportional to the rate
    of change of the rotor-torque part Y of rdot: rdot = Y + (I_p / (2 omega_0 c_Q)) Ydot.
    With the lag Ydot = (u - Y) / tau this is rdot = (1 - beta) Y + beta u,
    beta = I_p / (2 omega_0 c_Q tau) (about 9 for the Hexa XL: a yaw command first
    produces nine times its steady effect, from the spin-up, then decays to it).
    """
    return phys.rotor_inertia_kg_m2 / (2 * phys.omega_hover_rad_s * phys.c_q * phys.motor_tau_s)


def axis_model(
    name: str, phys: Physical, rotor_reaction: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A, B) of one decoupled axis, states as in the module docstring.

    For yaw the first state is the rotor-torque part Y of rdot and, with
    ``rotor_reaction``, the spin-up reaction of ``yaw_reaction_ratio`` is included
    (``rotor_reaction=False`` is the lag-only model of 2.31 behind table 6.1).
    """
    tau, g = phys.motor_tau_s, phys.gravity_m_s2
    if name in ("roll", "pitch", "yaw"):
        a = np.zeros((4, 4))
        a[0, 0] = -1 / tau
        a[1, 0] = a[2, 1] = a[3, 2] = 1
        b = np.array([[1 / tau], [0], [0], [0]])
        if name == "yaw" and rotor_reaction:
            beta = yaw_reaction_ratio(phys)
            a[1, 0] = 1 - beta
            b[1, 0] = beta
    elif name in ("roll_pos", "pitch_pos"):
        a = np.zeros((6, 6))
        a[0, 0] = -1 / tau
        a[1, 0] = a[2, 1] = a[4, 3] = a[5, 4] = 1
        a[3, 2] = g if name == "roll_pos" else -g
        b = np.zeros((6, 1))
        b[0, 0] = 1 / tau
    elif name == "alt":
        a = np.zeros((3, 3))
        a[1, 0] = a[2, 1] = 1
        b = np.array([[1.0], [0], [0]])
    else:
        raise ValueError(f"unknown axis {name!r}")
    return a, b


def _zoh(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ad, bd, *_ = cont2discrete((a, b, np.eye(a.shape[0]), np.zeros_like(b)), T_S, "zoh")
    return ad, bd


def thesis_gains(
    k_table_model: dict[str, np.ndarray], printed: bool = True
) -> dict[str, np.ndarray]:
    """Tables 6.1 / 6.2 as printed (``TABLE_GAINS``), each with the sign of the law's
    feedback convention ``u = -K x``; with ``printed`` False the gains of
    :data:`THESIS_LEFT_OUT` are 0.

    The tables print magnitudes. The sign of each gain is the sign of the continuous
    LQR on the thesis's own lag-only model (``k_table_model``, which reproduces the
    tables to 1 %): positive everywhere except k_u, k_x, k_x_i (north acceleration is
    -g theta). No other value is changed: the thesis laws apply these gains unchanged at
    the 128 Hz frame. Yaw: k_rdot multiplies the yaw observer's acceleration state, the
    rotor-torque part Y of rdot (docs/control.md), which is rdot on the thesis's model.
    """
    out: dict[str, np.ndarray] = {}
    for axis, table in TABLE_GAINS.items():
        sign = np.sign(k_table_model[axis])
        if np.any(sign == 0):
            raise ValueError(f"{axis}: a gain of the table model is zero; its sign is unknown")
        out[axis] = sign * np.asarray(table, dtype=float)
        if not printed:
            for i in THESIS_LEFT_OUT.get(axis, ()):
                out[axis][i] = 0.0
    return out


def design(phys: Physical | None = None, law: str = "hexamac") -> FloatDesign:
    """Run the whole float design on the plant parameters for one of :data:`LAWS`."""
    if law not in LAWS:
        raise ValueError(f"law must be one of {', '.join(LAWS)}, got {law!r}")
    phys = gather() if phys is None else phys
    d = FloatDesign(phys=phys, law=law)
    for name, w in LQR_WEIGHTS.items():
        a, b = axis_model(name, phys)
        q = np.diag(w)
        d.k_table_model[name] = _lqr_c(*axis_model(name, phys, rotor_reaction=False), q)
        d.k_cont[name] = _lqr_c(a, b, q)
        ad, bd = _zoh(a, b)
        d.k_disc[name] = _lqr_d(ad, bd, q * T_S, T_S)
    if law in ("thesis", "thesis-printed"):
        d.k_disc = thesis_gains(d.k_table_model, printed=law == "thesis-printed")
        d.bias_feedforward = False
        d.tilt_compensation = False
    for name in LQR_WEIGHTS:
        ad, bd = _zoh(*axis_model(name, phys))
        d.poles[name] = np.log(np.linalg.eigvals(ad - bd @ d.k_disc[name][None, :])) / T_S

    # attitude observer: x = (pdot, p), u = pdot_cmd, y = gyro rate
    a, b = axis_model("roll", phys)
    ad, bd = _zoh(a[:2, :2], b[:2])
    d.att_a, d.att_b = ad, bd.ravel()
    gyro_r = phys.gyro_noise_rad_s**2 / RING_SUM + (phys.gyro_rad_s_per_count / RING_SUM) ** 2 / 12
    qn = np.diag([ATT_PROCESS_RAD_S2**2, 1e-12])
    m = _kalman(ad, np.array([[0.0, 1.0]]), qn, gyro_r)
    d.att_m = {"roll": m, "pitch": m}
    # yaw: x = (Y, r) with the spin-up reaction
    a, b = axis_model("yaw", phys)
    ad, bd = _zoh(a[:2, :2], b[:2])
    d.yaw_a, d.yaw_b = ad, bd.ravel()
    d.att_m["yaw"] = _kalman(ad, np.array([[0.0, 1.0]]), qn, gyro_r)

    # altitude observer: x = (w, z, abias) down, u = wdot model input (g + a_z_cmd), y = z
    a3 = np.array([[0, 0, 1.0], [1, 0, 0], [0, 0, 0]])
    b3 = np.array([[1.0], [0], [0]])
    ad3, bd3 = _zoh(a3, b3)
    d.alt_a, d.alt_b = ad3, bd3.ravel()
    qn3 = np.diag([(ALT_PROCESS_M_S2 * T_S) ** 2, 1e-12, ALT_BIAS_WALK_M_S2**2])
    c3 = np.array([[0.0, 1.0, 0.0]])
    baro_r = phys.baro_noise_m**2 / RING_SUM + (phys.baro_m_per_count / RING_SUM) ** 2 / 12
    d.alt_m_baro = _kalman(ad3, c3, qn3, baro_r)
    d.alt_m_pos = _kalman(ad3, c3, qn3, POS_NOISE_M**2)

    # horizontal observer: x = (v, x, abias), u = acceleration from tilt, y = x; the bias
    # absorbs what the tilt model misses (a sustained force, drag, attitude error)
    d.pos_a, d.pos_b = ad3, bd3.ravel()
    qn_pos = np.diag([(POS_PROCESS_M_S2 * T_S) ** 2, 1e-12, POS_BIAS_WALK_M_S2**2])
    d.pos_m = _kalman(ad3, c3, qn_pos, POS_NOISE_M**2)

    # mixers: nominal Moore-Penrose pseudo-inverse (2.32) and reconfigured ones (3.42)
    e = phys.e_sq
    d.mixers = [np.linalg.pinv(e)]
    for i in range(e.shape[1]):
        lam = np.ones(e.shape[1])
        lam[i] = 0.0
        mx = np.linalg.pinv(e @ np.diag(lam))
        mx[np.abs(mx) < 1e-9 * np.max(np.abs(mx))] = 0.0  # exact zeros for the abandoned rotor
        d.mixers.append(mx)
    d.omega_idle = OMEGA_IDLE_FRACTION * phys.omega_hover_rad_s
    d.omega_cmd_max = OMEGA_CMD_MAX_FRACTION * phys.omega_max_rad_s
    return d


def motor_volts(phys: Physical, omega: float) -> float:
    """Steady-state motor voltage for rotor speed ``omega`` (DC motor + hover torque), V."""
    torque = phys.c_q * omega * omega
    return phys.k_e_v_s * omega + phys.r_motor_ohm * (phys.i0_a + torque / phys.k_e_v_s)

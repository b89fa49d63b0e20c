"""Float reference of the control law: the same algorithm as ``firmware.law`` in SI floats.

Information: this is the law as designed, before quantisation: unquantised
gains from ``firmware.design.gains.design()``, exact unit conversions, exact
square root and exact 1 / V battery compensation, no rounding of intermediate
values. It follows ``firmware/law/step.py`` statement by statement (same order,
same saturations, same anti-windup regions), so the difference between the
two is the quantisation error alone. It takes the same ``LawInputs`` (integers)
as the integer law.

How far the integer law may differ from this reference (the quantisation error
budget: ``step_bounds``, ``free_running_bounds``, ``TRACKING_BOUNDS``,
``differences``) is ``firmware.design.error_budget``. ``Reference.state_from_law(st)``
converts the integer law's carried state exactly to SI, for the state-synchronised
comparison there (docs/control.md, "Quantisation").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware import law_constants as C
from firmware.design import gains as G
from firmware.design.gains import FloatDesign, motor_volts
from firmware.design.physical import RING_SUM
from firmware.design.quantise import Q_ACC, Q_WSQ
from firmware.law.step import MIX_FIELDS
from firmware.law.structs import LawInputs, LawState

MODE_OFF, MODE_GROUND, MODE_ATTITUDE, MODE_ALT_HOLD, MODE_POSITION = range(5)


@dataclass
class RefState:
    """State of the float law, SI units (rad, rad/s, rad/s^2, m, m/s, m/s^2, s)."""

    phi: float = 0.0
    theta: float = 0.0
    psi: float = 0.0
    psi_ref: float = 0.0
    acc: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Observed angular accelerations pdot, qdot, rdot."""
    rate: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Observed body rates p, q, r."""
    int_roll: float = 0.0
    int_pitch: float = 0.0
    int_yaw: float = 0.0
    z: float = 0.0
    w: float = 0.0
    abias: float = 0.0
    z_ref: float = 0.0
    int_z: float = 0.0
    xn: float = 0.0
    xe: float = 0.0
    vn: float = 0.0
    ve: float = 0.0
    bn: float = 0.0
    be: float = 0.0
    int_n: float = 0.0
    int_e: float = 0.0
    cmd: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    """Previous commands (a_z, pdot, qdot, rdot)."""
    mode: int = MODE_OFF
    pos_src: int = 0
    mix: np.ndarray = field(default_factory=lambda: np.zeros((6, 4)))


@dataclass
class RefOutputs:
    """Outputs of the float law: setpoints unrounded, estimates in SI units."""

    setpoints: list[float]
    phi: float
    theta: float
    psi: float
    rate: list[float]
    acc: list[float]
    alt_m: float
    climb_m_s: float
    vel_n: float
    vel_e: float
    cmd: list[float]
    mode: int


class Reference:
    """The float law bound to one design."""

    def __init__(self, design: FloatDesign | None = None) -> None:
        self.d = G.design() if design is None else design

    def reset(self, mixer: int = 0) -> RefState:
        st = RefState()
        st.mix = self.d.mixers[mixer].copy()
        return st

    def state_from_law(self, st: LawState) -> RefState:
        """The integer law's carried state ``st`` converted exactly to SI (no rounding).

        Q19 angles and angle integrals (rad, rad s), Q12 rates (rad/s), Q8 accelerations
        and commands (rad/s^2, m/s^2), Q7 mm positions and mm s integrals, Q4 mm/s speeds,
        Q16 m/s^2 biases. The mixing matrix is the design's unquantised one when the
        state holds one of ``MIXERS`` (the normal case), else the state's entries
        converted. Feeding this to :meth:`step` gives the state-synchronised comparison
        of ``tests/test_law_reference.py`` (bounds ``step_bounds()``).
        """
        q19, q12, q8 = 2.0**-19, 2.0**-12, 2.0**-8
        q7_m, q4_m, q16 = 2.0**-7 * 1e-3, 2.0**-4 * 1e-3, 2.0**-16
        return RefState(
            phi=st.phi_q19 * q19,
            theta=st.theta_q19 * q19,
            psi=st.psi_q19 * q19,
            psi_ref=st.psi_ref_q19 * q19,
            acc=[st.pdot_q8 * q8, st.qdot_q8 * q8, st.rdot_q8 * q8],
            rate=[st.p_q12 * q12, st.q_q12 * q12, st.r_q12 * q12],
            int_roll=st.int_roll_q19 * q19,
            int_pitch=st.int_pitch_q19 * q19,
            int_yaw=st.int_yaw_q19 * q19,
            z=st.z_q7 * q7_m,
            w=st.w_q4 * q4_m,
            abias=st.abias_q16 * q16,
            z_ref=st.z_ref_q7 * q7_m,
            int_z=st.int_z_q7 * q7_m,
            xn=st.xn_q7 * q7_m,
            xe=st.xe_q7 * q7_m,
            vn=st.vn_q4 * q4_m,
            ve=st.ve_q4 * q4_m,
            bn=st.bn_q16 * q16,
            be=st.be_q16 * q16,
            int_n=st.int_n_q7 * q7_m,
            int_e=st.int_e_q7 * q7_m,
            cmd=[st.cmd_az_q8 * q8, st.cmd_pdot_q8 * q8, st.cmd_qdot_q8 * q8, st.cmd_rdot_q8 * q8],
            mode=st.mode,
            pos_src=st.pos_src,
            mix=self._mixer_of(st),
        )

    def _mixer_of(self, st: LawState) -> np.ndarray:
        """The float mixing matrix that the integer state's ``mix_*`` fields encode."""
        ints = tuple(getattr(st, name) for name in MIX_FIELDS)
        n = len(MIX_FIELDS)
        for k in range(C.N_MIXERS):
            if tuple(C.MIXERS[k * n : (k + 1) * n]) == ints:
                return self.d.mixers[k].copy()
        shifts = (C.MIX_SHIFT_0, C.MIX_SHIFT_1, C.MIX_SHIFT_2, C.MIX_SHIFT_3)
        per_lsb = 2.0 ** (Q_ACC - Q_WSQ)
        return np.array(
            [[ints[4 * i + j] * per_lsb * 2.0 ** -shifts[j] for j in range(4)] for i in range(6)]
        )

    def step(self, inp: LawInputs, st0: RefState) -> tuple[RefOutputs, RefState]:  # noqa: C901
        d, ph = self.d, self.d.phys
        t, g = d.t_s, ph.gravity_m_s2
        st = RefState(**{k: getattr(st0, k) for k in st0.__dataclass_fields__})
        st.acc, st.rate, st.cmd, st.mix = list(st.acc), list(st.rate), list(st.cmd), st.mix.copy()
        running = inp.motors_running != 0
        airborne = running and inp.in_air != 0
        pos_ok = inp.pos_valid != 0
        if not running:
            mode = MODE_OFF
        elif not airborne:
            mode = MODE_GROUND
        elif pos_ok:
            mode = MODE_POSITION
        elif inp.alt_hold != 0:
            mode = MODE_ALT_HOLD
        else:
            mode = MODE_ATTITUDE
        if 1 <= inp.mixer_select <= len(d.mixers):
            st.mix = d.mixers[inp.mixer_select - 1].copy()

        # attitude
        k_rate = ph.gyro_rad_s_per_count / RING_SUM
        meas = [inp.gyro_roll * k_rate, inp.gyro_pitch * k_rate, inp.gyro_yaw * k_rate]
        k_tilt = ph.acc_g_per_count / RING_SUM
        acc_phi, acc_theta = -inp.acc_y * k_tilt, inp.acc_x * k_tilt
        k_acc = t / (G.ACC_TAU_AIR_S if airborne else G.ACC_TAU_GROUND_S)
        phi = st.phi + meas[0] * t
        phi += (acc_phi - phi) * k_acc
        theta = st.theta + meas[1] * t
        theta += (acc_theta - theta) * k_acc
        if airborne:
            phi -= phi * t / G.WASHOUT_TAU_S
            theta -= theta * t / G.WASHOUT_TAU_S
        phi = min(max(phi, -math.pi), math.pi)
        theta = min(max(theta, -math.pi), math.pi)
        psi = wrap_angle(st.psi + meas[2] * t)
        st.phi, st.theta, st.psi = phi, theta, psi

        # rate observers
        for ax in range(3):
            if ax == 2:
                a, b, m = d.yaw_a, d.yaw_b, d.att_m["yaw"]
            else:
                a, b, m = d.att_a, d.att_b, d.att_m["roll"]
            acc0, rate0, u = st.acc[ax], st.rate[ax], st0.cmd[ax + 1]
            acc_bar = a[0, 0] * acc0 + b[0] * u
            rate_bar = rate0 + a[1, 0] * acc0 + b[1] * u
            innov = meas[ax] - rate_bar
            st.acc[ax] = acc_bar + m[0] * innov
            st.rate[ax] = rate_bar + m[1] * innov

        # altitude observer
        src = 1 if pos_ok else 0
        if pos_ok:
            z_meas = _clip(inp.pos_d_mm * 1e-3, G.POS_INPUT_MAX_M)
            mz = d.alt_m_pos
        else:
            z_meas = -(inp.pressure_ground - inp.pressure) * ph.baro_m_per_count / RING_SUM
            mz = d.alt_m_baro
        if src != st0.pos_src:
            st.z = z_meas
        if airborne:
            acc_z = g + st0.cmd[0] + st.abias
            w_bar = st.w + d.alt_a[0, 2] * acc_z
            z_bar = st.z + t * st.w + d.alt_a[1, 2] * acc_z
        else:
            w_bar, z_bar = 0.0, st.z
        innov = z_meas - z_bar
        st.w = w_bar + mz[0] * innov
        st.z = z_bar + mz[1] * innov
        if airborne:
            st.abias = _clip(st.abias + mz[2] * innov, G.ALT_BIAS_MAX_M_S2)

        # horizontal observers
        sin_psi, cos_psi = math.sin(psi), math.cos(psi)
        if pos_ok:
            pn = _clip(inp.pos_n_mm * 1e-3, G.POS_INPUT_MAX_M)
            pe = _clip(inp.pos_e_mm * 1e-3, G.POS_INPUT_MAX_M)
            if st0.pos_src == 0:
                st.xn, st.xe, st.vn, st.ve = pn, pe, 0.0, 0.0
            else:
                if airborne:
                    a_fwd, a_right = -g * theta, g * phi
                    a_n = a_fwd * cos_psi - a_right * sin_psi + st.bn
                    a_e = a_fwd * sin_psi + a_right * cos_psi + st.be
                    vn_bar, ve_bar = st.vn + t * a_n, st.ve + t * a_e
                    xn_bar = st.xn + t * st.vn + d.pos_b[1] * a_n
                    xe_bar = st.xe + t * st.ve + d.pos_b[1] * a_e
                else:
                    vn_bar = ve_bar = 0.0
                    xn_bar, xe_bar = st.xn, st.xe
                mp = d.pos_m
                inn_n, inn_e = pn - xn_bar, pe - xe_bar
                st.vn, st.xn = vn_bar + mp[0] * inn_n, xn_bar + mp[1] * inn_n
                st.ve, st.xe = ve_bar + mp[0] * inn_e, xe_bar + mp[1] * inn_e
                if airborne:
                    st.bn = _clip(st.bn + mp[2] * inn_n, G.POS_BIAS_MAX_M_S2)
                    st.be = _clip(st.be + mp[2] * inn_e, G.POS_BIAS_MAX_M_S2)
        else:
            st.vn = st.ve = 0.0
        st.pos_src = src

        # pilot
        full = G.STICK_FULL
        sr = min(max(inp.stick_roll, -full), full)
        sp_ = min(max(inp.stick_pitch, -full), full)
        sy = min(max(inp.stick_yaw, -full), full)
        thr = min(max(inp.stick_throttle, 0), full)
        phi_cmd = sr * G.ANGLE_CMD_MAX_RAD / full
        theta_cmd = sp_ * G.ANGLE_CMD_MAX_RAD / full
        r_cmd = sy * G.YAW_RATE_CMD_MAX_RAD_S / full if airborne else 0.0

        kd = d.k_disc
        if airborne:
            st.psi_ref = wrap_angle(st.psi_ref + r_cmd * t)
        else:
            st.psi_ref = psi
        e_psi = _clip(wrap_angle(psi - st.psi_ref), G.YAW_ERR_MAX_RAD)
        if not airborne:
            st.int_yaw = 0.0
        elif abs(e_psi) < G.INT_REGION_YAW_RAD:
            st.int_yaw = _clip(st.int_yaw + e_psi * t, G.INT_MAX_YAW_RAD_S2 / kd["yaw"][3])
        k = kd["yaw"]
        u = k[0] * st.acc[2] + k[1] * (st.rate[2] - r_cmd) + k[2] * e_psi + k[3] * st.int_yaw
        cmd_r = _clip(-u, G.CMD_MAX_YAW_RAD_S2)

        if mode == MODE_POSITION:
            speed = (
                G.TRANSIT_XY_DEFAULT_M_S if inp.transit_xy_mm_s == 0 else inp.transit_xy_mm_s * 1e-3
            )
            kn = kd["pitch_pos"]
            elim = min(speed * abs(kn[3] / kn[4]), G.POS_ERR_ABS_MAX_M)
            tn = _clip(inp.target_n_mm * 1e-3, G.POS_INPUT_MAX_M)
            te = _clip(inp.target_e_mm * 1e-3, G.POS_INPUT_MAX_M)
            e_n = _clip(st.xn - tn, elim)
            e_e = _clip(st.xe - te, elim)
            int_max = G.INT_MAX_POS_RAD_S2 / abs(kd["roll_pos"][5])
            if _may_integrate(e_n, st.vn, G.INT_REGION_POS_M, speed):
                st.int_n = _clip(st.int_n + e_n * t, int_max)
            if _may_integrate(e_e, st.ve, G.INT_REGION_POS_M, speed):
                st.int_e = _clip(st.int_e + e_e * t, int_max)
            e_f = e_n * cos_psi + e_e * sin_psi
            e_r = e_e * cos_psi - e_n * sin_psi
            v_f = st.vn * cos_psi + st.ve * sin_psi
            v_r = st.ve * cos_psi - st.vn * sin_psi
            i_f = st.int_n * cos_psi + st.int_e * sin_psi
            i_r = st.int_e * cos_psi - st.int_n * sin_psi
            theta_ff = phi_ff = 0.0
            if d.bias_feedforward:
                b_f = st.bn * cos_psi + st.be * sin_psi
                b_r = st.be * cos_psi - st.bn * sin_psi
                theta_ff, phi_ff = b_f / g, -b_r / g
            k = kn
            u_q = k[0] * st.acc[1] + k[1] * st.rate[1] + k[2] * (theta - theta_ff)
            u_q += k[3] * v_f + k[4] * e_f + k[5] * i_f
            k = kd["roll_pos"]
            u_p = k[0] * st.acc[0] + k[1] * st.rate[0] + k[2] * (phi - phi_ff)
            u_p += k[3] * v_r + k[4] * e_r + k[5] * i_r
        else:
            st.int_n = st.int_e = 0.0
            e_phi = _clip(phi - phi_cmd, G.ANGLE_ERR_MAX_RAD)
            e_theta = _clip(theta - theta_cmd, G.ANGLE_ERR_MAX_RAD)
            if not airborne:
                st.int_roll = st.int_pitch = 0.0
            else:
                if abs(e_phi) < G.INT_REGION_ANGLE_RAD:
                    lim = G.INT_MAX_ATT_RAD_S2 / kd["roll"][3]
                    st.int_roll = _clip(st.int_roll + e_phi * t, lim)
                if abs(e_theta) < G.INT_REGION_ANGLE_RAD:
                    lim = G.INT_MAX_ATT_RAD_S2 / kd["pitch"][3]
                    st.int_pitch = _clip(st.int_pitch + e_theta * t, lim)
            k = kd["roll"]
            u_p = k[0] * st.acc[0] + k[1] * st.rate[0] + k[2] * e_phi + k[3] * st.int_roll
            k = kd["pitch"]
            u_q = k[0] * st.acc[1] + k[1] * st.rate[1] + k[2] * e_theta + k[3] * st.int_pitch
        cmd_p = _clip(-u_p, G.CMD_MAX_RP_RAD_S2)
        cmd_q = _clip(-u_q, G.CMD_MAX_RP_RAD_S2)

        if mode in (MODE_POSITION, MODE_ALT_HOLD):
            if mode == MODE_POSITION:
                st.z_ref = _clip(inp.target_d_mm * 1e-3, G.POS_INPUT_MAX_M)
            else:
                if st0.mode != MODE_ALT_HOLD:
                    st.z_ref = st.z
                dev = thr - full // 2
                climb = G.CLIMB_RATE_MAX_M_S / (full // 2 - G.THROTTLE_DEADBAND)
                if dev > G.THROTTLE_DEADBAND:
                    st.z_ref -= (dev - G.THROTTLE_DEADBAND) * climb * t
                elif dev < -G.THROTTLE_DEADBAND:
                    st.z_ref -= (dev + G.THROTTLE_DEADBAND) * climb * t
            speed = (
                G.TRANSIT_Z_DEFAULT_M_S if inp.transit_z_mm_s == 0 else inp.transit_z_mm_s * 1e-3
            )
            ka = kd["alt"]
            zlim = min(speed * abs(ka[0] / ka[1]), G.Z_ERR_ABS_MAX_M)
            e_z = _clip(st.z - st.z_ref, zlim)
            if _may_integrate(e_z, st.w, G.INT_REGION_Z_M, speed):
                st.int_z = _clip(st.int_z + e_z * t, G.INT_MAX_Z_M_S2 / ka[2])
            u_z = ka[0] * st.w + ka[1] * e_z + ka[2] * st.int_z
            az = -g - u_z - (st.abias if d.bias_feedforward else 0.0)
            if d.tilt_compensation:
                tilt2 = min(phi * phi + theta * theta, G.TILT2_MAX_RAD2)
                az += az * tilt2 / 2
        else:
            st.int_z = 0.0
            st.z_ref = st.z
            az = -thr * g / G.THROTTLE_HOVER
        cmd_az = min(max(az, -G.AZ_MAX_G * g), 0.0)
        if mode == MODE_OFF:
            cmd_az = cmd_p = cmd_q = cmd_r = 0.0
            st.int_roll = st.int_pitch = 0.0

        setpoints = [0.0] * 6
        if mode != MODE_OFF:
            cmd = np.array([cmd_az, cmd_p, cmd_q, cmd_r])
            active = np.any(st.mix != 0.0, axis=1)
            wsq = st.mix @ cmd
            w_idle, w_max = d.omega_idle**2, d.omega_cmd_max**2
            shift = 0.0
            if np.any(active):
                hi, lo = float(np.max(wsq[active])), float(np.min(wsq[active]))
                if hi - lo > w_max - w_idle:
                    shift = (w_max + w_idle) / 2 - (hi + lo) / 2
                elif hi > w_max:
                    shift = w_max - hi
                elif lo < w_idle:
                    shift = w_idle - lo
            if inp.battery_mv == 0:
                vb = ph.battery_nominal_v
            else:
                vb = min(
                    max(inp.battery_mv * 1e-3, G.BATTERY_MIN_V_PER_CELL * ph.battery_cells),
                    G.BATTERY_MAX_V_PER_CELL * ph.battery_cells,
                )
            for i in range(6):
                w2 = min(max(wsq[i] + shift, w_idle), w_max) if active[i] else w_idle
                sp = ph.setpoint_max * motor_volts(ph, math.sqrt(w2)) / vb
                setpoints[i] = min(max(sp, ph.setpoint_min_running + 1), ph.setpoint_max)
        st.cmd = [cmd_az, cmd_p, cmd_q, cmd_r]
        st.mode = mode
        out = RefOutputs(
            setpoints=setpoints,
            phi=phi,
            theta=theta,
            psi=psi,
            rate=list(st.rate),
            acc=list(st.acc),
            alt_m=-st.z,
            climb_m_s=-st.w,
            vel_n=st.vn,
            vel_e=st.ve,
            cmd=list(st.cmd),
            mode=mode,
        )
        return out, st


def _may_integrate(err: float, speed: float, region: float, transit: float) -> bool:
    """The anti-windup rule of ``firmware.law.step._may_integrate``."""
    if abs(err) < region:
        return True
    hold = transit / 2**G.INT_HOLD_SPEED_SHIFT
    return speed > -hold if err > 0 else speed < hold


def _clip(x: float, lim: float) -> float:
    return -lim if x < -lim else lim if x > lim else x


def wrap_angle(a: float) -> float:
    """An angle [rad] brought back into -pi..pi (one turn at most, as the law does)."""
    if a > math.pi:
        a -= 2 * math.pi
    elif a < -math.pi:
        a += 2 * math.pi
    return a

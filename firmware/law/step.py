"""The law's one frame: estimation (step 5) and control (step 6), integer only.

Information: written to port line by line to C (``firmware/avr/``). Every
product is ``mulsr(x, K, S)`` with an int16-range ``x`` and a generated
constant (``firmware/law_constants.py``), or for the 27 state-feedback gains an
int16 of the gain table ``LawGains`` (``set_gains``: the settings' percentages of
the designed ``K``, with its shift ``S``); sums are int32; every value that is
stored in an int16 field is saturated first (``sat16``), so the only wraps are
the ones C would also do (none at the input extremes, see tests/test_law.py).
No division anywhere; the battery compensation uses a second-order series of
1 / V instead of dividing.

Order of the frame:

1. mode from ``motors_running`` / ``in_air`` / ``pos_valid`` / ``alt_hold``;
   mixer hook (``mixer_select``);
2. gyro sums -> rates (rad/s Q12); attitude = integrated gyros, pulled towards
   the accelerometer tilt (strongly on the ground, weakly in the air) and
   washed out towards level in the air (2.6.4); heading integrated and wrapped;
3. per-axis Kalman observers of (angular acceleration, rate), the altitude
   observer (speed, altitude, acceleration bias) on baro or position, the
   horizontal observers (speed, position) on the position input;
4. pilot commands; LQR state feedback per axis (table 6.1 structure, or
   table 6.2 with position), error saturation (2.35), integrators with
   anti-windup regions, command saturation;
5. square-speed mixing (2.32 / 3.42) with attitude priority over collective,
   idle floor and top limit, integer square root, and the setpoint map
   (back-EMF + winding drop, battery compensated) to 0..255.
"""

from __future__ import annotations

from collections.abc import Sequence

from firmware import law_constants as C
from firmware.cint import clamp, div, isqrt32, mulsr, sat16, wrap32
from firmware.law.structs import LawGains, LawInputs, LawOutputs, LawState

MODE_OFF = 0
MODE_GROUND = 1
MODE_ATTITUDE = 2
MODE_ALT_HOLD = 3
MODE_POSITION = 4

FLAG_RANGE = 1
"""Mixer: the attitude demand spans more than idle..max; it was clipped."""
FLAG_TOP = 2
"""A rotor is at its upper limit (speed or setpoint 255)."""
FLAG_IDLE = 4
"""A rotor is held at idle."""
FLAG_ERR_SAT = 8
"""An attitude, heading, position or altitude error was saturated."""

N_ROTORS = 6
MIX_COLS = 4
MIX_FIELDS = tuple(f"mix_{i + 1}_{j}" for i in range(N_ROTORS) for j in range(MIX_COLS))
"""LawState field names of the mixing matrix, row-major (rotor, column)."""


N_GAINS = 27
"""Gains in ``LawGains`` (``protocol.messages.LAW_GAINS``, the settings' gain fields)."""


def designed_gains() -> tuple[int, ...]:
    """The law's designed gain mantissas ``K_<AXIS>_<TERM>`` (its constants ``C``), in
    ``LawGains`` order."""
    return (
        C.K_ROLL_ACC,
        C.K_ROLL_RATE,
        C.K_ROLL_ANGLE,
        C.K_ROLL_INT,
        C.K_PITCH_ACC,
        C.K_PITCH_RATE,
        C.K_PITCH_ANGLE,
        C.K_PITCH_INT,
        C.K_YAW_ACC,
        C.K_YAW_RATE,
        C.K_YAW_ANGLE,
        C.K_YAW_INT,
        C.K_EAST_ACC,
        C.K_EAST_RATE,
        C.K_EAST_ANGLE,
        C.K_EAST_VEL,
        C.K_EAST_POS,
        C.K_EAST_INT,
        C.K_NORTH_ACC,
        C.K_NORTH_RATE,
        C.K_NORTH_ANGLE,
        C.K_NORTH_VEL,
        C.K_NORTH_POS,
        C.K_NORTH_INT,
        C.K_ALT_VEL,
        C.K_ALT_POS,
        C.K_ALT_INT,
    )


def gains_for(pcts: Sequence[int]) -> LawGains:
    """The gain table for the percentages ``pcts`` (``LawGains`` order, each 0..200):
    ``k = (K * pct) / 100`` with C's truncating division (``firmware.cint.div``), the
    designed shift kept (``k`` has the Q-format of ``K``). ``|K| < 16384``, so
    ``|k| < 32768`` (int16) for every pct up to 200. ``ValueError`` for a wrong count or a
    pct outside 0..200. Run when settings are applied, never in the frame."""
    k = designed_gains()
    if len(pcts) != N_GAINS:
        raise ValueError(f"{N_GAINS} gain percentages needed, got {len(pcts)}")
    vals: list[int] = []
    for i in range(N_GAINS):
        p = pcts[i]
        if not 0 <= p <= 200:
            raise ValueError(f"gain percentage {i} is {p}, not 0..200")
        vals.append(div(k[i] * p, 100))
    g = LawGains(*vals)
    g.check()
    return g


_gains: LawGains = gains_for([100] * N_GAINS)
"""The table ``law_step`` reads (the firmware's RAM table, the C twin's ``law_gains``)."""


def set_gains(g: LawGains) -> None:
    """Make ``g`` the table ``law_step`` reads from the next call on (the firmware does
    it when settings are applied; ``firmware.law.laws.load_law`` for a private law
    module, with that law's designed gains)."""
    global _gains
    _gains = g


def gains() -> LawGains:
    """The table ``law_step`` reads now."""
    return _gains


def law_reset(mixer: int = 0) -> LawState:
    """The state at power-up: everything zero, mixing matrix ``MIXERS[mixer]`` (0 = nominal)."""
    if not 0 <= mixer < C.N_MIXERS:
        raise ValueError(f"mixer must be 0..{C.N_MIXERS - 1}, got {mixer}")
    st = LawState()
    base = mixer * N_ROTORS * MIX_COLS
    for n, name in enumerate(MIX_FIELDS):
        setattr(st, name, C.MIXERS[base + n])
    return st


def _wrap_pi_q19(a: int) -> int:
    """Bring an angle (rad Q19) within one turn of zero back into -pi..pi."""
    if a > C.PI_Q19:
        a -= C.TWO_PI_Q19
    elif a < -C.PI_Q19:
        a += C.TWO_PI_Q19
    return a


def sin_q14(bam: int) -> int:
    """sin of a binary angle (0..65535 = one turn), Q14, by the quadrant table."""
    bam &= 0xFFFF
    quadrant = bam >> 14
    x = bam & 0x3FFF
    if quadrant & 1:
        x = 0x4000 - x
    idx = x >> 8
    if idx >= 64:
        v = C.SIN_TABLE_Q14[64]
    else:
        lo = C.SIN_TABLE_Q14[idx]
        v = lo + (((C.SIN_TABLE_Q14[idx + 1] - lo) * (x & 0xFF) + 128) >> 8)
    return -v if quadrant & 2 else v


def _rate_observer(acc: int, rate: int, cmd: int, meas: int) -> tuple[int, int]:
    """Roll / pitch Kalman step: (accel Q8, rate Q12) from the last command Q8 and the gyro rate Q12."""
    acc_bar = acc + mulsr(cmd - acc, C.OBS_LAG, C.OBS_LAG_SHIFT)
    rate_bar = rate + mulsr(acc, C.OBS_A21, C.OBS_A21_SHIFT) + mulsr(cmd, C.OBS_B2, C.OBS_B2_SHIFT)
    innov = sat16(meas - rate_bar)
    acc_new = sat16(acc_bar + mulsr(innov, C.OBS_M_ACC, C.OBS_M_ACC_SHIFT))
    rate_new = sat16(rate_bar + mulsr(innov, C.OBS_M_RATE, C.OBS_M_RATE_SHIFT))
    return acc_new, rate_new


def _yaw_observer(acc: int, rate: int, cmd: int, meas: int) -> tuple[int, int]:
    """Yaw Kalman step: the state ``acc`` is the rotor-torque part Y of rdot (Q8); the
    rotors' spin-up reaction makes the command act on the rate directly (``OBS_YAW_B2``)."""
    acc_bar = acc + mulsr(cmd - acc, C.OBS_YAW_LAG, C.OBS_YAW_LAG_SHIFT)
    rate_bar = (
        rate
        + mulsr(acc, C.OBS_YAW_A21, C.OBS_YAW_A21_SHIFT)
        + mulsr(cmd, C.OBS_YAW_B2, C.OBS_YAW_B2_SHIFT)
    )
    innov = sat16(meas - rate_bar)
    acc_new = sat16(acc_bar + mulsr(innov, C.OBS_YAW_M_ACC, C.OBS_YAW_M_ACC_SHIFT))
    rate_new = sat16(rate_bar + mulsr(innov, C.OBS_YAW_M_RATE, C.OBS_YAW_M_RATE_SHIFT))
    return acc_new, rate_new


def _may_integrate(err: int, speed: int, region: int, transit: int) -> bool:
    """Anti-windup rule of the position and altitude integrators.

    Integrate inside the region around the target (2.6.4). Outside it, hold
    the integrator only while the vehicle is in transit, i.e. approaching the
    target faster than ``transit >> INT_HOLD_SPEED_SHIFT`` (a quarter of the
    transit speed, mm/s). A transit
    then never winds the integrator, but a sustained disturbance that stalls
    the vehicle (or pushes it away) does, until it approaches again; with the
    error saturated and the integrator frozen it would otherwise stay put.
    """
    if -region < err < region:
        return True
    if err > 0:
        return speed > -(transit >> C.INT_HOLD_SPEED_SHIFT)
    return speed < (transit >> C.INT_HOLD_SPEED_SHIFT)


def _q4_to_mm(x_q4: int) -> int:
    """mm/s Q4 -> mm/s, rounded (the Q4 observers stay within +-32767 mm/s)."""
    return (x_q4 + 8) >> 4


def _q7_to_mm(x_q7: int) -> int:
    """mm Q7 -> mm, rounded."""
    return (x_q7 + 64) >> 7


def law_step(inp: LawInputs, st: LawState) -> tuple[LawOutputs, LawState]:
    """One 128 Hz frame of estimation and control. Pure: ``st`` is not modified."""
    s = st.copy()
    out = LawOutputs()
    g = _gains
    flags = 0

    # ------------------------------------------------------------ 1. mode, mixer hook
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
    sel = inp.mixer_select
    if 1 <= sel <= C.N_MIXERS:
        base = (sel - 1) * N_ROTORS * MIX_COLS
        for n, name in enumerate(MIX_FIELDS):
            setattr(s, name, C.MIXERS[base + n])

    # ------------------------------------------------------------ 2. attitude
    gp = sat16(mulsr(inp.gyro_roll, C.GYRO_TO_RATE_Q12, C.GYRO_TO_RATE_Q12_SHIFT))
    gq = sat16(mulsr(inp.gyro_pitch, C.GYRO_TO_RATE_Q12, C.GYRO_TO_RATE_Q12_SHIFT))
    gr = sat16(mulsr(inp.gyro_yaw, C.GYRO_TO_RATE_Q12, C.GYRO_TO_RATE_Q12_SHIFT))
    acc_phi = sat16(-mulsr(inp.acc_y, C.ACC_TO_ANGLE_Q12, C.ACC_TO_ANGLE_Q12_SHIFT))
    acc_theta = sat16(mulsr(inp.acc_x, C.ACC_TO_ANGLE_Q12, C.ACC_TO_ANGLE_Q12_SHIFT))
    if airborne:
        k_acc, k_acc_s = C.ACC_GAIN_AIR, C.ACC_GAIN_AIR_SHIFT
    else:
        k_acc, k_acc_s = C.ACC_GAIN_GROUND, C.ACC_GAIN_GROUND_SHIFT
    phi = s.phi_q19 + gp
    phi += mulsr(sat16(acc_phi - (phi >> 7)), k_acc, k_acc_s)
    theta = s.theta_q19 + gq
    theta += mulsr(sat16(acc_theta - (theta >> 7)), k_acc, k_acc_s)
    if airborne:
        phi -= mulsr(phi >> 7, C.WASHOUT_GAIN, C.WASHOUT_GAIN_SHIFT)
        theta -= mulsr(theta >> 7, C.WASHOUT_GAIN, C.WASHOUT_GAIN_SHIFT)
    phi = clamp(phi, -C.PI_Q19, C.PI_Q19)
    theta = clamp(theta, -C.PI_Q19, C.PI_Q19)
    psi = _wrap_pi_q19(s.psi_q19 + gr)
    s.phi_q19, s.theta_q19, s.psi_q19 = phi, theta, psi
    phi12, theta12, psi12 = phi >> 7, theta >> 7, psi >> 7

    # ------------------------------------------------------------ 3. observers
    s.pdot_q8, s.p_q12 = _rate_observer(s.pdot_q8, s.p_q12, st.cmd_pdot_q8, gp)
    s.qdot_q8, s.q_q12 = _rate_observer(s.qdot_q8, s.q_q12, st.cmd_qdot_q8, gq)
    s.rdot_q8, s.r_q12 = _yaw_observer(s.rdot_q8, s.r_q12, st.cmd_rdot_q8, gr)

    src = 1 if pos_ok else 0
    if pos_ok:
        z_meas = clamp(inp.pos_d_mm, -C.POS_IN_MAX_MM, C.POS_IN_MAX_MM)
        m_w, m_w_s = C.ALT_M_W_POS, C.ALT_M_W_POS_SHIFT
        m_z, m_z_s = C.ALT_M_Z_POS, C.ALT_M_Z_POS_SHIFT
        m_b, m_b_s = C.ALT_M_B_POS, C.ALT_M_B_POS_SHIFT
    else:
        z_meas = -mulsr(inp.pressure_ground - inp.pressure, C.BARO_TO_MM, C.BARO_TO_MM_SHIFT)
        m_w, m_w_s = C.ALT_M_W_BARO, C.ALT_M_W_BARO_SHIFT
        m_z, m_z_s = C.ALT_M_Z_BARO, C.ALT_M_Z_BARO_SHIFT
        m_b, m_b_s = C.ALT_M_B_BARO, C.ALT_M_B_BARO_SHIFT
    if src != st.pos_src:
        s.z_q7 = z_meas << 7
    if airborne:
        acc_z = C.G_Q8 + st.cmd_az_q8 + ((s.abias_q16 + 128) >> 8)
        w_bar = s.w_q4 + mulsr(acc_z, C.ALT_A_TO_W, C.ALT_A_TO_W_SHIFT)
        z_bar = s.z_q7 + _q4_to_mm(s.w_q4) + mulsr(acc_z, C.ALT_A_TO_Z, C.ALT_A_TO_Z_SHIFT)
    else:
        w_bar = 0
        z_bar = s.z_q7
    innov = sat16(z_meas - _q7_to_mm(z_bar))
    s.w_q4 = clamp(w_bar + mulsr(innov, m_w, m_w_s), -C.VEL_Q4_MAX, C.VEL_Q4_MAX)
    w_mm_s = _q4_to_mm(s.w_q4)
    s.z_q7 = z_bar + mulsr(innov, m_z, m_z_s)
    if airborne:
        s.abias_q16 = clamp(
            s.abias_q16 + mulsr(innov, m_b, m_b_s), -C.ABIAS_MAX_Q16, C.ABIAS_MAX_Q16
        )

    bam = mulsr(psi12, C.PSI_TO_BAM16, C.PSI_TO_BAM16_SHIFT)
    sin_psi = sin_q14(bam)
    cos_psi = sin_q14(bam + 0x4000)
    if pos_ok:
        pn = clamp(inp.pos_n_mm, -C.POS_IN_MAX_MM, C.POS_IN_MAX_MM)
        pe = clamp(inp.pos_e_mm, -C.POS_IN_MAX_MM, C.POS_IN_MAX_MM)
        if st.pos_src == 0:
            s.xn_q7, s.xe_q7 = pn << 7, pe << 7
            s.vn_q4 = s.ve_q4 = 0
        else:
            if airborne:
                a_fwd = -mulsr(theta12, C.TILT_TO_ACC_Q8, C.TILT_TO_ACC_Q8_SHIFT)
                a_right = mulsr(phi12, C.TILT_TO_ACC_Q8, C.TILT_TO_ACC_Q8_SHIFT)
                a_n = mulsr(a_fwd, cos_psi, 14) - mulsr(a_right, sin_psi, 14)
                a_e = mulsr(a_fwd, sin_psi, 14) + mulsr(a_right, cos_psi, 14)
                a_n += (s.bn_q16 + 128) >> 8
                a_e += (s.be_q16 + 128) >> 8
                vn_bar = s.vn_q4 + mulsr(a_n, C.POS_A_TO_V, C.POS_A_TO_V_SHIFT)
                ve_bar = s.ve_q4 + mulsr(a_e, C.POS_A_TO_V, C.POS_A_TO_V_SHIFT)
                xn_bar = s.xn_q7 + _q4_to_mm(s.vn_q4) + mulsr(a_n, C.POS_A_TO_X, C.POS_A_TO_X_SHIFT)
                xe_bar = s.xe_q7 + _q4_to_mm(s.ve_q4) + mulsr(a_e, C.POS_A_TO_X, C.POS_A_TO_X_SHIFT)
            else:
                vn_bar = ve_bar = 0
                xn_bar, xe_bar = s.xn_q7, s.xe_q7
            innov_n = sat16(pn - _q7_to_mm(xn_bar))
            innov_e = sat16(pe - _q7_to_mm(xe_bar))
            vn_bar += mulsr(innov_n, C.POS_M_V, C.POS_M_V_SHIFT)
            ve_bar += mulsr(innov_e, C.POS_M_V, C.POS_M_V_SHIFT)
            s.vn_q4 = clamp(vn_bar, -C.VEL_Q4_MAX, C.VEL_Q4_MAX)
            s.ve_q4 = clamp(ve_bar, -C.VEL_Q4_MAX, C.VEL_Q4_MAX)
            s.xn_q7 = xn_bar + mulsr(innov_n, C.POS_M_X, C.POS_M_X_SHIFT)
            s.xe_q7 = xe_bar + mulsr(innov_e, C.POS_M_X, C.POS_M_X_SHIFT)
            if airborne:
                s.bn_q16 = clamp(
                    s.bn_q16 + mulsr(innov_n, C.POS_M_B, C.POS_M_B_SHIFT),
                    -C.POS_BIAS_MAX_Q16,
                    C.POS_BIAS_MAX_Q16,
                )
                s.be_q16 = clamp(
                    s.be_q16 + mulsr(innov_e, C.POS_M_B, C.POS_M_B_SHIFT),
                    -C.POS_BIAS_MAX_Q16,
                    C.POS_BIAS_MAX_Q16,
                )
    else:
        s.vn_q4 = s.ve_q4 = 0
    s.pos_src = src
    vn_mm_s, ve_mm_s = _q4_to_mm(s.vn_q4), _q4_to_mm(s.ve_q4)

    # ------------------------------------------------------------ 4. control
    stick_roll = clamp(inp.stick_roll, -C.STICK_FULL, C.STICK_FULL)
    stick_pitch = clamp(inp.stick_pitch, -C.STICK_FULL, C.STICK_FULL)
    stick_yaw = clamp(inp.stick_yaw, -C.STICK_FULL, C.STICK_FULL)
    throttle = clamp(inp.stick_throttle, 0, C.STICK_FULL)
    phi_cmd = mulsr(stick_roll, C.STICK_TO_ANGLE_Q12, C.STICK_TO_ANGLE_Q12_SHIFT)
    theta_cmd = mulsr(stick_pitch, C.STICK_TO_ANGLE_Q12, C.STICK_TO_ANGLE_Q12_SHIFT)
    r_cmd = mulsr(stick_yaw, C.STICK_TO_YAW_RATE_Q12, C.STICK_TO_YAW_RATE_Q12_SHIFT)
    if not airborne:
        r_cmd = 0  # on the ground the yaw stick arms / disarms (MikroKopter), it does not yaw

    # heading
    if airborne:
        s.psi_ref_q19 = _wrap_pi_q19(s.psi_ref_q19 + r_cmd)
    else:
        s.psi_ref_q19 = psi
    e_psi = _wrap_pi_q19(psi - s.psi_ref_q19) >> 7
    if e_psi > C.YAW_ERR_MAX_Q12 or e_psi < -C.YAW_ERR_MAX_Q12:
        e_psi = clamp(e_psi, -C.YAW_ERR_MAX_Q12, C.YAW_ERR_MAX_Q12)
        flags |= FLAG_ERR_SAT
    if not airborne:
        s.int_yaw_q19 = 0
    elif -C.INT_REGION_YAW_Q12 < e_psi < C.INT_REGION_YAW_Q12:
        s.int_yaw_q19 = clamp(s.int_yaw_q19 + e_psi, -C.INT_MAX_YAW_Q19, C.INT_MAX_YAW_Q19)
    u = (
        mulsr(s.rdot_q8, g.k_yaw_acc, C.K_YAW_ACC_SHIFT)
        + mulsr(sat16(s.r_q12 - r_cmd), g.k_yaw_rate, C.K_YAW_RATE_SHIFT)
        + mulsr(e_psi, g.k_yaw_angle, C.K_YAW_ANGLE_SHIFT)
        + mulsr(s.int_yaw_q19 >> 7, g.k_yaw_int, C.K_YAW_INT_SHIFT)
    )
    cmd_r = clamp(-u, -C.CMD_MAX_YAW_Q8, C.CMD_MAX_YAW_Q8)

    if mode == MODE_POSITION:
        speed = C.TRANSIT_XY_DEFAULT_MM_S if inp.transit_xy_mm_s == 0 else inp.transit_xy_mm_s
        speed = min(speed, 0x7FFF)
        elim = min(
            mulsr(speed, C.TRANSIT_XY_TO_ELIM, C.TRANSIT_XY_TO_ELIM_SHIFT),
            C.POS_ERR_MAX_MM,
        )
        tn = clamp(inp.target_n_mm, -C.POS_IN_MAX_MM, C.POS_IN_MAX_MM)
        te = clamp(inp.target_e_mm, -C.POS_IN_MAX_MM, C.POS_IN_MAX_MM)
        raw_n = _q7_to_mm(s.xn_q7) - tn
        raw_e = _q7_to_mm(s.xe_q7) - te
        e_n = clamp(raw_n, -elim, elim)
        e_e = clamp(raw_e, -elim, elim)
        if e_n != raw_n or e_e != raw_e:
            flags |= FLAG_ERR_SAT
        if _may_integrate(e_n, vn_mm_s, C.INT_REGION_POS_MM, speed):
            s.int_n_q7 = clamp(s.int_n_q7 + e_n, -C.INT_MAX_POS_Q7, C.INT_MAX_POS_Q7)
        if _may_integrate(e_e, ve_mm_s, C.INT_REGION_POS_MM, speed):
            s.int_e_q7 = clamp(s.int_e_q7 + e_e, -C.INT_MAX_POS_Q7, C.INT_MAX_POS_Q7)
        i_n = s.int_n_q7 >> 7
        i_e = s.int_e_q7 >> 7
        # earth (north, east) -> heading frame (forward, right)
        e_f = mulsr(e_n, cos_psi, 14) + mulsr(e_e, sin_psi, 14)
        e_r = mulsr(e_e, cos_psi, 14) - mulsr(e_n, sin_psi, 14)
        v_f = mulsr(vn_mm_s, cos_psi, 14) + mulsr(ve_mm_s, sin_psi, 14)
        v_r = mulsr(ve_mm_s, cos_psi, 14) - mulsr(vn_mm_s, sin_psi, 14)
        i_f = mulsr(i_n, cos_psi, 14) + mulsr(i_e, sin_psi, 14)
        i_r = mulsr(i_e, cos_psi, 14) - mulsr(i_n, sin_psi, 14)
        # disturbance feedforward: the tilt that cancels the observers' acceleration bias
        # (not in the thesis's baseline: BIAS_FEEDFORWARD 0)
        theta_ff = phi_ff = 0
        if C.BIAS_FEEDFORWARD:
            b_n = (s.bn_q16 + 128) >> 8
            b_e = (s.be_q16 + 128) >> 8
            b_f = mulsr(b_n, cos_psi, 14) + mulsr(b_e, sin_psi, 14)
            b_r = mulsr(b_e, cos_psi, 14) - mulsr(b_n, sin_psi, 14)
            theta_ff = mulsr(b_f, C.ACC_TO_TILT_Q12, C.ACC_TO_TILT_Q12_SHIFT)
            phi_ff = -mulsr(b_r, C.ACC_TO_TILT_Q12, C.ACC_TO_TILT_Q12_SHIFT)
        u_q = (
            mulsr(s.qdot_q8, g.k_north_acc, C.K_NORTH_ACC_SHIFT)
            + mulsr(s.q_q12, g.k_north_rate, C.K_NORTH_RATE_SHIFT)
            + mulsr(theta12 - theta_ff, g.k_north_angle, C.K_NORTH_ANGLE_SHIFT)
            + mulsr(v_f, g.k_north_vel, C.K_NORTH_VEL_SHIFT)
            + mulsr(e_f, g.k_north_pos, C.K_NORTH_POS_SHIFT)
            + mulsr(i_f, g.k_north_int, C.K_NORTH_INT_SHIFT)
        )
        u_p = (
            mulsr(s.pdot_q8, g.k_east_acc, C.K_EAST_ACC_SHIFT)
            + mulsr(s.p_q12, g.k_east_rate, C.K_EAST_RATE_SHIFT)
            + mulsr(phi12 - phi_ff, g.k_east_angle, C.K_EAST_ANGLE_SHIFT)
            + mulsr(v_r, g.k_east_vel, C.K_EAST_VEL_SHIFT)
            + mulsr(e_r, g.k_east_pos, C.K_EAST_POS_SHIFT)
            + mulsr(i_r, g.k_east_int, C.K_EAST_INT_SHIFT)
        )
    else:
        s.int_n_q7 = s.int_e_q7 = 0
        raw_p = phi12 - phi_cmd
        raw_q = theta12 - theta_cmd
        e_phi = clamp(raw_p, -C.ANGLE_ERR_MAX_Q12, C.ANGLE_ERR_MAX_Q12)
        e_theta = clamp(raw_q, -C.ANGLE_ERR_MAX_Q12, C.ANGLE_ERR_MAX_Q12)
        if e_phi != raw_p or e_theta != raw_q:
            flags |= FLAG_ERR_SAT
        if not airborne:
            s.int_roll_q19 = s.int_pitch_q19 = 0
        else:
            if -C.INT_REGION_ANGLE_Q12 < e_phi < C.INT_REGION_ANGLE_Q12:
                s.int_roll_q19 = clamp(
                    s.int_roll_q19 + e_phi, -C.INT_MAX_ROLL_Q19, C.INT_MAX_ROLL_Q19
                )
            if -C.INT_REGION_ANGLE_Q12 < e_theta < C.INT_REGION_ANGLE_Q12:
                s.int_pitch_q19 = clamp(
                    s.int_pitch_q19 + e_theta, -C.INT_MAX_PITCH_Q19, C.INT_MAX_PITCH_Q19
                )
        u_p = (
            mulsr(s.pdot_q8, g.k_roll_acc, C.K_ROLL_ACC_SHIFT)
            + mulsr(s.p_q12, g.k_roll_rate, C.K_ROLL_RATE_SHIFT)
            + mulsr(e_phi, g.k_roll_angle, C.K_ROLL_ANGLE_SHIFT)
            + mulsr(s.int_roll_q19 >> 7, g.k_roll_int, C.K_ROLL_INT_SHIFT)
        )
        u_q = (
            mulsr(s.qdot_q8, g.k_pitch_acc, C.K_PITCH_ACC_SHIFT)
            + mulsr(s.q_q12, g.k_pitch_rate, C.K_PITCH_RATE_SHIFT)
            + mulsr(e_theta, g.k_pitch_angle, C.K_PITCH_ANGLE_SHIFT)
            + mulsr(s.int_pitch_q19 >> 7, g.k_pitch_int, C.K_PITCH_INT_SHIFT)
        )
    cmd_p = clamp(-u_p, -C.CMD_MAX_RP_Q8, C.CMD_MAX_RP_Q8)
    cmd_q = clamp(-u_q, -C.CMD_MAX_RP_Q8, C.CMD_MAX_RP_Q8)

    # altitude / collective
    if mode in (MODE_POSITION, MODE_ALT_HOLD):
        if mode == MODE_POSITION:
            s.z_ref_q7 = clamp(inp.target_d_mm, -C.POS_IN_MAX_MM, C.POS_IN_MAX_MM) << 7
        else:
            if st.mode != MODE_ALT_HOLD:
                s.z_ref_q7 = s.z_q7
            dev = throttle - C.THROTTLE_MID
            if dev > C.THROTTLE_DEADBAND:
                s.z_ref_q7 -= mulsr(
                    dev - C.THROTTLE_DEADBAND,
                    C.THROTTLE_TO_CLIMB_MM_S,
                    C.THROTTLE_TO_CLIMB_MM_S_SHIFT,
                )
            elif dev < -C.THROTTLE_DEADBAND:
                s.z_ref_q7 -= mulsr(
                    dev + C.THROTTLE_DEADBAND,
                    C.THROTTLE_TO_CLIMB_MM_S,
                    C.THROTTLE_TO_CLIMB_MM_S_SHIFT,
                )
        zspeed = C.TRANSIT_Z_DEFAULT_MM_S if inp.transit_z_mm_s == 0 else inp.transit_z_mm_s
        zspeed = min(zspeed, 0x7FFF)
        zlim = min(
            mulsr(zspeed, C.TRANSIT_Z_TO_ELIM, C.TRANSIT_Z_TO_ELIM_SHIFT),
            C.Z_ERR_MAX_MM,
        )
        raw_z = _q7_to_mm(s.z_q7) - _q7_to_mm(s.z_ref_q7)
        e_z = clamp(raw_z, -zlim, zlim)
        if e_z != raw_z:
            flags |= FLAG_ERR_SAT
        if _may_integrate(e_z, w_mm_s, C.INT_REGION_Z_MM, zspeed):
            s.int_z_q7 = clamp(s.int_z_q7 + e_z, -C.INT_MAX_Z_Q7, C.INT_MAX_Z_Q7)
        u_z = (
            mulsr(w_mm_s, g.k_alt_vel, C.K_ALT_VEL_SHIFT)
            + mulsr(e_z, g.k_alt_pos, C.K_ALT_POS_SHIFT)
            + mulsr(s.int_z_q7 >> 7, g.k_alt_int, C.K_ALT_INT_SHIFT)
        )
        az = -C.G_Q8 - u_z
        if C.BIAS_FEEDFORWARD:
            az -= (s.abias_q16 + 128) >> 8  # feedforward of the observed bias
        if C.TILT_COMPENSATION:
            tilt2 = min((phi12 * phi12 + theta12 * theta12) >> 12, C.TILT2_MAX_Q12)
            az += mulsr(az, tilt2 >> 1, 12)
    else:
        s.int_z_q7 = 0
        s.z_ref_q7 = s.z_q7
        az = -mulsr(throttle, C.THROTTLE_TO_AZ_Q8, C.THROTTLE_TO_AZ_Q8_SHIFT)
    cmd_az = clamp(az, C.AZ_MIN_Q8, 0)

    if mode == MODE_OFF:
        cmd_az = cmd_p = cmd_q = cmd_r = 0
        s.int_roll_q19 = s.int_pitch_q19 = 0

    # ------------------------------------------------------------ 5. mixer and setpoints
    setpoints = [0] * N_ROTORS
    w2_out = [0] * N_ROTORS
    if mode != MODE_OFF:
        wsq = [0] * N_ROTORS
        active = [False] * N_ROTORS
        hi = -0x7FFFFFFF
        lo = 0x7FFFFFFF
        for i in range(N_ROTORS):
            m0 = getattr(s, MIX_FIELDS[4 * i])
            m1 = getattr(s, MIX_FIELDS[4 * i + 1])
            m2 = getattr(s, MIX_FIELDS[4 * i + 2])
            m3 = getattr(s, MIX_FIELDS[4 * i + 3])
            if m0 == 0 and m1 == 0 and m2 == 0 and m3 == 0:
                continue
            active[i] = True
            v = wrap32(
                mulsr(cmd_az, m0, C.MIX_SHIFT_0)
                + mulsr(cmd_p, m1, C.MIX_SHIFT_1)
                + mulsr(cmd_q, m2, C.MIX_SHIFT_2)
                + mulsr(cmd_r, m3, C.MIX_SHIFT_3)
            )
            wsq[i] = v
            hi = max(hi, v)
            lo = min(lo, v)
        shift = 0
        if hi >= lo:
            if hi - lo > C.WSQ_MAX_Q4 - C.WSQ_IDLE_Q4:
                shift = ((C.WSQ_MAX_Q4 + C.WSQ_IDLE_Q4) >> 1) - ((hi + lo) >> 1)
                flags |= FLAG_RANGE
            elif hi > C.WSQ_MAX_Q4:
                shift = C.WSQ_MAX_Q4 - hi
            elif lo < C.WSQ_IDLE_Q4:
                shift = C.WSQ_IDLE_Q4 - lo
        # battery compensation factor V0 / V, Q14: 1 - x + x^2 with x = (V - V0) / V0
        if inp.battery_mv == 0:
            batt_q14 = 1 << 14
        else:
            vb = clamp(inp.battery_mv, C.BATT_MIN_MV, C.BATT_MAX_MV)
            x = mulsr(vb - C.BATT_NOMINAL_MV, C.BATT_DV_TO_Q15, C.BATT_DV_TO_Q15_SHIFT)
            batt_q14 = (1 << 14) - (x >> 1) + mulsr(x, x, 16)
        for i in range(N_ROTORS):
            w2 = C.WSQ_IDLE_Q4
            if active[i]:
                w2 = wsq[i] + shift
                if w2 >= C.WSQ_MAX_Q4:
                    w2 = C.WSQ_MAX_Q4
                    flags |= FLAG_TOP
                elif w2 <= C.WSQ_IDLE_Q4:
                    w2 = C.WSQ_IDLE_Q4
                    flags |= FLAG_IDLE
            w2_out[i] = w2
            omega_q2 = isqrt32(w2)
            mv = (
                mulsr(omega_q2, C.SP_KE_MV, C.SP_KE_MV_SHIFT)
                + mulsr(w2 >> C.SP_WSQ_SHIFT, C.SP_KR_MV, C.SP_KR_MV_SHIFT)
                + C.SP_I0_MV
            )
            sp_q4 = mulsr(mv, C.SP_PER_MV_Q4, C.SP_PER_MV_Q4_SHIFT)
            sp = (mulsr(sp_q4, batt_q14, 14) + 8) >> 4
            if sp >= C.SP_MAX:
                sp = C.SP_MAX
                flags |= FLAG_TOP
            elif sp < C.SP_MIN_RUNNING:
                sp = C.SP_MIN_RUNNING
            setpoints[i] = sp

    s.cmd_az_q8, s.cmd_pdot_q8, s.cmd_qdot_q8, s.cmd_rdot_q8 = cmd_az, cmd_p, cmd_q, cmd_r
    s.mode = mode

    (out.motor1, out.motor2, out.motor3, out.motor4, out.motor5, out.motor6) = setpoints
    out.phi_q12, out.theta_q12, out.psi_q12 = phi12, theta12, psi12
    out.p_q12, out.q_q12, out.r_q12 = s.p_q12, s.q_q12, s.r_q12
    out.pdot_q8, out.qdot_q8, out.rdot_q8 = s.pdot_q8, s.qdot_q8, s.rdot_q8
    out.alt_mm = sat16(-_q7_to_mm(s.z_q7))
    out.climb_mm_s = sat16(-w_mm_s)
    out.vel_n_mm_s, out.vel_e_mm_s = vn_mm_s, ve_mm_s
    out.cmd_az_q8, out.cmd_pdot_q8, out.cmd_qdot_q8, out.cmd_rdot_q8 = cmd_az, cmd_p, cmd_q, cmd_r
    out.int_roll = sat16(s.int_roll_q19 >> 7)
    out.int_pitch = sat16(s.int_pitch_q19 >> 7)
    out.int_yaw = sat16(s.int_yaw_q19 >> 7)
    out.int_z = sat16(s.int_z_q7 >> 7)
    out.mode = mode
    out.flags = flags
    (out.w2_q4_1, out.w2_q4_2, out.w2_q4_3, out.w2_q4_4, out.w2_q4_5, out.w2_q4_6) = w2_out
    return out, s

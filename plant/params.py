"""Physical parameters of the MikroKopter Hexa XL and its FlightCtrl v2.1 sensors.

Information
-----------
This is the single source of truth for every physical constant of the plant
(thesis table 5.1, sections 2.3-2.4 and 5.1-5.2). Values the thesis gives are
marked "thesis"; every other value is chosen and derived in ``docs/plant.md``.

Conventions (shared with the control-law design, see ``docs/plant.md``):

* body axes per thesis figure 2.1: x forward, y right, z down;
* earth frame NED (x north, y east, z down; altitude = -z), ground at z = 0;
* Euler angles roll phi, pitch theta, yaw psi with the z-y-x rotation of (2.5);
* rotors numbered 1..6 clockwise seen from above, rotor 1 on the +x arm,
  rotor n on the arm at azimuth 60 deg * (n - 1) measured from +x towards +y;
* spin sign d_n (2.10): +1 = right-handed about body +z (down), i.e. clockwise
  seen from above; rotor 1 spins d = +1 and the signs alternate. The reaction
  torque of rotor n on the body about +z is -d_n * Q_n, giving the signs of the
  last row of E (2.22): -, +, -, +, -, +.

``mixing_matrix(params)`` computes E of equation 2.22 from these values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ROTOR_COUNT = 6
"""Number of rotors of the hexacopter."""
STANDARD_GRAVITY_M_S2 = 9.80665
"""One g, the unit of accelerometer sensitivity (independent of the simulated gravity)."""


@dataclass(frozen=True)
class HexacopterParams:
    """Every physical parameter of the plant. Units are in the field names.

    Angles in radians unless the name says ``deg``. Positions are body-frame
    (x forward, y right, z down) relative to the centre of gravity.
    """

    # ---------------------------------------------------------------- mass, geometry
    mass_kg: float = 2.15
    """Operational mass (thesis table 5.1)."""
    inertia_xx_kg_m2: float = 0.0496
    """Roll moment of inertia about the cg (derived from a mass breakdown, docs/plant.md)."""
    inertia_yy_kg_m2: float = 0.0510
    """Pitch moment of inertia about the cg (derived, docs/plant.md)."""
    inertia_zz_kg_m2: float = 0.0916
    """Yaw moment of inertia about the cg (derived, docs/plant.md)."""
    arm_length_m: float = 0.36
    """Lever |l| from the cg to each rotor hub, in the x-y plane (thesis 5.1.2)."""
    rotor_azimuth_deg: tuple[float, ...] = (0.0, 60.0, 120.0, 180.0, 240.0, 300.0)
    """Arm azimuth of rotors 1..6, from +x towards +y (clockwise seen from above)."""
    rotor_spin: tuple[int, ...] = (1, -1, 1, -1, 1, -1)
    """Spin sign d_n of rotors 1..6: +1 right-handed about +z (clockwise from above)."""
    cg_offset_m: tuple[float, float] = (0.0, 0.0)
    """Body-frame (x, y) position of the cg relative to the hub-circle centre [m]:
    (0, 0) for the intact airframe; non-zero after an arm drop (``arm_drop_params``).
    Rotor positions are the arm positions minus this offset."""
    inertia_xy_kg_m2: float = 0.0
    """Off-diagonal entry J_xy = J_yx = -integral(x y dm) of the inertia tensor about
    the cg [kg m^2]: 0 for the intact airframe (body axes principal); non-zero after
    an arm drop on an arm off the x axis (``arm_drop_params``)."""
    reversible_rotor: int = 0
    """NOT THE HARDWARE. 0: no rotor can reverse (the MK BL-Ctrls cannot). 1..6: that
    rotor's BL-Ctrl and motor run both ways (signed setpoint -255..255; thrust about
    omega |omega|, docs/plant.md "Plant configurations for total loss")."""
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2
    """Gravitational acceleration of the simulated world."""
    air_density_kg_m3: float = 1.225
    """Air density rho (ISA sea level)."""

    # ---------------------------------------------------------------- one arm's parts (arm drop)
    arm_drop_motor_mass_kg: float = 0.095
    """Motor + propeller + mount of one arm, a point at the hub (docs/plant.md breakdown)."""
    arm_drop_arm_mass_kg: float = 0.040
    """One aluminium arm, a thin rod from arm_drop_arm_root_m to the hub (breakdown)."""
    arm_drop_arm_root_m: float = 0.05
    """Radius at which an arm leaves the centre plates [m] (breakdown)."""
    arm_drop_blctrl_mass_kg: float = 0.012
    """One BL-Ctrl with its leads, a point at arm_drop_blctrl_radius_m (chosen,
    docs/plant.md "Arm drop": on the droppable arm it rides at the arm root)."""
    arm_drop_blctrl_radius_m: float = 0.08
    """Radius of the BL-Ctrl on a droppable arm [m] (chosen, docs/plant.md)."""

    # ---------------------------------------------------------------- rotor (blade element)
    rotor_radius_m: float = 0.1651
    """Propeller radius R: 13-inch (0.33 m) propellers (thesis 5.1.1)."""
    blade_count: int = 2
    """Blades per propeller N_b."""
    blade_chord_m: float = 0.0239
    """Constant blade chord c, chosen so that six rotors give 64 N static at max speed."""
    blade_lift_slope_per_rad: float = 5.5
    """Section lift-curve slope a [1/rad] (2*pi corrected for low Reynolds number)."""
    blade_root_pitch_rad: float = 0.30
    """Linear-twist pitch extrapolated to the shaft, theta_0 [rad] (13x4.5 geometry)."""
    blade_twist_rad: float = -0.20
    """Linear twist theta_tw [rad]: pitch(r) = theta_0 + theta_tw * r / R."""
    blade_profile_drag_coeff: float = 0.025
    """Section profile drag coefficient C_d0 (dimensionless)."""
    rotor_inertia_kg_m2: float = 1.2e-4
    """Propeller plus motor bell moment of inertia about the shaft, I_pzz."""
    rotor_max_speed_rad_s: float = 800.0
    """Rotor speed at setpoint 255 and nominal battery voltage (7640 rpm)."""

    # ---------------------------------------------------------------- motor + BL-Ctrl
    motor_time_constant_s: float = 0.05
    """First-order lag tau of rotor speed towards its steady state (2.17)."""
    motor_back_emf_v_s_per_rad: float = 0.01678
    """Motor constant k_e = k_t [V s/rad] = [N m/A] (569 rpm/V), so that setpoint
    255 at the nominal 14.8 V gives rotor_max_speed_rad_s."""
    motor_resistance_ohm: float = 0.12
    """Winding plus ESC on-resistance R_m."""
    motor_no_load_current_a: float = 0.6
    """Motor current with no aerodynamic load I_0 (friction, iron losses)."""
    setpoint_max: int = 255
    """Full-scale BL-Ctrl setpoint; duty = setpoint / setpoint_max."""
    setpoint_min_running: int = 3
    """Smallest setpoint at which the BL-Ctrl commutates; below it the motor stops."""
    esc_current_limit_a: float = 35.0
    """BL-Ctrl continuous current limit per motor (thesis 5.1.1)."""
    nominal_battery_voltage_v: float = 14.8
    """Nominal 4S voltage at which rotor_max_speed_rad_s is reached."""
    motor_thermal_resistance_k_per_w: float = 3.0
    """Motor winding-to-ambient thermal resistance."""
    motor_thermal_time_constant_s: float = 120.0
    """Motor thermal time constant."""
    ambient_temperature_c: float = 20.0
    """Ambient air temperature."""

    # ---------------------------------------------------------------- battery (4S LiPo)
    battery_cells: int = 4
    """Series cell count (thesis 5.1.1: 4S, 13.2-16.8 V)."""
    battery_capacity_ah: float = 6.6
    """Capacity (thesis 5.1.1)."""
    battery_ocv_soc: tuple[float, ...] = (
        0.0, 0.05, 0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80, 0.90, 1.00,
    )  # fmt: skip
    """State-of-charge breakpoints (0..1) of the open-circuit-voltage curve."""
    battery_ocv_cell_v: tuple[float, ...] = (
        3.30, 3.50, 3.62, 3.70, 3.75, 3.79, 3.83, 3.87, 3.92, 4.00, 4.09, 4.20,
    )  # fmt: skip
    """Open-circuit voltage per cell at each breakpoint of battery_ocv_soc."""
    battery_internal_resistance_ohm: float = 0.020
    """Pack ohmic resistance (cells, connectors, wiring)."""
    battery_polarisation_resistance_ohm: float = 0.012
    """Pack polarisation (RC branch) resistance: slow sag under load."""
    battery_polarisation_time_constant_s: float = 30.0
    """Time constant of the polarisation RC branch."""
    battery_initial_soc: float = 1.0
    """State of charge at power-on (1.0 = full, 16.8 V)."""
    electronics_current_a: float = 0.28
    """FlightCtrl, BL-Ctrls, receiver and LEDs with motors off (thesis 5.1.1)."""

    # ---------------------------------------------------------------- body drag (2.15)
    body_drag_coeff_x: float = 1.0
    """C_x (dimensionless)."""
    body_drag_coeff_y: float = 1.0
    """C_y (dimensionless)."""
    body_drag_coeff_z: float = 1.2
    """C_z (dimensionless)."""
    body_drag_area_x_m2: float = 0.030
    """Reference area A_x seen from the front."""
    body_drag_area_y_m2: float = 0.030
    """Reference area A_y seen from the side."""
    body_drag_area_z_m2: float = 0.060
    """Reference area A_z seen from above (plates, battery, arms)."""

    # ---------------------------------------------------------------- ground contact
    leg_feet_m: tuple[tuple[float, float, float], ...] = (
        (0.06, 0.1039, 0.20),
        (-0.12, 0.0, 0.20),
        (0.06, -0.1039, 0.20),
    )
    """Body-frame position of the three feet (legs on arms 2, 4, 6; 0.12 m radius,
    0.20 m below the cg)."""
    ground_stiffness_n_per_m: float = 5000.0
    """Vertical stiffness of one foot."""
    ground_damping_n_s_per_m: float = 90.0
    """Vertical damping of one foot."""
    ground_friction_coeff: float = 0.8
    """Coulomb friction coefficient foot/ground."""
    ground_friction_slip_m_s: float = 0.02
    """Slip speed below which friction is viscous (regularised Coulomb)."""
    crash_touchdown_speed_m_s: float = 2.5
    """A foot reaching the ground faster than this is a hard impact (crash)."""
    crash_tilt_rad: float = 1.0
    """Tilt (angle of body z from vertical) beyond which ground contact is a flip (57 deg)."""

    # ---------------------------------------------------------------- accelerometer LIS344ALH
    accel_v_per_g: float = 0.6
    """Sensitivity (thesis 5.2.2; ratiometric Vdd/5 at 3.0 V supply)."""
    accel_neutral_v: float = 1.5
    """Zero-g output, Vdd/2 at 3.0 V supply (mid-scale of the 3 V ADC)."""
    accel_neutral_spread_v: float = 0.03
    """Standard deviation of each unit's zero-g offset (drawn from the seed)."""
    accel_noise_g_rms: float = 0.002
    """White noise per sample."""
    accel_rail_low_v: float = 0.0
    """Output clip, low."""
    accel_rail_high_v: float = 3.0
    """Output clip, high (supply)."""
    accel_vibration_z_g_at_hover: float = 0.6
    """Amplitude of rotor vibration on the z axis at hover speed, scaling with speed^2."""
    accel_vibration_xy_g_at_hover: float = 0.05
    """Amplitude of rotor vibration on x and y at hover speed."""

    # ---------------------------------------------------------------- gyros ADXRS620
    gyro_v_per_deg_s: float = 0.006
    """Sensor sensitivity at its output, 5 V supply (thesis 5.2.2)."""
    gyro_neutral_v: float = 2.5
    """Sensor zero-rate output (ratiometric, half the 5 V supply)."""
    gyro_neutral_spread_v: float = 0.012
    """Standard deviation of each unit's zero-rate offset at the sensor (2 deg/s)."""
    gyro_noise_deg_s_rms: float = 0.3
    """White noise per sample."""
    gyro_bias_walk_deg_s_per_sqrt_s: float = 0.02
    """Bias random walk (drift)."""
    gyro_rail_low_v: float = 0.25
    """Sensor output swing, low."""
    gyro_rail_high_v: float = 4.75
    """Sensor output swing, high."""
    gyro_board_divider_ratio: float = 0.6
    """Board divider from the 5 V gyro output to the 3 V ADC: neutral 1.5 V (mid-scale),
    3.6 mV per deg/s at the ADC, i.e. 0.814 deg/s per 2.93 mV step (thesis 5.2.2)."""

    # ---------------------------------------------------------------- pressure MPX4115 + op-amp
    pressure_sensor_v_per_kpa: float = 0.045
    """MPX4115 slope (thesis 5.2.2)."""
    pressure_sensor_offset_v: float = -0.48
    """MPX4115 offset: V = 0.045 * P[kPa] - 0.48 (thesis 5.2.2)."""
    pressure_kpa_per_m: float = 0.012
    """Pressure decrease per metre of altitude (thesis: P = 100 - 0.012 h)."""
    pressure_reference_kpa: float = 100.0
    """Pressure at altitude 0 m above sea level (thesis relation)."""
    site_altitude_m: float = 5.0
    """Altitude above sea level of the ground (z = 0); Odaiba in thesis 5.2.2."""
    pressure_sensor_noise_v_rms: float = 0.0003
    """Sensor output noise before amplification."""
    pressure_amp_gain: float = 30.12
    """Non-inverting gain of the op-amp from the sensor (thesis 5.2.2) = 1 + Rf/Rc + Rf/Rfine."""
    pressure_amp_coarse_gain: float = 27.0
    """Rf/Rc: output shift per volt of coarse bias (inverting)."""
    pressure_amp_rail_low_v: float = 0.0
    """Op-amp output rail, low."""
    pressure_amp_rail_high_v: float = 5.0
    """Op-amp output rail, high."""

    # ---------------------------------------------------------------- battery divider
    battery_divider_ratio: float = 1.0 / 11.0
    """ADC4 volts per battery volt (100k / 10k divider)."""

    @property
    def gyro_adc_v_per_deg_s(self) -> float:
        """Gyro sensitivity at the ADC pin (after the board divider): 3.6 mV/(deg/s),
        i.e. 0.814 (deg/s) per 2.93 mV ADC step. Use this, not gyro_v_per_deg_s, to
        convert ADC counts to rates."""
        return self.gyro_v_per_deg_s * self.gyro_board_divider_ratio

    @property
    def gyro_adc_neutral_v(self) -> float:
        """Nominal gyro zero-rate voltage at the ADC pin (1.5 V, mid-scale)."""
        return self.gyro_neutral_v * self.gyro_board_divider_ratio

    @property
    def pressure_amp_fine_gain(self) -> float:
        """Rf/Rfine: output shift per volt of fine bias; the rest of the noise gain."""
        return self.pressure_amp_gain - 1.0 - self.pressure_amp_coarse_gain

    @property
    def rotor_disc_area_m2(self) -> float:
        """Propeller disc area A = pi R^2."""
        return math.pi * self.rotor_radius_m**2

    @property
    def solidity(self) -> float:
        """Rotor solidity sigma = N_b c / (pi R)."""
        return self.blade_count * self.blade_chord_m / (math.pi * self.rotor_radius_m)

    def rotor_positions_m(self) -> list[tuple[float, float]]:
        """Body-frame hub positions (l_x, l_y) of rotors 1..6 relative to the cg, metres."""
        out = []
        cx, cy = self.cg_offset_m
        for az in self.rotor_azimuth_deg:
            a = math.radians(az)
            x = self.arm_length_m * math.cos(a)
            y = self.arm_length_m * math.sin(a)
            if cx or cy:  # (the intact airframe's values stay bit-identical)
                x, y = x - cx, y - cy
            out.append((x, y))
        return out


def opposite_rotor(rotor: int) -> int:
    """The rotor on the opposite arm (k + 3, numbered 1..6): 1<->4, 2<->5, 3<->6."""
    if not (isinstance(rotor, int) and 1 <= rotor <= ROTOR_COUNT):
        raise ValueError(f"rotor must be an integer 1..{ROTOR_COUNT}, got {rotor!r}")
    return (rotor + 2) % ROTOR_COUNT + 1


@dataclass(frozen=True)
class ArmDropChange:
    """What leaves with one arm and where the body ends up (``arm_drop_change``).

    ``mass_kg``: mass that leaves; ``cg_shift_m``: (x, y) move of the cg, body frame
    [m]; ``inertia_kg_m2``: the remaining body's (J_xx, J_yy, J_zz, J_xy) about its
    new cg.
    """

    mass_kg: float
    cg_shift_m: tuple[float, float]
    inertia_kg_m2: tuple[float, float, float, float]


def arm_drop_change(params: HexacopterParams, rotor: int) -> ArmDropChange:
    """Mass, cg and inertia after the arm of ``rotor`` (1..6) leaves (thesis 7.2.1).

    The parts that leave (motor + propeller + mount at the hub, the arm as a thin
    rod from ``arm_drop_arm_root_m`` to the hub, the BL-Ctrl at
    ``arm_drop_blctrl_radius_m``) lie along the arm in the cg plane (the plant
    takes the hubs in the cg plane, docs/plant.md), so the cg moves in x-y only and
    J_xz = J_yz stay 0. With S = sum m p p^T of the parts about the old cg and the
    new cg c = -(sum m p) / (M - m): J_new = J_old - (tr(S) 1 - S)
    - (M - m)(|c|^2 1 - c c^T). Derived with numbers in docs/plant.md.
    """
    if not (isinstance(rotor, int) and 1 <= rotor <= ROTOR_COUNT):
        raise ValueError(f"rotor must be an integer 1..{ROTOR_COUNT}, got {rotor!r}")
    p = params
    if p.cg_offset_m != (0.0, 0.0) or p.inertia_xy_kg_m2 != 0.0:
        raise ValueError("an arm drop is modelled on the intact airframe only (one arm)")
    a = math.radians(p.rotor_azimuth_deg[rotor - 1])
    ex, ey = math.cos(a), math.sin(a)
    r1, r2 = p.arm_drop_arm_root_m, p.arm_length_m
    m_mot, m_arm, m_esc = (
        p.arm_drop_motor_mass_kg,
        p.arm_drop_arm_mass_kg,
        p.arm_drop_blctrl_mass_kg,
    )
    m = m_mot + m_arm + m_esc
    if not 0.0 < m < p.mass_kg:
        raise ValueError(
            f"the arm's parts ({m:g} kg) must weigh more than 0 and less than the body"
        )
    # first and second moments along the arm (a rod's: m (r2^2 - r1^2)/(2 (r2 - r1)), m (r2^3 - r1^3)/(3 (r2 - r1)))
    first = m_mot * r2 + m_arm * 0.5 * (r1 + r2) + m_esc * p.arm_drop_blctrl_radius_m
    second = (
        m_mot * r2 * r2
        + m_arm * (r2**3 - r1**3) / (3.0 * (r2 - r1))
        + m_esc * p.arm_drop_blctrl_radius_m**2
    )
    m_rest = p.mass_kg - m
    cx, cy = -first * ex / m_rest, -first * ey / m_rest
    sxx, syy, sxy = second * ex * ex, second * ey * ey, second * ex * ey
    # parts' inertia about the old cg: (tr S) 1 - S with S_zz = 0
    jxx = p.inertia_xx_kg_m2 - syy - m_rest * cy * cy
    jyy = p.inertia_yy_kg_m2 - sxx - m_rest * cx * cx
    jzz = p.inertia_zz_kg_m2 - (sxx + syy) - m_rest * (cx * cx + cy * cy)
    jxy = sxy + m_rest * cx * cy  # J_xy = -integral(x y dm): removing parts adds +S_xy
    return ArmDropChange(m, (cx, cy), (jxx, jyy, jzz, jxy))


def arm_drop_params(params: HexacopterParams, rotor: int) -> HexacopterParams:
    """``params`` of the body left after the arm of ``rotor`` dropped (``arm_drop_change``):
    mass, cg offset, inertia and the feet (relative to the new cg) change; the rotor
    itself is removed by the plant (its loads and speed are zeroed)."""
    import dataclasses

    ch = arm_drop_change(params, rotor)
    cx, cy = ch.cg_shift_m
    jxx, jyy, jzz, jxy = ch.inertia_kg_m2
    feet = tuple((fx - cx, fy - cy, fz) for fx, fy, fz in params.leg_feet_m)
    return dataclasses.replace(
        params,
        mass_kg=params.mass_kg - ch.mass_kg,
        cg_offset_m=(cx, cy),
        inertia_xx_kg_m2=jxx,
        inertia_yy_kg_m2=jyy,
        inertia_zz_kg_m2=jzz,
        inertia_xy_kg_m2=jxy,
        leg_feet_m=feet,
    )


HEXA_XL = HexacopterParams()
"""The Hexa XL of the thesis (table 5.1) with the derived values of docs/plant.md."""


def static_rotor_coefficients(params: HexacopterParams) -> tuple[float, float]:
    """Hover (zero hub velocity) thrust and torque coefficients of one rotor.

    Blade-element theory with linear twist and uniform inflow, combined with
    momentum theory, gives constant C_T and C_Q in still air, so
    T = c_T * omega^2 and Q = c_Q * omega^2.

    Returns:
        (c_T [N/(rad/s)^2], c_Q [N m/(rad/s)^2]).
    """
    sigma = params.solidity
    a = params.blade_lift_slope_per_rad
    th0 = params.blade_root_pitch_rad
    tw = params.blade_twist_rad
    b = 0.5 * sigma * a
    c0 = th0 / 3.0 + tw / 4.0
    # C_T = b (c0 - lambda/2) and C_T = 2 lambda^2  ->  2 l^2 + (b/2) l - b c0 = 0
    lam = (-0.5 * b + math.sqrt(0.25 * b * b + 8.0 * b * c0)) / 4.0
    ct = 2.0 * lam * lam
    cq = sigma * a * (lam * (th0 / 6.0 + tw / 8.0) - 0.25 * lam * lam) + (
        sigma * params.blade_profile_drag_coeff / 8.0
    )
    rho_a = params.air_density_kg_m3 * params.rotor_disc_area_m2
    r = params.rotor_radius_m
    return ct * rho_a * r * r, cq * rho_a * r**3


def hover_rotor_speed_rad_s(params: HexacopterParams) -> float:
    """Rotor speed at which six equal rotors balance the weight in still air [rad/s]."""
    c_t, _ = static_rotor_coefficients(params)
    if c_t <= 0.0:
        raise ValueError("these rotors make no thrust (air density or blade geometry is zero)")
    return math.sqrt(params.mass_kg * params.gravity_m_s2 / (ROTOR_COUNT * c_t))


def mixing_matrix(
    params: HexacopterParams = HEXA_XL,
    formulation: str = "omega",
    omega_rad_s: float | None = None,
) -> np.ndarray:
    """Actuator mixing matrix E of equation 2.22, rows (w_dot, p_dot, q_dot, r_dot), columns rotors 1..6.

    Args:
        params: plant parameters.
        formulation: what the columns multiply:
            ``"omega"``: deviation of rotor speed [rad/s], k_T = dT/domega at
            ``omega_rad_s`` (2.22); entries in (m/s^2 or rad/s^2) per rad/s.
            ``"omega_squared"``: rotor speed squared [(rad/s)^2] (section 2.6.4,
            square propeller speed), k_T = c_T, k_Q = c_Q.
            ``"thrust"``: rotor thrust [N] (B.3), k_T = 1, k_Q = c_Q / c_T [m].
        omega_rad_s: linearisation speed for ``"omega"``; default hover speed.

    Returns:
        4x6 float array.
    """
    c_t, c_q = static_rotor_coefficients(params)
    if formulation == "omega":
        w = hover_rotor_speed_rad_s(params) if omega_rad_s is None else omega_rad_s
        k_t, k_q = 2.0 * c_t * w, 2.0 * c_q * w
    elif formulation == "omega_squared":
        k_t, k_q = c_t, c_q
    elif formulation == "thrust":
        k_t, k_q = 1.0, c_q / c_t
    else:
        raise ValueError(
            f"unknown formulation {formulation!r}; use 'omega', 'omega_squared' or 'thrust'"
        )
    e = np.zeros((4, ROTOR_COUNT))
    for i, ((lx, ly), d) in enumerate(
        zip(params.rotor_positions_m(), params.rotor_spin, strict=True)
    ):
        e[0, i] = -k_t / params.mass_kg
        e[1, i] = -k_t * ly / params.inertia_xx_kg_m2
        e[2, i] = k_t * lx / params.inertia_yy_kg_m2
        e[3, i] = -d * k_q / params.inertia_zz_kg_m2
    # exact zeros where the geometry gives cos(90 deg) round-off
    e[np.abs(e) < 1e-12 * np.max(np.abs(e))] = 0.0
    return e

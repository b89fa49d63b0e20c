"""Brushless motor driven by a BL-Ctrl: steady-state speed from setpoint and battery voltage.

Information
-----------
The BL-Ctrl switches the battery onto the motor with a duty cycle
duty = setpoint / 255 (below ``setpoint_min_running`` it does not commutate and
the motor stops; it never reverses: the reversible rotor of
``HexacopterParams.reversible_rotor``, NOT THE HARDWARE, takes a signed setpoint
-255..255 and runs the mirror image, ``steady_speed_rad_s(-s) = -steady_speed_rad_s(s)``).
A DC-motor balance at steady state,

    duty * V_batt = k_e omega + R_m I,     k_t (I - I_0) = c_Q omega^2,

gives a quadratic in omega whose positive root is the steady-state speed. The
rotor then follows the first-order lag of equation 2.17 towards it (in
``plant.hexacopter``). Motor current is I = (Q + I_p domega/dt) / k_t + I_0
(no regeneration: never below I_0 while running), and the BL-Ctrl draws
duty * I from the battery.
"""

from __future__ import annotations

import math

from plant.params import HexacopterParams, static_rotor_coefficients


class MotorModel:
    """Steady-state map and current of one motor type (all six are identical)."""

    def __init__(self, params: HexacopterParams) -> None:
        self._p = params
        _, c_q = static_rotor_coefficients(params)
        self._c_q = c_q
        self._k = params.motor_back_emf_v_s_per_rad
        self._r = params.motor_resistance_ohm
        self._i0 = params.motor_no_load_current_a
        self._a = self._r * c_q / self._k  # V per (rad/s)^2
        self._inv_max = 1.0 / params.setpoint_max

    def duty(self, setpoint: int) -> float:
        """PWM duty cycle 0..1 of the BL-Ctrl for ``setpoint`` (0 below the running threshold;
        a negative setpoint of the reversible rotor: the duty of its magnitude)."""
        if setpoint < 0:
            setpoint = -setpoint
        if setpoint < self._p.setpoint_min_running:
            return 0.0
        return setpoint * self._inv_max

    def steady_speed_rad_s(self, setpoint: int, battery_v: float) -> float:
        """Steady-state rotor speed [rad/s] for a setpoint 0..255 at ``battery_v`` volts
        (a negative setpoint, reversible rotor only: the same speed, negative)."""
        if setpoint < 0:
            return -self.steady_speed_rad_s(-setpoint, battery_v)
        d = self.duty(setpoint)
        c = self._r * self._i0 - d * battery_v
        if c >= 0.0:
            return 0.0
        b = self._k
        if self._a <= 0.0:  # no aerodynamic load (no air): back-EMF limited
            return -c / b
        return (-b + math.sqrt(b * b - 4.0 * self._a * c)) / (2.0 * self._a)

    def duty_for_speed(self, omega_rad_s: float, battery_v: float) -> float:
        """Duty cycle (unclipped) whose steady state is ``omega_rad_s`` at ``battery_v``."""
        if battery_v <= 0.0:
            raise ValueError(f"battery voltage must be positive, got {battery_v!r}")
        w = max(0.0, omega_rad_s)
        return (self._k * w + self._r * (self._c_q * w * w / self._k + self._i0)) / battery_v

    def setpoint_for_speed(self, omega_rad_s: float, battery_v: float) -> int:
        """Nearest BL-Ctrl setpoint 0..255 for a steady-state rotor speed (inverse map)."""
        if omega_rad_s <= 0.0:
            return 0
        sp = round(self.duty_for_speed(omega_rad_s, battery_v) * self._p.setpoint_max)
        return max(self._p.setpoint_min_running, min(self._p.setpoint_max, sp))

    def current_a(self, torque_nm: float, rotor_accel_rad_s2: float, running: bool) -> float:
        """Motor phase current [A] delivering ``torque_nm`` aerodynamic torque plus acceleration."""
        if not running:
            return 0.0
        i = (torque_nm + self._p.rotor_inertia_kg_m2 * rotor_accel_rad_s2) / self._k
        return min(max(i, 0.0) + self._i0, self._p.esc_current_limit_a)

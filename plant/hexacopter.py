"""The hexacopter plant the rig steps: rigid body, rotors, motors, battery, sensors, events.

Information
-----------
``Hexacopter`` integrates the equations of ``plant.dynamics`` with fixed-step
RK4 at ``rate_hz`` (default 1 kHz). Per step it:

1. applies scheduled events whose time has come (``plant.events``);
2. solves each rotor's uniform inflow (momentum + blade element, ``plant.rotor``)
   for the state at the start of the step and holds it over the step;
3. advances the rotor speeds by the exact solution of the motor lag (2.17)
   towards the steady state the BL-Ctrl setpoint and battery voltage give;
4. advances the 12 body states by RK4;
5. checks ground contact (touchdown speed, flip) and reports a crash;
6. every ``SUPPLY_UPDATE_STEPS`` steps updates motor currents, battery charge and
   sag, motor temperatures and gyro bias drift.

The analog sensors are ``plant.sensors`` (``Hexacopter.sensors``): each step
hands them the state they see until the next one, and they compute the voltage
of any ADC channel on demand for any time between the last step and the next,
extrapolating the body rates and the altitude linearly from the step's
derivative (the specific force is held). Their noise is drawn from the plant's
seeded ``numpy.random.Generator`` in blocks, so two plants with the same seed and
inputs give identical outputs.

The earth frame is NED with the ground at z = 0: ``truth.position_m[2]`` is
negative in flight and altitude is ``-position_m[2]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from plant import events as ev
from plant.battery import Battery
from plant.dynamics import (
    RK4_STEP,
    make_derivative,
    make_derivative_with_inflow,
    motor_lag_exact,
)
from plant.motor import MotorModel
from plant.params import (
    HEXA_XL,
    ROTOR_COUNT,
    HexacopterParams,
    arm_drop_params,
    hover_rotor_speed_rad_s,
)
from plant.rotor import (
    REGIME_NAMES,
    REGIME_STOPPED,
    RotorConstants,
    rotor_loads,
    solve_inflow,
)
from plant.sensors import Sensors

SUPPLY_UPDATE_STEPS = 10
"""Steps between updates of currents, battery, temperatures and gyro drift."""
REST_TOLERANCE = 1e-7
"""On the ground with every body velocity [m/s, rad/s] and acceleration [m/s^2, rad/s^2]
below this, the body is at rest and its integration is skipped."""
_GROUND_MARGIN_M = 0.05


@dataclass(frozen=True)
class Truth:
    """Ground truth of the plant at ``time_s`` (SI units).

    Attributes:
        time_s: plant time.
        position_m: earth-frame position, NED (z down; altitude = -z; ground at z = 0).
        velocity_m_s: earth-frame velocity, NED.
        velocity_body_m_s: body-frame velocity (u, v, w).
        euler_rad: roll phi, pitch theta, yaw psi (2.5).
        body_rates_rad_s: p, q, r.
        rotor_speed_rad_s: rotors 1..6.
        rotor_regime: aerodynamic regime of each rotor ("normal", "vortex_ring",
            "windmill", "stopped").
        on_ground: a foot touches the ground.
        crashed: a hard impact or flip happened (the plant then stops moving).
        crash_reason: why, or "" if not crashed.
        battery_voltage_v: battery terminal voltage.
    """

    time_s: float
    position_m: tuple[float, float, float]
    velocity_m_s: tuple[float, float, float]
    velocity_body_m_s: tuple[float, float, float]
    euler_rad: tuple[float, float, float]
    body_rates_rad_s: tuple[float, float, float]
    rotor_speed_rad_s: tuple[float, ...]
    rotor_regime: tuple[str, ...]
    on_ground: bool
    crashed: bool
    crash_reason: str
    battery_voltage_v: float

    @property
    def altitude_m(self) -> float:
        """Height of the cg above the ground [m]."""
        return -self.position_m[2]


class Hexacopter:
    """The Hexa XL in its world. See the module docstring for the step sequence.

    Args:
        params: physical parameters (``plant.params.HEXA_XL``).
        seed: seed of the noise and unit-to-unit spread (numpy Generator).
        rate_hz: integration rate, steps per second (>= 100).
        initial_position_m: NED start position; ``None`` = resting on its legs at the origin.
        initial_yaw_rad: heading at the start.
    """

    def __init__(
        self,
        params: HexacopterParams = HEXA_XL,
        seed: int = 0,
        rate_hz: float = 1000.0,
        initial_position_m: Sequence[float] | None = None,
        initial_yaw_rad: float = 0.0,
    ) -> None:
        if not isinstance(params, HexacopterParams):
            raise TypeError("params must be a plant.params.HexacopterParams")
        if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz >= 100.0):
            raise ValueError(f"rate_hz must be a finite number >= 100, got {rate_hz!r}")
        self.params = params
        """The body's parameters now (they change at an ``ArmDrop``; see ``params_initial``)."""
        self.params_initial = params
        """The parameters the plant was built with."""
        self.dropped_rotor = 0
        """The rotor (1..6) whose arm has dropped (``ArmDrop``), 0 while all six are on."""
        self._rev = params.reversible_rotor - 1
        self.rate_hz = float(rate_hz)
        self.dt_s = 1.0 / self.rate_hz
        """Integration step [s]."""
        self._steps = 0
        self._f = make_derivative(params)
        self._f1 = make_derivative_with_inflow(params)
        self._rotor_c = RotorConstants.from_params(params)
        self._motor = MotorModel(params)
        self._ss_volts = math.nan
        """Battery voltage [V] the steady-speed memo was filled at (NaN: empty)."""
        self._ss_memo: dict[int, float] = {}
        """Steady rotor speed [rad/s] by setpoint at ``_ss_volts``."""
        self.battery = Battery(params)
        self._tau = params.motor_time_constant_s
        self._inv_tau = 1.0 / self._tau
        self._ip_over_izz = params.rotor_inertia_kg_m2 / params.inertia_zz_kg_m2
        self._decay_mid = math.exp(-0.5 * self.dt_s / self._tau)
        self._decay_end = math.exp(-self.dt_s / self._tau)
        try:
            self._hover_speed = hover_rotor_speed_rad_s(params)
        except ValueError:  # no air: vibration scaled to the maximum speed instead
            self._hover_speed = params.rotor_max_speed_rad_s
        self._rng = np.random.default_rng(seed)

        # body state: at rest on the legs (static deflection) or at the given position
        feet_z = max(f[2] for f in params.leg_feet_m)
        if initial_position_m is None:
            sag = (
                params.mass_kg
                * params.gravity_m_s2
                / (len(params.leg_feet_m) * params.ground_stiffness_n_per_m)
            )
            pos: tuple[float, ...] = (0.0, 0.0, -feet_z + sag)
        else:
            pos = tuple(float(c) for c in initial_position_m)
            if len(pos) != 3 or not all(math.isfinite(c) for c in pos):
                raise ValueError("initial_position_m must be three finite numbers (NED, m)")
        self._s = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, pos[0], pos[1], pos[2], 0.0, 0.0, initial_yaw_rad]
        self._om = [0.0] * ROTOR_COUNT
        self._omd = [0.0] * ROTOR_COUNT
        self._omd_stale = True
        self._setpoints = [0] * ROTOR_COUNT
        self._om_ss = [0.0] * ROTOR_COUNT
        self._regime = [REGIME_STOPPED] * ROTOR_COUNT
        self._vi_now = [0.0] * ROTOR_COUNT
        self._vi_prev = self._vi_now
        self._vi_step = -1
        self._vi_reset = True
        # held inputs of the derivative (see plant.dynamics)
        self._h = [0.0] * 30
        for i in range(ROTOR_COUNT):
            self._h[12 + i] = 1.0
        self._reach_m = max(
            max(math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2) for f in params.leg_feet_m),
            params.arm_length_m + params.rotor_radius_m,
        )
        self._k1: list[float] | None = None
        self._arms = params.rotor_positions_m()
        self._on_ground = True
        self._feet_in_contact = [False] * len(params.leg_feet_m)
        self._crashed = False
        self._crash_reason = ""

        # events
        self._pending: list[ev.Event] = []
        self._active: list[ev.BodyAcceleration | ev.AngularAcceleration | ev.Wind] = []

        # supply: motor currents [A], temperatures [C]
        self._motor_current = [0.0] * ROTOR_COUNT
        self._motor_temp = [params.ambient_temperature_c] * ROTOR_COUNT
        self._battery_v = self.battery.terminal_voltage_v(params.electronics_current_a)

        # sensors: per-unit offsets drawn once from the seed, then the first noise block
        self.sensors = Sensors(params, self._rng, self._hover_speed)
        """The analog sensors (``plant.sensors``): ``sensors.volts(channel, t_s)``."""
        self.sensors.battery_terminal_v = self._battery_v
        self._update_steady_speeds()
        self._prepare()

    # ------------------------------------------------------------------ inputs
    @property
    def time_s(self) -> float:
        """Plant time [s] (an integer number of steps)."""
        return self._steps * self.dt_s

    def set_motor_setpoints(self, setpoints: Sequence[int]) -> None:
        """Six BL-Ctrl setpoints 0..255 for motors 1..6, held until changed.

        The reversible rotor (``params.reversible_rotor``, NOT THE HARDWARE) also takes
        -255..-1: reverse at that magnitude. A dropped arm's setpoint is ignored.
        """
        if len(setpoints) != ROTOR_COUNT:
            raise ValueError(f"need {ROTOR_COUNT} setpoints (motors 1..6), got {len(setpoints)}")
        top = self.params.setpoint_max
        new = []
        for i, sp in enumerate(setpoints):
            if (
                isinstance(sp, bool)
                or not isinstance(sp, (int, np.integer))
                or not ((-top if i == self._rev else 0) <= sp <= top)
            ):
                if isinstance(sp, (int, np.integer)) and not isinstance(sp, bool) and sp < 0:
                    raise ValueError(
                        f"setpoint {int(sp)} of motor {i + 1}: only the reversible rotor"
                        f" (params.reversible_rotor = {self._rev + 1}) takes a negative setpoint"
                    )
                raise ValueError(f"setpoints must be integers 0..{top}, got {list(setpoints)!r}")
            new.append(int(sp))
        if new != self._setpoints:
            self._setpoints = new
            self._update_steady_speeds()
            self._retarget_motors()

    def _retarget_motors(self) -> None:
        """New motor targets: only the rotor accelerations change, and they enter the
        derivative only through the propellers' reaction torque -I_p sum d_n domega_n/dt
        (2.14) on r_dot, so k1 and the sensor cache are patched instead of recomputed."""
        inv_tau = self._inv_tau
        old = self._omd
        new = [(ss - o) * inv_tau for o, ss in zip(self._om, self._om_ss, strict=False)]
        self._omd = new
        self._omd_stale = False
        k1 = self._k1
        if k1 is None or self._crashed:
            return
        delta = 0.0
        for d, a, b in zip(self.params.rotor_spin, old, new, strict=False):
            delta += d * (b - a)
        k1[5] -= self._ip_over_izz * delta
        self.sensors.rdot_rad_s2 = k1[5]

    def set_pressure_bias(self, coarse_v: float, fine_v: float) -> None:
        """The two RC-filtered PWM bias voltages (0..5 V) of the pressure op-amp."""
        for name, val in (("coarse_v", coarse_v), ("fine_v", fine_v)):
            if not (isinstance(val, (int, float)) and math.isfinite(val)):
                raise ValueError(f"{name} must be a finite voltage, got {val!r}")
        self.sensors.bias_coarse_v = float(coarse_v)
        self.sensors.bias_fine_v = float(fine_v)

    def schedule(self, event: ev.Event) -> None:
        """Queue a fault or disturbance (``plant.events``); it applies from its ``t_s``."""
        if not isinstance(
            event,
            (
                ev.RotorEffectiveness,
                ev.ArmDrop,
                ev.BodyAcceleration,
                ev.AngularAcceleration,
                ev.Wind,
            ),
        ):
            raise TypeError(f"not a plant event: {event!r}")
        if isinstance(event, ev.ArmDrop) and (
            self.dropped_rotor or any(isinstance(e, ev.ArmDrop) for e in self._pending)
        ):
            raise ValueError("one arm drop per flight: an arm drop is already scheduled or done")
        self._pending.append(event)
        self._pending.sort(key=lambda e: e.t_s)
        if event.t_s <= self.time_s:
            self._apply_events()

    # ------------------------------------------------------------------ outputs
    @property
    def rotor_effectiveness(self) -> tuple[float, ...]:
        """True effectiveness factor of rotors 1..6 now (1 nominal, 0 lost or dropped)."""
        return tuple(self._h[12:18])

    @property
    def battery_voltage_v(self) -> float:
        """Battery terminal voltage [V]."""
        return self._battery_v

    def motor_current_a(self, i: int) -> float:
        """Phase current of motor ``i`` (0-based: 0..5 = motors 1..6) [A]."""
        return self._motor_current[self._index(i)]

    def motor_temperature_c(self, i: int) -> float:
        """Winding temperature of motor ``i`` (0-based) [deg C]."""
        return self._motor_temp[self._index(i)]

    def rotor_speed_rad_s(self, i: int) -> float:
        """Speed of rotor ``i`` (0-based) [rad/s]."""
        return self._om[self._index(i)]

    @property
    def truth(self) -> Truth:
        """The true state now (see ``Truth``)."""
        s = self._s
        u, v, w = s[0], s[1], s[2]
        phi, th, psi = s[9], s[10], s[11]
        sph, cph, sth, cth, sps, cps = (
            math.sin(phi),
            math.cos(phi),
            math.sin(th),
            math.cos(th),
            math.sin(psi),
            math.cos(psi),
        )
        vn = cth * cps * u + (sph * sth * cps - cph * sps) * v + (cph * sth * cps + sph * sps) * w
        ve = cth * sps * u + (sph * sth * sps + cph * cps) * v + (cph * sth * sps - sph * cps) * w
        vd = -sth * u + sph * cth * v + cph * cth * w
        return Truth(
            time_s=self.time_s,
            position_m=(s[6], s[7], s[8]),
            velocity_m_s=(vn, ve, vd),
            velocity_body_m_s=(u, v, w),
            euler_rad=(phi, th, psi),
            body_rates_rad_s=(s[3], s[4], s[5]),
            rotor_speed_rad_s=tuple(self._om),
            rotor_regime=tuple(REGIME_NAMES[r] for r in self._regime),
            on_ground=self._on_ground,
            crashed=self._crashed,
            crash_reason=self._crash_reason,
            battery_voltage_v=self._battery_v,
        )

    def state_vector(self) -> list[float]:
        """Copy of the 12 body states plus six rotor speeds (order of ``plant.dynamics``)."""
        return list(self._s) + list(self._om)

    def set_state(self, body_state: Sequence[float], rotor_speed_rad_s: Sequence[float]) -> None:
        """Overwrite the 12 body states and the rotor speeds (tests, scenario set-up)."""
        if len(body_state) != 12 or len(rotor_speed_rad_s) != ROTOR_COUNT:
            raise ValueError("need 12 body states and 6 rotor speeds")
        if not all(math.isfinite(float(x)) for x in (*body_state, *rotor_speed_rad_s)):
            raise ValueError("states must be finite numbers")
        self._s = [float(x) for x in body_state]
        self._om = [max(0.0, float(x)) for x in rotor_speed_rad_s]
        self._omd_stale = True
        self._vi_reset = True
        feet = self._feet_earth()
        self._feet_in_contact = [zf > 0.0 for zf, _ in feet]
        self._on_ground = any(self._feet_in_contact)
        self._prepare()

    # ------------------------------------------------------------------ stepping
    def advance_to(self, t_s: float) -> None:
        """Step until ``time_s >= t_s``."""
        if not (isinstance(t_s, (int, float)) and math.isfinite(t_s)):
            raise ValueError(f"advance_to needs a finite time in seconds, got {t_s!r}")
        target = math.ceil(t_s * self.rate_hz - 1e-9)
        while self._steps < target:
            self.step()

    def step(self) -> None:
        """Advance the plant by one step of ``dt_s``."""
        if self._pending and self._pending[0].t_s <= self.time_s + 1e-12:
            self._apply_events()
        if self._active:
            self._expire_events()
        dt = self.dt_s
        om0 = self._om
        if self._crashed:
            self._om, self._omd = motor_lag_exact(om0, [0.0] * ROTOR_COUNT, dt, self._tau)
            self._finish_step()
            return
        h = self._h
        s = self._s
        k1 = self._k1
        if k1 is None:
            self._prepare()
            k1 = self._k1
            assert k1 is not None  # _prepare sets it
        om_ss = self._om_ss
        # exact motor lag (2.17) at the middle and the end of the step
        a_mid, a_end, inv_tau = self._decay_mid, self._decay_end, self._inv_tau
        # (index loops, not zip comprehensions: native float arithmetic when compiled)
        n = len(om_ss)
        om_mid = [0.0] * n
        om_end = [0.0] * n
        omd_mid = [0.0] * n
        omd_end = [0.0] * n
        for i in range(n):
            ss = om_ss[i]
            o = om0[i]
            m = ss + (o - ss) * a_mid
            e = ss + (o - ss) * a_end
            om_mid[i] = m
            om_end[i] = e
            omd_mid[i] = (ss - m) * inv_tau
            omd_end[i] = (ss - e) * inv_tau
        if self._on_ground and self._at_rest(s, k1):
            pass  # resting on the legs: the body state is an equilibrium, skip the integration
        else:
            self._s = RK4_STEP(self._f, s, k1, om_mid, omd_mid, om_end, omd_end, h, dt)
        self._om, self._omd = om_end, omd_end
        if h[27] != 0.0 or self._s[8] > -self._reach_m - _GROUND_MARGIN_M:
            self._check_ground()
        self._finish_step()

    # ------------------------------------------------------------------ internals
    @staticmethod
    def _at_rest(s: list[float], d: list[float]) -> bool:
        """Velocities and accelerations all below REST_TOLERANCE (SI units)."""
        tol = REST_TOLERANCE
        return all(-tol < s[k] < tol and -tol < d[k] < tol for k in range(6))

    def _finish_step(self) -> None:
        self._steps += 1
        om = self._om
        ss = self.sensors
        ss.vib_phase_rad = (
            ss.vib_phase_rad + (om[0] + om[1] + om[2] + om[3] + om[4] + om[5]) / 6.0 * self.dt_s
        ) % (2.0 * math.pi)
        if self._steps % SUPPLY_UPDATE_STEPS == 0:
            self._update_supply()
        self._prepare()

    def _index(self, i: int) -> int:
        if not (isinstance(i, int) and 0 <= i < ROTOR_COUNT):
            raise ValueError(f"motor index must be 0..{ROTOR_COUNT - 1}, got {i!r}")
        return i

    def _solve_inflow(self, s: list[float], om: list[float]) -> None:
        """Uniform inflow of each rotor for the state at the start of the step.

        (The plant runs the same computation fused into its first-stage derivative,
        ``plant.dynamics.make_derivative_with_inflow``; this plain version is the
        reference the tests compare it with.)

        The value held over the step is extrapolated to the middle of the step
        from the solutions at this and the previous step (v + (v - v_prev) / 2),
        which keeps the integration second-order accurate in the inflow.
        """
        h = self._h
        c = self._rotor_c
        if self._vi_step != self._steps:
            self._vi_prev = self._vi_now
            self._vi_now = list(self._vi_now)
            self._vi_step = self._steps
        prev, now = self._vi_prev, self._vi_now
        regime = self._regime
        p, q, r = s[3], s[4], s[5]
        ua, va, wa = self._air_velocity_body(s)
        reset = self._vi_reset
        for i, (lx, ly) in enumerate(self._arms):
            un = ua - r * ly
            vn = va + r * lx
            wn = wa + p * ly - q * lx
            v, reg = solve_inflow(c, om[i], un * un + vn * vn, wn, now[i], 1e-4)
            now[i] = v
            if reg == regime[i] and reg != REGIME_STOPPED and not reset:
                h[6 + i] = v + 0.5 * (v - prev[i])
            else:
                h[6 + i] = v
            regime[i] = reg
        if self._vi_reset:
            self._vi_prev = list(now)
            self._vi_reset = False

    @property
    def _geom(self) -> list[tuple[tuple[float, float], int]]:
        g = getattr(self, "_geom_cache", None)
        if g is None:
            g = list(zip(self.params.rotor_positions_m(), self.params.rotor_spin, strict=True))
            self._geom_cache = g
        return g

    def _air_velocity_body(self, s: list[float]) -> tuple[float, float, float]:
        h = self._h
        wn, we, wd = h[18], h[19], h[20]
        if wn == 0.0 and we == 0.0 and wd == 0.0:
            return s[0], s[1], s[2]
        phi, th, psi = s[9], s[10], s[11]
        sph, cph, sth, cth, sps, cps = (
            math.sin(phi),
            math.cos(phi),
            math.sin(th),
            math.cos(th),
            math.sin(psi),
            math.cos(psi),
        )
        ub = cth * cps * wn + cth * sps * we - sth * wd
        vb = (
            (sph * sth * cps - cph * sps) * wn + (sph * sth * sps + cph * cps) * we + sph * cth * wd
        )
        wb = (
            (cph * sth * cps + sph * sps) * wn + (cph * sth * sps - sph * cps) * we + cph * cth * wd
        )
        return s[0] - ub, s[1] - vb, s[2] - wb

    def _update_steady_speeds(self) -> None:
        self._omd_stale = True
        v = self._battery_v
        m = self._motor
        if self._crashed:
            self._om_ss = [0.0] * ROTOR_COUNT
        else:
            # steady_speed_rad_s is a pure function of (setpoint, battery voltage): memoised
            # for the present voltage (a TWI round moves one setpoint at a time, six times)
            if v != self._ss_volts:
                self._ss_memo = {}
                self._ss_volts = v
            memo = self._ss_memo
            out = []
            for sp in self._setpoints:
                w = memo.get(sp)
                if w is None:
                    w = m.steady_speed_rad_s(sp, v)
                    memo[sp] = w
                out.append(w)
            if self.dropped_rotor:
                out[self.dropped_rotor - 1] = 0.0
            self._om_ss = out
        self._h[0:6] = self._om_ss

    def _update_supply(self) -> None:
        p = self.params
        dt = SUPPLY_UPDATE_STEPS * self.dt_s
        c = self._rotor_c
        s = self._s
        ua, va, wa = self._air_velocity_body(s)
        pr, qr, rr = s[3], s[4], s[5]
        total = p.electronics_current_a
        decay = math.exp(-dt / p.motor_thermal_time_constant_s)
        for i, ((lx, ly), d) in enumerate(self._geom):
            sp = self._setpoints[i]
            running = self._om_ss[i] != 0.0 or abs(self._om[i]) > 1.0
            un, vn, wn = ua - rr * ly, va + rr * lx, wa + pr * ly - qr * lx
            if self._om[i] < 0.0:  # the reversible rotor in reverse: its mirror image
                loads = rotor_loads(c, -self._om[i], un, vn, -wn, self._h[6 + i], -d)
                torque = d * loads[5] * self._h[12 + i]
            else:
                loads = rotor_loads(c, self._om[i], un, vn, wn, self._h[6 + i], d)
                torque = -d * loads[5] * self._h[12 + i]
            om_dot = -self._omd[i] if self._om[i] < 0.0 else self._omd[i]
            cur = self._motor.current_a(torque, om_dot, running and sp != 0)
            self._motor_current[i] = cur
            total += self._motor.duty(sp) * cur
            t_target = p.ambient_temperature_c + p.motor_thermal_resistance_k_per_w * (
                cur * cur * p.motor_resistance_ohm
            )
            self._motor_temp[i] = t_target + (self._motor_temp[i] - t_target) * decay
        self.battery.advance(total, dt)
        self._battery_v = self.battery.terminal_voltage_v(total)
        self.sensors.battery_terminal_v = self._battery_v
        self._update_steady_speeds()
        self.sensors.drift_gyro_bias(dt)

    def _apply_events(self) -> None:
        now = self.time_s + 1e-12
        while self._pending and self._pending[0].t_s <= now:
            e = self._pending.pop(0)
            if isinstance(e, ev.RotorEffectiveness):
                if e.rotor != self.dropped_rotor:
                    self._h[12 + e.rotor - 1] = float(e.factor)
            elif isinstance(e, ev.ArmDrop):
                self._drop_arm(e.rotor)
            else:
                self._active.append(e)
        self._recompute_disturbances()

    def _drop_arm(self, rotor: int) -> None:
        """The arm of ``rotor`` leaves (``ev.ArmDrop``): new body parameters and derivative,
        the rotor's loads, speed and target zeroed for good, the state moved to the new cg."""
        if self.dropped_rotor:
            raise ValueError(
                f"arm {self.dropped_rotor} has already dropped: one arm drop per flight"
            )
        old = self.params
        new = arm_drop_params(old, rotor)
        i = rotor - 1
        # the remaining body keeps its motion: the new cg is at c (body frame) from the old
        cx, cy = new.cg_offset_m
        s = self._s
        pr, qr, rr = s[3], s[4], s[5]
        phi, th, psi = s[9], s[10], s[11]
        sph, cph, sth, cth = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
        sps, cps = math.sin(psi), math.cos(psi)
        s[6] += cth * cps * cx + (sph * sth * cps - cph * sps) * cy
        s[7] += cth * sps * cx + (sph * sth * sps + cph * cps) * cy
        s[8] += -sth * cx + sph * cth * cy
        s[0] += -rr * cy  # omega x c, c = (cx, cy, 0)
        s[1] += rr * cx
        s[2] += pr * cy - qr * cx
        self.params = new
        self.dropped_rotor = rotor
        self._f = make_derivative(new)
        self._f1 = make_derivative_with_inflow(new)
        self._arms = new.rotor_positions_m()
        self._geom_cache = list(zip(self._arms, new.rotor_spin, strict=True))
        self._ip_over_izz = new.rotor_inertia_kg_m2 / new.inertia_zz_kg_m2
        self._reach_m = max(
            max(math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2) for f in new.leg_feet_m),
            max(math.hypot(x, y) for x, y in self._arms) + new.rotor_radius_m,
        )
        self._h[12 + i] = 0.0
        self._om = list(self._om)
        self._om[i] = 0.0
        self._vi_now = list(self._vi_now)
        self._vi_now[i] = 0.0
        self._motor_current[i] = 0.0
        self._update_steady_speeds()
        self._k1 = None

    def _expire_events(self) -> None:
        now = self.time_s + 1e-12
        keep = [e for e in self._active if e.t_s + e.duration_s > now]
        if len(keep) != len(self._active):
            self._active = keep
            self._recompute_disturbances()

    def _recompute_disturbances(self) -> None:
        p = self.params
        h = self._h
        for k in range(18, 27):
            h[k] = 0.0
        for e in self._active:
            if isinstance(e, ev.Wind):
                for k in range(3):
                    h[18 + k] += e.velocity_ned_m_s[k]
            elif isinstance(e, ev.BodyAcceleration):
                for k in range(3):
                    h[21 + k] += p.mass_kg * e.vector_m_s2[k]
            else:
                inertia = (p.inertia_xx_kg_m2, p.inertia_yy_kg_m2, p.inertia_zz_kg_m2)
                for k in range(3):
                    h[24 + k] += inertia[k] * e.vector_rad_s2[k]
        self._k1 = None  # the step re-prepares with the new inputs

    def _feet_earth(self) -> list[tuple[float, float]]:
        """(earth z, earth vertical velocity) of each foot."""
        s = self._s
        u, v, w, pr, qr, rr, z = s[0], s[1], s[2], s[3], s[4], s[5], s[8]
        phi, th = s[9], s[10]
        sph, cph, sth, cth = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
        r02, r12, r22 = -sth, sph * cth, cph * cth
        out = []
        for fx, fy, fz in self.params.leg_feet_m:
            zf = z + r02 * fx + r12 * fy + r22 * fz
            vbx = u + qr * fz - rr * fy
            vby = v + rr * fx - pr * fz
            vbz = w + pr * fy - qr * fx
            out.append((zf, r02 * vbx + r12 * vby + r22 * vbz))
        return out

    def _check_ground(self) -> None:
        p = self.params
        s = self._s
        feet = self._feet_earth()
        down = False
        for k, (zf, vz) in enumerate(feet):
            contact = zf > 0.0
            if contact and not self._feet_in_contact[k] and vz > p.crash_touchdown_speed_m_s:
                self._crash(f"hard impact: foot {k + 1} hit the ground at {vz:.1f} m/s")
            self._feet_in_contact[k] = contact
            down = down or contact
        self._on_ground = down
        if self._crashed:
            return
        phi, th = s[9], s[10]
        tilt = math.acos(max(-1.0, min(1.0, math.cos(phi) * math.cos(th))))
        # lowest rotor tip: hub earth z plus the disc tilted
        sph, sth, cth = math.sin(phi), math.sin(th), math.cos(th)
        r02, r12 = -sth, sph * cth
        lowest = max(s[8] + r02 * lx + r12 * ly for (lx, ly), _ in self._geom)
        lowest += p.rotor_radius_m * math.sin(tilt)
        if lowest > 0.0:
            self._crash(f"flip: a propeller struck the ground (tilt {math.degrees(tilt):.0f} deg)")
        elif down and tilt > p.crash_tilt_rad:
            self._crash(f"flip: tilted {math.degrees(tilt):.0f} deg on the ground")

    def _crash(self, reason: str) -> None:
        self._crashed = True
        self._crash_reason = reason
        s = self._s
        for k in range(6):
            s[k] = 0.0
        self._om_ss = [0.0] * ROTOR_COUNT
        self._omd_stale = True

    def _prepare(self) -> None:
        """Held inputs, first RK4 stage and sensor state for the step starting now.

        Solves the inflow for the present state, sets the ground-contact flag,
        evaluates the derivative (kept as k1 of the next step) and hands the
        sensors what they see until the next step (``Sensors.hold``).
        """
        s = self._s
        om = self._om
        if self._omd_stale:  # motor targets moved (battery voltage, set_state, crash)
            inv_tau = self._inv_tau
            self._omd = [(ss - o) * inv_tau for o, ss in zip(om, self._om_ss, strict=False)]
            self._omd_stale = False
        if self._crashed:
            d = [0.0] * 12
            self._k1 = None
        else:
            h = self._h
            h[27] = 1.0 if s[8] > -self._reach_m - _GROUND_MARGIN_M else 0.0
            if self._vi_step != self._steps:
                self._vi_prev = self._vi_now
                self._vi_now = list(self._vi_now)
                self._vi_step = self._steps
            # derivative and inflow in one pass (same as _solve_inflow, then self._f)
            d = self._f1(
                s, om, self._omd, h, self._vi_now, self._vi_prev, self._regime, self._vi_reset
            )
            if self._vi_reset:
                self._vi_prev = list(self._vi_now)
                self._vi_reset = False
            self._k1 = d  # the first RK4 stage of the next step
        om_mean = (om[0] + om[1] + om[2] + om[3] + om[4] + om[5]) * (1.0 / 6.0)
        self.sensors.hold(self._steps * self.dt_s, s, d, om_mean)

    def sensor_volts(
        self, t_s: float
    ) -> tuple[float, float, float, float, float, float, float, float]:
        """All eight analog outputs [V] at ``t_s``, by ADC channel (``plant.sensors``).

        ``self.sensors.all_volts(t_s)``: one noise sample for the eight channels.
        """
        return self.sensors.all_volts(t_s)

    def sensor_volts_channel(self, channel: int, t_s: float) -> float:
        """One analog output [V] at ``t_s``: ADC channel 0..7 (``plant.sensors``).

        ``self.sensors.volts(channel, t_s)``: equals ``sensor_volts(t_s)[channel]`` at
        the same point of the noise stream and advances the stream alike.
        """
        return self.sensors.volts(channel, t_s)

    @property
    def _noise(self) -> list[float]:
        """The sensors' present noise block (tests compare two plants' streams)."""
        return self.sensors.noise

    @property
    def _ni(self) -> int:
        """Read position in ``_noise`` (tests compare two plants' streams)."""
        return self.sensors.noise_index

"""Modes unit: motors inhibited / starting / running / stopping, calibration, in-air, failsafe, battery.

Information (thesis 5.3.1, main 4): the pilot commands mode changes with the
sticks, MikroKopter style, each held for ``STICK_HOLD_MS`` with the throttle
at one end of its travel (sticks in stick units -1000..1000, throttle 0..1000):

=================  =======================================  ==================
command            sticks                                   allowed in
=================  =======================================  ==================
start motors       throttle < 50, yaw < -900 (full left)    INHIBITED, R/C ok
stop motors        throttle < 50, yaw > +900 (full right)   RUNNING, on ground
calibrate sensors  throttle > 950, yaw < -900               INHIBITED
=================  =======================================  ==================

STARTING lasts ``STARTING_MS`` (the BL-Ctrls spin up at the idle setpoint)
before RUNNING; STOPPING lasts ``STOPPING_MS`` before INHIBITED; CALIBRATING
lasts until the neutral values are measured again (main program).

In-air heuristic: RUNNING with throttle above ``IN_AIR_THROTTLE`` for
``IN_AIR_MS`` means airborne; throttle below ``ON_GROUND_THROTTLE`` for
``ON_GROUND_MS`` (or leaving RUNNING) means on the ground again.

R/C-loss failsafe: no frame from the selected receiver for the settings'
``failsafe_timeout_ms``. On the ground the motors stop at once; in the air
the throttle is replaced by the settings' ``failsafe_throttle`` (a slow
descent) for at most ``FAILSAFE_DESCENT_MS``, then the motors stop. When the
signal returns the pilot has control again.

Vision-commanded flight (:meth:`Modes.vision_step`, docs/vision.md): a fresh 'b'
with a valid position and the take-off bit makes a RUNNING vehicle on the ground
airborne at once (``vision_air``), without the throttle stick; while ``vision_air``
the throttle cannot declare it landed. Touchdown under a 'b' land request is a
*stalled descent*: the target at least ``TOUCHDOWN_DEPTH_MM`` below the position (the
lander puts the target ``LAND_BELOW_MM`` under the ground, so the vehicle is within
0.15 m of it) and the vertical speed within +-``TOUCHDOWN_SPEED_MM_S``, both for
``TOUCHDOWN_MS``; then the
vehicle is on the ground (``vision_landed``: the law gets throttle 0, motors at idle,
its integrators held at 0) until the next take-off bit, the motors stopping, or the
pilot taking over (throttle below ``ON_GROUND_THROTTLE``, then above
``IN_AIR_THROTTLE``). Without a valid estimate in vision flight
(``vision_fallback``) the main loop flies the attitude controller with altitude hold
on the barometer; after ``FALLBACK_LAND_MS`` without vision it descends
(``FALLBACK_SINK_THROTTLE``) and detects the touchdown when the law's altitude estimate
falls less than ``FALLBACK_STALL_MM`` in ``FALLBACK_TOUCHDOWN_MS``.

Low battery: battery voltage below ``cells * low_battery_mv_per_cell`` for
``LOW_BATTERY_MS`` sets the warning (buzzer, red LED, debug and status flags);
it clears only above the threshold plus ``LOW_BATTERY_HYST_MV_PER_CELL``.

Battery limit (thesis 5.2.2 "warnings and/or limits"; docs/firmware.md "Battery
limit"): in the air, below ``cells * BATTERY_LIMIT_MV_PER_CELL`` for ``LOW_BATTERY_MS``
sets ``battery_limit``, latched until the motors stop (the voltage recovers as the
current falls, which must not lift it). While it is set the vehicle is brought down at
0.25 m/s: under position control the height target handed to the law moves down
(``LIMIT_SINK_MM_PER_MS_SHIFT``), otherwise the law flies altitude hold with at most
``FALLBACK_SINK_THROTTLE`` (the pilot keeps attitude, yaw and a faster descent); no
take-off is accepted; the touchdown (a stalled descent of the law's altitude estimate,
as for the vision fallback) idles the motors (``limit_landed``). A start command is
refused while the pack is below the limit.
"""

from __future__ import annotations

from typing import Any

from firmware import costs

MODE_INHIBITED = 0
MODE_STARTING = 1
MODE_RUNNING = 2
MODE_STOPPING = 3
MODE_CALIBRATING = 4
MODE_NAMES = ("inhibited", "starting", "running", "stopping", "calibrating")

STICK_HOLD_MS = 1000
THROTTLE_LOW = 50
THROTTLE_HIGH = 950
YAW_FULL = 900
STARTING_MS = 500
STOPPING_MS = 250
IN_AIR_THROTTLE = 300
IN_AIR_MS = 500
ON_GROUND_THROTTLE = 100
ON_GROUND_MS = 2000
FAILSAFE_DESCENT_MS = 20000
LOW_BATTERY_MS = 1000
LOW_BATTERY_HYST_MV_PER_CELL = 100
BATTERY_LIMIT_MV_PER_CELL = 3300
"""Battery limit, mV per cell of the loaded terminal voltage [P] (docs/firmware.md
"Battery limit"): at the 14.2 A hover current the plant's pack (``plant/params.py``:
20 mOhm ohmic, 12 mOhm settled polarisation) sags 0.45 V, 114 mV per cell, so 3300 mV
under hover load is an open-circuit 3.41 V per cell, 2.9 % charge left (0.19 Ah, some
47 s of hover): enough to come down from 10 m at 0.25 m/s, and 300 mV above the
3.0 V per cell below which the LiPo is damaged (5.2.2). It is a property of the cell
chemistry, not a tuning choice, so it is a firmware constant, not a setting; the
warning (``low_battery_mv_per_cell``, 3400 by default) comes first."""
LIMIT_SINK_MM_PER_MS_SHIFT = 2
"""Vision flight under the battery limit: the height target moves down 1 mm per
2**2 ms, 250 mm/s, the sink of ``FALLBACK_SINK_THROTTLE`` in altitude hold."""
B_TAKEOFF = 0x10
B_LAND = 0x20
"""'b' flag bits: take off, land (``protocol.messages.VisionEstimate``)."""
LAND_BELOW_MM = 300
"""Protocol convention of a 'b' land request: the target is this far under the ground,
mm (``vision.mission.LAND_BELOW_M``): the altitude loop still descends at about
k_z / k_zdot x 0.3 m = 0.42 m/s when the feet touch (measured 0.42 m/s, under the
plant's 2.5 m/s hard-impact limit), and the error never vanishes on the ground."""
TOUCHDOWN_DEPTH_MM = 150
"""Touchdown: the land target at least this far below the estimated position, mm [P]:
within 0.15 m of the ground (``LAND_BELOW_MM`` - 150 mm). The estimated ground differs
from site to site by several cm (the map's drift away from its origin, the EKF), and
0.08 m was measured to be too tight on the circuit (a touchdown found 2 s late); a
descent passes the last 0.15 m at 0.42 m/s, so the speed rule still holds it off."""
TOUCHDOWN_SPEED_MM_S = 250
"""Touchdown: vertical speed (the 'b' velocity, down) within +-250 mm/s [P]: the
descent arrives at 0.42 m/s; the EKF's velocity on the ground scatters by up to about
0.2 m/s (measured on the mission of tests/test_fly_mission.py). The law's own climb
estimate is no use here: its observer takes the ground's reaction for an acceleration
bias and reports a descent of about 0.2 m/s for seconds after the touchdown
(measured), and its bias feed-forward holds the collective near hover, so neither the
climb estimate nor a low collective marks the touchdown quickly."""
TOUCHDOWN_MS = 300
"""Touchdown: the stalled descent held this long, ms [P] (longer than the EKF's speed
noise stays inside the window while descending at 0.42 m/s)."""
FALLBACK_LAND_MS = 5000
"""Vision flight without vision for this long, ms: descend (documented rule) [P]."""
FALLBACK_SINK_THROTTLE = 300
"""The throttle the law's altitude hold gets while descending without vision: 200
below mid, 100 beyond the dead band, a sink of 0.25 m/s [P]."""
FALLBACK_TOUCHDOWN_MS = 1500
FALLBACK_STALL_MM = 100
"""Touchdown without vision: the law's altitude estimate (barometer) fell less than
100 mm in a window of 1.5 s while the hold sinks at 0.25 m/s (375 mm per window) [P]."""

CMD_NONE = 0
CMD_START = 1
CMD_STOP = 2
CMD_CALIBRATE = 3


class Modes:
    """The mode state machine (main-loop step 4)."""

    def __init__(self, timing: Any) -> None:
        self.timing = timing
        self.mode: int = MODE_INHIBITED
        self.in_air: bool = False
        self.failsafe: bool = False
        self.rc_lost: bool = True
        self.low_battery: bool = False
        self.calibration_requested: bool = False
        self.throttle: int = 0
        """Throttle the law gets, 0..1000 (the pilot's, or the failsafe's)."""
        self._cmd: int = CMD_NONE
        self._cmd_since: int = 0
        self._mode_since: int = 0
        self._air_since: int = 0
        self._ground_since: int = 0
        self._failsafe_since: int = 0
        self._batt_since: int = 0
        self._batt_low_pending: bool = False
        self.battery_limit: bool = False
        """In the air below the battery limit for ``LOW_BATTERY_MS``: descending to land
        (latched until the motors stop)."""
        self.limit_landed: bool = False
        """Touched down under the battery limit: the law gets throttle 0 (motors idle)."""
        self.limit_start_refused: int = 0
        """Start commands refused below the battery limit since boot, uint16_t."""
        self._blim_since: int = 0
        self._blim_pending: bool = False
        self._blim_d_mm: int = 0
        self._blim_target_since: int = 0
        self._blim_tracking: bool = False
        self._blim_d_valid: bool = False
        self._blim_win_since: int = 0
        self._blim_win_alt: int = 0
        self._blim_windows: int = 0
        self.transitions: int = 0
        """Mode changes since boot, uint16_t (debug)."""
        self.vision_air: bool = False
        """In the air by a 'b' take-off (not by the throttle heuristic)."""
        self.vision_landed: bool = False
        """Touched down after a 'b' land request: the law gets throttle 0 (idle)."""
        self.vision_fallback: bool = False
        """Vision flight without a valid estimate: attitude controller, altitude hold."""
        self.fallback_sinking: bool = False
        """Vision lost for ``FALLBACK_LAND_MS`` in vision flight: descending to land."""
        self.touchdowns: int = 0
        """Touchdowns detected in vision flight, uint16_t."""
        self._td_since: int = 0
        self._lost_since: int = 0
        self._pilot_low: bool = False
        self._fb_since: int = 0
        self._fb_alt: int = 0

    def _enter(self, mode: int) -> None:
        self.mode = mode
        self._mode_since = self.timing.stopwatch_start()
        self.transitions = (self.transitions + 1) & 0xFFFF

    @property
    def motors_off(self) -> bool:
        """Motors are inhibited (the only mode in which reset and settings writes are allowed)."""
        return self.mode in (MODE_INHIBITED, MODE_CALIBRATING)

    @property
    def motor_test_allowed(self) -> bool:
        """Motor-test setpoints ('t') may drive the motors: inhibited and on the ground."""
        return self.mode == MODE_INHIBITED and not self.in_air

    def _stick_command(self, throttle: int, yaw: int) -> int:
        if throttle < THROTTLE_LOW and yaw < -YAW_FULL:
            return CMD_START
        if throttle < THROTTLE_LOW and yaw > YAW_FULL:
            return CMD_STOP
        if throttle > THROTTLE_HIGH and yaw < -YAW_FULL:
            return CMD_CALIBRATE
        return CMD_NONE

    def step(
        self,
        rc_ok: bool,
        throttle: int,
        yaw: int,
        battery_mv: int,
        cells: int,
        settings: Any,
    ) -> int:
        """Main-loop step 4; returns its cycle cost.

        ``throttle`` 0..1000 and ``yaw`` -1000..1000 are the pilot's sticks,
        ``battery_mv`` the battery voltage (mV), ``cells`` the LiPo cell count,
        ``settings`` the active settings (``failsafe_timeout_ms`` is applied by
        the caller through ``rc_ok``; ``failsafe_throttle`` and
        ``low_battery_mv_per_cell`` are read here).
        """
        t = self.timing
        self.rc_lost = not rc_ok
        # --- stick commands, held -------------------------------------------------
        cmd = self._stick_command(throttle, yaw) if rc_ok else CMD_NONE
        if cmd != self._cmd:
            self._cmd = cmd
            self._cmd_since = t.stopwatch_start()
        held = cmd != CMD_NONE and t.stopwatch_ms(self._cmd_since) >= STICK_HOLD_MS
        in_mode_ms = t.stopwatch_ms(self._mode_since)
        mode = self.mode
        limit_mv = cells * BATTERY_LIMIT_MV_PER_CELL
        if mode == MODE_INHIBITED:
            if held and cmd == CMD_START and cells > 0 and battery_mv < limit_mv:
                # the pack is below the battery limit: no flight (a new hold is needed)
                self._cmd_since = t.stopwatch_start()
                self._cmd = CMD_NONE
                self.limit_start_refused = (self.limit_start_refused + 1) & 0xFFFF
            elif held and cmd == CMD_START:
                self._enter(MODE_STARTING)
                self._cmd_since = t.stopwatch_start()  # a new hold is needed for the next command
                self._cmd = CMD_NONE
            elif held and cmd == CMD_CALIBRATE:
                self.calibration_requested = True
                self._enter(MODE_CALIBRATING)
                self._cmd = CMD_NONE
        elif mode == MODE_STARTING:
            if not rc_ok:
                self._enter(MODE_STOPPING)
            elif in_mode_ms >= STARTING_MS:
                self._enter(MODE_RUNNING)
        elif mode == MODE_RUNNING:
            if held and cmd == CMD_STOP and not self.in_air:
                self._enter(MODE_STOPPING)
                self._cmd = CMD_NONE
        elif mode == MODE_STOPPING:
            if in_mode_ms >= STOPPING_MS:
                self._enter(MODE_INHIBITED)
        elif mode == MODE_CALIBRATING and not self.calibration_requested:
            self._enter(MODE_INHIBITED)
        # --- in-air heuristic ------------------------------------------------------
        if self.mode != MODE_RUNNING:
            self.in_air = False
            self._air_since = t.stopwatch_start()
            self._ground_since = t.stopwatch_start()
        else:
            if throttle <= IN_AIR_THROTTLE or not rc_ok or self.vision_landed or self.limit_landed:
                self._air_since = t.stopwatch_start()
            if throttle >= ON_GROUND_THROTTLE or not rc_ok:
                self._ground_since = t.stopwatch_start()
            if not self.in_air and t.stopwatch_ms(self._air_since) >= IN_AIR_MS:
                self.in_air = True
            elif (
                self.in_air
                and not self.vision_air
                and t.stopwatch_ms(self._ground_since) >= ON_GROUND_MS
            ):
                self.in_air = False
        # --- failsafe --------------------------------------------------------------
        self.throttle = throttle if rc_ok else 0
        if self.mode == MODE_RUNNING and not rc_ok:
            if not self.failsafe:
                self.failsafe = True
                self._failsafe_since = t.stopwatch_start()
            if not self.in_air or t.stopwatch_ms(self._failsafe_since) >= FAILSAFE_DESCENT_MS:
                self._enter(MODE_STOPPING)
                self.in_air = False
            else:
                self.throttle = settings.failsafe_throttle
        elif rc_ok or self.mode != MODE_RUNNING:
            self.failsafe = self.failsafe and not rc_ok and self.mode == MODE_STOPPING
        # --- low battery -----------------------------------------------------------
        threshold = cells * settings.low_battery_mv_per_cell
        if cells > 0 and battery_mv < threshold:
            if not self._batt_low_pending:
                self._batt_low_pending = True
                self._batt_since = t.stopwatch_start()
            if t.stopwatch_ms(self._batt_since) >= LOW_BATTERY_MS:
                self.low_battery = True
        else:
            self._batt_low_pending = False
            if battery_mv >= threshold + cells * LOW_BATTERY_HYST_MV_PER_CELL:
                self.low_battery = False
        # --- battery limit (latched until the motors stop) ---------------------------
        if self.mode != MODE_RUNNING:
            self.battery_limit = self.limit_landed = self._blim_pending = False
        elif not self.battery_limit:
            if self.in_air and cells > 0 and battery_mv < limit_mv:
                if not self._blim_pending:
                    self._blim_pending = True
                    self._blim_since = t.stopwatch_start()
                if t.stopwatch_ms(self._blim_since) >= LOW_BATTERY_MS:
                    self.battery_limit = True
            else:
                self._blim_pending = False
        return costs.COST_STEP4_MODES

    def vision_step(
        self,
        valid: bool,
        flags: int,
        pos_d_mm: int,
        target_d_mm: int,
        vel_d_mm_s: int,
        pilot_throttle: int,
        alt_mm: int,
    ) -> None:
        """Step 4, after :meth:`step`: vision-commanded take-off, touchdown and fallback.

        ``valid``: a fresh 'b' with a valid position; ``flags`` its flags; ``pos_d_mm`` /
        ``target_d_mm`` its position and target down, mm; ``vel_d_mm_s`` its velocity
        down, mm/s (0 without bit 1); ``pilot_throttle`` the pilot's stick 0..1000;
        ``alt_mm`` the law's altitude estimate of the last frame (up positive, mm).
        Its C twin is ``vision_step`` in ``firmware/avr/handlers.c`` (step 4's measured
        cost covers it).
        """
        t = self.timing
        if self.mode != MODE_RUNNING:
            self.vision_air = self.vision_landed = self.vision_fallback = False
            self.fallback_sinking = self._pilot_low = False
            self._blim_tracking = False
            self._td_since = t.stopwatch_start()
            self._lost_since = t.stopwatch_start()
            return
        if self.vision_air and not self.in_air:  # the failsafe ended the flight
            self.vision_air = False
        if self.battery_limit and not self.limit_landed:
            self._limit_descent(valid, pos_d_mm, alt_mm)
        if (
            valid
            and flags & B_TAKEOFF
            and not flags & B_LAND
            and not self.in_air
            and not self.battery_limit
        ):
            self.in_air = True  # aggressive take-off: airborne from this frame
            self.vision_air = True
            self.vision_landed = False
            self._td_since = t.stopwatch_start()
        if self.vision_landed:  # the pilot takes over: throttle down, then up
            if pilot_throttle < ON_GROUND_THROTTLE:
                self._pilot_low = True
            elif self._pilot_low and pilot_throttle > IN_AIR_THROTTLE and not self.battery_limit:
                self.vision_landed = False
        fallback = self.vision_air and not valid
        if not fallback:
            self._lost_since = t.stopwatch_start()
            self.fallback_sinking = False
        elif not self.fallback_sinking and (
            t.stopwatch_ms(self._lost_since) >= FALLBACK_LAND_MS or self.battery_limit
        ):
            self.fallback_sinking = True
            self._fb_since = t.stopwatch_start()
            self._fb_alt = alt_mm
        self.vision_fallback = fallback
        touchdown = False
        if valid:
            stalled = (
                self.vision_air
                and flags & B_LAND != 0
                and target_d_mm - pos_d_mm >= TOUCHDOWN_DEPTH_MM
                and -TOUCHDOWN_SPEED_MM_S < vel_d_mm_s < TOUCHDOWN_SPEED_MM_S
            )
            if not stalled:
                self._td_since = t.stopwatch_start()
            elif t.stopwatch_ms(self._td_since) >= TOUCHDOWN_MS:
                touchdown = True
        else:
            self._td_since = t.stopwatch_start()
            if self.fallback_sinking and t.stopwatch_ms(self._fb_since) >= FALLBACK_TOUCHDOWN_MS:
                touchdown = self._fb_alt - alt_mm < FALLBACK_STALL_MM
                self._fb_since = t.stopwatch_start()
                self._fb_alt = alt_mm
        if touchdown:
            self.in_air = False
            self.vision_air = self.vision_fallback = self.fallback_sinking = False
            self.vision_landed = True
            self._pilot_low = False
            self.touchdowns = (self.touchdowns + 1) & 0xFFFF
            self._air_since = t.stopwatch_start()
            self._ground_since = t.stopwatch_start()

    def limit_target_d_mm(self, target_d_mm: int) -> int:
        """Position control under the battery limit: the height target handed to the law,
        mm down, the lower of ``target_d_mm`` (the vision computer's) and the limit's
        descending target (``LIMIT_SINK_MM_PER_MS_SHIFT``); ``target_d_mm`` otherwise."""
        if not (self.battery_limit and self._blim_d_valid and not self.limit_landed):
            return target_d_mm
        return self._blim_d_mm if self._blim_d_mm > target_d_mm else target_d_mm

    def _limit_descent(self, valid: bool, pos_d_mm: int, alt_mm: int) -> None:
        """Step 4 under the battery limit, before its touchdown.

        With a valid position (position control) the descending height target starts at
        the position of the first valid estimate after the trip and moves down 1 mm per
        4 ms, kept as a sum (no stopwatch wrap). Without one the law flies altitude hold
        sinking (``firmware.main``). Either way the touchdown is the stalled descent: the
        law's altitude estimate ``alt_mm`` falls less than ``FALLBACK_STALL_MM`` in a
        window of ``FALLBACK_TOUCHDOWN_MS`` while it is commanded down 375 mm; the first
        window after the trip is not judged (the sink is still being established). The
        touchdown idles the motors (``limit_landed``) until they stop."""
        t = self.timing
        if not self._blim_tracking:
            self._blim_tracking = True
            self._blim_d_valid = False
            self._blim_win_since = t.stopwatch_start()
            self._blim_win_alt = alt_mm
            self._blim_windows = 0
        if valid and not self._blim_d_valid:
            self._blim_d_valid = True
            self._blim_d_mm = pos_d_mm
            self._blim_target_since = t.stopwatch_start()
        elif self._blim_d_valid:
            e = t.stopwatch_ms(self._blim_target_since)
            steps = e >> LIMIT_SINK_MM_PER_MS_SHIFT
            self._blim_d_mm += steps
            self._blim_target_since = (
                self._blim_target_since + (steps << LIMIT_SINK_MM_PER_MS_SHIFT)
            ) & 0xFFFF
        if t.stopwatch_ms(self._blim_win_since) >= FALLBACK_TOUCHDOWN_MS:
            stalled = self._blim_win_alt - alt_mm < FALLBACK_STALL_MM
            self._blim_windows = min(self._blim_windows + 1, 2)
            self._blim_win_since = t.stopwatch_start()
            self._blim_win_alt = alt_mm
            if stalled and self._blim_windows >= 2:
                self.limit_landed = True
                self.in_air = False
                self.vision_air = self.vision_fallback = self.fallback_sinking = False
                self._air_since = t.stopwatch_start()
                self._ground_since = t.stopwatch_start()

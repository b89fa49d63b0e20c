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
        if mode == MODE_INHIBITED:
            if held and cmd == CMD_START:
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
            if throttle <= IN_AIR_THROTTLE or not rc_ok or self.vision_landed:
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
        Its cycles are not in the measured table yet (docs/vision.md).
        """
        t = self.timing
        if self.mode != MODE_RUNNING:
            self.vision_air = self.vision_landed = self.vision_fallback = False
            self.fallback_sinking = self._pilot_low = False
            self._td_since = t.stopwatch_start()
            self._lost_since = t.stopwatch_start()
            return
        if self.vision_air and not self.in_air:  # the failsafe ended the flight
            self.vision_air = False
        if valid and flags & B_TAKEOFF and not flags & B_LAND and not self.in_air:
            self.in_air = True  # aggressive take-off: airborne from this frame
            self.vision_air = True
            self.vision_landed = False
            self._td_since = t.stopwatch_start()
        if self.vision_landed:  # the pilot takes over: throttle down, then up
            if pilot_throttle < ON_GROUND_THROTTLE:
                self._pilot_low = True
            elif self._pilot_low and pilot_throttle > IN_AIR_THROTTLE:
                self.vision_landed = False
        fallback = self.vision_air and not valid
        if not fallback:
            self._lost_since = t.stopwatch_start()
            self.fallback_sinking = False
        elif not self.fallback_sinking and t.stopwatch_ms(self._lost_since) >= FALLBACK_LAND_MS:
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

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
            if throttle <= IN_AIR_THROTTLE or not rc_ok:
                self._air_since = t.stopwatch_start()
            if throttle >= ON_GROUND_THROTTLE or not rc_ok:
                self._ground_since = t.stopwatch_start()
            if not self.in_air and t.stopwatch_ms(self._air_since) >= IN_AIR_MS:
                self.in_air = True
            elif self.in_air and t.stopwatch_ms(self._ground_since) >= ON_GROUND_MS:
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

"""The FlightCtrl program: the 11 initialisation steps and the 128 Hz main loop (thesis 5.3).

Information: ``entry(mcu)`` is the reset vector. It builds the firmware's
state (the C program's globals), and starts the main program, a generator
that declares the cost of each piece of work (``yield cycles``) and sleeps
(``yield mcu.SLEEP``) while it waits for an interrupt.

Initialisation (section 5.3.4), each step logged as ``init N/11: ...``:

1. I/O pin functions (LEDs, buzzer, PWM outputs; watchdog off; reset cause)
2. the 1/10 ms timer (TIMER2), then interrupts on
3. USART0 baud rate, receiver and transmitter
4. settings from EEPROM (CRC checked; defaults + warning when bad)
5. R/C decoders (PPM capture, S.Bus USART1)
6. TWI and the query of which BL-Ctrls answer
7. the 128 Hz timer (TIMER3)
8. the ADC
9. gyro and accelerometer neutral values (averaged while still)
10. pressure range (PWM bias until the amplified reading is mid-range)
11. LiPo cell count from the battery voltage

Main loop (section 5.3.1), released by every TIMER3 tick, 8 steps in order:
serial input, serial R/C, sensors, modes, estimation, control law, TWI
start, serial output; then CPU accounting: loop time (from ``TCNT3``), worst
case, overruns (a tick that arrives while the loop still runs) and handler
load (handler cycles in the last frame). Steps 5 and 6 call the control law
``firmware.law.law_step`` when it is linked in; without it the setpoints
stay 0 (motors inhibited). Three laws are linked (``firmware.law.laws``): the
settings field ``law`` picks the hexamac law (0), the thesis's (1) or the thesis's
exactly as printed (2), at initialisation step 4 and on an accepted 's' (refused
while the motors run); at the same two moments the settings' 27 gain percentages
become the law's gain table (``Firmware.law_gains``, ``firmware.law.step.gains_for``,
charged ``costs.COST_LAW_SET_GAINS``). When the settings say so (``ada_controller``),
step 6 then runs the chapter-3 adaptive law (``firmware.ftc``), whose mixer
3.42 the next ``law_step`` flies; ``Firmware.adaptive_out`` holds its outputs.

Serial input (step 1): the USART0 receive handler delimits the frames (the
only framing pass); for each one ``firmware.mk_serial.MkSerial.receive``
decodes it once and returns a ``Request`` when the command needs the rest of
the firmware. ``Firmware._serve`` acts on it in frame order: it owns the
vision estimate, the motor test, the BL-Ctrl parameter round (carried out by
step 7) and the reset flag, and passes the values that answers report
(hardware-error bytes, the settings, the ``E`` status) back to the serial
unit. The serial unit itself sees only the UART, the timing unit, the modes
(read only) and a log line.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass
from typing import Any, Final

from firmware import adc as adc_unit
from firmware import board, costs, debug, eeprom, indicators, mk_serial, modes
from firmware import law_constants as LC
from firmware.adc import Adc
from firmware.cint import clamp, div, mulsr, sat16, wrapu16, wrapu32
from firmware.eeprom import Eeprom, Settings
from firmware.ftc import Ftc
from firmware.indicators import Indicators
from firmware.iom1284p import (
    COM0A1,
    COM0B1,
    CS00,
    CS31,
    EXTRF,
    OCIE3A,
    PORF,
    WDCE,
    WDE,
    WDRF,
    WGM00,
    WGM01,
    WGM32,
    bv,
)
from firmware.law import law_reset, law_step
from firmware.law.laws import LAW_HEXAMAC, law_functions, law_name, step_module
from firmware.law.step import gains_for, set_gains
from firmware.law.structs import LawGains, LawInputs
from firmware.mk_serial import MkSerial, Request, VisionPose
from firmware.modes import Modes
from firmware.motors import DIRECTION_FORWARD, DIRECTION_REVERSE, NO_MARKER, Motors, param_block
from firmware.rc import Rc
from firmware.timing import Timing
from firmware.uart import Uart
from protocol.messages import GAIN_FIELDS, build_payload

TIMER3_OCR = 19530
"""TIMER3 CTC, prescaler 8: (19530 + 1) * 8 = 156,248 cycles = 128.0016 Hz."""
TIMER3_PRESCALER = 8
FRAME_CYCLES = (TIMER3_OCR + 1) * TIMER3_PRESCALER
CYCLES_PER_US = 20
NEUTRAL_SETTLE_REFRESHES = 4
"""Ring refreshes to wait before averaging (rings full of real samples)."""
NEUTRAL_AVERAGE_REFRESHES = 32
"""Ring refreshes averaged for the neutral values (0.25 s)."""
NEUTRAL_MIN_SUM = 12 * 100
NEUTRAL_MAX_SUM = 12 * 923
"""A gyro or accelerometer neutral outside 100..923 counts is reported as a calibration fault."""
PRESSURE_TARGET_SUM = 12 * 512
PRESSURE_TOLERANCE_SUM = 12 * 64
PRESSURE_SETTLE_MS = 20
"""Wait after changing a bias PWM (RC filter settling plus two ring refreshes)."""
CELL_MAX_MV = 4300
"""Cell count = battery voltage / 4.3 V, rounded up (a charged cell reads <= 4.2 V)."""
BATTERY_MV_NUM = board.ADC_VREF_MV * board.BATTERY_DIVIDER
BATTERY_MV_DEN = (board.ADC_FULL_SCALE + 1) * adc_unit.SUM_SCALE
"""Battery mV = ring sum x 3000 x 11 / (1024 x 12)."""
POS_HOLD_THRESHOLD = 500
PARAM_IDLE: Final = 0
PARAM_WRITING: Final = 1
PARAM_READING: Final = 2
"""A BL-Ctrl parameter request ('w' / 'u') in step 7: waiting for its round, its write
round in flight, its read-back round in flight (``Firmware.param_phase``)."""
_ZERO3: list[int] = [0, 0, 0]
"""Position and target law inputs without a valid vision estimate (read only)."""
INIT_STEPS = (
    "I/O pins",
    "1/10 ms timer",
    "serial 57600 baud",
    "settings from EEPROM",
    "R/C decoders",
    "motor controllers",
    "128 Hz timer",
    "ADC",
    "gyro/acc neutral",
    "pressure range",
    "LiPo cells",
)


@dataclass(frozen=True)
class BuildOptions:
    """Compile-time options of the firmware build (``-D`` flags on the real toolchain).

    ``extra_main_cycles``: cycles added to main-loop step 6 (a test build that
    simulates a heavier control law, to prove overruns are counted).
    ``link_law``: link the control law if it exists (False: setpoints stay 0).
    ``adaptive_factory``: the factory adaptive settings a blank or untrusted EEPROM
    gets (``firmware.eeprom.CONTROLLER_*``: 0 baseline, 1 adaptive, 2 adaptive with
    adaptation off); settings in EEPROM take precedence.
    ``law_factory``: the factory setting ``law`` (``firmware.eeprom.LAW_*``: 0 hexamac,
    1 thesis, 2 thesis-printed) of a blank or untrusted EEPROM; settings in EEPROM take
    precedence.
    ``reversible_rotor``: **NOT THE HARDWARE** (docs/plant.md, configuration (b)): the
    rotor 1..6 whose BL-Ctrl can run in reverse; the adaptive law may then mix it
    signed and step 7 sends it the direction marker (``firmware.law.ftc``,
    ``firmware.motors``). 0: none, the MK hardware.
    """

    extra_main_cycles: int = 0
    link_law: bool = True
    adaptive_factory: int = eeprom.CONTROLLER_BASELINE
    law_factory: int = eeprom.LAW_HEXAMAC
    reversible_rotor: int = 0


class Firmware:
    """The program's globals and its main program."""

    def __init__(self, mcu: Any, options: BuildOptions | None = None) -> None:
        self.mcu = mcu
        self.options = options or BuildOptions()
        if not 0 <= self.options.reversible_rotor <= 6:
            raise ValueError(f"reversible_rotor must be 0..6, got {self.options.reversible_rotor}")
        self.timing = Timing(mcu)
        self.uart = Uart(mcu, self.timing)
        self.adc = Adc(mcu, self.timing)
        self.rc = Rc(mcu, self.timing)
        self.motors = Motors(mcu, self.timing)
        self.eeprom = Eeprom(mcu)
        self.modes = Modes(self.timing)
        self.indicators = Indicators(mcu)
        self.serial = MkSerial(self.uart, self.timing, self.modes, mcu.log)
        self.settings: Settings = eeprom.defaults(
            self.options.adaptive_factory, self.options.law_factory
        )
        self.ftc = Ftc(self.options.reversible_rotor)
        self._step7_cost = costs.COST_STEP7_TWI_START
        if self.options.reversible_rotor:  # NOT THE HARDWARE: the marker's code, measured
            self._step7_cost += costs.REVERSIBLE_STEP7_EXTRA
            self.motors.next_extra = costs.REVERSIBLE_TWI_NEXT_EXTRA
        """The adaptive law (chapter 3) on the FlightCtrl: signals, gates, switches."""
        self.adaptive_out: Any = None
        """The adaptive law's ``AdaptiveOutputs`` of the last frame; None while the
        settings fly the baseline (``ada_controller`` 0)."""
        self.eeprom_defaults = False
        self.calibration_fault = False
        self.pressure_ok = True
        self.cells = 0
        self.reset_cause = ""
        self.law_linked = bool(self.options.link_law)
        self.law_state: Any = law_reset() if self.law_linked else None
        self.law_id: int = LAW_HEXAMAC
        """The law flying (settings field ``law``, ``firmware.law.laws``)."""
        self.other_law_step: Any = None
        """``law_step`` of the law ``law_id`` selects when it is not hexamac (else None)."""
        self.other_law_module: Any = None
        """The private module of ``other_law_step`` (its gain table), else None."""
        self.law_gains: LawGains = gains_for([100] * len(GAIN_FIELDS))
        """The law's gain table (RAM): the settings' gain percentages of the designed gains
        of the law flying, computed when settings are applied (``apply_settings``)."""
        self.law_out: Any = None
        self.law_hook: Any = None
        """Debugger hook (not firmware): ``fn(inputs, state, outputs, state_next)`` per law step."""
        self.transit_xy_mm_s = 0
        self.transit_z_mm_s = 0
        """Transit speeds for the law's error saturation (eq. 2.35), mm/s; 0 = law default;
        set over the serial link by 'n' (``REQ_NAV``), kept until changed or reset."""
        # step 3 results
        self.neutral: list[int] = [0] * board.N_ADC_CHANNELS
        """Neutral ring sums (ADC counts x 12), index = channel."""
        self.sensor: list[int] = [0] * board.N_ADC_CHANNELS
        """Ring sums minus neutral (ADC counts x 12); pressure and battery raw."""
        self.pressure_ground = 0
        self.battery_mv = 0
        self.setpoints: list[int] = [0] * 6
        self.marker_motor = NO_MARKER
        """Motor index given the direction marker in step 7 (NOT THE HARDWARE): from the
        first frame the adaptive law mixes the reversible rotor signed on, for the rest
        of the power-up (forward whenever it is not signed: a reversible BL-Ctrl holds
        the last marker), else ``NO_MARKER``."""
        self.marker = DIRECTION_FORWARD
        self.position_hold = False
        self.altitude_setpoint_mm = 0
        # acted on for the serial unit's requests (firmware.mk_serial.REQ_*)
        self.vision: VisionPose | None = None
        """The last vision estimate ('b'), None before the first."""
        self.vision_ms: int = 0
        self._limit_logged: bool = False
        self._refusals_logged: int = 0
        """The battery limit of this flight is in the log (``_vision_modes``)."""
        """Stopwatch start (ms counter) of ``vision``."""
        self.motor_test: list[int] = [0] * 6
        """Motor-test setpoints ('t'), BL-Ctrl units 0..255."""
        self.motor_test_since: int = 0
        self.motor_test_active: bool = False
        self.param_pending: Request | None = None
        """A 'w' or 'u' waiting for (or in) its TWI rounds (``REQ_BLCTRL_PARAMS`` /
        ``REQ_BLCTRL_READ``)."""
        self.param_phase: int = PARAM_IDLE
        """``PARAM_IDLE`` (pending, no round yet), ``PARAM_WRITING`` or ``PARAM_READING``."""
        self.reset_requested: bool = False
        # CPU accounting
        self.frame_flag = False
        self.loop_busy = False
        self.frames: int = 0
        """TIMER3 ticks since the 128 Hz timer started, uint32_t."""
        self.overruns: int = 0
        self.loop_us: int = 0
        self.loop_max_us: int = 0
        self.isr_load_permille: int = 0
        self.isr_cycles_frame: int = 0
        """Handler cycles of the last whole frame, taken by the TIMER3 handler (uint32_t)."""
        self.loops: int = 0
        self._t3_div = 0
        self._cal_active = False
        self._cal_seen = 0
        self._cal_n = 0
        self._cal_acc: list[int] = []

    # --- TIMER3 -------------------------------------------------------------------
    def isr_128hz(self) -> int:
        """TIMER3_COMPA: release the main loop, count overruns, every 16th tick the indicators."""
        self.frames = wrapu32(self.frames + 1)
        overrun = self.loop_busy
        if overrun:
            self.overruns = wrapu16(self.overruns + 1)
        self.frame_flag = True
        t = self.timing
        self.isr_cycles_frame = wrapu32(t.isr_cycles)  # the main loop divides (no division here)
        t.isr_cycles = 0
        self._t3_div += 1
        if self._t3_div >= indicators.TICKS_PER_SLOT:
            self._t3_div = 0
            self.indicators.update()
            cost = (
                costs.COST_ISR_TIMER3_INDICATORS_OVERRUN
                if overrun
                else costs.COST_ISR_TIMER3_INDICATORS
            )
        else:
            cost = costs.COST_ISR_TIMER3_OVERRUN if overrun else costs.COST_ISR_TIMER3_128HZ
        t.isr_cycles += cost
        return cost

    # --- the serial unit's requests -------------------------------------------------
    def _serial_input(self) -> int:
        """Step 1, serial part: decode each frame the receive handler delimited, act; cycles."""
        ser = self.serial
        cost = costs.COST_STEP1_IDLE
        raw = self.uart.take_frame()
        while raw is not None:
            frame_cost, req = ser.receive(raw)
            cost += frame_cost
            if req is not None:
                cost += self._serve(req)
            raw = self.uart.take_frame()
        ser.lapse()
        if self.motor_test_active and (
            self.timing.stopwatch_ms(self.motor_test_since) >= mk_serial.MOTOR_TEST_HOLD_MS
            or not self.modes.motor_test_allowed
        ):
            self.motor_test_active = False
            self.motor_test = [0] * 6
        return cost

    def _serve(self, req: Request) -> int:
        """Act on one request of the serial unit (in the order the frames arrived); the
        cycles beyond step 1's per-command charge (applying settings: their gain table)."""
        ser = self.serial
        kind = req.kind
        cycles = 0
        if kind == mk_serial.REQ_VERSION:
            ser.answer_version(self.hardware_error())
        elif kind == mk_serial.REQ_SETTINGS_READ:
            ser.answer_settings(self.settings.to_bytes())
        elif kind == mk_serial.REQ_SETTINGS_WRITE:
            assert req.settings is not None
            cycles = self.apply_settings(req.settings)
            self.eeprom.store(self.settings)
            self.mcu.log("settings accepted, writing EEPROM")
        elif kind in (mk_serial.REQ_BLCTRL_PARAMS, mk_serial.REQ_BLCTRL_READ):
            if not self.motors.present & (1 << req.motor):
                ser.answer_blctrl(mk_serial.BLCTRL_ABSENT, req.params)
            elif self.param_pending is not None:
                ser.refuse()
            else:
                self.param_pending = req
                self.param_phase = PARAM_IDLE
        elif kind == mk_serial.REQ_MOTOR_TEST:
            self.motor_test = list(req.setpoints)
            self.motor_test_since = self.timing.stopwatch_start()
            self.motor_test_active = True
        elif kind == mk_serial.REQ_RESET:
            self.reset_requested = True
        elif kind == mk_serial.REQ_ADAPT:
            self.ftc.serial_on = req.adapt != 0
            self.mcu.log(f"adaptation {'on' if req.adapt else 'off'} (serial 'f')")
        elif kind == mk_serial.REQ_NAV:
            if req.nav:
                self.transit_xy_mm_s, self.transit_z_mm_s = req.nav[0], req.nav[1]
                self.mcu.log(
                    f"transit speeds {self.transit_xy_mm_s} / {self.transit_z_mm_s} mm/s ('n')"
                )
            ser.answer_nav(self.transit_xy_mm_s, self.transit_z_mm_s)
        elif kind == mk_serial.REQ_VISION:
            self.vision = req.vision
            self.vision_ms = self.timing.stopwatch_start()
            ser.answer_status(self.position_hold, self.vision_stale(), self.altitude_setpoint_mm)
        return cycles

    def _imu_sample(self) -> int:
        """Step 3, 'I' subscribed: this frame's rates (rad/s Q12) and specific forces (g Q12)
        on the law's own scales (``law_constants``) to the serial unit; cycles."""
        s = self.sensor
        g = LC.GYRO_TO_RATE_Q12
        gs = LC.GYRO_TO_RATE_Q12_SHIFT
        a = LC.ACC_TO_ANGLE_Q12
        as_ = LC.ACC_TO_ANGLE_Q12_SHIFT
        values = [
            mulsr(sat16(s[board.ADC_GYRO_ROLL]), g, gs),
            mulsr(sat16(s[board.ADC_GYRO_PITCH]), g, gs),
            mulsr(sat16(s[board.ADC_GYRO_YAW]), g, gs),
            mulsr(sat16(s[board.ADC_ACC_X]), a, as_),
            mulsr(sat16(s[board.ADC_ACC_Y]), a, as_),
            mulsr(sat16(s[board.ADC_ACC_Z]), a, as_),
        ]
        return self.serial.imu_sample(self.frames, values)

    def _vision_modes(self, pilot_throttle: int) -> None:
        """Step 4, vision part: take-off, touchdown and fallback (``Modes.vision_step``)."""
        v = self.vision
        mo = self.modes
        valid = v is not None and not self.vision_stale() and (v.flags & 1) != 0
        before = (
            mo.vision_air,
            mo.vision_landed,
            mo.vision_fallback,
            mo.fallback_sinking,
            mo.battery_limit,
            mo.limit_landed,
        )
        mo.vision_step(
            valid,
            v.flags if v is not None and valid else 0,
            v.position_mm[2] if v is not None and valid else 0,
            v.target_mm[2] if v is not None and valid else 0,
            v.velocity_mm_s[2] if v is not None and valid and v.flags & 2 else 0,
            pilot_throttle,
            self.law_out.alt_mm if self.law_out is not None else 0,
        )
        if mo.limit_start_refused != self._refusals_logged:
            self._refusals_logged = mo.limit_start_refused
            self.mcu.log(
                f"start refused: battery {self.battery_mv} mV below"
                f" {self.cells} x {modes.BATTERY_LIMIT_MV_PER_CELL} mV"
            )
        if mo.battery_limit != self._limit_logged:  # set in Modes.step, before this
            self._limit_logged = mo.battery_limit
            if mo.battery_limit:
                self.mcu.log(
                    f"battery limit: {self.battery_mv} mV below"
                    f" {self.cells} x {modes.BATTERY_LIMIT_MV_PER_CELL} mV, descending to land"
                )
        after = (
            mo.vision_air,
            mo.vision_landed,
            mo.vision_fallback,
            mo.fallback_sinking,
            mo.battery_limit,
            mo.limit_landed,
        )
        if after != before:
            if after[0] and not before[0]:
                self.mcu.log("vision take-off")
            if after[1] and not before[1]:
                self.mcu.log(f"touchdown detected (vision flight), motors idle ({mo.touchdowns})")
            if after[2] != before[2]:
                self.mcu.log(
                    "vision lost in flight: attitude controller, altitude hold (fallback)"
                    if after[2]
                    else "vision back: position control"
                )
            if after[3] and not before[3]:
                self.mcu.log("vision lost for 5 s: descending to land")
            if after[5] and not before[5]:
                self.mcu.log("touchdown under the battery limit, motors idle")

    def vision_stale(self) -> bool:
        """No vision estimate yet, or none for ``mk_serial.VISION_STALE_MS``."""
        return (
            self.vision is None
            or self.timing.stopwatch_ms(self.vision_ms) >= mk_serial.VISION_STALE_MS
        )

    def apply_settings(self, s: Settings) -> int:
        """Adopt ``s`` (boot, an accepted 's': the motors are stopped) and compute the
        law's gain table from its gain percentages (never in the 128 Hz frame); the
        cycles of that table (``costs.COST_LAW_SET_GAINS``, 0 without a law linked)."""
        self.settings = s
        self.ftc.apply_settings(s)
        if s.law != self.law_id:
            self.select_law(s.law)
        if not self.law_linked:
            return 0
        pcts = [getattr(s, name) for name in GAIN_FIELDS]
        if self.law_id == LAW_HEXAMAC:
            self.law_gains = gains_for(pcts)
        else:
            self.law_gains = self.other_law_module.gains_for(pcts)
        return costs.COST_LAW_SET_GAINS

    def select_law(self, law_id: int) -> None:
        """Fly law ``law_id`` from the next frame (both laws share the state's layout and
        meaning, so the state carries over; only reached with the motors off)."""
        self.law_id = law_id
        self.other_law_step = None if law_id == LAW_HEXAMAC else law_functions(law_id)[0]
        self.other_law_module = None if law_id == LAW_HEXAMAC else step_module(law_id)
        self.mcu.log(f"control law: {law_name(law_id)}")

    def ftc_payload(self) -> bytes:
        """FtcStatus ('F'): the adaptive law's estimates (``firmware.ftc.Ftc.telemetry``)."""
        return build_payload("F", self.ftc.telemetry())

    def hardware_error(self) -> list[int]:
        """The five hardware-error bytes of 'V' (layout in ``protocol.messages.VersionInfo``)."""
        missing_at_boot = ~self.motors.present & 0x3F
        b1 = (
            (1 if self.eeprom_defaults else 0)
            | (2 if self.calibration_fault else 0)
            | (4 if not self.pressure_ok else 0)
            | (8 if self.modes.rc_lost else 0)
            | (16 if self.modes.low_battery else 0)
            | (32 if self.modes.battery_limit else 0)
        )
        return [missing_at_boot | self.motors.missing, b1, 0, 0, 0]

    def debug_payload(self) -> bytes:
        """DebugOut: status and the 32 values of ``firmware.debug.LABELS``."""
        o = self.law_out
        s = self.sensor
        rc = self.rc
        st = self.settings
        att = [0, 0, 0] if o is None else [o.phi_q12, o.theta_q12, o.psi_q12]
        rate = [0, 0, 0] if o is None else [o.p_q12, o.q_q12, o.r_q12]
        values = [
            # rad Q12 -> 0.01 deg: x 18000 / (pi * 4096) = 1.39882 ~ 22918 / 2**14
            *[(a * 22918) >> 14 for a in att],
            # rad/s Q12 -> 0.1 deg/s: x 1800 / (pi * 4096) = 0.139882 ~ 9167 / 2**16
            *[(r * 9167) >> 16 for r in rate],
            s[board.ADC_GYRO_ROLL],
            s[board.ADC_GYRO_PITCH],
            s[board.ADC_GYRO_YAW],
            s[board.ADC_ACC_X],
            s[board.ADC_ACC_Y],
            s[board.ADC_ACC_Z],
            0 if o is None else o.alt_mm,
            s[board.ADC_PRESSURE],
            rc.stick(st.ch_roll),
            rc.stick(st.ch_pitch),
            rc.stick(st.ch_yaw),
            self.modes.throttle,
            *self.setpoints,
            self.battery_mv,
            sum(self.motors.current_da),
            self.loop_us,
            self.loop_max_us,
            self.overruns,
            self.isr_load_permille,
            self.serial.errors(),
            wrapu16(self.motors.no_answer + self.motors.bus_errors),
        ]
        return build_payload(
            "D",
            status=debug.status_bytes(
                self.modes,
                self.motors.missing,
                self.eeprom_defaults,
                self.law_linked,
                self.pressure_ok,
            ),
            analog=[sat16(v) for v in values],
        )

    # --- initialisation ------------------------------------------------------------
    def _step(self, n: int) -> None:
        """Announce initialisation step ``n``: a log line, and the green LED toggles (odd = on)."""
        self.mcu.log(f"init {n}/11: {INIT_STEPS[n - 1]}")
        on = (n & 1) == 1
        self.indicators.set_outputs(on, True, False)
        self.indicators.green = indicators.PATTERN_ON if on else indicators.PATTERN_OFF

    def _wait_refreshes(self, n: int) -> Generator[Any, None, None]:
        for _ in range(n):
            r = self.adc.refreshes
            while self.adc.refreshes == r:
                yield self.mcu.SLEEP

    def _pressure_sum(self) -> Generator[Any, None, int]:
        yield from self.timing.wait_ms(PRESSURE_SETTLE_MS)
        return self.adc.scaled_sums()[board.ADC_PRESSURE]

    def _bisect(self, set_pwm: Any) -> Generator[Any, None, tuple[int, int]]:
        """Find the PWM value whose pressure reading is closest to mid-range (monotone search)."""
        set_pwm(0)
        r0 = yield from self._pressure_sum()
        set_pwm(255)
        r1 = yield from self._pressure_sum()
        falling = r1 < r0
        lo, hi = 0, 255
        best, best_err = 0, abs(r0 - PRESSURE_TARGET_SUM)
        if abs(r1 - PRESSURE_TARGET_SUM) < best_err:
            best, best_err = 255, abs(r1 - PRESSURE_TARGET_SUM)
        while lo <= hi:
            mid = (lo + hi) >> 1
            set_pwm(mid)
            r = yield from self._pressure_sum()
            err = abs(r - PRESSURE_TARGET_SUM)
            if err < best_err:
                best, best_err = mid, err
            if (r > PRESSURE_TARGET_SUM) == falling:
                lo = mid + 1
            else:
                hi = mid - 1
        set_pwm(best)
        return best, best_err

    def _init(self) -> Generator[Any, None, None]:
        m = self.mcu
        # 1: I/O pins
        mcusr = m.MCUSR
        self.reset_cause = (
            "watchdog"
            if mcusr & bv(WDRF)
            else "external"
            if mcusr & bv(EXTRF)
            else "power-on"
            if mcusr & bv(PORF)
            else "unknown"
        )
        m.MCUSR = 0
        m.WDTCSR = bv(WDCE) | bv(WDE)
        m.WDTCSR = 0
        m.DDRB = m.DDRB | (1 << board.PIN_BIAS_COARSE[1]) | (1 << board.PIN_BIAS_FINE[1])
        m.DDRD = m.DDRD | (1 << board.PIN_TXD0[1]) | (1 << board.PIN_TXD1[1])
        self.indicators.init()
        self._step(1)
        m.log(f"reset cause: {self.reset_cause}")
        yield costs.COST_INIT_STEP
        # 2: 1/10 ms timer
        self.timing.init()
        m.sei()
        self._step(2)
        yield costs.COST_INIT_STEP
        # 3: serial
        self.uart.init()
        self._step(3)
        yield costs.COST_INIT_STEP
        # 4: settings
        self._step(4)
        settings, problem, migrated, cycles = self.eeprom.load(
            self.options.adaptive_factory, self.options.law_factory
        )
        yield cycles + self.apply_settings(settings)
        if problem:
            self.eeprom_defaults = True
            m.log(f"WARNING: {problem}; factory defaults loaded")
            self.eeprom.store(settings)
        elif migrated:
            m.log(migrated)
            self.eeprom.store(settings)
        else:
            m.log("settings ok (CRC verified)")
        if settings.ada_controller:
            m.log(f"adaptive law flies (adaptation {'on' if settings.ada_enable else 'off'})")
        # 5: R/C
        self.rc.init()
        self._step(5)
        m.log("R/C receiver: " + ("S.Bus (USART1)" if settings.rc_receiver == 1 else "PPM (ICP1)"))
        yield costs.COST_INIT_STEP
        # 6: motor controllers
        self.motors.init()
        self._step(6)
        yield costs.COST_INIT_STEP
        found = 0
        for _ in range(2):
            self.motors.start_setpoints([0] * 6)
            while self.motors.busy:
                yield m.SLEEP
            found |= self.motors.answered
        self.motors.present = found
        self.motors.answered = found
        names = " ".join(str(i + 1) for i in range(6) if found & (1 << i)) or "none"
        m.log(f"BL-Ctrl answering: {names}")
        if found != 0x3F:
            missing = " ".join(str(i + 1) for i in range(6) if not found & (1 << i))
            m.log(f"WARNING: BL-Ctrl not answering: {missing}")
        # 7: 128 Hz timer
        m.set_vector("TIMER3_COMPA", self.isr_128hz)
        m.TCCR3A = 0
        m.OCR3A = TIMER3_OCR
        m.TIMSK3 = bv(OCIE3A)
        m.TCCR3B = bv(WGM32) | bv(CS31)
        self._step(7)
        yield costs.COST_INIT_STEP
        # 8: ADC
        self.adc.init()
        self._step(8)
        yield costs.COST_INIT_STEP
        # 9: neutral values
        self._step(9)
        yield from self.calibrate_neutral()
        # 10: pressure range
        self._step(10)
        m.TCCR0A = bv(COM0A1) | bv(COM0B1) | bv(WGM01) | bv(WGM00)
        m.OCR0A = 0
        m.OCR0B = 128
        m.TCCR0B = bv(CS00)

        def set_coarse(v: int) -> None:
            m.OCR0A = v

        def set_fine(v: int) -> None:
            m.OCR0B = v

        coarse, _ = yield from self._bisect(set_coarse)
        fine, err = yield from self._bisect(set_fine)
        self.pressure_ok = err <= PRESSURE_TOLERANCE_SUM
        yield from self._wait_refreshes(2)
        self.pressure_ground = self.adc.scaled_sums()[board.ADC_PRESSURE]
        level = div(self.pressure_ground, adc_unit.SUM_SCALE)
        if self.pressure_ok:
            m.log(f"pressure bias coarse {coarse} fine {fine}: reading {level}/1023")
        else:
            m.log(f"WARNING: pressure range not found (reading {level}/1023)")
        # 11: LiPo cells
        self._step(11)
        self.battery_mv = self._battery_mv(self.adc.scaled_sums()[board.ADC_BATTERY])
        self.cells = div(self.battery_mv + CELL_MAX_MV - 1, CELL_MAX_MV)
        m.log(f"battery {self.battery_mv} mV: {self.cells} cells")
        yield costs.COST_INIT_STEP
        warn = self.eeprom_defaults or found != 0x3F or not self.pressure_ok
        warn = warn or self.calibration_fault
        self.indicators.red = indicators.PATTERN_ON if warn else indicators.PATTERN_OFF
        self.indicators.green = indicators.PATTERN_ON
        self.indicators.beep(3 if self.eeprom_defaults else 1)
        m.log("init done" + (" (with warnings)" if warn else ""))

    def calibrate_neutral(self) -> Generator[Any, None, None]:
        """Average the ring sums over 32 refreshes: the gyro and accelerometer neutrals."""
        yield from self._wait_refreshes(NEUTRAL_SETTLE_REFRESHES)
        acc = [0] * board.N_ADC_CHANNELS
        for _ in range(NEUTRAL_AVERAGE_REFRESHES):
            yield from self._wait_refreshes(1)
            sums = self.adc.scaled_sums()
            acc = [wrapu32(a + s) for a, s in zip(acc, sums, strict=True)]
            yield costs.COST_STEP3_SENSORS
        self._set_neutral([div(a, NEUTRAL_AVERAGE_REFRESHES) for a in acc])

    def _set_neutral(self, neutral: list[int]) -> None:
        """Adopt new neutral sums; check their range and log them."""
        self.neutral = neutral
        fault = False
        for ch in (
            board.ADC_GYRO_ROLL,
            board.ADC_GYRO_PITCH,
            board.ADC_GYRO_YAW,
            board.ADC_ACC_X,
            board.ADC_ACC_Y,
            board.ADC_ACC_Z,
        ):
            if not NEUTRAL_MIN_SUM <= self.neutral[ch] <= NEUTRAL_MAX_SUM:
                fault = True
        self.calibration_fault = fault
        n = self.neutral
        self.mcu.log(
            "neutral (adc x12): gyro "
            f"{n[board.ADC_GYRO_ROLL]} {n[board.ADC_GYRO_PITCH]} {n[board.ADC_GYRO_YAW]}"
            f" acc {n[board.ADC_ACC_X]} {n[board.ADC_ACC_Y]} {n[board.ADC_ACC_Z]}"
            + (" WARNING: out of range" if fault else "")
        )

    def _calibration_step(self) -> int:
        """The calibration stick command, without blocking the loop: one refresh per frame.

        Same averaging as initialisation step 9 (skip 4 refreshes, average 32);
        returns the cycles of this frame's share.
        """
        r = self.adc.refreshes
        if not self._cal_active:
            self._cal_active = True
            self._cal_seen = r
            self._cal_n = 0
            self._cal_acc = [0] * board.N_ADC_CHANNELS
            return costs.COST_STEP3_SENSORS
        if r == self._cal_seen:
            return costs.COST_CHECK
        self._cal_seen = r
        self._cal_n += 1
        if self._cal_n > NEUTRAL_SETTLE_REFRESHES:
            sums = self.adc.scaled_sums()
            self._cal_acc = [wrapu32(a + s) for a, s in zip(self._cal_acc, sums, strict=True)]
        if self._cal_n >= NEUTRAL_SETTLE_REFRESHES + NEUTRAL_AVERAGE_REFRESHES:
            self._set_neutral([div(a, NEUTRAL_AVERAGE_REFRESHES) for a in self._cal_acc])
            self._cal_active = False
            self.modes.calibration_requested = False
        return costs.COST_STEP3_SENSORS

    def _battery_mv(self, battery_sum: int) -> int:
        return div(wrapu32(battery_sum * BATTERY_MV_NUM), BATTERY_MV_DEN)

    # --- the main program ------------------------------------------------------------
    def main_program(self) -> Generator[Any, None, None]:
        yield from self._init()
        m = self.mcu
        # frame_flag is set only by the TIMER3_COMPA handler: sleeping until that handler
        # returns is exactly `while not flag: yield SLEEP` (docs/mcu_interface.md), without
        # resuming this generator after each of the ~24,000 other handlers per second.
        frame_wait = m.wake_on("TIMER3_COMPA")
        # a tick that came during initialisation is stale: the first loop starts at the next
        # one, so that it has a whole frame (else it is counted as an overrun)
        self.frame_flag = False
        while True:
            while not self.frame_flag:
                yield frame_wait
            self.frame_flag = False
            self.loop_busy = True
            start_frame = self.frames
            start_tcnt = m.TCNT3
            m.cli()  # a uint32_t the TIMER3 handler writes: interrupts wait for the copy
            frame_isr_cycles = self.isr_cycles_frame
            yield costs.COST_LOAD_PERMILLE_CRITICAL
            m.sei()
            self.isr_load_permille = div(frame_isr_cycles * 1000, FRAME_CYCLES)
            # 1: serial input (and the EEPROM writer)
            cost = costs.COST_LOAD_PERMILLE - costs.COST_LOAD_PERMILLE_CRITICAL
            cost += self._serial_input()
            ee_cost, written = self.eeprom.service()
            if written:
                self.serial.settings_written()
            yield cost + ee_cost
            if self.reset_requested and not self.eeprom.write_done_pending:
                yield from self._software_reset()  # (after a pending EEPROM write)
            # 2: serial R/C
            yield self.rc.process(self.settings.rc_receiver)
            # 3: sensors (the copy of the ring sums with interrupts off, for its cycles)
            m.cli()
            sums = self.adc.copy_sums()
            yield costs.COST_STEP3_CRITICAL
            m.sei()
            self.sensor = [
                s - n if ch not in (board.ADC_PRESSURE, board.ADC_BATTERY) else s
                for ch, (s, n) in enumerate(zip(sums, self.neutral, strict=True))
            ]
            self.battery_mv = self._battery_mv(sums[board.ADC_BATTERY])
            yield costs.COST_STEP3_SENSORS - costs.COST_STEP3_CRITICAL
            if self.serial.imu_interval:
                yield self._imu_sample()
            # 4: modes
            st = self.settings
            rc_ok = self.rc.signal_ok(st.failsafe_timeout_ms)
            cost = self.modes.step(
                rc_ok,
                self.rc.throttle(st.ch_throttle) if rc_ok else 0,
                self.rc.stick(st.ch_yaw) if rc_ok else 0,
                self.battery_mv,
                self.cells,
                st,
            )
            self._vision_modes(self.rc.throttle(st.ch_throttle) if rc_ok else 0)
            hold = rc_ok and self.rc.stick(st.ch_pos_hold) > POS_HOLD_THRESHOLD
            if hold != self.position_hold:
                self.position_hold = hold
                self.serial.queue_position_hold(hold)
            self._update_indicators()
            if self.modes.calibration_requested:
                cost += self._calibration_step()
            yield cost
            # 5 + 6: estimation and control law
            yield self._law() + self.options.extra_main_cycles
            # 7: TWI (busy is read first, as the C step does; its TWCR write ends the step)
            twi_busy = self.motors.busy
            yield costs.COST_STEP7_TWI_BUSY if twi_busy else self._step7_cost
            self._twi_step(twi_busy)
            # 8: serial output
            cost, frame = self.serial.output(self.debug_payload, self.ftc_payload)
            yield cost
            if frame is not None:
                self.uart.queue_frame(frame)
            # accounting
            yield costs.COST_STEP_ACCOUNTING
            elapsed_ticks = (
                wrapu32(self.frames - start_frame) * (TIMER3_OCR + 1) + m.TCNT3 - start_tcnt
            )
            self.loop_us = div(elapsed_ticks * TIMER3_PRESCALER, CYCLES_PER_US)
            if self.loop_us > self.loop_max_us:
                self.loop_max_us = self.loop_us
            self.loops = wrapu32(self.loops + 1)
            self.loop_busy = False

    def _law(self) -> int:
        """Steps 5 and 6; returns their cycle cost and sets ``self.setpoints``."""
        mode = self.modes.mode
        if not self.law_linked:
            self.setpoints = [0] * 6
            if mode == modes.MODE_INHIBITED and self.motor_test_active:
                self.setpoints = list(self.motor_test)
            return costs.COST_STEP56_INHIBITED
        st = self.settings
        s = self.sensor
        v = self.vision
        pos_valid = v is not None and not self.vision_stale() and (v.flags & 1) != 0
        pos = v.position_mm if v is not None and pos_valid else _ZERO3
        target = v.target_mm if v is not None and pos_valid else _ZERO3
        running = mode in (modes.MODE_STARTING, modes.MODE_RUNNING)
        inputs = LawInputs(
            gyro_roll=sat16(s[board.ADC_GYRO_ROLL]),
            gyro_pitch=sat16(s[board.ADC_GYRO_PITCH]),
            gyro_yaw=sat16(s[board.ADC_GYRO_YAW]),
            acc_x=sat16(s[board.ADC_ACC_X]),
            acc_y=sat16(s[board.ADC_ACC_Y]),
            acc_z=sat16(s[board.ADC_ACC_Z]),
            pressure=clamp(s[board.ADC_PRESSURE], 0, 0xFFFF),
            pressure_ground=clamp(self.pressure_ground, 0, 0xFFFF),
            battery_mv=clamp(self.battery_mv, 0, 0xFFFF),
            stick_roll=self.rc.stick(st.ch_roll) if not self.modes.rc_lost else 0,
            stick_pitch=self.rc.stick(st.ch_pitch) if not self.modes.rc_lost else 0,
            stick_yaw=self.rc.stick(st.ch_yaw) if not self.modes.rc_lost else 0,
            stick_throttle=self._law_throttle(),
            alt_hold=1
            if self.modes.vision_fallback
            or self.modes.battery_limit
            or (not self.modes.rc_lost and self.rc.stick(st.ch_alt_hold) > POS_HOLD_THRESHOLD)
            else 0,
            motors_running=1 if running else 0,
            in_air=1 if self.modes.in_air else 0,
            pos_valid=1 if pos_valid else 0,
            pos_n_mm=pos[0],
            pos_e_mm=pos[1],
            pos_d_mm=pos[2],
            target_n_mm=target[0],
            target_e_mm=target[1],
            target_d_mm=self.modes.limit_target_d_mm(target[2]),
            transit_xy_mm_s=self.transit_xy_mm_s,
            transit_z_mm_s=self.transit_z_mm_s,
        )
        state = self.law_state
        # the gain table is a global of the law's module, shared by every Firmware in this
        # process (the AVR has one): installing ours before the step keeps two emulators in
        # one process from flying each other's gains; no cycles, on the AVR it stays in RAM
        if self.law_id == LAW_HEXAMAC:
            set_gains(self.law_gains)
            out, self.law_state = law_step(inputs, state)
        else:
            self.other_law_module.set_gains(self.law_gains)
            out, self.law_state = self.other_law_step(inputs, state)
        self.law_out = out
        if self.law_hook is not None:
            self.law_hook(inputs, state, out, self.law_state)
        ada_cost = 0
        if st.ada_controller:
            # the adaptive law (chapter 3): its mixer 3.42 flies from the next frame
            ftc = self.ftc
            rc_ok = not self.modes.rc_lost
            ch = st.ch_adaptive
            stick = self.rc.stick(ch) if rc_ok and ch <= 15 else 0
            self.law_state = ftc.step(
                (inputs.gyro_roll, inputs.gyro_pitch, inputs.gyro_yaw),
                inputs.acc_z,
                out,
                self.law_state,
                running,
                inputs.in_air != 0,
                (ch, rc_ok, stick),
                inputs.battery_mv,
            )
            self.adaptive_out = ftc.out
            if not running:
                ada_cost = costs.COST_STEP6_ADAPTIVE_DISARMED
            elif ftc.reversible_rotor:
                ada_cost = costs.COST_STEP6_ADAPTIVE_REVERSIBLE
            else:
                ada_cost = costs.COST_STEP6_ADAPTIVE
            if running:  # a non-factory parameter table takes the C's variable shifts
                ada_cost += ftc.extra_cycles
        else:
            self.adaptive_out = None
        if running:
            self.setpoints = [
                out.motor1,
                out.motor2,
                out.motor3,
                out.motor4,
                out.motor5,
                out.motor6,
            ]
            rev = self.ftc.reverse if st.ada_controller else None
            if rev is not None:  # the reversible rotor, signed (NOT THE HARDWARE)
                self.setpoints[rev[0] - 1] = rev[1]
                self.marker_motor = rev[0] - 1
                self.marker = DIRECTION_REVERSE if rev[2] else DIRECTION_FORWARD
            elif self.marker_motor != NO_MARKER:
                self.marker = DIRECTION_FORWARD
        elif mode == modes.MODE_INHIBITED and self.motor_test_active:
            self.setpoints = list(self.motor_test)
        else:
            self.setpoints = [0] * 6
        if not running and self.marker_motor != NO_MARKER:
            # stopped: forward again (the controller holds a marker until the next one)
            self.marker = DIRECTION_FORWARD
        if self.law_id == LAW_HEXAMAC:
            law_cost = costs.COST_STEP6_LAW
        else:
            law_cost = costs.LAW_STEP_COSTS[self.law_id]
        return costs.COST_STEP5_ESTIMATE + law_cost + ada_cost

    def _law_throttle(self) -> int:
        """The throttle the law gets: 0 after a vision or battery-limit touchdown (motors
        idle), the altitude hold's mid stick (or its sink) in the vision fallback, at most
        the sink under the battery limit, else the modes'."""
        mo = self.modes
        if mo.vision_landed or mo.limit_landed:
            return 0
        if mo.vision_fallback:
            return modes.FALLBACK_SINK_THROTTLE if mo.fallback_sinking else LC.THROTTLE_MID
        if mo.battery_limit:  # altitude hold, sinking (or the pilot's faster descent)
            return min(mo.throttle, modes.FALLBACK_SINK_THROTTLE)
        return mo.throttle

    def _twi_step(self, busy: bool) -> None:
        """Step 7: report the last round, then start the next (setpoints or a parameter write).

        ``busy``: the round in progress when the step began (then the step only counts it).
        """
        mo = self.motors
        if busy:
            mo.skipped = wrapu16(mo.skipped + 1)
            return
        self._param_round_done()
        new = mo.update_missing()
        if new:
            names = " ".join(str(i + 1) for i in range(6) if new & (1 << i))
            self.mcu.log(f"WARNING: BL-Ctrl stopped answering: {names}")
        req = self.param_pending
        if req is not None and self.param_phase == PARAM_READING:
            # the read back after a write: this frame's round (the motors are off)
            mo.start_param_read(req.motor)
            return
        if req is not None and self.modes.motors_off:
            if req.kind == mk_serial.REQ_BLCTRL_READ:
                mo.start_param_read(req.motor)
                self.param_phase = PARAM_READING
            else:
                p = req.params
                mo.start_params(req.motor, param_block(p[1], p[2], p[3], p[4]))
                self.param_phase = PARAM_WRITING
            return
        mo.start_setpoints(self.setpoints, self.marker_motor, self.marker)

    def _param_round_done(self) -> None:
        """Step 7, after a parameter round: a finished write goes on to its read back
        (``param_phase`` -> ``PARAM_READING``, the read starts below in this step); a
        finished read (or a write the BL-Ctrl did not acknowledge) is answered with 'W'."""
        req = self.param_pending
        phase = self.param_phase
        if req is None or phase == PARAM_IDLE:
            return
        mo = self.motors
        if phase == PARAM_WRITING:
            if mo.param_result == 0:
                self.param_phase = PARAM_READING
                return
            result = mk_serial.BLCTRL_NACK
            params = req.params
        elif mo.param_result != 0:
            result = mk_serial.BLCTRL_NACK
            params = req.params
        elif not mo.param_read_ok:
            result = mk_serial.BLCTRL_CHECKSUM
            params = req.params
        else:
            params = bytes([req.motor, *mo.params_read])
            written = req.kind == mk_serial.REQ_BLCTRL_PARAMS
            result = (
                mk_serial.BLCTRL_MISMATCH
                if written and params != req.params
                else mk_serial.BLCTRL_OK
            )
        self.param_pending = None
        self.param_phase = PARAM_IDLE
        self.serial.answer_blctrl(result, params)

    def _update_indicators(self) -> None:
        ind = self.indicators
        mo = self.modes
        mode = mo.mode
        if mode == modes.MODE_CALIBRATING:
            ind.green = indicators.PATTERN_1HZ
        elif mode == modes.MODE_INHIBITED:
            ind.green = indicators.PATTERN_ON
        else:
            ind.green = indicators.PATTERN_2HZ
        warn = (
            self.eeprom_defaults
            or self.motors.missing
            or mo.rc_lost
            or not self.pressure_ok
            or self.calibration_fault
        )
        if mo.failsafe or mo.low_battery:
            ind.red = indicators.PATTERN_4HZ
        else:
            ind.red = indicators.PATTERN_ON if warn else indicators.PATTERN_OFF
        if mo.failsafe:
            ind.buzzer = indicators.PATTERN_4HZ
        elif mo.low_battery:
            ind.buzzer = indicators.PATTERN_TWO_BEEPS
        else:
            ind.buzzer = indicators.PATTERN_OFF

    def _software_reset(self) -> Generator[Any, None, None]:
        """'R': watchdog with the shortest timeout (16 ms), then wait for it."""
        m = self.mcu
        m.log("reset requested over serial: watchdog reset")
        m.cli()
        m.WDTCSR = bv(WDCE) | bv(WDE)
        m.WDTCSR = bv(WDE)
        while True:
            yield 1000


def entry(mcu: Any, options: BuildOptions | None = None) -> Firmware:
    """The reset vector: build the firmware state and start its main program."""
    fw = Firmware(mcu, options)
    mcu.run_main(fw.main_program())
    return fw

"""The firmware on the emulated board (in-memory serial): boot, serial commands, TWI, R/C, overload.

Every test drives a fresh ``emulator.testbed.rig.Rig`` through its USART0 exactly as a
ground station would (bytes in, bytes out) and reads results from the serial
answers and the emulator log; the firmware's globals are consulted only where
the behaviour has no other observable (LED pins, counters also in DebugOut).
"""

from __future__ import annotations

import random

import pytest

from emulator.testbed.rig import F_CPU, Rig
from firmware import debug, eeprom, main, modes
from protocol.framing import FrameDecoder
from protocol.messages import SETTINGS_DEFAULTS, build_frame, parse_frame

BOOT_S = 0.8
"""Initialisation ends at about 0.66 s emulated (most of it pressure calibration)."""


class Client:
    """A ground station on the rig's USART0: sends frames, collects decoded answers."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.dec = FrameDecoder()
        self.frames: list[tuple[float, object]] = []
        self.raw = bytearray()
        rig.on_usart0_tx(self._byte)

    def _byte(self, b: int) -> None:
        self.raw.append(b)
        for f in self.dec.feed(bytes((b,))):
            self.frames.append((self.rig.time_s, parse_frame(f)))

    def send(self, cmd: str, **fields: object) -> None:
        self.rig.usart0_write(build_frame(cmd, fields or None, address=1))

    def wait(self, cmd: str, timeout_s: float = 0.5) -> object:
        """Run until a frame ``cmd`` arrives after now; return its message."""
        n0 = len(self.frames)
        end = self.rig.time_s + timeout_s
        while self.rig.time_s < end:
            self.rig.run_for(0.005)
            for _, msg in self.frames[n0:]:
                if msg.command == cmd:
                    return msg
        raise AssertionError(f"no '{cmd}' answer within {timeout_s} s")

    def count(self, cmd: str, t0: float = 0.0, t1: float = 1e9) -> int:
        return sum(1 for t, m in self.frames if m.command == cmd and t0 <= t < t1)


def booted(**kw: object) -> tuple[Rig, Client]:
    rig = Rig(seed=kw.pop("seed", 3), **kw)
    c = Client(rig)
    rig.run_until(BOOT_S)
    return rig, c


def log_after(rig: Rig, text: str) -> list[tuple[float, str]]:
    return [(t, s) for t, s in rig.log_lines() if text in s]


# --- boot ---------------------------------------------------------------------
def test_boot_runs_the_eleven_steps_in_order_within_a_second():
    rig, _ = booted()
    steps = [(t, s) for t, s in rig.log_lines() if s.startswith("init ") and "/11" in s]
    assert [s.split(":")[0] for _, s in steps] == [f"init {n}/11" for n in range(1, 12)]
    times = [t for t, _ in steps]
    assert times == sorted(times)
    done = log_after(rig, "init done")
    assert done and done[0][0] < 0.75
    # neutral averaging takes at least its 36 ring refreshes; pressure search its settling waits
    t = dict((s.split(":")[0], t) for t, s in steps)
    assert t["init 10/11"] - t["init 9/11"] >= 36 / 160
    assert t["init 11/11"] - t["init 10/11"] >= 18 * main.PRESSURE_SETTLE_MS / 1000


def test_leds_show_each_initialisation_step_then_ready():
    rig = Rig(seed=3)
    changes: list[tuple[float, str, bool]] = []
    rig.board.on_indicator = lambda name, on, cycle: changes.append((cycle / F_CPU, name, on))
    rig.run_until(0.1)
    assert rig.board.led_red  # red on while initialising
    rig.run_until(BOOT_S + 1.0)
    done = log_after(rig, "init done")[0][0]
    green = [(t, on) for t, name, on in changes if name == "led_green" and t <= done]
    # one toggle per step: 2..11 (step 1 switched it on before the board listened)
    assert [on for _, on in green] == [n % 2 == 1 for n in range(2, 12)]
    assert rig.board.led_green and rig.board.led_red  # ready; red: blank EEPROM warning
    beeps = [t for t, name, on in changes if name == "buzzer" and on and t > done]
    assert len(beeps) == 3  # three beeps (one slot on, one off): factory defaults loaded
    assert beeps[-1] - beeps[0] == pytest.approx(4 * 16 / 128, abs=0.01)


def test_boot_finds_six_motors_and_the_pressure_range():
    rig, c = booted()
    assert log_after(rig, "BL-Ctrl answering: 1 2 3 4 5 6")
    assert log_after(rig, "pressure bias coarse")
    assert log_after(rig, "battery") and "4 cells" in log_after(rig, "battery")[0][1]
    c.send("v")
    v = c.wait("V")
    assert v.hardware_error[0] == 0  # no BL-Ctrl missing
    assert v.hardware_error[1] & 1  # blank EEPROM -> defaults


def test_missing_blctrl_is_reported_at_boot():
    rig, c = booted(blctrl_present=(True, True, False, True, True, True))
    assert log_after(rig, "BL-Ctrl not answering: 3")
    c.send("v")
    assert c.wait("V").hardware_error[0] == 0b000100


# --- EEPROM -------------------------------------------------------------------
def _settings(**changes: int) -> dict[str, int]:
    return dict(SETTINGS_DEFAULTS, **changes)


def test_settings_survive_a_restart(tmp_path):
    path = tmp_path / "fc.eep"
    rig, c = booted(eeprom_path=path)
    assert log_after(rig, "WARNING: no settings")
    c.send("s", **_settings(failsafe_timeout_ms=1234))
    ans = c.wait("S", 1.0)
    assert ans.result == 0 and ans.field == 255
    del rig, c
    rig2, c2 = booted(eeprom_path=path)
    assert log_after(rig2, "settings ok (CRC verified)")
    assert not log_after(rig2, "WARNING: no settings")
    c2.send("q", index=0)
    assert c2.wait("Q").failsafe_timeout_ms == 1234


def test_corrupt_eeprom_falls_back_to_defaults_with_a_warning(tmp_path):
    path = tmp_path / "fc.eep"
    img = bytearray(b"\xff" * 4096)
    good = eeprom.make_image(eeprom.Settings(_settings(failsafe_timeout_ms=999)))
    img[: len(good)] = good
    img[4] ^= 0x01  # one flipped bit
    path.write_bytes(bytes(img))
    rig, c = booted(eeprom_path=path)
    assert log_after(rig, "WARNING: settings CRC mismatch; factory defaults loaded")
    c.send("q", index=0)
    assert c.wait("Q").failsafe_timeout_ms == SETTINGS_DEFAULTS["failsafe_timeout_ms"]
    c.send("v")
    assert c.wait("V").hardware_error[1] & 1


def test_settings_write_out_of_range_is_refused_with_its_reason():
    rig, c = booted()
    c.send("s", **_settings(motor_idle_setpoint=200))
    ans = c.wait("S")
    assert ans.result == 1
    assert ans.field == eeprom.SETTINGS_FIELDS.index("motor_idle_setpoint")
    assert ans.reason == "out of range 1..60"
    c.send("q", index=0)
    assert c.wait("Q").motor_idle_setpoint == SETTINGS_DEFAULTS["motor_idle_setpoint"]


# --- serial commands ------------------------------------------------------------
def test_version_and_all_32_labels():
    rig, c = booted()
    c.send("v")
    v = c.wait("V")
    assert (v.sw_major, v.sw_minor) == (0, 1)
    labels = []
    for i in range(32):
        c.send("a", index=i)
        a = c.wait("A")
        assert a.index == i
        labels.append(a.label)
    assert labels == list(debug.LABELS)
    assert len(set(labels)) == 32


def test_debug_interval_10_gives_10_frames_per_second_and_lapses_after_4_s():
    rig, c = booted()
    t0 = rig.time_s
    c.send("d", interval=10)
    rig.run_until(t0 + 3.0)
    n = c.count("D", t0 + 1.0, t0 + 3.0)
    assert 19 <= n <= 21
    rig.run_until(t0 + 5.0)
    last = max(t for t, m in c.frames if m.command == "D")
    assert 3.85 <= last - t0 <= 4.05
    assert log_after(rig, "debug subscription lapsed")


def test_debug_interval_1_is_limited_by_the_line_rate():
    rig, c = booted()
    t0 = rig.time_s
    c.send("d", interval=1)
    rig.run_until(t0 + 2.0)
    n = c.count("D", t0 + 1.0, t0 + 2.0)
    # 94 bytes per frame at 58,140 baud (5,814 bytes/s): 61.9 frames/s
    assert 60 <= n <= 62


def test_debug_stream_carries_cpu_accounting():
    rig, c = booted()
    c.send("d", interval=10)
    c.wait("D")
    d = c.wait("D")
    a = dict(zip(debug.LABELS, d.analog, strict=True))
    assert 0 < a["Loop us"] <= a["LoopMax us"] < 7812
    assert a["Overruns"] == 0
    assert 20 <= a["IsrLoad permil"] <= 400
    assert 15000 < a["Battery mV"] < 17000
    assert d.status[0] == modes.MODE_INHIBITED


def test_garbage_and_corrupted_frames_are_dropped_counted_and_harmless():
    rig, c = booted()
    rig.run_for(0.5)
    before = rig.fw.loop_max_us
    good = build_frame("v", address=1)
    bad_chk = good[:-2] + bytes([good[-2] ^ 1]) + b"\r"
    overlong = b"#a" + b"v" + b"=" * 200 + b"\r"
    rig.usart0_write(b"\x00\xffhello world" + bad_chk + overlong + b"#ab" + good[:5])
    rig.run_for(0.5)
    assert c.count("V") == 0  # nothing acted on
    errs = rig.fw.serial.errors()
    assert errs >= 4  # garbage bytes, checksum, over-long, truncated
    assert rig.fw.uart.overlong == 1 and rig.fw.serial.checksum_errors == 1
    assert rig.fw.overruns == 0 and rig.fw.loop_max_us < before + 1500
    c.send("v")
    assert c.wait("V")  # still answering


def test_motor_test_only_while_disarmed_and_reset_only_while_motors_off():
    rig, c = booted()
    c.send("t", setpoint=[10, 20, 30, 40, 50, 60])
    rig.run_for(0.05)
    assert [b.setpoint for b in rig.blctrl] == [10, 20, 30, 40, 50, 60]
    rig.run_for(0.6)  # held 500 ms after the last 't'
    assert [b.setpoint for b in rig.blctrl] == [0] * 6
    # arm (S.Bus sticks: throttle low, yaw full left for 1 s)
    rig.set_rc_channels([0, 0, -1000, -1000])
    rig.run_for(1.7)
    assert rig.fw.modes.mode == modes.MODE_RUNNING
    invalid = rig.fw.serial.invalid
    c.send("t", setpoint=[50] * 6)
    c.send("R")
    rig.run_for(0.1)
    assert rig.fw.serial.invalid == invalid + 2
    assert rig.mcu.stats.resets == 0
    assert not rig.fw.motor_test_active
    assert [b.setpoint for b in rig.blctrl] != [50] * 6


def test_reset_command_reboots_through_the_watchdog_while_motors_off():
    rig, c = booted()
    c.send("R")
    # (after the defaults are written back to the blank EEPROM: 66 bytes, one a frame,
    # about 0.52 s from step 4 of the boot)
    rig.run_for(0.5)
    assert rig.mcu.stats.resets == 1
    assert log_after(rig, "reset cause: watchdog")
    rig.run_for(1.0)
    assert log_after(rig, "init done")[-1][0] > 0.9
    c.send("v")
    assert c.wait("V")


def test_blctrl_parameters_are_forwarded_while_motors_off():
    rig, c = booted()
    c.send("w", motor=2, current_limit_a=30, temperature_limit_c=80, max_setpoint=200, bitconfig=0)
    ans = c.wait("W")
    assert ans.result == 0 and ans.params.motor == 2 and ans.params.max_setpoint == 200
    rig.run_for(0.05)
    assert rig.blctrl[2].param_writes == 1
    assert rig.fw.motors.max_setpoint[2] == 200  # the BL-Ctrl now reports its new limit
    assert rig.fw.motors.max_setpoint[1] == 255
    c.send("w", motor=7, current_limit_a=30, temperature_limit_c=80, max_setpoint=200, bitconfig=0)
    assert c.wait("W").result == 4  # invalid


def test_blctrl_parameters_are_read_back_from_the_controller_not_echoed():
    rig, c = booted()
    c.send("w", motor=1, current_limit_a=25, temperature_limit_c=70, max_setpoint=180, bitconfig=0)
    ans = c.wait("W")
    assert ans.result == 0  # written, then read back equal
    assert rig.blctrl[1].param_reads == 1
    assert (ans.params.current_limit_a, ans.params.max_setpoint) == (25, 180)
    # what the 'u' answer carries comes over TWI from the BL-Ctrl: change it there
    rig.blctrl[1].current_limit_a = 12
    rig.blctrl[1].max_setpoint = 99
    c.send("u", motor=1)
    ans = c.wait("W")
    assert ans.result == 0 and ans.params.motor == 1
    assert (ans.params.current_limit_a, ans.params.temperature_limit_c) == (12, 70)
    assert ans.params.max_setpoint == 99 and rig.blctrl[1].param_reads == 2
    # the telemetry rounds go on afterwards (the limit reported is the new maximum)
    rig.run_for(0.05)
    assert rig.fw.motors.max_setpoint[1] == 99
    c.send("u", motor=6)
    assert c.wait("W").result == 4  # invalid


# --- TWI ----------------------------------------------------------------------
def test_blctrl_that_stops_answering_is_reported_within_two_frames():
    rig, c = booted()
    t_fail = rig.time_s + 0.3
    rig.blctrl[4].nack_from_cycle = round(t_fail * F_CPU)
    rig.run_until(t_fail + 0.1)
    rep = log_after(rig, "BL-Ctrl stopped answering: 5")
    assert rep
    assert rep[0][0] - t_fail <= 2 * main.FRAME_CYCLES / F_CPU
    c.send("v")
    assert c.wait("V").hardware_error[0] == 0b010000


# --- R/C ------------------------------------------------------------------------
def _ppm_eeprom(tmp_path):
    path = tmp_path / "ppm.eep"
    img = bytearray(b"\xff" * 4096)
    good = eeprom.make_image(eeprom.Settings(_settings(rc_receiver=0)))
    img[: len(good)] = good
    path.write_bytes(bytes(img))
    return path


@pytest.mark.parametrize("receiver", ["sbus", "ppm"])
def test_stick_arming_and_rc_loss_failsafe(receiver, tmp_path):
    kw = {"rc_receiver": receiver}
    if receiver == "ppm":
        kw["eeprom_path"] = _ppm_eeprom(tmp_path)
    rig, c = booted(**kw)
    assert log_after(rig, "R/C receiver: " + ("S.Bus" if receiver == "sbus" else "PPM"))
    rig.run_for(0.2)
    assert not rig.fw.modes.rc_lost
    rig.set_rc_channels([0, 0, -1000, -1000])  # throttle closed, yaw full left
    rig.run_for(0.8)
    assert rig.fw.modes.mode == modes.MODE_INHIBITED  # not held long enough yet
    rig.run_for(0.9)
    assert rig.fw.modes.mode in (modes.MODE_STARTING, modes.MODE_RUNNING)
    rig.set_rc_channels([0, 0, -1000, 0])
    rig.run_for(0.6)
    assert rig.fw.modes.mode == modes.MODE_RUNNING
    rig.set_rc_signal(False)
    rig.run_for(0.7)  # failsafe timeout 500 ms; on the ground the motors stop at once
    assert rig.fw.modes.rc_lost
    assert rig.fw.modes.mode in (modes.MODE_STOPPING, modes.MODE_INHIBITED)
    c.send("d", interval=5)
    d = c.wait("D")
    assert d.status[1] & debug.FLAG_RC_LOST


# --- overload and determinism ---------------------------------------------------------
def test_forced_main_loop_overload_is_counted_as_overruns():
    rig = Rig(seed=3, options=main.BuildOptions(extra_main_cycles=200_000))
    rig.run_until(BOOT_S)
    loops0, over0 = rig.fw.loops, rig.fw.overruns
    rig.run_for(1.0)
    loops, over = rig.fw.loops - loops0, rig.fw.overruns - over0
    assert 60 <= loops <= 100  # each loop now takes ~1.3 frames
    assert over >= loops - 2
    assert rig.fw.loop_max_us * main.CYCLES_PER_US > main.FRAME_CYCLES


def test_same_seed_gives_the_same_serial_bytes():
    def run(seed: int) -> bytes:
        rig, c = booted(seed=seed)
        c.send("d", interval=2)
        rig.run_for(1.0)
        return bytes(c.raw)

    a, b = run(7), run(7)
    assert len(a) > 3000 and a == b
    assert run(8) != a


def test_twi_bus_error_is_counted_and_the_next_round_recovers():
    rig, c = booted()
    fired = []

    def glitch(_seq: int) -> None:
        if rig.fw.motors.busy:
            rig.mcu.twi.bus_error()
            fired.append(rig.time_s)
        else:
            rig.mcu.schedule(rig.mcu.cycles + 500, glitch)

    rig.mcu.schedule(rig.mcu.cycles + 1000, glitch)
    rounds = rig.fw.motors.rounds
    rig.run_for(0.1)
    assert fired and rig.fw.motors.bus_errors == 1
    assert rig.fw.motors.rounds > rounds + 5  # later rounds complete
    assert rig.fw.motors.answered == 0x3F and rig.fw.motors.missing == 0
    c.send("d", interval=5)
    d = c.wait("D")
    assert dict(zip(debug.LABELS, d.analog, strict=True))["TwiErrors"] >= 1


def test_law_steps_are_reported_to_the_rig_hook_once_per_frame():
    rig, _ = booted()
    calls = []
    rig.on_law_step = lambda cycle, i, s, o, s2: calls.append((cycle, i, o))
    rig.run_for(0.5)
    assert rig.fw.law_linked, "the default build links the control law"
    assert 62 <= len(calls) <= 66
    cycles = [c for c, _, _ in calls]
    assert all(b > a for a, b in zip(cycles, cycles[1:], strict=False))
    assert all(i.motors_running == 0 for _, i, _ in calls)


def test_vision_estimate_is_answered_with_status_and_hold_switch_sends_h():
    rig, c = booted()
    c.send(
        "b",
        sequence=1,
        flags=1,
        position_mm=[100, -200, -50],
        velocity_mm_s=[0, 0, 0],
        attitude_cdeg=[0, 0, 0],
        target_mm=[0, 0, -1000],
        age_ms=0,
    )
    e = c.wait("E")
    assert e.mode == modes.MODE_INHIBITED and not e.requests & 2  # estimate fresh
    assert rig.fw.vision.position_mm[1] == -200
    ch = [0, 0, -1000, 0, -1000, 1000]  # position-hold switch (channel 5) on
    rig.set_rc_channels(ch)
    h = c.wait("H")
    assert h.hold == 1
    rig.set_rc_channels(ch[:5] + [-1000])
    assert c.wait("H").hold == 0


def test_calibration_stick_command_measures_the_neutrals_again():
    rig, c = booted()
    before = list(rig.fw.neutral)
    c.send("d", interval=10)
    # the roll gyro's offset drifts by 3 deg/s (as with temperature) before the command:
    # the new neutral must follow it (the plant's sensor noise is below an ADC count
    # here, so an unchanged sensor may give the very same average twice)
    rig.plant.sensors.gyro_bias_x_deg_s += 3.0
    rig.set_rc_channels([0, 0, 1000, -1000])  # throttle full, yaw full left
    rig.run_for(1.2)
    assert rig.fw.modes.mode == modes.MODE_CALIBRATING
    rig.set_rc_channels([0, 0, -1000, 0])
    rig.run_for(0.5)
    assert rig.fw.modes.mode == modes.MODE_INHIBITED
    assert len(log_after(rig, "neutral (adc x12)")) == 2
    assert rig.fw.overruns == 0  # calibrating does not stall the loop
    during = [t for t, m in c.frames if m.command == "D" and m.status[0] == modes.MODE_CALIBRATING]
    assert len(during) >= 2  # the debug stream went on while calibrating
    six = (1, 2, 0, 7, 6, 5)  # gyro roll, pitch, yaw, acc x, y, z (ADC channels)
    new = [rig.fw.neutral[ch] for ch in six]
    old = [before[ch] for ch in six]
    assert new[0] != old[0]  # the roll gyro's neutral followed its drift
    assert all(abs(a - b) < 12 * 3 for a, b in zip(new[1:], old[1:], strict=True))


def test_sbus_byte_with_a_parity_error_voids_only_its_frame():
    rig, _ = booted()
    rc = rig.fw.rc
    frames0, errors0 = rc.sbus_frames, rc.sbus_errors
    rig.board.sbus.corrupt_parity_next = 1
    rig.run_for(0.14)  # ten S.Bus frame periods
    assert rc.sbus_errors == errors0 + 1
    assert 8 <= rc.sbus_frames - frames0 <= 10
    assert not rig.fw.modes.rc_lost


def test_a_second_of_random_bytes_at_line_rate_changes_nothing_but_the_counters():
    rig, c = booted()
    rig.run_for(0.3)
    worst = rig.fw.loop_max_us
    mode = rig.fw.modes.mode
    noise = bytes(random.Random(11).randrange(256) for _ in range(5800))
    rig.usart0_write(noise)  # back to back: one second of line time
    rig.run_for(1.1)
    assert rig.fw.serial.errors() > 100
    assert rig.fw.overruns == 0
    assert rig.fw.loop_max_us < worst + 2000  # the loop's timing is not disturbed
    assert rig.fw.modes.mode == mode and c.count("D") == 0
    assert [b.setpoint for b in rig.blctrl] == [0] * 6
    c.send("v")
    assert c.wait("V")


def test_ppm_period_out_of_range_is_counted_and_its_frame_not_used():
    rig, _ = booted()  # S.Bus board: the ICP1 pin is free to drive by hand
    m = rig.mcu
    rc = rig.fw.rc
    per_us = F_CPU // 1_000_000

    def train(t0: int, widths_us: list[int]) -> int:
        t = t0
        for w in [*widths_us, 0]:
            m.schedule(t, lambda _s: m.timer1.set_icp(0))
            m.schedule(t + 400 * per_us, lambda _s: m.timer1.set_icp(1))
            t += w * per_us
        return t

    t = m.cycles + 1000
    t = train(t, [1500] * 8) + 10_000 * per_us  # a good frame, then the sync gap
    t = train(t, [1500, 1500, 2600, 1500, 1500, 1500, 1500, 1500]) + 10_000 * per_us
    t = train(t, [1500] * 8) + 10_000 * per_us
    train(t, [])  # the edge after the sync gap completes the last frame
    frames0, errors0 = rc.ppm_frames, rc.ppm_errors
    rig.run_for(0.1)
    assert rc.ppm_errors == errors0 + 1  # the 2.6 ms period
    assert rc.ppm_frames == frames0 + 2  # the first and last frames only


def test_low_battery_raises_the_warning_flag_and_the_beeper():
    rig, c = booted()
    assert not rig.fw.modes.low_battery
    rig.plant.battery.soc = 0.02  # nearly empty: below 4 x 3.4 V
    rig.run_for(1.5)
    assert rig.fw.battery_mv < 4 * SETTINGS_DEFAULTS["low_battery_mv_per_cell"]
    assert rig.fw.modes.low_battery
    c.send("d", interval=5)
    d = c.wait("D")
    assert d.status[1] & debug.FLAG_LOW_BATTERY
    c.send("v")
    assert c.wait("V").hardware_error[1] & 16
    beeps = []
    rig.board.on_indicator = lambda name, on, cyc: beeps.append(name) if on else None
    rig.run_for(1.0)
    assert beeps.count("buzzer") >= 2  # two short beeps a second

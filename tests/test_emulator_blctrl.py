"""The BL-Ctrl's motor command: the received setpoint bounded by the controller's own limit,
and 0 after its command timeout (``emulator/devices/blctrl.py``).

Why limited: the BL-Ctrl firmware bounds the PWM it writes by its own limits (current,
temperature, the parameter block's maximum setpoint), so the motor never runs above the
maximum command the controller reports. Why a timeout: the firmware counts down a
500-tick (1.024 ms) counter reloaded at every byte it receives and stops the motor when it
reaches 0, i.e. 512 ms (10,240,000 FlightCtrl cycles) after the last command.
"""

from __future__ import annotations

from emulator.chip.mcu import Mcu
from emulator.devices.blctrl import COMMAND_TIMEOUT_CYCLES, BlCtrl
from emulator.devices.board import FlightCtrlBoard
from emulator.testbed.rig import F_CPU, Rig
from firmware import main
from protocol.messages import build_frame

FRAME = main.FRAME_CYCLES
"""The FlightCtrl writes each BL-Ctrl once per frame (7.8125 ms)."""


def _write(dev: BlCtrl, data: list[int], cycle: int) -> list[bool]:
    """One write transfer to ``dev`` (SLA+W, the bytes, STOP) at ``cycle``."""
    assert dev.twi_address(False, cycle)
    acks = [dev.twi_write(b, cycle) for b in data]
    dev.twi_stop(cycle)
    return acks


def _block(max_setpoint: int, setpoint: int = 0) -> list[int]:
    vals = [30, 80, max_setpoint, 0]
    return [setpoint, 0xC5, *vals, sum(vals) & 0xFF]


def test_the_timeout_is_500_ticks_of_1_024_ms_in_flightctrl_cycles():
    # 500 ticks x (4 overflows x 256 counts x prescaler 8) cycles of the BL-Ctrl's 8 MHz clock
    assert 500 * 4 * 256 * 8 * F_CPU // 8_000_000 == COMMAND_TIMEOUT_CYCLES == 10_240_000
    assert COMMAND_TIMEOUT_CYCLES > 65 * FRAME  # 65 frames of commands may go missing


def test_setpoint_above_the_limit_reaches_the_motor_limited():
    seen: list[tuple[int, int]] = []
    dev = BlCtrl(1, max_command=200, on_setpoint=lambda i, v, c: seen.append((i, v)))
    _write(dev, [250], 0)
    assert dev.setpoint == 250  # the byte the FlightCtrl sent
    assert dev.command == 200 and seen == [(1, 200)]  # what the motor runs on
    _write(dev, [150], 10)
    assert seen[-1] == (1, 150)  # below the limit: passed as it is
    # the parameter block's maximum setpoint is a limit too, and the tighter one wins
    assert all(_write(dev, _block(max_setpoint=100), 20))
    _write(dev, [180], 30)
    assert seen[-1] == (1, 100) and dev.limit() == 100
    # and the telemetry reports the bound the motor sees
    assert dev.twi_address(True, 40)
    assert [dev.twi_read(True, 40) for _ in range(3)][1] == 100


def test_a_parameter_block_lowering_the_limit_applies_to_the_running_command_at_once():
    seen: list[int] = []
    dev = BlCtrl(0, on_setpoint=lambda i, v, c: seen.append(v))
    assert all(_write(dev, _block(max_setpoint=90, setpoint=200), 0))
    assert seen == [200, 90] and dev.command == 90


def _board_device(seen: list[tuple[int, int]]) -> tuple[Mcu, BlCtrl]:
    m = Mcu()
    board = FlightCtrlBoard(m)
    dev = board.motors[2]
    dev.on_setpoint = lambda i, v, c: seen.append((c, v))
    return m, dev


def _commands(m: Mcu, dev: BlCtrl, value: int, first: int, n: int) -> int:
    """Schedule ``n`` setpoint writes one frame apart from cycle ``first``; returns the last
    write's cycle."""
    for k in range(n):
        m.schedule(first + k * FRAME, lambda _s: _write(dev, [value], m.cycles))
    return first + (n - 1) * FRAME


def test_motor_stops_at_the_command_timeout_and_not_before_then_follows_again():
    seen: list[tuple[int, int]] = []
    m, dev = _board_device(seen)
    last = _commands(m, dev, 150, 1000, 20)
    m.run_until(last + COMMAND_TIMEOUT_CYCLES - 1)
    assert seen[-1] == (last, 150) and dev.command == 150 and dev.timeouts == 0
    assert dev.command_at(last + COMMAND_TIMEOUT_CYCLES - 1) == 150
    m.run_until(last + COMMAND_TIMEOUT_CYCLES)
    assert seen[-1] == (last + COMMAND_TIMEOUT_CYCLES, 0)  # stopped exactly at the timeout
    assert dev.command == 0 and dev.timeouts == 1 and dev.setpoint == 150
    assert dev.command_at(m.cycles) == 0
    m.run_until(m.cycles + 3 * COMMAND_TIMEOUT_CYCLES)
    assert len(seen) == 21  # stopped once; nothing more while no command comes
    resume = m.cycles + 5
    _commands(m, dev, 120, resume, 3)
    m.run_until(resume)
    assert seen[-1] == (resume, 120) and dev.command == 120  # runs again at once


def test_a_command_just_inside_the_timeout_keeps_the_motor_running():
    seen: list[tuple[int, int]] = []
    m, dev = _board_device(seen)
    first = _commands(m, dev, 90, 1000, 1)
    second = _commands(m, dev, 95, first + COMMAND_TIMEOUT_CYCLES - 1, 1)
    m.run_until(second + COMMAND_TIMEOUT_CYCLES - 1)
    assert [v for _, v in seen] == [90, 95] and dev.timeouts == 0
    m.run_until(second + COMMAND_TIMEOUT_CYCLES)
    assert seen[-1] == (second + COMMAND_TIMEOUT_CYCLES, 0)


def test_a_stopped_motor_does_not_time_out_again():
    seen: list[tuple[int, int]] = []
    m, dev = _board_device(seen)
    _commands(m, dev, 0, 1000, 5)
    m.run_until(2 * COMMAND_TIMEOUT_CYCLES)
    assert [v for _, v in seen] == [0] * 5 and dev.timeouts == 0


def test_blctrl_cut_off_the_bus_stops_its_motor_after_the_timeout_and_runs_again_on_return():
    """The firmware's motor test drives all six at 100 (resent every 0.2 s, it holds 0.5 s);
    BL-Ctrl 3's wire breaks: its commands stop arriving, the plant's motor 3 keeps 100 for
    512 ms after the last byte it took, then stops; the others run on. Reconnected, it
    follows the firmware again within a frame."""
    rig = Rig(seed=3)
    rig.run_until(0.8)  # initialisation done

    def motor_test() -> None:
        rig.usart0_write(build_frame("t", {"setpoint": [100] * 6}, address=1))

    def run_to(cycle: int) -> None:
        while rig.cycles < cycle:
            motor_test()
            rig.mcu.run_until(min(cycle, rig.cycles + round(0.2 * F_CPU)))

    run_to(rig.cycles + round(0.05 * F_CPU))
    assert rig.setpoints == [100] * 6
    dev = rig.blctrl[2]
    dev.answering = False
    last = dev.last_command_cycle
    run_to(last + COMMAND_TIMEOUT_CYCLES - 1)
    assert rig.setpoints == [100] * 6
    run_to(last + COMMAND_TIMEOUT_CYCLES)
    assert rig.setpoints == [100, 100, 0, 100, 100, 100] and dev.timeouts == 1
    assert rig.fw.motors.missing == 1 << 2  # the firmware sees it gone meanwhile
    dev.answering = True
    run_to(rig.cycles + 2 * FRAME)
    assert rig.setpoints == [100] * 6 and dev.command == 100

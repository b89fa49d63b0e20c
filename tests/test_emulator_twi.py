"""TWI master: byte time from TWBR / TWPS and the exact status-code sequences for a
present and an absent BL-Ctrl."""

from __future__ import annotations

import pytest

from emulator.chip import iom1284p as io
from emulator.chip.mcu import Mcu
from emulator.devices.blctrl import BlCtrl

TWINT, TWEN, TWSTA, TWSTO, TWEA = (1 << b for b in (io.TWINT, io.TWEN, io.TWSTA, io.TWSTO, io.TWEA))


def _step(m: Mcu, twcr: int, log: list[tuple[int, int]]) -> None:
    """Write TWCR and run until TWINT (or, for STOP, until TWSTO clears)."""
    m.TWCR = twcr
    t0 = m.cycles
    while True:
        m.run_for(1)
        if twcr & TWSTO:
            if not m.TWCR & TWSTO:
                log.append((m.cycles - t0, -1))
                return
        elif m.TWCR & TWINT:
            log.append((m.cycles - t0, m.TWSR & io.TW_STATUS_MASK))
            return
        assert m.cycles - t0 < 100_000, "TWI never finished"


@pytest.mark.parametrize("twbr,twps", [(17, 0), (12, 0), (72, 0), (3, 1)])
def test_scl_period_follows_twbr_and_twps(twbr, twps):
    m = Mcu()
    m.TWBR = twbr
    m.TWSR = twps
    assert m.twi.scl_period_cycles() == 16 + 2 * twbr * 4**twps
    m.twi.attach(BlCtrl(0))
    log: list[tuple[int, int]] = []
    _step(m, TWINT | TWEN | TWSTA, log)
    m.TWDR = 0x52
    _step(m, TWINT | TWEN, log)
    assert log[1][0] == 9 * (16 + 2 * twbr * 4**twps)


def test_write_then_read_present_blctrl_gives_exact_status_sequence():
    m = Mcu()
    m.TWBR = 17  # 20 MHz / (16 + 34) = 400 kHz
    per = 50
    seen: list[tuple[int, int]] = []
    dev = BlCtrl(2, telemetry=lambda i, c: (1.25, 41.0), max_command=200)
    dev.on_setpoint = lambda i, v, c: seen.append((i, v))
    m.twi.attach(dev)
    log: list[tuple[int, int]] = []
    _step(m, TWINT | TWEN | TWSTA, log)  # START
    m.TWDR = 0x52 + 2 * 2  # SLA+W
    _step(m, TWINT | TWEN, log)
    m.TWDR = 123
    _step(m, TWINT | TWEN, log)
    _step(m, TWINT | TWEN | TWSTA, log)  # repeated START
    m.TWDR = 0x52 + 2 * 2 + 1  # SLA+R
    _step(m, TWINT | TWEN, log)
    got = []
    _step(m, TWINT | TWEN | TWEA, log)
    got.append(m.TWDR)
    _step(m, TWINT | TWEN | TWEA, log)
    got.append(m.TWDR)
    _step(m, TWINT | TWEN, log)  # last byte: NACK from master
    got.append(m.TWDR)
    _step(m, TWINT | TWEN | TWSTO, log)
    assert [s for _, s in log] == [
        io.TW_START,
        io.TW_MT_SLA_ACK,
        io.TW_MT_DATA_ACK,
        io.TW_REP_START,
        io.TW_MR_SLA_ACK,
        io.TW_MR_DATA_ACK,
        io.TW_MR_DATA_ACK,
        io.TW_MR_DATA_NACK,
        -1,
    ]
    assert [t for t, _ in log] == [
        per,
        9 * per,
        9 * per,
        per,
        9 * per,
        9 * per,
        9 * per,
        9 * per,
        per,
    ]
    assert seen == [(2, 123)] and dev.setpoint == 123
    assert got == [12, 200, 41]  # 1.25 A in 0.1 A, max command, degrees C
    assert m.TWSR & io.TW_STATUS_MASK == io.TW_NO_INFO


def test_absent_blctrl_nacks_its_address_then_stop():
    m = Mcu()
    m.TWBR = 17
    m.twi.attach(BlCtrl(0))  # motor 0 present, motor 1 not on the bus
    log: list[tuple[int, int]] = []
    _step(m, TWINT | TWEN | TWSTA, log)
    m.TWDR = 0x54  # motor 1 SLA+W
    _step(m, TWINT | TWEN, log)
    _step(m, TWINT | TWEN | TWSTO, log)
    assert [s for _, s in log] == [io.TW_START, io.TW_MT_SLA_NACK, -1]


def test_blctrl_that_stops_answering_nacks_from_its_fault_cycle():
    m = Mcu()
    m.TWBR = 17
    m.twi.attach(BlCtrl(3, nack_from_cycle=2000))
    for expect in (io.TW_MT_SLA_ACK, io.TW_MT_SLA_NACK):
        log: list[tuple[int, int]] = []
        _step(m, TWINT | TWEN | TWSTA, log)
        m.TWDR = 0x52 + 6
        _step(m, TWINT | TWEN, log)
        _step(m, TWINT | TWEN | TWSTO, log)
        assert log[1][1] == expect
        m.run_for(2000)


def test_twdr_write_while_busy_sets_write_collision():
    m = Mcu()
    m.TWBR = 17
    m.TWCR = TWINT | TWEN | TWSTA
    m.TWDR = 0x52  # TWINT low: collision
    assert m.TWCR & (1 << io.TWWC)


def test_bus_error_reports_status_zero():
    m = Mcu()
    m.TWCR = TWEN
    m.twi.bus_error()
    assert m.TWCR & TWINT
    assert m.TWSR & io.TW_STATUS_MASK == io.TW_BUS_ERROR

"""The ATmega1284p, assembled: the core, its peripherals and how they are wired.

Information
-----------
``Mcu`` is the chip the firmware sees (docs/mcu_interface.md). It is a ``Core``
(``emulator/chip/core.py``: time, events, interrupts, the main program, the register file)
with the peripherals built on it, each in its own module and knowing only the core: the
reset logic and MCUSR (``reset.py``), the watchdog (``watchdog.py``), ports A..D
(``gpio.py``), TIMER0..3 (``timers.py``), the ADC, USART0/1, the TWI and the EEPROM. Each
peripheral declares its own registers to the core; this module makes every declared
register an attribute of ``Mcu`` under its datasheet name (``mcu.OCR2A = 249``) and wires
the peripherals that talk to each other on the chip: the TIMER1 compare-B match to the
ADC's auto trigger, the watchdog to the reset. Nothing here models behaviour.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Final

from emulator.chip import iom1284p as io
from emulator.chip.adc import Adc
from emulator.chip.core import (
    AUTOCLEAR_MASK,
    IRQ_OVERHEAD_CYCLES,
    N_EVENT_SLOTS,
    SLEEP,
    Atomic,
    Core,
    Handler,
    MainProgram,
    McuError,
    Stats,
    UnsupportedMode,
    WakeOn,
    vector_bit,
)
from emulator.chip.eeprom import Eeprom
from emulator.chip.gpio import Port
from emulator.chip.reset import ResetLogic
from emulator.chip.timers import Timer
from emulator.chip.twi import Twi
from emulator.chip.usart import Usart
from emulator.chip.watchdog import Watchdog

__all__ = [
    "AUTOCLEAR_MASK",
    "Atomic",
    "HOT_REGISTERS",
    "IRQ_OVERHEAD_CYCLES",
    "N_EVENT_SLOTS",
    "SLEEP",
    "Handler",
    "MainProgram",
    "Mcu",
    "McuError",
    "Stats",
    "UnsupportedMode",
    "WakeOn",
    "vector_bit",
]


class Mcu(Core):
    """The emulated ATmega1284p. See docs/mcu_interface.md for the contract."""

    # __dict__ keeps the object open for attributes a rig may attach (interpreted).
    __slots__ = (
        "__dict__", "ports", "timer0", "timer1", "timer2", "timer3", "adc", "usart0",
        "usart1", "twi", "eeprom", "watchdog", "reset_logic",
    )  # fmt: skip

    def __init__(self, eeprom_path: Path | str | None = None, event_slots: bool = True) -> None:
        """``eeprom_path``: the EEPROM image file (None: in memory, erased).
        ``event_slots``: False puts every event in the heap (for tests that compare)."""
        super().__init__(event_slots)
        self.reset_logic = ResetLogic(self)
        self.watchdog = Watchdog(self)
        self.ports = {c: Port(self, c) for c in "ABCD"}
        v = io.VECTORS
        self.timer0 = Timer(
            self, "TIMER0", False, io.TIMER01_PRESCALERS,
            v["TIMER0_OVF"], v["TIMER0_COMPA"], v["TIMER0_COMPB"],
        )  # fmt: skip
        self.timer1 = Timer(
            self, "TIMER1", True, io.TIMER01_PRESCALERS,
            v["TIMER1_OVF"], v["TIMER1_COMPA"], v["TIMER1_COMPB"], v["TIMER1_CAPT"],
        )  # fmt: skip
        self.timer2 = Timer(
            self, "TIMER2", False, io.TIMER2_PRESCALERS,
            v["TIMER2_OVF"], v["TIMER2_COMPA"], v["TIMER2_COMPB"],
        )  # fmt: skip
        self.timer3 = Timer(
            self, "TIMER3", True, io.TIMER01_PRESCALERS,
            v["TIMER3_OVF"], v["TIMER3_COMPA"], v["TIMER3_COMPB"], v["TIMER3_CAPT"],
        )  # fmt: skip
        self.adc = Adc(self)
        self.usart0 = Usart(self, 0)
        self.usart1 = Usart(self, 1)
        self.twi = Twi(self)
        self.eeprom = Eeprom(self, eeprom_path)
        # the four sources that fire most (about 10,000/s each; the TWI ~6,000/s) get the
        # core's event slots: OCR1B paces the ADC (its event moves at every conversion),
        # the TIMER2 tick, the ADC's conversion end and the TWI
        self.timer1.use_event_slot(2)  # compare B
        self.timer2.use_event_slot(1)  # compare A
        self.adc.use_event_slot()
        self.twi.use_event_slot()
        # wires between peripherals (docs/emulator.md, "Hooks")
        self.adc.on_trigger_select = self.timer1.need_compare_b  # ADTS = 101
        self.timer1.on_compare_b = self.adc.compare_b_edge
        self.watchdog.reset_flag_set = self.reset_logic.watchdog_flag  # WDRF forces WDE
        self.watchdog.on_reset = self.reset
        # what a reset resets, in this order
        units: list[Callable[[], None]] = [p.reset for p in self.ports.values()]
        units += [t.reset for t in (self.timer0, self.timer1, self.timer2, self.timer3)]
        units += [self.adc.reset, self.usart0.reset, self.usart1.reset, self.twi.reset]
        units += [self.eeprom.reset, self.watchdog.reset]
        for unit in units:
            self.reset_logic.add(unit)
        _install_register_attributes(self)

    # === program entry, reset, watchdog ==================================================
    def boot(self, entry: Callable[[Mcu], object]) -> None:
        """Load a program: ``entry(mcu)`` is its reset vector, called now and again after
        every reset (it registers handlers and calls ``run_main``)."""
        self._entry = entry
        entry(self)

    def reset(self, cause_bit: int = io.EXTRF) -> None:
        """Reset the chip (EEPROM and the board's devices survive) and re-enter the program.

        ``cause_bit`` is the MCUSR bit to set (WDRF for a watchdog reset).
        """
        self.reset_logic.reset(cause_bit)

    def wdr(self) -> None:
        """The ``wdr`` instruction: restart the watchdog timeout."""
        self.watchdog.wdr()

    def watchdog_timeout_cycles(self) -> int:
        """Current watchdog timeout in CPU cycles (16 ms .. 8 s of the 128 kHz oscillator)."""
        return self.watchdog.timeout_cycles()

    # === hot registers (for the compiled build) ==========================================
    # Every register is declared by its peripheral and becomes an attribute of Mcu through
    # _install_register_attributes below: a property that looks the register up in the
    # core's register file. That is all the interpreted emulator needs. The compiled build
    # (mypyc, docs/accel.md) can only make *class-body* properties native, and the
    # firmware's handlers touch the registers below up to ~10,000 times per emulated second
    # each (through a local typed ``Mcu``, so the access is a direct C call). So these,
    # and only these, are written out here; each does exactly what its peripheral's
    # declared read / write does (tests/test_emulator_registers.py checks that), and the
    # installer leaves a name the class body defines alone. The same reasoning, and only
    # it, explains the hand-unrolled event slots of the core.
    @property
    def ADC(self) -> int:  # noqa: N802 (datasheet names, here and below)
        """ADC register (ADCH:ADCL), read-only."""
        return self.adc.result

    @ADC.setter
    def ADC(self, v: int) -> None:  # noqa: N802
        raise McuError("register ADC is read-only")

    @property
    def ADMUX(self) -> int:  # noqa: N802
        """ADMUX register"""
        return self.adc.admux

    @ADMUX.setter
    def ADMUX(self, v: int) -> None:  # noqa: N802
        self.adc.admux = v & 0xFF

    @property
    def OCR1B(self) -> int:  # noqa: N802
        """OCR1B register (the ADC pacing writes it ~10,000 times per emulated second)"""
        return self.timer1.ocrb

    @OCR1B.setter
    def OCR1B(self, v: int) -> None:  # noqa: N802
        self.timer1.write_ocrb(v)

    @property
    def TIFR1(self) -> int:  # noqa: N802
        """TIFR1 register"""
        return self.timer1.read_tifr()

    @TIFR1.setter
    def TIFR1(self, v: int) -> None:  # noqa: N802
        self.timer1.write_tifr(v)

    @property
    def TCNT1(self) -> int:  # noqa: N802
        """TCNT1 register"""
        return self.timer1.count()

    @TCNT1.setter
    def TCNT1(self, v: int) -> None:  # noqa: N802
        self.timer1.write_tcnt(v)

    @property
    def ICR1(self) -> int:  # noqa: N802
        """ICR1 register"""
        return self.timer1.icr

    @ICR1.setter
    def ICR1(self, v: int) -> None:  # noqa: N802
        self.timer1.write_icr(v)

    @property
    def TCNT3(self) -> int:  # noqa: N802
        """TCNT3 register"""
        return self.timer3.count()

    @TCNT3.setter
    def TCNT3(self, v: int) -> None:  # noqa: N802
        self.timer3.write_tcnt(v)

    @property
    def TWSR(self) -> int:  # noqa: N802
        """TWSR register"""
        return self.twi.read_twsr()

    @TWSR.setter
    def TWSR(self, v: int) -> None:  # noqa: N802
        self.twi.write_twsr(v)

    @property
    def TWDR(self) -> int:  # noqa: N802
        """TWDR register"""
        return self.twi.twdr

    @TWDR.setter
    def TWDR(self, v: int) -> None:  # noqa: N802
        self.twi.write_twdr(v)

    @property
    def TWCR(self) -> int:  # noqa: N802
        """TWCR register"""
        return self.twi.read_twcr()

    @TWCR.setter
    def TWCR(self, v: int) -> None:  # noqa: N802
        self.twi.write_twcr(v)

    @property
    def UCSR0A(self) -> int:  # noqa: N802
        """UCSR0A register"""
        return self.usart0.read_ucsra()

    @UCSR0A.setter
    def UCSR0A(self, v: int) -> None:  # noqa: N802
        self.usart0.write_ucsra(v)

    @property
    def UCSR0B(self) -> int:  # noqa: N802
        """UCSR0B register"""
        return self.usart0.ucsrb

    @UCSR0B.setter
    def UCSR0B(self, v: int) -> None:  # noqa: N802
        self.usart0.write_ucsrb(v)

    @property
    def UDR0(self) -> int:  # noqa: N802
        """UDR0 register"""
        return self.usart0.read_udr()

    @UDR0.setter
    def UDR0(self, v: int) -> None:  # noqa: N802
        self.usart0.write_udr(v)

    @property
    def UCSR1A(self) -> int:  # noqa: N802
        """UCSR1A register"""
        return self.usart1.read_ucsra()

    @UCSR1A.setter
    def UCSR1A(self, v: int) -> None:  # noqa: N802
        self.usart1.write_ucsra(v)

    @property
    def UDR1(self) -> int:  # noqa: N802
        """UDR1 register"""
        return self.usart1.read_udr()

    @UDR1.setter
    def UDR1(self, v: int) -> None:  # noqa: N802
        self.usart1.write_udr(v)


HOT_REGISTERS: Final[frozenset[str]] = frozenset(n for n in vars(Mcu) if n.isupper())
"""The registers written out in the class body of ``Mcu`` (the hot-register section)."""


def _register_property(name: str) -> property:
    """The attribute of register ``name``: its declared read and write."""

    def read(m: Mcu) -> int:
        return m.read_register(name)

    def write(m: Mcu, v: int) -> None:
        m.write_register(name, v)

    return property(read, write, doc=f"{name} register (declared by its peripheral)")


def _install_register_attributes(m: Mcu) -> None:
    """Make every register ``m``'s peripherals declared an attribute of ``Mcu`` (once per
    name; the hot registers of the class body are left as they are)."""
    for name in m.register_names():
        if not hasattr(Mcu, name):
            setattr(Mcu, name, _register_property(name))

"""The ATmega1284p and the FlightCtrl v2.1 board: scheduler, interrupts, peripherals, bridges."""

import accel as _accel

_accel.enable()  # the compiled build of the hot modules, when it matches the sources

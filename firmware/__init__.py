"""The Hexamac FlightCtrl firmware (thesis section 5.3), written for the emulated ATmega1284p.

Integer-only with C semantics (see :mod:`firmware.cint`); talks to hardware only
through the MCU interface the emulator hands it; imports only ``protocol``.
"""

import accel as _accel

_accel.enable()  # the compiled build of the hot modules, when it matches the sources

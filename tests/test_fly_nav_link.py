"""Transit speeds reach the FlightCtrl over the serial link ('n' / 'N'), not a back door.

A closed-loop flight on the full rig (firmware, board, plant): ``transit-fast`` up to
1 s after the position hold engages; the law's transit inputs come from the 'n' the
vision stand-in sends behind its first engaged 'b', and the FlightCtrl confirms them
with an 'N', so the stand-in sends the 'n' once.
"""

from __future__ import annotations

import numpy as np
import pytest

from emulator.testbed import rig as rig_mod
from emulator.testbed.flight import runner
from emulator.testbed.flight.scenarios import get
from protocol.framing import FrameDecoder
from protocol.messages import parse_frame

backend = pytest.importorskip("emulator.testbed.flight.backend")


class _Cable:
    """The backend with its serial input (``usart0_write``) passed through ``write``: the
    flight writes to this wire, everything else is the backend's own. (The compiled
    ``RigBackend`` is a native class whose methods cannot be replaced on an instance.)"""

    def __init__(self, be: object, write: object) -> None:
        self._be = be
        self.usart0_write = write

    def __getattr__(self, name: str) -> object:
        return getattr(self._be, name)


def test_rig_has_no_transit_back_door():
    assert not hasattr(rig_mod.Rig, "set_transit")
    assert not hasattr(backend.RigBackend, "set_transit")


def test_transit_speeds_reach_the_law_over_the_link_and_are_confirmed_once():
    sc = get("transit-fast")
    engage_s = sc.trial_start_s + sc.vision.hold_s
    be = backend.RigBackend(seed=0)
    rx = bytearray()
    write = be.usart0_write

    def spy(data: bytes) -> None:
        rx.extend(data)
        write(data)

    cable = _Cable(be, spy)
    try:
        res = runner.fly(cable, sc, seconds=engage_s + 1.0, seed=0)
    finally:
        be.close()
    sent = [parse_frame(f) for f in FrameDecoder().feed(bytes(rx))]
    nav = [m for m in sent if m.command == "n"]
    assert [(m.transit_xy_mm_s, m.transit_z_mm_s) for m in nav] == [(2850, 1000)]
    answers = [parse_frame(f) for f in FrameDecoder().feed(bytes(res.tx_bytes))]
    confirms = [m for m in answers if m.command == "N"]
    assert [(m.transit_xy_mm_s, m.transit_z_mm_s) for m in confirms] == [(2850, 1000)]
    tr = res.law_trace.arrays()
    t = tr["cycle"] / be.f_cpu
    xy = tr["LawInputs.transit_xy_mm_s"]
    z = tr["LawInputs.transit_z_mm_s"]
    assert np.all(xy[t < engage_s] == 0) and np.all(z[t < engage_s] == 0)  # power-up: 0
    late = t > engage_s + 0.05  # the 'b', the 'n' behind it, one main-loop frame
    assert late.any() and np.all(xy[late] == 2850) and np.all(z[late] == 1000)
